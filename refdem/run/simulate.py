"""Running the damper: :func:`simulate` and :func:`simulate_batch`.

:func:`simulate` runs one :class:`refdem.model.params.DamperConfig`;
:func:`simulate_batch` runs several configurations that share a scene
(particle, contacts, model, gravity, time step) in one set of arrays and
returns one result per configuration, equal to what each gives alone (the
contact order, and so every floating-point sum, is independent of the
batch; tests/test_simulate.py checks it).

A run is: the configurations become numbers once (the Scene of
refdem.model.scene.scene_from_configs), the grains are settled in that
scene (refdem.run.packing), and the one step loop
(refdem.run.chunked.advance: the model's, or a compiled backend's chunks) runs with the observers of
refdem.run.observers (ledger and overlap guard, recorder, snapshots,
guards with progress and checkpoints). The finished records are analysed
once (refdem.run.analysis.steady_state) into one :class:`SimulationResult` per system.

Guards stop a run with a :class:`SimulationError` that says what happened,
when, and which time step would fix it: an overlap above MAX_OVERLAP (5 %)
of the particle radius; a NaN or infinity in the state; a particle centre
outside its cavity; an energy-ledger residual above MAX_ENERGY_RESIDUAL
(5 %) of the energy exchanged.
"""

from __future__ import annotations

import logging
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from refdem.model._validate import check_range
from refdem.model.errors import BedNotPrepared, SimulationError
from refdem.run.chunked import Observer, advance
from refdem.model.neighbors import VerletList
from refdem.model.params import DamperConfig
from refdem.model.scene import check_same_batch, scene_from_configs
from refdem.model.state import State
from refdem.model.sticking import coupling_number, critical_rate
from refdem.run.analysis import auto_verdict, check_window, default_steady_start, steady_state
from refdem.run import checkpoint as state_checkpoint
from refdem.run.backend import (backend_code_hash, backend_label, check_integrator, resolve_backend,
                                stepping_for)
from refdem.run.observers import (GUARD_EVERY, MAX_ENERGY_RESIDUAL, MAX_OVERLAP, Guards,
                                  LedgerObserver, Recorder, Snapshots, check_overlap,
                                  check_state, culprit_systems, impact_speed_for_overlap)
from refdem.run.packing import SETTLE_MAX_TIME, settled_packing
from refdem.run.progress import ProgressBar
from refdem.run.resources import check_memory, run_memory
from refdem.run.results import SimulationResult, provenance

__all__ = ["simulate", "simulate_batch", "SimulationResult", "SimulationError", "initial_state",
           "MAX_OVERLAP", "MAX_ENERGY_RESIDUAL", "GUARD_EVERY",
           "check_overlap", "impact_speed_for_overlap"]

log = logging.getLogger(__name__)

def initial_state(configs, scene, cache=True, progress=None) -> State:
    """Settled packings of every cavity of every system, at rest, primary at rest at x = 0.

    ``scene``: the batch's Scene (refdem.model.scene.scene_from_configs); each
    cavity settles in it (refdem.run.packing).
    """
    model = configs[0].numerics.model
    pos, system, group = [], [], []
    g = 0
    for s, cfg in enumerate(configs):
        n_groups = cfg.cavities.count if model == "full" else 1
        for c in range(n_groups):
            try:
                p = settled_packing(cfg, cavity_index=c, cache=cache, progress=progress,
                                    scene=scene, group=g)
            except BedNotPrepared as exc:
                exc.systems = [s]      # which configuration of the batch cannot be prepared
                raise
            pos.append(p)
            system.append(np.full(len(p), s))
            group.append(np.full(len(p), g))
            g += 1
    pos = np.concatenate(pos)
    n = len(pos)
    S = len(configs)
    return State(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(S), np.zeros(S),
                 np.concatenate(system).astype(np.int64), np.concatenate(group).astype(np.int64))


