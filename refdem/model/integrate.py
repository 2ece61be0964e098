"""Time integrators as (init, step) pairs for the coupled system.

The particles (Eq. 1, translation and rotation) and the primary systems
(Eq. 3, or Eq. 2 in the full model) are advanced together. Write y = (p,
v, w, x, V) for particle positions, velocities, spins and the primary
displacements and velocities, and a(y, t), angular_acc(y, t), A(y, t)
for the accelerations F/m, T/I (Eq. 1) and Eq. (3). In the "prescribed" model the primary
system follows the support motion exactly in every method and at every
stage: x = u(t), V = du/dt.

Four methods, in :data:`INTEGRATORS` (docs/performance.md, "Speed against
error", measures them against each other):

``velocity_verlet`` (default; 1 force evaluation per step, 2nd order)::

    v_half = v_n + (dt/2) a_n                 (particles, spins, primary)
    p_n+1  = p_n + dt v_half
    v_pred = v_half + (dt/2) a_n              (predicted v_n+1)
    a_n+1  = a(p_n+1, v_pred, t_n+1)
    v_n+1  = v_half + (dt/2) a_n+1

  The contact damping (Eq. 4), friction (Eq. 5) and the primary dashpot
  depend on velocity; evaluating them at the predicted velocity keeps the
  scheme second order (the half-step velocity alone would make them first
  order).

``symplectic_euler`` (semi-implicit Euler; 1 evaluation, 1st order)::

    v_n+1 = v_n + dt a(p_n, v_n, t_n)         (particles, spins, primary)
    p_n+1 = p_n + dt v_n+1

  Symplectic for position-only forces; the forces returned are those of
  the new state itself, at its own velocities.

``gear`` (Gear's 5-value predictor-corrector for second-order equations,
  as in Allen & Tildesley, Computer Simulation of Liquids (1987), Sec. 3.2
  and Appendix E, fiche F.2, after Gear, Numerical Initial Value Problems
  in ODEs (1971); 1 evaluation per step, see :func:`gear_step`).

``rk4`` (classic Runge-Kutta; 4 evaluations per step, 4th order for
  smooth forces, see :func:`rk4_step`).

The Hertz force K delta^(3/2) is not smooth at first touch (its second
derivative in time is infinite there) and the Tsuji damping
c delta^(1/4) d(delta)/dt even less (its first derivative is infinite), so
on impacts every method converges more slowly than its order says: the
restitution error of a damped impact falls as about dt^(5/4) whatever the
method (refdem.model.impact measures it for velocity Verlet).

An integrator is a pair ``init(state, scene, neighbors) -> forces`` and
``step(state, forces, scene, neighbors) -> (state, forces)``; ``neighbors``
is a :class:`refdem.model.neighbors.VerletList`, updated inside the step after
the positions move (at every stage for RK4). ``forces`` are those the step
evaluated last (the ledger, the overlap guard and the recorders read
them): at the new state for velocity Verlet (at the predicted velocity),
symplectic Euler and RK4, at the *predicted* state for Gear. Each init and
step also accepts ``compute``, the force function (default
:func:`refdem.model.forces.compute_forces`), so that a faster backend's forces
can be integrated by the same methods (refdem.backends.protocol).

What a method carries between steps beyond (p, v, w, x, V) lives in
``State.integrator_state``: None for the one-step methods, a
:class:`GearHistory` for Gear. The simulate loop passes the State from step
to step, so it survives there; snapshots, recorders and checkpoints read
only pos, vel, omega, x, v and never need it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from refdem.model.forces import compute_forces


def primary_acceleration(state, scene, forces, v=None):
    """dv/dt of each primary system, paper Eq. (3) (Eq. 2 in the full model), (S,) in m/s^2.

    M x'' + c (x' - u') + k (x - u) = N_U F_u: (F - c (v - du/dt) - k (x - u)) / M
    with F = forces.primary_force (N, already times the scene's multiplier:
    N_U in the reduced model, Eq. 3; 1 in the full model, Eq. 2).
    ``v`` (default state.v) is the velocity used in the dashpot term.
    """
    v = state.v if v is None else v
    u, du = scene.support(state.t)
    return (forces.primary_force - scene.primary_damping * (v - du)
            - scene.primary_stiffness * (state.x - u)) / scene.primary_mass


def particle_accelerations(scene, forces):
    """Accelerations of the grains, paper Eq. (1): (F/m, T/I), each (N, 3).

    m p'' = F - m g and I phi' = T: forces.force already holds the contact
    forces and gravity (N), forces.torque the torques (N m); m (kg) and
    I = (2/5) m r^2 (kg m^2) are the scene's. Returns (m/s^2, rad/s^2).
    """
    return forces.force / scene.m, forces.torque / scene.inertia


def accelerations(state, scene, forces, v_primary=None):
    """(a, angular_acc, A): grains (Eq. 1) and primary systems (Eq. 3), or d^2u/dt^2
    when the cavities are prescribed to follow the support."""
    a, angular_acc = particle_accelerations(scene, forces)
    if scene.prescribed:
        A = scene.support_acceleration(state.t)
    else:
        A = primary_acceleration(state, scene, forces, v_primary)
    return a, angular_acc, A


def _evaluate(state, scene, neighbors, compute, **velocities):
    """Update the neighbour list at the state's positions and compute the forces there."""
    pairs = neighbors.update(state.relative_positions(), state.group)
    return compute(state, scene, pairs, **velocities)


