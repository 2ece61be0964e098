"""``refdem bench shortcuts``: what each "model only what a scene needs" shortcut saves and costs.

Usage::

    refdem bench shortcuts [--quick] [--output FILE.json] [--repeats R] [--block B]
                           [--warmup-periods P] [--window-periods W] [--amplitude A]

For each shortcut one run measures, on settled and shaken beds, the speed
gain (median time per step without the shortcut / with it, from
interleaved timed blocks, so both saw the same load of a shared machine)
and its error, with the noise beside it (seed-to-seed spread over
independent packings, or the paired spread), so that one sees whether the
error is significant.

The scene: the case's damper (default ``192``: the paper's Fig. 6 damper,
5 cavities of 192 grains, Table 1 contacts) in the prescribed model, the
cavities following x = A cos(wt) with A = 10 mm at 8.3 Hz, about the
motion of the primary system at its resonance peak (2.8 g). N_U systems
are batched, system k starting from the settled packing of cavity k (so
N_U independent beds). They are shaken for ``--warmup-periods`` (0.5) and
then for the ``--window-periods`` (1.0) error window, over which are
measured, per system: the mean power the drive puts into the grains,
P = <-F v> (W; in steady state the power the grains dissipate, times N_U)
and the rms of the force F of the grains on the primary (N, Eq. 3, times
N_U). From the shaken state, the speed of each variant is then timed over
``--repeats`` interleaved blocks of ``--block`` steps.

Shortcuts (refdem/model/forces.py, refdem/model/contact/laws.py):

* ``mu0``: with mu = 0 compute_forces evaluates the normal law only: no
  spin gathers, no slip velocity (cross product), no m_t gather, no
  friction, no torque scatter sums (contact_forces returns zeros). Without:
  mu = 1e-30, which runs the friction path with forces 30 orders below the
  normal ones. Error: the difference of the trajectories (should be 0 to
  round-off). The mu = 0 runs start from the shaken bed with its spins set
  to 0.
* ``lid``: the lid is evaluated only for grains within r of it
  (y > H - r). Without: the lid geometry for every grain, keeping overlap
  > 0 (the same contacts; :func:`walls_lid_all`). Also timed: the candidate
  ``lid-skip`` (:func:`walls_lid_skip`), which skips even that test when the
  highest grain is below min(H) - r (one max instead of a gather, a compare
  and a flatnonzero); not in forces.py, measured here to decide whether it
  is worth having. Error: trajectory difference (0: the same contacts in the
  same order).
* ``side``: the side wall's square root only for grains within r of it.
  Without: for every grain (:func:`walls_side_all`).
* ``reduced``: the reduced model (one cavity, force times N_U, Eq. 3)
  against the full model (every cavity), N_U times fewer grains. Speed:
  one reduced system against one full system of the same N_U packings.
  Error: in the prescribed model the full model's force is exactly the
  mean of the N_U reduced systems' forces (checked to round-off on the
  timed blocks), so the reduced model's error is the deviation of one bed
  times N_U from it: no bias in the mean power (its spread over packings
  is the error), but the rms force of one bed times N_U is larger than
  that of N_U independent beds (a bias, measured).
* ``flat``: the flat-wall Hertz constant (Eq. 10) for the side wall instead
  of zeta(R) of Eq. (11) (ContactModel.cylinder_stiffness = "flat"). The
  step does the same work either way (the constant is computed once per
  scene), so the speed gain is the time step's (the rule's dt is set by
  the stiffest contact) and the setup time of zeta(R). Error: the paired
  difference flat - exact of P and F_rms over the same packings, against
  the seed-to-seed spread.

The wall variants are functions of this module with the signature of
refdem.model.geometry.wall_contacts, composed of the model's own geometry
(refdem.model.geometry.side_wall, floor, lid; refdem.model.scene.side_wall_kind):
only which grains they evaluate differs. Each run's force function is
``functools.partial(compute_forces, walls=...)`` (the production runs' with
refdem.model.geometry.wall_contacts itself, so that every variant is called the
same way), given to the stepper; nothing in the model is replaced.

``--quick``: a tiny variant for the tests (2 cavities of 32 grains,
R = 0.015 m, 10 steps per contact, a few hundred steps).
"""

