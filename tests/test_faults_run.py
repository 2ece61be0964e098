"""``refdem run`` under faults: kill -9 and continue, Ctrl-C and continue, concurrent writers,
read-only and occupied paths, output options checked before anything runs.

Tiny runs (8 grains in one cavity, t_c/10) with the packing cache in a directory shared
by the module; the subprocesses import this checkout (PYTHONPATH).
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from refdem.cli.main import main
from refdem.run import checkpoint as ck
from refdem.run.files import LOCK_NAME, DirectoryLock, atomic_write_text
from refdem.run.simulate import SimulationResult

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--per-cavity", "8", "--duration", "0.02", "--cavities", "1", "--no-progress",
        "--set", "numerics.steps_per_contact=10"]


def _env(cache_dir):
    env = dict(os.environ, REFDEM_CACHE=str(cache_dir), PYTHONPATH=str(ROOT))
    return env


def _same_result(a_path, b_path):
    a, b = SimulationResult.load(a_path), SimulationResult.load(b_path)
    for name in ("t", "x", "u", "primary_force", "energy", "energy_residual"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.ledger == b.ledger and a.config == b.config
    for sa, sb in zip(a.snapshots, b.snapshots):
        np.testing.assert_array_equal(sa["pos"], sb["pos"])


def test_kill_9_then_the_same_command_continues_to_the_uninterrupted_result(tmp_path, cache):
    args = [*TINY, "--duration", "0.05", "--checkpoint-every", "0.2"]
    assert main(["run", *args, "--out", str(tmp_path / "whole")]) == 0
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "refdem", "run", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, env=_env(cache), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    partial = out / "run.partial.npz"
    deadline = time.monotonic() + 120
    while not partial.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.2)
    if proc.poll() is not None:
        pytest.skip("the run finished before it could be killed (machine too fast for 0.05 s)")
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert partial.exists() and (out / LOCK_NAME).exists()       # its record is left
    t_saved = ck.read_meta(partial)["t"]
    assert 0 < t_saved < 0.05
    done = subprocess.run(cmd, env=_env(cache), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "stale lock" in done.stderr and "continues from there" in done.stderr
    _same_result(out / "run.npz", tmp_path / "whole" / "run.npz")
    assert not partial.exists()
    assert_unlocked(out)


def test_sigint_saves_the_state_and_says_how_to_continue(tmp_path, cache):
    args = [*TINY, "--duration", "0.3", "--checkpoint-every", "1000"]
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "refdem", "run", *args, "--out", str(out)]
    proc = subprocess.Popen(cmd, env=_env(cache), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    # the configuration is printed just before the run starts: wait for it, then a bit
    for line in proc.stdout:
        if line.startswith("  time"):
            break
    time.sleep(1.0)
    if proc.poll() is not None:
        pytest.skip("the run finished before it could be interrupted")
    t0 = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert time.monotonic() - t0 < 10
    assert proc.returncode == 130, err
    assert "run the same command to continue" in err and "Traceback" not in err
    assert (out / "run.partial.npz").exists()
    assert_unlocked(out)


def test_a_second_writer_of_one_out_is_refused(tmp_path, cache, capsys):
    out = tmp_path / "o"
    out.mkdir()
    with DirectoryLock(out, "refdem run --frequency 9"):
        assert main(["run", *TINY, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert "in use by another refdem process" in err and str(os.getpid()) in err
        assert err.count("\n") == 1
    assert not (out / "run.npz").exists()
    assert main(["run", *TINY, "--out", str(out)]) == 0     # free again


def test_a_partial_run_of_another_configuration_is_never_picked_up(tmp_path, cache, capsys):
    out = tmp_path / "o"
    import refdem.run.simulate as sim
    real = sim.simulate

    def interrupted(config, **kw):   # a Ctrl-C at the 2nd guard
        calls = []

        def cb(p):
            calls.append(1)
            if len(calls) == 2:
                signal.raise_signal(signal.SIGINT)
        return real(config, checkpoint=cb, **{**kw, "checkpoint_every": 0.0})

    sim.simulate = interrupted
    try:
        assert main(["run", *TINY, "--frequency", "9", "--out", str(out)]) == 130
    finally:
        sim.simulate = real
    assert "run the same command to continue" in capsys.readouterr().err
    assert main(["run", *TINY, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "another configuration" in err and "excitation.frequency = 9.0 (now 8.3)" in err
    assert (out / "run.partial.npz").exists() and not (out / "run.npz").exists()
    assert main(["run", *TINY, "--frequency", "9", "--out", str(out)]) == 0
    assert "continues from there" in capsys.readouterr().err
    assert main(["run", *TINY, "--frequency", "9", "--out", str(tmp_path / "w")]) == 0
    _same_result(out / "run.npz", tmp_path / "w" / "run.npz")
    # --restart discards a partial of another configuration
    sim.simulate = interrupted
    try:
        assert main(["run", *TINY, "--out", str(out)]) == 130
    finally:
        sim.simulate = real
    capsys.readouterr()
    assert main(["run", *TINY, "--frequency", "9", "--restart", "--out", str(out)]) == 0
    assert "--restart: the interrupted run" in capsys.readouterr().err


@pytest.mark.parametrize("make", ["file_out", "npz_is_dir", "png_is_dir", "read_only",
                                  "under_a_file"])
def test_output_problems_are_found_before_anything_runs(tmp_path, cache, capsys, monkeypatch, make):
    import refdem.run.simulate as sim
    ran = []
    monkeypatch.setattr(sim, "simulate", lambda *a, **k: ran.append(1))
    out = tmp_path / "o"
    if make == "file_out":
        out.write_text("a file")
    elif make == "under_a_file":   # cannot be made (the check root cannot skip)
        out.write_text("a file")
        out = out / "sub"
    else:
        out.mkdir()
    if make == "npz_is_dir":
        (out / "run.npz").mkdir()
    if make == "png_is_dir":
        (out / "run.png").mkdir()
    if make == "read_only":
        if os.geteuid() == 0:
            pytest.skip("root writes into read-only directories")
        out.chmod(0o500)
    try:
        assert main(["run", *TINY, "--out", str(out)]) == 2
    finally:
        if make == "read_only":
            out.chmod(0o700)
    err = capsys.readouterr().err
    assert err.startswith("refdem run: error: ") and err.count("\n") == 1, err
    assert not ran
    if out.is_dir():
        assert not list(out.glob(".*.tmp"))


@pytest.mark.parametrize("option", [["--checkpoint-every", "nan"], ["--checkpoint-every", "-1"],
                                    ["--plot-periods", "0"], ["--plot-periods", "inf"]])
def test_bad_output_options_are_refused_at_once(tmp_path, cache, capsys, option):
    assert main(["run", *TINY, *option, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert option[0] in err and err.count("\n") == 1
    assert not (tmp_path / "run.npz").exists()


def test_dump_config_to_an_unwritable_place_is_one_line(tmp_path, capsys):
    (tmp_path / "d").mkdir()
    assert main(["run", "--dump-config", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "is a directory" in err and err.count("\n") == 1


def test_atomic_writes_use_unique_temporary_names_and_readers_see_whole_files(tmp_path):
    """Two threads writing one file and a reader racing them: every read is one whole version."""
    import threading
    path = tmp_path / "f.txt"
    atomic_write_text(path, "a" * 100_000)
    stop = threading.Event()
    bad = []

    def writer(ch):
        while not stop.is_set():
            atomic_write_text(path, ch * 100_000)

    def reader():
        while not stop.is_set():
            text = path.read_text()
            if len(text) != 100_000 or len(set(text)) != 1:
                bad.append(len(text))
    threads = [threading.Thread(target=writer, args=(c,)) for c in "bc"] + [
        threading.Thread(target=reader)]
    for th in threads:
        th.start()
    time.sleep(1.0)
    stop.set()
    for th in threads:
        th.join()
    assert not bad
    assert not list(tmp_path.glob(".*.tmp"))


def assert_unlocked(directory):
    """The directory's lock is free: it can be taken, and the file names no owner."""
    lock = DirectoryLock(directory, "test").acquire()
    assert lock.stale is None, lock.stale
    lock.release()


