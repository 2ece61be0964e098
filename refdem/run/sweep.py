"""Frequency and parameter sweeps: batching, checkpoints, executors.

``sweep(config, frequencies=[...], radius=[0.02, 0.03], seed=[0, 1])`` runs
the cartesian product of the values given (each keyword a DamperConfig
field, dotted or by a short name of SHORTCUTS); ``sweep_points(points)``
runs any list of (changes, DamperConfig) pairs the same way. Points that share a scene
(see :func:`scene_key`) are integrated together as batched systems of one
set of arrays (refdem.run.simulate.simulate_batch); the batching does not change
the numbers (tests/test_simulate.py, tests/test_sweep.py).

Long runs lose nothing: with ``out=DIR`` every finished point is written at
once, atomically, to DIR/points/<id>.npz, where <id> is a hash of the
point's full configuration and of the simulator's code, and DIR/sweep.json
records the sweep's definition. Because the name says exactly what the
file holds, several sweeps may share one store of points (``points_dir``):
a point one sweep computed is loaded, not recomputed, by every other sweep
that needs it (refdem.figures.paper shares one store among all figures). Started again with the same arguments, the sweep loads the
points already done and runs only the others, so an interrupted sweep ends
with the same result as an uninterrupted one. A checkpoint that cannot be
read, or whose configuration is not the one its name promises, or a DIR
holding a different sweep, raises :class:`CheckpointError` naming the file:
nothing is silently mixed in.

Parallel and distributed: ``executor`` may be any
concurrent.futures.Executor (a ProcessPoolExecutor for the local cores, or
``dask.distributed.Client(address).get_executor()`` for a cluster);
batches are submitted to it and written as they complete. While they run,
each worker writes the simulated time it has reached to
DIR/.running-<k>.json when its batch starts shaking and then every
``progress_every`` seconds (best effort:
on a cluster without a shared file system only finished batches show), and
the sweep prints the progress of every running batch with an estimate of
the time left.

Faults lose nothing either. A batch that stops (a guard's SimulationError,
a bed that cannot be prepared, another ValueError) is run again without
the systems that caused it (``exc.systems``) or, when those are unknown,
split in halves until every failing point is alone: every good point is
computed and saved, and :class:`SweepFailed` lists each failed point with
its reason. Each batch keeps a whole-state checkpoint in the store
(``batch-<hash of its point ids>.partial.npz``, refdem.run.simulate.simulate_batch's
``state_file``), so an interrupted sweep continues its running batches when
started again. An interrupt (KeyboardInterrupt) while batches run on a
process pool cancels the queued batches, asks the running workers to stop
(SIGTERM: each saves its batch's state and exits; :func:`stop_executor`),
keeps every finished point and re-raises. The pools of :func:`process_pool`
start every worker with :func:`worker_init`, so that no worker outlives its
parent. With ``out`` the sweep's directory is locked
(refdem.run.files.DirectoryLock) while it runs; a shared points store is not.

Which error a number carries. With ``seeds=1`` (the default) a point is one
run of one settled bed; its ``rms_x_run_stderr`` is that run's standard error
(refdem.run.analysis.stationarity: the period-to-period noise of *this* bed's
response over the window, with its autocorrelation), and the reported
``rms_x_stderr`` adds the between-seed scatter of one run,
refdem.run.analysis.SEED_SCATTER of the rms, measured on long runs (another
packing seed settles another bed, and the bed creeps slowly: refdem bench
stationarity); it is an estimate, not measured at that point, so such rows say
``error_includes_seeds`` is False. With ``seeds=N >= 2`` every point runs
at numerics.seed = its seed + 0, ..., N-1 (each run an ordinary point of
the batches and of the store); its row's ``rms_x`` is the mean of the N
runs' rms and ``rms_x_stderr`` the between-seed standard error of that mean,
sd(rms over seeds, ddof=1) / sqrt(N), which already contains each run's
own noise; it is never reported smaller than the within-run part,
sqrt(mean(run stderr^2)) / sqrt(N) (``rms_x_stderr = max(rms_x_seed_stderr,
rms_x_run_stderr)``), and ``error_includes_seeds`` is True. The same holds
for ``rms_relative``. The columns of each part are in the row
(:func:`ensemble_summary`), and each run's own row in
``SweepResult.seed_rows`` (and DIR/sweep_seeds.csv).
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import itertools
import json
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Executor, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path

import numpy as np

from refdem.run.analysis import N_BLOCKS, SEED_SCATTER, window_rms
from refdem.run.checkpoint import simulator_code_hash
from refdem.run.resources import check_memory, sweep_memory
from refdem.run.files import (LOCK_NAME, DirectoryLock, atomic_write, atomic_write_text,
                              check_output_dir, check_output_file)
from refdem.run.backend import backend_code_hash, backend_label, resolve_backend
from refdem.model.params import DamperConfig
from refdem.model.errors import SimulationError
from refdem.run.simulate import SimulationResult, simulate_batch
from refdem.run.results import provenance
from refdem.model._validate import ParameterError, check_int, check_range
from refdem.model.scene import BATCH_FIELDS

log = logging.getLogger(__name__)

#: Short names accepted by sweep() for the fields most often swept.
SHORTCUTS = {
    "frequency": "excitation.frequency", "frequencies": "excitation.frequency",
    "amplitude": "excitation.amplitude", "phase": "excitation.phase",
    "radius": "cavities.radius", "height": "cavities.height",
    "n_cavities": "cavities.count", "cavities": "cavities.count",
    "mass_ratio": "filling.mass_ratio", "per_cavity": "filling.per_cavity",
    "seed": "numerics.seed", "model": "numerics.model", "duration": "numerics.duration",
}
#: Default largest number of systems integrated in one batch.
MAX_BATCH = 20
#: Batches per worker planned for a sweep whose points run until steady
#: (numerics.duration "auto"): their run times differ by up to the ratio of the longest
#: allowed duration to the shortest steady one (a resonance point runs 30-40 s, a point
#: off resonance 4-6 s), and a batch lasts as long as its slowest system, so one batch
#: per worker leaves a core idle once the fast batch ends (Fig. 12 re-run: 109 CPU-min
#: in 100 min wall on 2 cores). Smaller batches cost nothing in the results (a point's
#: result does not depend on its batch, bit for bit) and little in speed.
AUTO_BATCHES_PER_WORKER = 3


class CheckpointError(RuntimeError):
    """A checkpoint file or directory that cannot be trusted."""


class SweepFailed(SimulationError):
    """Points of a sweep stopped; every other point was computed (and saved, with out).

    ``failures``: [(point index, its changes dict, the exception that stopped it)], in
    the order of the points; ``saved``: how many points have a result. With seeds >= 2
    (:func:`sweep_points`) an entry per run that stopped: its point's index and the run's
    changes (with its numerics.seed); ``saved`` counts runs.
    """

    def __init__(self, message, failures, saved):
        super().__init__(message)
        self.failures = failures
        self.saved = saved


def _field_name(name: str) -> str:
    return SHORTCUTS.get(name, name)


def _as_list(value):
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        return [value]
    return list(value)


def expand(config: DamperConfig, frequencies=None, **overrides):
    """The sweep's points: a list of (changes dict, DamperConfig), cartesian product.

    The frequency varies fastest. Every configuration is validated here,
    before anything runs.
    """
    axes = [(_field_name(k), _as_list(v)) for k, v in overrides.items()]
    if frequencies is not None:
        axes.append(("excitation.frequency", [float(f) for f in _as_list(frequencies)]))
    names = [a[0] for a in axes]
    if len(set(names)) != len(names):
        raise ValueError(f"a field is swept twice: {names}")
    for name, values in axes:
        seen = []
        for v in values:
            if any(v == w and type(v) is type(w) for w in seen):
                raise ValueError(f"sweep {name}: the value {v!r} is given twice ({values!r}); "
                                 "give each value once (identical points would run twice)")
            seen.append(v)
    points = []
    for values in itertools.product(*(a[1] for a in axes)):
        changes = dict(zip(names, values))
        points.append((changes, config.replace(**changes) if changes else config))
    if not points:
        raise ValueError("the sweep has no point")
    return points


def scene_key(config: DamperConfig) -> str:
    """Points with equal keys can share one batch: the values of refdem.model.scene.BATCH_FIELDS
    (particle, contacts, model, gravity, time step, integrator, skin, record_every,
    duration), the same rule simulate_batch enforces."""
    def plain(v):
        return v.to_dict() if hasattr(v, "to_dict") else asdict(v) if is_dataclass(v) else v
    return json.dumps({name: plain(value(config)) for name, value in BATCH_FIELDS},
                      sort_keys=True, default=str)


def point_id(config: DamperConfig, backend=None) -> str:
    """Hash of the whole configuration and of the simulator's code: the name of the
    point's checkpoint file (a changed simulator never reuses old checkpoints)."""
    data = {"config": config.to_dict(), "code": simulator_code_hash()}
    if backend is not None:   # another backend's point is another file (the reference's ids unchanged)
        data.update(backend=backend_label(backend), backend_code=backend_code_hash(backend))
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


