"""``refdem bench``: how fast the simulator steps (particle-steps per second).

Usage::

    refdem bench [--cases 192 320] [--batch 20] [--repeats 5] [--steps 500]
                 [--warmup 2000] [--quick] [--profile]
                 [--output FILE.json] [--markdown FILE.md]
    python -m refdem.studies.speed ...          (the same, without the refdem command)

Cases (``--cases``; a grain count per cavity, or ``q32``):

* ``192``: the paper's Fig. 6 damper, ``saeki2005()`` defaults: 5 cavities,
  lambda = 0.098, R = H = 0.03 m, reduced model, so 192 grains in the one
  simulated cavity;
* ``320``: ``saeki2005(n_cavities=3, per_cavity=320)`` (R = H = 0.03 m; the
  grains fit under the lid, DamperConfig checks it);
* any other integer N: ``saeki2005(per_cavity=N)``;
* ``q32``: a tiny case for ``--quick``: 32 grains in one cavity of
  R = 0.015 m with a 5x larger time step (``steps_per_contact=10``), so that
  even settling it from a cold cache takes seconds.

Each case runs as 1 system (f = 8.3 Hz) and as a batch of ``--batch``
systems (frequencies evenly spread over 7.0-9.5 Hz, as a frequency sweep
batches them), each batch in one set of arrays. Every system starts from the
settled packing of refdem.run.packing (settled once, a minute or two for 192
grains, then cached in $REFDEM_CACHE or ~/.cache/refdem), shakes for
``--warmup`` steps, and then ``--repeats`` blocks of ``--steps`` steps of
``INTEGRATORS['velocity_verlet'].step`` with a VerletList are timed with
time.perf_counter, exactly the loop of refdem.run.simulate without recorders
and guards. The blocks of all runs are interleaved (block 1 of every run,
then block 2, ...), so that the batched/unbatched ratios compare runs that
saw the same load on a shared machine.

Reported per run: median, min and max time per step; particle-steps per
second (particles x steps / median block time) and per core (the code is
single-threaded NumPy: process CPU time / wall time is measured and should be
about 1); contacts per step; Verlet-list rebuilds; and per case the batched /
unbatched throughput ratio (median of the per-block ratios).

``--profile`` adds a per-phase profile of the step (neighbour update and
rebuilds, pair geometry, walls, contact law, scatter sums, the rest of
compute_forces, integrator bookkeeping) from light timers wrapped around
those functions, and cProfile's top functions.
"""

from __future__ import annotations

import argparse
import cProfile
import functools
import json
import math
import os
import platform
import pstats
import subprocess
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Frequencies of a batch: evenly spread over this range (Hz).
BATCH_FREQUENCIES = (7.0, 9.5)
#: Frequency of the single-system run (Hz): the paper's Fig. 6 value.
SINGLE_FREQUENCY = 8.3
#: The issue's aim for the batched cases (particle-steps per second per core).
TARGET_PER_CORE = 1.0e6

DEFAULTS = dict(cases=["192", "320"], batch=20, repeats=5, steps=500, warmup=2000)
QUICK = dict(cases=["q32"], batch=4, repeats=2, steps=100, warmup=200)

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "OPENBLAS_CORETYPE")


# ---------------------------------------------------------------------------
# Cases
# ---------------------------------------------------------------------------

def case_config(name: str, frequency: float = SINGLE_FREQUENCY):
    """The DamperConfig of a case name (see the module docstring) at ``frequency`` (Hz)."""
    from refdem.model.presets import saeki2005
    if name == "q32":
        return saeki2005(n_cavities=1, per_cavity=32, radius=0.015, frequency=frequency,
                         steps_per_contact=10.0)
    try:
        n = int(name)
    except ValueError:
        raise ValueError(f"--cases: unknown case {name!r}: give a grain count per cavity "
                         "(192, 320, ...) or q32") from None
    if n == 192:
        cfg = saeki2005(frequency=frequency)  # Fig. 6: lambda = 0.098 over 5 cavities
        if cfg.particles_per_cavity != 192:  # pragma: no cover - guards the preset
            raise RuntimeError(f"saeki2005() gives {cfg.particles_per_cavity} grains per cavity, "
                               "not the 192 of Fig. 6")
        return cfg
    if n == 320:
        return saeki2005(n_cavities=3, per_cavity=320, frequency=frequency)
    return saeki2005(per_cavity=n, frequency=frequency)