def forces_init(state, scene, neighbors, compute=compute_forces):
    """Forces at the initial state (builds the neighbour list); the init of every method."""
    return _evaluate(state, scene, neighbors, compute)


# ---------------------------------------------------------------------------
# Velocity Verlet
# ---------------------------------------------------------------------------

def velocity_verlet_step(state, forces, scene, neighbors, compute=compute_forces):
    """One velocity-Verlet step of the coupled system; returns (state, forces).

    Module docstring for the equations: 2nd order, 1 force evaluation per
    step, the velocity-dependent forces at the predicted velocity.
    """
    dt = scene.dt
    a, angular_acc, A = accelerations(state, scene, forces)
    half = 0.5 * dt
    vel_h = state.vel + half * a
    om_h = state.omega + half * angular_acc
    t_new = state.t + dt
    pos_new = state.pos + dt * vel_h
    if scene.prescribed:
        x_new, v_new_exact = scene.support(t_new)
        v_h = v_pred = v_new_exact
    else:
        v_h = state.v + half * A
        x_new = state.x + dt * v_h
        v_pred = v_h + half * A
    vel_pred = vel_h + half * a
    om_pred = om_h + half * angular_acc
    mid = state.replace(t=t_new, pos=pos_new, vel=vel_h, omega=om_h, x=x_new, v=v_h)
    new_forces = _evaluate(mid, scene, neighbors, compute, vel=vel_pred, omega=om_pred,
                           v_primary=v_pred)
    a_n, angular_acc_n, A_n = accelerations(mid, scene, new_forces, v_pred)
    v_new = v_h if scene.prescribed else v_h + half * A_n
    new_state = mid.replace(vel=vel_h + half * a_n, omega=om_h + half * angular_acc_n, v=v_new)
    return new_state, new_forces


# ---------------------------------------------------------------------------
# Symplectic (semi-implicit) Euler
# ---------------------------------------------------------------------------

def symplectic_euler_step(state, forces, scene, neighbors, compute=compute_forces):
    """One semi-implicit Euler step; returns (state, forces at the new state).

    v_n+1 = v_n + dt a(y_n, t_n), p_n+1 = p_n + dt v_n+1 for the particles'
    velocities and positions, spins (w_n+1 = w_n + dt angular_acc_n) and the
    primary systems (V, x) alike. 1st order; 1 force evaluation per step
    (``forces`` must be those at ``state``, as init and every step return).
    """
    dt = scene.dt
    a, angular_acc, A = accelerations(state, scene, forces)
    t_new = state.t + dt
    vel = state.vel + dt * a
    omega = state.omega + dt * angular_acc
    pos = state.pos + dt * vel
    if scene.prescribed:
        x, v = scene.support(t_new)
    else:
        v = state.v + dt * A
        x = state.x + dt * v
    new = state.replace(t=t_new, pos=pos, vel=vel, omega=omega, x=x, v=v)
    return new, _evaluate(new, scene, neighbors, compute)


# ---------------------------------------------------------------------------
# Gear predictor-corrector
# ---------------------------------------------------------------------------

