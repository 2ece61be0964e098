"""Filling a cavity: random non-overlapping insertion, then settling under gravity.

1. Insertion: grain centres are drawn uniformly in the cylinder of radius
   R - r and heights [r, top - r], one at a time, each kept only if it
   overlaps no grain already placed (random sequential addition). ``top`` is
   the lid height H, raised if needed so that the grains occupy at most
   INSERTION_FRACTION of the insertion volume (a loose gas they can be
   inserted into quickly); the lid is then only put back after settling.
2. Settling: the grains fall under gravity with the scene's contact laws,
   the cavity at rest, at SETTLE_DT_FACTOR times the run's time step, with
   an added background damping of every velocity and spin at the rate
   SETTLE_DAMPING_RATE (a numerical device of the
   preparation only: the model has no rolling resistance, so a grain rolling
   on the floor would never stop), until the fastest grain is slower than
   SETTLE_SPEED and at least SETTLE_MIN_TIME has passed (past SETTLE_MAX_TIME
   the bed is not prepared: BedNotPrepared, reason "did not settle").
   Velocities are then set to zero. The settling runs in the run's own Scene
   (:func:`settling_scene`), through the one step loop.
3. The settled bed must lie below the lid: a grain whose top is above H is
   BedNotPrepared, reason "does not fit" (the grains do not fit under the lid).

Everything is deterministic for a given configuration, seed and cavity
index. Settled packings are cached as .npz files keyed by a hash of
everything they depend on (particle, contacts, R, H, count, seed, cavity
index, gravity, time step, this module's settling constants and a hash of
the source code that settling runs), in
$REFDEM_CACHE or ~/.cache/refdem; pass ``cache=False`` to skip.

The cache is never trusted blindly and never fatal:

* an entry is checked on load (:func:`packing_problem`: a readable .npz with
  one array ``pos`` of shape (n, 3), finite, every centre inside its cavity
  and every overlap, grain-grain and grain-wall, below CACHE_MAX_OVERLAP of
  r); a bad entry (truncated, garbage, of another bed) is settled afresh,
  with a RuntimeWarning naming the file and the cause, and replaced;
* entries are written by refdem.run.files.atomic_write (a unique temporary
  name, then a rename), so a reader never sees half of one and concurrent
  writers of one bed do not collide;
* a cache directory that cannot be written (read-only, a file, a full disk)
  is warned about once (RuntimeWarning) and the run goes on without saving;
  :func:`check_cache` tells before any settling.

Settling never hangs silently: a settling that would need more than
SETTLE_MAX_STEPS steps to reach SETTLE_MAX_TIME (an absurdly small time
step) is refused before it starts (a ValueError with the numbers), and the
``progress`` callback hears at least every SETTLE_REPORT_EVERY seconds of
wall time, with :func:`settling_end_estimate`; with ``progress=True`` the
settling is one progress bar on stderr (refdem.run.progress.ProgressBar) that
runs to that estimate, after one line on the logger ``refdem.run.packing``.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from refdem.model import geometry
from refdem.model.errors import BedNotPrepared, SimulationError
from refdem.model.integrate import Stepping
from refdem.run.chunked import Observer, advance
from refdem.model.neighbors import VerletList
from refdem.model.scene import scene_from_configs
from refdem.model.state import State
from refdem.run.progress import ProgressBar

log = logging.getLogger(__name__)

INSERTION_FRACTION = 0.30
INSERTION_ATTEMPTS = 2000
SETTLE_SPEED = 2e-3      # m/s
SETTLE_DAMPING_RATE = 40.0  # 1/s: velocities decay as exp(-rate t) besides the contact laws
SETTLE_DT_FACTOR = 2.0      # settling uses twice the run's time step (25 steps per contact by default)
SETTLE_MIN_TIME = 0.05   # s
SETTLE_MAX_TIME = 5.0    # s (the 320-grain bed at R = 0.029 m needs 2.25 s)
SETTLE_CHECK_EVERY = 0.005  # s
PACKING_VERSION = 1
#: Settling steps (SETTLE_MAX_TIME / the settling step) beyond which the settling is refused
#: before it starts: the default 320-grain bed needs at most 2.5e5 (SETTLE_MAX_TIME at
#: 2 x 1e-5 s), so this allows time steps 200 times finer than the rule's; below that the
#: step is absurd (a stiffness of 1e300 gives dt = 7e-123 s) and the loop would never end.
SETTLE_MAX_STEPS = 50_000_000
SETTLE_REPORT_EVERY = 2.0   # s of wall time: the progress callback hears at least this often
SETTLE_REPORT_STEPS = 20    # steps between two looks at the wall clock
#: The largest overlap (of r), grain-grain or grain-wall, of a cached bed that is accepted:
#: a settled bed at rest overlaps far less (<< 1 %: tests/test_faults_cache.py), and the
#: run's overlap guard (refdem.run.observers.MAX_OVERLAP) stops at 5 %.
CACHE_MAX_OVERLAP = 0.05


def random_insertion(n, cavity_radius, top, r, rng):
    """n non-overlapping centres (n, 3) in the cylinder of radius R - r, heights [r, top - r].

    Random sequential addition; raises ValueError if a grain cannot be
    placed after INSERTION_ATTEMPTS tries.
    """
    pos = np.empty((n, 3))
    placed = 0
    rho_max = cavity_radius - r
    min_d2 = (2.0 * r) ** 2
    while placed < n:
        # draw a batch of candidates and accept them one by one
        for _ in range(INSERTION_ATTEMPTS):
            rho = rho_max * np.sqrt(rng.uniform())
            phi = rng.uniform(0.0, 2.0 * np.pi)
            cand = np.array([rho * np.cos(phi), rng.uniform(r, top - r), rho * np.sin(phi)])
            if placed == 0:
                break
            d = pos[:placed] - cand
            if np.min(np.einsum("ij,ij->i", d, d)) >= min_d2:
                break
        else:
            raise ValueError(f"could not insert grain {placed + 1} of {n} without overlap in a "
                             f"cylinder of radius {cavity_radius:g} m and height {top:g} m")
        pos[placed] = cand
        placed += 1
    return pos


def insertion_height(n, cavity_radius, lid_height, r):
    """Height of the insertion region: H, or more so that the fraction is <= INSERTION_FRACTION."""
    grains = n * (4.0 / 3.0) * np.pi * r ** 3
    needed = grains / (INSERTION_FRACTION * np.pi * (cavity_radius - r) ** 2) + 2 * r
    return max(lid_height, needed)


_CODE_HASH = None
RUN_DIR = Path(__file__).resolve().parent
PACKAGE_DIR = RUN_DIR.parent
MODEL_DIR = PACKAGE_DIR / "model"


def code_hash() -> str:
    """Hash of the source a settled packing depends on: every module of the model
    (refdem/model/**.py, the step loop included) and the run layer's packing, so that a change
    of the code (not only of PACKING_VERSION) invalidates the cache."""
    global _CODE_HASH
    if _CODE_HASH is None:
        _CODE_HASH = source_hash(MODEL_DIR.rglob("*.py"), RUN_DIR / "packing.py")
    return _CODE_HASH


def source_hash(*sources) -> str:
    """sha256 (16 hex digits) of the bytes of the given files (paths or iterables of
    paths), in sorted order of their paths relative to the package; a missing file is
    an error (FileNotFoundError), not silently left out."""
    files = set()
    for s in sources:
        files.update([Path(s)] if isinstance(s, (str, Path)) else map(Path, s))
    h = hashlib.sha256()
    for f in sorted(files, key=lambda f: f.relative_to(PACKAGE_DIR).as_posix()):
        h.update(f.relative_to(PACKAGE_DIR).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _cache_key(config, cavity_index, dt):
    data = {
        "particle": config.to_dict()["particle"], "contacts": config.to_dict()["contacts"],
        "R": config.cavities.radius, "H": config.cavities.height,
        "n": config.particles_per_cavity, "seed": config.numerics.seed, "cavity": cavity_index,
        "gravity": config.numerics.gravity, "dt": dt, "skin": config.numerics.skin,
        "constants": [INSERTION_FRACTION, INSERTION_ATTEMPTS, SETTLE_SPEED, SETTLE_DAMPING_RATE,
                      SETTLE_DT_FACTOR,
                      SETTLE_MIN_TIME,
                      SETTLE_MAX_TIME, SETTLE_CHECK_EVERY, PACKING_VERSION],
        "code": code_hash(),
    }
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:24]


def cache_dir() -> Path:
    """The packing cache: $REFDEM_CACHE, or ~/.cache/refdem."""
    return Path(os.environ.get("REFDEM_CACHE", Path.home() / ".cache" / "refdem"))


#: Cache directories already warned about in this process (one warning each).
_WARNED_DIRS = set()


def _unusable_text(directory, cause) -> str:
    return (f"the packing cache {directory} cannot be written ({cause}): settled beds will not "
            "be saved and every run settles its beds afresh; set REFDEM_CACHE to a writable "
            "directory, or pass --no-cache")


def check_cache(cache=True) -> str | None:
    """None if the packing cache can be used (or ``cache`` is False), else a one-line
    warning naming the directory, the cause and the remedy.

    Call it before any simulation and print the text: the run then goes on without
    saving its beds (nothing is lost but time). The directory is made if it does not
    exist (as a first save would); a directory reported here is not warned about again
    by :func:`settled_packing` in this process.
    """
    if not cache:
        return None
    from refdem.run.files import OutputError, check_output_dir
    directory = cache_dir()
    try:
        check_output_dir(directory, "REFDEM_CACHE")
    except OutputError as exc:
        _WARNED_DIRS.add(str(directory))
        head = f"REFDEM_CACHE {directory}: "   # check_output_dir's "<option> <dir>: <cause>"
        text = str(exc)
        return _unusable_text(directory, text[len(head):] if text.startswith(head) else text)
    return None


def _warn_unwritable(directory, exc):
    if str(directory) in _WARNED_DIRS:
        return
    _WARNED_DIRS.add(str(directory))
    cause = (exc.strerror or type(exc).__name__) if isinstance(exc, OSError) else str(exc)
    warnings.warn(_unusable_text(directory, cause), RuntimeWarning, stacklevel=3)


def packing_problem(pos, n, cavity_radius, lid_height, r, max_overlap=CACHE_MAX_OVERLAP):
    """Why ``pos`` is not a settled bed of ``n`` grains of radius r (m) in a cavity of
    radius R and height H (m), or None: it must be a float array of shape (n, 3), finite,
    every centre inside the cavity (refdem.model.geometry.inside_cavity) and every
    overlap, grain-grain (2r - |p_i - p_j|) and grain-wall (Eqs. 7-8), at most
    ``max_overlap`` x r. Returns a short text naming the first fault found."""
    pos = np.asarray(pos)
    if pos.dtype.kind not in "fiu":
        return f"positions of dtype {pos.dtype}, not numbers"
    if pos.shape != (n, 3):
        return f"positions of shape {pos.shape}, expected ({n}, 3)"
    pos = pos.astype(float)
    if not np.all(np.isfinite(pos)):
        return f"{int(np.count_nonzero(~np.isfinite(pos).all(axis=1)))} positions not finite"
    outside = ~geometry.inside_cavity(pos, 0.0, 0.0, cavity_radius, lid_height)
    if np.any(outside):
        i = int(np.flatnonzero(outside)[0])
        return (f"grain {i} at {pos[i].round(6).tolist()} m is outside the cavity "
                f"(R = {cavity_radius:g} m, H = {lid_height:g} m)")
    tol = max_overlap * r
    side, _ = geometry.side_wall(pos, 0.0, 0.0, cavity_radius, r)
    walls = np.maximum(np.maximum(side, geometry.floor(pos, r)[0]),
                       geometry.lid(pos, lid_height, r)[0])
    if np.max(walls, initial=-np.inf) > tol:
        i = int(np.argmax(walls))
        return (f"grain {i} overlaps a wall by {walls[i] / r:.3g} r (more than "
                f"{max_overlap:g} r)")
    from scipy.spatial import cKDTree   # lazily: 0.25 s of `import refdem` otherwise
    pairs = cKDTree(pos).query_pairs(2.0 * r - tol, output_type="ndarray")
    if len(pairs):
        d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
        k = int(np.argmin(d))
        i, j = pairs[k]
        return (f"grains {i} and {j} overlap by {(2.0 * r - d[k]) / r:.3g} r (more than "
                f"{max_overlap:g} r)")
    return None


def _load_cached(path, config):
    """The cached bed at ``path``, or None (absent, or bad: then a RuntimeWarning)."""
    try:
        if not path.exists():
            return None
    except OSError:   # an unreadable cache directory: as if empty
        return None
    n, r = config.particles_per_cavity, config.particle.radius
    try:
        with np.load(path, allow_pickle=False) as data:
            if not hasattr(data, "files"):
                problem = "not an .npz archive"
            elif "pos" not in data.files:
                problem = f"no array 'pos' (it holds {sorted(data.files)})"
            else:
                pos = np.array(data["pos"])
                problem = packing_problem(pos, n, config.cavities.radius, config.cavities.height, r)
    except Exception as exc:   # truncated, not a zip, a directory, unreadable: recompute
        problem = f"unreadable: {type(exc).__name__}: {exc}"
    if problem is None:
        return pos.astype(float)
    warnings.warn(f"packing cache entry {path} is bad ({problem}); the bed is settled afresh "
                  "and the entry replaced", RuntimeWarning, stacklevel=3)
    return None


def _save_cached(path, pos):
    """Write the bed to the cache (atomically); an unwritable cache warns once and is skipped."""
    from refdem.run.files import OutputError, atomic_write
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda fh: np.savez(fh, pos=pos))
    except (OSError, OutputError) as exc:     # OutputError: a directory in the entry's place
        _warn_unwritable(path.parent, exc)


def check_settling_steps(settle_dt, cavity_index=0) -> int:
    """The most steps a settling at step ``settle_dt`` (s) can take (SETTLE_MAX_TIME /
    settle_dt); a ValueError naming the numbers if above SETTLE_MAX_STEPS (the loop would
    run for days or forever, e.g. dt = 7e-123 s from a stiffness of 1e300)."""
    if not (np.isfinite(settle_dt) and settle_dt > 0):
        raise ValueError(f"settling: the time step {settle_dt!r} s is not a positive number")
    steps = SETTLE_MAX_TIME / settle_dt
    if steps > SETTLE_MAX_STEPS:
        raise ValueError(
            f"settling cavity {cavity_index}: up to {steps:.3g} steps of {settle_dt:.3g} s "
            f"(SETTLE_DT_FACTOR {SETTLE_DT_FACTOR:g} x dt = {settle_dt / SETTLE_DT_FACTOR:.3g} s) "
            f"to reach the settling limit {SETTLE_MAX_TIME:g} s, more than {SETTLE_MAX_STEPS:.3g}: "
            "the time step is absurdly small; check the contact stiffnesses and "
            "numerics.dt / numerics.steps_per_contact")
    return int(round(steps))


def settling_scene(scene, group, top, dt):
    """The scene in which the grains of cavity ``group`` of ``scene`` settle.

    The same contact constants, one cavity (the group's radius, side-wall
    stiffness and damping) with its lid raised to ``top`` (m), at rest
    (prescribed model, amplitude 0, multiplier 1), time step ``dt`` (s).
    Derived from the run's own Scene, so that the bed settles with the laws
    it is then shaken with.
    """
    g = slice(group, group + 1)
    return scene.replace(
        cavity_radius=scene.cavity_radius[g].copy(), lid_height=np.array([float(top)]),
        group_system=np.zeros(1, np.int64), k_side=scene.k_side[g].copy(),
        c_side=scene.c_side[g].copy(),
        primary_mass=np.ones(1), primary_damping=np.zeros(1), primary_stiffness=np.zeros(1),
        amplitude=np.zeros(1), drive_angular_frequency=np.zeros(1), sin_phase=np.zeros(1, bool),
        multiplier=np.ones(1), prescribed=True, dt=float(dt))


class _SettleCheck:
    """Observer of the settling loop: background damping after every step; every
    SETTLE_CHECK_EVERY the speed check (stops the loop when the bed is at rest); every
    SETTLE_REPORT_STEPS steps a look at the wall clock, and ``report(speed, t)`` when
    SETTLE_REPORT_EVERY seconds have passed since the last report (so that a slow
    settling is heard from whatever its step; the reports do not change the bed)."""

    def __init__(self, decay, steps_per_check, report):
        self.decay, self.steps_per_check, self.report = decay, steps_per_check, report
        self.speed = float("nan")
        self.last_report = time.perf_counter()

    def clock(self, stepping):
        now = time.perf_counter()
        if now - self.last_report >= SETTLE_REPORT_EVERY:
            self.last_report = now
            state = stepping.state
            self.report(float(np.sqrt(np.max(np.einsum("ij,ij->i", state.vel, state.vel),
                                              initial=0.0))), state.t)

    def damp(self, stepping):
        s = stepping.state
        stepping.state = s.replace(vel=s.vel * self.decay, omega=s.omega * self.decay)

    def check(self, stepping):
        state = stepping.state
        self.speed = speed = float(np.sqrt(np.max(np.einsum("ij,ij->i", state.vel, state.vel))))
        if not np.isfinite(speed):
            raise SimulationError(f"settling produced NaN at t = {state.t:.4g} s; "
                                  f"dt = {stepping.scene.dt:g} s is too large for this scene")
        if state.t >= SETTLE_MIN_TIME and speed < SETTLE_SPEED:
            return True
        if state.t > SETTLE_MAX_TIME:
            raise BedNotPrepared(
                BedNotPrepared.DID_NOT_SETTLE,
                f"the bed did not settle within {SETTLE_MAX_TIME} s (max speed {speed:.3g} m/s > "
                f"{SETTLE_SPEED} m/s)")
        return False

    def observers(self):
        clock = () if self.report is None else (Observer(SETTLE_REPORT_STEPS, self.clock),)
        return (Observer(1, self.damp), Observer(self.steps_per_check, self.check)) + clock


def settling_end_estimate(t: float, speed: float) -> float:
    """When a settling bed at time ``t`` (s) whose fastest grain moves at ``speed`` (m/s)
    will be at rest, in s of simulated time: the time at which the background damping
    alone (exp(-SETTLE_DAMPING_RATE t)) would bring that grain below SETTLE_SPEED, at
    least SETTLE_MIN_TIME, at most SETTLE_MAX_TIME.

    A lower bound while grains still fall and roll (the contacts then feed them speed),
    so it grows as the bed settles: on the default bed (saeki2005(), 192 grains, at rest
    at t = 0.380 s) it says 0.22 s at t = 0.1 s, 0.28 s at 0.2 s, 0.35 s at 0.3 s and
    0.40 s at 0.35 s. For a progress bar, not for a decision."""
    if not math.isfinite(speed):
        return SETTLE_MAX_TIME
    decay = math.log(speed / SETTLE_SPEED) / SETTLE_DAMPING_RATE if speed > SETTLE_SPEED else 0.0
    return min(max(SETTLE_MIN_TIME, t + decay), SETTLE_MAX_TIME)


def settled_packing(config, cavity_index=0, dt=None, cache=True, progress=None, *, scene=None,
                    group=0):
    """Settled grain centres (n, 3) of one cavity, relative to its axis (floor at y = 0).

    Deterministic for (config, cavity_index); uses the cache unless
    ``cache=False``. ``progress``: None or False (silent), True (a line on the
    logger ``refdem.run.packing``, then a progress bar on stderr up to
    :func:`settling_end_estimate`), or a callable(message) that hears the
    start and, every SETTLE_REPORT_EVERY s of wall time, t, the largest speed and
    the estimate.
    ``scene``: the run's Scene (refdem.model.scene.scene_from_configs) and
    ``group`` the cavity's group in it; by default the scene of ``config``
    alone at ``dt`` (default config.time_step()). The grains settle in
    :func:`settling_scene` of it, through the one step loop
    (refdem.run.chunked.advance). Raises
    :class:`refdem.model.errors.BedNotPrepared` if the bed does not settle
    within SETTLE_MAX_TIME or does not fit under the lid, a ValueError
    before settling if it would need more than SETTLE_MAX_STEPS steps
    (:func:`check_settling_steps`). A bad cache entry is settled afresh and
    replaced, an unwritable cache is skipped, each with a RuntimeWarning
    (module docstring); a neighbour-list guard tripped while settling names
    the settling's time and step.
    """
    if progress is False:
        progress = None
    scene, group = _packing_scene(config, dt, scene, group)
    dt = scene.dt
    key = _cache_key(config, cavity_index, dt)
    path = cache_dir() / f"packing-{key}.npz"
    if cache:
        pos = _load_cached(path, config)
        if pos is not None:
            return pos
    n = config.particles_per_cavity
    r = config.particle.radius
    R, H = config.cavities.radius, config.cavities.height
    rng = np.random.default_rng([config.numerics.seed, cavity_index, 20050101])
    check_settling_steps(SETTLE_DT_FACTOR * dt, cavity_index)   # before anything is computed
    top = insertion_height(n, R, H, r)
    pos = random_insertion(n, R, top, r, rng)
    # settle in the cavity at rest, lid raised to the insertion height
    settle = settling_scene(scene, group, top, SETTLE_DT_FACTOR * dt)
    state = State(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(n, np.int64), np.zeros(n, np.int64))
    # always velocity Verlet: the settled bed is preparation, the same whatever integrator
    # then shakes it (so integrators are compared from one bed, and the cache key, which
    # does not name the integrator, is right)
    nl = VerletList(2 * r, config.numerics.skin * 2 * r, 4 * R + 10 * r)
    stepping = Stepping.start(state, settle, nl, "velocity_verlet")
    pos = _settle(stepping, progress, f"settling cavity {cavity_index} ({n} grains)",
                  cavity_index, dt)
    highest = float(np.max(pos[:, 1])) + r
    if highest > H:
        raise BedNotPrepared(
            BedNotPrepared.DOES_NOT_FIT,
            f"Filling: {n} particles per cavity do not fit under the lid: the settled "
            f"bed reaches y = {highest:.4g} m > H = {H:g} m")
    if cache:
        _save_cached(path, pos)
    return pos


def _packing_scene(config, dt, scene, group):
    """The (scene, group) a cavity of ``config`` settles in (:func:`settled_packing`): the
    scene of ``config`` alone at ``dt`` (group 0), or the run's, checked to hold config's
    cavity at ``group`` (a ValueError otherwise)."""
    if scene is None:
        return scene_from_configs([config], config.time_step() if dt is None else dt), 0
    if not (scene.cavity_radius[group] == config.cavities.radius
            and scene.r == config.particle.radius and scene.m == config.particle.mass
            and scene.k_pp == config.contacts.particle_particle.stiffness):
        raise ValueError(f"settled_packing: the scene's group {group} is not config's cavity "
                         f"(R = {scene.cavity_radius[group]!r} m vs {config.cavities.radius!r} m, "
                         f"r = {scene.r!r} m vs {config.particle.radius!r} m)")
    return scene, group


def _settle(stepping, progress, what, cavity_index, run_dt):
    """Step the settling (``stepping``: the grains in their :func:`settling_scene`) until the
    bed is at rest (:class:`_SettleCheck`), reporting to ``progress`` (settled_packing's);
    the settled centres (n, 3). A neighbour-list guard tripped here names the settling's
    time and step (``run_dt``: the run's step)."""
    settle = stepping.scene
    start = f"{what} at a step of {settle.dt:.3g} s, at most {SETTLE_MAX_TIME:g} s"
    bar = None
    if progress is True:
        log.info(start)
        bar = ProgressBar(SETTLE_MIN_TIME, f"{what}: ")
        report = _BarReport(bar)
    elif progress is not None:
        progress(start)
        report = _MessageReport(progress, what)
    else:
        report = None
    check = _SettleCheck(float(np.exp(-SETTLE_DAMPING_RATE * settle.dt)),
                         max(1, int(round(SETTLE_CHECK_EVERY / settle.dt))), report)
    try:
        advance(stepping, sys.maxsize, check.observers())   # until at rest, or BedNotPrepared
    except SimulationError as exc:
        if hasattr(exc, "locate"):   # the neighbour list's guard: when, and the step
            exc.locate(stepping.state.t, stepping.steps, settle.dt,
                       during=f"while settling cavity {cavity_index}", run_dt=run_dt)
        raise
    finally:
        if bar is not None:          # at rest (the bar ends at its time) or stopped: end its line
            t_end = stepping.state.t
            if check.speed < SETTLE_SPEED:
                bar.set_total(t_end)
            bar.set_note(f"max speed {check.speed:.3g} m/s")
            bar.update(t_end)
            bar.close()
    return stepping.state.pos.copy()


class _BarReport:
    """A settling's report(speed, t) to its progress bar: the bar's end at
    :func:`settling_end_estimate`, the largest speed as its note."""

    def __init__(self, bar):
        self.bar = bar

    def __call__(self, speed, t):
        self.bar.set_total(max(settling_end_estimate(t, speed), t))
        self.bar.set_note(f"max speed {speed:.3g} m/s")
        self.bar.update(t)


class _MessageReport:
    """A settling's report(speed, t) as a message to a callable(message)."""

    def __init__(self, progress, what):
        self.progress, self.what = progress, what

    def __call__(self, speed, t):
        self.progress(f"{self.what}: t = {t:.3f} s, max speed {speed:.3g} m/s, at rest by about "
                      f"t = {settling_end_estimate(t, speed):.3g} s")