def hold_lock(directory, command="another refdem"):
    """A subprocess that holds the directory's lock (until it is killed)."""
    code = ("import sys, time; from refdem.run.files import DirectoryLock; "
            "DirectoryLock(sys.argv[1], sys.argv[2]).acquire(); print('held', flush=True); "
            "time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", code, str(directory), command],
                            env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_a_killed_owners_lock_is_taken_a_live_ones_is_not(tmp_path):
    from refdem.run.files import DirectoryInUse
    holder = hold_lock(tmp_path, "refdem sweep --out here")
    with pytest.raises(DirectoryInUse, match=f"refdem sweep --out here, pid {holder.pid}"):
        DirectoryLock(tmp_path, "me").acquire()
    holder.kill()
    holder.wait()
    with DirectoryLock(tmp_path, "me") as lock:       # the kernel released the killed one's lock
        assert lock.stale["pid"] == holder.pid
        with pytest.raises(DirectoryInUse, match=f"pid {os.getpid()}"):
            DirectoryLock(tmp_path, "other").acquire()
    assert_unlocked(tmp_path)


def test_many_processes_racing_for_a_stale_lock_never_both_hold_it(tmp_path):
    """Six processes take the lock of a killed owner at the same moment: exactly one wins."""
    import json
    import socket
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": 999999999, "host": socket.gethostname()}))
    code = ("import sys, time; from refdem.run.files import DirectoryLock, DirectoryInUse\n"
            "time.sleep(max(0.0, float(sys.argv[2]) - time.time()))\n"
            "try:\n    l = DirectoryLock(sys.argv[1], 'racer').acquire(); time.sleep(1.0); print('won')\n"
            "except DirectoryInUse:\n    print('lost')")
    start = time.time() + 1.5
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path), str(start)],
                              env=dict(os.environ, PYTHONPATH=str(ROOT)), stdout=subprocess.PIPE,
                              text=True) for _ in range(6)]
    outcomes = [p.communicate(timeout=60)[0].strip() for p in procs]
    assert sorted(outcomes) == ["lost"] * 5 + ["won"], outcomes


