"""Run loop of the damper simulator: filling, integration, recorders and guards.

:func:`simulate` runs one :class:`refdem.model.params.DamperConfig`;
:func:`simulate_batch` runs several configurations that share a scene
(particle, contacts, model, gravity, time step) in one set of arrays and
returns one result per configuration, equal to what each gives alone (the
contact order, and so every floating-point sum, is independent of the
batch; tests/test_simulate.py checks it).

Guards stop a run with a :class:`SimulationError` that says what happened,
when, and which time step would fix it:

* an overlap above MAX_OVERLAP (5 %) of the particle radius;
* a NaN or infinity in the state;
* a particle centre outside its cavity;
* an energy-ledger residual above MAX_ENERGY_RESIDUAL (5 %) of the energy
  exchanged.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from refdem.model import geometry
from refdem.model.errors import SimulationError
from refdem.model.contact.timestep import time_step
from refdem.model.integrate import INTEGRATORS
from refdem.run.analysis import envelope_steady_start, steady_rms
from refdem.model.energy import EnergyLedger
from refdem.model.neighbors import VerletList
from refdem.run.packing import settled_packing
from refdem.model.params import DamperConfig
from refdem.model.state import State, check_same_batch, scene_from_configs

MAX_OVERLAP = 0.05           # of the particle radius
MAX_ENERGY_RESIDUAL = 0.05   # of the energy exchanged
GUARD_EVERY = 200            # steps between the NaN / inside / ledger checks


def steady_state_start(config: DamperConfig) -> float:
    """Start (s) of the steady window when the envelope rule does not apply.

    numerics.transient if given; otherwise the first half of the run,
    rounded up to a whole number of excitation periods, or just the first
    half if that would leave less than one period to average over. Used
    when the envelope rule (refdem.run.analysis.envelope_steady_start) finds no
    steady state, and in the prescribed model, where x is imposed.
    """
    if config.numerics.transient is not None:
        if config.numerics.transient >= config.numerics.duration:
            raise ValueError(f"Numerics.transient = {config.numerics.transient!r} is out of range: "
                             f"must be < duration = {config.numerics.duration!r} (s)")
        return config.numerics.transient
    period = 1.0 / config.excitation.frequency
    half = 0.5 * config.numerics.duration
    start = math.ceil(half / period) * period
    return start if config.numerics.duration - start >= period else half


@dataclass
class SimulationResult:
    """Outcome of one system's run.

    t (T,) record times (s, from the start of shaking); x, u (T,) primary
    and support displacement (m); primary_force (T,) the grains' x-force on
    the primary (N, times N_U in the reduced model); energy (T,) the total
    energy E of refdem.model.energy (J) and energy_residual (T,) its balance
    residual E - E0 - W_in + D (J); snapshots: list of
    dicts with t, pos (n, 3) relative to the cavity axis, vel, omega;
    ledger: the energy balance (see refdem.model.energy); steady_start (s): the
    start of the steady window, from the envelope rule of
    refdem.run.analysis.envelope_steady_start (``settled`` True), or, when the
    run never settles by that rule, from :func:`steady_state_start`
    (``settled`` False; None when numerics.transient fixes the window);
    rms_x and rms_relative: rms of x and of x - u over whole periods of the
    window (m), rms_x_stderr its block standard error (m,
    refdem.run.analysis.steady_rms); mean_power: mean power dissipated by the grains over the steady
    window (W, times N_U in the reduced model); max_overlap: the largest
    overlap of the run over the particle radius (of the whole batch), and
    impact_speed_estimate (m/s): the impact speed whose elastic peak overlap
    that is, to compare with the speed the time-step rule assumed
    (numerics.impact_speed); dt (s), n_steps, wall_time
    (s, for the whole batch); config.
    """

    config: DamperConfig
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    primary_force: np.ndarray
    energy: np.ndarray | None = None
    energy_residual: np.ndarray | None = None
    snapshots: list = field(default_factory=list)
    ledger: dict = field(default_factory=dict)
    steady_start: float = 0.0
    settled: bool | None = None
    rms_x: float = float("nan")
    rms_x_stderr: float = float("nan")
    rms_relative: float = float("nan")
    mean_power: float = float("nan")
    dt: float = float("nan")
    max_overlap: float = float("nan")
    impact_speed_estimate: float = float("nan")
    n_steps: int = 0
    wall_time: float = float("nan")
    complete: bool = True

    def save(self, path) -> Path:
        """Write .npz (atomic: a temporary file renamed) with the configuration as JSON."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        meta = {
            "config": self.config.to_dict(), "ledger": self.ledger,
            "steady_start": self.steady_start, "settled": self.settled, "rms_x": self.rms_x,
            "rms_x_stderr": self.rms_x_stderr,
            "rms_relative": self.rms_relative, "mean_power": self.mean_power, "dt": self.dt,
            "n_steps": self.n_steps, "wall_time": self.wall_time, "complete": self.complete,
            "max_overlap": self.max_overlap, "impact_speed_estimate": self.impact_speed_estimate,
            "snapshot_times": [s["t"] for s in self.snapshots], "format": "refdem-result-1",
        }
        arrays = {"t": self.t, "x": self.x, "u": self.u, "primary_force": self.primary_force,
                  "energy": self.energy, "energy_residual": self.energy_residual}
        for k, s in enumerate(self.snapshots):
            for name in ("pos", "vel", "omega"):
                arrays[f"snapshot{k}_{name}"] = s[name]
        tmp = path.with_name(path.name + ".tmp")
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(_strict_json(meta), allow_nan=False)), **arrays)
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path) -> "SimulationResult":
        """Inverse of :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            for key in ("rms_x", "rms_x_stderr", "rms_relative", "mean_power", "dt", "wall_time",
                        "max_overlap", "impact_speed_estimate"):
                if meta.get(key, 0.0) is None:
                    meta[key] = float("nan")
            snaps = [{"t": t, **{name: data[f"snapshot{k}_{name}"] for name in ("pos", "vel", "omega")}}
                     for k, t in enumerate(meta["snapshot_times"])]
            return cls(config=DamperConfig.from_dict(meta["config"]), t=data["t"], x=data["x"],
                       u=data["u"], primary_force=data["primary_force"], energy=data["energy"],
                       energy_residual=data["energy_residual"], snapshots=snaps,
                       ledger=meta["ledger"], steady_start=meta["steady_start"],
                       settled=meta["settled"], rms_x_stderr=meta["rms_x_stderr"],
                       rms_x=meta["rms_x"], rms_relative=meta["rms_relative"],
                       mean_power=meta["mean_power"], dt=meta["dt"], n_steps=meta["n_steps"],
                       wall_time=meta["wall_time"], complete=meta["complete"],
                       max_overlap=meta.get("max_overlap", float("nan")),
                       impact_speed_estimate=meta.get("impact_speed_estimate", float("nan")))


def _strict_json(obj):
    """Replace NaN and infinities by None (null), so the metadata is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_strict_json(v) for v in obj]
    return obj