def plan_batches(configs, max_batch=MAX_BATCH, min_batches=1):
    """Group point indices by scene, then split into batches of at most max_batch.

    With ``min_batches`` > 1 (parallel workers), large groups are split
    further so that at least that many batches exist when possible.
    """
    groups: dict[str, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(scene_key(c), []).append(i)
    batches = []
    n_points = len(configs)
    target = max(1, min(max_batch, math.ceil(n_points / max(min_batches, 1))))
    for idx in groups.values():
        for k in range(0, len(idx), target):
            batches.append(idx[k:k + target])
    return batches


def plan_sweep_batches(configs, max_batch=MAX_BATCH, workers=0):
    """The batches a sweep runs: :func:`plan_batches` with at least one batch per worker,
    or AUTO_BATCHES_PER_WORKER per worker when a point runs until steady; workers 0: the
    sweep runs in this process (as few batches as max_batch allows)."""
    if workers <= 0:
        return plan_batches(configs, max_batch, 1)
    per_worker = AUTO_BATCHES_PER_WORKER if any(c.numerics.auto for c in configs) else 1
    return plan_batches(configs, max_batch, workers * per_worker)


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


#: Seconds between a worker's progress files, and between the sweep's progress lines.
PROGRESS_EVERY = 30.0


def _write_progress(path, partial_results):
    """Write {"t": simulated time reached, "duration": ...} for a running batch, atomically:
    the time of the systems still running (the latest of all: in a run-until-steady batch
    a system that left is stopped at its own end, earlier)."""
    try:
        t = max((float(r.t[-1]) for r in partial_results if len(r.t)), default=0.0)
        duration = max(r.config.numerics.max_time for r in partial_results)
        atomic_write_text(path, json.dumps({"t": t, "duration": duration}))
    except (OSError, IndexError, AttributeError, ValueError):
        pass  # progress is best effort: never stop a run for it


def _read_progress(path) -> float:
    """Fraction (0-1) of a running batch done, from its progress file; 0 if there is none yet."""
    try:
        data = json.loads(Path(path).read_text())
        return min(max(float(data["t"]) / float(data["duration"]), 0.0), 1.0)
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
        return 0.0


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

    def watch():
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
    # started with SIGTERM held, the watch thread never takes it (it inherits the mask): the
    # main thread alone does, so that _sigterm_held holds a stop sent to the process
    with _sigterm_held():
        threading.Thread(target=watch, name="refdem-watch-parent", daemon=True).start()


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


def _save_points(batch_results, point_files):
    """Write each finished point to its file in the store (best effort: a worker whose
    store is not reachable, e.g. a cluster node without the shared file system, leaves
    it to the sweep)."""
    for res, path in zip(batch_results, point_files or ()):
        path = Path(path)
        if path.parent.is_dir():
            with contextlib.suppress(OSError):
                res.save(path)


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
                  lambda partial: _write_progress(progress_file, partial))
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


