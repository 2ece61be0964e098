"""One scalar contact law for the compiled backends, and no deliberate-error switch in refdem.

refdem/backends/scalar_law.py is the one source of the laws of one contact
(Eqs. 4, 5, 13 with the kinematics of Eq. 6): the loop backend calls it, the
fast backend compiles it. The errors that show the conformance kit rejecting
wrong backends are planted from outside (tests/planted.py), in copies of the
sources, never by a switch in shipped code.
"""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from refdem.backends import loop, scalar_law
from tests import planted

REFDEM = Path(scalar_law.__file__).resolve().parents[1]

#: Identifiers of a deliberate-error switch (compared case-insensitively): the old
#: kernels.MUTATIONS / flags[FL_MUTATION] / FastBackend(broken=...) / loop.BROKEN, and the
#: names the planted copies use.
SWITCH_NAMES = {"mutations", "mutation", "fl_mutation", "broken", "planted", "fl_planted"}


def _identifiers(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            yield node.lineno, node.id
        elif isinstance(node, ast.arg):
            yield node.lineno, node.arg
        elif isinstance(node, ast.Attribute):
            yield node.lineno, node.attr
        elif isinstance(node, ast.keyword) and node.arg:
            yield node.lineno, node.arg
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            yield node.lineno, node.name


def test_no_module_of_refdem_holds_a_deliberate_error_switch():
    found = []
    for path in sorted(REFDEM.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        found += [f"{path.relative_to(REFDEM.parent)}:{line}: {name}"
                  for line, name in _identifiers(tree) if name.lower() in SWITCH_NAMES]
    assert not found, found


def test_the_scan_sees_a_switch():
    tree = ast.parse("def f(x, broken=None):\n    if mutation == 3:\n        pass\n"
                     "MUTATIONS = ()\nk.flags[k.FL_MUTATION]\n")
    assert sorted(name for _, name in _identifiers(tree) if name.lower() in SWITCH_NAMES) == [
        "FL_MUTATION", "MUTATIONS", "broken", "mutation"]


def test_the_law_module_imports_math_only():
    tree = ast.parse(Path(scalar_law.__file__).read_text(encoding="utf-8"))
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert imported == {"math", "__future__"}, imported


def test_the_loop_backend_calls_the_shared_law(monkeypatch):
    """Every contact of the loop backend goes through scalar_law.contact (a spy in its place
    sees one call per contact of the kit's first bed)."""
    from refdem.backends.conformance import load_golden
    from refdem.backends.conformance.kit import run_case
    assert loop.scalar_law is scalar_law
    law, calls = scalar_law.contact, []

    def spy(*args):
        calls.append(args)
        return law(*args)
    monkeypatch.setattr(scalar_law, "contact", spy)
    spec, refs = load_golden()[0]
    result = run_case(loop.LoopBackend(), spec)
    assert len(calls) == int(result["n_contacts"]) == int(refs["n_contacts"]) > 0


def test_the_fast_backend_compiles_the_shared_law():
    pytest.importorskip("numba")
    from refdem.backends.fast import kernels
    assert kernels.contact.py_func is scalar_law.contact
    assert kernels.scalar_law is scalar_law


def test_the_compiled_law_equals_the_interpreted_one_bit_for_bit():
    """Numba compiles the law to the same float64 arithmetic as Python runs it (no fused
    multiply-add, the same order of operations): contacts of every regime."""
    pytest.importorskip("numba")
    from refdem.backends.fast import kernels
    rng = np.random.default_rng(29)
    for trial in range(400):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        args = (float(rng.uniform(-1e-6, 2e-4)), *map(float, n), *map(float, rng.normal(0, 0.3, 3)),
                *map(float, rng.normal(0, 0.05, 3)), float(rng.uniform(1e6, 1e8)),
                float(rng.uniform(0.0, 50.0)), float(rng.choice([0.0, 0.3, 0.52])),
                float(rng.uniform(1e-5, 1e-3)), 2e-6, float(rng.choice([-1.0, 0.0, 1e-3])),
                float(rng.choice([1.0, 4.0])), bool(trial % 7 == 0), bool(trial % 3 == 0))
        compiled = kernels.contact(*args)
        interpreted = scalar_law.contact(*args)
        assert [math.copysign(1.0, v) if v == 0.0 else v for v in compiled] == \
            [math.copysign(1.0, v) if v == 0.0 else v for v in interpreted], args


def test_the_compiled_force_kernel_runs_todays_law():
    """kernels.forces on one pair contact (no walls, no gravity) gives the law's own numbers,
    bit for bit. Numba's disk cache keys the kernels on kernels.py, not on scalar_law.py:
    a failure here after an edit of the law means stale compiled kernels, which the
    backend recompiles before its first use (ensure_current_kernels; this test calls the
    kernels directly, without it)."""
    pytest.importorskip("numba")
    from refdem.backends.fast import pair_kernel_matches_law
    rng = np.random.default_rng(5)
    r = 0.003
    for trial in range(12):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        pos = np.array([[0.0, 0.5, 0.0], [0.0, 0.5, 0.0]])
        pos[1] += (2 * r - rng.uniform(1e-7, 5e-5)) * n
        vel, omega = rng.normal(0, 0.2, (2, 3)), rng.normal(0, 30.0, (2, 3))
        assert pair_kernel_matches_law(
            pos, vel, omega, rng.uniform(1e6, 1e8), rng.uniform(1.0, 40.0),
            [0.0, 0.52][trial % 2], [-1.0, 1e-3][trial % 3 == 0], trial % 4 == 1, r=r), trial


# -- the planted errors (tests/planted.py) ----------------------------------------------


def test_a_planted_error_whose_line_is_gone_is_named():
    edit = planted.Edit("law", "f_d = c * math.sqrt(sq) * rate", "f_d = c * rate")
    with pytest.raises(planted.StalePlantedError, match=r"'damping'.* occurs 0 times .* stale"):
        planted._edit_line("f_d = c * sq * rate\n", edit, "damping")
    with pytest.raises(planted.StalePlantedError, match="occurs 2 times"):
        planted._edit_line("    f_d = c * math.sqrt(sq) * rate\nf_d = c * math.sqrt(sq) * rate\n",
                           edit, "damping")
    with pytest.raises(planted.StalePlantedError, match="plumbing"):
        planted._plumb("abc", "law", "x", "y")


def test_every_planted_line_occurs_once_in_todays_sources():
    for name, edits in planted.PLANTED.items():
        for edit in edits:
            text = planted.source_path(edit.source).read_text(encoding="utf-8")
            assert planted._edit_line(text, edit, name) != text


def test_a_guarded_copy_keeps_the_original_under_else():
    edit = planted.PLANTED["missing_damping_quarter_power"][0]
    text = planted._edit_line("    f_d = c * math.sqrt(sq) * rate\n", edit, "x", guard=3)
    assert text == ("    if planted == 3:\n        f_d = c * rate\n    else:\n"
                    "        f_d = c * math.sqrt(sq) * rate\n")


def test_unknown_planted_errors_are_refused():
    with pytest.raises(ValueError, match="half_step_velocity"):
        planted.planted_loop("half_step_velocity")     # the loop backend has no step of its own
    with pytest.raises(ValueError, match="no_such_error"):
        planted.planted_source("law", ["no_such_error"])


def test_a_planted_loop_copy_is_not_the_shipped_module():
    backend = planted.planted_loop("friction_sign")
    assert backend.name == "python-loops-broken-friction_sign"
    assert type(backend).__module__.startswith("_planted_loop_")
    assert type(backend) is not loop.LoopBackend and loop.LoopBackend().name == "python-loops"


def test_the_backend_detects_kernels_compiled_from_another_law():
    """Numba keys its cache on kernels.py only: kernels cached before an edit of
    scalar_law.py would run the old law. law_is_current compares the compiled kernel with a
    law, bit for bit; a law that differs in its last bit is told apart."""
    pytest.importorskip("numba")
    from refdem.backends import fast

    def nudged(*args):
        out = list(scalar_law.contact(*args))
        out[6] = out[6] * (1.0 + 2.0 ** -52)      # the damping power, one ulp off
        return tuple(out)
    assert fast.law_is_current()
    pos = np.array([[0.0, 0.5, 0.0], [0.0015, 0.5 + 0.0052, 0.0009]])
    vel, omega = np.array([[0.03, -0.2, 0.01], [0.0, 0.0, 0.0]]), np.zeros((2, 3))
    assert fast.pair_kernel_matches_law(pos, vel, omega, 1e7, 2.0, 0.52)
    assert not fast.pair_kernel_matches_law(pos, vel, omega, 1e7, 2.0, 0.52, law=nudged)


def test_stale_kernels_are_recompiled_once_and_an_unfixable_mismatch_is_an_error(monkeypatch):
    pytest.importorskip("numba")
    from refdem.backends import fast

    class Kernel:
        def __init__(self, overloads):
            self.overloads, self.recompiled = overloads, 0

        def recompile(self):
            self.recompiled += 1
    kernels = [Kernel({"sig": 1}), Kernel({})]       # the second was never compiled
    answers = iter([False, True])
    exercised = []
    monkeypatch.setattr(fast, "_dispatchers", lambda: kernels)
    monkeypatch.setattr(fast, "_exercise_kernels", lambda: exercised.append(1))
    monkeypatch.setattr(fast, "law_is_current", lambda: next(answers))
    monkeypatch.setattr(fast, "_CURRENT", [])
    assert fast.ensure_current_kernels() is True
    assert exercised == [1]                   # every kernel loaded before the check
    assert [k.recompiled for k in kernels] == [1, 0]
    assert fast.ensure_current_kernels() is False           # once per process
    assert [k.recompiled for k in kernels] == [1, 0]
    monkeypatch.setattr(fast, "_CURRENT", [])
    monkeypatch.setattr(fast, "law_is_current", lambda: False)
    with pytest.raises(RuntimeError, match="even after recompiling them; delete"):
        fast.ensure_current_kernels()
    assert fast._CURRENT == []                # a later call checks again
