"""Sweeps under faults: failing points, interrupts and killed parents with workers, locked
and unwritable output directories, bad parallel and sweep options (issue 13)."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

import refdem.run.sweep as sw
import refdem.run.sweep_pool as sweep_pool
import refdem.run.sweep_store as sweep_store
from refdem.cli.main import main
from refdem.model.errors import SimulationError
from refdem.model.presets import saeki2005
from refdem.run.files import LOCK_NAME, DirectoryInUse, DirectoryLock
from tests.test_faults_run import assert_unlocked, hold_lock
from refdem.run.sweep import SweepFailed, process_pool, sweep

ROOT = Path(__file__).resolve().parents[1]
# soft contacts (K / 100) keep the time step large and the runs short
SOFT = {"contacts.particle_particle.stiffness": 1e5, "contacts.particle_wall.stiffness": 1.3e5}
TINY_ARGS = ["--per-cavity", "6", "--radius", "0.015", "--cavities", "1", "--duration", "0.02",
             "--set", "numerics.steps_per_contact=10", "--no-progress",
             "--set", "contacts.particle_particle.stiffness=1e5",
             "--set", "contacts.particle_wall.stiffness=1.3e5"]


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))


@pytest.fixture(scope="module")
def tiny():
    return saeki2005().replace(**{"filling.per_cavity": 6, "cavities.radius": 0.015,
                                  "cavities.count": 1, "numerics.duration": 0.02,
                                  "numerics.steps_per_contact": 10, **SOFT})


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def _points(out):
    return sorted(p.name for p in (Path(out) / "points").glob("*.npz")
                  if not p.name.startswith("batch-"))


# --- a failing point keeps the rest of its batch -------------------------------------------

@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_point_keeps_the_rest_of_its_batch(tiny, tmp_path, workers):
    # amplitude 1 m trips the overlap guard at once; the batch of 4 is one scene
    ex = process_pool(workers) if workers > 1 else None
    try:
        with pytest.raises(SweepFailed) as info:
            sweep(tiny, frequencies=[8.0, 8.5], amplitude=[0.001, 1.0], out=tmp_path,
                  executor=ex, max_batch=4, progress=False)
    finally:
        if ex is not None:
            ex.shutdown()
    exc = info.value
    assert [i for i, _, _ in exc.failures] == [2, 3]
    assert all(ch["excitation.amplitude"] == 1.0 for _, ch, _ in exc.failures)
    assert "overlap" in str(exc.failures[0][2])
    assert exc.saved == 2 and len(_points(tmp_path)) == 2
    assert str(exc).startswith(f"2 of 4 points stopped; the other 2 points are saved in "
                               f"{tmp_path / 'points'}: point 2 (excitation.amplitude=1.0, "
                               "excitation.frequency=8.0): overlap")
    # the good points are those of a clean sweep of them alone (batching changes nothing)
    good = sweep(tiny, frequencies=[8.0, 8.5], amplitude=[0.001], out=tmp_path / "good",
                 progress=False)
    assert _points(tmp_path) == _points(tmp_path / "good")
    assert not list(tmp_path.glob("points/batch-*"))       # no state left of finished batches
    assert good.rows[0]["rms_x"] > 0


def _planted(monkeypatch, bad, systems_known):
    """simulate_batch stopping every batch that holds a configuration of frequency ``bad``
    (naming it in .systems if systems_known); returns the list of batches asked for."""
    real = sw.simulate_batch
    calls = []

    def planted(configs, **kw):
        freqs = [c.excitation.frequency for c in configs]
        calls.append(freqs)
        if any(f in bad for f in freqs):
            exc = SimulationError(f"planted stop in a batch of {len(freqs)}")
            if systems_known:
                exc.systems = [k for k, f in enumerate(freqs) if f in bad]
            raise exc
        return real(configs, **kw)
    monkeypatch.setattr(sw, "simulate_batch", planted)
    return calls


def test_an_unknown_culprit_is_found_by_halving_the_batch(tiny, tmp_path, monkeypatch):
    calls = _planted(monkeypatch, {8.0}, systems_known=False)
    with pytest.raises(SweepFailed, match=r"^1 of 4 points stopped; the other 3 points are saved"):
        sweep(tiny, frequencies=[7.0, 7.5, 8.0, 8.5], out=tmp_path, max_batch=4, progress=False)
    assert calls == [[7.0, 7.5, 8.0, 8.5], [7.0, 7.5], [8.0, 8.5], [8.0], [8.5]]
    assert len(_points(tmp_path)) == 3


def test_a_named_culprit_is_dropped_and_the_rest_run_once(tiny, tmp_path, monkeypatch):
    calls = _planted(monkeypatch, {7.5, 8.5}, systems_known=True)
    with pytest.raises(SweepFailed) as info:
        sweep(tiny, frequencies=[7.0, 7.5, 8.0, 8.5], out=tmp_path, max_batch=4, progress=False)
    assert calls == [[7.0, 7.5, 8.0, 8.5], [7.0, 8.0]]
    assert [i for i, _, _ in info.value.failures] == [1, 3]
    assert len(_points(tmp_path)) == 2


def test_a_failing_point_on_a_pool_is_bisected_too(tiny, tmp_path):
    """The retry batches are submitted to the executor again (a stub executor that runs a
    planted simulate_batch in this process and records what it is given)."""
    from concurrent.futures import Future

    class Stub:
        def __init__(self):
            self.batches = []

        def submit(self, fn, configs, *args, **kw):
            self.batches.append([c.excitation.frequency for c in configs])
            fut = Future()
            if 8.5 in self.batches[-1]:
                fut.set_exception(SimulationError("planted"))
            else:
                fut.set_result(sw.simulate_batch(configs, progress=False))
            return fut
    ex = Stub()
    with pytest.raises(SweepFailed, match="point 1 .*planted"):
        sweep(tiny, frequencies=[8.0, 8.5, 9.0], out=tmp_path, executor=ex, max_batch=3,
              progress=False)
    assert ex.batches == [[8.0, 8.5, 9.0], [8.0], [8.5, 9.0], [8.5], [9.0]]
    assert len(_points(tmp_path)) == 2


def test_the_cli_reports_each_failed_point_and_exits_1(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", *TINY_ARGS, "--frequencies", "8", "8.5", "--vary",
                 "amplitude=0.001,1.0", "--out", str(out), "--workers", "1"]) == 1
    err = [line for line in capsys.readouterr().err.strip().splitlines() if ": note: " not in line]
    assert len(err) == 1 and err[0].startswith("refdem sweep: a simulation stopped: 2 of 4 points "
                                               f"stopped; the other 2 points are saved in {out}")
    assert "point 3 (excitation.amplitude=1.0, excitation.frequency=8.5)" in err[0]
    assert len(_points(out)) == 2


# --- batch state files ---------------------------------------------------------------------

def test_batches_get_a_state_file_and_an_interrupted_batch_is_run_again_as_it_was(
        tiny, tmp_path, monkeypatch):
    real = sw.simulate_batch
    seen = []

    def with_state(configs, *, state_file=None, **kw):   # a simulate_batch with state_file
        seen.append((state_file, [c.excitation.frequency for c in configs]))
        if len(seen) == 1:
            state_file.write_bytes(b"state")              # interrupted: its state is saved
            raise KeyboardInterrupt
        return real(configs, **kw)
    monkeypatch.setattr(sw, "simulate_batch", with_state)
    with pytest.raises(KeyboardInterrupt):
        sweep(tiny, frequencies=[8.0, 8.5, 9.0], out=tmp_path, max_batch=2, progress=False)
    first, freqs = seen[0]
    assert freqs == [8.0, 8.5] and first.parent == tmp_path / "points"
    assert first.name.startswith("batch-") and first.name.endswith(".partial.npz")
    listed = json.loads(first.with_suffix(".json").read_text())["points"]
    assert len(listed) == 2
    # started again with another batching: the interrupted batch is run as it was
    monkeypatch.setattr(sw, "simulate_batch", with_state)
    sweep(tiny, frequencies=[8.0, 8.5, 9.0], out=tmp_path, max_batch=3, progress=False)
    assert seen[1] == (first, [8.0, 8.5]) and seen[2][1] == [9.0]
    assert len(_points(tmp_path)) == 3
    assert not first.with_suffix(".json").exists()          # finished: its list is gone


def test_stale_batch_states_of_finished_points_are_removed(tiny, tmp_path):
    sweep(tiny, frequencies=[8.0], out=tmp_path, progress=False)
    pid = _points(tmp_path)[0][:-4]
    tag = sweep_store._batch_tag([pid])
    state = tmp_path / "points" / f"batch-{tag}.partial.npz"
    state.write_bytes(b"old")
    state.with_suffix(".json").write_text(json.dumps({"points": [pid]}))
    orphan = tmp_path / "points" / f"batch-{sweep_store._batch_tag(['0' * 20])}.partial.json"
    orphan.write_text(json.dumps({"points": ["0" * 20]}))     # a batch that saved no state
    sweep(tiny, frequencies=[8.0], out=tmp_path, progress=False)
    assert not state.exists() and not state.with_suffix(".json").exists()
    assert not orphan.exists()


# --- interrupts and killed parents with workers --------------------------------------------

def _children(pid):
    """The pids of the live descendants of ``pid`` (from the parent pids in /proc/*/stat)."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if fields[0] not in ("Z", "X"):
            parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = [], [pid]
    while todo:
        kids = parents.get(todo.pop(), [])
        found += kids
        todo += kids
    return found


def _alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


N_SLOW = 24
#: Simulated seconds of _start_sweep's short and long points: a short one takes a fraction of
#: a second, a long one 3-8 s of wall time on a 2-core machine.
SHORT, LONG = 0.05, 1.2


def _start_sweep(out):
    """A sweep of N_SLOW points, one per batch, on 2 workers: the N_SLOW / 2 short points
    first (the sweep's order: the --vary field outside the frequencies), then the long
    ones. The gentle 0.3 mm shaking keeps the soft contacts' overlaps below the guard's
    limit."""
    freqs = [f"{7 + 0.125 * k:g}" for k in range(N_SLOW // 2)]
    i = TINY_ARGS.index("--duration")
    tiny = TINY_ARGS[:i] + TINY_ARGS[i + 2:]          # the durations are the --vary's
    cmd = [sys.executable, "-m", "refdem", "sweep", *tiny, "--amplitude", "0.0003",
           "--vary", f"numerics.duration={SHORT},{LONG}", "--frequencies", *freqs,
           "--max-batch", "1", "--workers", "2", "--out", str(out)]
    return subprocess.Popen(cmd, env=_env(), stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _long_batches_shaking(out):
    """How many long batches are shaking now: a worker writes its batch's progress file
    DIR/.running-<k>.json (its "duration") when the batch starts shaking, and the sweep
    removes it when the batch ends; a long batch has seconds of shaking left after that."""
    n = 0
    for path in Path(out).glob(".running-*.json"):
        try:
            n += json.loads(path.read_text())["duration"] == pytest.approx(LONG)
        except (OSError, ValueError, KeyError):     # the batch ended meanwhile
            pass
    return n


def _wait_for(condition, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return False


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


@needs_proc
@pytest.mark.parametrize("sig,to", [(signal.SIGINT, "parent"), (signal.SIGTERM, "parent"),
                                    (signal.SIGINT, "group")])
def test_an_interrupted_sweep_with_workers_stops_within_seconds_and_keeps_its_points(
        tmp_path, sig, to):
    """A signal to the sweep (or, as a terminal's Ctrl-C, to its whole process group): it
    exits 130 within seconds, keeps the finished points, and both running batches save
    their whole state (points/batch-*.partial.npz) to continue from."""
    out = tmp_path / "sw"
    proc = _start_sweep(out)
    try:
        assert _wait_for(lambda: len(_points(out)) >= 1, 120), "no point finished"
        # both workers shaking a long batch (inside its stepping loop, where an interrupt
        # saves the state), seconds from its end
        assert _wait_for(lambda: _long_batches_shaking(out) >= 2, 120), "no two long batches"
        workers = _children(proc.pid)
        assert len(workers) >= 2
        before = set(_points(out))
        if to == "group":
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        t0 = time.monotonic()
        rc = proc.wait(timeout=30)
        took = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    err = proc.stderr.read()
    assert rc == 130, err
    assert took < 15, took
    assert "interrupted" in err and "Traceback" not in err
    assert before <= set(_points(out)) and len(_points(out)) < N_SLOW
    assert _wait_for(lambda: not any(_alive(w) for w in workers), 5)
    assert len(list((out / "points").glob("batch-*.partial.npz"))) == 2, err
    assert "with the saved state of 2 unfinished batches" in err
    assert_unlocked(out)


@needs_proc
def test_workers_never_outlive_a_killed_parent(tmp_path):
    out = tmp_path / "sw"
    proc = _start_sweep(out)
    workers = []
    try:
        assert _wait_for(lambda: len(_children(proc.pid)) >= 2, 60), "no workers started"
        time.sleep(0.5)
        workers = _children(proc.pid)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        gone = _wait_for(lambda: not any(_alive(w) for w in workers), 5)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        for w in workers:
            if _alive(w):
                os.kill(w, signal.SIGKILL)
    assert gone, [w for w in workers if _alive(w)]


# --- locks and output locations ------------------------------------------------------------

def test_a_second_sweep_in_a_locked_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "sw"
    out.mkdir()
    with DirectoryLock(out, "refdem sweep --out sw (the first)"):
        assert main(["sweep", *TINY_ARGS, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("refdem sweep: error: ")
    assert f"pid {os.getpid()}" in err[0] and "(the first)" in err[0]
    assert not (out / "points").exists() or not _points(out)     # nothing ran


def test_a_figure_in_a_locked_directory_is_refused(tmp_path, capsys):
    with DirectoryLock(tmp_path, "refdem figure fig8 --out here"):
        assert main(["figure", "fig2", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("refdem figure: error: ") and "fig8" in err[0]
    assert not (tmp_path / "fig2").exists()
    assert main(["figure", "fig2", "--out", str(tmp_path), "--no-progress"]) == 0   # released
    assert_unlocked(tmp_path)


def test_the_library_locks_the_sweep_directory_too(tiny, tmp_path):
    holder = hold_lock(tmp_path, "another sweep")
    try:
        with pytest.raises(DirectoryInUse, match="another sweep"):
            sweep(tiny, frequencies=[8.0], out=tmp_path, progress=False)
    finally:
        holder.kill()
        holder.wait()


def test_a_stale_lock_is_taken_over_with_a_note(tmp_path, capsys):
    out = tmp_path / "sw"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(),
                                             "command": "refdem sweep (killed)"}))
    assert main(["sweep", *TINY_ARGS, "--out", str(out), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert f"took over the stale lock of {out} (pid {dead.pid}" in err
    assert len(_points(out)) == 1
    assert_unlocked(out)


@pytest.mark.parametrize("command", ["sweep", "figure", "export-lammps"])
def test_an_out_that_is_a_file_is_refused_before_anything_runs(tmp_path, capsys, command):
    path = tmp_path / "taken"
    path.write_text("not a directory")
    args = {"sweep": ["sweep", *TINY_ARGS], "figure": ["figure", "fig8", "--quick"],
            "export-lammps": ["export-lammps", "--per-cavity", "6", "--no-progress"]}[command]
    assert main([*args, "--out", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"refdem {command}: error: --out {path}: is a file, not a directory"


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0,
                    reason="root writes into read-only directories")
def test_a_read_only_out_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        assert main(["sweep", *TINY_ARGS, "--out", str(out)]) == 2
    finally:
        out.chmod(0o755)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write there" in err[0]


def test_a_table_name_taken_by_a_directory_is_refused(tmp_path, capsys):
    (tmp_path / "sweep.npz").mkdir()
    assert main(["sweep", *TINY_ARGS, "--out", str(tmp_path)]) == 2
    assert "sweep.npz is a directory" in capsys.readouterr().err


# --- options -------------------------------------------------------------------------------

@pytest.mark.parametrize("extra, message", [
    (["--max-batch", "0"], "--max-batch 0 is not allowed: must be >= 1"),
    (["--workers", "0"], "--workers 0 is not allowed: must be >= 1"),
    (["--vary", "seed=0,1", "--vary", "numerics.seed=2"],
     "--vary numerics.seed=2 and --vary seed=0,1 both sweep numerics.seed"),
    (["--frequencies", "8", "--vary", "frequency=7,9"],
     "--vary frequency=7,9 and --frequencies 8 both sweep excitation.frequency"),
    (["--vary", "seed=0,,1"], "--vary seed=0,,1: value 2 is empty"),
    (["--frequency-range", "7", "9", "1e-12"],
     "--frequency-range 7 9 1e-12: makes 2e+12 frequencies, more than the 100000 points"),
    (["--frequency-range", "7", "nan", "0.1"], "every value must be a finite number"),
    (["--frequency-range", "7", "inf", "0.1"], "every value must be a finite number"),
    (["--vary", "seed=" + ",".join(map(str, range(400))), "--frequency-range", "1", "3", "0.004"],
     "the sweep would have 200400 points"),
])
def test_bad_sweep_options_are_refused_in_one_line(tmp_path, capsys, extra, message):
    t0 = time.monotonic()
    assert main(["sweep", *TINY_ARGS, *extra, "--out", str(tmp_path / "sw")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("refdem sweep: error: ") and message in err[0], err
    assert time.monotonic() - t0 < 5
    assert not (tmp_path / "sw").exists()


def test_an_unreachable_scheduler_is_one_line(tmp_path, capsys, monkeypatch):
    pytest.importorskip("dask.distributed")
    import refdem.cli.parallel as par
    monkeypatch.setattr(par, "CONNECT_TIMEOUT", 1.0)
    with socket.socket() as s:            # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert main(["sweep", *TINY_ARGS, "--scheduler", f"tcp://127.0.0.1:{port}",
                 "--out", str(tmp_path / "sw")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith(f"refdem sweep: error: --scheduler tcp://127.0.0.1:{port}: "
                              "cannot connect within 1 s")


def test_a_worker_whose_parent_died_before_its_initializer_leaves_at_once():
    # the pool passes its own pid to worker_init; a worker that starts after its parent was
    # killed (reparented to init) must see the parent gone, not watch init for ever
    code = ("import time\nfrom refdem.run.sweep import worker_init\n"
            "worker_init(parent=2 ** 22 + 12345)\n"          # not this process's parent
            "time.sleep(30)\n")
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", code], env=_env(), timeout=20)
    assert proc.returncode == 0                          # idle: left by os._exit(0)
    assert time.monotonic() - t0 < 10                    # within a look or two, not 30 s


def test_the_interrupt_message_counts_the_saved_batch_states(tmp_path):
    """Only batches that were shaking have a saved state (one still settling its beds has
    none and starts again): the message says how many, and nothing when there are none."""
    from refdem.cli.parallel import _saved_batches
    assert _saved_batches(tmp_path) == ""                      # no points/ yet
    (tmp_path / "points").mkdir()
    (tmp_path / "points" / "batch-0123.partial.json").write_text("{}")   # a sidecar only
    assert _saved_batches(tmp_path) == ""
    (tmp_path / "points" / "batch-0123.partial.npz").write_bytes(b"")
    assert _saved_batches(tmp_path) == " with the saved state of 1 unfinished batch"


def _stop_while_saving(marker):
    """A pool worker's task: a stop sent to the whole process (as stop_executor sends it)
    while the worker writes its points, with the watch thread running beside it."""
    sweep_pool._BATCH_RUNNING = True
    try:
        with sweep_pool._sigterm_held():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.3)                           # the handler must not run in here
            Path(marker).write_text("saved")
        return "not stopped"
    except KeyboardInterrupt:
        return "stopped after " + Path(marker).read_text()
    finally:
        sweep_pool._BATCH_RUNNING = False


@needs_proc
def test_a_stop_sent_to_a_worker_while_it_saves_waits_for_the_save(tmp_path):
    """SIGTERM to a pool worker's process while it writes a batch's points is held until
    they are written (the watch thread, which would otherwise take the signal, has it
    blocked), then acted on."""
    from concurrent.futures import ProcessPoolExecutor
    with ProcessPoolExecutor(1, initializer=sw.worker_init, initargs=(os.getpid(),)) as ex:
        assert ex.submit(_stop_while_saving, str(tmp_path / "m")).result(timeout=60) == \
            "stopped after saved"