def prescribed_start(state: State, scene) -> State:
    """The prescribed model's start: every cavity on its trajectory at t = 0.

    The cavity of system s follows the support motion u_s(t) (Eq. 2,
    refdem.model.scene.Scene.support), so it starts at x = u(0) with v = du/dt(0)
    (each (S,), m and m/s), and every particle of system s (``state.pos``, (n, 3), m,
    inertial frame) is shifted by u_s(0) along x, so that the bed keeps its place in
    its cavity; the particles' velocities and spins are unchanged (a settled bed starts
    at rest). ``state``: settled beds with the cavities at x = 0 (:func:`initial_state`);
    ``scene``: the batch's Scene. Returns a new State. The one start of
    :func:`simulate_batch`, refdem.interop.lammps and the shortcuts study.
    """
    u0, du0 = scene.support(0.0)
    shift = np.zeros_like(state.pos)
    shift[:, 0] = u0[state.system]
    return state.replace(x=u0.copy(), v=du0.copy(), pos=state.pos + shift)


def _check_initial(state, scene):
    """ValueError unless a given initial State fits the scene (groups, systems, trajectory)."""
    n_groups = scene.n_groups
    if len(state.group) and (state.group.min() < 0 or state.group.max() >= n_groups):
        raise ValueError(f"initial: group indices must be in [0, {n_groups - 1}] for this scene; "
                         f"got [{state.group.min()}, {state.group.max()}]")
    if not np.array_equal(scene.group_system[state.group], state.system):
        raise ValueError("initial: a particle's system differs from the system of its group "
                         "(scene.group_system)")
    if scene.prescribed:
        u, du = scene.support(state.t)
        if not (np.allclose(state.x, u, rtol=0, atol=1e-12) and
                np.allclose(state.v, du, rtol=0, atol=1e-9)):
            raise ValueError(f"initial: in the prescribed model the cavities must be on their "
                             f"trajectory at t = {state.t:g} s: x = {u.tolist()}, v = {du.tolist()}; "
                             f"got x = {state.x.tolist()}, v = {state.v.tolist()}")


def _check_friction_coupling(state, scene, configs):
    """Warn (one RuntimeWarning) when systems' starting beds have sticking contacts whose
    coupling number reaches h_c times the friction ramp's factor, h_c the critical rate
    of the batch's integrator (refdem.model.sticking: 1 for velocity Verlet, 0.3 for
    Gear): there the implicit Coulomb law chatters and the energy ledger books friction
    the scheme did not dissipate. Only for the implicit ramp (contacts.slip_speed =
    None) with friction."""
    if scene.slip_speed is not None or (scene.mu_pp == 0.0 and scene.mu_pw == 0.0):
        return
    integrator = configs[0].numerics.integrator
    pairs = VerletList.for_scene(scene, configs[0].numerics.skin).update(
        state.relative_positions(), state.group)
    b, h_c = scene.slip_ramp_factor, critical_rate(integrator)
    X = coupling_number(state, scene, pairs)
    over = np.flatnonzero(X >= h_c * b)
    if not len(over):
        return
    which = (f"system {over[0]}" if len(over) == 1 else
             f"{len(over)} of {len(X)} systems ({', '.join(map(str, over[:5]))}"
             f"{', ...' if len(over) > 5 else ''})")
    level, frame = 1, sys._getframe(0)       # point at the caller outside refdem
    while frame is not None and frame.f_globals.get("__name__", "").split(".")[0] == "refdem":
        frame, level = frame.f_back, level + 1
    limit = ("contacts.slip_ramp_factor" if integrator == "velocity_verlet"
             else f"{h_c:.3g} x contacts.slip_ramp_factor")
    how = ("let the slip run away to the ramp's edge" if integrator == "rk4"
           else "chatter (flip sign every step)")
    warnings.warn(f"{which}: the starting bed's sticking contacts have the coupling number "
                  f"X_max = {X[over].max():.3g} >= {limit} = {h_c * b:.3g} (the friction "
                  f"ramp's stability limit under {integrator}): their friction can {how} "
                  "and the energy ledger then books dissipation the scheme did not do "
                  "(docs/theory.md, \"Friction chatter\"); set "
                  f"contacts.slip_ramp_factor above X_max / {h_c:.3g}, e.g. "
                  f"{1.25 * X[over].max() / h_c:.2g}", RuntimeWarning, stacklevel=level)


