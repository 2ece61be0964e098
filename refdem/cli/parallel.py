"""The "parallel" options of ``refdem sweep`` and ``refdem figure``: --workers,
--scheduler, --max-batch, the executor they ask for, and the handling of SIGTERM."""

from __future__ import annotations

import contextlib
import signal
import sys
from pathlib import Path

from refdem.cli.config_args import ConfigError
from refdem.run.sweep import MAX_BATCH, available_cores, process_pool

#: MAX_BATCH: the default of --max-batch (refdem.run.sweep.MAX_BATCH).
#: Seconds to wait for a --scheduler to answer.
CONNECT_TIMEOUT = 10.0


def add_parallel_args(p) -> None:
    g = p.add_argument_group("parallel")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"run batches in N local processes (default and most: one per core, "
                        f"{available_cores()} here; 1: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run batches on a Dask distributed cluster (needs refdem[cluster])")
    g.add_argument("--max-batch", type=int, default=MAX_BATCH, metavar="N",
                   help=f"largest number of systems integrated together (default {MAX_BATCH})")


def check_parallel_args(args) -> None:
    """Refuse a --workers or --max-batch below 1 (ConfigError, one line), before anything runs."""
    workers = getattr(args, "workers", None)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers} is not allowed: must be >= 1 (1: in this process)")
    max_batch = getattr(args, "max_batch", MAX_BATCH)
    if max_batch is not None and max_batch < 1:
        raise ConfigError(f"--max-batch {max_batch} is not allowed: must be >= 1")


def make_executor(args, n_points=None):
    """A concurrent.futures executor from --workers / --scheduler, or None (serial).

    --workers defaults to one process per core (:func:`available_cores`), so that a
    sweep keeps every core busy; never more processes than ``n_points`` (if known),
    and none for a single point. The processes are refdem.run.sweep.process_pool's
    (they stop when asked, after saving their batch, and never outlive this one).
    A --scheduler that does not answer within :data:`CONNECT_TIMEOUT` s is a
    ConfigError.
    """
    check_parallel_args(args)
    if getattr(args, "scheduler", None):
        try:
            from dask.distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs Dask: pip install 'refdem[cluster]'") from None
        try:
            return Client(args.scheduler, timeout=CONNECT_TIMEOUT).get_executor()
        except Exception as exc:   # unreachable, refused, a malformed address
            why = " ".join(str(exc).split()) or type(exc).__name__
            raise ConfigError(f"--scheduler {args.scheduler}: cannot connect within "
                              f"{CONNECT_TIMEOUT:g} s ({why:.200})") from None
    workers = getattr(args, "workers", None)
    if workers is None:
        workers = available_cores()
    elif workers > available_cores():
        # more local processes than cores run no faster and each holds a batch in memory
        print(f"note: --workers {workers} is more than the {available_cores()} cores this "
              f"process may use: running {available_cores()} worker processes",
              file=sys.stderr, flush=True)
        workers = available_cores()
    if n_points is not None:
        workers = min(workers, n_points)
    if workers > 1:
        return process_pool(workers)
    return None


def _sigterm(signum, frame):
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_interrupts():
    """While inside, SIGTERM raises KeyboardInterrupt (so that ``kill PID`` stops a sweep
    as Ctrl-C does: workers stopped, finished points kept, exit status 130); the old
    handler is restored on exit. A no-op outside the main thread."""
    try:
        old = signal.signal(signal.SIGTERM, _sigterm)
    except ValueError:           # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def command_line(name: str, out) -> str:
    """The command line to name in a directory's lock: this process's arguments when it is
    the ``refdem`` command (console script or python -m refdem), else ``refdem NAME --out OUT``."""
    import shlex
    import sys
    argv0 = sys.argv[0] if sys.argv else ""
    if sys.argv[1:2] == [name] and (argv0.endswith("refdem") or argv0.endswith("__main__.py")):
        return shlex.join(["refdem", *sys.argv[1:]])
    return f"refdem {name} --out {out}"


def lock_directory(name: str, out):
    """Take refdem.run.files.DirectoryLock on ``out`` for ``refdem NAME``; a stale lock (its
    process gone) is taken over with a note on stderr. DirectoryInUse if it is held."""
    import sys
    from refdem.run.files import DirectoryLock
    lock = DirectoryLock(out, command_line(name, out)).acquire()
    if lock.stale is not None:
        print(f"refdem {name}: note: took over the stale lock of {out} (pid "
              f"{lock.stale.get('pid')}, {lock.stale.get('command')}: that process is gone)",
              file=sys.stderr)
    return lock


def _saved_batches(out) -> str:
    """What the interrupt message adds about DIR/points' saved batch states (whole-state
    checkpoints of unfinished batches, which the same command continues)."""
    n = len(list((Path(out) / "points").glob("batch-*.partial.npz")))
    return f" with the saved state of {n} unfinished batch{'es' if n != 1 else ''}" if n else ""


def run_with_pool(name: str, args, work, n_points=None):
    """``refdem NAME``'s work on the executor of --workers / --scheduler, under the lock of
    --out: ``work(executor) -> result``; returns (exit status, result or None).

    The faults become one line on stderr and a status: bad input or a directory in use
    2; a checkpoint that cannot be trusted, a simulation that stopped, a worker process
    that died 1; Ctrl-C or SIGTERM 130, after the executor is stopped (queued batches
    cancelled, running workers asked to save their state and leave:
    refdem.run.sweep.stop_executor); the interrupt message counts the unfinished batches
    whose state was saved (a batch still settling its beds has none: it starts again).
    """
    import sys
    from concurrent.futures import BrokenExecutor

    from refdem.cli.config_args import cache_warning
    from refdem.model.errors import SimulationError
    from refdem.run.files import DirectoryInUse
    from refdem.run.sweep import CheckpointError, stop_executor
    cmd = f"refdem {name}"
    resume = "run the same command again to resume"
    executor = lock = None
    with sigterm_interrupts():
        try:
            lock = lock_directory(name, args.out)
            cache_warning(cmd)
            executor = make_executor(args, n_points)
            return 0, work(executor)
        except (ConfigError, ValueError, DirectoryInUse) as exc:
            print(f"{cmd}: error: {exc}", file=sys.stderr)
            return 2, None
        except CheckpointError as exc:
            print(f"{cmd}: checkpoint problem: {exc}", file=sys.stderr)
            return 1, None
        except SimulationError as exc:
            print(f"{cmd}: a simulation stopped: {exc}", file=sys.stderr)
            return 1, None
        except BrokenExecutor as exc:
            print(f"{cmd}: a worker process died ({exc}); the finished points are in "
                  f"{args.out}/points, {resume}", file=sys.stderr)
            return 1, None
        except KeyboardInterrupt:
            stop_executor(executor)
            executor = None
            print(f"\n{cmd}: interrupted; finished points are in {args.out}/points"
                  f"{_saved_batches(args.out)}, {resume}", file=sys.stderr)
            return 130, None
        finally:
            if executor is not None and hasattr(executor, "shutdown"):
                executor.shutdown()
            if lock is not None:
                lock.release()