from __future__ import annotations

import functools
import math
import sys
import time
from dataclasses import dataclass, field, replace

import numpy as np

from refdem.model import geometry
from refdem.model._validate import check_int, check_range
from refdem.model.forces import compute_forces
from refdem.model.geometry import wall_contacts, WallContacts
from refdem.model.vectors import take
from refdem.run.chunked import Observer
from refdem.model.scene import ContactKind, side_wall_kind
from refdem.studies import harness
from refdem.studies.harness import (Stepper, damper_config, log_stderr, machine_info, machine_text,
                                    merge_settings, settle_reporter, source_info, source_text,
                                    time_interleaved)

#: Friction coefficient standing in for mu = 0 with the friction path run.
TINY_MU = 1e-30

DEFAULTS = dict(case="192", amplitude=0.010, frequency=8.3, warmup_periods=0.5,
                window_periods=1.0, warmup_steps=None, window_steps=None, block=500, repeats=5)
QUICK = dict(case="quick", amplitude=0.005, frequency=8.3, warmup_periods=None,
             window_periods=None, warmup_steps=200, window_steps=200, block=50, repeats=2)


def study_config(case: str, frequency: float, amplitude: float, **contact_changes):
    """The DamperConfig of the study: ``case`` (bench case name, or "quick") in the prescribed
    model at (frequency, amplitude), contacts changed by ``contact_changes``."""
    if case == "quick":   # the tiny case of refdem bench (q32) in 2 cavities
        cfg = damper_config("q32", n_cavities=2, frequency=frequency)
    else:
        cfg = damper_config(case, frequency=frequency)
    cfg = cfg.replace(**{"numerics.model": "prescribed", "excitation.amplitude": amplitude})
    if contact_changes:
        cfg = cfg.replace(contacts=cfg.contacts.with_(**contact_changes))
    return cfg


def with_friction(cfg, mu):
    return cfg.replace(contacts=cfg.contacts.scaled(friction=mu))


# ---------------------------------------------------------------------------
# Runs
# ---------------------------------------------------------------------------

@dataclass(kw_only=True)
class Runner(Stepper):
    """A refdem.studies.harness.Stepper with per-system statistics.

    ``force_factor``: the statistics use primary_force x this (N_U: the reduced
    model's force on the primary, Eq. 3); ``sums``: the statistics' running sums
    (:meth:`stats`). The wall evaluation is part of the stepping's force function
    (:func:`make_runner`).
    """

    force_factor: float = 1.0
    sums: dict = field(default_factory=dict)

    def advance(self, n_steps, stats=False):
        """n_steps steps, as refdem.studies.harness.Stepper.advance (returns wall s, CPU s, contacts,
        rebuilds). With ``stats``, an observer accumulates per system sum F^2 (N^2) and
        sum -F v (W) of the force F = primary_force x force_factor, and of the
        system-mean force (the full model's when force_factor = N_U = systems). Raises
        RuntimeError if the state is no longer finite."""
        if stats:
            S = self.state.n_systems
            for key in ("F2", "P", "Fm", "Fm2", "Pm"):
                self.sums.setdefault(key, np.zeros(S if key in ("F2", "P") else 1))
            self.sums.setdefault("n", 0)
        out = super().advance(n_steps, (Observer(1, self._accumulate),) if stats else ())
        self.check_finite()
        return out

    def _accumulate(self, stepping):
        s = self.sums
        state, forces = stepping.state, stepping.forces
        F = forces.primary_force * self.force_factor
        s["F2"] += F * F
        s["P"] -= F * state.v
        fm = F.mean()
        s["Fm"] += fm
        s["Fm2"] += fm * fm
        # the full model's power: its force (the system mean) on cavity 0's motion
        s["Pm"] -= fm * state.v[0]
        s["n"] += 1

    def stats(self):
        """Per system mean power (W) and rms force (N), and the full model's, over the stats steps."""
        s = self.sums
        n = s["n"]
        return {"mean_power_w": (s["P"] / n).tolist(), "rms_force_n": np.sqrt(s["F2"] / n).tolist(),
                "full_model_rms_force_n": float(np.sqrt(s["Fm2"][0] / n)),
                "full_model_mean_power_w": float(s["Pm"][0] / n), "steps": n}


