"""The conformance kit accepts correct backends and rejects wrong ones."""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from refdem.backends.protocol import load_backend
from refdem.backends.reference import REFERENCE, ReferenceBackend
from refdem.cli.main import main
from refdem.backends.conformance import GOLDEN_DIR, all_cases, check, load_golden, passed, regenerate, report
from refdem.model.forces import compute_forces

from refdem.backends.loop import LoopBackend
from tests.planted import LOOP_ERRORS, planted_loop

REPO = Path(__file__).resolve().parents[1]


def failing_cases(rows):
    return sorted({r.case for r in rows if not r.passed})


def test_golden_cases_are_committed_and_match_their_generators():
    golden = load_golden()
    assert [s.name for s, _ in golden] == [s.name for s in all_cases()]
    fresh = {s.name: s for s in all_cases()}
    for spec, refs in golden:
        assert refs, spec.name
        for k, v in spec.inputs.items():
            assert np.array_equal(v, fresh[spec.name].inputs[k]), (spec.name, k)
    kinds = {s.kind for s, _ in golden}
    assert kinds == {"forces", "step", "impact"}


def test_golden_cases_cover_every_contact_kind():
    spec, refs = load_golden()[0]
    # 27 grains: 54 lattice pairs, 9 floor, 9 lid, 12 corner-wall contacts
    assert int(refs["n_contacts"]) == 84
    assert refs["power_friction_pp"][0] > 0 and refs["power_friction_pw"][0] > 0
    # one grain exactly on the cavity axis
    rel_x = spec.inputs["pos"][:, 0] - spec.inputs["x"][0]
    assert np.any((rel_x == 0.0) & (spec.inputs["pos"][:, 2] == 0.0))


def test_reference_backend_reproduces_the_golden_references():
    rows = check(REFERENCE)
    assert passed(rows), report(rows, verbose=True)
    assert max(r.error for r in rows) < 1e-12


def test_plain_loop_implementation_passes():
    rows = check(LoopBackend())
    assert passed(rows), report(rows, verbose=True)
    # an independent double-precision implementation differs by round-off only; over
    # 100-200 steps the round-off grows (per-particle net forces: ~1e-12)
    assert max(r.error for r in rows if not r.case.startswith("trajectory")) < 1e-13
    assert max(r.error for r in rows) < 1e-11


@pytest.mark.parametrize("broken", sorted(LOOP_ERRORS))
def test_deliberately_broken_implementations_are_rejected(broken):
    # the loop backend with an error planted in a copy of its source or of the law's
    # (tests/planted.py): the law's errors are those of the fast backend's law too
    rows = check(planted_loop(broken))
    assert not passed(rows)
    failed = failing_cases(rows)
    for case in BROKEN_CASES[broken]:
        assert case in failed, (broken, failed)


def test_broken_variants_pass_where_their_bug_cannot_show():
    # mu = 0: no friction, so a wrong friction or torque sign is invisible; the full
    # model has no multiplier (N_U appears only in the reduced model)
    assert "forces_bed_mu0" not in failing_cases(check(planted_loop("friction_sign")))
    assert "forces_full_2x2" not in failing_cases(check(planted_loop("missing_multiplier")))


BROKEN_CASES = {"friction_sign": ["forces_bed_table1", "trajectory_bed_200"],
                "missing_multiplier": ["forces_bed_table1", "step_bed_1"],
                "missing_damping_quarter_power": ["forces_bed_table1", "impact_pair_1ms",
                                                  "impact_floor_5ms"],
                "torque_sign": ["forces_bed_table1", "forces_full_2x2"],
                "gravity_twice": ["forces_bed_mu0", "forces_full_2x2",
                                  "forces_grazing_sticking_free"]}


def test_every_planted_error_has_expected_failures():
    assert set(LOOP_ERRORS) == set(BROKEN_CASES)


class Float32Inputs:
    """The reference force function fed with the state rounded to float32."""

    name = "float32-rounded-state"
    precision = "float32"

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None):
        def f32(a):
            return None if a is None else np.asarray(np.asarray(a, np.float32), np.float64)
        st = state.replace(pos=f32(state.pos), vel=f32(state.vel), omega=f32(state.omega),
                           x=f32(state.x), v=f32(state.v))
        return compute_forces(st, scene, pairs, f32(vel), f32(omega), f32(v_primary))


def test_float32_column_accepts_single_precision_and_float64_column_does_not():
    rows = check(Float32Inputs())           # precision from the backend attribute
    assert passed(rows), report(rows, precision="float32", verbose=True)
    # the grazing case is not run in float32 (overlaps below its resolution), and says so
    skipped = [r for r in rows if r.skipped]
    assert [r.case for r in skipped] == ["forces_grazing_sticking_free"]
    assert "1 not run in this precision" in report(rows, precision="float32")
    assert not passed(check(Float32Inputs(), precision="float64"))


@pytest.mark.parametrize("broken", LOOP_ERRORS)
def test_broken_variants_fail_the_float32_column_too(broken):
    # the float32 column is loose enough for single precision, not for a wrong force
    # (per-particle errors: gravity applied twice is an error of m g on every free grain)
    assert not passed(check(planted_loop(broken), precision="float32"))


