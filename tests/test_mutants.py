"""The physics mutation suite (python -m tests.maintenance.mutants, tests/maintenance/mutants.py): the list is
maintained, and (slow) a side-wall stiffness mutant and an N_U mutant are killed by physics."""

import json
import re
from pathlib import Path

import pytest

from tests.maintenance import mutants
from tests.maintenance.mutants import (GOLDEN_CHECK, MUTANTS, Mutant, StaleMutantError, by_id,
                                    check_mutant, is_golden_regression, killed_by_physics)

ROOT = Path(__file__).resolve().parents[1]


def test_every_mutant_applies_exactly_once_to_the_current_source():
    for m in MUTANTS:
        mutated = check_mutant(m)
        original = (ROOT / "refdem" / m.path).read_text(encoding="utf-8")
        assert mutated != original and mutated.count(m.replacement) >= 1, m.id
        assert compile(mutated, m.path, "exec"), m.id       # the mutant is valid Python


def test_the_list_has_at_least_20_unique_mutants_each_with_a_kill_test():
    ids = [m.id for m in MUTANTS]
    assert len(ids) >= 20 and len(set(ids)) == len(ids)
    assert all(re.fullmatch(r"[a-z0-9-]+", i) for i in ids)
    for m in MUTANTS:
        assert m.breaks and m.kill_tests, m.id
        assert m.path.startswith("model/"), m.id            # physics mutants only


def test_kill_tests_exist_and_are_physics_tests():
    for m in MUTANTS:
        for t in m.kill_tests:
            path, _, name = t.partition("::")
            base = name.split("[", 1)[0]
            src = (ROOT / path).read_text(encoding="utf-8")
            assert re.search(rf"^def {base}\(", src, re.M), (m.id, t)
            assert not is_golden_regression(t), (m.id, t)


def test_the_issue_examples_are_covered():
    ids = {m.id for m in MUTANTS}
    assert {"friction-sign", "torque-sign", "damping-quarter-power", "hertz-exponent",
            "nu-plus-one", "m-eff-pair", "side-wall-flat", "lid-ignored", "gravity-sign",
            "slip-ramp-width", "predictor-grains", "ledger-friction-pw", "zeta-convex",
            "restitution-map", "rolling-mass-factor", "inertia-factor", "side-wall-normal",
            "floor-detection"} <= ids


def test_golden_regression_classification():
    assert is_golden_regression(GOLDEN_CHECK)
    assert is_golden_regression("tests/test_conformance.py::test_plain_loop_implementation_passes")
    assert is_golden_regression(
        "tests/test_conformance.py::test_deliberately_broken_implementations_are_rejected[torque_sign]")
    assert not is_golden_regression("tests/test_laws.py::test_friction_regimes")
    assert not is_golden_regression("tests/test_hertz.py::test_cylinder_stiffness_matches_quadrature[0.03]")
    assert not killed_by_physics([])
    assert not killed_by_physics([GOLDEN_CHECK])
    assert killed_by_physics([GOLDEN_CHECK, "tests/test_simulate.py::test_resting_bed_stays_at_rest"])


def test_a_stale_mutant_is_named(tmp_path):
    (tmp_path / "refdem" / "model").mkdir(parents=True)
    (tmp_path / "refdem" / "model" / "x.py").write_text("a = 1\na = 1\n")
    twice = Mutant("twice", "model/x.py", "a = 1", "a = 2", "nothing", ("t",))
    with pytest.raises(StaleMutantError, match=r"'twice'.* occurs 2 times .* stale"):
        check_mutant(twice, tmp_path)
    gone = Mutant("gone", "model/x.py", "b = 1", "b = 2", "nothing", ("t",))
    with pytest.raises(StaleMutantError, match=r"'gone'.* occurs 0 times"):
        check_mutant(gone, tmp_path)
    with pytest.raises(ValueError, match="unknown mutant 'nope'"):
        by_id(["nope"])


def test_selection_and_listing(capsys):
    m = by_id(["nu-plus-one"])[0]
    assert mutants.selection(m, "targeted", None) == list(m.kill_tests) + [GOLDEN_CHECK]
    assert mutants.selection(m, "files", None) == list(mutants.DEFAULT_TEST_FILES)
    assert mutants.selection(m, "targeted", ["tests/test_laws.py"]) == ["tests/test_laws.py"]
    assert mutants.main(["--list"]) == 0
    out = capsys.readouterr().out
    assert f"{len(MUTANTS)} physics mutants" in out and "side-wall-flat" in out


