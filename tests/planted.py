"""Backends with planted errors, built from outside the shipped code.

The shipped backends hold no deliberate-error switch (tests/test_scalar_law.py
checks it). To show that the conformance kit rejects a wrong backend, the
tests build one here, as the physics mutation suite (``python -m
tests.maintenance.mutants``) builds its mutants: the source text of a shipped module
is copied, one line of it is replaced by its broken version (the line must
occur exactly once, else :class:`StalePlantedError` says the list is stale),
the copy is written to a temporary directory and imported as a fresh module
(named ``_planted_*``, never ``refdem.*``), and wrapped as a backend.

The sources: ``law`` refdem/backends/scalar_law.py (the scalar contact law
that both backends run), ``loop`` refdem/backends/loop.py, ``kernels``
refdem/backends/fast/kernels.py, read from the refdem that is imported (so a
mutation run's copy plants its errors in its own sources).

* :func:`planted_loop` (plain Python, built in milliseconds): one error per
  copy, its lines simply replaced, for the errors of :data:`LOOP_ERRORS`
  (those of the law and of the loop backend's sums).
* :func:`planted_fast` every error of :data:`PLANTED` in one compiled copy
  of the kernels (and of the law): each broken line is put under
  ``if planted == K:`` (the original under ``else:``), and ``planted`` is a
  run-time value, an extra entry FL_PLANTED of the kernels' ``flags`` that
  exists only in the copy and that each backend sets to its own error's K.
  So Numba compiles the copy once (about 15 s of CPU) for all eight errors,
  instead of once per error, and caches it on disk: the copies are written to
  a directory of the system's temporary directory named by a hash of their
  texts and the user (``refdem-planted-<hash>-<uid>``, mode 0700; a file is
  written once and not rewritten while its text is right, so that Numba's
  cache, keyed on the file's time stamp, stays valid), so a later test
  process with the same sources loads the compiled copy in about a second,
  and a changed source gets a new directory.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import importlib.util
import inspect
import itertools
import os
import re
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path


class StalePlantedError(ValueError):
    """A planted error's line (or a plumbing text) does not occur as expected in the source."""


@dataclass(frozen=True)
class Edit:
    """Replace the line ``line`` (whole, without its indentation; it must occur exactly once)
    of ``source`` ("law", "loop" or "kernels") by ``broken`` (one or more lines), at the same
    indentation."""

    source: str
    line: str
    broken: str


#: Each planted error: its edits of the law (run by both backends), of the loop backend's
#: and of the kernels' own code. A backend gets the edits of the law and its own.
PLANTED = {
    "friction_sign": (
        Edit("law", "scale = mu * f_pos / denom if denom > 0.0 else 0.0",
             "scale = -(mu * f_pos / denom) if denom > 0.0 else 0.0"),),
    "missing_multiplier": (     # N_U of Eq. (3) left out of the primary force
        Edit("loop", "primary[s] -= f[0] * float(scene.multiplier[s])", "primary[s] -= f[0]"),
        Edit("kernels", "fs[FS_PRIMARY, s] = -fs[FS_PRIMARY, s] * system_table[SY_MULT, s]",
             "fs[FS_PRIMARY, s] = -fs[FS_PRIMARY, s]")),
    "missing_damping_quarter_power": (      # c rate instead of c delta^(1/4) rate
        Edit("law", "f_d = c * math.sqrt(sq) * rate", "f_d = c * rate"),),
    "torque_sign": (
        Edit("law", "return f0, f1, f2, t0, t1, t2, f_d * rate, p_fric, 0.4 * k * delta * delta * sq",
             "return f0, f1, f2, -t0, -t1, -t2, f_d * rate, p_fric, 0.4 * k * delta * delta * sq"),),
    "gravity_twice": (
        Edit("loop", "force[i][1] -= scene.m * scene.gravity",
             "force[i][1] -= 2.0 * scene.m * scene.gravity"),
        Edit("kernels", "force[i, 1] -= m * scalars[SC_G]",
             "force[i, 1] -= m * scalars[SC_G]\nforce[i, 1] -= m * scalars[SC_G]")),
    "half_step_velocity": (     # the damping at v_n+1/2: no velocity predictor
        Edit("kernels", "vel_p[i, a] = vh + half * acc", "vel_p[i, a] = vh"),
        Edit("kernels", "om_p[i, a] = oh + half * alpha", "om_p[i, a] = oh")),
    "no_rebuild": (             # the neighbour list never rebuilt
        Edit("kernels", "moved = True", "moved = False"),),
    "ledger_rectangle": (       # the left-point rule instead of the trapezoid for the ledger
        Edit("kernels", "work[q, s] += 0.5 * dt * (last_powers[q, s] + p_now[q, s])",
             "work[q, s] += dt * p_now[q, s]"),),
}

