"""Frequency and parameter sweeps: batching, checkpoints, executors.

This module is the sweep itself: :func:`sweep`, :func:`sweep_points` and the runner of
their points (:func:`_run_points`: store, plan, execute, summarise). Its parts, one
job a module: refdem.run.sweep_plan (the points, their ids, batches and seeds),
refdem.run.sweep_pool (executors, process pools and their signals),
refdem.run.sweep_store (the store of points, batch states, progress files, the
manifest), refdem.run.sweep_ensemble (a point's numbers and the errors of a seed
ensemble) and refdem.run.sweep_table (the table, its units, CSV and .npz); their
public names are importable from here too.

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
import itertools
import logging
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Executor, wait
from pathlib import Path

from refdem.model._validate import ParameterError, check_int, check_range
from refdem.model.errors import SimulationError
from refdem.model.params import DamperConfig
from refdem.run.backend import resolve_backend
from refdem.run.files import check_output_dir, check_output_file
from refdem.run.resources import check_memory, sweep_memory
from refdem.run.simulate import simulate_batch
from refdem.run.sweep_ensemble import (ENSEMBLE_QUANTITIES, check_seeds, ensemble_summary,
                                       summarize)
from refdem.run.sweep_plan import (AUTO_BATCHES_PER_WORKER, MAX_BATCH, SHORTCUTS, _as_list,
                                   _check_points, _describe, _swept_seeds, expand,
                                   plan_batches, plan_sweep_batches, point_id, scene_key,
                                   seed_points)
from refdem.run.sweep_pool import (PARENT_WATCH_EVERY, STOP_TIMEOUT, _run_batch, _state_kw,
                                   available_cores, executor_workers, process_pool,
                                   stop_executor, worker_init)
from refdem.run.sweep_store import (PROGRESS_EVERY, CheckpointError, _lock_out,
                                    _partial_batches, _read_progress, batch_state_file,
                                    batch_state_path, check_manifest, drop_batch_state,
                                    load_points, point_file, sweep_manifest)
from refdem.run.sweep_table import (FIELD_UNITS, SWEEP_UNITS, SweepResult, _tabulate,
                                    sweep_units, write_table)

__all__ = ["sweep", "sweep_points", "SweepFailed", "SweepResult", "CheckpointError",
           "TimeLeft", "time_left", "ETA_FROM",
           # refdem.run.sweep_plan
           "SHORTCUTS", "MAX_BATCH", "AUTO_BATCHES_PER_WORKER", "expand", "scene_key",
           "point_id", "plan_batches", "plan_sweep_batches", "seed_points",
           # refdem.run.sweep_pool
           "available_cores", "executor_workers", "process_pool", "stop_executor",
           "worker_init", "PARENT_WATCH_EVERY", "STOP_TIMEOUT",
           # refdem.run.sweep_store
           "PROGRESS_EVERY",
           # refdem.run.sweep_ensemble
           "summarize", "ENSEMBLE_QUANTITIES", "check_seeds", "ensemble_summary",
           # refdem.run.sweep_table
           "SWEEP_UNITS", "FIELD_UNITS", "sweep_units", "write_table"]

log = logging.getLogger(__name__)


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
    runs are the points).

    The steps (:class:`_PointRunner`): store (the manifest, and the points the store
    holds already), plan (the batches of the others, continued ones first, checked),
    execute (here or on ``executor``, each finished batch stored at once and a failing
    one run again without its failing points), summarise (a :class:`SweepFailed` naming
    every point that stopped)."""
    runner = _PointRunner(points, out_dir, store_dir, progress, backend_obj, force_dt, point_of)
    runner.load_stored(definition)
    batches = runner.plan(executor, max_batch)
    if executor is None:
        runner.run_here(batches)
    else:
        backend_arg = backend if backend is None or isinstance(backend, str) else backend_obj
        runner.run_on(executor, batches, backend_arg, progress_every)
    runner.raise_failures()
    return runner.results