def simulate_batch(configs, *, snapshot_times=(), progress=True, cache=True, checkpoint=None,
                   checkpoint_every=60.0, label="", initial=None,
                   backend=None, state_file=None, force_dt=False) -> list[SimulationResult]:
    """Run several configurations sharing a scene in one set of arrays.

    snapshot_times: times (s) at which to store the particles; progress:
    show progress bars on stderr (the settling of each bed, then the shaking:
    refdem.run.progress.ProgressBar, tqdm's when installed) and log its notes
    (logger ``refdem.run.simulate``, INFO); cache: reuse settled packings;
    checkpoint: optional callable(list of partial results) called once the
    shaking has started (after its first GUARD_EVERY steps) and then every
    ``checkpoint_every`` seconds of wall time (a sweep's worker writes its
    progress file with it);
    initial: optional :class:`State` to start from instead of
    :func:`initial_state` (the same particles, systems and groups, e.g. one
    packing settled once and shaken at several time steps or integrators),
    taken as it is: positions in the inertial frame and, in the prescribed
    model, the cavity already on its trajectory (x = u(t), v = du/dt at the
    state's t; a ValueError otherwise). Only a fresh settled bed is moved
    onto the trajectory here.
    backend: who integrates the shaking (refdem.run.backend.resolve_backend):
    None or "reference" (the NumPy model, default), "fast" (compiled,
    refdem[fast]), "module:attribute" or a backend object. The settling is
    the reference's in every case (the cached beds are shared).
    state_file: path of a whole-state checkpoint (refdem.run.checkpoint): if
    it holds a run of exactly these configurations, code, backend and
    snapshot times, the run continues from it (bit-identical to an
    uninterrupted run); a file of another run is replaced (with a
    RuntimeWarning). The state is written there every ``checkpoint_every``
    seconds of wall time and when the run is interrupted (SIGINT or SIGTERM:
    the run stops at the end of the step in progress, writes the file and
    raises KeyboardInterrupt); it is removed when the run completes or a
    guard stops it. Not with ``initial``.

    A guard's :class:`SimulationError` (and a BedNotPrepared of the settling)
    carries ``systems``: the indices in ``configs`` of the systems that
    tripped it (None if unknown) and ``partial``: the results recorded up to the stop.
    Before anything runs, each configuration's time step is checked
    (DamperConfig.check_step_count with the settling's time limit, and
    DamperConfig.check_time_step: a numerics.dt above the explicit stability
    limit is refused unless ``force_dt``), as are its steady window
    (refdem.run.analysis.check_window) and the memory the records need
    (refdem.run.resources).
    Returns one :class:`SimulationResult` per configuration.
    """
    if isinstance(configs, DamperConfig):
        raise TypeError("simulate_batch() expected a list of DamperConfig, got one DamperConfig "
                        "(simulate runs one)")
    configs = list(configs)
    backend, scene = _check_batch(configs, snapshot_times, checkpoint_every, initial,
                                  state_file, backend, force_dt)
    state_file, ident, resume = _state_file_of(configs, backend, snapshot_times, state_file)
    state, scene, active, finished = _start_state(configs, scene, initial, cache, progress,
                                                  state_file, resume)
    batch = _Batch(configs, scene, state, active, finished, backend, snapshot_times,
                   state_file, ident, resume, progress)
    return batch.execute(progress, label, checkpoint, checkpoint_every)