def batch_frequencies(n: int) -> np.ndarray:
    """The ``n`` excitation frequencies (Hz) of a batch."""
    if n == 1:
        return np.array([SINGLE_FREQUENCY])
    return np.linspace(*BATCH_FREQUENCIES, n)


# ---------------------------------------------------------------------------
# Runs: the timing core of every study (refdem bench, shortcuts, precision, lammps)
# ---------------------------------------------------------------------------

def log_stderr(msg: str) -> None:
    """The studies' progress log: one line on stderr, flushed at once."""
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Stepper:
    """A state stepped in timed blocks: the timing core of every ``refdem bench`` study.

    ``state`` (refdem.model.state.State) in ``scene`` (refdem.model.state.Scene) with its
    ``neighbors`` (refdem.model.neighbors.VerletList), the last ``forces``
    (refdem.model.forces.Forces) and ``step`` (``step(state, forces, scene, neighbors)
    -> (state, forces)``, an integrator's step of refdem.model.integrate). Per timed
    block (:meth:`timed`): ``block_wall``, its wall time (s, time.perf_counter),
    ``block_cpu``, the process's CPU time (s, time.process_time), ``contacts``,
    the active contacts summed over its steps, and ``rebuilds``, the Verlet-list
    rebuilds; ``max_overlap``: the largest overlap / r of any step so far.
    """

    label: str
    state: object
    scene: object
    neighbors: object
    forces: object
    step: object
    block_wall: list = field(default_factory=list)
    block_cpu: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    rebuilds: list = field(default_factory=list)
    max_overlap: float = 0.0

    @classmethod
    def start(cls, label, config, state, scene, integrator=None, compute=None, **fields):
        """A stepper of ``state`` in ``scene``, set up as refdem.run.simulate.simulate_batch does.

        The Verlet list is ``VerletList.for_scene(scene, config.numerics.skin)``
        (cutoff 2r, skin ``numerics.skin`` x 2r, m); ``integrator`` names one of
        refdem.model.integrate.INTEGRATORS (default ``config.numerics.integrator``),
        whose ``init`` gives the first forces. ``compute``, if given, replaces
        refdem.model.forces.compute_forces in ``init`` and in every step. ``fields``:
        the further fields of a subclass.
        """
        from refdem.model.integrate import INTEGRATORS
        from refdem.model.neighbors import VerletList
        nl = VerletList.for_scene(scene, config.numerics.skin)
        integ = INTEGRATORS[config.numerics.integrator if integrator is None else integrator]
        if compute is None:
            forces, step = integ.init(state, scene, nl), integ.step
        else:
            forces = integ.init(state, scene, nl, compute=compute)
            step = functools.partial(integ.step, compute=compute)
        return cls(label, state, scene, nl, forces, step, **fields)

    @property
    def particles(self) -> int:
        return self.state.n_particles

    def advance(self, n_steps: int, observe=None) -> tuple[float, float, int, int]:
        """``n_steps`` steps; returns (wall s, CPU s, contacts summed over the steps, rebuilds).

        ``observe(state, forces)``, if given, is called after every step, inside the timed loop.
        """
        state, forces, nl, scene, step = self.state, self.forces, self.neighbors, self.scene, self.step
        builds0 = nl.builds
        contacts = 0
        max_overlap = self.max_overlap
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            state, forces = step(state, forces, scene, nl)
            contacts += forces.n_contacts
            if forces.max_overlap > max_overlap:
                max_overlap = forces.max_overlap
            if observe is not None:
                observe(state, forces)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        self.state, self.forces, self.max_overlap = state, forces, max_overlap
        return wall, cpu, contacts, nl.builds - builds0

    def timed(self, n_steps: int) -> None:
        """One timed block of ``n_steps`` steps, appended to block_wall, block_cpu, contacts, rebuilds."""
        wall, cpu, contacts, rebuilds = self.advance(n_steps)
        self.block_wall.append(wall)
        self.block_cpu.append(cpu)
        self.contacts.append(contacts)
        self.rebuilds.append(rebuilds)

    def check_finite(self):
        """Raise RuntimeError if a position, velocity or primary displacement is NaN or infinite."""
        s = self.state
        if not (np.all(np.isfinite(s.pos)) and np.all(np.isfinite(s.vel))
                and np.all(np.isfinite(s.x))):
            raise RuntimeError(f"{self.label}: NaN or infinity in the state at t = {s.t:.4g} s")

    def check(self):
        """Raise if the run blew up (NaN, or an overlap beyond refdem.run.simulate's guard)."""
        from refdem.run.simulate import MAX_OVERLAP
        self.check_finite()
        if self.max_overlap > MAX_OVERLAP:
            raise RuntimeError(f"{self.label}: overlap reached {100 * self.max_overlap:.2f} % of "
                               f"the radius (guard {100 * MAX_OVERLAP:g} %) at t = {self.state.t:.4g} s")