class Mutating:
    name = "mutates-its-input"

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None):
        f = compute_forces(state, scene, pairs, vel, omega, v_primary)
        state.pos[0, 0] += 1e-9  # writes into the caller's array
        return f


class Raising:
    name = "raises"

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None):
        raise RuntimeError("not implemented")


def test_impure_and_raising_backends_fail_with_a_reason():
    rows = check(Mutating(), cases=["forces_bed_table1"])
    bad = [r for r in rows if not r.passed]
    assert [r.quantity for r in bad] == ["inputs_modified"]
    rows = check(Raising(), cases=["forces_bed_table1", "impact_pair_1ms"])
    assert not passed(rows)
    assert all("RuntimeError: not implemented" in r.note for r in rows)
    assert "FAIL" in report(rows)


def test_nan_is_never_within_tolerance():
    class NaNs(Raising):
        def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None):
            f = compute_forces(state, scene, pairs, vel, omega, v_primary)
            force = f.force.copy()
            force[0, 0] = np.nan
            return f._replace(force=force)
    rows = check(NaNs(), cases=["forces_bed_table1"])
    assert [r.quantity for r in rows if not r.passed] == ["force"]


def test_force_only_backend_is_integrated_by_reference_verlet_bitwise():
    class ForcesOnly:
        name = "forces-only"
        compute_forces = staticmethod(compute_forces)
    assert not hasattr(ForcesOnly, "step")
    spec = next(s for s in all_cases() if s.name == "trajectory_bed_200")
    from refdem.backends.conformance.kit import run_case
    a = run_case(ForcesOnly(), spec)
    b = run_case(REFERENCE, spec)
    for k in a:
        assert np.array_equal(a[k], b[k]), k


def test_regenerate_reports_new_unchanged_and_changed(tmp_path):
    names = ["forces_bed_mu0", "impact_pair_1ms"]
    golden = tmp_path / "golden"
    shutil.copytree(GOLDEN_DIR, golden)
    regenerate(golden, cases=names)          # brings them to the code as it is now
    lines = regenerate(golden, cases=names)  # a second time: nothing may change
    assert lines == [f"{n}: unchanged" for n in names]
    # tamper with a stored reference: regenerate must say what changed, by how much
    path = golden / "forces_bed_mu0.npz"
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["ref_primary_force"] = arrays["ref_primary_force"] * (1 + 1e-6)
    np.savez(path, **arrays)
    assert not passed(check(REFERENCE, cases=["forces_bed_mu0"], directory=golden))
    lines = regenerate(golden, cases=["forces_bed_mu0"])
    assert lines[0].startswith("forces_bed_mu0: changed primary_force 1.00e-06")
    assert passed(check(REFERENCE, cases=["forces_bed_mu0"], directory=golden))
    empty = tmp_path / "empty"
    with pytest.raises(FileNotFoundError, match="regenerate"):
        check(REFERENCE, directory=empty)


def test_load_backend_errors_name_the_problem():
    with pytest.raises(ValueError, match="module:attribute"):
        load_backend("a:b:c")
    with pytest.raises(AttributeError, match="no attribute"):
        load_backend("refdem.backends.protocol:NoSuchThing")
    with pytest.raises(TypeError, match="compute_forces"):
        load_backend("refdem.backends.protocol:backend_name")
    with pytest.raises(ValueError, match="integrator"):
        ReferenceBackend("leapfrog-ish")
    assert load_backend("refdem.backends.reference:REFERENCE") is REFERENCE
    assert isinstance(load_backend("refdem.backends.loop:LoopBackend"), LoopBackend)


def test_cli_conformance(tmp_path, capsys):
    out = tmp_path / "rows.json"
    assert main(["conformance", "--backend", f"{REPO / 'refdem' / 'backends' / 'loop.py'}:LoopBackend",
                 "--output", str(out)]) == 0
    text = capsys.readouterr().out
    n = len(all_cases())
    assert f"{n} of {n} cases pass" in text and "python-loops" in text
    data = json.loads(out.read_text())
    assert data["passed"] and len(data["rows"]) > 15
    # a broken backend: exit status 1 and FAIL lines
    mod = tmp_path / "broken_backend.py"
    mod.write_text("import sys\nsys.path.insert(0, %r)\nfrom tests.planted import planted_loop\n"
                   "backend = planted_loop('missing_multiplier')\n" % str(REPO))
    assert main(["conformance", "--backend", f"{mod}:backend", "--cases", "forces_bed_table1"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert main(["conformance", "--backend", "no_such_module_xyz:B"]) == 2
    assert main(["conformance", "--cases", "no_such_case"]) == 2
    assert main(["conformance", "--list"]) == 0
    assert "impact_floor_5ms" in capsys.readouterr().out


def test_step_cases_are_those_of_velocity_verlet():
    # another integrator computes the same forces but a different step: the force cases
    # pass, every step, trajectory and impact case fails (they pin the integrator too)
    rows = check(ReferenceBackend("symplectic_euler"))
    kinds = {s.name: s.kind for s, _ in load_golden()}
    failed = failing_cases(rows)
    assert all(kinds[c] != "forces" for c in failed)
    assert {c for c in kinds if kinds[c] == "step"} <= set(failed)