class Progress:
    """A text progress bar on stderr with rate and time left; silent if disabled."""

    def __init__(self, total: float, label: str = "", enabled: bool = True, every: float = 1.0):
        self.total, self.label, self.enabled, self.every = total, label, enabled, every
        self.start = time.perf_counter()
        self.last = -math.inf

    def message(self, text: str, force: bool = False):
        """A status line, at most once per ``every`` seconds unless ``force``."""
        now = time.perf_counter()
        if self.enabled and (force or now - self.last >= self.every):
            self.last = now
            print(f"{self.label}{text}", file=sys.stderr, flush=True)

    def update(self, done: float, force: bool = False):
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self.last < self.every:
            return
        self.last = now
        frac = min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        elapsed = now - self.start
        left = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        print(f"\r{self.label}[{bar}] {100 * frac:5.1f}%  t = {done:.3f}/{self.total:.3f} s  "
              f"elapsed {elapsed:.0f} s  left {left:.0f} s", end="", file=sys.stderr, flush=True)
        if frac >= 1.0:
            print(file=sys.stderr, flush=True)


def _check_batch(configs):
    """The batch's time step, after checking that the configurations can share one set of arrays."""
    check_same_batch(configs)
    return configs[0].time_step()


def initial_state(configs, dt, cache=True, progress=None) -> State:
    """Settled packings of every cavity of every system, at rest, primary at rest at x = 0."""
    model = configs[0].numerics.model
    pos, system, group = [], [], []
    g = 0
    for s, cfg in enumerate(configs):
        n_groups = cfg.cavities.count if model == "full" else 1
        for c in range(n_groups):
            p = settled_packing(cfg, cavity_index=c, dt=dt, cache=cache, progress=progress)
            pos.append(p)
            system.append(np.full(len(p), s))
            group.append(np.full(len(p), g))
            g += 1
    pos = np.concatenate(pos)
    n = len(pos)
    S = len(configs)
    return State(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(S), np.zeros(S),
                 np.concatenate(system).astype(np.int64), np.concatenate(group).astype(np.int64))


