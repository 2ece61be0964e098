"""The harness every ``refdem bench`` study shares.

* the scene: :func:`damper_config`, the one builder of the studies' DamperConfigs (a
  named case of :data:`CASES` or a grain count, and saeki2005 keywords), and
  :func:`batch_frequencies`, the frequencies of a batch of systems;
* the timing core: :class:`Stepper` (a state stepped in timed blocks through
  refdem.run.chunked.advance), :class:`Run` (a timed system or batch of a case),
  :func:`time_interleaved`, :func:`step_times`, :func:`block_rates`, :func:`summarise`,
  :func:`warm_up_backends`, :func:`settle_reporter`;
* the record: :func:`machine_info`, :func:`git_info`, :func:`source_info`,
  :func:`machine_text`, :func:`source_text`, :func:`format_rate`, :func:`write_json`;
* the command: :func:`add_timing_options`, :func:`add_backends_option`,
  :func:`merge_settings`, :func:`checked_settings`, and the one ``main`` of every study:
  :func:`study_parser` builds its parser (its ``add_arguments``), :func:`main` parses,
  runs (its ``run``), prints (its ``report``) and writes (``--output``; its ``after``)
  through :func:`study_main`.

A study module (refdem.studies.registry names them) provides ``DESCRIPTION``,
``add_arguments(parser)``, ``run(args) -> result`` and ``report(result) -> str``, and
optionally ``after(args, result)`` (what it writes besides --output),
``WRITES_OUTPUT = False`` (it writes its --output file itself, as it goes) and
``FORMATTER`` (an argparse formatter class); its ``main(argv)`` is :func:`main`'s.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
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


THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                    "NUMEXPR_NUM_THREADS", "OPENBLAS_CORETYPE")



# ---------------------------------------------------------------------------
# Cases
# ---------------------------------------------------------------------------

#: The named cases of the studies: name -> keywords of refdem.model.presets.saeki2005
#: (``contact_scale``: Table 1's Hertz constants times it). Any other grain count N is
#: ``saeki2005(per_cavity=N)``.
CASES = {
    # the paper's Fig. 6 damper: lambda = 0.098 over 5 cavities, 192 grains in each
    "192": {},
    # 3 cavities of 320 grains (R = H = 0.03 m: they fit under the lid)
    "320": dict(n_cavities=3, per_cavity=320),
    # tiny: 32 grains in one cavity of R = 0.015 m, a 5x larger time step (seconds to settle)
    "q32": dict(n_cavities=1, per_cavity=32, radius=0.015, steps_per_contact=10.0),
    # a small soft bed: 3 cavities of 16 grains, R = 12 mm, contacts 10x softer
    "soft16": dict(n_cavities=3, per_cavity=16, radius=0.012, steps_per_contact=5,
                   impact_speed=2.0, contact_scale=0.1),
}


def case_keywords(case) -> dict:
    """The saeki2005 keywords of a named case (:data:`CASES`) or of a grain count per cavity
    (an int or its text); None: none (the preset's defaults). ValueError for another name."""
    if case is None:
        return {}
    if str(case) in CASES:
        return dict(CASES[str(case)])
    try:
        n = int(case)
    except ValueError:
        raise ValueError(f"unknown case {case!r}: give a grain count per cavity "
                         f"(192, 320, ...) or one of {', '.join(k for k in CASES if not k.isdigit())}"
                         ) from None
    return dict(per_cavity=n)


def damper_config(case=None, **keywords):
    """The one scene builder of the studies: refdem.model.presets.saeki2005 with the
    keywords of ``case`` (:func:`case_keywords`) overridden by ``keywords`` (saeki2005's:
    n_cavities, per_cavity, radius, frequency (Hz), amplitude (m), contacts, and any
    Numerics field: duration (s), seed, model, steps_per_contact, ...).
    ``contact_scale`` (a keyword or a case's): Table 1's contact model with every Hertz
    constant times it (refdem.model.contact.ContactModel.scaled). Returns a DamperConfig."""
    from refdem.model.presets import saeki2005, table1_contact_model
    kw = {**case_keywords(case), **keywords}
    scale = kw.pop("contact_scale", None)
    if scale is not None:
        kw["contacts"] = table1_contact_model().scaled(scale)
    cfg = saeki2005(**kw)
    if str(case) == "192" and cfg.particles_per_cavity != 192:  # pragma: no cover - the preset
        raise RuntimeError(f"saeki2005() gives {cfg.particles_per_cavity} grains per cavity, "
                           "not the 192 of Fig. 6")
    return cfg


def case_config(name: str, frequency: float = SINGLE_FREQUENCY):
    """The DamperConfig of a case name (:data:`CASES`, or a grain count per cavity) at
    ``frequency`` (Hz): :func:`damper_config`."""
    return damper_config(str(name), frequency=frequency)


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
    the step; :meth:`advance` runs refdem.run.chunked.advance, the step loop of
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

        Runs refdem.run.chunked.advance with an observer called after every step
        that sums the contacts and keeps the largest overlap, then ``observers``
        (refdem.run.chunked.Observer), all inside the timed call. The wall time is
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



def settle_reporter(log):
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
    root = Path(__file__).resolve().parents[2]   # the checkout: refdem/studies/harness.py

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


def format_rate(x):
    """A rate (1/s) as millions ("M") or thousands ("k")."""
    return f"{x / 1e6:.3f} M" if x >= 1e5 else f"{x / 1e3:.1f} k"



# ---------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------

def add_timing_options(p: argparse.ArgumentParser, defaults: dict, quick: dict) -> None:
    """--batch, --repeats, --steps, --warmup and --quick of the throughput studies
    (``refdem bench`` and ``refdem bench lammps``), their help from ``defaults`` and
    ``quick`` (the dicts :func:`checked_settings` merges the options over)."""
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


def checked_settings(args, defaults: dict, quick: dict) -> dict:
    """The run settings of a throughput study from parsed options over ``defaults`` (or
    ``quick``), checked: batch, repeats and steps >= 1, warmup >= 0, sizes >= 1, backends
    (default :func:`default_backends`) without repeats.

    Shared by ``refdem bench`` (speed) and ``refdem bench lammps`` (their own default dicts).
    """
    s = merge_settings(args, defaults, quick)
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
               after=None, args=None) -> int:
    """The tail of every study's ``main(argv)`` (:func:`main`); returns the exit status.

    Parses ``argv`` (default ``sys.argv[1:]``) with ``parser`` (unless the parsed
    ``args`` are given), then
    ``result = run(args)``. A ValueError (a bad setting) is printed as
    ``PROG: error: MESSAGE`` on stderr with status 2, a RuntimeError (a run that
    blew up, a program missing) the same way with status 1 (PROG:
    ``parser.prog``). Otherwise prints ``report(result)``, writes ``result`` to
    ``args.output`` with :func:`write_json` when that option was given (unless
    ``write_output`` is false: a study that writes its own file as it goes),
    calls ``after(args, result)`` if given, and returns 0.
    """
    if args is None:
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



