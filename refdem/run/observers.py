"""Observers of the step loop (refdem.run.chunked.advance): what a run records and checks.

Each is an object with one or more methods ``observe(stepping) -> bool | None``
that :meth:`observers` wraps as refdem.run.chunked.Observer with its
period in steps:

* :class:`LedgerObserver` (every step): the energy ledger, the largest
  overlap, the overlap guard;
* :class:`Recorder` (every numerics.record_every steps): t, x, u, the force
  on the primary, the dissipated energy, E and the ledger residual;
* :class:`Snapshots` (every step, cheap): the particles at the requested times;
* :class:`Guards` (every GUARD_EVERY steps): NaN, grains inside their
  cavity, the ledger residual, then the progress bar and the checkpoint.

Guards stop a run with a :class:`refdem.model.errors.SimulationError` that
says what happened, when, and which time step would fix it.
"""

from __future__ import annotations

import math
import time

import numpy as np

from refdem.model import geometry
from refdem.model.contact.timestep import contact_time, time_step
from refdem.model.energy import EnergyLedger, residual_scale
from refdem.model.errors import SimulationError
from refdem.run.chunked import Observer
from refdem.run.progress import ProgressBar

MAX_OVERLAP = 0.05           # of the particle radius
#: Of the energy exchanged. With the friction ramp factor 2 used until 2026-12-24 the
#: ledger's error was first order in dt (the friction chatter of grains with several
#: contacts, docs/theory.md "Friction chatter"; second order at the factor 4) and reached 4.6 % over 16 s
#: at the rule's dt at the 3-cavity, lambda 0.098 resonance (7.8 Hz: the bed creeps to
#: 29 mm rms), 1.5 % at dt/2 over 8 s against 3.1 % at dt, while the rms changes by 1.4 %
#: (docs/validation.md, "What changes for the figures' resonance points"): 5 % stopped
#: such runs, so the limit is twice that (the coarse steps of refdem bench precision
#: stopped at 5-10 % now run on, judged by their rms errors; docs/performance.md).
MAX_ENERGY_RESIDUAL = 0.10
GUARD_EVERY = 200            # steps between the NaN / inside / ledger checks


#: The progress bar of a run (tqdm's when installed, else refdem's text bar): moved to
#: refdem.run.progress with the loggers; the old name stays.
Progress = ProgressBar


def check_overlap(state, scene, forces, step):
    """Raise SimulationError if the largest overlap exceeds MAX_OVERLAP of the radius;
    its ``systems``: those whose own largest overlap does (:func:`overlaps_by_system`)."""
    if forces.max_overlap > MAX_OVERLAP:
        exc = _overlap_error(state, scene, forces, step)
        by_system = overlaps_by_system(state, scene)
        bad = np.flatnonzero(by_system > MAX_OVERLAP)
        exc.systems = bad.tolist() if len(bad) else [int(np.argmax(by_system))]
        raise exc


def overlaps_by_system(state, scene) -> np.ndarray:
    """The largest overlap over the particle radius of each system at ``state``, (S,):
    its wall contacts (refdem.model.geometry.wall_contacts) and its pairs (centre distance
    below 2r). For a guard's message: which systems of a batch tripped it."""
    from refdem.model.geometry import wall_contacts
    from refdem.model.neighbors import VerletList
    out = np.zeros(state.n_systems)
    walls = wall_contacts(state, scene)
    np.maximum.at(out, state.system[walls.particle], walls.overlap / scene.r)
    rel = state.relative_positions()
    pairs = VerletList.for_scene(scene, 0.1).build(rel, state.group)
    if len(pairs):
        d = np.linalg.norm(rel[pairs[:, 0]] - rel[pairs[:, 1]], axis=1)
        np.maximum.at(out, state.system[pairs[:, 0]], np.maximum(2 * scene.r - d, 0.0) / scene.r)
    return out