def time_interleaved(runs, repeats: int, steps: int, log=None,
                     message="timing block {k}/{repeats} ({steps} steps of every run)",
                     after_round=None) -> None:
    """``repeats`` rounds of one timed block of ``steps`` steps of every run in turn.

    Block 1 of every run, then block 2, ...: on a shared machine all runs see
    the same load, so that their per-block ratios compare like with like. Each
    run records its own block through ``run.timed(steps)`` (:meth:`Stepper.timed`,
    or any object with such a method, e.g. refdem.studies.lammps.LammpsRun).
    Before round k (1 .. repeats), ``log(message)`` with ``{k}``, ``{repeats}``
    and ``{steps}`` filled in; after each round, ``after_round()``.
    """
    for k in range(1, repeats + 1):
        if log is not None:
            log(message.format(k=k, repeats=repeats, steps=steps))
        for run in runs:
            run.timed(steps)
        if after_round is not None:
            after_round()


def step_times(block_wall, steps: int) -> dict:
    """Median, min and max time per step (s) of timed blocks of ``steps`` steps (wall s each)."""
    per_step = np.asarray(block_wall, float) / steps
    return {"median": float(np.median(per_step)), "min": float(per_step.min()),
            "max": float(per_step.max())}


def block_rates(block_wall, steps: int, particles: int, cpu_per_wall: float) -> dict:
    """Throughput of timed blocks of ``steps`` steps of ``particles`` particles.

    ``block_wall``: the wall time of each block (s); ``cpu_per_wall``: the cores
    the run kept busy (CPU s / wall s, the median over the blocks). Returns
    steps_per_block, blocks, block_times_s (s), time_per_step_s (:func:`step_times`,
    s), particle_steps_per_s (particles x steps / median block time, 1/s),
    cpu_per_wall and particle_steps_per_s_per_core (the wall-clock rate divided
    by the cores kept busy, counted as 1 when below 1).
    """
    wall = np.asarray(block_wall, float)
    throughput = particles * steps / float(np.median(wall))
    return {"steps_per_block": steps, "blocks": len(wall), "block_times_s": [float(w) for w in wall],
            "time_per_step_s": step_times(wall, steps), "particle_steps_per_s": throughput,
            "cpu_per_wall": cpu_per_wall,
            "particle_steps_per_s_per_core": throughput / max(1.0, cpu_per_wall)}


@dataclass(kw_only=True)
class Run(Stepper):
    """One timed system or batch of ``refdem bench``: a Stepper of ``systems`` systems of
    a case, their excitation ``frequencies`` (Hz), grains per system, warm-up rebuilds."""

    case: str
    systems: int
    frequencies: np.ndarray
    grains_per_system: int
    warmup_rebuilds: int = 0

    @classmethod
    def of(cls, case: str, configs, state, scene) -> "Run":
        """The run of ``configs`` (one DamperConfig per system) from ``state`` in ``scene``."""
        first = configs[0]
        freqs = np.array([c.excitation.frequency for c in configs])
        return cls.start(f"{case} x{len(configs)}", first, state, scene, case=case,
                         systems=len(configs), frequencies=freqs,
                         grains_per_system=first.particles_per_cavity)


def _settle_reporter(log):
    """A progress callback for settled_packing: announces a settling, then throttles."""
    from refdem.run.packing import cache_dir
    last = [-math.inf, None]

    def report(msg):
        now = time.perf_counter()
        first = msg.split(":")[0]
        if first != last[1]:
            log(f"{first}: not in the cache yet, settling it once (a minute or two for 192 "
                f"grains; cached afterwards in {cache_dir()})")
            last[1] = first
        if now - last[0] >= 5.0:
            log(f"  {msg}")
            last[0] = now
    return report


def build_run(case: str, systems: int, log=lambda msg: None) -> Run:
    """Settled state, scene and Verlet list of ``systems`` systems of a case."""
    from refdem.run.simulate import initial_state
    from refdem.model.state import scene_from_configs
    configs = [case_config(case, float(f)) for f in batch_frequencies(systems)]
    dt = configs[0].time_step()
    state = initial_state(configs, dt, progress=_settle_reporter(log))
    return Run.of(case, configs, state, scene_from_configs(configs, dt))


