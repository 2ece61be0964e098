"""The times a user reads are measured, and every place that quotes them agrees.

refdem/cli/times.json (package data) holds what ``python -m tests.maintenance.times --write``
measured; README.md's and docs/performance.md's tables are generated from it (between
markers), and ``refdem run --help`` formats its times from it (refdem.cli.times, which
imports no benchmark). These tests check the generated blocks
against the file (a hand edit of a time, or a re-measurement not written back, fails),
the help texts, the rounding rule, and the study itself on its one cheap task
(``refdem table`` in a fresh process: a few seconds).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from refdem.cli import times as quoting
from tests.maintenance import times

DATA = times.read_times()
ROOT = Path(__file__).resolve().parents[1]   # the checkout (refdem may be installed elsewhere)


@pytest.mark.parametrize("path", list(times.checkout_docs(ROOT)), ids=lambda p: p.name)
def test_the_docs_quote_the_measured_times(path):
    block = times.checkout_docs(ROOT)[path]
    assert times.current_block(path.read_text(), path.name) == block(DATA), (
        f"{path.name}'s times differ from refdem/cli/times.json: run "
        "`python -m tests.maintenance.times --write` (or restore the generated block)")


def test_every_task_is_measured_at_a_commit_on_a_named_machine():
    assert set(DATA["tasks"]) == set(times.TASKS), ("python -m tests.maintenance.times --write "
                                                    "for the missing tasks")
    for key, t in DATA["tasks"].items():
        assert t["seconds"] > 0 and t["command"] == times.TASKS[key][0]
        assert len(t["commit"]) >= 7 and t["time"][:4].isdigit()
    assert DATA["machine"]["nproc"] >= 1


def test_the_package_data_is_the_checkouts_file_and_names_the_tools_tasks():
    """refdem.cli.times reads the package data (importlib.resources): in a checkout, the file
    the tool writes; its task keys are the tool's, in the tool's order."""
    import tomllib
    assert quoting.read_times() == DATA
    assert quoting.TASKS == tuple(times.TASKS)
    assert times.human is quoting.human
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]
    assert "times.json" in package_data["refdem.cli"]   # the wheel ships the times it quotes


def test_run_help_quotes_the_measured_times():
    text = subprocess.run([sys.executable, "-m", "refdem", "run", "--help"], capture_output=True,
                          text=True, check=True).stdout
    flat = " ".join(text.split())
    for key in ("run_cold", "run", "run_fast", "quick_cold", "quick"):
        assert quoting.quoted(key) in flat
    assert "not measured" not in flat
    assert quoting.times_measured_on() in flat
    assert quoting.slower_on().strip() in flat   # the slowest earlier measurement, if there is one


@pytest.mark.parametrize("seconds, quoted", [
    (0.0, "0 s"), (3.71, "3.7 s"), (12.4, "12 s"), (99.4, "99 s"), (100.0, "2 min"),
    (149.0, "2 min"), (151.0, "3 min"), (1199.0, "20 min"), (1200.0, "20 min"),
    (1390.0, "25 min"), (3600.0, "60 min")])
def test_human_rounds_as_the_docs_quote(seconds, quoted):
    assert times.human(seconds) == quoted


def test_human_refuses_a_negative_or_nan_time():
    for bad in (-1.0, float("nan")):
        with pytest.raises(ValueError, match="seconds = "):
            times.human(bad)


def test_blocks_are_replaced_between_their_markers_only():
    text = f"a\n{times.BLOCK_BEGIN}\nold\n{times.BLOCK_END}\nb\n"
    new = times.replace_block(text, "new\n")
    assert new == f"a\n{times.BLOCK_BEGIN}\nnew\n{times.BLOCK_END}\nb\n"
    assert times.current_block(new) == "new\n"
    with pytest.raises(ValueError, match="has no block"):
        times.replace_block("no markers", "x")


def test_the_study_times_a_command_and_refuses_to_write_on_a_loaded_machine(
        tmp_path, monkeypatch, capsys):
    """The cheap task for real (a fresh ``python -m refdem table``), then --write with
    the load average forced high: refused, nothing written; forced low: written to the
    (redirected) times file and docs blocks. The wait for a quiet machine is skipped: the
    suite itself loads the machine."""
    monkeypatch.setattr(times, "wait_for_quiet", lambda limit: None)
    result = times.measure(["table"], timeout=300, progress=False)
    t = result["tasks"]["table"]
    assert 0 < t["seconds"] < 300 and t["command"] == "refdem table"
    with pytest.raises(ValueError, match="not tasks of tests.maintenance.times"):
        times.measure(["tables"])

    target = tmp_path / "times.json"
    doc = tmp_path / "README.md"
    doc.write_text(f"x\n{times.BLOCK_BEGIN}\n{times.BLOCK_END}\ny\n")
    monkeypatch.setattr(times, "TIMES_FILE", target)
    monkeypatch.setattr(times, "checkout_docs", lambda root=None: {doc: times.readme_block})
    monkeypatch.setattr(times, "load_average", lambda: 1000.0)
    assert times.main(["table", "--write"]) == 1
    assert "loaded" in capsys.readouterr().err and not target.exists()

    monkeypatch.setattr(times, "load_average", lambda: 0.0)
    assert times.main(["table", "--write"]) == 0
    written = json.loads(target.read_text())
    assert set(written["tasks"]) == {"table"} and not written["loaded"]
    assert times.human(written["tasks"]["table"]["seconds"]) in doc.read_text()
    assert doc.read_text().startswith("x\n") and doc.read_text().endswith("y\n")


def test_wait_for_quiet_waits_until_the_load_decays(monkeypatch):
    loads = iter([1.8, 1.4, 1.1, 0.9, 0.5])
    monkeypatch.setattr(times, "load_average", lambda: next(loads))
    monkeypatch.setattr(times.time, "sleep", lambda s: None)
    assert times.wait_for_quiet(1.0, max_wait=60, poll=0) == 0.9
    monkeypatch.setattr(times, "load_average", lambda: 3.0)
    assert times.wait_for_quiet(1.0, max_wait=0.05, poll=0.01) == 3.0   # gives up: loaded


def test_warning_lines_are_found_in_stderr():
    err = ("settling ... done\nrefdem: warning: faster impacts than the rule assumed\n"
           "x.py:3: RuntimeWarning: overflow\n100%|####| 40/40\nWARNING: the machine was loaded\n")
    assert times.warning_lines(err) == ["refdem: warning: faster impacts than the rule assumed",
                                        "x.py:3: RuntimeWarning: overflow",
                                        "WARNING: the machine was loaded"]
    assert times.warning_lines("settling ... done\n") == []


def _task(key, seconds, commit, stamp, warnings=()):
    return {"key": key, "command": times.TASKS[key][0], "seconds": seconds, "commit": commit,
            "time": stamp, "loaded": False, "warnings": list(warnings)}


def test_write_keeps_the_replaced_measurement_and_the_readme_compares_with_it(tmp_path):
    old = {"machine": {"nproc": 2}, "time": "2026-12-18 04:52 UTC",
           "tasks": {"table": _task("table", 1.2, "aaa1111", "2026-12-18 04:52 UTC"),
                     "run_cold": _task("run_cold", 840.0, "aaa1111", "2026-12-18 04:52 UTC"),
                     "run": _task("run", 780.0, "aaa1111", "2026-12-18 04:52 UTC")},
           "earlier": [{"commit": "0000000", "time": "2026-12-01 00:00 UTC", "loaded": False,
                        "nproc": 2, "tasks": {"run": 500.0}}]}
    new = {"machine": {"nproc": 2}, "time": "2026-12-24 23:00 UTC", "loaded": False,
           "tasks": {"run_cold": _task("run_cold", 400.0, "bbb2222", "2026-12-24 23:00 UTC"),
                     "run": _task("run", 390.0, "bbb2222", "2026-12-24 23:00 UTC")}}
    merged = times.merge(old, new)
    assert merged["tasks"]["table"]["commit"] == "aaa1111"        # not re-measured: kept
    assert merged["tasks"]["run"]["seconds"] == 390.0
    assert [e["commit"] for e in merged["earlier"]] == ["aaa1111", "0000000"]   # newest first
    assert merged["earlier"][0]["tasks"] == {"run_cold": 840.0, "run": 780.0}
    earlier, low, high = times.slowest_earlier(merged)
    assert earlier["commit"] == "aaa1111" and (low, high) == (2.0, 2.1)
    del merged["tasks"]["table"]["warnings"]   # measured before the study kept them
    block = times.readme_block(merged)
    assert "(commit aaa1111, 2026-12-18) took 2.0-2.1 times as long" in block
    assert "`refdem run` 14 min the first time" in block
    # the table's own task has no "warnings" record: no sentence about them
    assert "warning" not in block
    merged["tasks"]["table"]["warnings"] = []
    merged["tasks"]["run"]["warnings"] = ["refdem: warning: x"]
    assert "Printed a warning: `refdem run`." in times.readme_block(merged)
    stored = tmp_path / "times.json"
    stored.write_text(json.dumps(merged))
    assert quoting.slower_on(stored) == (" An earlier measurement on as many CPUs took up to 2.1 "
                                       "times as long (commit aaa1111, 2026-12-18).")
    stored.write_text(json.dumps(dict(merged, earlier=[])))
    assert quoting.slower_on(stored) == ""
    merged["tasks"]["run"]["warnings"] = []
    assert "None of them printed a warning." in times.readme_block(merged)
    # a retake the same day on the same CPU is not history: nothing is added
    retake = times.merge(merged, dict(new, tasks={"run": _task(
        "run", 391.0, "bbb3333", "2026-12-24 23:30 UTC")}))
    assert retake["earlier"] == merged["earlier"] and retake["tasks"]["run"]["seconds"] == 391.0
    for i in range(times.EARLIER_KEPT + 2):   # the history is bounded
        merged = times.merge(merged, dict(new, tasks={"run": _task(
            "run", 390.0 + i, "c%06d" % i, f"2026-12-{25 + i} 01:00 UTC")}))
    assert len(merged["earlier"]) == times.EARLIER_KEPT
    assert merged["earlier"][0]["time"].startswith(f"2026-12-{24 + times.EARLIER_KEPT + 1}")


def test_no_earlier_measurement_on_as_many_cpus_means_no_comparison():
    data = {"machine": {"nproc": 2}, "time": "2026-12-24 23:00 UTC",
            "tasks": {"run": _task("run", 390.0, "bbb2222", "2026-12-24 23:00 UTC")},
            "earlier": [{"commit": "aaa1111", "time": "2026-12-18 04:52 UTC", "nproc": 8,
                         "tasks": {"run": 100.0}},
                        {"commit": "aaa2222", "time": "2026-12-17 04:52 UTC", "nproc": 2,
                         "tasks": {"table": 3.0}},    # a task below COMPARED_FROM only
                        {"commit": "aaa3333", "time": "2026-12-16 04:52 UTC", "nproc": 2,
                         "tasks": {"run": 300.0}},    # faster: this one is the slowest seen
                        {"commit": "aaa4444", "time": "2026-12-15 04:52 UTC", "nproc": 2,
                         "tasks": {"run": 410.0}},    # 1.05 times: noise, not a slower machine
                        {"commit": "aaa5555", "time": "2026-12-14 04:52 UTC", "nproc": 2,
                         "loaded": True, "tasks": {"run": 900.0}}]}   # loaded: not a machine's
    assert times.slowest_earlier(data) is None
    assert "times as long" not in times.readme_block(data)


def test_no_measured_command_printed_a_warning():
    """Issue 15: a first run must not warn. The committed measurement keeps each command's
    warning lines (the tool, ``refdem bench times`` then, records them since 9e3bcbe): the default run, cold
    and cached, the quick run and the tutorial printed none."""
    for key, t in DATA["tasks"].items():
        assert "warnings" in t, f"{key} was measured before the study kept warnings: re-measure"
        assert t["warnings"] == [], f"`{t['command']}` printed: {t['warnings']}"


def test_a_warm_task_is_warmed_up_untimed_and_the_others_are_not(tmp_path, monkeypatch):
    """A warm `refdem run` task first runs untimed for WARM_UP_DURATION s (its bed cached even
    when its cold task was not measured first; the fast kernels compiled); the cold tasks, the
    table and the tutorial are timed as they are."""
    calls = []

    class Done:
        returncode, stderr = 0, ""
    monkeypatch.setattr(times.subprocess, "run",
                        lambda args, **kw: calls.append((args, kw["env"]["REFDEM_CACHE"])) or Done())
    for key in ("table", "tutorial_01", "quick_cold", "run_cold"):
        times.warm_up(key, tmp_path, timeout=10)
    assert calls == []
    for key in ("quick", "run", "run_fast"):
        times.warm_up(key, tmp_path, timeout=10)
    for key, (args, _) in zip(("quick", "run", "run_fast"), calls):
        out = args[args.index("--out") + 1]        # a fresh temporary directory
        assert args[:3] == [sys.executable, "-m", "refdem"]
        assert args[2:] == [a.format(out=out) for a in times.TASKS[key][1]] + [
            "--duration", str(times.WARM_UP_DURATION)]
    assert {cache for _, cache in calls} == {str(tmp_path / "warm")}   # the warm tasks' cache

    class Failed:
        returncode, stderr = 1, "boom"
    monkeypatch.setattr(times.subprocess, "run", lambda args, **kw: Failed())
    with pytest.raises(RuntimeError, match="warm-up of refdem run --quick .task quick. exited"):
        times.warm_up("quick", tmp_path, timeout=10)
