"""The backend protocol: what a faster implementation of refdem provides.

refdem's NumPy code is the *reference backend*. A faster backend (Numba,
JAX, C++, CUDA, ...) implements the same two operations on the same data,
and :mod:`refdem.backends.conformance` checks it against the reference:

``compute_forces(state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces``
    The force function of the paper's Eqs. (4)-(8), (12), (13) and the
    right-hand side of Eq. (3). Inputs: a :class:`refdem.model.state.State`
    (N particles, S systems: ``pos``, ``vel``, ``omega`` (N, 3) in m, m/s,
    rad/s; ``x``, ``v`` (S,) of the primary systems; ``system``, ``group``
    (N,) int), a :class:`refdem.model.scene.Scene` (constants: radii, masses,
    contact constants per contact type, cavities), and ``pairs`` (P, 2)
    int64 candidate particle pairs (i < j, sorted; a superset of the pairs
    in contact, as a Verlet list gives). ``vel``, ``omega``, ``v_primary``
    replace the state's velocities when given (the integrator passes
    predicted velocities). Returns :class:`refdem.model.forces.Forces`: ``force``,
    ``torque`` (N, 3) on each particle (contacts + gravity), ``primary_force``
    (S,) x-force of the grains on each primary system (times the scene's
    multiplier N_U in the reduced model), the energy rates
    ``power_damping_pp``, ``power_damping_pw``, ``power_friction_pp``,
    ``power_friction_pw`` (S,) in W (>= 0), ``contact_energy`` (S,) in J,
    ``max_overlap`` (largest overlap / r) and ``n_contacts``.
    Must be pure: no mutation of its arguments.

``step(state, forces, scene, neighbors) -> (State, Forces)`` (optional)
    One time step of length ``scene.dt`` of the coupled system (particles
    and primary systems), given the forces at ``state``; ``neighbors`` is a
    :class:`refdem.model.neighbors.VerletList` (call
    ``neighbors.update(state.relative_positions(), state.group)`` after
    moving the particles to get candidate pairs). ``init(state, scene,
    neighbors) -> Forces`` gives the forces at the initial state. A backend
    without ``step`` is integrated by the reference velocity Verlet with its
    own force function (:func:`stepping_for`).

``advance(state, forces, scene, neighbors, n_steps, stop_overlap) -> Chunk`` (optional)
    Up to ``n_steps`` steps of the backend's ``step`` in one call
    (a compiled loop): returns a :class:`refdem.run.chunked.Chunk` with the
    state and forces after the last step, the number of steps taken, the
    trapezoidal integrals of the energy ledger's powers over them
    (refdem.model.energy.powers) and the powers at the last step, and the
    largest overlap of the steps. It returns early after the first step whose
    ``forces.max_overlap`` exceeds ``stop_overlap``. ``neighbors`` must be left
    as the reference's rebuild rule would leave it (``neighbors.adopt``).
    The chunked step loop (refdem.run.chunked.advance) then returns to Python only
    where an observer is due. Needs ``step`` and ``init`` too.

A backend's float precision is its own business: it receives and returns
float64 NumPy arrays, and the conformance kit states a float32 tolerance
column for backends that compute in single precision inside.

Load a backend from ``"module:attribute"`` with :func:`load_backend` (the
attribute may be an object, a class (instantiated without arguments), or a
module), or by name (``"reference"``, ``"fast"``) with :func:`resolve_backend`;
both live in :mod:`refdem.run.backend` (a run picks its backend there) and are
re-exported here. :data:`refdem.backends.reference.REFERENCE` is the NumPy
reference, :data:`refdem.backends.fast.FAST` the compiled one.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from refdem.model.forces import Forces
from refdem.run.backend import (BACKENDS, backend_name, check_backend, load_backend,
                                resolve_backend, stepping_for)

__all__ = ["Backend", "BACKENDS", "backend_name", "check_backend", "load_backend",
           "resolve_backend", "stepping_for"]


@runtime_checkable
class Backend(Protocol):
    """What a backend provides (see the module docstring); ``step``/``init`` are optional."""

    name: str

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces:
        ...