def summarise(run: Run, steps: int) -> dict:
    """Machine-readable results of a run."""
    wall = np.array(run.block_wall)
    cpu = np.array(run.block_cpu)
    rates = block_rates(wall, steps, run.particles, float(np.median(cpu / wall)))
    contacts = float(np.mean(run.contacts)) / steps
    return {
        "case": run.case, "systems": run.systems,
        "frequencies_hz": [float(f) for f in run.frequencies],
        "grains_per_system": run.grains_per_system, "particles": run.particles,
        "dt_s": run.scene.dt, **rates,
        # per CPU-second: what a core delivers while it runs this code (higher than
        # the wall rate when a shared machine kept the process waiting)
        "particle_steps_per_cpu_s": run.particles * steps / float(np.median(cpu)),
        "contacts_per_step": contacts,
        "contacts_per_step_per_system": contacts / run.systems,
        "verlet_rebuilds_timed": int(sum(run.rebuilds)),
        "verlet_rebuilds_warmup": run.warmup_rebuilds,
        "verlet_pairs": int(len(run.neighbors.pairs)),
        "simulated_time_s": run.state.t,
        # how much the bed is moving at the end: fastest grain, fastest primary system
        "max_grain_speed_m_s": float(np.sqrt(np.max(np.einsum("ij,ij->i", run.state.vel,
                                                              run.state.vel)))),
        "max_primary_speed_m_s": float(np.max(np.abs(run.state.v))),
        "max_overlap_over_r": run.max_overlap,
    }


def ratio(single: Run, batch: Run) -> dict:
    """Batched / unbatched throughput, per block (paired) and of the medians."""
    paired = [(batch.particles / wb) / (single.particles / ws)
              for wb, ws in zip(batch.block_wall, single.block_wall)]
    of_medians = ((batch.particles / np.median(batch.block_wall))
                  / (single.particles / np.median(single.block_wall)))
    return {"case": single.case, "systems": batch.systems,
            "throughput_ratio": float(np.median(paired)),
            "throughput_ratio_of_medians": float(of_medians),
            "throughput_ratio_per_block": [float(p) for p in paired]}


# ---------------------------------------------------------------------------
# Profile
# ---------------------------------------------------------------------------

#: Phase of each function refdem.model.forces calls, by name. Every function that
#: refdem.model.forces defines or imports from refdem is timed (exclusive of the
#: timed functions it calls); one not listed here gets its own phase
#: "forces: name()", so the profile follows refactorings of forces.py.
PHASE_OF = {
    "pair_geometry": "pair geometry",
    "pair_overlap": "pair geometry",
    "contact_kinematics": "contact kinematics (overlap rate, slip)",
    "_wall_contacts": "walls",
    "contact_forces": "contact law",
    "sum_per_particle": "scatter sums (bincount)",
}
PHASE_FORCES = "forces: inline code (pair distances, gathers, concatenation, assembly, energies)"
PHASE_BINCOUNT = "scatter sums (bincount)"
PHASE_STEP = "integrator bookkeeping (Verlet kicks, State, relative positions)"
PHASE_UPDATE = "neighbour check (Verlet list update)"
PHASE_BUILD = "neighbour rebuild (cKDTree)"


class _PhaseTimer:
    """Exclusive wall time per phase of nested, wrapped calls."""

    def __init__(self):
        self.time: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[float] = []

    def wrap(self, phase, fn):
        perf = time.perf_counter

        def timed(*args, **kwargs):
            self._stack.append(0.0)
            t0 = perf()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = perf() - t0
                inner = self._stack.pop()
                self.time[phase] = self.time.get(phase, 0.0) + elapsed - inner
                self.calls[phase] = self.calls.get(phase, 0) + 1
                if self._stack:
                    self._stack[-1] += elapsed
        timed.__wrapped__ = fn
        return timed


class _NumpyWithTimedBincount:
    """Stands in for ``np`` inside refdem.model.forces so that its np.bincount calls are timed."""

    def __init__(self, bincount):
        self.bincount = bincount

    def __getattr__(self, name):
        return getattr(np, name)