def packings(cfg, dt, count, log):
    """Settled packings of cavities 0..count-1 of ``cfg`` (cached by refdem.run.packing)."""
    from refdem.run.packing import settled_packing
    report = settle_reporter(log)
    return [settled_packing(cfg, cavity_index=k, dt=dt, progress=report) for k in range(count)]


def make_runner(label, configs, pos_list, walls=wall_contacts, state=None, scene=None):
    """A Runner of ``configs`` (one config per system) starting from packings ``pos_list``
    (one per system), or from a given ``state`` (and ``scene``, default from the configs).

    ``walls``: the wall evaluation (default the model's refdem.model.geometry.wall_contacts,
    or a variant of this module); the runner steps with
    ``functools.partial(compute_forces, walls=walls)``."""
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    from refdem.run.simulate import prescribed_start
    dt = configs[0].time_step()
    scene = scene_from_configs(configs, dt) if scene is None else scene
    if state is None:
        pos = np.concatenate(pos_list)
        sizes = [len(p) for p in pos_list]
        group = np.repeat(np.arange(len(pos_list)), sizes).astype(np.int64)
        system = group.copy()
        S = len(pos_list)
        at_rest = State(0.0, pos, np.zeros_like(pos), np.zeros_like(pos), np.zeros(S),
                        np.zeros(S), system, group)
        state = prescribed_start(at_rest, scene)   # the cavities start on their trajectory
    return Runner.start(label, configs[0], state, scene,
                        compute=functools.partial(compute_forces, walls=walls))


def as_full(state):
    """The same grains as one full-model system (group k = the reduced system k)."""
    return state.replace(system=np.zeros_like(state.system), x=state.x[:1].copy(),
                         v=state.v[:1].copy())


def system_state(state, k):
    """System k of a batch alone."""
    sel = state.system == k
    return state.replace(pos=state.pos[sel].copy(), vel=state.vel[sel].copy(),
                         omega=state.omega[sel].copy(), x=state.x[k:k + 1].copy(),
                         v=state.v[k:k + 1].copy(), system=np.zeros(np.count_nonzero(sel), np.int64),
                         group=np.zeros(np.count_nonzero(sel), np.int64))


# ---------------------------------------------------------------------------
# Wall variants: refdem.model.geometry.wall_contacts without its filters
# ---------------------------------------------------------------------------

def _side(state, scene, every):
    """Side-wall contacts (Eq. 8, refdem.model.geometry.side_wall): of the grains within r
    of it (the model's filter) or, with ``every``, of every grain; those with overlap > 0."""
    pos, r, g = state.pos, scene.r, state.group
    axis_x = take(state.x, state.system)
    R = take(scene.cavity_radius, g)
    if every:
        near = np.arange(len(pos))
    else:
        dx = pos[:, 0] - axis_x
        dz = pos[:, 2]
        near = np.flatnonzero(dx * dx + dz * dz > (R - r) ** 2)
    if not len(near):
        return None
    ov, nrm = geometry.side_wall(take(pos, near), take(axis_x, near), 0.0, take(R, near), r)
    hit = ov > 0.0
    idx = near[hit]
    return idx, ov[hit], nrm[hit], side_wall_kind(take(g, idx))


def _floor(state, scene):
    """Floor contacts (Eq. 7, refdem.model.geometry.floor) of the grains with y < r."""
    idx = np.flatnonzero(state.pos[:, 1] < scene.r)
    if not len(idx):
        return None
    ov, nrm = geometry.floor(take(state.pos, idx), scene.r)
    return idx, ov, nrm, np.full(len(idx), ContactKind.FLAT_WALL, np.int64)