@pytest.mark.slow
def test_side_wall_and_nu_mutants_are_killed_by_physics():
    """The issue's check: a side-wall stiffness mutant (Eq. 11 -> Eq. 10) and an N_U mutant
    (N_U + 1) planted as a user would, in a copy, are caught by physics tests, not only by
    the golden data."""
    result = mutants.study({"mutants": ["side-wall-flat", "nu-plus-one"], "list": False,
                            "suite": "targeted", "tests": None, "timeout": 1800.0,
                            "baseline": False}, lambda msg: None)
    for row in result["rows"]:
        assert row["status"] == "ran", row
        assert row["killed_by_physics"], row
        assert row["physics_failed"] and GOLDEN_CHECK in row["golden_failed"], row
    assert result["all_killed_by_physics"]
    assert "2 of 2 mutants killed by physics" in mutants.report(result)


def test_a_failure_by_refused_input_is_not_a_physics_kill():
    """A mutated default that validation refuses (the ramp factor 1.0: ContactModel wants
    > 1) fails every test that builds a configuration with a ParameterError; that says
    nothing about physics, so it does not count as a kill (the old slip-ramp-width mutant
    was "killed" that way). The real run: one kill test, in a copy."""
    assert mutants.refused_inputs(["a", "b"], {"a": "refdem.model._validate.ParameterError",
                                               "b": "builtins.AssertionError"}) == ["a"]
    assert mutants.refused_inputs(["a"], {"a": {"type": "refdem.model._validate.ParameterError",
                                                "classes": ["builtins.ValueError"]}}) == ["a"]
    refused = Mutant("ramp-one", "model/contact/laws.py", "FRICTION_RAMP_FACTOR = 4.0",
                     "FRICTION_RAMP_FACTOR = 1.0", "a ramp factor validation refuses",
                     ("tests/test_laws.py::test_implicit_coulomb_step_removes_a_quarter_of_a_small_pair_slip",))
    row = mutants.run_mutant(refused, list(refused.kill_tests), 600.0)
    assert row["status"] == "ran" and row["failed"] == list(refused.kill_tests)
    assert row["input_refused"] == row["failed"] and not row["physics_failed"]
    assert not row["killed_by_physics"]
    assert "no: input refused" in mutants.report({"listing": False, "rows": [row],
                                                  "settings": {"suite": "targeted", "tests": None},
                                                  "git": {"commit": "x", "dirty": False},
                                                  "baseline": None, "cpu_s": 0.0,
                                                  "all_killed_by_physics": False})


def test_a_crash_is_not_a_physics_kill_and_a_failed_assertion_is():
    """Only physics evidence kills: a failed assertion (its subclasses, pytest.fail) or one of
    refdem's physics guards, also inside a group of failures (hypothesis); a TypeError, an
    ImportError or no recorded exception is a crash. The real run: a mutant that makes the
    slip speed a TypeError fails its kill test by crashing, not by physics, and the
    probe records the exception's classes."""
    record = {"a": {"type": "builtins.AssertionError", "classes": ["builtins.AssertionError"]},
              "b": {"type": "builtins.TypeError", "classes": ["builtins.TypeError"]},
              "c": {"type": "_pytest.outcomes.Failed", "classes": ["_pytest.outcomes.Failed"]},
              "d": {"type": "refdem.run.sweep.SweepFailed",
                    "classes": ["refdem.run.sweep.SweepFailed", "refdem.model.errors.SimulationError"]},
              "e": {"type": "builtins.ExceptionGroup",
                    "classes": ["builtins.TypeError", "builtins.AssertionError"]}}
    assert mutants.crashed(["a", "b", "c", "d", "e", "f"], record) == {
        "b": "builtins.TypeError", "f": "no exception recorded"}
    crash = Mutant("slip-speed-type", "model/contact/laws.py",
                   "def stable_slip_speed(f_n, mu, m_t, dt, factor=FRICTION_RAMP_FACTOR):",
                   "def stable_slip_speed(f_n, mu, m_t, dt, factor=FRICTION_RAMP_FACTOR):\n"
                   "    factor = None",
                   "a slip speed that cannot be computed",
                   ("tests/test_laws.py::test_implicit_coulomb_step_removes_a_quarter_of_a_small_pair_slip",))
    row = mutants.run_mutant(crash, list(crash.kill_tests), 600.0)
    assert row["status"] == "ran" and row["failed"] == list(crash.kill_tests), row
    assert row["crashed"] == {crash.kill_tests[0]: "builtins.TypeError"}, row
    assert not row["physics_failed"] and not row["killed_by_physics"]
    text = mutants.report({"listing": False, "rows": [row],
                           "settings": {"suite": "targeted", "tests": None},
                           "git": {"commit": "x", "dirty": False}, "baseline": None,
                           "cpu_s": 0.0, "all_killed_by_physics": False})
    assert "(crashed: TypeError)" in text and "| no: crashed |" in text