@contextmanager
def _phase_timers(run: Run, timer: _PhaseTimer):
    """Wrap the step, the Verlet list, compute_forces and what it calls in timers."""
    import inspect

    from refdem.model import forces as forces_module
    from refdem.model import integrate as integrate_module
    undo, missing = [], []

    def patch(module, name, phase):
        undo.append((module, name, getattr(module, name)))
        setattr(module, name, timer.wrap(phase, getattr(module, name)))

    if callable(getattr(integrate_module, "compute_forces", None)):
        patch(integrate_module, "compute_forces", PHASE_FORCES)
    else:
        missing.append("refdem.model.integrate.compute_forces")
    for name, obj in list(vars(forces_module).items()):
        if (inspect.isfunction(obj) and obj.__module__.startswith("refdem")
                and name != "compute_forces"):
            patch(forces_module, name, PHASE_OF.get(name, f"forces: {name}()"))
    if getattr(forces_module, "np", None) is np:
        undo.append((forces_module, "np", np))
        forces_module.np = _NumpyWithTimedBincount(timer.wrap(PHASE_BINCOUNT, np.bincount))
    nl = run.neighbors
    nl.update = timer.wrap(PHASE_UPDATE, nl.update)
    nl.build = timer.wrap(PHASE_BUILD, nl.build)
    step = run.step
    run.step = timer.wrap(PHASE_STEP, step)
    try:
        yield missing
    finally:
        for module, name, value in reversed(undo):
            setattr(module, name, value)
        del nl.update, nl.build  # back to the class's methods
        run.step = step


def profile_phases(run: Run, steps: int, repeats: int = 1) -> dict:
    """Per-phase time per step (s) of a run, from wrapped timers: the median over
    ``repeats`` blocks of ``steps`` steps (a shared machine is noisy)."""
    blocks, walls = [], []
    for _ in range(repeats):
        timer = _PhaseTimer()
        with _phase_timers(run, timer) as missing:
            wall, _, _, _ = run.advance(steps)
        blocks.append(timer.time)
        walls.append(wall)
    names = {k for b in blocks for k in b}
    phases = {k: float(np.median([b.get(k, 0.0) for b in blocks])) / steps for k in names}
    phases = dict(sorted(phases.items(), key=lambda kv: -kv[1]))
    return {"label": run.label, "particles": run.particles, "steps": steps, "blocks": repeats,
            "time_per_step_s": float(np.median(walls)) / steps, "phases_s_per_step": phases,
            "not_found": missing}


def profile_cprofile(run: Run, steps: int, top: int = 15) -> dict:
    """cProfile of ``steps`` steps: the ``top`` functions by own time."""
    prof = cProfile.Profile()
    prof.enable()
    run.advance(steps)
    prof.disable()
    stats = pstats.Stats(prof)
    rows = []
    for (filename, line, func), (cc, nc, tt, ct, _callers) in stats.stats.items():
        where = func if filename == "~" else f"{Path(filename).name}:{line}({func})"
        rows.append({"function": where, "calls_per_step": nc / steps,
                     "own_s_per_step": tt / steps, "cumulative_s_per_step": ct / steps})
    rows.sort(key=lambda row: -row["own_s_per_step"])
    total = sum(row["own_s_per_step"] for row in rows)
    return {"label": run.label, "steps": steps, "profiled_s_per_step": total, "top": rows[:top]}


# ---------------------------------------------------------------------------
# Machine, formatting
# ---------------------------------------------------------------------------

def machine_info() -> dict:
    """uname -m, nproc, CPU model, Python/NumPy/SciPy versions, thread variables."""
    import scipy
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {"machine": platform.machine(), "nproc": os.cpu_count(),
            "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
            "cpu_model": cpu, "system": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__,
            "scipy": scipy.__version__,
            "thread_variables": {k: os.environ.get(k) for k in THREAD_VARIABLES}}


def git_info() -> dict:
    """Commit of the refdem source tree and whether it had uncommitted changes."""
    root = Path(__file__).resolve().parent.parent

    def git(*args):
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                              timeout=10, check=True).stdout.rstrip("\n")
    try:
        commit = git("rev-parse", "--short", "HEAD")
        changed = [line[3:] for line in git("status", "--porcelain", "--untracked-files=no",
                                            "--", "refdem").splitlines()]
        all_changed = git("status", "--porcelain", "--untracked-files=no").splitlines()
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None, "modified_refdem_files": []}
    return {"commit": commit, "dirty": bool(all_changed), "modified_refdem_files": changed}


def source_info() -> dict:
    """:func:`git_info` once the code measured (refdem.model.forces, .integrate, .simulate) is
    imported, so that the commit recorded is the one of the code that runs."""
    from refdem.model import forces
    from refdem.model import integrate
    from refdem.run import simulate  # noqa: F401
    return git_info()