#: Corrector coefficients c_0..c_4 of Gear's 5-value method for second-order
#: equations r'' = f(r, r'), in time-step-scaled variables (r, dt r',
#: dt^2/2 r'', dt^3/6 r''', dt^4/24 r''''): Gear (1971); Allen & Tildesley
#: (1987), Table E.2 and fiche F.2, give 19/120, 3/4, 1, 1/2, 1/12 for forces
#: of the positions only, and c_0 = 19/90 when the forces depend on the
#: velocities too, as the contact damping, friction and the primary dashpot
#: do here; refdem uses 19/90.
GEAR_COEFFICIENTS = (19.0 / 90.0, 3.0 / 4.0, 1.0, 1.0 / 2.0, 1.0 / 12.0)
#: c_0 of the position-only variant (kept for reference; not used).
GEAR_C0_POSITION_ONLY = 19.0 / 120.0


class GearHistory(NamedTuple):
    """Higher time derivatives the Gear method carries between steps (unscaled, SI).

    acc, jerk, snap: (N, 3) d^2p/dt^2, d^3p/dt^3, d^4p/dt^4 of the particle
    centres (m/s^2, m/s^3, m/s^4); spin_acc, spin_jerk, spin_snap: (N, 3) the
    first three time derivatives of the angular velocity; primary_acc,
    primary_jerk, primary_snap: (S,) those of the primary displacement x
    (zeros, unused, in the prescribed model). Positions and velocities are
    the State's own (pos, vel, omega, x, v), so a State whose velocities are
    changed between steps (the settling of refdem.run.packing damps them) keeps
    a consistent history.
    """

    acc: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    spin_acc: np.ndarray
    spin_jerk: np.ndarray
    spin_snap: np.ndarray
    primary_acc: np.ndarray
    primary_jerk: np.ndarray
    primary_snap: np.ndarray


def gear_history_start(state, scene, forces) -> GearHistory:
    """The history of a start: the accelerations of ``forces``, zero higher derivatives.

    The classic start of the method (Allen & Tildesley, Sec. 3.2): the
    missing third and fourth derivatives cost a start-up error of the first
    few steps.
    """
    a, angular_acc, A = accelerations(state, scene, forces)
    A = np.zeros_like(state.x) if scene.prescribed else A
    return GearHistory(a, np.zeros_like(a), np.zeros_like(a), angular_acc,
                       np.zeros_like(angular_acc), np.zeros_like(angular_acc), A, np.zeros_like(A), np.zeros_like(A))


def _gear_predict(r, v, a, b, c, dt):
    """Taylor (Pascal-triangle) predictor of (r, r', r'', r''', r''''); r may be None."""
    c1, c2, c3 = dt, dt * dt / 2.0, dt ** 3 / 6.0
    r_p = None if r is None else r + c1 * v + c2 * a + c3 * b + (dt ** 4 / 24.0) * c
    return r_p, v + c1 * a + c2 * b + c3 * c, a + c1 * b + c2 * c, b + c1 * c, c


def _gear_correct(r_p, v_p, a_p, b_p, c_p, a_eval, dt):
    """Gear corrector in unscaled variables: each value += c_i (dt^2/2)/(dt^i/i!) (a_eval - a_p)."""
    g0, g1, _, g3, g4 = GEAR_COEFFICIENTS
    d = a_eval - a_p
    r = None if r_p is None else r_p + (g0 * dt * dt / 2.0) * d
    return r, v_p + (g1 * dt / 2.0) * d, a_eval, b_p + (3.0 * g3 / dt) * d, c_p + (12.0 * g4 / dt ** 2) * d