def _batch_tag(batch_ids) -> str:
    """Name of a batch's files in the store: a hash of its point ids, in order."""
    return hashlib.sha256(" ".join(batch_ids).encode()).hexdigest()[:16]


def _lock_out(out_dir: Path):
    """The sweep's lock on its own directory: a refdem.run.files.DirectoryLock, or nothing
    when this process already holds it (refdem sweep locks DIR for the whole command)."""
    try:
        owner = json.loads((out_dir / LOCK_NAME).read_text())
    except (OSError, ValueError):
        owner = None
    if (isinstance(owner, dict) and owner.get("pid") == os.getpid()
            and owner.get("host") == socket.gethostname()):
        return contextlib.nullcontext()
    return DirectoryLock(out_dir, "refdem.run.sweep (" + " ".join(sys.argv) + ")")


def summarize(result: SimulationResult, n_blocks=N_BLOCKS) -> dict:
    """Steady-state numbers of one point, over the window the simulator chose
    (refdem.run.analysis.steady_state: the stationarity test's window, ``settled`` its
    verdict), with how long the point ran (``duration``, s) and why it stopped
    (``stop_reason``, ``steady_reason``). The result's own analysis; for
    ``n_blocks`` other than N_BLOCKS, the rms of that window again with block errors
    over those blocks (refdem.run.analysis.window_rms)."""
    rms = (window_rms(result.t, result.x, result.u, 1.0 / result.config.excitation.frequency,
                      result.steady_start, n_blocks)
           if n_blocks != N_BLOCKS and result.complete else result)
    return {
        "rms_x": rms.rms_x, "rms_x_stderr": rms.rms_x_stderr,
        "rms_relative": rms.rms_relative, "rms_relative_stderr": rms.rms_relative_stderr,
        "steady_start": result.steady_start, "settled": result.settled,
        "n_blocks": rms.n_blocks, "mean_power": result.mean_power,
        "energy_relative_residual": result.ledger.get("relative_residual", float("nan")),
        "duration": float(result.t[-1]) if len(result.t) else 0.0,
        "stop_reason": result.stop_reason, "steady_reason": result.steady_reason,
    }


#: The quantities whose seed ensemble :func:`ensemble_summary` reports with its error parts.
ENSEMBLE_QUANTITIES = ("rms_x", "rms_relative")


def check_seeds(seeds, name="sweep seeds") -> int:
    """``seeds`` (runs per point, each at its own packing seed) as an int >= 1; a
    ParameterError (ValueError) naming it, its value and the allowed range otherwise
    (a bool, a str or a fractional float is refused, not converted)."""
    allowed = "an integer >= 1"
    if isinstance(seeds, (bool, np.bool_)) or not isinstance(seeds, (int, np.integer)):
        raise ParameterError(f"{name} = {seeds!r} is not allowed: must be {allowed} "
                             f"(got {type(seeds).__name__})", field=name, value=seeds,
                             allowed=allowed)
    return check_int(name, seeds, 1)


def ensemble_summary(summaries) -> dict:
    """One point's row from the :func:`summarize` dicts of its runs, one per seed.

    With one run its numbers unchanged, plus ``n_seeds`` = 1,
    ``error_includes_seeds`` = False, and for each Q of
    :data:`ENSEMBLE_QUANTITIES`: ``Q_seed_sd`` = ``Q_seed_stderr`` = NaN,
    ``Q_run_stderr`` = the run's ``Q_stderr``, and the reported ``Q_stderr`` =
    hypot(run error, SEED_SCATTER Q): the between-seed scatter of one run, measured
    on long runs (refdem.run.analysis.SEED_SCATTER), which one run cannot show.
    With N >= 2 runs, for each Q (the rms of x, of x - u: m):
    ``Q`` the mean of the runs' Q; ``Q_seed_sd`` their sample standard deviation
    (ddof=1); ``Q_seed_stderr`` = Q_seed_sd / sqrt(N), the between-seed standard
    error of the mean, which already contains each run's own noise;
    ``Q_run_stderr`` = sqrt(mean(run Q_stderr^2)) / sqrt(N), the within-run part
    alone; and the reported ``Q_stderr`` = max(Q_seed_stderr, Q_run_stderr,
    SEED_SCATTER Q / sqrt(N)), never smaller than the within-run part nor than the
    pooled between-seed estimate (two or three seeds' sd is itself uncertain by
    50-70 %; a run without an error, NaN, does not
    hide the seed part; NaN when Q is NaN). The other columns: floats the mean over
    the seeds (NaN if any seed's is), ``settled`` (a bool) True only if every
    seed's is, ints (``n_blocks``) the smallest; ``n_seeds`` = N,
    ``error_includes_seeds`` = True.
    """
    summaries = list(summaries)
    n = len(summaries)
    if n == 0:
        raise ValueError("ensemble_summary needs at least one run's summary")
    if n == 1:
        row = dict(summaries[0])
    else:
        row = {}
        for name, first in summaries[0].items():
            values = [s[name] for s in summaries]
            if isinstance(first, str):
                row[name] = "/".join(dict.fromkeys(str(v) for v in values))
            elif first is None or isinstance(first, (bool, np.bool_)):
                row[name] = None if first is None else all(bool(v) for v in values)
            elif isinstance(first, (int, np.integer)):
                row[name] = min(int(v) for v in values)
            else:
                row[name] = float(np.mean(np.asarray(values, float)))
    row["n_seeds"] = n
    row["error_includes_seeds"] = n > 1
    for q in ENSEMBLE_QUANTITIES:
        if n == 1:
            seed_sd = seed_stderr = float("nan")
            run_stderr = summaries[0][q + "_stderr"]
            # the between-seed part this run cannot measure: the pooled estimate
            row[q + "_stderr"] = float(math.hypot(run_stderr, SEED_SCATTER * row[q]))
        else:
            values = np.array([s[q] for s in summaries], float)
            run_errors = np.array([s[q + "_stderr"] for s in summaries], float)
            seed_sd = float(np.std(values, ddof=1))
            seed_stderr = seed_sd / math.sqrt(n)
            run_stderr = float(np.sqrt(np.mean(run_errors ** 2)) / math.sqrt(n))
            floor = SEED_SCATTER * abs(row[q]) / math.sqrt(n)   # 2-3 seeds: a noisy sd
            row[q + "_stderr"] = (float("nan") if math.isnan(row[q])
                                  else float(np.fmax(np.fmax(seed_stderr, run_stderr), floor)))
        row[q + "_seed_sd"] = seed_sd
        row[q + "_seed_stderr"] = seed_stderr
        row[q + "_run_stderr"] = run_stderr
    return row