#: The errors the loop backend can carry (it has no step of its own: the kit steps it with
#: refdem's velocity Verlet, so the errors of the kernels' step loop have no place in it).
LOOP_ERRORS = tuple(name for name, edits in PLANTED.items()
                    if any(e.source in ("law", "loop") for e in edits))
#: Every error, planted in the fast backend.
FAST_ERRORS = tuple(PLANTED)


def source_path(source: str) -> Path:
    """The file of the imported refdem's module ``source`` ("law", "loop", "kernels")."""
    if source == "law":
        from refdem.backends import scalar_law as mod
    elif source == "loop":
        from refdem.backends import loop as mod
    elif source == "kernels":
        from refdem.backends.fast import kernels as mod
    elif source == "fast":
        import refdem.backends.fast as mod
    else:
        raise ValueError(f"source = {source!r} is not allowed: must be one of 'law', 'loop', "
                         "'kernels', 'fast'")
    return Path(inspect.getsourcefile(mod))


def _edit_line(text, edit, name, guard=None):
    """``text`` with the edit's line replaced: by the broken line, or (``guard`` K) by
    ``if planted == K:`` broken ``else:`` original."""
    pattern = re.compile(rf"^([ \t]*){re.escape(edit.line)}[ \t]*$", re.M)
    found = pattern.findall(text)
    if len(found) != 1:
        raise StalePlantedError(
            f"planted error {name!r}: its line occurs {len(found)} times in "
            f"{source_path(edit.source).name} (must be exactly once): the list of planted errors "
            f"in tests/planted.py is stale: {edit.line!r}")

    def indented(lines, ind):
        return "\n".join(ind + line for line in lines.split("\n"))

    def replace(m):
        ind = m.group(1)
        if guard is None:
            return indented(edit.broken, ind)
        return (f"{ind}if planted == {guard}:\n{indented(edit.broken, ind + '    ')}\n"
                f"{ind}else:\n{ind}    {edit.line}")
    return pattern.sub(replace, text)


def _plumb(text, source, old, new, count=1):
    """``text`` with ``old`` replaced by ``new``; ``old`` must occur ``count`` times."""
    n = text.count(old)
    if n != count:
        raise StalePlantedError(f"{source_path(source).name}: {old!r} occurs {n} times (must be "
                                f"{count}): the plumbing of tests/planted.py is stale")
    return text.replace(old, new)


def planted_source(source, errors, guarded=False) -> str:
    """The text of ``source`` with the edits of ``errors`` (names of :data:`PLANTED`) on it:
    simply replaced, or each under ``if planted == K`` (K: 1 + its index in PLANTED)."""
    text = source_path(source).read_text(encoding="utf-8")
    for name in errors:
        if name not in PLANTED:
            raise ValueError(f"planted error {name!r} is not known: must be one of "
                             f"{tuple(PLANTED)}")
        for edit in PLANTED[name]:
            if edit.source == source:
                text = _edit_line(text, edit, name, guard=planted_index(name) if guarded else None)
    return text


def planted_index(name) -> int:
    """K of the planted error ``name`` in a guarded copy (0: none)."""
    return 1 + tuple(PLANTED).index(name)


_DIR = []
_COUNTER = itertools.count()


def _directory() -> Path:
    """The process's own temporary directory (removed at exit)."""
    if not _DIR:
        _DIR.append(Path(tempfile.mkdtemp(prefix="refdem-planted-process-")))
        atexit.register(shutil.rmtree, _DIR[0], True)
    return _DIR[0]