def gear_step(state, forces, scene, neighbors, compute=compute_forces):
    """One step of Gear's 5-value predictor-corrector; returns (state, forces at the prediction).

    Predict every value by its Taylor series to 4th order (the Pascal
    triangle in scaled variables)::

        p_P = p + dt v + dt^2/2 a + dt^3/6 b + dt^4/24 c
        v_P = v + dt a + dt^2/2 b + dt^3/6 c
        a_P = a + dt b + dt^2/2 c,   b_P = b + dt c,   c_P = c

    evaluate the accelerations once at the prediction, a_E = a(p_P, v_P,
    t_n+1) (the velocity-dependent forces at the predicted velocities), and
    correct with D = a_E - a_P::

        p = p_P + c0 dt^2/2 D,   v = v_P + c1 dt/2 D,   a = a_E,
        b = b_P + c3 (3/dt) D,   c = c_P + c4 (12/dt^2) D

    with c = :data:`GEAR_COEFFICIENTS` (19/90, 3/4, 1, 1/2, 1/12). The
    spins are treated as the velocities of an orientation angle that no
    force depends on (spheres): the same predictor and corrector rows
    without the position row, so translation and rotation are advanced at
    the same order and with the same coefficients. The primary system's x
    is a second-order equation like p (its acceleration from Eq. 3 at x_P,
    V_P); in the prescribed model x = u(t) exactly.

    One force evaluation per step. The history (a, b, c of p, w and x) is
    carried in ``state.integrator_state`` (:class:`GearHistory`); a State
    without one starts it from ``forces`` (:func:`gear_history_start`). The
    forces returned are those evaluated at the *predicted* state (the
    method's only evaluation; the corrected state differs from it by
    c0 dt^2/2 D in position). Formally 4th order for smooth forces with
    position-only coefficients; with 19/90 and the non-smooth Hertz contact
    the measured orders are lower (tests/test_integrators.py,
    docs/performance.md).
    """
    dt = scene.dt
    h = state.integrator_state
    if not isinstance(h, GearHistory):
        h = gear_history_start(state, scene, forces)
    t_new = state.t + dt
    pos_p, vel_p, a_p, b_p, c_p = _gear_predict(state.pos, state.vel, h.acc, h.jerk, h.snap, dt)
    _, om_p, al_p, alb_p, alc_p = _gear_predict(None, state.omega, h.spin_acc, h.spin_jerk,
                                                h.spin_snap, dt)
    if scene.prescribed:
        x_p, v_p = scene.support(t_new)
    else:
        x_p, v_p, A_p, Ab_p, Ac_p = _gear_predict(state.x, state.v, h.primary_acc,
                                                   h.primary_jerk, h.primary_snap, dt)
    pred = state.replace(t=t_new, pos=pos_p, vel=vel_p, omega=om_p, x=x_p, v=v_p)
    new_forces = _evaluate(pred, scene, neighbors, compute)
    a_e, al_e, A_e = accelerations(pred, scene, new_forces)
    pos, vel, a, b, c = _gear_correct(pos_p, vel_p, a_p, b_p, c_p, a_e, dt)
    _, omega, al, alb, alc = _gear_correct(None, om_p, al_p, alb_p, alc_p, al_e, dt)
    if scene.prescribed:
        x, v = x_p, v_p
        A, Ab, Ac = h.primary_acc, h.primary_jerk, h.primary_snap
    else:
        x, v, A, Ab, Ac = _gear_correct(x_p, v_p, A_p, Ab_p, Ac_p, A_e, dt)
    hist = GearHistory(a, b, c, al, alb, alc, A, Ab, Ac)
    new = pred.replace(pos=pos, vel=vel, omega=omega, x=x, v=v, integrator_state=hist)
    return new, new_forces


# ---------------------------------------------------------------------------
# Classic Runge-Kutta
# ---------------------------------------------------------------------------

def _rk_stage(state, scene, dt_stage, k, t_stage):
    """y_n + dt_stage * k at time t_stage; k = (vel, a, angular_acc, V, A) derivatives."""
    vel, a, angular_acc, V, A = k
    if scene.prescribed:
        x, v = scene.support(t_stage)
    else:
        x, v = state.x + dt_stage * V, state.v + dt_stage * A
    return state.replace(t=t_stage, pos=state.pos + dt_stage * vel, vel=state.vel + dt_stage * a,
                         omega=state.omega + dt_stage * angular_acc, x=x, v=v)


def _rk_slope(state, scene, forces):
    a, angular_acc, A = accelerations(state, scene, forces)
    return state.vel, a, angular_acc, state.v, A


