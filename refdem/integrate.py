"""Time integrators as (init, step) pairs for the coupled system.

The particles (Eq. 1, translation and rotation) and the primary systems
(Eq. 3, or Eq. 2 in the full model) are advanced together.

Velocity Verlet (default)::

    v_half = v_n + (dt/2) a_n                 (particles, spins, primary)
    p_n+1  = p_n + dt v_half
    v_pred = v_half + (dt/2) a_n              (predicted v_n+1)
    a_n+1  = a(p_n+1, v_pred, t_n+1)
    v_n+1  = v_half + (dt/2) a_n+1

The contact damping (Eq. 4), friction (Eq. 5) and the primary dashpot
depend on velocity; evaluating them at the predicted velocity keeps the
scheme second order (the half-step velocity alone would make them first
order). In the "prescribed" model the primary system follows the support
motion exactly: x = u(t), v = du/dt.

An integrator is a pair ``init(state, scene, neighbors) -> forces`` and
``step(state, forces, scene, neighbors) -> (state, forces)``; ``neighbors``
is a :class:`refdem.neighbors.VerletList`, updated inside the step after
the positions move. Each takes an optional ``compute`` (default
:func:`refdem.forces.compute_forces`): the force function, so the same
integrator runs any backend's forces (refdem.backend).
"""

from __future__ import annotations

from typing import NamedTuple

from .forces import compute_forces


def primary_acceleration(state, scene, forces, v=None):
    """dv/dt of each primary system from Eq. (3): (F - c(v - du/dt) - k(x - u))/M, (S,).

    ``v`` (default state.v) is the velocity used in the dashpot term.
    """
    v = state.v if v is None else v
    u, du = scene.support(state.t)
    return (forces.primary_force - scene.primary_damping * (v - du)
            - scene.primary_stiffness * (state.x - u)) / scene.primary_mass


def _accelerations(state, scene, forces, v_primary=None):
    a = forces.force / scene.m
    alpha = forces.torque / scene.inertia
    if scene.prescribed:
        A = scene.support_acceleration(state.t)
    else:
        A = primary_acceleration(state, scene, forces, v_primary)
    return a, alpha, A


def velocity_verlet_init(state, scene, neighbors, compute=compute_forces):
    """Forces at the initial state (builds the neighbour list)."""
    pairs = neighbors.update(state.relative_positions(), state.group)
    return compute(state, scene, pairs)


def velocity_verlet_step(state, forces, scene, neighbors, compute=compute_forces):
    """One velocity-Verlet step of the coupled system; returns (state, forces)."""
    dt = scene.dt
    a, alpha, A = _accelerations(state, scene, forces)
    half = 0.5 * dt
    vel_h = state.vel + half * a
    om_h = state.omega + half * alpha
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
    om_pred = om_h + half * alpha
    mid = state.replace(t=t_new, pos=pos_new, vel=vel_h, omega=om_h, x=x_new, v=v_h)
    pairs = neighbors.update(mid.relative_positions(), mid.group)
    new_forces = compute(mid, scene, pairs, vel=vel_pred, omega=om_pred, v_primary=v_pred)
    a_n, alpha_n, A_n = _accelerations(mid, scene, new_forces, v_pred)
    v_new = v_h if scene.prescribed else v_h + half * A_n
    new_state = mid.replace(vel=vel_h + half * a_n, omega=om_h + half * alpha_n, v=v_new)
    return new_state, new_forces


class Integrator(NamedTuple):
    """An (init, step) pair."""

    init: callable
    step: callable


INTEGRATORS = {"velocity_verlet": Integrator(velocity_verlet_init, velocity_verlet_step)}
