"""The backend protocol: what a faster implementation of refdem provides.

refdem's NumPy code is the *reference backend*. A faster backend (Numba,
JAX, C++, CUDA, ...) implements the same two operations on the same data,
and :mod:`refdem.backends.conformance` checks it against the reference:

``compute_forces(state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces``
    The force function of the paper's Eqs. (4)-(8), (12), (13) and the
    right-hand side of Eq. (3). Inputs: a :class:`refdem.model.state.State`
    (N particles, S systems: ``pos``, ``vel``, ``omega`` (N, 3) in m, m/s,
    rad/s; ``x``, ``v`` (S,) of the primary systems; ``system``, ``group``
    (N,) int), a :class:`refdem.model.state.Scene` (constants: radii, masses,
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
    own force function (:func:`integrator_for`).

A backend's float precision is its own business: it receives and returns
float64 NumPy arrays, and the conformance kit states a float32 tolerance
column for backends that compute in single precision inside.

Load a backend from ``"module:attribute"`` with :func:`load_backend` (the
attribute may be an object, a class (instantiated without arguments), or a
module). :data:`refdem.backends.reference.REFERENCE` is the NumPy reference.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path
from typing import Protocol, runtime_checkable

from refdem.model.forces import Forces
from refdem.model.integrate import Integrator, forces_init, velocity_verlet_step


@runtime_checkable
class Backend(Protocol):
    """What a backend provides (see the module docstring); ``step``/``init`` are optional."""

    name: str

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces:
        ...


def backend_name(backend) -> str:
    return str(getattr(backend, "name", None) or type(backend).__name__)


def check_backend(backend):
    """Raise TypeError unless ``backend`` has a callable ``compute_forces`` (and, if any, step/init)."""
    if not callable(getattr(backend, "compute_forces", None)):
        raise TypeError(f"backend {backend!r} has no callable compute_forces(state, scene, pairs, "
                        "vel=None, omega=None, v_primary=None); see refdem.backends.protocol")
    has_step, has_init = callable(getattr(backend, "step", None)), callable(getattr(backend, "init", None))
    if has_step != has_init:
        raise TypeError(f"backend {backend_name(backend)!r} must provide both step and init, or neither")
    return backend


def load_backend(spec: str):
    """The backend named by ``"module:attribute"`` (``"module"`` alone: the module itself).

    ``module`` is an importable name (the current directory is searched too)
    or the path of a ``.py`` file.

    A class is instantiated without arguments. Raises ValueError for a
    malformed spec, ImportError/AttributeError naming what is missing, and
    TypeError if the object is not a backend.
    """
    if not isinstance(spec, str) or not spec or spec.count(":") > 1:
        raise ValueError(f"backend = {spec!r} is not allowed: must be 'module:attribute'")
    module_name, _, attr = spec.partition(":")
    if module_name.endswith(".py"):
        path = Path(module_name)
        if not path.is_file():
            raise ImportError(f"backend {spec!r}: no file {path}")
        loader = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(loader)
        sys.modules[path.stem] = module
        try:
            loader.loader.exec_module(module)
        except BaseException:
            del sys.modules[path.stem]   # no half-imported module left behind
            raise
    else:
        if os.getcwd() not in sys.path and "" not in sys.path:
            sys.path.append(os.getcwd())   # a console script does not search the current directory
        module = importlib.import_module(module_name)
    obj = module
    for part in filter(None, attr.split(".")):
        if not hasattr(obj, part):
            raise AttributeError(f"backend {spec!r}: {module_name} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if isinstance(obj, type):
        obj = obj()
    return check_backend(obj)


def integrator_for(backend) -> Integrator:
    """The (init, step) pair that runs ``backend``: its own, or velocity Verlet with its forces."""
    check_backend(backend)
    if callable(getattr(backend, "step", None)):
        return Integrator(backend.init, backend.step)
    compute = backend.compute_forces
    return Integrator(lambda state, scene, nl: forces_init(state, scene, nl, compute),
                      lambda state, forces, scene, nl: velocity_verlet_step(state, forces, scene, nl,
                                                                            compute))