#: The unit of each column of a sweep's table (sweep.csv, sweep.npz): the numbers of
#: :func:`summarize` and :func:`ensemble_summary` ("1": a pure number).
SWEEP_UNITS = {
    "point": "1", "numerics_seed": "1", "rms_x": "m", "rms_x_stderr": "m",
    "rms_relative": "m", "rms_relative_stderr": "m", "steady_start": "s", "settled": "bool",
    "n_blocks": "1", "mean_power": "W", "energy_relative_residual": "1", "duration": "s",
    "stop_reason": "text", "steady_reason": "text", "n_seeds": "1",
    "error_includes_seeds": "bool",
    **{f"{q}_{part}": "m" for q in ENSEMBLE_QUANTITIES
       for part in ("seed_sd", "seed_stderr", "run_stderr")},
}
#: The units of the configuration fields a sweep most often varies (a column of the table
#: is the field's dotted name with "_" for "."); any other field's: "SI".
FIELD_UNITS = {
    "excitation.frequency": "Hz", "excitation.amplitude": "m", "excitation.phase": "text",
    "cavities.radius": "m", "cavities.height": "m", "cavities.count": "1",
    "filling.mass_ratio": "1", "filling.per_cavity": "1", "primary.mass": "kg",
    "primary.damping": "N s/m", "primary.stiffness": "N/m", "particle.diameter": "m",
    "particle.density": "kg/m^3", "numerics.dt": "s", "numerics.seed": "1",
    "numerics.duration": "s", "numerics.steps_per_contact": "1",
    "contacts.friction": "1", "contacts.restitution": "1",
}


def sweep_units(columns) -> dict:
    """{column: unit} for the columns of a sweep's table: SWEEP_UNITS, FIELD_UNITS for a
    configuration field's column, "SI" for another field's, "text" for a label."""
    fields = {name.replace(".", "_"): unit for name, unit in FIELD_UNITS.items()}
    out = {}
    for c in columns:
        out[c] = SWEEP_UNITS.get(c) or fields.get(c) or ("SI" if "_" in c else "text")
    return out


def write_table(path, rows, names=None) -> Path:
    """Write rows (dicts) as a CSV table, atomically; names: the columns (default: the
    first row's keys)."""
    path = Path(path)
    names = list(rows[0].keys()) if names is None else list(names)

    def write(fh):
        w = csv.DictWriter(fh, fieldnames=names, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)
    return atomic_write(path, write, mode="w")


@dataclass
class SweepResult:
    """The points of a sweep, their results and a table of steady-state numbers.

    ``changes``, ``configs``, ``rows``: one per point (a row: :func:`ensemble_summary`
    of the point's runs, with the point's changes as columns). ``results``: each
    point's run at its own numerics.seed (with ``seeds`` = 1 its only run).
    ``seeds``: runs per point; ``seed_results`` and ``seed_rows``: every run, point
    after point (run j is point j // seeds at numerics.seed = the point's seed +
    j % seeds), a seed row holding "point", "numerics_seed", the point's changes and
    the run's own :func:`summarize` numbers.
    """

    changes: list
    configs: list
    results: list
    rows: list = field(default_factory=list)
    seeds: int = 1
    seed_results: list = field(default_factory=list)
    seed_rows: list = field(default_factory=list)

    def column(self, name):
        """The column ``name`` of the table, one value per point: shape (points,)."""
        return np.array([row[name] for row in self.rows])

    def seed_column(self, name):
        """The column ``name`` of the runs' rows, shape (points, seeds): row k holds
        point k's runs, at numerics.seed = its seed + 0, 1, ..."""
        return np.array([row[name] for row in self.seed_rows]).reshape(-1, self.seeds)

    def write_csv(self, path) -> Path:
        return write_table(path, self.rows)

    def write_seeds_csv(self, path) -> Path:
        """Every run's row (``seed_rows``) as a CSV table."""
        return write_table(path, self.seed_rows)

    def save(self, path) -> Path:
        """The table as .npz, with the configurations as JSON metadata."""
        path = Path(path)
        meta = {"configs": [c.to_dict() for c in self.configs], "changes": self.changes,
                "format": "refdem-sweep-1", **provenance(),
                "units": sweep_units(self.rows[0])}
        if self.seeds > 1:
            meta["seeds"] = self.seeds
        arrays = {}
        for name in self.rows[0]:
            values = self.column(name)
            if values.dtype.kind in "fiub":
                arrays[name] = values
        text = np.array(json.dumps(meta, default=str))
        return atomic_write(path, lambda fh: np.savez(fh, meta=text, **arrays))


