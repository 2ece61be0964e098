"""Input checks shared by every public function and dataclass.

Each check raises a :class:`ParameterError` (a ``ValueError``) whose message
names the parameter, the offending value and the allowed range, e.g.::

    ParameterError: Particle.diameter = -0.006 is out of range: must be > 0 (m)

and whose attributes carry the same facts for a program to read:
``field`` ("Particle.diameter"), ``value`` (-0.006) and ``allowed``
("> 0 (m)").

Array arguments are checked element-wise; the message then quotes the first
offending element.
"""

from __future__ import annotations

import math

import numpy as np


class ParameterError(ValueError):
    """A parameter out of its allowed range (or of the wrong kind).

    field: the name of the parameter: "Class.field" for a dataclass field
        (e.g. "Numerics.duration"), the class name alone for a check across
        the fields of one class (e.g. "Filling"), or a function argument's
        name (e.g. "v").
    value: the offending value (for an array, its first offending element;
        for a check across fields, a dict of the fields involved).
    allowed: text of what is allowed, e.g. "> 0 (Hz)" or "one of ['cos', 'sin']".
    related: other fields ("Class.field") the check depends on (for a check
        across fields), else ().

    The message (``str(exc)``) states the same in one line.
    """

    def __init__(self, message: str, *, field: str = "", value=None, allowed: str = "",
                 related: tuple = ()):
        # defaults only so that pickle (which calls ParameterError(message) and then
        # restores the attributes) works: every raise site gives field and allowed
        super().__init__(message)
        self.field = field
        self.value = value
        self.allowed = allowed
        self.related = tuple(related)


def _describe_range(lo, hi, lo_open, hi_open) -> str:
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts) if parts else "finite"


def _type_name(value) -> str:
    return type(value).__name__


def _not_number(name: str, value, what: str = "a real number"):
    return ParameterError(f"{name} = {value!r} is not allowed: must be {what} "
                          f"(got {_type_name(value)})", field=name, value=value, allowed=what)


def _refused_kind(value) -> bool:
    """True for values that numpy would convert to a number but are not one: None
    (numpy makes it NaN: ``--set excitation.frequency=null`` read as "= nan"), a bool
    (Python or numpy), a str or bytes (``"1e-5"`` is text, not 1e-5), or an array or
    list holding any of those."""
    if value is None or isinstance(value, (bool, np.bool_, str, bytes)):
        return True
    if isinstance(value, (list, tuple, np.ndarray)):
        arr = np.asarray(value, dtype=object) if not isinstance(value, np.ndarray) else value
        if arr.dtype.kind in "bUSV":
            return True
        if arr.dtype.kind == "O":
            return any(v is None or isinstance(v, (bool, np.bool_, str, bytes, list, tuple))
                       for v in arr.ravel())
    return False


def check_range(name: str, value, lo=None, hi=None, *, lo_open=False, hi_open=False,
                unit: str = "", allow_inf: bool = False, scalar: bool = False):
    """Return ``value`` as a float (or float array) after checking lo <= value <= hi.

    ``lo_open``/``hi_open`` make the bound strict. NaN is always refused and
    infinity is refused unless ``allow_inf``. A bool (Python or numpy), a str
    or bytes (even "1e-5") and arrays of them are not numbers and are refused;
    with ``scalar=True`` (the dataclass fields) so is a list or an array of any
    shape but (). Raises ParameterError naming ``name``, the value (and its type
    when of the wrong kind) and the allowed range.
    """
    if _refused_kind(value):
        raise _not_number(name, value)
    if scalar and (isinstance(value, (list, tuple, dict, set)) or np.ndim(value) != 0):
        raise _not_number(name, value, "a real number (a scalar, not a list or array)")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise _not_number(name, value) from None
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
        raise ParameterError(f"{name} = {first!r}{where} is out of range: must be {rng}{unit_txt}",
                             field=name, value=first, allowed=f"{rng}{unit_txt}")
    if arr.ndim == 0:
        return float(arr)
    return arr


def check_choice(name: str, value, choices):
    """Check that ``value`` is one of ``choices``; ParameterError otherwise."""
    if value not in choices:
        allowed = f"one of {sorted(choices)!r}"
        raise ParameterError(f"{name} = {value!r} is not allowed: must be {allowed}",
                             field=name, value=value, allowed=allowed)
    return value


def check_int(name: str, value, lo=None, hi=None):
    """Check that ``value`` is an integer in [lo, hi]; ParameterError otherwise.

    An int or numpy integer, or a float with an integral value (3.0, as JSON may
    write it); a bool, a str, a list or a fractional float is refused, the
    message naming its type."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        if (isinstance(value, (float, np.floating)) and not isinstance(value, np.bool_)
                and math.isfinite(value) and float(value).is_integer()):
            value = int(value)
        else:
            raise _not_number(name, value, "an integer")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        allowed = f"an integer {_describe_range(lo, hi, False, False)}"
        raise ParameterError(f"{name} = {value!r} is out of range: must be {allowed}",
                             field=name, value=value, allowed=allowed)
    return value