def _lid_near(state, scene):
    """Lid contacts (Eq. 7, refdem.model.geometry.lid) of the grains with y > H - r (the model's filter)."""
    H = take(scene.lid_height, state.group)
    idx = np.flatnonzero(state.pos[:, 1] > H - scene.r)
    if not len(idx):
        return None
    ov, nrm = geometry.lid(take(state.pos, idx), take(H, idx), scene.r)
    return idx, ov, nrm, np.full(len(idx), ContactKind.FLAT_WALL, np.int64)


def _lid_every(state, scene):
    """Lid contacts with the lid evaluated for every grain, those with overlap > 0 kept."""
    ov, nrm = geometry.lid(state.pos, take(scene.lid_height, state.group), scene.r)
    idx = np.flatnonzero(ov > 0.0)
    if not len(idx):
        return None
    return idx, ov[idx], nrm[idx], np.full(len(idx), ContactKind.FLAT_WALL, np.int64)


def _contacts(*parts) -> WallContacts:
    """The parts (side wall, floor, lid; None when empty) as one WallContacts, in that order."""
    parts = [p for p in parts if p is not None]
    if not parts:
        return WallContacts(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)),
                            np.zeros(0, np.int64))
    return WallContacts(*(np.concatenate([np.asarray(p[k]) for p in parts]) for k in range(4)))


def walls_side_all(state, scene) -> WallContacts:
    """refdem.model.geometry.wall_contacts with the side wall evaluated for every grain
    (without its "within r of the side wall" filter): the same contacts, in the same order."""
    return _contacts(_side(state, scene, every=True), _floor(state, scene), _lid_near(state, scene))


def walls_lid_all(state, scene) -> WallContacts:
    """refdem.model.geometry.wall_contacts with the lid evaluated for every grain (without its
    "y > H - r" filter), overlap > 0 kept: the same contacts, in the same order."""
    return _contacts(_side(state, scene, every=False), _floor(state, scene), _lid_every(state, scene))


def walls_lid_skip(state, scene) -> WallContacts:
    """refdem.model.geometry.wall_contacts that skips even the lid's per-grain test when the
    highest grain is below min(H) - r (then no grain can reach any lid): the same contacts,
    in the same order. The candidate shortcut, not in the model."""
    reach = float(np.max(state.pos[:, 1], initial=-np.inf)) > float(np.min(scene.lid_height)) - scene.r
    return _contacts(_side(state, scene, every=False), _floor(state, scene),
                     _lid_near(state, scene) if reach else None)


#: The variants by the name of the run that uses them.
WALL_VARIANTS = {"side-all": walls_side_all, "lid-all": walls_lid_all, "lid-skip": walls_lid_skip}


# ---------------------------------------------------------------------------
# Statistics
# ---------------------------------------------------------------------------

def speed(with_: Runner, without: Runner) -> dict:
    """Median time per step of each and the gain (without / with; > 1: the shortcut saves)."""
    a = np.array(with_.block_wall)
    b = np.array(without.block_wall)
    return {"with": with_.label, "without": without.label,
            "median_step_with_s": float(np.median(a)), "median_step_without_s": float(np.median(b)),
            "gain": float(np.median(b) / np.median(a)),
            "gain_paired_median": float(np.median(b / a)),
            "gain_paired_min_max": [float(np.min(b / a)), float(np.max(b / a))]}


def trajectory_difference(a: Runner, b: Runner) -> dict:
    """Largest position difference (/ r) and relative force difference of two runs."""
    r = a.scene.r
    dpos = float(np.max(np.abs(a.state.pos - b.state.pos), initial=0.0)) / r
    fa, fb = a.forces.primary_force, b.forces.primary_force
    scale = float(np.max(np.abs(fa), initial=0.0)) or 1.0
    return {"max_position_difference_over_r": dpos,
            "primary_force_difference_relative": float(np.max(np.abs(fa - fb))) / scale}


