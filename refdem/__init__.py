"""refdem: reference discrete element model of a multi-unit particle damper.

Implements M. Saeki, "Analytical study of multi-particle damping", J. Sound
Vib. (2005) in plain NumPy/SciPy. See docs/theory.md for each equation and
the function that implements it.
"""

from . import contact, params, presets
from .impact import ImpactResult, binary_impact

__version__ = "0.1.0"

__all__ = ["contact", "params", "presets", "binary_impact", "ImpactResult", "__version__"]