def _check_batch(configs, snapshot_times, checkpoint_every, initial, state_file, backend,
                 force_dt):
    """simulate_batch's plan, checked before anything runs: (the backend object, the
    batch's Scene). A ValueError for an empty batch, configurations that cannot share
    a scene (refdem.model.scene.check_same_batch), a bad ``checkpoint_every``,
    ``state_file`` with ``initial``, an integrator the backend lacks, a time step that
    cannot work, a steady window that gives no rms, or records that need more memory
    than the machine has."""
    if not configs:
        raise ValueError("configs is empty")
    wrong = next((c for c in configs if not isinstance(c, DamperConfig)), None)
    if wrong is not None:
        raise TypeError(f"simulate_batch() expected a list of DamperConfig (refdem.saeki2005() "
                        f"builds one), got a {type(wrong).__name__} in it")
    check_same_batch(configs)
    check_range("simulate checkpoint_every", checkpoint_every, 0.0, unit="s", allow_inf=True)
    if state_file is not None and initial is not None:
        raise ValueError("simulate: state_file and initial cannot be given together (a "
                         "checkpoint records the configurations, not a given initial state)")
    backend = resolve_backend(backend)
    check_integrator(backend, configs[0].numerics.integrator)   # before any settling
    scene = scene_from_configs(configs, configs[0].time_step())   # the numbers, once
    for cfg in configs:     # before any settling: a step that cannot work, a run that
        cfg.check_step_count(SETTLE_MAX_TIME)   # gives no rms or needs more memory
        cfg.check_time_step(force=force_dt)     # than the machine has, is refused
        check_window(cfg, scene.dt)
    check_memory(run_memory(configs, snapshot_times), "the run")
    return backend, scene


def _state_file_of(configs, backend, snapshot_times, state_file):
    """(state_file as a Path or None, the run's identity in it (refdem.run.checkpoint.identity;
    None without a file), whether the file holds this run, to be continued)."""
    if state_file is None:
        return None, None, False
    state_file = Path(state_file)
    ident = state_checkpoint.identity(configs, backend_label(backend),
                                      backend_code_hash(backend), snapshot_times)
    return state_file, ident, _resumable(state_file, ident)


def _start_state(configs, scene, initial, cache, progress, state_file, resume):
    """The state the shaking starts from: (state, scene, active, finished).

    Continued (``resume``), the state file's: ``active`` the indices in ``configs`` of
    the systems still running (``scene`` then theirs alone) and ``finished`` {index:
    result} of those a run-until-steady batch had finished. Else every system runs
    (``finished`` empty), from ``initial`` as it is (checked against the scene) or from
    fresh settled beds at rest (:func:`initial_state`), the primary system at rest at
    x = 0, or in the prescribed model the cavity on its trajectory
    (:func:`prescribed_start`); its friction coupling is checked
    (:func:`_check_friction_coupling`)."""
    if resume:
        meta = state_checkpoint.read_meta(state_file)
        active = [int(s) for s in meta.get("active", range(len(configs)))]
        finished = {int(s): _load_finished(state_file, int(s), configs)
                    for s in meta.get("finished", ())}
        if len(active) < len(configs):
            scene = scene_from_configs([configs[s] for s in active], scene.dt)
        state = state_checkpoint.load_state(state_file, initial_template(
            [configs[s] for s in active], scene))
        return state, scene, active, finished
    if initial is None:
        state = initial_state(configs, scene, cache=cache, progress=True if progress else None)
        if scene.prescribed:
            state = prescribed_start(state, scene)
    else:
        state = initial
        if state.n_systems != len(configs):
            raise ValueError(f"initial has {state.n_systems} systems but {len(configs)} configs "
                             "were given")
        _check_initial(state, scene)
    _check_friction_coupling(state, scene, configs)
    return state, scene, list(range(len(configs))), {}