def _check_points(configs, changes, todo, force_dt=False, name_of=lambda i: i):
    """The checks simulate_batch makes before settling, for every point to run, so that a
    bad point is refused before any runs: a ValueError naming the point (``name_of(i)``)
    and its changes."""
    from refdem.run.analysis import check_window
    from refdem.run.packing import SETTLE_MAX_TIME
    for i in todo:
        cfg = configs[i]
        try:
            cfg.check_step_count(SETTLE_MAX_TIME)
            cfg.check_time_step(force=force_dt)
            check_window(cfg)
        except ValueError as exc:
            what = ", ".join(f"{k}={v}" for k, v in changes[i].items())
            raise type(exc)(f"sweep point {name_of(i)} ({what}): {exc}") from None


def _field_value(config: DamperConfig, name: str):
    """The value of a dotted configuration field (e.g. "excitation.frequency"), or NaN if
    name is not a field (a label such as a figure's "curve")."""
    value = config
    for part in name.split("."):
        if not hasattr(value, part):
            return float("nan")
        value = getattr(value, part)
    return value


def _load_point(path: Path, config: DamperConfig) -> SimulationResult:
    try:
        res = SimulationResult.load(path)
    except Exception as exc:  # any unreadable file is reported, never skipped
        raise CheckpointError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {exc}); "
                              "delete it to recompute that point") from exc
    if res.config != config or not res.complete:
        raise CheckpointError(f"checkpoint {path} holds a different or incomplete run than its "
                              "name says; delete it to recompute that point")
    return res


def sweep(config: DamperConfig, frequencies=None, *, out=None, executor: Executor | None = None,
          max_batch=MAX_BATCH, progress=True, n_blocks=5, progress_every=PROGRESS_EVERY,
          points_dir=None, backend=None, force_dt=False, seeds=1, **overrides) -> SweepResult:
    """Run a sweep (see the module docstring); returns a :class:`SweepResult`.

    The points are the cartesian product of ``frequencies`` and the
    ``overrides`` (:func:`expand`); :func:`sweep_points` runs any other list
    of points. out: directory for checkpoints, sweep.json, sweep.csv and
    sweep.npz (None: keep everything in memory). executor: run batches on it
    (None: in this process). max_batch: largest batch. progress: report on
    stderr (with an executor: every ``progress_every`` seconds, each running
    batch's progress, read from the files its worker writes in DIR).
    points_dir: where the point checkpoints are kept (default DIR/points);
    may be shared by several sweeps (requires out). backend: who integrates
    the points (refdem.run.backend.resolve_backend: None or "reference", "fast",
    "module:attribute"); a point's file name includes the backend, so points of
    different backends are never mixed. seeds: runs per point, at numerics.seed =
    the point's seed + 0, ..., seeds-1 (an int >= 1; refused with a swept
    numerics.seed): each row is then the seed ensemble's (:func:`ensemble_summary`;
    "Which error a number carries" in the module docstring).
    """
    seeds = check_seeds(seeds)
    points = expand(config, frequencies, **overrides)
    definition = {"base": config.to_dict(), "frequencies": None if frequencies is None else
                  [float(f) for f in _as_list(frequencies)],
                  "overrides": {k: _as_list(v) for k, v in overrides.items()}}
    return sweep_points(points, out=out, executor=executor, max_batch=max_batch,
                        progress=progress, n_blocks=n_blocks, progress_every=progress_every,
                        points_dir=points_dir, definition=definition, backend=backend,
                        force_dt=force_dt, seeds=seeds)


def sweep_points(points, *, out=None, executor: Executor | None = None, max_batch=MAX_BATCH,
                 progress=True, n_blocks=5, progress_every=PROGRESS_EVERY, points_dir=None,
                 definition=None, backend=None, force_dt=False, seeds=1) -> SweepResult:
    """Run a given list of points: ``[(changes, DamperConfig), ...]``.

    The points need not share a base configuration nor form a cartesian
    product (:func:`expand` builds those; refdem.figures.paper runs one round of
    a peak search over several curves this way, so that all its points are
    batched and spread over the workers together). ``changes`` (a dict) is
    what the table shows for the point (its columns: the union of the
    points' keys). Batching, checkpoints, resuming, executors and progress
    are those of :func:`sweep`, whose other arguments these are;
    ``definition`` (JSON-able) is recorded in DIR/sweep.json. Before any point runs,
    every point's time step (step count, stability limit unless ``force_dt``) and
    steady window are checked, and the memory of the whole sweep
    (refdem.run.resources.sweep_memory); a ValueError names the first bad point.

    seeds (int >= 1): each point runs at numerics.seed = its own seed + 0, ...,
    seeds-1 (:func:`seed_points`); the runs are ordinary points (batched together,
    each saved in the store under its own name, so that the run at offset 0 is the
    point's one-seed run and a later sweep with more seeds loads the runs it has);
    the table keeps one row per point (:func:`ensemble_summary`) and
    ``SweepResult.seed_rows`` one per run, written to DIR/sweep_seeds.csv too when
    seeds >= 2. seeds >= 2 is refused when some points differ in nothing but
    numerics.seed (the seed itself swept: their runs would overlap).
    """
    seeds = check_seeds(seeds)
    check_int("sweep max_batch", max_batch, 1)
    check_int("sweep n_blocks", n_blocks, 2)
    check_range("sweep progress_every", progress_every, 0.0, lo_open=True, unit="s")
    points = list(points)
    if not points:
        raise ValueError("the sweep has no point")
    for k, point in enumerate(points):
        if (not isinstance(point, tuple) or len(point) != 2 or not isinstance(point[0], dict)
                or not isinstance(point[1], DamperConfig)):
            raise ValueError(f"sweep point {k} = {point!r:.80} is not allowed: must be a "
                             "(changes dict, DamperConfig) pair")
    if seeds > 1:
        swept = _swept_seeds(points)
        if swept:
            raise ParameterError(
                f"sweep seeds = {seeds} is not allowed with numerics.seed swept (points that "
                f"differ only in numerics.seed = {swept}): must be 1, or sweep one seed per "
                "point (each point then runs at its seed + 0, ..., seeds-1)",
                field="sweep seeds", value=seeds, allowed="1 when numerics.seed is swept")
        definition = {**(definition if definition is not None
                         else {"changes": [p[0] for p in points]}), "seeds": seeds}
    runs, point_of = seed_points(points, seeds)
    out_dir = Path(out) if out is not None else None
    if points_dir is not None and out_dir is None:
        raise ValueError(f"sweep points_dir = {str(points_dir)!r} needs out (the sweep's directory); "
                         "got out = None")
    backend_obj = resolve_backend(backend)      # fails early (unknown name, Numba missing)
    with contextlib.ExitStack() as stack:
        store_dir = None
        if out_dir is not None:
            store_dir = Path(points_dir) if points_dir is not None else out_dir / "points"
            check_output_dir(out_dir, "sweep out")
            check_output_dir(store_dir, "sweep points_dir")
            for name in ("sweep.json", "sweep.csv", "sweep.npz", "sweep_seeds.csv"):
                check_output_file(out_dir / name, "sweep out")
            lock = stack.enter_context(_lock_out(out_dir))
            if getattr(lock, "stale", None) and progress:
                log.info(f"sweep: note: took over the stale lock of {out_dir} (pid "
                         f"{lock.stale.get('pid')}, {lock.stale.get('command')}: gone)")
        results = _run_points(runs, out_dir, store_dir, executor, max_batch, progress,
                              progress_every, definition, backend, backend_obj, force_dt,
                              point_of if seeds > 1 else None)
        out_result = _tabulate(points, runs, results, seeds, n_blocks)
        if out_dir is not None:
            out_result.write_csv(out_dir / "sweep.csv")
            out_result.save(out_dir / "sweep.npz")
            if seeds > 1:
                out_result.write_seeds_csv(out_dir / "sweep_seeds.csv")
        return out_result


