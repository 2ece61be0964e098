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
time.perf_counter around refdem.model.integrate.advance, the one step loop
(refdem.run.simulate's), with one observer that sums the contacts and keeps
the largest overlap instead of recorders and guards. The blocks of all runs
are interleaved (block 1 of every run, then block 2, ...), so that the
batched/unbatched ratios compare runs that saw the same load on a shared
machine.

Reported per run: median, min and max time per step; particle-steps per
second (particles x steps / median block time) and per core (the code is
single-threaded NumPy: process CPU time / wall time is measured and should be
about 1); contacts per step; Verlet-list rebuilds; and per case the batched /
unbatched throughput ratio (median of the per-block ratios).

``--profile`` then runs ``--repeats`` more blocks of every run under cProfile
(nothing in the model is replaced or wrapped) and groups the own time of
each function by phase (neighbour update and rebuilds, pair geometry, walls,
contact law, scatter sums, the rest of compute_forces, integrator
bookkeeping; :data:`PHASE_OF` maps the model's functions, by module and
name, to them), and prints cProfile's top functions. cProfile adds overhead
to every call (the profiled step is slower than the timed one) and counts C
work that is no call of its own (ufuncs, np.bincount behind NumPy's
dispatcher) in the caller: the phase shares are approximate.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
import platform
import pstats
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from refdem.run.files import atomic_write_text

#: Frequencies of a batch: evenly spread over this range (Hz).
BATCH_FREQUENCIES = (7.0, 9.5)
#: Frequency of the single-system run (Hz): the paper's Fig. 6 value.
SINGLE_FREQUENCY = 8.3
#: The issue's aim for the batched cases (particle-steps per second per core).
TARGET_PER_CORE = 1.0e6

DEFAULTS = dict(cases=["192", "320"], batch=20, repeats=5, steps=500, warmup=2000, backends=None,
                sizes=None)
QUICK = dict(cases=["q32"], batch=4, repeats=2, steps=100, warmup=200, backends=None, sizes=None)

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

    ``stepping`` (refdem.model.integrate.Stepping) holds the state
    (refdem.model.state.State), the last forces (refdem.model.forces.Forces), the scene
    (refdem.model.scene.Scene), the Verlet list (refdem.model.neighbors.VerletList) and
    the step; :meth:`advance` runs refdem.model.integrate.advance, the one step loop of
    refdem. Per timed block (:meth:`timed`): ``block_wall``, its wall time (s,
    time.perf_counter), ``block_cpu``, the process's CPU time (s, time.process_time),
    ``contacts``, the active contacts summed over its steps, and ``rebuilds``, the
    Verlet-list rebuilds; ``max_overlap``: the largest overlap / r of any step so far.
    """

    label: str
    stepping: object
    block_wall: list = field(default_factory=list)
    block_cpu: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    rebuilds: list = field(default_factory=list)
    max_overlap: float = 0.0

    @classmethod
    def start(cls, label, config, state, scene, integrator=None, compute=None, backend_obj=None,
              **fields):
        """A stepper of ``state`` in ``scene``, set up as refdem.run.simulate.simulate_batch does.

        The Verlet list is ``VerletList.for_scene(scene, config.numerics.skin)``
        (cutoff 2r, skin ``numerics.skin`` x 2r, m); ``integrator`` names one of
        refdem.model.integrate.INTEGRATORS (default ``config.numerics.integrator``),
        whose ``init`` gives the first forces (refdem.model.integrate.Stepping.start).
        ``compute``, if given, is the force function of ``init`` and of every step
        instead of refdem.model.forces.compute_forces (e.g.
        ``functools.partial(compute_forces, walls=...)``). ``fields``: the further
        fields of a subclass. ``backend_obj`` (refdem.run.backend.resolve_backend; None: the
        reference) steps instead, as refdem.run.simulate does (``compute`` must then be None).
        """
        from refdem.model.forces import compute_forces
        from refdem.model.integrate import Stepping
        from refdem.model.neighbors import VerletList
        from refdem.run.backend import resolve_backend, stepping_for
        nl = VerletList.for_scene(scene, config.numerics.skin)
        integrator = config.numerics.integrator if integrator is None else integrator
        backend = resolve_backend(backend_obj)
        if backend is not None:
            if compute is not None:
                raise ValueError("Stepper.start: give compute or backend_obj, not both")
            stepping = stepping_for(backend, state, scene, nl, integrator)
        else:
            stepping = Stepping.start(state, scene, nl, integrator,
                                      compute=compute_forces if compute is None else compute)
        return cls(label, stepping, **fields)

    # the stepping's parts, as the studies read them
    @property
    def state(self):
        return self.stepping.state

    @state.setter
    def state(self, value):
        self.stepping.state = value

    @property
    def forces(self):
        return self.stepping.forces

    @forces.setter
    def forces(self, value):
        self.stepping.forces = value

    @property
    def scene(self):
        return self.stepping.scene

    @property
    def neighbors(self):
        return self.stepping.neighbors

    @property
    def step(self):
        return self.stepping.step

    @property
    def particles(self) -> int:
        return self.state.n_particles

    def advance(self, n_steps: int, observers=()) -> tuple[float, float, int, int]:
        """``n_steps`` steps; returns (wall s, CPU s, contacts summed over the steps, rebuilds).

        Runs refdem.model.integrate.advance with an observer called after every step
        that sums the contacts and keeps the largest overlap, then ``observers``
        (refdem.model.integrate.Observer), all inside the timed call. The wall time is
        time.perf_counter around the advance call.
        """
        from refdem.run.chunked import Observer, advance
        stepping = self.stepping
        nl = stepping.neighbors
        builds0 = nl.builds
        tally = [0, self.max_overlap]

        def count(stepping):
            f = stepping.forces
            tally[0] += f.n_contacts
            if f.max_overlap > tally[1]:
                tally[1] = f.max_overlap

        def count_chunk(stepping, chunk):   # a compiled backend's chunk of steps
            tally[0] += chunk.contact_steps
            if chunk.peak_overlap > tally[1]:
                tally[1] = chunk.peak_overlap

        watch = (Observer(1, count, absorb=count_chunk), *observers)
        cpu0 = time.process_time()
        t0 = time.perf_counter()
        advance(stepping, n_steps, watch)
        wall = time.perf_counter() - t0
        cpu = time.process_time() - cpu0
        self.max_overlap = tally[1]
        return wall, cpu, tally[0], nl.builds - builds0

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
    backend: str = "reference"

    @classmethod
    def of(cls, case: str, configs, state, scene, backend="reference") -> "Run":
        """The run of ``configs`` (one DamperConfig per system) from ``state`` in ``scene``,
        stepped by ``backend`` (a name of refdem.run.backend.BACKENDS or a spec)."""
        first = configs[0]
        freqs = np.array([c.excitation.frequency for c in configs])
        tag = "" if backend == "reference" else f" {backend}"
        return cls.start(f"{case} x{len(configs)}{tag}", first, state, scene, case=case,
                         systems=len(configs), frequencies=freqs,
                         grains_per_system=first.particles_per_cavity,
                         backend_obj=None if backend == "reference" else backend, backend=backend)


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


def build_run(case: str, systems: int, log=lambda msg: None, backend="reference") -> Run:
    """Settled state, scene and Verlet list of ``systems`` systems of a case, stepped by
    ``backend``."""
    from refdem.run.simulate import initial_state
    from refdem.model.scene import scene_from_configs
    configs = [case_config(case, float(f)) for f in batch_frequencies(systems)]
    scene = scene_from_configs(configs, configs[0].time_step())
    state = initial_state(configs, scene, progress=_settle_reporter(log))   # settled in this scene
    return Run.of(case, configs, state, scene, backend)


def summarise(run: Run, steps: int) -> dict:
    """Machine-readable results of a run."""
    wall = np.array(run.block_wall)
    cpu = np.array(run.block_cpu)
    rates = block_rates(wall, steps, run.particles, float(np.median(cpu / wall)))
    contacts = float(np.mean(run.contacts)) / steps
    return {
        "case": run.case, "systems": run.systems, "backend": run.backend,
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


def warm_up_backends(backends, log) -> dict:
    """Load every backend named (refdem.run.backend.resolve_backend) before timing; the
    fast backend's kernels are compiled or loaded from Numba's cache here, and the time
    is returned ({name: refdem.backends.fast.compile_report()})."""
    from refdem.run.backend import resolve_backend, warm_up
    out = {}
    for name in backends:
        rep = warm_up(resolve_backend(None if name == "reference" else name))
        if rep:
            out[name] = rep
            log(f"backend {name}: kernels ready in {rep['seconds']:.1f} s "
                f"({'from the cache' if rep['cached'] else 'compiled'})")
    return out


def backend_ratios(runs: list[dict]) -> list[dict]:
    """Throughput of each backend over the reference's, per case and system count."""
    ref = {(r["case"], r["systems"]): r for r in runs if r["backend"] == "reference"}
    out = []
    for r in runs:
        base = ref.get((r["case"], r["systems"]))
        if r["backend"] != "reference" and base is not None:
            out.append({"case": r["case"], "systems": r["systems"], "backend": r["backend"],
                        "over_reference_wall": r["particle_steps_per_s"] / base["particle_steps_per_s"],
                        "over_reference_per_cpu_s": r["particle_steps_per_cpu_s"]
                        / base["particle_steps_per_cpu_s"]})
    return out


def ratio(single: Run, batch: Run) -> dict:
    """Batched / unbatched throughput, per block (paired) and of the medians."""
    paired = [(batch.particles / wb) / (single.particles / ws)
              for wb, ws in zip(batch.block_wall, single.block_wall)]
    of_medians = ((batch.particles / np.median(batch.block_wall))
                  / (single.particles / np.median(single.block_wall)))
    return {"case": single.case, "systems": batch.systems, "backend": single.backend,
            "throughput_ratio": float(np.median(paired)),
            "throughput_ratio_of_medians": float(of_medians),
            "throughput_ratio_per_block": [float(p) for p in paired]}


# ---------------------------------------------------------------------------
# Profile
# ---------------------------------------------------------------------------

PHASE_PAIRS = "pair geometry"
PHASE_KINEMATICS = "contact kinematics (overlap rate, slip)"
PHASE_WALLS = "walls"
PHASE_LAW = "contact law"
PHASE_BINCOUNT = "scatter sums (sum_per_particle)"
PHASE_FORCES = ("forces: the rest of compute_forces (pair distances, gathers, concatenation, "
                "assembly, per-system bincounts, energies)")
PHASE_STEP = "integrator bookkeeping (Verlet kicks, State, relative positions)"
PHASE_UPDATE = "neighbour check (Verlet list update)"
PHASE_BUILD = "neighbour rebuild (cKDTree)"

#: Phase of the model's functions, by the module and name of their code. The
#: profile (:func:`profile_phases`) runs the steps under cProfile and gives each
#: function's own time to its phase here; a function not listed here (a NumPy or
#: SciPy function, a builtin, a helper of the model such as ``take`` or ``dot``)
#: gives its own time to the phase of its callers, split by the time spent under
#: each caller. A listed name that the model no longer defines is reported as
#: ``not_found``, so the table follows refactorings of the model.
PHASE_OF = {
    ("refdem.model.geometry", "pair_geometry"): PHASE_PAIRS,
    ("refdem.model.geometry", "pair_overlap"): PHASE_PAIRS,
    ("refdem.model.geometry", "contact_kinematics"): PHASE_KINEMATICS,
    ("refdem.model.geometry", "wall_contacts"): PHASE_WALLS,
    ("refdem.model.geometry", "side_wall"): PHASE_WALLS,
    ("refdem.model.geometry", "floor"): PHASE_WALLS,
    ("refdem.model.geometry", "lid"): PHASE_WALLS,
    ("refdem.model.geometry", "wall_relative_motion"): PHASE_WALLS,
    ("refdem.model.scene", "side_wall_kind"): PHASE_WALLS,
    ("refdem.model.contact.laws", "contact_forces"): PHASE_LAW,
    ("refdem.model.contact.laws", "normal_force"): PHASE_LAW,
    ("refdem.model.contact.laws", "friction_force"): PHASE_LAW,
    ("refdem.model.contact.laws", "contact_torque"): PHASE_LAW,
    ("refdem.model.contact.laws", "sum_per_particle"): PHASE_BINCOUNT,
    ("refdem.model.contact.laws", "elastic_energy"): PHASE_FORCES,
    ("refdem.model.geometry", "concatenate_geometry"): PHASE_FORCES,
    ("refdem.model.forces", "compute_forces"): PHASE_FORCES,
    ("refdem.model.neighbors", "VerletList.update"): PHASE_UPDATE,
    ("refdem.model.neighbors", "VerletList.build"): PHASE_BUILD,
}
#: Phase of every other function of a module (integrate: the step loop, the
#: integrators' kicks and accelerations).
MODULE_PHASE = {"refdem.model.integrate": PHASE_STEP}
#: Modules whose functions (and what they call) are left out of the phases: the
#: harness's own per-step tally (Stepper.advance's observer) runs inside the
#: profiled loop but is no part of the step.
EXCLUDED_MODULES = ("refdem.studies.speed",)


def _profile_modules() -> dict:
    """{resolved source path: module name} of the modules the phase tables name."""
    import importlib
    names = {m for m, _ in PHASE_OF} | set(MODULE_PHASE) | set(EXCLUDED_MODULES)
    return {Path(importlib.import_module(m).__file__).resolve(): m for m in names}


def phases_not_found() -> list[str]:
    """The entries of :data:`PHASE_OF` the model does not define (renamed or removed)."""
    import importlib
    missing = []
    for module, name in PHASE_OF:
        obj = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part, None)
        if not callable(obj):
            missing.append(f"{module}.{name}")
    return missing