def machine_text(m: dict) -> str:
    """The report's machine line from :func:`machine_info`: architecture, CPUs, Python, NumPy."""
    return (f"machine: {m['machine']}, {m['nproc']} CPUs ({m['cpu_model']}), Python {m['python']}, "
            f"NumPy {m['numpy']}")


def source_text(g: dict) -> str:
    """The report's source line from :func:`git_info`: the commit, and whether the tree had changes."""
    return f"source: commit {g['commit']}" + (" with uncommitted changes" if g["dirty"] else "")


def _fmt_rate(x):
    """A rate (1/s) as millions ("M") or thousands ("k")."""
    return f"{x / 1e6:.3f} M" if x >= 1e5 else f"{x / 1e3:.1f} k"


def results_table(runs: list[dict], ratios: list[dict]) -> str:
    """The results as a Markdown table (time per step in ms)."""
    by_case = {(r["case"], r["systems"]): r for r in ratios}
    head = ("| case | systems | particles | contacts/step | ms/step median | min | max "
            "| particle-steps/s | per core | CPU/wall | per CPU-s | rebuilds | batched/unbatched |")
    lines = [head, "|" + "---|" * 13]
    for r in runs:
        t = r["time_per_step_s"]
        rat = by_case.get((r["case"], r["systems"]))
        lines.append(
            f"| {r['case']} | {r['systems']} | {r['particles']} | {r['contacts_per_step']:.0f} "
            f"| {1e3 * t['median']:.3f} | {1e3 * t['min']:.3f} | {1e3 * t['max']:.3f} "
            f"| {_fmt_rate(r['particle_steps_per_s'])} | {_fmt_rate(r['particle_steps_per_s_per_core'])} "
            f"| {r['cpu_per_wall']:.2f} | {_fmt_rate(r['particle_steps_per_cpu_s'])} "
            f"| {r['verlet_rebuilds_timed']} "
            f"| {('%.2f' % rat['throughput_ratio']) if rat else '1 (ref.)'} |")
    return "\n".join(lines)


def phases_table(profiles: list[dict]) -> str:
    """Per-phase microseconds per step (and % of the profiled step) for each profiled run."""
    names = []
    for p in profiles:
        for k in p["phases_s_per_step"]:
            if k not in names:
                names.append(k)
    head = "| phase | " + " | ".join(f"{p['label']} (us/step, %)" for p in profiles) + " |"
    lines = [head, "|" + "---|" * (len(profiles) + 1)]
    for k in names:
        cells = []
        for p in profiles:
            v = p["phases_s_per_step"].get(k, 0.0)
            cells.append(f"{1e6 * v:.1f} ({100 * v / p['time_per_step_s']:.0f} %)")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines.append("| whole step (median, timers on) | "
                 + " | ".join(f"{1e6 * p['time_per_step_s']:.1f}" for p in profiles) + " |")
    return "\n".join(lines)