def rk4_step(state, forces, scene, neighbors, compute=compute_forces):
    """One classic 4th-order Runge-Kutta step; returns (state, forces at the new state).

    For y' = f(y, t) with y = (p, v, w, x, V), f = (v, a, angular_acc, V, A)::

        k1 = f(y_n, t_n)                    (``forces``: those at y_n)
        k2 = f(y_n + dt/2 k1, t_n + dt/2)
        k3 = f(y_n + dt/2 k2, t_n + dt/2)
        k4 = f(y_n + dt k3,   t_n + dt)
        y_n+1 = y_n + dt/6 (k1 + 2 k2 + 2 k3 + k4)

    The neighbour list is updated at every stage's positions; the
    velocity-dependent forces use each stage's own velocities. In the
    prescribed model each stage has x = u(t_stage), V = du/dt(t_stage).
    4 force evaluations per step: k2, k3, k4 and the forces at y_n+1, which
    are returned and are the next step's k1. 4th order for smooth forces.
    """
    dt = scene.dt
    t0 = state.t
    k1 = _rk_slope(state, scene, forces)
    s2 = _rk_stage(state, scene, 0.5 * dt, k1, t0 + 0.5 * dt)
    k2 = _rk_slope(s2, scene, _evaluate(s2, scene, neighbors, compute))
    s3 = _rk_stage(state, scene, 0.5 * dt, k2, t0 + 0.5 * dt)
    k3 = _rk_slope(s3, scene, _evaluate(s3, scene, neighbors, compute))
    s4 = _rk_stage(state, scene, dt, k3, t0 + dt)
    k4 = _rk_slope(s4, scene, _evaluate(s4, scene, neighbors, compute))
    k = tuple((p + 2.0 * q + 2.0 * r + s) / 6.0 for p, q, r, s in zip(k1, k2, k3, k4))
    new = _rk_stage(state, scene, dt, k, t0 + dt)
    return new, _evaluate(new, scene, neighbors, compute)


class Integrator(NamedTuple):
    """An (init, step) pair; ``evaluations`` force evaluations per step, ``order`` for smooth forces."""

    init: callable
    step: callable
    evaluations: int = 1
    order: int = 2


INTEGRATORS = {
    "velocity_verlet": Integrator(forces_init, velocity_verlet_step, 1, 2),
    "symplectic_euler": Integrator(forces_init, symplectic_euler_step, 1, 1),
    "gear": Integrator(forces_init, gear_step, 1, 4),
    "rk4": Integrator(forces_init, rk4_step, 4, 4),
}


# ---------------------------------------------------------------------------
# The step loop
# ---------------------------------------------------------------------------

class Observer(NamedTuple):
    """A callable the step loop calls after every ``every``-th step (counted from the
    loop's start: Stepping.steps), ``observe(stepping) -> bool | None``; True stops
    the loop after this step. Recorders, guards, checkpoints, progress bars and end
    conditions (refdem.run.observers) are observers; an exception raised by one
    stops the loop and propagates. (A run's observers, refdem.run.chunked.Observer,
    carry more fields for a compiled backend's loop; :func:`advance` reads these two.)
    """

    every: int
    observe: callable


@dataclass
class Stepping:
    """What the step loop advances: the state, the forces at it, its scene and
    neighbour list, and the step function; ``steps`` counts the steps taken.

    ``step(state, forces, scene, neighbors) -> (state, forces)`` is an
    integrator's step (:data:`INTEGRATORS`) or a backend's.
    """

    state: object
    forces: object
    scene: object
    neighbors: object
    step: callable
    steps: int = 0

    @classmethod
    def start(cls, state, scene, neighbors, integrator="velocity_verlet", compute=compute_forces):
        """Stepping of ``state`` with one of :data:`INTEGRATORS` (a name, or an
        :class:`Integrator`) and the force function ``compute``; evaluates the first forces."""
        integ = INTEGRATORS[integrator] if isinstance(integrator, str) else integrator
        if compute is compute_forces:
            forces, step = integ.init(state, scene, neighbors), integ.step
        else:
            forces = integ.init(state, scene, neighbors, compute=compute)

            def step(state, forces, scene, neighbors):
                return integ.step(state, forces, scene, neighbors, compute=compute)
        return cls(state, forces, scene, neighbors, step)


def advance(stepping: Stepping, n_steps: int, observers=()) -> bool:
    """The step loop: up to ``n_steps`` steps of ``stepping``, calling the observers.

    After each step, every :class:`Observer` whose ``every`` divides
    ``stepping.steps`` is called, in order. Returns True if an observer stopped
    the loop, False after ``n_steps`` steps. The model's binary impacts
    (refdem.model.impact) run it; a run (simulate, packing, the conformance kit,
    the studies) runs it through refdem.run.chunked.advance, which takes a
    compiled backend's steps in chunks between the observer calls instead.
    """
    scene, neighbors, step = stepping.scene, stepping.neighbors, stepping.step
    for _ in range(n_steps):
        # observers may replace the state (packing damps the velocities), so it is read back
        stepping.state, stepping.forces = step(stepping.state, stepping.forces, scene, neighbors)
        stepping.steps += 1
        for o in observers:
            if stepping.steps % o.every == 0 and o.observe(stepping):
                return True
    return False