_EXCLUDED = object()


def phase_times(stats: dict, modules: dict | None = None) -> dict:
    """Own time (s) per phase from cProfile's statistics (``pstats.Stats(...).stats``).

    A function whose code is in a module of :data:`PHASE_OF` under a listed name
    (``name`` or ``Class.name``) counts its own time in that phase, one of a
    :data:`MODULE_PHASE` module in that module's phase; any other function's own
    time goes to the phases of its callers, each caller's share in proportion to
    the cumulative time spent under it (cProfile keeps one level of callers, so
    for a helper called from several phases through another helper the split is
    an estimate). Functions of :data:`EXCLUDED_MODULES`, what only they call, and
    functions reached from no phase are left out.
    """
    modules = _profile_modules() if modules is None else modules
    resolved = {}

    def direct(func):
        filename, _, name = func
        if filename == "~" or filename.startswith("<"):
            return None
        if filename not in resolved:
            resolved[filename] = modules.get(Path(filename).resolve())
        module = resolved[filename]
        if module is None:
            return None
        if module in EXCLUDED_MODULES:
            return _EXCLUDED
        short = name.rsplit(".", 1)[-1]
        for key in ((module, name), (module, short)):
            if key in PHASE_OF:
                return PHASE_OF[key]
        for (mod, listed), phase in PHASE_OF.items():
            if mod == module and listed.rsplit(".", 1)[-1] == short:
                return phase   # co_name (Python 3.11) holds only the method's name
        return MODULE_PHASE.get(module)

    shares: dict = {}

    def share(func, active):
        """{phase: fraction} of a function's time: its own phase, or its callers'."""
        if func in shares:
            return shares[func]
        phase = direct(func)
        if phase is _EXCLUDED:
            out = {}
        elif phase is not None:
            out = {phase: 1.0}
        elif func in active or func not in stats:
            return {}                      # recursion: left to the outer call
        else:
            callers = stats[func][4]
            total = sum(edge[3] for edge in callers.values())
            out = {}
            active.add(func)
            for caller, edge in callers.items():
                w = edge[3] / total if total > 0 else 1.0 / len(callers)
                for ph, f in share(caller, active).items():
                    out[ph] = out.get(ph, 0.0) + w * f
            active.discard(func)
        shares[func] = out
        return out

    phases: dict = {}
    for func, (_cc, _nc, tt, _ct, callers) in stats.items():
        phase = direct(func)
        if phase is _EXCLUDED:
            continue
        if phase is not None:
            phases[phase] = phases.get(phase, 0.0) + tt
            continue
        for caller, edge in callers.items():   # edge: (calls, primitive calls, own s, cum. s)
            for ph, f in share(caller, set()).items():
                phases[ph] = phases.get(ph, 0.0) + edge[2] * f
    return phases