def seed_points(points, seeds):
    """The runs of ``points`` [(changes, DamperConfig)] with ``seeds`` seeds each: (runs,
    point_of). Point after point, run j is point point_of[j] at numerics.seed = its seed
    + j % seeds, with "numerics.seed" in its changes; with seeds = 1 the points
    themselves (their changes untouched)."""
    if seeds == 1:
        return list(points), list(range(len(points)))
    runs, point_of = [], []
    for k, (changes, config) in enumerate(points):
        for offset in range(seeds):
            seed = config.numerics.seed + offset
            runs.append(({**changes, "numerics.seed": seed},
                         config.replace(**{"numerics.seed": seed})))
            point_of.append(k)
    return runs, point_of


def _swept_seeds(points):
    """The numerics.seed values of the first group of points that differ in nothing else
    (sorted), or None when no two points do."""
    groups: dict[str, set] = {}
    for _, config in points:
        rest = json.dumps(config.replace(**{"numerics.seed": 0}).to_dict(), sort_keys=True,
                          default=str)
        groups.setdefault(rest, set()).add(config.numerics.seed)
    for values in groups.values():
        if len(values) > 1:
            return sorted(values)
    return None


def _tabulate(points, runs, results, seeds, n_blocks) -> SweepResult:
    """The :class:`SweepResult` of finished runs: a row per run (point, numerics_seed, the
    point's changes, :func:`summarize`) and a row per point (its changes,
    :func:`ensemble_summary` of its runs)."""
    changes = [p[0] for p in points]
    configs = [p[1] for p in points]
    columns = list(dict.fromkeys(name for ch in changes for name in ch))   # union, in order

    def labels(k, config):
        # a column a point's changes lack: the point's own value of that field, else NaN
        row = {name.replace(".", "_"): changes[k][name] if name in changes[k]
               else _field_value(config, name) for name in columns}
        row.setdefault("excitation_frequency", config.excitation.frequency)
        return row

    summaries = [summarize(res, n_blocks=n_blocks) for res in results]
    seed_rows = []
    for j, (_, run_config) in enumerate(runs):
        row = {"point": j // seeds, "numerics_seed": None, **labels(j // seeds, run_config)}
        row["numerics_seed"] = run_config.numerics.seed    # the run's, not the point's
        seed_rows.append({**row, **summaries[j]})
    rows = [{"point": k, **labels(k, cfg),
             **ensemble_summary(summaries[k * seeds:(k + 1) * seeds])}
            for k, cfg in enumerate(configs)]
    return SweepResult(changes=changes, configs=configs, results=results[::seeds], rows=rows,
                       seeds=seeds, seed_results=results, seed_rows=seed_rows)


#: The fraction of a sweep's work done, after the first progress it saw, before its
#: progress line estimates the time left from the rate.
ETA_FROM = 0.02


def time_left(seconds: float) -> str:
    """A progress line's estimate of the time left: "N s" below 100 s, "N min" below 100
    min, else "N.N h" (rounded first, so 99.7 s is "2 min", not "100 s")."""
    if round(seconds) < 100:
        return f"{round(seconds)} s"
    if round(seconds / 60) < 100:
        return f"{round(seconds / 60)} min"
    return f"{seconds / 3600:.1f} h"


class TimeLeft:
    """The time left of a sweep's ``work`` points, for its progress lines.

    Called with (elapsed s, points' worth done so far, points' worth left), each a report.
    The rate is measured from the first report that saw progress: a batch settles its
    grains before its first percent of shaking, and a rate from the start would count that
    settling against each percent (a settling batch at 0 % gave "left ~24699669 s"; at 2 %
    the default bed's 28 s of settling made 550 s look like 1900 s). Before ETA_FROM of the
    work has been done since then the estimate is "unknown", unless whole points are done:
    then their whole cost, settling included, per point."""

    def __init__(self, work: int):
        self.work = max(int(work), 1)
        self.start = None   # (elapsed, done) of the first report with progress

    def __call__(self, elapsed: float, done: float, remaining: float) -> str:
        if self.start is None and done > 0:
            self.start = (elapsed, done)
        if self.start is not None:
            e0, d0 = self.start
            if done - d0 >= ETA_FROM * self.work and elapsed > e0:
                return time_left((elapsed - e0) / (done - d0) * remaining)
        return time_left(elapsed / done * remaining) if done >= 1 else "unknown"


def _run_points(points, out_dir, store_dir, executor, max_batch, progress, progress_every,
                definition, backend, backend_obj, force_dt=False, point_of=None) -> list:
    """:func:`sweep_points` once its arguments are checked and its directory locked: the
    result of every point (here: a run of :func:`seed_points`), in order. ``point_of``:
    the index of the sweep's point each run belongs to, named in the messages (None: the
    runs are the points)."""
    name_of = (lambda i: i) if point_of is None else point_of.__getitem__
    changes = [p[0] for p in points]
    configs = [p[1] for p in points]
    ids = [point_id(c, backend_obj) for c in configs]
    results: list = [None] * len(configs)
    if out_dir is not None:
        manifest = {**(definition if definition is not None else {"changes": changes}),
                    "backend": backend_label(backend_obj), "points": ids, **provenance(),
                    "units": {**sweep_units({name.replace(".", "_") for ch in changes
                                             for name in ch}), **SWEEP_UNITS}}
        mpath = out_dir / "sweep.json"
        if mpath.exists():
            try:
                old = json.loads(mpath.read_text())
            except ValueError as exc:
                raise CheckpointError(f"{mpath} is not valid JSON ({exc})") from exc
            if not isinstance(old, dict) or old.get("points") != ids:
                raise CheckpointError(f"{out_dir} holds a different sweep (its sweep.json lists other "
                                      "points: other values, or results of another version of the "
                                      "simulator); use another output directory")
        else:
            atomic_write_text(mpath, json.dumps(manifest, indent=1, default=str))
        for i, (pid, cfg) in enumerate(zip(ids, configs)):
            path = store_dir / f"{pid}.npz"
            if path.exists():
                results[i] = _load_point(path, cfg)
    todo = [i for i, r in enumerate(results) if r is None]
    workers = executor_workers(executor) if executor is not None else 1
    resumed = _partial_batches(store_dir, ids, todo, max_batch) if store_dir is not None else []
    rest = sorted(set(todo) - {i for b in resumed for i in b})
    batches = resumed + [[rest[k] for k in b] for b in
                         plan_sweep_batches([configs[i] for i in rest], max_batch,
                                            workers if executor else 0)]
    _check_points(configs, changes, todo, force_dt, name_of)
    local = executor is None or getattr(executor, "_max_workers", None) is not None
    check_memory(sweep_memory([[configs[i] for i in b] for b in batches],
                              concurrent=workers if local else 1),
                 f"the sweep's {len(todo)} points")
    t_start = time.perf_counter()
    done_points = len(configs) - len(todo)
    failed: dict[int, BaseException] = {}   # point -> why it stopped (alone, or named by .systems)

    estimate = TimeLeft(len(todo))

    def report(running=()):
        """running: (points in the batch, fraction done) of each batch still running."""
        if not progress:
            return
        elapsed = time.perf_counter() - t_start
        new = done_points - (len(configs) - len(todo)) + sum(n * f for n, f in running)
        remaining = len(configs) - done_points - len(failed) - sum(n * f for n, f in running)
        left = estimate(elapsed, new, remaining)
        now = (", running: " + ", ".join(f"{n} point{'s' if n != 1 else ''} at {100 * f:.0f} %"
                                         for n, f in running) if running else "")
        log.info(f"sweep: {done_points}/{len(configs)} points done{now}, elapsed {elapsed:.0f} s, "
                 f"left ~{left}")

    def state_file(batch):
        """The batch's whole-state checkpoint in the store (and its list of point ids)."""
        if store_dir is None or not _state_kw(store_dir):   # (a simulate_batch without state_file)
            return None
        path = store_dir / f"batch-{_batch_tag([ids[i] for i in batch])}.partial.npz"
        sidecar = path.with_suffix(".json")
        if not sidecar.exists():
            with contextlib.suppress(OSError):
                atomic_write_text(sidecar, json.dumps({"points": [ids[i] for i in batch]}))
        return path

    def drop_state(batch):
        path = state_file(batch)
        if path is not None:
            for f in (path, path.with_suffix(".json")):
                with contextlib.suppress(OSError):
                    f.unlink()

    def store(batch, batch_results, running=()):
        """Keep a finished batch's results; ``running``: the batches still running, for the
        progress line (without them a sweep's last point, at 98 %, counted as not begun)."""
        nonlocal done_points
        for i, res in zip(batch, batch_results):
            results[i] = res
            if out_dir is not None:
                path = store_dir / f"{ids[i]}.npz"
                if not path.exists():        # a pool worker saves its points itself
                    res.save(path)
            done_points += 1
        drop_state(batch)
        report(running)

    def retry(batch, exc):
        """The batches to run again after ``batch`` stopped with ``exc`` (a failing point
        alone is recorded in ``failed``)."""
        drop_state(batch)
        if len(batch) == 1:
            failed[batch[0]] = exc
            if progress:
                log.warning(f"sweep: point {name_of(batch[0])} stopped: {exc}")
            return []
        systems = getattr(exc, "systems", None)
        culprits = None
        if systems is not None:
            try:
                culprits = sorted({int(s) for s in systems if 0 <= int(s) < len(batch)})
            except (TypeError, ValueError):
                culprits = None
        if culprits:
            bad = [batch[s] for s in culprits]
            for i in bad:
                failed[i] = exc
            again = [[i for i in batch if i not in bad]]
            what = (f"point(s) {[name_of(i) for i in bad]} stopped their batch of "
                    f"{len(batch)}: {exc}"
                    + (f"; running the other {len(again[0])} again" if again[0] else ""))
        else:
            h = len(batch) // 2
            again = [batch[:h], batch[h:]]
            what = (f"a batch of {len(batch)} points stopped ({type(exc).__name__}: "
                    f"{str(exc):.120}); running its halves ({h} and {len(batch) - h} points) "
                    "to find the failing point(s)")
        if progress:
            log.warning(f"sweep: {what}")
        return [b for b in again if b]

    if progress:
        log.info(f"sweep: {len(configs)} points, {len(configs) - len(todo)} already done, "
                 f"{len(batches)} batches to run"
                 + (f" ({len(resumed)} continued from their saved state)" if resumed else ""))
    if executor is None:
        queue = deque(batches)
        while queue:
            batch = queue.popleft()
            try:
                batch_results = simulate_batch([configs[i] for i in batch], progress=progress,
                                               label=f"batch of {len(batch)}: ",
                                               backend=backend_obj, force_dt=force_dt,
                                               **_state_kw(state_file(batch)))
            except (SimulationError, ValueError) as exc:
                queue.extendleft(reversed(retry(batch, exc)))
                continue
            store(batch, batch_results)
    else:
        futures = {}          # future -> (batch, its progress file)
        counter = itertools.count()
        backend_arg = backend if backend is None or isinstance(backend, str) else backend_obj

        def submit(batch):
            pfile = (out_dir / f".running-{next(counter)}.json") if out_dir is not None else None
            files = [store_dir / f"{ids[i]}.npz" for i in batch] if store_dir is not None else None
            fut = executor.submit(_run_batch, [configs[i] for i in batch], pfile, progress_every,
                                  backend_arg, state_file=state_file(batch), point_files=files,
                                  force_dt=force_dt)
            futures[fut] = (batch, pfile)
            return fut

        def running_batches(pending):
            """(points, fraction done) of each pending batch that has begun shaking."""
            if out_dir is None:
                return []
            return [(len(futures[f][0]), _read_progress(futures[f][1])) for f in pending
                    if futures[f][1].exists()]

        pending = {submit(b) for b in batches}
        try:
            while pending:
                done, pending = wait(pending, timeout=progress_every, return_when=FIRST_COMPLETED)
                for fut in done:
                    batch, pfile = futures.pop(fut)
                    if pfile is not None:
                        pfile.unlink(missing_ok=True)
                    try:
                        batch_results = fut.result()
                    except (SimulationError, ValueError) as exc:
                        # e.g. a bed that does not fit under the lid, found while settling, or a
                        # guard: the batch runs again without its failing points
                        pending |= {submit(b) for b in retry(batch, exc)}
                        continue
                    store(batch, batch_results, running_batches(pending))
                if not done and out_dir is not None:   # a batch counts as running once it shakes
                    report(running_batches(pending))
        except BaseException:
            # interrupted (or the pool broke): stop the workers (each running one saves its
            # batch's state), keep what finished meanwhile, and let the interrupt go on
            stop_executor(executor)
            for fut, (batch, pfile) in list(futures.items()):
                with contextlib.suppress(BaseException):
                    if pfile is not None:
                        pfile.unlink(missing_ok=True)
                    if fut.done() and not fut.cancelled() and fut.exception() is None:
                        store(batch, fut.result())
            raise
    if failed:
        order = sorted(failed)
        names = "; ".join(f"point {name_of(i)} ({_describe(changes[i])}): {failed[i]}"
                          for i in order)
        where = (f"saved in {store_dir}" if store_dir is not None else "computed (not saved: no out)")
        runs = "" if point_of is None else f" (runs of {len(set(point_of))} points, one per seed)"
        raise SweepFailed(f"{len(order)} of {len(configs)} points{runs} stopped; the other "
                          f"{done_points} points are {where}: {names}",
                          [(name_of(i), changes[i], failed[i]) for i in order], done_points)
    return results


def _describe(changes: dict) -> str:
    """A point's changes as ``name=value, ...`` (or "the base configuration")."""
    return ", ".join(f"{k}={v}" for k, v in changes.items()) or "the base configuration"


def _partial_batches(store_dir: Path, ids, todo, max_batch) -> list:
    """Batches of ``todo`` (point indices) whose saved state is in the store (a sweep
    interrupted before), to be run again as they were so that they continue from it;
    the saved state of a batch whose points are all done is removed, and so is the list
    of points of a batch that saved no state."""
    free: dict[str, list[int]] = {}
    for i in todo:
        free.setdefault(ids[i], []).append(i)
    done_ids = set(ids) - set(free)
    batches = []
    for sidecar in sorted(store_dir.glob("batch-*.partial.json")):
        try:
            batch_ids = json.loads(sidecar.read_text())["points"]
            if not isinstance(batch_ids, list) or not all(isinstance(x, str) for x in batch_ids):
                continue
        except (OSError, ValueError, KeyError, TypeError):
            continue
        state = sidecar.with_suffix(".npz")
        if sidecar.name != f"batch-{_batch_tag(batch_ids)}.partial.json":
            continue
        if not state.exists() or all(pid in done_ids or (store_dir / f"{pid}.npz").exists()
                                     for pid in batch_ids):
            for f in (state, sidecar):   # stale: no state was saved, or every point is done
                with contextlib.suppress(OSError):
                    f.unlink()
            continue
        if (len(batch_ids) <= max_batch
                and all(len(free.get(pid, ())) >= batch_ids.count(pid) for pid in batch_ids)):
            batches.append([free[pid].pop(0) for pid in batch_ids])
    return batches