def culprit_systems(state, scene) -> list | None:
    """The systems of a batch whose state is broken (a NaN or infinity, or a particle
    centre outside its cavity), for a SimulationError that did not name them; None if
    every system looks whole."""
    rel = state.relative_positions()
    finite = np.all(np.isfinite(rel), axis=1) & np.all(np.isfinite(state.vel), axis=1)
    g = state.group
    with np.errstate(invalid="ignore"):
        inside = finite & geometry.inside_cavity(np.where(finite[:, None], rel, 0.0), 0.0, 0.0,
                                                 scene.cavity_radius[g], scene.lid_height[g])
    bad = set(np.unique(state.system[~inside]).tolist())
    bad |= set(np.flatnonzero(~(np.isfinite(state.x) & np.isfinite(state.v))).tolist())
    return sorted(int(s) for s in bad) or None


def impact_speed_for_overlap(scene, overlap_fraction):
    """The impact speed (m/s) whose elastic Hertz peak overlap is overlap_fraction * r,
    for the lightest pair (m_eff = m/2) on the stiffest contact of the scene; the inverse
    of refdem.model.contact.max_overlap_elastic. Also returns that K."""
    K = max(scene.k_pp, float(np.max(scene.type_k)))
    delta = overlap_fraction * scene.r
    return math.sqrt(4.0 * K * delta ** 2.5 / (5.0 * 0.5 * scene.m)), K


#: The fewest steps per elastic contact time at a run's fastest impact before refdem
#: run warns: at 20 steps velocity Verlet's restitution error is 1.2e-3 and a response's
#: rms error 0.5 %, at 10 the rms runs were unstable or stopped (docs/performance.md,
#: "speed against error", refdem bench precision). The contact time falls only as
#: v^(-1/5): the paper's preset resolves the stiffest contact's lightest pair by 45 steps at
#: numerics.impact_speed (1 m/s), and by 20 at about 55 m/s.
MIN_STEPS_PER_CONTACT = 20


def steps_per_contact_at(cfg, v, dt) -> float:
    """Steps of dt per elastic contact time of an impact at v (m/s) on the stiffest contact
    of DamperConfig ``cfg``, for the lightest pair (m/2), as :func:`impact_speed_for_overlap`
    assumes; inf for a speed that is not positive and finite. refdem run prints it for the
    run's fastest impact and warns below MIN_STEPS_PER_CONTACT."""
    c, p = cfg.contacts, cfg.particle
    K = max(c.particle_particle.stiffness, c.particle_wall.stiffness,
            c.wall_stiffness(p, cfg.cavities.radius))
    if not (np.isfinite(v) and v > 0):
        return float("inf")
    return float(contact_time(0.5 * p.mass, K, v) / dt)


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
            f"{head}: an impact at about {v_est:.3g} m/s (the speed whose elastic peak overlap "
            f"this is) is not resolved by dt = {scene.dt:.4g} s; first use dt <= {dt_fix:.3g} s "
            f"(numerics.impact_speed >= {v_est:.3g} with {spc:g} steps per contact); if the "
            "overlap then stays above the limit, the impacts are that fast and overlap more than "
            "the model's small-overlap limit at any dt: use stiffer contacts or a gentler "
            "excitation")
    return SimulationError(
        f"{head}: dt = {scene.dt:.4g} s already resolves impacts at {v_est:.3g} m/s, so the "
        f"overlap is physical: impacts this fast on K = {K:.3g} N/m^1.5 overlap more than the "
        f"model's small-overlap limit at any dt; use stiffer contacts or a gentler excitation")