def _cache_directory(digest) -> Path:
    """``refdem-planted-<digest>-<uid>`` in the system's temporary directory, this user's
    only (else the process's own directory: no cache)."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    directory = Path(tempfile.gettempdir()) / f"refdem-planted-{digest}-{uid}"
    directory.mkdir(mode=0o700, exist_ok=True)
    st = directory.stat()
    if hasattr(os, "getuid") and (st.st_uid != uid or st.st_mode & 0o022):
        return _directory()
    return directory


def _load(stem, text, directory=None, name=None):
    """Import ``text`` as a fresh module ``name`` (default ``_planted_<stem>_<n>``) from
    ``directory`` (default the process's temporary directory); a file already there with
    this text is kept as it is (its time stamp keys Numba's cache)."""
    name = name or f"_planted_{stem}_{next(_COUNTER)}"
    path = (directory or _directory()) / f"{name}.py"
    if not (path.exists() and path.read_text(encoding="utf-8") == text):
        partial = path.with_suffix(f".{os.getpid()}.tmp")
        partial.write_text(text, encoding="utf-8")
        os.replace(partial, path)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


LAW_IMPORT = "from refdem.backends import scalar_law\n"


def planted_loop(error):
    """A LoopBackend with the planted error ``error`` (one of :data:`LOOP_ERRORS`), named
    ``python-loops-broken-<error>``: a copy of the law and of refdem/backends/loop.py with
    the error's lines replaced; the copy of the loop imports the copy of the law."""
    if error not in LOOP_ERRORS:
        raise ValueError(f"error = {error!r} is not allowed for the loop backend: must be one of "
                         f"{LOOP_ERRORS}")
    law = _load("law", planted_source("law", [error]))
    loop_text = _plumb(planted_source("loop", [error]), "loop", LAW_IMPORT,
                       f"import {law.__name__} as scalar_law\n")
    loop = _load("loop", loop_text)
    backend = loop.LoopBackend()
    backend.name = f"python-loops-broken-{error}"
    backend.planted = error
    return backend


@functools.lru_cache(maxsize=None)
def _fast_modules():
    """The guarded copies of the law, the kernels and the fast backend's package (compiled on
    first use, once for every error; cached by Numba in their directory)."""
    law_text = planted_source("law", FAST_ERRORS, guarded=True)
    law_text = _plumb(law_text, "law", "ramp_factor, frictionless, no_attraction):",
                      "ramp_factor, frictionless, no_attraction, planted):")
    k = planted_source("kernels", FAST_ERRORS, guarded=True)
    k = _plumb(k, "kernels", "\nN_FL = 3\n", "\nN_FL = 4\nFL_PLANTED = 3\n")
    k = _plumb(k, "kernels", "    no_attraction = flags[FL_NO_ATTRACTION] != 0\n",
               "    no_attraction = flags[FL_NO_ATTRACTION] != 0\n    planted = flags[FL_PLANTED]\n")
    k = _plumb(k, "kernels", "    prescribed = flags[FL_PRESCRIBED] != 0\n",
               "    prescribed = flags[FL_PRESCRIBED] != 0\n    planted = flags[FL_PLANTED]\n")
    k = _plumb(k, "kernels", "frictionless, no_attraction)", "frictionless, no_attraction, planted)",
               count=2)
    fast_text = source_path("fast").read_text(encoding="utf-8")
    digest = hashlib.sha256("\0".join((law_text, k, fast_text)).encode()).hexdigest()[:16]
    directory = _cache_directory(digest)
    names = {part: f"_planted_{part}_{digest}" for part in ("law", "kernels", "fast")}
    k = _plumb(k, "kernels", LAW_IMPORT, f"import {names['law']} as scalar_law\n")
    fast_text = _plumb(fast_text, "fast", "from refdem.backends.fast import kernels\n",
                       f"import {names['kernels']} as kernels\n")
    law = _load("law", law_text, directory, names["law"])
    kernels = _load("kernels", k, directory, names["kernels"])
    fast = _load("fast", fast_text, directory, names["fast"])
    return law, kernels, fast


def planted_fast(error):
    """A FastBackend with the planted error ``error`` (one of :data:`FAST_ERRORS`), named
    ``refdem-numba-broken-<error>``: the guarded copy of the kernels (module docstring)
    with flags[FL_PLANTED] set to the error's K."""
    if error not in FAST_ERRORS:
        raise ValueError(f"error = {error!r} is not allowed for the fast backend: must be one of "
                         f"{FAST_ERRORS}")
    _, kernels, fast = _fast_modules()
    index = planted_index(error)

    class PlantedFastBackend(fast.FastBackend):
        name = f"refdem-numba-broken-{error}"
        planted = error

        def _pack(self, scene):
            packed = super()._pack(scene)      # the copy's N_FL: room for FL_PLANTED
            packed.flags[kernels.FL_PLANTED] = index
            return packed

        def __repr__(self):
            return f"planted_fast({error!r})"

    return PlantedFastBackend()