def _profiled_blocks(run: Stepper, steps: int, repeats: int):
    """``repeats`` blocks of ``steps`` steps of ``run``, each under its own cProfile:
    [(wall s of the block, its pstats.Stats)]. Nothing is replaced or wrapped."""
    blocks = []
    for _ in range(repeats):
        prof = cProfile.Profile()
        wall = prof.runcall(run.advance, steps)[0]
        blocks.append((wall, pstats.Stats(prof)))
    return blocks


def profile_phases(run: Stepper, steps: int, repeats: int = 1, blocks=None) -> dict:
    """Per-phase time per step (s) of a run under cProfile (:func:`phase_times`): of the
    block of median wall time (the lower of the two middle ones for an even count) among
    ``repeats`` blocks of ``steps`` steps (a shared machine is noisy), so that the
    phases add up to at most that block's step.

    cProfile adds its own overhead to every Python and builtin call (tens of per
    cent of a step made of a few hundred NumPy calls), and C work not seen as a
    call (ufuncs, np.bincount's C code behind NumPy's dispatcher) counts in its
    caller's own time: the phase shares are approximate, the step time
    ``time_per_step_s`` is that of the profiled steps (inflated by cProfile).
    ``blocks``: the output of :func:`_profiled_blocks` to read instead of profiling.
    """
    blocks = _profiled_blocks(run, steps, repeats) if blocks is None else blocks
    wall, stats = sorted(blocks, key=lambda b: b[0])[(len(blocks) - 1) // 2]
    phases = {k: v / steps for k, v in phase_times(stats.stats).items()}
    phases = dict(sorted(phases.items(), key=lambda kv: -kv[1]))
    return {"label": run.label, "particles": run.particles, "steps": steps, "blocks": len(blocks),
            "method": "cProfile own times per function, grouped by phase (approximate shares), "
                      "of the block of median wall time",
            "time_per_step_s": wall / steps, "block_times_s": [w for w, _ in blocks],
            "phases_s_per_step": phases, "not_found": phases_not_found()}


def profile_cprofile(run: Stepper, steps: int, top: int = 15, blocks=None) -> dict:
    """cProfile of ``steps`` steps (or of the profiled ``blocks``, summed): the ``top``
    functions by own time."""
    blocks = _profiled_blocks(run, steps, 1) if blocks is None else blocks
    summed: dict = {}
    for _, st in blocks:
        for func, (_cc, nc, tt, ct, _callers) in st.stats.items():
            prev = summed.get(func, (0, 0.0, 0.0))
            summed[func] = (prev[0] + nc, prev[1] + tt, prev[2] + ct)
    n = steps * len(blocks)
    rows = []
    for (filename, line, func), (nc, tt, ct) in summed.items():
        where = func if filename == "~" else f"{Path(filename).name}:{line}({func})"
        rows.append({"function": where, "calls_per_step": nc / n,
                     "own_s_per_step": tt / n, "cumulative_s_per_step": ct / n})
    rows.sort(key=lambda row: -row["own_s_per_step"])
    total = sum(row["own_s_per_step"] for row in rows)
    return {"label": run.label, "steps": n, "profiled_s_per_step": total, "top": rows[:top]}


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
    root = Path(__file__).resolve().parents[2]   # the checkout: refdem/studies/speed.py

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
    by_case = {(r["case"], r["systems"], r.get("backend", "reference")): r for r in ratios}
    head = ("| case | backend | systems | particles | contacts/step | ms/step median | min | max "
            "| particle-steps/s | per core | CPU/wall | per CPU-s | rebuilds | batched/unbatched |")
    lines = [head, "|" + "---|" * 14]
    for r in runs:
        t = r["time_per_step_s"]
        b = r.get("backend", "reference")
        rat = by_case.get((r["case"], r["systems"], b))
        lines.append(
            f"| {r['case']} | {b} | {r['systems']} | {r['particles']} | {r['contacts_per_step']:.0f} "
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
    lines.append("| whole step (median block, under cProfile) | "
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


def default_backends() -> list[str]:
    """The reference, and the fast backend when Numba is installed."""
    import importlib.util
    return ["reference"] + (["fast"] if importlib.util.find_spec("numba") else [])


def add_backends_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--backends", nargs="+", metavar="NAME",
                   help="backends to time side by side in one run: reference, fast, "
                        "MODULE:ATTRIBUTE (default: " + " ".join(default_backends()) + ")")
    p.add_argument("--backend", dest="backends", action="store", type=lambda v: [v],
                   help="one backend (as --backends NAME)")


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
    add_backends_option(p)
    p.add_argument("--sizes", type=int, nargs="+", metavar="S",
                   help="also time these numbers of systems (the time per step against the particle "
                        "count: e.g. --cases 320 --sizes 2 5 10 20 gives 320 to 6400 particles)")
    p.add_argument("--profile", action="store_true",
                   help="also profile the step per phase, and print cProfile's top functions")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")
    p.add_argument("--markdown", metavar="FILE.md", help="write the results tables as Markdown")
    return p


def write_json(path, result) -> Path:
    """Write a study's result as indented JSON (the parent directory is created)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(result, indent=2) + "\n")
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
    if "backends" in s:
        s["backends"] = list(dict.fromkeys(s["backends"] or default_backends()))
    for size in s.get("sizes") or ():
        if size < 1:
            raise ValueError(f"--sizes {size} is out of range: must be >= 1")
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
        check_study_outputs(args)   # before the work: a study may run for an hour
        result = run(args)
    except ValueError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    except RuntimeError as exc:
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\n{parser.prog}: interrupted", file=sys.stderr)
        return 130
    print(report(result))
    try:
        if write_output and getattr(args, "output", None):
            write_json(args.output, result)
        if after is not None:
            after(args, result)
    except OSError as exc:
        print(f"{parser.prog}: error: could not write the results ({exc})", file=sys.stderr)
        return 1
    return 0


#: Options of the studies that name a file they write, and those that name a directory.
OUTPUT_FILES, OUTPUT_DIRS = ("output", "markdown"), ("out", "plots", "workdir")


def check_study_outputs(args) -> None:
    """refdem.run.files.OutputError (a ValueError) if a file or directory option of a study
    (OUTPUT_FILES, OUTPUT_DIRS) names a place that cannot be written."""
    from refdem.run.files import check_output_dir, check_output_file
    for name in OUTPUT_FILES:
        if getattr(args, name, None):
            check_output_file(getattr(args, name), f"--{name}")
    for name in OUTPUT_DIRS:
        if getattr(args, name, None):
            check_output_dir(getattr(args, name), f"--{name}")


def bench(settings: dict, profile: bool = False, log=None) -> dict:
    """Run the benchmark; returns the results as a JSON-serialisable dict."""
    log = log or log_stderr
    for case in settings["cases"]:
        case_config(case)  # bad names and impossible fillings fail before any settling
    source = source_info()
    runs: list[Run] = []
    backends = settings.get("backends", ["reference"])
    compile_info = warm_up_backends(backends, log)
    for case in settings["cases"]:
        for systems in sorted(set(settings.get("sizes") or ()) | {1, settings["batch"]}):
            log(f"preparing {case} grains x {systems} system(s)")
            first = build_run(case, systems, log, backends[0])
            configs = [case_config(case, float(f)) for f in first.frequencies]
            start = first.state            # every backend starts from the same settled bed
            for backend in backends:
                run = first if backend == backends[0] else Run.of(
                    case, configs, start, first.scene, backend)
                t0 = time.perf_counter()
                run.warmup_rebuilds = run.advance(settings["warmup"])[3]
                run.check()
                log(f"  {run.label}: {run.particles} particles, warm-up {settings['warmup']} steps "
                    f"({settings['warmup'] * run.scene.dt * 1e3:.2f} ms shaking) in "
                    f"{time.perf_counter() - t0:.1f} s")
                runs.append(run)
    steps = settings["steps"]
    time_interleaved(runs, settings["repeats"], steps, log)
    for run in runs:
        run.check()
    ratios = []
    for case in settings["cases"]:
        for backend in backends:
            pair = sorted((r for r in runs if r.case == case and r.backend == backend),
                          key=lambda r: r.systems)
            for batched in pair[1:]:           # every batch size against 1 system
                ratios.append(ratio(pair[0], batched))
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
        "backend_ratios": backend_ratios([summarise(r, steps) for r in runs]),
        "compile": compile_info,
    }
    if profile:
        log("profiling (cProfile)")
        result["profile"], result["cprofile"] = [], []
        for run in (r for r in runs if r.backend == "reference"):   # compiled code has no phases
            blocks = _profiled_blocks(run, steps, settings["repeats"])
            result["profile"].append(profile_phases(run, steps, blocks=blocks))
            if run.case == settings["cases"][0]:
                result["cprofile"].append(profile_cprofile(run, steps, blocks=blocks))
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
    for b in result.get("backend_ratios", []):
        out.append(f"{b['backend']} / reference, {b['case']} x{b['systems']}: "
                   f"{b['over_reference_wall']:.1f} x the throughput (wall), "
                   f"{b['over_reference_per_cpu_s']:.1f} x per CPU-second")
    for name, c in result.get("compile", {}).items():
        out.append(f"backend {name}: kernels {'loaded from the cache' if c['cached'] else 'compiled'} "
                   f"in {c['seconds']:.1f} s (not in the timings)")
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
        out += ["", "per-phase profile (cProfile's own time of each function, grouped by phase; "
                "cProfile's overhead inflates the step and the shares are approximate; the block "
                f"of median time of {s['repeats']} blocks of {s['steps']} steps):",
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
    "agreement": ("agreement", "a backend's long-run statistics against the reference's "
                  "(rms over seeds, ledger, decorrelation)"),
    "stationarity": ("stationarity", "the steady-state test against long runs (false "
                     "acceptances, the envelope rule, run until steady)"),
    "stepped": ("stepped", "stepped-sine starts (from the neighbouring frequency's steady "
                "state) against starts from rest: transient saved, rms agreement, hysteresis"),
    "times": ("times", "the times README.md and the help texts quote, measured (each "
              "command in a fresh process, cold and warm packing cache)"),
    "notebooks": ("notebooks", "execute the tutorials (tutorials/*.ipynb) and write them back "
                  "with their outputs; --check compares with the committed outputs"),
    "chatter": ("chatter", "does friction alternate from step to step in multi-contact grains, "
                "and does the ledger book the friction the scheme dissipated (per ramp factor)"),
    "mutants": ("mutants", "the physics mutants (signs, exponents, factors, conventions), each "
                "applied to a copy and killed by an independent physics test"),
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
    atomic_write_text(path, "\n".join(md) + "\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