class _Batch:
    """One simulate_batch call as it runs: its configurations, the systems still running
    (``active``: indices in ``configs``), those that have finished (``finished``: {index:
    result}, systems of a run-until-steady batch that became steady), the :class:`_Run`
    stepping the active ones, the wall clock and the whole-state file."""

    def __init__(self, configs, scene, state, active, finished, backend, snapshot_times,
                 state_file, ident, resume, progress):
        self.configs, self.active, self.finished = configs, active, finished
        self.backend, self.state_file, self.ident = backend, state_file, ident
        self.resumed = resume
        self.num = num = configs[0].numerics
        dt = scene.dt
        self.n_steps = int(round(num.max_time / dt))
        self.run = _Run([configs[s] for s in active], scene, state, backend, snapshot_times,
                        self.n_steps)
        spent = 0.0
        if resume:
            run = self.run
            spent = state_checkpoint.restore(state_file, run.stepping, run.ledger, run.recorder,
                                             run.snapshots)
            if progress:
                log.info(f"continuing from {state_file} at t = {run.stepping.state.t:.4g} s "
                         f"(step {run.stepping.steps} of at most {self.n_steps})")
        self.wall0 = time.perf_counter() - spent
        self.label = backend_label(backend)
        #: steps between two looks at a run-until-steady batch (the same for every batch: a
        #: system leaves at the same step alone as in any batch)
        self.chunk = max(1, int(round(AUTO_CHUNK / dt))) if num.auto else self.n_steps

    def results(self, complete):
        """Every system's result so far, in the order of ``configs``."""
        now = dict(self.finished)
        now.update(zip(self.active, self.run.results(complete, time.perf_counter() - self.wall0,
                                                     self.label)))
        return [now[s] for s in range(len(self.configs))]

    def call_checkpoint(self):
        """simulate_batch's ``checkpoint``, called with every system's results so far (the
        guards call this every ``checkpoint_every`` s of wall time)."""
        self.checkpoint(self.results(False))

    def save_state(self):
        """Write the whole state to the state file (with who runs and who has finished)."""
        run = self.run
        state_checkpoint.save(self.state_file, self.ident, run.stepping, run.ledger,
                              run.recorder, run.snapshots, time.perf_counter() - self.wall0,
                              extra={"active": self.active, "finished": sorted(self.finished)})

    def execute(self, progress, label, checkpoint, checkpoint_every):
        """Shake the batch to its end (:meth:`shake`) under a progress bar, deferring
        interrupts to the end of a step (refdem.run.checkpoint.DeferredInterrupts), and
        return every system's result in the order of ``configs``. A guard's
        SimulationError leaves annotated (:meth:`stopped`); an interrupt writes the state
        file and raises KeyboardInterrupt; the state files go once the run ends either way."""
        # the bar times the shaking, not the settling; it is closed (its line ended) however the
        # loop ends: done, a guard, an interrupt
        # counted from the run's own start (a continued run's state may start at t0 != 0)
        run = self.run
        t_origin = run.stepping.state.t - run.stepping.steps * run.scene.dt
        prog = ProgressBar(self.num.max_time, label, enabled=progress, origin=t_origin)
        if self.resumed:
            prog.update(run.stepping.state.t, force=True)
        self.checkpoint = checkpoint
        with state_checkpoint.DeferredInterrupts() as interrupts, prog:
            saver = _StateSaver(self.state_file, checkpoint_every, interrupts, self.save_state)
            guards = Guards(run.ledger.ledger, prog,
                            None if checkpoint is None else self.call_checkpoint,
                            checkpoint_every)
            try:
                self.shake(guards, saver, progress)
                prog.update(self.run.stepping.state.t, force=True)
            except SimulationError as exc:
                self.stopped(exc)
                saver.discard()
                _discard_finished(self.state_file, self.finished)
                raise
            at_end = self.results_at_end()
            # a signal since the last look (at most GUARD_EVERY steps ago, or while the results
            # were made) is acted on here, as at a look: the state is whole, so it is written
            # (the systems that left earlier are in their own files) and the run ends
            # interrupted; continued, it gives these results at once
            if interrupts.requested is not None:
                if self.active:
                    saver.observe(self.run.stepping)   # writes the state, raises KeyboardInterrupt
                raise KeyboardInterrupt
            self.finished.update(at_end)
            out = [self.finished[s] for s in range(len(self.configs))]
        saver.discard()
        _discard_finished(self.state_file, self.finished)
        return out

    def shake(self, guards, saver, progress):
        """Step to the run's last step, or, running until steady, in chunks of AUTO_CHUNK s,
        after each of which the steady systems leave (:meth:`leave_steady`) until none is
        left; the state is checked (refdem.run.observers.check_state) after each stretch."""
        n_steps = self.n_steps
        while True:
            run = self.run
            target = min(n_steps, (run.stepping.steps // self.chunk + 1) * self.chunk)
            advance(run.stepping, target - run.stepping.steps,
                    run.observers() + guards.observers() + saver.observers())
            check_state(run.stepping.state, run.scene, run.ledger.ledger, n_steps)
            if not self.num.auto or run.stepping.steps >= n_steps:
                return
            done = [j for j, cfg in enumerate(run.configs)
                    if auto_verdict(cfg, *_records(run.recorder, j))[0]]
            if done and not self.leave_steady(done, guards, progress):
                return

    def leave_steady(self, done, guards, progress) -> bool:
        """The systems ``done`` (indices in the run) are steady: their results are
        finished (written beside the state file, their final state first: the result marks
        it done) and the others go on, exactly (:meth:`_Run.leave`). False if none is left."""
        run, active = self.run, self.active
        wall = time.perf_counter() - self.wall0
        for j, res in zip(done, run.results(True, wall, self.label, select=done,
                                            stop_reason="steady")):
            self.finished[active[j]] = res
            if self.state_file is not None:   # its final state first: the result marks it done
                state_checkpoint.save_state(_finished_file(self.state_file, active[j], "state"),
                                            res.final_state)
                res.save(_finished_file(self.state_file, active[j]))
        keep = [j for j in range(len(active)) if j not in done]
        self.active = [active[j] for j in keep]
        if not keep:
            return False
        self.run = run.leave(keep, self.backend)       # the others go on, exactly
        guards.ledger = self.run.ledger.ledger
        if progress:
            log.info(f"{len(done)} system(s) steady at t = {self.run.stepping.state.t:.3g} s; "
                     f"{len(self.active)} go on")
        return True

    def stopped(self, exc):
        """Annotate a guard's SimulationError: when it tripped (``locate``), which systems of
        ``configs`` caused it (``systems``) and the results recorded up to the stop
        (``partial``)."""
        run = self.run
        if hasattr(exc, "locate"):    # a model-layer guard: when it tripped
            exc.locate(run.stepping.state.t, run.stepping.steps, run.scene.dt)
        if getattr(exc, "systems", None) is None:
            exc.systems = culprit_systems(run.stepping.state, run.scene)
        if exc.systems is not None:   # indices in this batch, not in the running subset
            exc.systems = [self.active[int(s)] for s in exc.systems
                           if 0 <= int(s) < len(self.active)]
        exc.partial = self.results(False)   # what was recorded up to the stop

    def results_at_end(self) -> dict:
        """{index in configs: result} of the systems still running at the end: stopped by
        the duration, or running until steady by max_duration (or steady exactly there)."""
        at_end = {}
        run, num = self.run, self.num
        if self.active and (num.auto or not self.finished):
            wall = time.perf_counter() - self.wall0
            reason = "max_duration" if num.auto else "duration"
            if num.auto:   # a system steady exactly at the end stopped for being steady
                verdicts = [auto_verdict(cfg, *_records(run.recorder, j))[0]
                            for j, cfg in enumerate(run.configs)]
            for j, res in enumerate(run.results(True, wall, self.label, stop_reason=reason)):
                if num.auto and verdicts[j]:
                    res.stop_reason = "steady"
                at_end[self.active[j]] = res
        return at_end


#: Simulated seconds between two looks of a run-until-steady batch at its systems
#: (numerics.duration = "auto"): each look runs the stationarity test on every system.
AUTO_CHUNK = 0.5


def _records(recorder, j):
    """(t, x) of system j of a Recorder."""
    t, series = recorder.system(j)
    return t, series["x"]


def _finished_file(state_file: Path, system: int, what: str = "result") -> Path:
    """Where a run-until-steady batch keeps a finished system's result (``what`` =
    "result") and its final state ("state") while the others run (beside its state
    file, so that an interrupted batch keeps them)."""
    tail = ".state" if what == "state" else ""
    return state_file.with_name(f"{state_file.stem}.system{system}{tail}.npz")


def _load_finished(state_file: Path, system: int, configs) -> SimulationResult:
    """A finished system's result kept by an interrupted batch, with its final_state."""
    res = SimulationResult.load(_finished_file(state_file, system))
    res.final_state = state_checkpoint.load_state(_finished_file(state_file, system, "state"),
                                                  initial_template(configs[system:system + 1], None))
    return res


def _discard_finished(state_file, finished):
    if state_file is not None:
        for s in finished:
            for what in ("result", "state"):
                _finished_file(state_file, s, what).unlink(missing_ok=True)


class _Run:
    """The objects that step a batch (or what remains of it): its Stepping and the
    observers of refdem.run.observers (ledger and overlap guard, recorder, snapshots)."""

    def __init__(self, configs, scene, state, backend, snapshot_times, n_steps):
        num = configs[0].numerics
        self.configs, self.scene, self.backend = configs, scene, backend
        self.snapshot_times, self.n_steps = snapshot_times, n_steps
        self.stepping = stepping_for(backend, state, scene,
                                     VerletList.for_scene(scene, num.skin), num.integrator)
        self.ledger = LedgerObserver(self.stepping)
        self.recorder = Recorder(self.stepping, self.ledger.ledger, n_steps, num.record_every)
        self.snapshots = Snapshots(snapshot_times, self.stepping)

    def observers(self):
        return (self.ledger.observers() + self.recorder.observers()
                + self.snapshots.observers())

    def results(self, complete, wall, backend_label, select=None, stop_reason=""):
        out = _results(self.configs, self.stepping, self.ledger, self.recorder, self.snapshots,
                       complete, wall, backend_label, select, stop_reason)
        if complete:
            captured = state_checkpoint.capture(self.stepping, self.ledger, self.recorder,
                                                self.snapshots)    # once for every system
            for j, res in zip(range(len(self.configs)) if select is None else select, out):
                res.final_state = self.final_state(j, captured)
        return out

    def final_state(self, j, captured=None) -> State:
        """The State of system j alone (system 0 of one), as it is now (``captured``: a
        refdem.run.checkpoint.capture of this run now, to share among systems)."""
        if captured is None:
            captured = state_checkpoint.capture(self.stepping, self.ledger, self.recorder,
                                                self.snapshots)
        meta, arrays = state_checkpoint.subset(*captured, [j])
        return state_checkpoint._state_from(meta, arrays, initial_template(self.configs[:1],
                                                                           self.scene))

    def leave(self, keep, backend) -> "_Run":
        """A run of the systems ``keep`` (indices in this run) only, continuing exactly
        where this one is (refdem.run.checkpoint.capture / subset / put)."""
        meta, arrays = state_checkpoint.subset(*state_checkpoint.capture(
            self.stepping, self.ledger, self.recorder, self.snapshots), keep)
        configs = [self.configs[j] for j in keep]
        scene = scene_from_configs(configs, self.scene.dt)
        state = state_checkpoint._state_from(meta, arrays, initial_template(configs, scene))
        run = _Run(configs, scene, state, backend, self.snapshot_times, self.n_steps)
        state_checkpoint.put(meta, arrays, run.stepping, run.ledger, run.recorder, run.snapshots)
        return run


class _StateSaver:
    """The last observer of a run (every GUARD_EVERY steps, so at the end of a whole step):
    writes the whole-state checkpoint every ``every`` seconds of wall time, and when an
    interrupt was requested (refdem.run.checkpoint.DeferredInterrupts) writes it and raises
    KeyboardInterrupt. Without a path it only raises."""

    def __init__(self, path, every, interrupts, write):
        self.path, self.every = path, every
        self.interrupts, self.write = interrupts, write
        self.last = time.perf_counter()

    def observe(self, stepping):
        if self.interrupts.requested is not None:
            if self.path is not None:
                self.write()
            raise KeyboardInterrupt
        if self.path is not None and time.perf_counter() - self.last >= self.every:
            self.write()
            self.last = time.perf_counter()

    def discard(self):
        if self.path is not None:
            self.path.unlink(missing_ok=True)

    def observers(self):
        return (Observer(GUARD_EVERY, self.observe),)


def _resumable(path: Path, ident) -> bool:
    """True if ``path`` holds a checkpoint of the run ``ident``; a file of another run, or
    one that cannot be read, is left to be replaced, with a RuntimeWarning saying why
    (pointing at simulate_batch's caller: _resumable <- _state_file_of <- simulate_batch)."""
    if not path.exists():
        return False
    try:
        meta = state_checkpoint.read_meta(path)
    except state_checkpoint.CheckpointFileError as exc:
        warnings.warn(f"{exc}: it will be replaced", RuntimeWarning, stacklevel=4)
        return False
    if state_checkpoint.matches(meta, ident):
        return True
    why = "; ".join(state_checkpoint.differences(meta, ident)[:4])
    warnings.warn(f"checkpoint {path} is of another run ({why}): starting afresh, it will be "
                  "replaced", RuntimeWarning, stacklevel=4)
    return False


def initial_template(configs, scene) -> State:
    """An empty State of the batch's shape (systems, no particles): what a checkpoint's
    arrays are put into (refdem.run.checkpoint.load_state)."""
    S = len(configs)
    empty = np.zeros((0, 3))
    return State(0.0, empty, empty, empty, np.zeros(S), np.zeros(S), np.zeros(0, np.int64),
                 np.zeros(0, np.int64))


def _results(configs, stepping, ledger, recorder, snapshots, complete, wall, backend,
             select=None, stop_reason=""):
    """One SimulationResult per system (or per system of ``select``) from the observers'
    records; a complete run is analysed (refdem.run.analysis.steady_state), an
    incomplete one is not. stop_reason: why the run ended (SimulationResult)."""
    scene = stepping.scene
    v_peak, _ = impact_speed_for_overlap(scene, ledger.peak_overlap)
    summary = ledger.ledger.summary()
    made_by = provenance()
    out = []
    for s, cfg in enumerate(configs):
        if select is not None and s not in select:
            continue
        t, series = recorder.system(s)
        if complete:
            steady = steady_state(cfg, t, series["x"], series["u"], series["dissipated"], scene.dt,
                                  cfg.numerics.record_every)
        else:
            nan = float("nan")
            steady = (default_steady_start(cfg), None, nan, nan, nan, nan, 0, nan, "")
        start, settled, rms_x, rms_x_err, rms_rel, rms_rel_err, n_blocks, power, why = steady
        out.append(SimulationResult(
            config=cfg, t=t, x=series["x"], u=series["u"], primary_force=series["primary_force"],
            energy=series["energy"], energy_residual=series["energy_residual"],
            snapshots=snapshots.taken[s], ledger={k: v[s] for k, v in summary.items()},
            steady_start=start, settled=settled, rms_x=rms_x, rms_x_stderr=rms_x_err,
            rms_relative=rms_rel, rms_relative_stderr=rms_rel_err, n_blocks=n_blocks,
            mean_power=power, dt=scene.dt, max_overlap=ledger.peak_overlap,
            impact_speed_estimate=v_peak, n_steps=stepping.steps, wall_time=wall,
            complete=complete, backend=backend, steady_reason=why,
            stop_reason=stop_reason if complete else "", **made_by))
    return out


def simulate(config: DamperConfig, **kwargs) -> SimulationResult:
    """Run one configuration (see :func:`simulate_batch` for the keywords)."""
    if not isinstance(config, DamperConfig):
        raise TypeError(f"simulate() expected a DamperConfig (refdem.saeki2005() builds one, "
                        f"DamperConfig.from_dict reads one from a dict), got "
                        f"{type(config).__name__}")
    return simulate_batch([config], **kwargs)[0]