def check_state(state, scene, ledger, step):
    """Raise SimulationError on a NaN or infinity in the state, a grain outside its
    cavity, or an energy-ledger residual above MAX_ENERGY_RESIDUAL of the energy
    exchanged (refdem.model.energy.residual_scale, with a floor; below)."""
    if not (np.all(np.isfinite(state.pos)) and np.all(np.isfinite(state.vel))
            and np.all(np.isfinite(state.x)) and np.all(np.isfinite(state.v))):
        exc = SimulationError(f"NaN or infinity in the state at t = {state.t:.6g} s (step {step}); "
                              f"dt = {scene.dt:.4g} s is probably too large: halve it (use "
                              f"numerics.dt = {0.5 * scene.dt:.3g})")
        exc.systems = culprit_systems(state, scene)
        raise exc
    rel = state.relative_positions()
    g = state.group
    inside = geometry.inside_cavity(rel, 0.0, 0.0, scene.cavity_radius[g], scene.lid_height[g])
    if not np.all(inside):
        i = int(np.flatnonzero(~inside)[0])
        exc = SimulationError(
            f"particle {i} left its cavity at t = {state.t:.6g} s (step {step}), at "
            f"{rel[i].round(5).tolist()} m relative to the axis; a wall contact was passed through: "
            f"dt = {scene.dt:.4g} s is too large for the impact speeds reached, halve it (use "
            f"numerics.dt = {0.5 * scene.dt:.3g})")
        exc.systems = sorted(set(state.system[~inside].tolist()))
        raise exc
    # residual relative to the energy exchanged, with a floor: the energy of lifting the
    # grains by one diameter plus the spring energy of the support amplitude, so that the
    # tiny exchanges of a bed at rest do not count as a broken balance (with the friction
    # ramp factor 2 used until 2026-12-24 its chattering grains made the booked friction
    # several times its own size there: docs/theory.md "Friction chatter")
    n_per_system = np.bincount(state.system, minlength=state.n_systems)
    floor = (scene.multiplier * n_per_system * scene.m * max(scene.gravity, 1.0) * 2 * scene.r
             + 0.5 * scene.primary_stiffness * scene.amplitude ** 2)
    rel_res = ledger.residual / residual_scale(ledger, floor)
    bad = np.abs(rel_res) > MAX_ENERGY_RESIDUAL
    if np.any(bad):
        s = int(np.flatnonzero(bad)[0])
        friction = ledger.totals["friction_pp"][s] + ledger.totals["friction_pw"][s]
        advice = f"dt = {scene.dt:.4g} s is too large: halve it (use numerics.dt = {0.5 * scene.dt:.3g})"
        if ledger.residual[s] > 0.0 and friction > 0.5 * ledger.dissipated[s]:
            # more dissipation booked than the energy lost, most of it friction: the signature
            # of friction chatter (docs/theory.md "Friction chatter"), which a smaller dt does
            # not cure since the ramp scales with dt
            advice = (f"friction is {100 * friction / ledger.dissipated[s]:.0f} % of the booked "
                      "dissipation and more was booked than lost: if grains with several sticking "
                      "contacts chatter (refdem bench chatter), halving dt does not help, a wider "
                      f"friction ramp does (contacts.slip_ramp_factor, now "
                      f"{scene.slip_ramp_factor:g}); otherwise " + advice)
        exc = SimulationError(
            f"energy balance of system {s} broken at t = {state.t:.6g} s (step {step}): residual "
            f"{100 * rel_res[s]:.2f} % of the energy exchanged (limit {100 * MAX_ENERGY_RESIDUAL:g} %, "
            f"residual {ledger.residual[s]:.3g} J); " + advice)
        exc.systems = np.flatnonzero(bad).tolist()
        raise exc




class LedgerObserver:
    """Every step: the energy ledger (refdem.model.energy.EnergyLedger), the run's
    largest overlap and the overlap guard (:func:`check_overlap`)."""

    def __init__(self, stepping):
        self.ledger = EnergyLedger()
        self.ledger.start(stepping.state, stepping.scene, stepping.forces)
        self.peak_overlap = stepping.forces.max_overlap

    def observe(self, stepping):
        state, scene, forces = stepping.state, stepping.scene, stepping.forces
        self.ledger.advance(state, scene, forces, scene.dt)
        if forces.max_overlap > self.peak_overlap:
            self.peak_overlap = forces.max_overlap
        check_overlap(state, scene, forces, stepping.steps)

    def absorb(self, stepping, chunk):
        """The same after a compiled backend's chunk of steps (refdem.run.chunked.Chunk):
        its ledger integrals, its largest overlap, the guard at its last step (a chunk
        ends at the first step beyond MAX_OVERLAP)."""
        state, scene, forces = stepping.state, stepping.scene, stepping.forces
        self.ledger.absorb(chunk.work, chunk.last_powers, state, scene, forces)
        if chunk.peak_overlap > self.peak_overlap:
            self.peak_overlap = chunk.peak_overlap
        check_overlap(state, scene, forces, stepping.steps)

    def observers(self):
        return (Observer(1, self.observe, absorb=self.absorb, stop_overlap=MAX_OVERLAP),)