def spread(values) -> dict:
    v = np.asarray(values, float)
    mean = float(v.mean())
    sd = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return {"mean": mean, "sd_over_packings": sd, "sd_relative": sd / abs(mean) if mean else float("nan"),
            "stderr_of_mean": sd / math.sqrt(len(v))}


def paired(a, b) -> dict:
    """Relative paired difference (b - a)/mean(a): its mean, its standard error, significance."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = (b - a) / abs(a.mean())
    se = float(d.std(ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("nan")
    return {"relative_difference_mean": float(d.mean()), "relative_difference_stderr": se,
            "per_packing": d.tolist(),
            "significant_2se": bool(abs(d.mean()) > 2 * se) if math.isfinite(se) else None}


# ---------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------

def study(settings: dict, log=None) -> dict:
    log = log or log_stderr
    from refdem.model.scene import scene_from_configs
    case, A, f = settings["case"], settings["amplitude"], settings["frequency"]
    exact = study_config(case, f, A)
    flat = study_config(case, f, A, cylinder_stiffness="flat")
    N_U = exact.cavities.count
    if N_U < 2:
        raise ValueError(f"case {case!r} has {N_U} cavity: the reduced/full comparison needs >= 2")
    dt = exact.time_step()
    period = 1.0 / f
    warm = settings["warmup_steps"] or int(round(settings["warmup_periods"] * period / dt))
    window = settings["window_steps"] or int(round(settings["window_periods"] * period / dt))
    if window < 1:
        raise ValueError(f"--window-periods = {settings['window_periods']!r} is out of range: "
                         f"must be > {0.5 * dt / period:.3g} (at least one step of "
                         f"dt = {dt:.4g} s at {f:g} Hz)")
    block, repeats = settings["block"], settings["repeats"]
    source = source_info()
    log(f"case {case}: {N_U} cavities of {exact.particles_per_cavity} grains, prescribed "
        f"A = {A * 1e3:g} mm at {f:g} Hz, dt = {dt:.4g} s; warm-up {warm} steps, error window "
        f"{window} steps, then {repeats} timed blocks of {block} steps per variant")
    pos = packings(exact, dt, N_U, log)

    # --- error runs: exact and flat, N_U systems each, interleaved blocks --------------
    # the prescribed model's scene multiplies nothing (multiplier 1): the reduced model's
    # force on the primary, Eq. (3), is N_U times one bed's, applied in the statistics
    base = make_runner("exact zeta(R), mu", [exact] * N_U, pos)
    flat_run = make_runner("flat", [flat] * N_U, pos)
    base.force_factor = flat_run.force_factor = float(N_U)
    t0 = time.perf_counter()
    for k in range(0, warm, block):
        for run in (base, flat_run):
            run.advance(min(block, warm - k))
    log(f"  warm-up done in {time.perf_counter() - t0:.0f} s")
    err_blocks = {"exact": [], "flat": []}
    for k in range(0, window, block):
        n = min(block, window - k)
        for key, run in (("exact", base), ("flat", flat_run)):
            err_blocks[key].append(run.advance(n, stats=True)[0] / n)
    log(f"  error window done in {time.perf_counter() - t0:.0f} s")
    st_exact, st_flat = base.stats(), flat_run.stats()

    # --- timing from the shaken state ---------------------------------------------------
    shaken = base.state
    # the mu = 0 runs start from the shaken bed with its spins set to 0 (mu = 0 keeps them 0)
    spinless = shaken.replace(omega=np.zeros_like(shaken.omega))
    mu0_cfg = with_friction(exact, 0.0)
    tiny_cfg = with_friction(exact, TINY_MU)
    runs = {
        "production": make_runner("production (exact, mu = 0.52)", [exact] * N_U, None, state=shaken),
        "lid-all": make_runner("lid for every grain", [exact] * N_U, None, state=shaken,
                               walls=walls_lid_all),
        "lid-skip": make_runner("lid test skipped when unreachable", [exact] * N_U, None,
                                state=shaken, walls=walls_lid_skip),
        "side-all": make_runner("side wall for every grain", [exact] * N_U, None, state=shaken,
                                walls=walls_side_all),
        "flat": make_runner("flat side wall", [flat] * N_U, None, state=shaken),
        "mu0": make_runner("mu = 0 (friction skipped)", [mu0_cfg] * N_U, None, state=spinless),
        "mu-tiny": make_runner(f"mu = {TINY_MU:g} (friction path run)", [tiny_cfg] * N_U, None,
                               state=spinless),
        "reduced-1": make_runner("reduced, 1 system", [exact], None, state=system_state(shaken, 0)),
        # the full model's scene (N_U groups in one system, multiplier 1) with the cavities
        # on the prescribed motion
        "full-1": make_runner("full, 1 system", [exact], None, state=as_full(shaken),
                              scene=replace(scene_from_configs(
                                  [exact.replace(**{"numerics.model": "full"})], dt),
                                  prescribed=True)),
    }
    full_vs_mean = []

    def full_against_sum():
        # full model: the sum of the N_U beds' forces (each bed's is production's, factor 1)
        full_vs_mean.append(float(np.abs(runs["full-1"].forces.primary_force[0]
                                         - runs["production"].forces.primary_force.sum())))
    time_interleaved(runs.values(), repeats, block, log, "  timing block {k}/{repeats}",
                     after_round=full_against_sum)
    for run in runs.values():
        run.block_wall = [w / block for w in run.block_wall]

    F_rms_full = st_exact["full_model_rms_force_n"]
    F_scale = float(np.mean(st_exact["rms_force_n"]))
    zeta_setup = _setup_time(exact), _setup_time(flat)
    shortcuts = [
        {"name": "mu0", "what": "mu = 0: the normal law only (no spins, slip velocity, "
                                "friction or torque sums)",
         "speed": speed(runs["mu0"], runs["mu-tiny"]),
         "error": {"kind": "trajectory difference, mu = 0 vs mu = 1e-30 over the timed blocks",
                   **trajectory_difference(runs["mu0"], runs["mu-tiny"])}},
        {"name": "lid", "what": "lid evaluated only for grains with y > H - r",
         "speed": speed(runs["production"], runs["lid-all"]),
         "error": {"kind": "trajectory difference against the lid for every grain",
                   **trajectory_difference(runs["production"], runs["lid-all"])}},
        {"name": "lid-skip", "what": "candidate: lid test skipped when max y < min H - r "
                                     "(not in forces.py)",
         "speed": speed(runs["lid-skip"], runs["production"]),
         "error": {"kind": "trajectory difference against production",
                   **trajectory_difference(runs["lid-skip"], runs["production"])}},
        {"name": "side", "what": "side wall evaluated only for grains within r of it",
         "speed": speed(runs["production"], runs["side-all"]),
         "error": {"kind": "trajectory difference against the side wall for every grain",
                   **trajectory_difference(runs["production"], runs["side-all"])}},
        {"name": "reduced", "what": f"reduced model: 1 cavity x N_U = {N_U} instead of {N_U} cavities",
         "speed": speed(runs["reduced-1"], runs["full-1"]),
         "error": {"kind": "one bed x N_U against the full model (= mean of the N_U reduced "
                           "systems in the prescribed model) over the error window",
                   "full_equals_mean_of_reduced_max_abs_n": max(full_vs_mean),
                   "mean_power_w": spread(st_exact["mean_power_w"]),
                   "rms_force_n": spread(st_exact["rms_force_n"]),
                   "full_model_rms_force_n": F_rms_full,
                   "rms_force_bias_relative": float(np.mean(st_exact["rms_force_n"]) / F_rms_full - 1.0),
                   "rms_force_bias_stderr": float(np.std(st_exact["rms_force_n"], ddof=1)
                                                  / math.sqrt(N_U) / F_rms_full)}},
        {"name": "flat", "what": "flat-wall K for the side wall instead of zeta(R) (Eq. 10 vs 11)",
         "speed": {**speed(runs["flat"], runs["production"]),
                   "error_window_gain": float(np.median(err_blocks["exact"]) / np.median(err_blocks["flat"])),
                   "dt_exact_s": exact.time_step(), "dt_flat_s": flat.time_step(),
                   "dt_gain": flat.time_step() / exact.time_step(),
                   "scene_setup_exact_s": zeta_setup[0], "scene_setup_flat_s": zeta_setup[1]},
         "error": {"kind": "paired flat - exact over the same packings, error window",
                   "side_wall_k_ratio": exact.contacts.wall_stiffness(exact.particle, exact.cavities.radius)
                   / flat.contacts.wall_stiffness(flat.particle, flat.cavities.radius),
                   "mean_power": paired(st_exact["mean_power_w"], st_flat["mean_power_w"]),
                   "rms_force": paired(st_exact["rms_force_n"], st_flat["rms_force_n"]),
                   "seed_to_seed_mean_power": spread(st_exact["mean_power_w"]),
                   "seed_to_seed_rms_force": spread(st_exact["rms_force_n"])}},
    ]
    return {
        "format": "refdem-bench-shortcuts-1", "command": "refdem bench shortcuts",
        "settings": settings, "machine": machine_info(), "git": source,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "scene": {"case": case, "cavities": N_U, "grains_per_cavity": exact.particles_per_cavity,
                  "amplitude_m": A, "frequency_hz": f, "dt_s": dt, "warmup_steps": warm,
                  "window_steps": window, "block_steps": block, "repeats": repeats,
                  "rms_force_scale_n": F_scale,
                  "lid_contacts_at_end": _lid_contacts(base),
                  "highest_grain_top_below_lid_m": _lid_gap(base)},
        "error_window": {"exact": st_exact, "flat": st_flat},
        "shortcuts": shortcuts,
    }


def _setup_time(cfg, repeats=5):
    from refdem.model.scene import scene_from_configs
    dt = cfg.time_step()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        cfg.contacts.wall_stiffness(cfg.particle, cfg.cavities.radius)
        scene_from_configs([cfg], dt)
        best = min(best, time.perf_counter() - t0)
    return best


def _lid_contacts(run):
    rel = run.state.relative_positions()
    return int(np.count_nonzero(rel[:, 1] + run.scene.r > run.scene.lid_height[run.state.group]))


def _lid_gap(run):
    rel = run.state.relative_positions()
    return float(np.min(run.scene.lid_height[run.state.group] - rel[:, 1] - run.scene.r))


# ---------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------

def _fmt(x, spec=".3g"):
    return format(x, spec) if isinstance(x, (int, float)) and math.isfinite(x) else str(x)


def table(result: dict) -> str:
    rows = ["| shortcut | ms/step with | ms/step without | gain (median; paired min-max) | error | noise beside it |",
            "|---|---|---|---|---|---|"]
    for s in result["shortcuts"]:
        sp, er = s["speed"], s["error"]
        lo, hi = sp["gain_paired_min_max"]
        gain = f"{sp['gain']:.3f} ({lo:.2f}-{hi:.2f})"
        if "max_position_difference_over_r" in er:
            err = (f"max dpos/r = {_fmt(er['max_position_difference_over_r'])}, "
                   f"dF/F = {_fmt(er['primary_force_difference_relative'])}")
            noise = "exact by construction"
        elif s["name"] == "reduced":
            p, fr = er["mean_power_w"], er["rms_force_n"]
            err = (f"mean power: one bed x N_U deviates by {100 * p['sd_relative']:.1f} % (sd over "
                   f"packings); F_rms bias {100 * er['rms_force_bias_relative']:+.1f} %")
            noise = (f"F_rms bias stderr {100 * er['rms_force_bias_stderr']:.1f} %; full = mean of "
                     f"reduced to {_fmt(er['full_equals_mean_of_reduced_max_abs_n'])} N")
        else:
            p, fr = er["mean_power"], er["rms_force"]
            err = (f"K_side x {1 / er['side_wall_k_ratio']:.4f}; P {100 * p['relative_difference_mean']:+.2f} "
                   f"+- {100 * p['relative_difference_stderr']:.2f} %, F_rms "
                   f"{100 * fr['relative_difference_mean']:+.2f} +- {100 * fr['relative_difference_stderr']:.2f} %")
            noise = (f"seed-to-seed sd: P {100 * er['seed_to_seed_mean_power']['sd_relative']:.1f} %, "
                     f"F_rms {100 * er['seed_to_seed_rms_force']['sd_relative']:.1f} %; dt gain "
                     f"{sp['dt_gain']:.4f}")
        rows.append(f"| {s['name']}: {s['what']} | {1e3 * sp['median_step_with_s']:.3f} "
                    f"| {1e3 * sp['median_step_without_s']:.3f} | {gain} | {err} | {noise} |")
    return "\n".join(rows)


def report(result: dict) -> str:
    m, g, sc = result["machine"], result["git"], result["scene"]
    return "\n".join([
        f"refdem bench shortcuts: case {sc['case']} ({sc['cavities']} cavities x "
        f"{sc['grains_per_cavity']} grains), prescribed A = {1e3 * sc['amplitude_m']:g} mm at "
        f"{sc['frequency_hz']:g} Hz, dt = {sc['dt_s']:.4g} s; error window {sc['window_steps']} steps "
        f"after {sc['warmup_steps']}; {sc['repeats']} timed blocks of {sc['block_steps']} steps",
        machine_text(m) + "; " + source_text(g),
        f"lid: {sc['lid_contacts_at_end']} grains touching it at the end of the window, "
        f"closest grain top {1e3 * sc['highest_grain_top_below_lid_m']:.2f} mm below it",
        "", table(result)])


#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = ("Speed gain and error of each 'model only what a scene needs' shortcut (see the "
               "module docstring).")


def add_arguments(p) -> None:
    """The options of ``refdem bench shortcuts``."""
    p.add_argument("--quick", action="store_true", help="tiny: 2 cavities of 32 grains, a few hundred steps")
    p.add_argument("--case", help="bench case (192, 320, N) with >= 2 cavities; default 192")
    p.add_argument("--amplitude", type=float, help="cavity motion amplitude A (m); default 0.010")
    p.add_argument("--frequency", type=float, help="frequency (Hz); default 8.3")
    p.add_argument("--warmup-periods", type=float, help="shaking before the error window (default 0.5)")
    p.add_argument("--window-periods", type=float, help="error window (default 1.0 period)")
    p.add_argument("--block", type=int, help="steps per timed block (default 500)")
    p.add_argument("--repeats", type=int, help="timed blocks per variant (default 5)")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")


def settings_from(args) -> dict:
    """The study's settings: the options over DEFAULTS (or QUICK), checked. A period count
    given as an option replaces the quick settings' step count of the same stretch."""
    s = merge_settings(args, DEFAULTS, QUICK)
    for k in ("warmup", "window"):
        if getattr(args, f"{k}_periods") is not None:
            s[f"{k}_steps"] = None
    for k in ("block", "repeats"):
        check_int(f"--{k}", s[k], lo=1)
    check_range("--amplitude", s["amplitude"], lo=0.0, lo_open=True, unit="m")
    check_range("--frequency", s["frequency"], lo=0.0, lo_open=True, unit="Hz")
    if s["warmup_periods"] is not None:
        check_range("--warmup-periods", s["warmup_periods"], lo=0.0)
    if s["window_periods"] is not None:
        check_range("--window-periods", s["window_periods"], lo=0.0, lo_open=True)
    return s


def run(args) -> dict:
    """The study of the parsed options (:func:`study`)."""
    return study(settings_from(args))


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.shortcuts`` (``refdem bench shortcuts``):
    refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