class _PointRunner:
    """The points of one :func:`_run_points` call as they run.

    ``changes``, ``configs``, ``ids`` (refdem.run.sweep_plan.point_id): one per point;
    ``results``: each point's result (None until it has one); ``done_points``: how many
    have one; ``failed``: {point: the exception that stopped it} (alone in its batch, or
    named by the batch's ``exc.systems``). With a directory (``out_dir``) every finished
    point is kept in the store (``store_dir``), and each running batch has its state file
    there (refdem.run.sweep_store)."""

    def __init__(self, points, out_dir, store_dir, progress, backend_obj, force_dt, point_of):
        self.changes = [p[0] for p in points]
        self.configs = [p[1] for p in points]
        self.ids = [point_id(c, backend_obj) for c in self.configs]
        self.results: list = [None] * len(self.configs)
        self.out_dir, self.store_dir, self.progress = out_dir, store_dir, progress
        self.backend_obj, self.force_dt, self.point_of = backend_obj, force_dt, point_of
        self.failed: dict[int, BaseException] = {}

    def name_of(self, i):
        """The sweep's point that run ``i`` belongs to, as the messages name it."""
        return i if self.point_of is None else self.point_of[i]

    # --- store ------------------------------------------------------------------------------

    def load_stored(self, definition):
        """With a directory: write its manifest, or check the one there (a CheckpointError
        when DIR holds another sweep), and load the points the store holds."""
        if self.out_dir is None:
            return
        check_manifest(self.out_dir, sweep_manifest(definition, self.changes, self.ids,
                                                    self.backend_obj))
        self.results = load_points(self.store_dir, self.ids, self.configs)

    def state_file(self, batch):
        """The batch's whole-state checkpoint in the store (with its list of point ids
        beside it), None without a store."""
        if self.store_dir is None:
            return None
        return batch_state_file(self.store_dir, [self.ids[i] for i in batch])

    def drop_state(self, batch):
        """Remove the batch's state file (it finished, or runs again as other batches)."""
        if self.store_dir is not None:
            drop_batch_state(batch_state_path(self.store_dir, [self.ids[i] for i in batch]))

    def store(self, batch, batch_results, running=()):
        """Keep a finished batch's results; ``running``: the batches still running, for the
        progress line (without them a sweep's last point, at 98 %, counted as not begun)."""
        for i, res in zip(batch, batch_results):
            self.results[i] = res
            if self.out_dir is not None:
                path = point_file(self.store_dir, self.ids[i])
                if not path.exists():        # a pool worker saves its points itself
                    res.save(path)
            self.done_points += 1
        self.drop_state(batch)
        self.report(running)

    # --- plan -------------------------------------------------------------------------------

    def plan(self, executor, max_batch) -> list:
        """The batches (lists of point indices) of the points without a result: those a
        sweep interrupted before left with a saved state first, as they were
        (refdem.run.sweep_store._partial_batches), then the others
        (refdem.run.sweep_plan.plan_sweep_batches). Every point to run and the memory of the
        whole sweep are checked here, before anything runs; the clock of the progress lines
        starts."""
        configs = self.configs
        self.todo = todo = [i for i, r in enumerate(self.results) if r is None]
        workers = executor_workers(executor) if executor is not None else 1
        resumed = (_partial_batches(self.store_dir, self.ids, todo, max_batch)
                   if self.store_dir is not None else [])
        rest = sorted(set(todo) - {i for b in resumed for i in b})
        batches = resumed + [[rest[k] for k in b] for b in
                             plan_sweep_batches([configs[i] for i in rest], max_batch,
                                                workers if executor else 0)]
        _check_points(configs, self.changes, todo, self.force_dt, self.name_of)
        local = executor is None or getattr(executor, "_max_workers", None) is not None
        check_memory(sweep_memory([[configs[i] for i in b] for b in batches],
                                  concurrent=workers if local else 1),
                     f"the sweep's {len(todo)} points")
        self.t_start = time.perf_counter()
        self.done_points = len(configs) - len(todo)
        self.estimate = TimeLeft(len(todo))
        if self.progress:
            log.info(f"sweep: {len(configs)} points, {len(configs) - len(todo)} already done, "
                     f"{len(batches)} batches to run"
                     + (f" ({len(resumed)} continued from their saved state)" if resumed else ""))
        return batches

    def retry(self, batch, exc):
        """The batches to run again after ``batch`` stopped with ``exc`` (a failing point
        alone is recorded in ``failed``): the batch without the points ``exc.systems``
        names, or, when it names none, its halves."""
        self.drop_state(batch)
        if len(batch) == 1:
            self.failed[batch[0]] = exc
            if self.progress:
                log.warning(f"sweep: point {self.name_of(batch[0])} stopped: {exc}")
            return []
        culprits = _culprits(exc, len(batch))
        if culprits:
            bad = [batch[s] for s in culprits]
            for i in bad:
                self.failed[i] = exc
            again = [[i for i in batch if i not in bad]]
            what = (f"point(s) {[self.name_of(i) for i in bad]} stopped their batch of "
                    f"{len(batch)}: {exc}"
                    + (f"; running the other {len(again[0])} again" if again[0] else ""))
        else:
            h = len(batch) // 2
            again = [batch[:h], batch[h:]]
            what = (f"a batch of {len(batch)} points stopped ({type(exc).__name__}: "
                    f"{str(exc):.120}); running its halves ({h} and {len(batch) - h} points) "
                    "to find the failing point(s)")
        if self.progress:
            log.warning(f"sweep: {what}")
        return [b for b in again if b]

    # --- execute ----------------------------------------------------------------------------

    def run_here(self, batches):
        """Run the batches one after the other in this process (simulate_batch), a batch
        that stops run again as :meth:`retry` says, before the others."""
        queue = deque(batches)
        while queue:
            batch = queue.popleft()
            try:
                batch_results = simulate_batch([self.configs[i] for i in batch],
                                               progress=self.progress,
                                               label=f"batch of {len(batch)}: ",
                                               backend=self.backend_obj, force_dt=self.force_dt,
                                               **_state_kw(self.state_file(batch)))
            except (SimulationError, ValueError) as exc:
                queue.extendleft(reversed(self.retry(batch, exc)))
                continue
            self.store(batch, batch_results)

    def run_on(self, executor, batches, backend_arg, progress_every):
        """Run the batches on ``executor`` (refdem.run.sweep_pool._run_batch in its workers;
        ``backend_arg`` the backend as they get it), storing each as it completes, with a
        progress line every ``progress_every`` s. Interrupted (or the pool broken): stop
        the workers (each running one saves its batch's state), keep what finished
        meanwhile, and let the interrupt go on."""
        self.executor, self.backend_arg, self.progress_every = executor, backend_arg, progress_every
        self.futures = {}          # future -> (batch, its progress file)
        self.counter = itertools.count()
        pending = {self.submit(b) for b in batches}
        try:
            while pending:
                done, pending = wait(pending, timeout=progress_every, return_when=FIRST_COMPLETED)
                for fut in done:
                    self.collect(fut, pending)
                if not done and self.out_dir is not None:   # a batch counts as running once it shakes
                    self.report(self.running_batches(pending))
        except BaseException:
            stop_executor(executor)
            self.keep_finished()
            raise

    def submit(self, batch):
        """Submit a batch to the executor, with its progress file (in DIR), its points' files
        and its state file (in the store)."""
        out_dir, store_dir = self.out_dir, self.store_dir
        pfile = (out_dir / f".running-{next(self.counter)}.json") if out_dir is not None else None
        files = ([point_file(store_dir, self.ids[i]) for i in batch]
                 if store_dir is not None else None)
        fut = self.executor.submit(_run_batch, [self.configs[i] for i in batch], pfile,
                                   self.progress_every, self.backend_arg,
                                   state_file=self.state_file(batch), point_files=files,
                                   force_dt=self.force_dt)
        self.futures[fut] = (batch, pfile)
        return fut

    def collect(self, fut, pending):
        """A completed future: its batch stored, or, stopped (e.g. a bed that does not fit
        under the lid, found while settling, or a guard), run again without its failing
        points (their batches added to ``pending``)."""
        batch, pfile = self.futures.pop(fut)
        if pfile is not None:
            pfile.unlink(missing_ok=True)
        try:
            batch_results = fut.result()
        except (SimulationError, ValueError) as exc:
            pending |= {self.submit(b) for b in self.retry(batch, exc)}
            return
        self.store(batch, batch_results, self.running_batches(pending))

    def running_batches(self, pending):
        """(points, fraction done) of each pending batch that has begun shaking."""
        if self.out_dir is None:
            return []
        return [(len(self.futures[f][0]), _read_progress(self.futures[f][1])) for f in pending
                if self.futures[f][1].exists()]

    def keep_finished(self):
        """After an interrupt: remove the progress files and store the batches that
        finished meanwhile."""
        for fut, (batch, pfile) in list(self.futures.items()):
            with contextlib.suppress(BaseException):
                if pfile is not None:
                    pfile.unlink(missing_ok=True)
                if fut.done() and not fut.cancelled() and fut.exception() is None:
                    self.store(batch, fut.result())

    # --- summarise --------------------------------------------------------------------------

    def report(self, running=()):
        """The progress line; running: (points in the batch, fraction done) of each batch
        still running."""
        if not self.progress:
            return
        n_points, before = len(self.configs), len(self.configs) - len(self.todo)
        elapsed = time.perf_counter() - self.t_start
        new = self.done_points - before + sum(n * f for n, f in running)
        remaining = n_points - self.done_points - len(self.failed) - sum(n * f for n, f in running)
        left = self.estimate(elapsed, new, remaining)
        now = (", running: " + ", ".join(f"{n} point{'s' if n != 1 else ''} at {100 * f:.0f} %"
                                         for n, f in running) if running else "")
        log.info(f"sweep: {self.done_points}/{n_points} points done{now}, elapsed {elapsed:.0f} s, "
                 f"left ~{left}")

    def raise_failures(self):
        """A :class:`SweepFailed` naming every point that stopped, if one did."""
        if not self.failed:
            return
        failed, changes = self.failed, self.changes
        order = sorted(failed)
        names = "; ".join(f"point {self.name_of(i)} ({_describe(changes[i])}): {failed[i]}"
                          for i in order)
        where = (f"saved in {self.store_dir}" if self.store_dir is not None
                 else "computed (not saved: no out)")
        runs = ("" if self.point_of is None
                else f" (runs of {len(set(self.point_of))} points, one per seed)")
        raise SweepFailed(f"{len(order)} of {len(self.configs)} points{runs} stopped; the other "
                          f"{self.done_points} points are {where}: {names}",
                          [(self.name_of(i), changes[i], failed[i]) for i in order],
                          self.done_points)


def _culprits(exc, size):
    """The systems (indices in a batch of ``size``) that ``exc.systems`` names, sorted; None
    when it names none or cannot be read."""
    systems = getattr(exc, "systems", None)
    if systems is None:
        return None
    try:
        return sorted({int(s) for s in systems if 0 <= int(s) < size})
    except (TypeError, ValueError):
        return None