class Recorder:
    """Every ``every`` steps: t (s), x, u (m), the grains' force on the primary (N),
    the energy the grains dissipated (J), E (J) and the ledger residual (J), per system.

    ``system(s)`` returns the records of system s so far; record 0 is the start.
    """

    NAMES = ("x", "u", "primary_force", "dissipated", "energy", "energy_residual")

    def __init__(self, stepping, ledger: EnergyLedger, n_steps, every):
        self.ledger, self.every = ledger, every
        n_rec = n_steps // every + 1
        S = stepping.state.n_systems
        self.t = np.empty(n_rec)
        self.series = {name: np.empty((S, n_rec)) for name in self.NAMES}
        self.count = 0
        self.record(stepping)

    def record(self, stepping):
        state, ledger, k = stepping.state, self.ledger, self.count
        u, _ = stepping.scene.support(state.t)
        self.t[k] = state.t
        s = self.series
        s["x"][:, k] = state.x
        s["u"][:, k] = u
        s["primary_force"][:, k] = stepping.forces.primary_force
        s["dissipated"][:, k] = ledger.dissipated - ledger.totals["dashpot"]
        s["energy"][:, k] = ledger.energy
        s["energy_residual"][:, k] = ledger.residual
        self.count += 1

    def system(self, s):
        """The records of system ``s`` so far: (t, {name: (count,) array}), copies."""
        n = self.count
        return self.t[:n].copy(), {name: a[s, :n].copy() for name, a in self.series.items()}

    def observers(self):
        return (Observer(self.every, self.record),)


class Snapshots:
    """The particles of each system (positions relative to the cavity axis, velocities,
    spins) at the given times (s): ``taken[s]`` is a list of dicts t, pos, vel, omega."""

    def __init__(self, times, stepping):
        self.times = sorted(float(t) for t in times)
        self.taken = [[] for _ in range(stepping.state.n_systems)]
        self.observe(stepping)

    def observe(self, stepping):
        state = stepping.state
        while self.times and self.times[0] <= state.t + 0.5 * stepping.scene.dt:
            rel = state.relative_positions()
            for s, snaps in enumerate(self.taken):
                sel = state.system == s
                snaps.append({"t": state.t, "pos": rel[sel].copy(), "vel": state.vel[sel].copy(),
                              "omega": state.omega[sel].copy()})
            self.times.pop(0)

    def due(self, stepping):
        """The step count of the next snapshot (for a backend that runs many steps per call)."""
        if not self.times:
            return None
        dt = stepping.scene.dt
        ahead = math.ceil((self.times[0] - stepping.state.t) / dt - 0.5)
        return stepping.steps + max(ahead, 1)

    def observers(self):
        return (Observer(1, self.observe, due=self.due),) if self.times else ()


class Guards:
    """Every GUARD_EVERY steps: :func:`check_state`, the progress bar, and
    ``checkpoint()`` at the first of them (the shaking has started: a sweep's worker
    says so in its progress file at once, not ``checkpoint_every`` seconds later) and
    then whenever ``checkpoint_every`` seconds of wall time have passed."""

    def __init__(self, ledger, progress: ProgressBar, checkpoint=None, checkpoint_every=60.0):
        self.ledger, self.progress = ledger, progress
        self.checkpoint, self.checkpoint_every = checkpoint, checkpoint_every
        self.last_checkpoint = None            # none yet: the first guard check calls it

    def observe(self, stepping):
        check_state(stepping.state, stepping.scene, self.ledger, stepping.steps)
        self.progress.update(stepping.state.t)
        if self.checkpoint is not None and (
                self.last_checkpoint is None
                or time.perf_counter() - self.last_checkpoint > self.checkpoint_every):
            self.checkpoint()
            self.last_checkpoint = time.perf_counter()

    def observers(self):
        return (Observer(GUARD_EVERY, self.observe),)
