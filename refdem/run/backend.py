"""Which backend a run uses: names, loading, and the Stepping that drives it.

A run (refdem.run.simulate, refdem.run.sweep) takes ``backend=``: None or
``"reference"`` (the model's own NumPy code, the default), ``"fast"`` (the
compiled backend, refdem.backends.fast, ``pip install 'refdem[fast]'``), a
``"module:attribute"`` spec of any backend implementing the protocol of
refdem.backends.protocol, or a backend object. Names are looked up in
:data:`BACKENDS`, a table of ``"module:attribute"`` specs loaded by name at
run time, like a plugin's entry point: the run layer does not import the
backends package (tests/test_layers.py), it only knows where to find it.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from pathlib import Path

from refdem.model.integrate import Stepping
from refdem.run.chunked import ChunkedStepping

#: Backend names and the ``"module:attribute"`` each is loaded from
#: (None: the model's own integrators, no backend object).
BACKENDS = {"reference": None, "fast": "refdem.backends.fast:FAST"}
REFERENCE_NAME = "refdem-numpy"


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
    if callable(getattr(backend, "advance", None)) and not has_step:
        raise TypeError(f"backend {backend_name(backend)!r} provides advance but not step and init")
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


def resolve_backend(spec):
    """The backend object of ``spec`` (module docstring), or None for the reference.

    Raises ValueError for an unknown name, ImportError (with the install
    command) when the fast backend's Numba is missing.
    """
    if spec is None or spec == "reference":
        return None
    if isinstance(spec, str):
        if spec in BACKENDS:
            return load_backend(BACKENDS[spec])
        if ":" not in spec:
            raise ValueError(f"backend = {spec!r} is not allowed: must be one of "
                             f"{sorted(BACKENDS)} or 'module:attribute'")
        return load_backend(spec)
    return check_backend(spec)


def backend_label(backend) -> str:
    """The name a result records: the backend's ``name`` (refdem-numpy for the reference)."""
    return REFERENCE_NAME if backend is None else backend_name(backend)


def warm_up(backend) -> dict:
    """Compile (or load) a backend's code before a run, when its module offers
    ``warm_up() -> dict`` (refdem.backends.fast: {'seconds', 'cached', ...}); {} otherwise,
    and for the reference (None)."""
    if backend is None:
        return {}
    hook = getattr(sys.modules.get(type(backend).__module__), "warm_up", None)
    return hook() if callable(hook) else {}


def backend_code_hash(backend) -> str:
    """A hash of the source of the package (or module) that defines ``backend``'s class:
    part of a sweep point's name (refdem.run.sweep.point_id), so that a changed backend
    recomputes its points as a changed model does."""
    import hashlib
    module = sys.modules.get(type(backend).__module__)
    path = Path(getattr(module, "__file__", "") or "")
    files = sorted(path.parent.glob("*.py")) if path.name == "__init__.py" else [path]
    h = hashlib.sha256()
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def check_integrator(backend, integrator) -> None:
    """ValueError unless ``backend`` can run ``integrator``: a backend with its own step runs
    its own method only (its ``integrator`` attribute, default velocity Verlet)."""
    if backend is None or not callable(getattr(backend, "step", None)):
        return
    own = getattr(backend, "integrator", "velocity_verlet")
    if own != integrator:
        raise ValueError(f"numerics.integrator = {integrator!r} is not allowed with backend "
                         f"{backend_name(backend)!r}: it implements {own!r} only")


def stepping_for(backend, state, scene, neighbors, integrator="velocity_verlet") -> Stepping:
    """The Stepping of ``state`` run by ``backend`` (None: the model's ``integrator``).

    A backend with ``step`` runs its own method, which must be the one named
    by ``integrator`` (its ``integrator`` attribute, default velocity Verlet;
    ValueError otherwise); with ``advance`` too, the Stepping is a
    :class:`refdem.run.chunked.ChunkedStepping`, whose loop
    (refdem.run.chunked.advance) uses it for chunks of steps. A backend with only ``compute_forces`` is integrated by
    the model's ``integrator`` with its forces.
    """
    if backend is None:
        return Stepping.start(state, scene, neighbors, integrator)
    check_backend(backend)
    if not callable(getattr(backend, "step", None)):
        return Stepping.start(state, scene, neighbors, integrator, compute=backend.compute_forces)
    check_integrator(backend, integrator)
    forces = backend.init(state, scene, neighbors)
    multistep = getattr(backend, "advance", None)
    if callable(multistep):
        return ChunkedStepping(state, forces, scene, neighbors, backend.step, multistep=multistep)
    return Stepping(state, forces, scene, neighbors, backend.step)