def test_a_run_stopped_at_its_time_limit_keeps_the_failures_it_saw(tmp_path):
    """The probe writes its record after every test: a mutant whose first test fails by an
    assertion and whose second never ends is still killed by physics, the row says the time
    limit was reached. A stand-in checkout (the real refdem/ and pyproject.toml, two tests
    of its own), so that the time limit does not depend on the real tests' speed: the
    sleeping test sleeps 600 s, the limit is 25 s (pytest's start and importing refdem
    took 2-9 s here, under load)."""
    import shutil
    root = tmp_path / "checkout"
    shutil.copytree(ROOT / "refdem", root / "refdem",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy2(ROOT / "pyproject.toml", root / "pyproject.toml")
    (root / "tests").mkdir()
    (root / "tests" / "test_stand_in.py").write_text(
        "import time\n"
        "from refdem.model.contact import laws\n\n"
        "def test_fails_at_once():\n"
        "    assert laws.FRICTION_RAMP_FACTOR == 4.0\n\n"
        "def test_never_ends():\n"
        "    time.sleep(600)\n", encoding="utf-8")
    m = Mutant("ramp-five", "model/contact/laws.py", "FRICTION_RAMP_FACTOR = 4.0",
               "FRICTION_RAMP_FACTOR = 5.0", "another ramp factor", ("tests/test_stand_in.py",))
    ids = ["tests/test_stand_in.py::test_fails_at_once", "tests/test_stand_in.py::test_never_ends"]
    row = mutants.run_mutant(m, ids, 25.0, root=root)
    assert row["status"] == "timeout" and 25.0 <= row["wall_s"] < 300.0
    assert row["failed"] == ids[:1] and row["physics_failed"] == ids[:1]
    assert row["killed_by_physics"]
    table = mutants.report({"listing": False, "rows": [row], "baseline": None, "cpu_s": 0.0,
                            "settings": {"suite": "targeted", "tests": None},
                            "git": {"commit": "x", "dirty": False},
                            "all_killed_by_physics": True})
    assert "(time limit reached after 0 passed) stand_in::test_fails_at_once" in table


def test_an_interrupted_run_saves_each_mutant_and_continues_where_it_stopped(monkeypatch):
    """study(save=...) saves the result after every mutant; a second study given that result
    runs only the mutants it lacks and keeps the rows done; another commit, uncommitted
    changes or other settings are refused (their rows would be another code's)."""
    from refdem.studies import harness
    git = {"commit": "abc1234", "dirty": False, "modified_refdem_files": []}
    monkeypatch.setattr(harness, "git_info", lambda: dict(git))
    ran = []

    def fake_run(m, ids, timeout, root=None, baseline_failures=()):
        if m.id == "nu-plus-one" and not ran.count("stop"):
            ran.append("stop")
            raise KeyboardInterrupt
        ran.append(m.id)
        return {"id": m.id, "status": "ran", "failed": ["t"], "physics_failed": ["t"],
                "golden_failed": [], "killed_by_physics": True, "cpu_s": 1.0, "wall_s": 1.0,
                "passed": 0}
    monkeypatch.setattr(mutants, "run_mutant", fake_run)
    baselines = []

    def fake_tests(copy, ids, timeout, module=None):
        baselines.append(ids)
        return {"status": "ran", "failed": ["flaky"], "errors": [], "passed": 9, "cpu_s": 2.0,
                "wall_s": 2.0, "exceptions": {"flaky": None}, "tail": []}
    monkeypatch.setattr(mutants, "run_tests", fake_tests)
    settings = {"mutants": ["side-wall-flat", "nu-plus-one", "friction-sign"], "list": False,
                "suite": "targeted", "tests": None, "timeout": 10.0, "baseline": True}
    saved = []
    with pytest.raises(KeyboardInterrupt):
        mutants.study(settings, lambda msg: None, save=saved.append)
    assert ran == ["side-wall-flat", "stop"] and len(baselines) == 1
    partial = json.loads(json.dumps(saved[-1]))          # as the file holds it
    assert not partial["complete"] and [r["id"] for r in partial["rows"]] == ["side-wall-flat"]
    assert partial["baseline"]["failed"] == ["flaky"]
    logged = []
    result = mutants.study(settings, logged.append, save=saved.append, previous=partial)
    assert ran == ["side-wall-flat", "stop", "nu-plus-one", "friction-sign"]
    assert len(baselines) == 1                           # the saved baseline is kept
    assert "continuing: 1 of 3 mutants done in the --output file" in logged
    assert result["complete"] and [r["id"] for r in result["rows"]] == settings["mutants"]
    assert result["baseline"] == partial["baseline"]
    assert result["all_killed_by_physics"] and result["cpu_s"] == 3.0
    logged.clear()
    again = mutants.study(settings, logged.append, previous=json.loads(json.dumps(result)))
    assert again["rows"] == json.loads(json.dumps(result["rows"])) and len(ran) == 4
    assert any("complete run" in msg for msg in logged)
    with pytest.raises(ValueError, match="other settings"):
        mutants.study({**settings, "timeout": 20.0}, lambda msg: None, previous=partial)
    assert "other code" in mutants.not_resumable(partial, settings,
                                                 {**git, "commit": "def5678"})
    git["dirty"] = True
    with pytest.raises(ValueError, match="uncommitted changes"):
        mutants.study(settings, lambda msg: None, previous=partial)
    logged.clear()
    with pytest.raises(KeyboardInterrupt):               # a fresh run on a dirty tree says so
        ran.remove("stop")
        mutants.study(settings, logged.append, save=saved.append)
    assert any("cannot be continued" in msg for msg in logged)


def test_an_output_file_of_something_else_is_refused_not_overwritten(tmp_path, capsys):
    out = tmp_path / "other.json"
    out.write_text("not a result", encoding="utf-8")
    assert mutants.main(["--mutants", "friction-sign", "--output", str(out)]) == 2
    assert "is not a result of this command" in capsys.readouterr().err
    assert out.read_text(encoding="utf-8") == "not a result"


def test_a_listing_does_not_overwrite_a_runs_results(tmp_path, capsys):
    out = tmp_path / "run.json"
    out.write_text(json.dumps({"format": "refdem-bench-mutants-1", "listing": False,
                               "rows": []}), encoding="utf-8")
    before = out.read_text(encoding="utf-8")
    assert mutants.main(["--list", "--output", str(out)]) == 2
    assert "which --list would overwrite" in capsys.readouterr().err
    assert out.read_text(encoding="utf-8") == before


def test_two_runs_with_one_output_file_cannot_overwrite_each_other(tmp_path, capsys):
    """A run holds a kernel lock for its --output file (the hidden .NAME.lock beside it)
    while it saves after every mutant: a second run given the same file is refused, naming
    the holder, and writes nothing; once the lock is released the file is written."""
    import subprocess
    import sys

    out = tmp_path / "results.json"
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys; from refdem.run.files import DirectoryLock\n"
         "lock = DirectoryLock(sys.argv[1], 'refdem bench mutants (the first)', "
         "name='.results.json.lock').acquire()\nprint('held', flush=True); sys.stdin.read()",
         str(tmp_path)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert mutants.main(["--list", "--output", str(out)]) == 1
        err = capsys.readouterr().err
        assert f"{out} is in use by another refdem process (refdem bench mutants (the first)" in err
        assert "use another --output" in err and not out.exists()
    finally:
        holder.communicate("")
    assert mutants.main(["--list", "--output", str(out)]) == 0
    assert json.loads(out.read_text(encoding="utf-8"))["listing"] is True


def test_a_final_write_that_fails_still_shows_the_report(tmp_path, monkeypatch, capsys):
    from refdem.studies import harness

    def full_disk(path, data):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(harness, "write_json", full_disk)
    out = tmp_path / "listing.json"
    assert mutants.main(["--list", "--output", str(out)]) == 1
    captured = capsys.readouterr()
    assert "friction-sign" in captured.out                 # the report, before the error
    assert f"could not write the results to {out}" in captured.err
    assert "No space left on device" in captured.err


def test_a_record_is_checked_against_the_copy_and_a_timeout_before_the_mutant_keeps_nothing(
        tmp_path):
    """checked_record: a refdem module from outside the copy is an error in any run; a run
    that ended without importing the mutated module is an error; a run stopped at its time
    limit before a test that ended had imported it keeps no failure (none can be the
    mutant's), one that had imported it keeps its failures."""
    copy = tmp_path / "copy"
    mine = {"refdem": str(copy / "refdem" / "__init__.py"),
            "refdem.model.forces": str(copy / "refdem" / "model" / "forces.py")}
    rec = {"status": "timeout", "failed": ["t"], "errors": [], "exceptions": {"t": None},
           "passed": 1}
    kept = mutants.checked_record({**rec, "modules": mine}, copy, "refdem.model.forces")
    assert kept["failed"] == ["t"] and kept["mutated_module_imported"]
    early = mutants.checked_record({**rec, "modules": mine}, copy, "refdem.model.energy")
    assert early["failed"] == [] and not early["mutated_module_imported"]
    with pytest.raises(RuntimeError, match="never imported refdem.model.energy"):
        mutants.checked_record({**rec, "status": "ran", "modules": mine}, copy,
                               "refdem.model.energy")
    foreign = {**mine, "refdem.model.energy": "/elsewhere/refdem/model/energy.py"}
    with pytest.raises(RuntimeError, match="outside the mutated copy"):
        mutants.checked_record({**rec, "modules": foreign}, copy, "refdem.model.forces")