# ---------------------------------------------------------------------------
# The one main of every study
# ---------------------------------------------------------------------------

def study_module(study):
    """The module of ``study``: a module, a name of refdem.studies.registry or a module name."""
    import importlib
    if not isinstance(study, str):
        return study
    from refdem.studies.registry import by_name
    entry = by_name(study, None)
    return importlib.import_module(entry.module if entry is not None else study)


def study_prog(module) -> str:
    """``refdem bench NAME``: the command of a study module (refdem.studies.registry)."""
    from refdem.studies.registry import by_module
    spec = getattr(module, "__spec__", None)   # python -m refdem.studies.NAME: __name__ is __main__
    entry = by_module(spec.name if spec is not None else module.__name__)
    return "refdem bench" if entry is None else f"refdem bench {entry.name}"


def study_parser(study, parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    """The parser of a study (:func:`study_module`): ``parser`` (a subparser of
    ``refdem bench``) or a new one named :func:`study_prog`, with the study's
    ``add_arguments``."""
    module = study_module(study)
    if parser is None:
        parser = argparse.ArgumentParser(prog=study_prog(module), description=module.DESCRIPTION,
                                         formatter_class=getattr(module, "FORMATTER",
                                                                 argparse.HelpFormatter))
    module.add_arguments(parser)
    return parser


def run_parsed(study, parser: argparse.ArgumentParser, args) -> int:
    """:func:`study_main`'s work on options already parsed by ``parser``: the study's
    ``run``, ``report`` and ``after`` (:func:`study_module`); returns the exit status."""
    module = study_module(study)
    return study_main(parser, None, module.run, module.report,
                      write_output=getattr(module, "WRITES_OUTPUT", True),
                      after=getattr(module, "after", None), args=args)


def main(study, argv=None) -> int:
    """The one ``main(argv)`` of every study (``python -m refdem.studies.NAME``): parse
    ``argv`` (default ``sys.argv[1:]``) with :func:`study_parser`, then run the study
    through :func:`study_main`; returns the exit status."""
    module = study_module(study)
    parser = study_parser(module)
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    return run_parsed(module, parser, args)
