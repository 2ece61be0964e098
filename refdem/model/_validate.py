"""Input checks shared by every public function and dataclass.

Each check raises a ``ValueError`` whose message names the parameter, the
offending value and the allowed range, e.g.::

    ValueError: Particle.diameter = -0.006 is out of range: must be > 0 (m)

Array arguments are checked element-wise; the message then quotes the first
offending element.
"""

from __future__ import annotations

import math

import numpy as np


def _describe_range(lo, hi, lo_open, hi_open) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts) if parts else "finite"


def check_range(name: str, value, lo=None, hi=None, *, lo_open=False, hi_open=False,
                unit: str = "", allow_inf: bool = False):
    """Return ``value`` as a float (or float array) after checking lo <= value <= hi.

    ``lo_open``/``hi_open`` make the bound strict. NaN is always refused and
    infinity is refused unless ``allow_inf``. Raises ValueError naming
    ``name``, the value and the allowed range.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} is not allowed: must be a real number") from None
    bad = np.isnan(arr)
    if not allow_inf:
        bad |= np.isinf(arr)
    if lo is not None:
        bad |= (arr <= lo) if lo_open else (arr < lo)
    if hi is not None:
        bad |= (arr >= hi) if hi_open else (arr > hi)
    if np.any(bad):
        first = float(arr[bad].flat[0]) if arr.ndim else float(arr)
        where = "" if arr.ndim == 0 else f" (element {int(np.flatnonzero(bad.ravel())[0])})"
        rng = _describe_range(lo, hi, lo_open, hi_open)
        unit_txt = f" ({unit})" if unit else ""
        raise ValueError(f"{name} = {first!r}{where} is out of range: must be {rng}{unit_txt}")
    if arr.ndim == 0:
        return float(arr)
    return arr


def check_choice(name: str, value, choices):
    """Check that ``value`` is one of ``choices``; ValueError otherwise."""
    if value not in choices:
        raise ValueError(f"{name} = {value!r} is not allowed: must be one of {sorted(choices)!r}")
    return value


def check_int(name: str, value, lo=None, hi=None):
    """Check that ``value`` is an integer in [lo, hi]; ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} = {value!r} is not allowed: must be an integer")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        rng = _describe_range(lo, hi, False, False)
        raise ValueError(f"{name} = {value!r} is out of range: must be an integer {rng}")
    return value