def check_overlap(state, scene, forces, step):
    """Raise SimulationError if the largest overlap exceeds MAX_OVERLAP of the radius."""
    if forces.max_overlap > MAX_OVERLAP:
        raise _overlap_error(state, scene, forces, step)


def impact_speed_for_overlap(scene, overlap_fraction):
    """The impact speed (m/s) whose elastic Hertz peak overlap is overlap_fraction * r,
    for the lightest pair (m_eff = m/2) on the stiffest contact of the scene; the inverse
    of refdem.model.contact.max_overlap_elastic. Also returns that K."""
    K = max(scene.k_pp, float(np.max(scene.type_k)))
    delta = overlap_fraction * scene.r
    return math.sqrt(4.0 * K * delta ** 2.5 / (5.0 * 0.5 * scene.m)), K


def _overlap_error(state, scene, forces, step):
    m = scene.m
    v_est, K = impact_speed_for_overlap(scene, forces.max_overlap)
    # the step the run's own rule (DamperConfig.time_step) gives at that speed, so that
    # following the advice (numerics.impact_speed >= v_est) does satisfy dt <= dt_fix
    k_wall = max(scene.k_flat, float(np.max(scene.k_side)))
    spc = scene.steps_per_contact
    dt_fix = min(time_step(0.5 * m, scene.k_pp, v_est, spc), time_step(m, k_wall, v_est, spc))
    head = (f"overlap reached {100 * forces.max_overlap:.2f} % of the particle radius (limit "
            f"{100 * MAX_OVERLAP:g} %) at t = {state.t:.6g} s (step {step})")
    if scene.dt > 1.05 * dt_fix:
        return SimulationError(
            f"{head}: an impact at about {v_est:.3g} m/s is not resolved by dt = {scene.dt:.4g} s; "
            f"use dt <= {dt_fix:.3g} s (numerics.impact_speed >= {v_est:.3g} with {spc:g} steps "
            "per contact)")
    return SimulationError(
        f"{head}: dt = {scene.dt:.4g} s already resolves impacts at {v_est:.3g} m/s, so the "
        f"overlap is physical: impacts this fast on K = {K:.3g} N/m^1.5 overlap more than the "
        f"model's small-overlap limit at any dt; use stiffer contacts or a gentler excitation")


def _guard(state, scene, ledger, step, configs):
    if not (np.all(np.isfinite(state.pos)) and np.all(np.isfinite(state.vel))
            and np.all(np.isfinite(state.x)) and np.all(np.isfinite(state.v))):
        raise SimulationError(f"NaN or infinity in the state at t = {state.t:.6g} s (step {step}); "
                              f"dt = {scene.dt:.4g} s is probably too large: halve it")
    rel = state.relative_positions()
    g = state.group
    inside = geometry.inside_cavity(rel, 0.0, 0.0, scene.cavity_radius[g], scene.lid_height[g])
    if not np.all(inside):
        i = int(np.flatnonzero(~inside)[0])
        raise SimulationError(
            f"particle {i} left its cavity at t = {state.t:.6g} s (step {step}), at "
            f"{rel[i].round(5).tolist()} m relative to the axis; a wall contact was passed through: "
            f"dt = {scene.dt:.4g} s is too large for the impact speeds reached, halve it")
    # residual relative to the energy exchanged, with a floor: the energy of lifting the
    # grains by one diameter plus the spring energy of the support amplitude, so that the
    # tiny exchanges of a bed at rest (where friction is booked to within its own size)
    # do not count as a broken balance
    n_per_system = np.bincount(state.system, minlength=state.n_systems)
    floor = (scene.multiplier * n_per_system * scene.m * max(scene.gravity, 1.0) * 2 * scene.r
             + 0.5 * scene.primary_stiffness * scene.amplitude ** 2)
    scale = np.maximum.reduce([np.abs(ledger.totals["support_work"]), ledger.dissipated,
                               np.abs(ledger.energy - ledger.energy0), floor])
    rel_res = ledger.residual / scale
    bad = np.abs(rel_res) > MAX_ENERGY_RESIDUAL
    if np.any(bad):
        s = int(np.flatnonzero(bad)[0])
        raise SimulationError(
            f"energy balance of system {s} broken at t = {state.t:.6g} s (step {step}): residual "
            f"{100 * rel_res[s]:.2f} % of the energy exchanged (limit {100 * MAX_ENERGY_RESIDUAL:g} %, "
            f"residual {ledger.residual[s]:.3g} J); "
            f"dt = {scene.dt:.4g} s is too large: halve it")


