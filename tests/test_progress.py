"""What refdem says while it works (refdem.run.progress): loggers, warnings, progress bars."""

import ast
import logging
import math
import warnings
from pathlib import Path

import pytest

import refdem
from refdem.model.presets import saeki2005
from refdem.run import packing, progress
from refdem.run.progress import ProgressBar, log_to_stderr, stop_logging_to_stderr

ROOT = Path(__file__).resolve().parents[1] / "refdem"


def _is_main_guard(node):
    return (isinstance(node, ast.If) and isinstance(node.test, ast.Compare)
            and isinstance(node.test.left, ast.Name) and node.test.left.id == "__name__")


def test_library_code_does_not_print():
    """print() only in the command (refdem/cli), the bench studies' reports (refdem/studies)
    and ``if __name__ == "__main__"`` blocks; everything else logs or warns."""
    found = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in ("cli", "studies"):
            continue
        tree = ast.parse(path.read_text(), str(path))
        skip = {id(n) for node in ast.walk(tree) if _is_main_guard(node) for n in ast.walk(node)}
        for node in ast.walk(tree):
            if (id(node) not in skip and isinstance(node, ast.Call)
                    and isinstance(node.func, ast.Name) and node.func.id == "print"):
                found.append(f"refdem/{rel}:{node.lineno}")
    assert not found, found


def test_refdem_attaches_only_a_null_handler():
    handlers = logging.getLogger("refdem").handlers
    assert any(isinstance(h, logging.NullHandler) for h in handlers)
    assert not [h for h in handlers if isinstance(h, progress.StderrHandler)]


def test_log_to_stderr_shows_the_message_alone_once_and_is_undone(capsys):
    logger = logging.getLogger("refdem.run.sweep")
    level = logging.getLogger("refdem").level
    logger.info("not shown: nothing configured")
    first = log_to_stderr()
    handler = log_to_stderr()                 # again: replaces, never doubles
    try:
        logger.info("sweep: 1/2 points done")
        logging.getLogger("refdem.figures.paper").debug("below INFO: not shown")
    finally:
        stop_logging_to_stderr(handler)
        stop_logging_to_stderr(first)         # already removed: harmless
    logger.info("not shown: undone")
    assert capsys.readouterr().err == "sweep: 1/2 points done\n"
    assert logging.getLogger("refdem").level == level
    assert refdem.log_to_stderr is log_to_stderr


@pytest.fixture
def text_bar(monkeypatch):
    """refdem's own text bar, whether tqdm is installed or not."""
    monkeypatch.setattr(progress, "_tqdm", lambda: None)


def test_text_bar_is_the_old_bar_and_ends_with_a_newline(text_bar, capsys):
    bar = ProgressBar(2.0, "batch of 2: ", every=0.0)
    bar.update(0.5)
    bar.update(1.0)
    bar.close()
    bar.close()                                # idempotent
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1
    frames = err.rstrip("\n").split("\r")[1:]
    assert frames[0].startswith("batch of 2: [#######.......................]  25.0%  "
                                "t = 0.500/2.000 s  elapsed ")
    assert "left " in frames[0] and " s" in frames[0]
    assert frames[-1].startswith("batch of 2: [###############...............]  50.0%")
    assert len(frames) == 2                    # close does not draw the same line twice


def test_a_bar_closes_its_line_when_the_work_stops(text_bar, capsys):
    with pytest.raises(RuntimeError):
        with ProgressBar(1.0, every=0.0) as bar:
            bar.update(0.25)
            raise RuntimeError("a guard stopped the run")
    err = capsys.readouterr().err
    assert err.endswith("\n") and "25.0%" in err


def test_a_disabled_bar_draws_nothing(capsys):
    bar = ProgressBar(1.0, enabled=False)
    bar.update(0.5, force=True)
    bar.close()
    assert capsys.readouterr().err == ""


def test_a_log_line_during_a_text_bar_is_written_above_it(text_bar, capsys):
    handler = log_to_stderr()
    try:
        bar = ProgressBar(1.0, every=0.0)
        bar.update(0.5)
        logging.getLogger("refdem.run.simulate").info("1 system(s) steady at t = 0.5 s; 1 go on")
        bar.update(0.75)
        bar.close()
    finally:
        stop_logging_to_stderr(handler)
    err = capsys.readouterr().err
    lines = err.split("\n")
    # the bar's line is wiped (\r, spaces, \r) before the note, which is a line of its own
    frames = lines[0].split("\r")
    assert "50.0%" in frames[1] and frames[2].strip() == "" and len(frames[2]) == len(frames[1])
    assert frames[3] == "1 system(s) steady at t = 0.5 s; 1 go on"
    assert "75.0%" in lines[1] and lines[2] == "" and len(lines) == 3