@pytest.mark.parametrize("content", ["[1, 2]", "not json", '{"pid": -1}', '{"pid": 1}'])
def test_a_lock_file_with_garbage_is_taken(tmp_path, content):
    (tmp_path / LOCK_NAME).write_text(content)
    with DirectoryLock(tmp_path, "me") as lock:
        assert lock.stale is not None
    assert_unlocked(tmp_path)


def test_a_lock_file_that_is_a_directory_is_one_line(tmp_path, cache, capsys):
    (tmp_path / LOCK_NAME).mkdir()
    assert main(["run", *TINY, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "is a directory" in err


def test_the_energy_guard_stops_a_broken_balance_and_lets_the_ledgers_own_error_pass():
    """refdem.run.observers.check_state on one grain at rest in a cavity and a ledger whose
    residual is a given share of the energy exchanged (100 J, far above the floor): 9 %
    (below MAX_ENERGY_RESIDUAL = 10 %: the friction chatter of the ramp factor 2 used until
    2026-12-24 reached 4.6 % at a resonance, docs/validation.md) passes; 11 % stops the run with the share, the limit
    and the system in the error."""
    from types import SimpleNamespace
    from refdem.model.errors import SimulationError
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    from refdem.run.observers import MAX_ENERGY_RESIDUAL, check_state
    from .simhelpers import small_config
    cfg = small_config(per_cavity=1)
    scene = scene_from_configs([cfg, cfg], cfg.time_step())
    z = np.zeros((2, 3))
    pos = np.array([[0.0, scene.r * 1.01, 0.0]] * 2)
    state = State(0.0, pos, z.copy(), z.copy(), np.zeros(2), np.zeros(2), np.array([0, 1]),
                  np.array([0, 1]))
    assert MAX_ENERGY_RESIDUAL == 0.10

    def ledger(shares, friction=10.0):
        shares = np.asarray(shares, float)
        return SimpleNamespace(totals={"support_work": np.full(2, 100.0),
                                       "friction_pp": np.full(2, friction),
                                       "friction_pw": np.zeros(2)},
                               dissipated=np.full(2, 100.0), energy=np.zeros(2),
                               energy0=np.zeros(2), residual=100.0 * shares)

    check_state(state, scene, ledger([0.09, -0.09]), 1000)
    with pytest.raises(SimulationError, match=r"energy balance of system 1 broken .* residual "
                                              r"-11\.00 % of the energy exchanged \(limit 10 %") as info:
        check_state(state, scene, ledger([0.05, -0.11]), 1000)
    assert "halve it" in str(info.value) and "slip_ramp_factor" not in str(info.value)
    # more booked than lost, mostly friction: the signature of friction chatter, which a
    # smaller dt does not cure (docs/theory.md "Friction chatter"): the advice says so
    with pytest.raises(SimulationError, match=r"friction is 80 % of the booked dissipation .*"
                                              r"contacts.slip_ramp_factor, now 4\); otherwise dt"):
        check_state(state, scene, ledger([0.05, 0.11], friction=80.0), 1000)


def test_atomic_write_names_its_temporary_by_pid_and_random_part(tmp_path, monkeypatch):
    import refdem.run.files as files
    seen = []
    real = files.tempfile.mkstemp

    def spy(*args, **kw):
        fd, name = real(*args, **kw)
        seen.append(Path(name))
        return fd, name
    monkeypatch.setattr(files.tempfile, "mkstemp", spy)
    atomic_write_text(tmp_path / "f.txt", "x")
    atomic_write_text(tmp_path / "f.txt", "y")
    assert [p.parent for p in seen] == [tmp_path, tmp_path]          # the target's directory
    for p in seen:
        assert p.name.startswith(f".f.txt.{os.getpid()}.") and p.name.endswith(".tmp")
    assert seen[0] != seen[1]                                         # a random part
    assert (tmp_path / "f.txt").read_text() == "y"


def test_refdem_has_one_temporary_file_then_rename():
    """Every rename onto a file goes through refdem.run.files.atomic_write (docs/files.md)."""
    import ast
    root = Path(__file__).resolve().parents[1] / "refdem"
    found = []
    for path in root.rglob("*.py"):
        if path == root / "run" / "files.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("replace", "rename")
                    and isinstance(node.func.value, ast.Name) and node.func.value.id == "os"):
                found.append(f"{path.relative_to(root.parent)}:{node.lineno}")
            if isinstance(node, ast.ImportFrom) and node.module == "os" and any(
                    a.name in ("replace", "rename") for a in node.names):
                found.append(f"{path.relative_to(root.parent)}:{node.lineno}")
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr in ("mkstemp", "NamedTemporaryFile")):
                found.append(f"{path.relative_to(root.parent)}:{node.lineno}")
    assert not found, found
