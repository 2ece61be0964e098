"""Where a sweep's batches run (refdem.run.sweep): executors, process pools, signals.

:func:`process_pool` makes a pool of local processes, each started by
:func:`worker_init` (SIGINT ignored, SIGTERM interrupts the running batch, a thread
that ends the worker when its parent is gone); :func:`_run_batch` is what a worker
runs (a batch of simulate_batch, its progress file, its points saved at once);
:func:`stop_executor` stops a pool after an interrupt (each running worker saves its
batch's state and exits); :func:`executor_workers` and :func:`available_cores` say how
many batches run at once.
"""

from __future__ import annotations

import contextlib
import functools
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from refdem.model._validate import check_int
from refdem.run.simulate import simulate_batch
from refdem.run.sweep_store import PROGRESS_EVERY, _save_points, _write_progress


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity; os.cpu_count elsewhere): the
    default number of worker processes of refdem sweep and refdem figure."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def executor_workers(executor) -> int:
    """How many batches an executor runs at once: a process pool's max_workers, a Dask
    client's worker count (ClientExecutor), else 1."""
    n = getattr(executor, "_max_workers", None)
    if n:
        return int(n)
    client = getattr(executor, "_client", None)
    if client is not None:
        try:
            return max(1, len(client.scheduler_info()["workers"]))
        except Exception:  # an unreachable scheduler: let submit() report it
            return 1
    return 1


#: Seconds between two looks of a pool worker at its parent process (worker_init).
PARENT_WATCH_EVERY = 0.5
#: Seconds stop_executor waits for the running workers to save and exit before killing them.
STOP_TIMEOUT = 10.0

_POOL_WORKER = False      # this process is a worker of process_pool (worker_init ran)
_BATCH_RUNNING = False    # ... and is running a batch (_run_batch: integrating, saving)


def _worker_sigterm(signum, frame):
    """SIGTERM in a pool worker: interrupt the running batch (KeyboardInterrupt, so that
    simulate_batch saves its state_file), or, idle, leave at once."""
    if _BATCH_RUNNING:
        raise KeyboardInterrupt
    os._exit(0)


def worker_init(parent: int):
    """Initializer of every process of :func:`process_pool` (module level: picklable).

    SIGINT is ignored (the parent gets the terminal's Ctrl-C and stops the pool:
    :func:`stop_executor`); SIGTERM interrupts the running batch, which saves its
    state and exits (:func:`_run_batch`). A daemon thread looks at the parent
    every :data:`PARENT_WATCH_EVERY` s; when it is gone (killed), the worker
    interrupts itself the same way, so that no worker outlives its parent.
    ``parent`` is the pool's process id, taken in the parent before the worker
    started: a parent killed before this initializer ran is seen as gone (had the
    worker read ``os.getppid()`` here, it would watch its new parent, init, for ever).
    """
    global _POOL_WORKER
    _POOL_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_sigterm)
    main = threading.main_thread().ident
    # started with SIGTERM held, the watch thread never takes it (it inherits the mask): the
    # main thread alone does, so that _sigterm_held holds a stop sent to the process
    with _sigterm_held():
        threading.Thread(target=_watch_parent, args=(parent, main), name="refdem-watch-parent",
                         daemon=True).start()


def _watch_parent(parent: int, main: int):
    """The watch thread of a pool worker (:func:`worker_init`): every PARENT_WATCH_EVERY s a
    look at the parent process ``parent``; once it is gone, the worker leaves at once if idle,
    else interrupts its main thread (``main``, a thread ident) with SIGTERM, which saves the
    batch's state and leaves, and ends the process if that takes more than 6 STOP_TIMEOUT."""
    while os.getppid() == parent:
        time.sleep(PARENT_WATCH_EVERY)
    if not _BATCH_RUNNING:
        os._exit(0)
    signal.pthread_kill(main, signal.SIGTERM)   # the main thread saves and leaves ...
    deadline = time.monotonic() + 6 * STOP_TIMEOUT
    while time.monotonic() < deadline:
        time.sleep(PARENT_WATCH_EVERY)
        if not _BATCH_RUNNING:                   # ... or its batch ended (points saved)
            os._exit(0)
    os._exit(1)                                  # ... or, stuck, is ended here


def process_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of ``workers`` local processes started by :func:`worker_init` (the executor
    of refdem sweep / refdem figure --workers N)."""
    check_int("process_pool workers", workers, 1)
    return ProcessPoolExecutor(workers, initializer=worker_init, initargs=(os.getpid(),))


def stop_executor(executor, timeout=STOP_TIMEOUT) -> None:
    """Stop ``executor`` now (after an interrupt): cancel its queued calls, ask the
    running workers to stop (SIGTERM: :func:`worker_init`'s handler makes each save
    its batch's state and exit) and kill those still alive after ``timeout`` s.
    Processes of a ProcessPoolExecutor are signalled; other executors (Dask) get
    shutdown(wait=False), which cancels their futures. Safe to call twice."""
    if executor is None:
        return
    procs = list((getattr(executor, "_processes", None) or {}).values())
    with contextlib.suppress(Exception):
        try:
            executor.shutdown(wait=False, cancel_futures=True)
        except TypeError:          # an executor without cancel_futures (Dask's)
            executor.shutdown(wait=False)
    for proc in procs:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            if proc.is_alive():
                os.kill(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + timeout
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(max(0.0, deadline - time.monotonic()))
    for proc in procs:
        with contextlib.suppress(Exception):
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)


def _state_kw(state_file) -> dict:
    """``{"state_file": path}`` when a whole-state checkpoint file is asked for, else {}."""
    return {} if state_file is None else {"state_file": Path(state_file)}


def _run_batch(configs, progress_file=None, progress_every=PROGRESS_EVERY, backend=None,
               state_file=None, point_files=None, force_dt=False):
    """Worker entry point (module level, so that process pools can pickle it); ``backend``
    a name or spec (refdem.run.backend.resolve_backend), resolved in the worker.

    state_file: the batch's whole-state checkpoint (see :func:`_state_kw`); point_files:
    where to save each finished point at once (so that a point finished in a worker is
    kept even if its parent is gone). In a worker of :func:`process_pool` an interrupt
    (SIGTERM, or the parent gone) ends the process once the batch's state is saved.
    """
    global _BATCH_RUNNING
    checkpoint = (None if progress_file is None else
                  functools.partial(_write_progress, progress_file))
    _BATCH_RUNNING = True
    try:
        results = simulate_batch(configs, progress=False, checkpoint=checkpoint,
                                 checkpoint_every=progress_every, backend=backend,
                                 force_dt=force_dt, **_state_kw(state_file))
        with _sigterm_held():     # a stop while the points are written waits for them
            _save_points(results, point_files)
        return results
    except KeyboardInterrupt:
        if _POOL_WORKER:     # the state is saved: leave now, never wait on a dead pipe
            os._exit(130)
        raise
    finally:
        _BATCH_RUNNING = False


@contextlib.contextmanager
def _sigterm_held():
    """SIGTERM held back (pending, delivered when the block ends) in this thread, where
    pthread_sigmask exists; elsewhere nothing. In a worker of :func:`process_pool` no
    other thread takes SIGTERM (:func:`worker_init`), so a stop sent to the process waits
    too."""
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None:
        yield
        return
    mask(signal.SIG_BLOCK, {signal.SIGTERM})
    try:
        yield
    finally:
        mask(signal.SIG_UNBLOCK, {signal.SIGTERM})