def test_tqdm_bar_when_installed(capsys):
    pytest.importorskip("tqdm")
    handler = log_to_stderr()
    try:
        bar = ProgressBar(2.0, "batch of 2: ", every=0.0)
        assert bar.tqdm is not None
        bar.update(1.0)
        logging.getLogger("refdem.run.sweep").info("a note above the bar")
        bar.update(2.0)
        bar.close()
    finally:
        stop_logging_to_stderr(handler)
    err = capsys.readouterr().err
    assert err.endswith("\n")
    assert "a note above the bar\n" in err
    assert "batch of 2: 100%" in err and "2.000/2.000 s" in err and "ms/s" in err


def test_settling_end_estimate_bounds_and_order():
    est = packing.settling_end_estimate
    assert est(0.0, 0.0) == packing.SETTLE_MIN_TIME
    assert est(0.2, packing.SETTLE_SPEED / 2) == 0.2              # at rest: now
    assert est(0.1, 0.24) == pytest.approx(
        0.1 + math.log(0.24 / packing.SETTLE_SPEED) / packing.SETTLE_DAMPING_RATE)
    assert est(0.1, 0.5) > est(0.1, 0.05) > est(0.1, 0.005)
    assert est(4.9, 1e6) == packing.SETTLE_MAX_TIME
    assert est(0.1, math.nan) == packing.SETTLE_MAX_TIME


def test_settling_is_one_line_and_one_bar_not_a_line_per_report(text_bar, monkeypatch, capsys):
    """progress=True: the settling's start on the logger, then one bar redrawn in place up
    to the estimate, which ends with a newline (was: a line every 2 s, 50-66 for the
    default bed)."""
    monkeypatch.setattr(packing, "SETTLE_REPORT_EVERY", 0.0)   # a report at every look
    monkeypatch.setattr(progress, "REDRAW_EVERY", 0.0)         # and a draw at every report
    monkeypatch.setattr(progress, "LOG_REDRAW_EVERY", 0.0)     # (capsys's stderr is no terminal)
    config = saeki2005().replace(**{"filling.per_cavity": 2, "cavities.radius": 0.015,
                                    "numerics.steps_per_contact": 10})
    handler = log_to_stderr()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            packing.settled_packing(config, cache=False, progress=True)
    finally:
        stop_logging_to_stderr(handler)
    err = capsys.readouterr().err
    lines = err.split("\n")
    assert len(lines) == 3 and lines[2] == ""                  # two lines, each ended
    assert lines[0].startswith("settling cavity 0 (2 grains) at a step of")
    frames = lines[1].split("\r")[1:]
    assert len(frames) > 5
    assert all(f.startswith("settling cavity 0 (2 grains): [") for f in frames)
    assert "100.0%" in frames[-1] and "max speed" in frames[-1]


def test_a_bar_counts_from_its_origin(text_bar, capsys):
    bar = ProgressBar(1.0, "run: ", every=0.0, origin=-0.25)   # a run that starts at t0 = -0.25 s
    bar.update(-0.25)
    bar.update(0.5)
    bar.close()
    frames = capsys.readouterr().err.rstrip("\n").split("\r")[1:]
    assert "  0.0%  t = 0.000/1.000 s" in frames[0]
    assert " 75.0%  t = 0.750/1.000 s" in frames[-1]


def test_a_bar_into_a_log_file_is_drawn_less_often_than_on_a_terminal(tmp_path):
    """Into a file or a pipe every draw stays in the log (tqdm and the text bar redraw with
    \\r): the default interval there is LOG_REDRAW_EVERY, 1 s on a terminal or in a notebook."""
    import io
    import os
    import pty

    assert progress.default_every(io.StringIO()) == progress.LOG_REDRAW_EVERY == 30.0
    with open(tmp_path / "run.log", "w") as log:
        assert progress.default_every(log) == progress.LOG_REDRAW_EVERY
    leader, follower = pty.openpty()
    try:
        with os.fdopen(follower, "w", closefd=False) as terminal:
            assert progress.default_every(terminal) == progress.REDRAW_EVERY == 1.0
    finally:
        os.close(leader)
        os.close(follower)

    class OutStream(io.StringIO):   # what a Jupyter kernel's sys.stderr is
        pass
    OutStream.__module__ = "ipykernel.iostream"
    assert progress.default_every(OutStream()) == progress.REDRAW_EVERY
    closed = io.StringIO()
    closed.close()
    assert progress.default_every(closed) == progress.LOG_REDRAW_EVERY