def cprofile_text(cp: dict) -> str:
    lines = [f"cProfile, {cp['label']}: top functions by own time "
             f"(profiled step {1e6 * cp['profiled_s_per_step']:.0f} us, inflated by cProfile)",
             f"{'own us/step':>12} {'cum us/step':>12} {'calls/step':>11}  function"]
    for row in cp["top"]:
        lines.append(f"{1e6 * row['own_s_per_step']:>12.1f} {1e6 * row['cumulative_s_per_step']:>12.1f} "
                     f"{row['calls_per_step']:>11.1f}  {row['function']}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------

def add_timing_options(p: argparse.ArgumentParser, defaults: dict, quick: dict) -> None:
    """--batch, --repeats, --steps, --warmup and --quick of the throughput studies
    (``refdem bench`` and ``refdem bench lammps``), their help from ``defaults`` and
    ``quick`` (the dicts :func:`_settings` merges the options over)."""
    q_case = " ".join(quick.get("cases", [quick.get("case")]))
    p.add_argument("--batch", type=int, metavar="S",
                   help=f"systems in the batched run (frequencies {BATCH_FREQUENCIES[0]}-"
                        f"{BATCH_FREQUENCIES[1]} Hz); default {defaults['batch']} "
                        f"(--quick: {quick['batch']}); 1 skips the batched runs")
    p.add_argument("--repeats", type=int, metavar="R",
                   help=f"timed blocks per run (default {defaults['repeats']})")
    p.add_argument("--steps", type=int, metavar="B",
                   help=f"steps per timed block (default {defaults['steps']})")
    p.add_argument("--warmup", type=int, metavar="W",
                   help=f"steps of shaking before timing (default {defaults['warmup']})")
    p.add_argument("--quick", action="store_true",
                   help=f"tiny: case {q_case}, batch of {quick['batch']}, {quick['repeats']} blocks "
                        f"of {quick['steps']} steps, {quick['warmup']} warm-up steps "
                        "(explicit options override these)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="refdem bench",
        description="Measure the speed of the damper simulator's time step (particle-steps per "
                    "second) from settled beds shaken for --warmup steps, as 1 system and as a batch. "
                    "Other studies: " + "; ".join(f"'refdem bench {k}': {v[1]}" for k, v in STUDIES.items()))
    p.add_argument("--cases", nargs="+", metavar="CASE",
                   help="grain counts per cavity (192: Fig. 6 damper, 320: 3 cavities of 320; other "
                        "N: saeki2005(per_cavity=N)) or q32 (tiny); default 192 320 (--quick: q32)")
    add_timing_options(p, DEFAULTS, QUICK)
    p.add_argument("--profile", action="store_true",
                   help="also profile the step per phase, and print cProfile's top functions")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")
    p.add_argument("--markdown", metavar="FILE.md", help="write the results tables as Markdown")
    return p


def write_json(path, result) -> Path:
    """Write a study's result as indented JSON (the parent directory is created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path


def merge_settings(args, defaults: dict, quick: dict) -> dict:
    """``quick`` (with ``args.quick``) or ``defaults``, each key overridden by the parsed
    option of that name when it was given (not None); keys without an option keep their
    value. The keys in the order of the chosen dict; nothing is checked."""
    base = quick if args.quick else defaults
    return {k: (v if getattr(args, k, None) is None else getattr(args, k)) for k, v in base.items()}


def _settings(args, defaults=None, quick=None) -> dict:
    """The run settings from parsed options over the defaults (or the quick ones), checked.

    Shared by ``refdem bench`` and ``refdem bench lammps`` (their own default dicts).
    """
    s = merge_settings(args, DEFAULTS if defaults is None else defaults,
                       QUICK if quick is None else quick)
    for k in ("batch", "repeats", "steps"):
        if s[k] < 1:
            raise ValueError(f"--{k} = {s[k]} is out of range: must be >= 1")
    if s["warmup"] < 0:
        raise ValueError(f"--warmup = {s['warmup']} is out of range: must be >= 0")
    return s


def study_main(parser: argparse.ArgumentParser, argv, run, report, *, write_output=True,
               after=None) -> int:
    """The tail of every study's ``main(argv)``; returns the exit status.

    Parses ``argv`` (default ``sys.argv[1:]``) with ``parser``, then
    ``result = run(args)``. A ValueError (a bad setting) is printed as
    ``PROG: error: MESSAGE`` on stderr with status 2, a RuntimeError (a run that
    blew up, a program missing) the same way with status 1 (PROG:
    ``parser.prog``). Otherwise prints ``report(result)``, writes ``result`` to
    ``args.output`` with :func:`write_json` when that option was given (unless
    ``write_output`` is false: a study that writes its own file as it goes),
    calls ``after(args, result)`` if given, and returns 0.
    """
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        result = run(args)
    except ValueError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    print(report(result))
    if write_output and getattr(args, "output", None):
        write_json(args.output, result)
    if after is not None:
        after(args, result)
    return 0


def bench(settings: dict, profile: bool = False, log=None) -> dict:
    """Run the benchmark; returns the results as a JSON-serialisable dict."""
    log = log or log_stderr
    for case in settings["cases"]:
        case_config(case)  # bad names and impossible fillings fail before any settling
    source = source_info()
    runs: list[Run] = []
    for case in settings["cases"]:
        for systems in sorted({1, settings["batch"]}):
            log(f"preparing {case} grains x {systems} system(s)")
            run = build_run(case, systems, log)
            t0 = time.perf_counter()
            run.warmup_rebuilds = run.advance(settings["warmup"])[3]
            run.check()
            log(f"  {run.particles} particles, warm-up {settings['warmup']} steps "
                f"({settings['warmup'] * run.scene.dt * 1e3:.2f} ms shaking) in "
                f"{time.perf_counter() - t0:.1f} s")
            runs.append(run)
    steps = settings["steps"]
    time_interleaved(runs, settings["repeats"], steps, log)
    for run in runs:
        run.check()
    ratios = []
    for case in settings["cases"]:
        pair = [r for r in runs if r.case == case]
        if len(pair) == 2:
            ratios.append(ratio(pair[0], pair[1]))
    result = {
        "format": "refdem-bench-1",
        "command": "refdem bench",
        "settings": settings,
        "machine": machine_info(),
        "git": source,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "target_particle_steps_per_s_per_core": TARGET_PER_CORE,
        "runs": [summarise(r, steps) for r in runs],
        "ratios": ratios,
    }
    if profile:
        log("profiling")
        result["profile"] = [profile_phases(r, steps, settings["repeats"]) for r in runs]
        firsts = [r for r in runs if r.case == settings["cases"][0]]
        result["cprofile"] = [profile_cprofile(r, steps) for r in firsts]
        for run in runs:
            run.check()
    return result


def report(result: dict) -> str:
    """Human-readable text of a result dict."""
    m, g, s = result["machine"], result["git"], result["settings"]
    out = [f"refdem bench: {s['repeats']} blocks of {s['steps']} steps per run after "
           f"{s['warmup']} warm-up steps; median (min, max) per step",
           machine_text(m) + f", SciPy {m['scipy']}",
           "threads: single-threaded NumPy (elementwise ufuncs, bincount, cKDTree; no BLAS); "
           "CPU/wall below measures it; "
           + (", ".join(f"{k}={v}" for k, v in m["thread_variables"].items() if v is not None)
              or "no thread variable (" + ", ".join(THREAD_VARIABLES) + ") set"),
           source_text(g)
           + (f" (modified: {', '.join(g['modified_refdem_files'])})"
              if g["modified_refdem_files"] else ""),
           "", results_table(result["runs"], result["ratios"]), ""]
    best = max((r for r in result["runs"] if r["systems"] > 1),
               key=lambda r: r["particle_steps_per_s_per_core"], default=None)
    if best is not None:
        rate = best["particle_steps_per_s_per_core"]
        verdict = "reached" if rate >= TARGET_PER_CORE else "not reached"
        out.append(f"aim of {TARGET_PER_CORE:.0e} particle-steps/s per core on a batched case: "
                   f"{verdict} (best {rate / 1e6:.3f} M wall-clock per core, "
                   f"{best['particle_steps_per_cpu_s'] / 1e6:.3f} M per CPU-second, "
                   f"{best['case']} x{best['systems']})")
    if "profile" in result:
        out += ["", "per-phase profile (exclusive wall time of the wrapped functions, median of "
                f"{s['repeats']} blocks of {s['steps']} steps):",
                phases_table(result["profile"])]
        missing = sorted({n for p in result["profile"] for n in p["not_found"]})
        if missing:
            out.append(f"not found (skipped): {', '.join(missing)}")
        for cp in result["cprofile"]:
            out += ["", cprofile_text(cp)]
    return "\n".join(out)


#: Studies beside the throughput benchmark: ``refdem bench STUDY [options]`` runs
#: ``refdem.<module>.main(options)``. Each study lives in its own module.
STUDIES = {
    "precision": ("precision", "speed against error: integrator x time step x stiffness"),
    "shortcuts": ("shortcuts", "what each 'model only what a scene needs' shortcut saves and costs"),
    "lammps": ("lammps", "refdem against LAMMPS (GRANULAR, Hertz + Tsuji) on the same scene"),
}


def _run_study(name, argv) -> int:
    import importlib
    module = importlib.import_module(f"{__package__}.{STUDIES[name][0]}")
    return module.main(argv)


def main(argv=None) -> int:
    """Entry point of ``refdem bench`` and ``python -m refdem.studies.speed``.

    ``refdem bench STUDY ...`` (STUDY one of :data:`STUDIES`) runs that study instead.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in STUDIES:
        return _run_study(argv[0], argv[1:])
    return study_main(build_parser(), argv, lambda args: bench(_settings(args), profile=args.profile),
                      report, after=_write_markdown)


def _write_markdown(args, result) -> None:
    """``--markdown FILE``: the results tables (and the per-phase profile) as Markdown."""
    if not args.markdown:
        return
    path = Path(args.markdown)
    path.parent.mkdir(parents=True, exist_ok=True)
    md = [f"Measured by `refdem bench` at commit {result['git']['commit']}"
          + (" (tree with uncommitted changes)" if result["git"]["dirty"] else "")
          + f", {result['time']}.", "", results_table(result["runs"], result["ratios"])]
    if "profile" in result:
        md += ["", phases_table(result["profile"])]
    path.write_text("\n".join(md) + "\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