def _check_initial(state, scene):
    """ValueError unless a given initial State fits the scene (groups, systems, trajectory)."""
    n_groups = scene.n_groups
    if len(state.group) and (state.group.min() < 0 or state.group.max() >= n_groups):
        raise ValueError(f"initial: group indices must be in [0, {n_groups - 1}] for this scene; "
                         f"got [{state.group.min()}, {state.group.max()}]")
    if not np.array_equal(scene.group_system[state.group], state.system):
        raise ValueError("initial: a particle's system differs from the system of its group "
                         "(scene.group_system)")
    if scene.prescribed:
        u, du = scene.support(state.t)
        if not (np.allclose(state.x, u, rtol=0, atol=1e-12) and
                np.allclose(state.v, du, rtol=0, atol=1e-9)):
            raise ValueError(f"initial: in the prescribed model the cavities must be on their "
                             f"trajectory at t = {state.t:g} s: x = {u.tolist()}, v = {du.tolist()}; "
                             f"got x = {state.x.tolist()}, v = {state.v.tolist()}")


def simulate_batch(configs, *, snapshot_times=(), progress=True, cache=True, checkpoint=None,
                   checkpoint_every=60.0, label="", initial=None) -> list[SimulationResult]:
    """Run several configurations sharing a scene in one set of arrays.

    snapshot_times: times (s) at which to store the particles; progress:
    show a progress bar on stderr; cache: reuse settled packings;
    checkpoint: optional callable(list of partial results) called every
    ``checkpoint_every`` seconds of wall time (used to save partial runs);
    initial: optional :class:`State` to start from instead of
    :func:`initial_state` (the same particles, systems and groups, e.g. one
    packing settled once and shaken at several time steps or integrators),
    taken as it is: positions in the inertial frame and, in the prescribed
    model, the cavity already on its trajectory (x = u(t), v = du/dt at the
    state's t; a ValueError otherwise). Only a fresh settled bed is moved
    onto the trajectory here.
    Returns one :class:`SimulationResult` per configuration.
    """
    configs = list(configs)
    if not configs:
        raise ValueError("configs is empty")
    dt = _check_batch(configs)
    num = configs[0].numerics
    prog = Progress(num.duration, label, enabled=progress)
    if initial is None:
        state = initial_state(configs, dt, cache=cache,
                              progress=(lambda msg: prog.message(msg)) if progress else None)
    else:
        state = initial
        if state.n_systems != len(configs):
            raise ValueError(f"initial has {state.n_systems} systems but {len(configs)} configs "
                             "were given")
    scene = scene_from_configs(configs, dt)
    if initial is not None:
        _check_initial(state, scene)
    integ = INTEGRATORS[num.integrator]
    nl = VerletList.for_scene(scene, num.skin)
    # shaking starts from the settled bed at rest; the primary system starts at rest at
    # x = 0; in the prescribed model the cavity starts on its trajectory, x = u(0), v = du/dt(0)
    if scene.prescribed and initial is None:
        u0, du0 = scene.support(0.0)
        shift = np.zeros_like(state.pos)
        shift[:, 0] = u0[state.system]
        state = state.replace(x=u0, v=du0, pos=state.pos + shift)
    forces = integ.init(state, scene, nl)
    prog.start = time.perf_counter()  # the bar times the shaking, not the settling
    ledger = EnergyLedger()
    ledger.start(state, scene, forces)
    n_steps = int(round(num.duration / dt))
    every = num.record_every
    n_rec = n_steps // every + 1
    S = state.n_systems
    t_rec = np.empty(n_rec)
    x_rec = np.empty((S, n_rec))
    u_rec = np.empty((S, n_rec))
    f_rec = np.empty((S, n_rec))
    diss_rec = np.empty((S, n_rec))
    energy_rec = np.empty((S, n_rec))
    residual_rec = np.empty((S, n_rec))

    def record(k):
        u, _ = scene.support(state.t)
        t_rec[k] = state.t
        x_rec[:, k] = state.x
        u_rec[:, k] = u
        f_rec[:, k] = forces.primary_force
        diss_rec[:, k] = ledger.dissipated - ledger.totals["dashpot"]
        energy_rec[:, k] = ledger.energy
        residual_rec[:, k] = ledger.residual

    record(0)
    snap_times = sorted(float(t) for t in snapshot_times)
    snaps = [[] for _ in range(S)]
    wall0 = time.perf_counter()
    last_ckpt = wall0
    rec = 1

    def take_snapshot():
        rel = state.relative_positions()
        for s in range(S):
            sel = state.system == s
            snaps[s].append({"t": state.t, "pos": rel[sel].copy(), "vel": state.vel[sel].copy(),
                             "omega": state.omega[sel].copy()})

    while snap_times and snap_times[0] <= state.t + 0.5 * dt:
        take_snapshot()
        snap_times.pop(0)

    steps_done = 0
    peak_overlap = forces.max_overlap

    def results(complete, upto):
        out = []
        wall = time.perf_counter() - wall0
        v_peak, _ = impact_speed_for_overlap(scene, peak_overlap)
        for s, cfg in enumerate(configs):
            t = t_rec[:upto]
            period = 1.0 / cfg.excitation.frequency
            settled = None
            start = steady_state_start(cfg)
            if complete and cfg.numerics.transient is None and cfg.numerics.model != "prescribed":
                env = envelope_steady_start(t, x_rec[s, :upto], period)
                settled = bool(np.isfinite(env))
                if settled:
                    start = env
            win = t >= start - 0.5 * dt
            res = SimulationResult(config=cfg, t=t.copy(), x=x_rec[s, :upto].copy(),
                                   u=u_rec[s, :upto].copy(), primary_force=f_rec[s, :upto].copy(),
                                   energy=energy_rec[s, :upto].copy(),
                                   energy_residual=residual_rec[s, :upto].copy(),
                                   snapshots=snaps[s], steady_start=start, dt=dt,
                                   n_steps=steps_done, wall_time=wall, complete=complete,
                                   max_overlap=peak_overlap, impact_speed_estimate=v_peak)
            res.ledger = {k: v[s] for k, v in ledger.summary().items()}
            res.settled = settled
            if complete and np.count_nonzero(win) > 1:
                sx = steady_rms(t, res.x, period, start)
                res.rms_x, res.rms_x_stderr = sx.rms, sx.stderr
                res.rms_relative = steady_rms(t, res.x - res.u, period, start).rms
                # mean power over the same whole periods as the rms (or the whole window)
                n_per = math.floor((t[-1] + every * dt - start) / period + 1e-9)
                end = start + n_per * period if n_per >= 1 else t[-1]
                i0 = int(np.argmin(np.abs(t - start)))
                i1 = int(np.argmin(np.abs(t - end)))
                if i1 > i0:
                    res.mean_power = float((diss_rec[s, i1] - diss_rec[s, i0]) / (t[i1] - t[i0]))
            out.append(res)
        return out

    try:
        for step in range(1, n_steps + 1):
            state, forces = integ.step(state, forces, scene, nl)
            ledger.advance(state, scene, forces, dt)
            steps_done = step
            if forces.max_overlap > peak_overlap:
                peak_overlap = forces.max_overlap
            check_overlap(state, scene, forces, step)
            if step % every == 0:
                record(rec)
                rec += 1
            if step % GUARD_EVERY == 0:
                _guard(state, scene, ledger, step, configs)
                prog.update(state.t)
                if checkpoint is not None and time.perf_counter() - last_ckpt > checkpoint_every:
                    checkpoint(results(False, rec))
                    last_ckpt = time.perf_counter()
            while snap_times and snap_times[0] <= state.t + 0.5 * dt:
                take_snapshot()
                snap_times.pop(0)
        _guard(state, scene, ledger, n_steps, configs)
    except SimulationError as exc:
        exc.partial = results(False, rec)   # what was recorded up to the stop
        raise
    prog.update(state.t, force=True)
    return results(True, rec)


def simulate(config: DamperConfig, **kwargs) -> SimulationResult:
    """Run one configuration (see :func:`simulate_batch` for the keywords)."""
    return simulate_batch([config], **kwargs)[0]
