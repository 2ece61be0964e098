"""refdem: reference discrete element model of a multi-unit particle damper.

Implements M. Saeki, "Analytical study of multi-particle damping", J. Sound
Vib. (2005) in plain NumPy/SciPy. The layers (docs/architecture.md)::

    refdem.model     the paper: one named function per equation (imports only NumPy/SciPy)
    refdem.run       the step loop, packing, simulate, results, analysis, sweeps
    refdem.backends  the backend protocol, the reference, a plain-loop version, the conformance kit
    refdem.studies   refdem bench: speed, precision, shortcuts, LAMMPS comparison
    refdem.interop   LAMMPS input export
    refdem.figures   the paper's figures, plotting
    refdem.cli       the refdem command

The names a user needs are exported here.

refdem says what it does through the loggers under ``"refdem"`` (progress lines and
notes, INFO) and ``warnings`` (what a user must act on); it attaches only a
NullHandler, so a script or notebook shows the lines with its own logging
configuration or with :func:`log_to_stderr` (refdem.run.progress).
"""

import logging as _logging
from importlib import import_module as _import_module

__version__ = "0.1.0"

_logging.getLogger("refdem").addHandler(_logging.NullHandler())

#: The exported names and the module each comes from. They are imported on first use
#: (PEP 562's module ``__getattr__``), so ``import refdem`` costs no NumPy: a tool that
#: only reads ``refdem.__version__`` starts at once, and ``refdem.simulate`` imports the
#: simulator the first time it is looked up.
_EXPORTS = {
    "contact": "refdem.model.contact",
    "params": "refdem.model.params",
    "presets": "refdem.model.presets",
    "binary_impact": "refdem.model.impact",
    "ImpactResult": "refdem.model.impact",
    "DamperConfig": "refdem.model.params",
    "saeki2005": "refdem.model.presets",
    "simulate": "refdem.run.simulate",
    "simulate_batch": "refdem.run.simulate",
    "SimulationResult": "refdem.run.simulate",
    "sweep": "refdem.run.sweep",
    "sweep_points": "refdem.run.sweep",
    "SweepResult": "refdem.run.sweep",
    "log_to_stderr": "refdem.run.progress",
}

#: The exports that are modules (the rest are names defined in their module).
_MODULES = {"contact", "params", "presets"}

__all__ = [*_EXPORTS, "__version__"]


def __getattr__(name: str):
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'refdem' has no attribute {name!r}") from None
    value = (_import_module(module) if name in _MODULES
             else getattr(_import_module(module), name))
    globals()[name] = value   # looked up once: the next access is a plain attribute
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
