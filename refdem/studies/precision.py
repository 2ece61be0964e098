"""``refdem bench precision``: speed against error of the integrators and time steps.

Usage::

    refdem bench precision [--quick] [--output F.json] [--plots DIR]

Grid: every integrator of :data:`refdem.model.integrate.INTEGRATORS` x time step
(``Numerics.steps_per_contact`` from 5 to 200, i.e. dt = t_c/5 ... t_c/200,
t_c the elastic contact time of the stiffest contact at the design impact
speed of 1 m/s, refdem.model.contact.timestep) x stiffness (every Hertz constant
of Table 1 times 1, 1/10, 1/100; alpha and so the restitution unchanged;
t_c grows as K^(-2/5)). For each cell:

(a) ``impact``: restitution of a particle-floor impact at 1 m/s with the
    Table 1 alpha, integrated by the integrator under study through a
    one-particle scene of the damper (prescribed model, support at rest, no
    gravity; one system per phase of first touch within a step, the mean
    and largest error over the phases), against the exact
    refdem.model.contact.damping.restitution_from_alpha;
(b) ``energy``: the energy-ledger residual (relative to the energy
    exchanged, refdem.model.energy) of a short damper run started from a shaken
    bed (the seed-0 bed after ``warm_duration`` s of velocity Verlet at the
    default time step), run ``repeats`` times (the median wall time per
    step of the repeats is kept as ``cell_wall_per_step_s``);
``timing``: the cost of a step of each integrator, measured apart in
    interleaved blocks of bare steps from the shaken bed (TIMING_BLOCKS),
    so that every integrator sees the same load of a shared machine; the
    cost of a cell is that median time per step over the cell's dt (wall
    seconds per simulated second), and the ratios are medians of per-block
    ratios;
(c) ``rms``: the steady rms of x over [transient, duration] of a small
    damper (``per_cavity`` grains in a cavity of R = ``radius``, reduced
    model, f = ``frequency``) started from the seed-0 settled bed, against
    (i) the reference of the same stiffness: velocity Verlet at a fine
    time step (``reference_steps_per_contact``: t_c/100 in the full study,
    twice finer than the finest rms cell and half the finest step of (a)
    and (b), for the hour's budget), run for ``seeds`` in one
    batch, whose seed-to-seed standard deviation is the statistical error
    the dt error is to be compared with; and (ii) the reference at the
    paper's K (the error of softening the contacts). Run only for the
    steps per contact of ``rms_steps_per_contact`` (per integrator: 5, 10,
    20, and 50 for velocity Verlet, the default; the finer steps cost most
    and, as measured, their rms error is below the statistical error
    already), to keep the full study within an hour on one core.

Every bed is settled once per (stiffness, seed) with velocity Verlet at the
default time step and reused by every cell (simulate_batch(initial=...)),
so the cells differ only by integrator and time step. A cell the
simulator's guards stop is recorded as ``unstable`` with refdem's message;
the study goes on. The results JSON is rewritten after every cell (a crash
loses nothing) and a rerun with the same settings skips the cells done.
``--plots DIR`` draws precision_work.png (error against wall time per
simulated second, one line per integrator, one panel per quantity and
stiffness) and precision_dt.png (error against steps per contact).
"""

from __future__ import annotations

import functools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from refdem.model._validate import check_int
from refdem.model.integrate import INTEGRATORS
from refdem.run.results import strict_json
from refdem.run.files import atomic_write_text
from refdem.studies import harness
from refdem.studies.harness import log_stderr as _log

#: Integrators in the order of the tables and plots: the model's own, in its order.
INTEGRATOR_NAMES = tuple(INTEGRATORS)

FULL = dict(
    scales=[1.0, 0.1, 0.01],
    steps_per_contact=[5, 10, 20, 50, 100, 200],
    rms_steps_per_contact={"velocity_verlet": [5, 10, 20, 50], "symplectic_euler": [5, 10, 20],
                           "gear": [5, 10, 20], "rk4": [5, 10, 20]},
    reference_steps_per_contact=100,
    warm_steps_per_contact=50,
    per_cavity=40, n_cavities=20, radius=0.015, height=0.03, frequency=8.0,
    duration=0.5, transient=0.25,
    energy_duration=0.006, warm_duration=0.3, repeats=3,
    seeds=[0, 1, 2], impact_phases=8,
)
QUICK = dict(
    scales=[0.01],
    steps_per_contact=[5, 10, 20, 40],
    rms_steps_per_contact={"velocity_verlet": [5, 10, 20], "symplectic_euler": [5, 10, 20],
                           "gear": [5, 10, 20], "rk4": [5, 10, 20]},
    reference_steps_per_contact=40,
    warm_steps_per_contact=20,
    per_cavity=12, n_cavities=20, radius=0.012, height=0.03, frequency=8.0,
    duration=0.08, transient=0.04,
    energy_duration=0.01, warm_duration=0.05, repeats=1,
    seeds=[0, 1], impact_phases=4,
)


#: The cost of a step, measured apart from the error cells: from the shaken bed, blocks
#: of TIMING_STEPS bare steps (no ledger, guards or recorders, as in ``refdem bench``) of
#: every integrator at TIMING_STEPS_PER_CONTACT, interleaved (block 1 of each integrator,
#: then block 2, ...) so that on a shared machine the integrators see the same load;
#: TIMING_BLOCKS blocks, after TIMING_WARMUP steps.
TIMING_BLOCKS = 7
TIMING_STEPS = 150
TIMING_WARMUP = 30
TIMING_STEPS_PER_CONTACT = 50


def scale_label(scale: float) -> str:
    return "K" if scale == 1.0 else f"K/{round(1.0 / scale):d}"


# ---------------------------------------------------------------------------
# Configurations
# ---------------------------------------------------------------------------

def scaled_contacts(scale: float):
    """Table 1 contact model with every Hertz constant times ``scale`` (alpha, mu unchanged)."""
    from refdem.model.presets import table1_contact_model
    return table1_contact_model().scaled(scale)


def damper_config(s: dict, scale: float, integrator="velocity_verlet", spc=50, seed=0,
                  duration=None, transient=None):
    """The study's small damper at one stiffness, integrator and steps per contact (with
    ``s["slip_ramp_factor"]``, when the settings have one, as contacts.slip_ramp_factor)."""
    duration = s["duration"] if duration is None else duration
    transient = s["transient"] if transient is None else transient
    contacts = scaled_contacts(scale)
    if s.get("slip_ramp_factor") is not None:
        contacts = contacts.with_(slip_ramp_factor=float(s["slip_ramp_factor"]))
    return harness.damper_config(n_cavities=s["n_cavities"], per_cavity=s["per_cavity"],
                                 radius=s["radius"], height=s["height"], frequency=s["frequency"],
                                 contacts=contacts, integrator=integrator,
                                 steps_per_contact=float(spc), seed=seed, duration=duration,
                                 transient=transient)


def contact_time_of(config) -> float:
    """t_c (s) of the time-step rule: dt * steps_per_contact."""
    return config.time_step() * config.numerics.steps_per_contact


# ---------------------------------------------------------------------------
# (a) binary impact through the integrator
# ---------------------------------------------------------------------------

def impact_restitution(config, phases: int) -> dict:
    """Restitution of a particle-floor impact integrated by ``config``'s integrator and dt.

    ``phases`` systems, one particle each, touch the floor at phase k/phases
    of a step (k = 0 .. phases-1), at numerics.impact_speed; prescribed
    model with the support at rest and no gravity, so after separation the
    speed is constant (Gear's history rings for a few steps: the run goes on
    for one more contact time before reading it). Returns the exact e, the
    mean and largest |e_num - e|/e over the phases, or status "unstable".
    e_num comes from refdem.model.impact.impact_summary of the recorded overlap with
    the floor, its rebound speed read at the last step (``rebound="last"``).
    """
    from refdem.model.contact.damping import restitution_from_alpha
    from refdem.model.impact import IncompleteImpactError, impact_summary
    from refdem.model.integrate import Stepping
    from refdem.run.chunked import Observer, advance
    from refdem.model.neighbors import VerletList
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    phases = check_int("phases", phases, lo=1)
    cfg = config.replace(**{"numerics.model": "prescribed", "numerics.gravity": 0.0,
                            "excitation.amplitude": 0.0, "filling.per_cavity": 1})
    dt = config.time_step()
    scene = scene_from_configs([cfg] * phases, dt)
    r = scene.r
    v_in = cfg.numerics.impact_speed
    n = phases
    pos = np.zeros((n, 3))
    pos[:, 1] = r + v_in * dt * np.arange(n) / n
    vel = np.zeros((n, 3))
    vel[:, 1] = -v_in
    idx = np.arange(n, dtype=np.int64)
    state = State(0.0, pos, vel, np.zeros((n, 3)), np.zeros(n), np.zeros(n), idx, idx)
    nl = VerletList(2 * r, 0.2 * r, 4 * cfg.cavities.radius + 10 * r)
    t_c = contact_time_of(config)
    extra = int(math.ceil(t_c / dt)) + 5
    limit = int(math.ceil(20 * t_c / dt)) + 50
    exact = float(restitution_from_alpha(cfg.contacts.particle_wall.alpha,
                                         no_attraction=cfg.contacts.no_attraction))
    # the series refdem.model.impact.impact_summary reads: overlap with the floor and its rate
    overlaps, rates = [r - state.pos[:, 1]], [-state.vel[:, 1]]
    # after every step: record the series, stop at a NaN or one contact time after separation
    watch = {"separated_at": None, "nan": False}

    def observe(stepping):
        s = stepping.state
        overlaps.append(r - s.pos[:, 1])
        rates.append(-s.vel[:, 1])
        step = stepping.steps - 1
        if not np.all(np.isfinite(s.pos)):
            watch["nan"] = True
            return True
        if watch["separated_at"] is None and np.all((s.pos[:, 1] > r) & (s.vel[:, 1] > 0)):
            watch["separated_at"] = step
        return watch["separated_at"] is not None and step >= watch["separated_at"] + extra

    with np.errstate(all="ignore"):
        stepping = Stepping.start(state, scene, nl, cfg.numerics.integrator)
        stopped = advance(stepping, limit + extra, [Observer(1, observe)])
    if watch["nan"]:
        return {"status": "unstable", "message": f"NaN at step {stepping.steps}", "exact": exact}
    if not stopped:
        return {"status": "unstable", "exact": exact,
                "message": f"no rebound within {limit} steps ({limit * dt / t_c:.0f} t_c)"}
    try:
        # the rebound speed is read at the last step, one contact time after separation
        e = impact_summary(np.array(overlaps), np.array(rates), dt=dt, impact_speed=v_in,
                           rebound="last").restitution
    except IncompleteImpactError as exc:
        return {"status": "unstable", "exact": exact, "message": f"{exc} (contact not resolved)"}
    err = np.abs(e - exact) / exact
    return {"status": "ok", "exact": exact, "restitution": e.tolist(),
            "error_mean": float(err.mean()), "error_max": float(err.max()),
            "steps_per_floor_contact": _floor_contact_time(cfg) / dt}


def _floor_contact_time(cfg) -> float:
    from refdem.model.contact.timestep import contact_time
    return float(contact_time(cfg.particle.mass, cfg.contacts.particle_wall.stiffness,
                              cfg.numerics.impact_speed))


# ---------------------------------------------------------------------------
# Beds, runs
# ---------------------------------------------------------------------------

def settled_beds(s: dict, scale: float, seeds):
    """Settled beds (a State) of ``seeds`` at ``scale``: velocity Verlet at the default dt."""
    from refdem.model.scene import scene_from_configs
    from refdem.run.simulate import initial_state
    cfgs = [damper_config(s, scale, spc=s["warm_steps_per_contact"], seed=k) for k in seeds]
    return initial_state(cfgs, scene_from_configs(cfgs, cfgs[0].time_step()), cache=True)


def shaken_bed(s: dict, scale: float, bed):
    """The seed-0 bed after warm_duration s of shaking (velocity Verlet, default dt)."""
    from refdem.studies.harness import Stepper
    from refdem.model.scene import scene_from_configs
    cfg = damper_config(s, scale, spc=s["warm_steps_per_contact"])
    dt = cfg.time_step()
    run = Stepper.start("shaking", cfg, bed, scene_from_configs([cfg], dt),
                        integrator="velocity_verlet")
    run.advance(int(round(s["warm_duration"] / dt)))
    return run.state


def _stopped(exc) -> dict:
    partial = getattr(exc, "partial", None)
    t_stop = float(partial[0].t[-1]) if partial else None
    return {"status": "unstable", "message": str(exc), "stopped_at": t_stop}


def energy_cell(s: dict, scale: float, integrator: str, spc, shaken) -> dict:
    """(b): residual of a short run from the shaken bed, repeated; median wall time per step."""
    from refdem.model.errors import SimulationError
    from refdem.run.simulate import simulate
    cfg = damper_config(s, scale, integrator, spc, duration=s["energy_duration"], transient=0.0)
    walls, rec = [], None
    for _ in range(s["repeats"]):
        try:
            with np.errstate(all="ignore"):
                res = simulate(cfg, progress=False, initial=shaken)
        except SimulationError as exc:
            return {**_stopped(exc), "dt": cfg.time_step()}
        walls.append(res.wall_time / res.n_steps)
        led = res.ledger
        rec = {"status": "ok", "dt": res.dt, "n_steps": res.n_steps,
               "relative_residual": abs(float(led["relative_residual"])),
               "residual_J": float(led["residual"]), "dissipated_J": float(led["dissipated"]),
               "max_abs_residual_J": float(np.max(np.abs(res.energy_residual))),
               "max_overlap": res.max_overlap}
    rec["wall_per_step_s"] = float(np.median(walls))
    rec["wall_per_step_repeats_s"] = walls
    rec["wall_per_simulated_s"] = rec["wall_per_step_s"] / rec["dt"]
    return rec


def rms_cell(s: dict, scale: float, integrator: str, spc, bed) -> dict:
    """(c): steady rms of x of one run from the seed-0 bed."""
    from refdem.model.errors import SimulationError
    from refdem.run.simulate import simulate
    cfg = damper_config(s, scale, integrator, spc)
    try:
        with np.errstate(all="ignore"):
            res = simulate(cfg, progress=False, initial=bed)
    except SimulationError as exc:
        return {**_stopped(exc), "dt": cfg.time_step()}
    return {"status": "ok", "dt": res.dt, "n_steps": res.n_steps, "rms_x": res.rms_x,
            "rms_x_stderr": res.rms_x_stderr, "wall_time_s": res.wall_time,
            "wall_per_step_s": res.wall_time / res.n_steps,
            "relative_residual": abs(float(res.ledger["relative_residual"])),
            "max_overlap": res.max_overlap, "impact_speed_estimate": res.impact_speed_estimate}


def reference_cell(s: dict, scale: float, beds) -> dict:
    """Velocity Verlet at the finest dt for every seed, in one batch."""
    from refdem.model.errors import SimulationError
    from refdem.run.simulate import simulate_batch
    spc = s["reference_steps_per_contact"]
    cfgs = [damper_config(s, scale, "velocity_verlet", spc, seed=k) for k in s["seeds"]]
    try:
        res = simulate_batch(cfgs, progress=False, initial=beds)
    except SimulationError as exc:   # e.g. contacts too soft for the scene's impacts
        return {**_stopped(exc), "dt": cfgs[0].time_step(), "steps_per_contact": spc}
    rms = [r.rms_x for r in res]
    return {"status": "ok", "dt": res[0].dt, "steps_per_contact": spc, "seeds": s["seeds"],
            "rms_x": rms, "rms_x_stderr": [r.rms_x_stderr for r in res],
            "seed_mean": float(np.mean(rms)), "seed_std": float(np.std(rms, ddof=1)),
            "relative_seed_std": float(np.std(rms, ddof=1) / np.mean(rms)),
            "wall_time_s": res[0].wall_time, "n_steps": res[0].n_steps,
            "relative_residual": [abs(float(r.ledger["relative_residual"])) for r in res]}


def timing_cell(s: dict, scale: float, shaken) -> dict:
    """Wall time per step of every integrator, interleaved blocks (see TIMING_BLOCKS), and
    the force evaluations one step makes (counted, untimed)."""
    from refdem.studies.harness import Stepper, step_times, time_interleaved
    from refdem.model.forces import compute_forces
    from refdem.model.integrate import Stepping
    from refdem.run.chunked import advance
    from refdem.model.scene import scene_from_configs
    runs, evaluations = {}, {}
    for name in INTEGRATOR_NAMES:
        cfg = damper_config(s, scale, name, TIMING_STEPS_PER_CONTACT)
        run = Stepper.start(name, cfg, shaken, scene_from_configs([cfg], cfg.time_step()))
        run.advance(TIMING_WARMUP)
        # one more step, untimed, through a force function that counts its calls; the
        # run's state, forces and Verlet list go on from it
        calls = []

        def counted(*a, _calls=calls, **kw):
            _calls.append(1)
            return compute_forces(*a, **kw)
        counting = Stepping(run.state, run.forces, run.scene, run.neighbors,
                            functools.partial(INTEGRATORS[name].step, compute=counted))
        advance(counting, 1)
        run.state, run.forces = counting.state, counting.forces
        runs[name], evaluations[name] = run, len(calls)
    time_interleaved(runs.values(), TIMING_BLOCKS, TIMING_STEPS)
    vv = np.array(runs["velocity_verlet"].block_wall) / TIMING_STEPS
    out = {"status": "ok", "steps_per_contact": TIMING_STEPS_PER_CONTACT, "blocks": TIMING_BLOCKS,
           "steps_per_block": TIMING_STEPS, "integrators": {}}
    for name in INTEGRATOR_NAMES:
        b = np.array(runs[name].block_wall) / TIMING_STEPS
        t = step_times(runs[name].block_wall, TIMING_STEPS)
        out["integrators"][name] = {"wall_per_step_s": t["median"],
                                    "wall_per_step_min_s": t["min"],
                                    "wall_per_step_max_s": t["max"],
                                    "ratio_to_vv": float(np.median(b / vv)),
                                    "force_evaluations_per_step": evaluations[name],
                                    "blocks_s": b.tolist()}
    return out


# ---------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------

class Store:
    """Results JSON rewritten atomically after every cell; resumes a file with equal settings."""

    def __init__(self, path, settings, meta):
        self.path = Path(path) if path else None
        self.data = {"format": "refdem-bench-precision-1", "command": "refdem bench precision",
                     "settings": settings, **meta, "cells": {}}
        if self.path is not None and self.path.exists():
            try:
                old = json.loads(self.path.read_text())
            except (OSError, ValueError):
                old = None
            if old and old.get("settings") == settings and old.get("format") == self.data["format"]:
                # the cells keep the machine and commit they were measured with; each
                # resume is listed with its own
                self.data["cells"] = old.get("cells", {})
                for k in ("machine", "git", "started"):
                    self.data[k] = old.get(k, self.data.get(k))
                self.data["resumes"] = old.get("resumes", []) + [
                    {"git": meta.get("git"), "time": meta.get("started"),
                     "cells_done": len(self.data["cells"])}]
                _log(f"resuming {self.path}: {len(self.data['cells'])} cells done")
            elif old:
                _log(f"{self.path} holds other settings: starting afresh")

    def has(self, key):
        return key in self.data["cells"]

    def get(self, key):
        return self.data["cells"].get(key)

    def put(self, key, value):
        self.data["cells"][key] = value
        self.save()

    def save(self):
        if self.path is None:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path, json.dumps(strict_json(self.data), indent=1,
                                                allow_nan=False) + "\n")


def key(kind, scale, integrator=None, spc=None):
    return "/".join(str(p) for p in (kind, scale_label(scale), integrator, spc) if p is not None)


def run_study(s: dict, output=None, log=_log) -> dict:
    """Run (or resume) the grid; returns the results dict (also written to ``output``)."""
    from refdem.studies.harness import machine_info, source_info
    meta = {"machine": machine_info(), "git": source_info(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    store = Store(output, s, meta)
    t_start = time.perf_counter()
    total = len(s["scales"]) * (len(INTEGRATOR_NAMES) * 2 * len(s["steps_per_contact"]) + 2
                                + sum(len(v) for v in s["rms_steps_per_contact"].values()))
    done = [0]

    def cell(k, fn, describe):
        done[0] += 1
        if store.has(k):
            return store.get(k)
        t0 = time.perf_counter()
        rec = fn()
        rec["cell_wall_s"] = time.perf_counter() - t0
        store.put(k, rec)
        log(f"[{done[0]}/{total}] {k}: {describe(rec)} ({rec['cell_wall_s']:.1f} s; "
            f"study {time.perf_counter() - t_start:.0f} s)")
        return rec

    def status_or(fmt):
        """describe(rec): fmt(rec) for a finished cell, refdem's message for a stopped one."""
        return lambda rec: fmt(rec) if rec["status"] == "ok" else f"UNSTABLE: {rec['message'][:160]}"

    for scale in s["scales"]:
        lab = scale_label(scale)
        t_c = contact_time_of(damper_config(s, scale))
        log(f"stiffness {lab}: t_c = {t_c:.4g} s; settling {len(s['seeds'])} beds")
        beds = None

        def get_beds():
            nonlocal beds
            if beds is None:
                beds = settled_beds(s, scale, s["seeds"])
            return beds

        def seed0_bed():
            b = get_beds()
            sel = b.system == 0
            return b.replace(pos=b.pos[sel], vel=b.vel[sel], omega=b.omega[sel], x=b.x[:1],
                             v=b.v[:1], system=b.system[sel], group=b.group[sel])

        for integ in INTEGRATOR_NAMES:
            for spc in s["steps_per_contact"]:
                cfg = damper_config(s, scale, integ, spc)
                cell(key("impact", scale, integ, spc),
                     lambda: {**impact_restitution(cfg, s["impact_phases"]), "dt": cfg.time_step(),
                              "steps_per_contact": spc},
                     status_or(lambda r: f"restitution error {r['error_mean']:.3g} (max "
                                         f"{r['error_max']:.3g})"))
        shaken = None
        for integ in INTEGRATOR_NAMES:
            for spc in s["steps_per_contact"]:
                k = key("energy", scale, integ, spc)
                if not store.has(k) and shaken is None:
                    log(f"  shaking the seed-0 bed for {s['warm_duration']} s")
                    shaken = shaken_bed(s, scale, seed0_bed())
                cell(k, lambda: {**energy_cell(s, scale, integ, spc, shaken),
                                 "steps_per_contact": spc},
                     status_or(lambda r: f"residual {r['relative_residual']:.3g}, "
                                         f"{1e3 * r['wall_per_step_s']:.3f} ms/step"))
        k = key("timing", scale)
        if not store.has(k) and shaken is None:
            log(f"  shaking the seed-0 bed for {s['warm_duration']} s")
            shaken = shaken_bed(s, scale, seed0_bed())
        cell(k, lambda: timing_cell(s, scale, shaken),
             lambda r: ", ".join(f"{n} {1e3 * v['wall_per_step_s']:.3f} ms/step (x{v['ratio_to_vv']:.2f})"
                                 for n, v in r["integrators"].items()))
        cell(key("reference", scale), lambda: reference_cell(s, scale, get_beds()),
             status_or(lambda r: f"rms {1e3 * r['seed_mean']:.4g} mm +- {1e3 * r['seed_std']:.2g} "
                                 f"(seeds {[round(1e3 * v, 4) for v in r['rms_x']]})"))
        for integ in INTEGRATOR_NAMES:
            for spc in s["rms_steps_per_contact"][integ]:
                cell(key("rms", scale, integ, spc),
                     lambda: {**rms_cell(s, scale, integ, spc, seed0_bed()), "steps_per_contact": spc},
                     status_or(lambda r: f"rms {1e3 * r['rms_x']:.4g} mm, "
                                         f"{r['wall_time_s']:.1f} s wall"))
    store.data["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    store.data["summary"] = summarise(store.data)
    store.save()
    log(f"study done in {time.perf_counter() - t_start:.0f} s")
    return store.data


# ---------------------------------------------------------------------------
# Summary, report, plots
# ---------------------------------------------------------------------------

def summarise(data: dict) -> dict:
    """Per stiffness and integrator, rows over steps per contact: every error and cost."""
    s = data["settings"]
    cells = data["cells"]
    def ok(rec):
        return rec if rec and rec.get("status") == "ok" else None
    paper_ref = ok(cells.get(key("reference", 1.0))) if 1.0 in s["scales"] else None
    default = {}
    out = {}
    for scale in s["scales"]:
        lab = scale_label(scale)
        ref_rec = cells.get(key("reference", scale))
        ref = ok(ref_rec)
        vv_default = cells.get(key("energy", scale, "velocity_verlet", 50))
        default[lab] = vv_default["wall_per_step_s"] if vv_default and vv_default["status"] == "ok" else None
        timing = cells.get(key("timing", scale))
        rows = []
        for integ in INTEGRATOR_NAMES:
            for spc in s["steps_per_contact"]:
                imp = cells.get(key("impact", scale, integ, spc)) or {}
                en = cells.get(key("energy", scale, integ, spc)) or {}
                rm = cells.get(key("rms", scale, integ, spc))
                vv = cells.get(key("energy", scale, "velocity_verlet", spc)) or {}
                row = {"integrator": integ, "steps_per_contact": spc, "dt": en.get("dt", imp.get("dt")),
                       "impact_error": imp.get("error_mean") if imp.get("status") == "ok" else None,
                       "impact_status": imp.get("status"),
                       "energy_residual": en.get("relative_residual") if en.get("status") == "ok" else None,
                       "energy_status": en.get("status"), "energy_message": en.get("message"),
                       "wall_per_step_s": en.get("wall_per_step_s"),
                       "wall_per_simulated_s": en.get("wall_per_simulated_s")}
                if row["wall_per_step_s"] and vv.get("status") == "ok":
                    row["wall_ratio_to_vv_same_dt"] = row["wall_per_step_s"] / vv["wall_per_step_s"]
                if row["wall_per_simulated_s"] and default[lab]:
                    vv_dt = cells[key("energy", scale, "velocity_verlet", 50)]["dt"]
                    row["wall_ratio_to_default"] = row["wall_per_simulated_s"] / (default[lab] / vv_dt)
                if timing and row["dt"]:
                    # the interleaved timing: the cost the plots and ratios use
                    tm = timing["integrators"][integ]
                    row["cell_wall_per_step_s"] = row["wall_per_step_s"]
                    row["wall_per_step_s"] = tm["wall_per_step_s"]
                    row["wall_per_simulated_s"] = tm["wall_per_step_s"] / row["dt"]
                    vv_tm = timing["integrators"]["velocity_verlet"]["wall_per_step_s"]
                    vv_dt = (cells.get(key("energy", scale, "velocity_verlet", 50)) or {}).get("dt")
                    row["wall_ratio_to_vv_same_dt"] = tm["ratio_to_vv"]
                    if vv_dt:
                        row["wall_ratio_to_default"] = row["wall_per_simulated_s"] / (vv_tm / vv_dt)
                if rm is not None:
                    row["rms_status"] = rm["status"]
                    row["rms_message"] = rm.get("message")
                    if rm["status"] == "ok":
                        row["rms_x"] = rm["rms_x"]
                        row["rms_x_stderr"] = rm["rms_x_stderr"]
                        row["rms_wall_time_s"] = rm["wall_time_s"]
                        if ref:
                            row["rms_error"] = abs(rm["rms_x"] - ref["rms_x"][0]) / ref["rms_x"][0]
                        if paper_ref:
                            row["rms_error_vs_paper_K"] = (abs(rm["rms_x"] - paper_ref["rms_x"][0])
                                                           / paper_ref["rms_x"][0])
                rows.append(row)
        entry = {"rows": rows}
        if ref_rec and not ref:
            entry["reference_stopped"] = ref_rec.get("message")
        if timing:
            entry["timing"] = {n: {k: v[k] for k in ("wall_per_step_s", "wall_per_step_min_s",
                                                      "wall_per_step_max_s", "ratio_to_vv")}
                               for n, v in timing["integrators"].items()}
        if ref:
            entry["reference"] = {k: ref[k] for k in ("rms_x", "seed_mean", "seed_std",
                                                      "relative_seed_std", "dt", "steps_per_contact",
                                                      "wall_time_s")}
            if paper_ref:
                entry["reference"]["error_vs_paper_K"] = (abs(ref["rms_x"][0] - paper_ref["rms_x"][0])
                                                          / paper_ref["rms_x"][0])
        out[lab] = entry
    return out


def _fmt(x, spec=".2g"):
    return "-" if x is None else format(x, spec)


def report(data: dict) -> str:
    """Markdown tables of the summary, one per stiffness."""
    summ = data.get("summary") or summarise(data)
    lines = []
    for lab, entry in summ.items():
        ref = entry.get("reference")
        if entry.get("reference_stopped"):
            lines.append(f"**{lab}**: reference run stopped: {entry['reference_stopped']}")
        lines.append(f"**{lab}**" + (f": reference rms {1e3 * ref['seed_mean']:.4g} mm over seeds "
                                      f"{[round(1e3 * v, 4) for v in ref['rms_x']]}, seed-to-seed "
                                      f"std {100 * ref['relative_seed_std']:.2g} %"
                                      + (f"; seed 0 differs from the paper's K by "
                                         f"{100 * ref['error_vs_paper_K']:.2g} %"
                                         if ref.get("error_vs_paper_K") else "")
                                      if ref else ""))
        tm = entry.get("timing")
        if tm:
            lines.append("")
            lines.append(f"Cost per step (interleaved blocks at t_c/{TIMING_STEPS_PER_CONTACT}, median, "
                         "ratio to velocity Verlet): " + "; ".join(
                             f"{n} {1e3 * v['wall_per_step_s']:.3f} ms (x{v['ratio_to_vv']:.2f})"
                             for n, v in tm.items()))
        lines.append("")
        lines.append("| integrator | t_c/dt | restitution error | energy residual | ms/step | "
                     "wall s per simulated s | x VV same dt | x default | rms error | "
                     "rms error vs paper's K |")
        lines.append("|" + "---|" * 10)
        for r in entry["rows"]:
            en = r["energy_residual"]
            en_txt = _fmt(en) if r["energy_status"] == "ok" else "unstable/stopped"
            rms_txt = "-" if "rms_status" not in r else (
                _fmt(r.get("rms_error")) if r["rms_status"] == "ok" else "unstable/stopped")
            rms_paper = "-" if r.get("rms_status") != "ok" else _fmt(r.get("rms_error_vs_paper_K"))
            lines.append(
                f"| {r['integrator']} | {r['steps_per_contact']} | "
                f"{_fmt(r['impact_error']) if r['impact_status'] == 'ok' else 'unstable'} | {en_txt} | "
                f"{_fmt(r['wall_per_step_s'] and 1e3 * r['wall_per_step_s'], '.3f')} | "
                f"{_fmt(r['wall_per_simulated_s'], '.3g')} | "
                f"{_fmt(r.get('wall_ratio_to_vv_same_dt'), '.2f')} | "
                f"{_fmt(r.get('wall_ratio_to_default'), '.3g')} | {rms_txt} | {rms_paper} |")
        lines.append("")
    stopped = [(lab, r) for lab, e in summ.items() for r in e["rows"]
               if r["energy_status"] not in ("ok", None) or r.get("rms_status") not in ("ok", None)]
    if stopped:
        lines.append("Stopped runs (refdem's message):")
        lines.append("")
        for lab, r in stopped:
            msg = r.get("energy_message") or r.get("rms_message")
            lines.append(f"* {lab}, {r['integrator']}, t_c/{r['steps_per_contact']}: {msg}")
    return "\n".join(lines)


QUANTITIES = (("impact_error", "restitution error |e - e_exact|/e"),
              ("energy_residual", "energy residual / energy exchanged"),
              ("rms_error", "rms error vs VV finest dt, same K"),
              ("rms_error_vs_paper_K", "rms error vs VV finest dt, paper's K"))


def plot(data: dict, out_dir) -> list[Path]:
    """precision_work.png (error vs wall time) and precision_dt.png (error vs t_c/dt)."""
    from matplotlib.ticker import NullFormatter

    from refdem.figures.paper import _save, _subplots
    summ = data.get("summary") or summarise(data)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    labs = list(summ)
    paths = []
    for name, xkey, xlabel in (("precision_work.png", "wall_per_simulated_s",
                                "wall time per simulated second (s)"),
                               ("precision_dt.png", "steps_per_contact", "steps per contact t_c/dt")):
        fig, axes = _subplots(len(QUANTITIES), len(labs), figsize=(4.2 * len(labs), 3.0 * len(QUANTITIES)),
                              squeeze=False)
        for j, lab in enumerate(labs):
            entry = summ[lab]
            ref = entry.get("reference")
            for i, (q, qlabel) in enumerate(QUANTITIES):
                ax = axes[i][j]
                for c, integ in enumerate(INTEGRATOR_NAMES):
                    rows = [r for r in entry["rows"] if r["integrator"] == integ
                            and r.get(q) is not None and r.get(xkey) is not None and r[q] > 0]
                    if not rows:
                        continue
                    xs = [r[xkey] for r in rows]
                    ys = [r[q] for r in rows]
                    ax.plot(xs, ys, "o-", color=f"C{c}", ms=4, lw=1.2, label=integ)
                    if xkey != "steps_per_contact":
                        for r, x, y in zip(rows, xs, ys):
                            ax.annotate(str(r["steps_per_contact"]), (x, y), fontsize=6,
                                        xytext=(2, 2), textcoords="offset points", color=f"C{c}")
                    bad = [r for r in entry["rows"] if r["integrator"] == integ and r.get(xkey)
                           and ((q == "energy_residual" and r["energy_status"] != "ok")
                                or (q.startswith("rms") and r.get("rms_status") not in (None, "ok")))]
                    for r in bad:
                        ax.axvline(r[xkey], color=f"C{c}", ls=":", lw=0.8)
                if q.startswith("rms") and ref:
                    ax.axhline(ref["relative_seed_std"], color="k", ls="--", lw=1,
                               label="seed-to-seed std")
                    if q == "rms_error_vs_paper_K" and ref.get("error_vs_paper_K"):
                        ax.axhline(ref["error_vs_paper_K"], color="grey", ls="-.", lw=1,
                                   label="reference vs paper's K")
                if not ax.has_data():
                    ax.text(0.5, 0.5, "no finished run (see the table)", ha="center", va="center",
                            transform=ax.transAxes, fontsize=8)
                ax.set_xscale("log")
                ax.set_yscale("log")
                for axis in (ax.xaxis, ax.yaxis):
                    axis.set_minor_formatter(NullFormatter())
                ax.grid(alpha=0.3, which="both")
                ax.set_title(f"{lab}: {qlabel}", fontsize=8)
                if i == len(QUANTITIES) - 1:
                    ax.set_xlabel(xlabel, fontsize=8)
                ax.tick_params(labelsize=7)
                if j == 0 and i in (0, 2):
                    ax.legend(fontsize=6)
        path = out_dir / name
        _save(fig, path)
        paths.append(path)
    return paths


#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = ("Speed against error: integrator x time step x stiffness (restitution, energy "
               "residual, steady rms, wall time).")
#: The study writes its --output file itself, after every cell (refdem.studies.harness).
WRITES_OUTPUT = False


def add_arguments(p) -> None:
    """The options of ``refdem bench precision``."""
    p.add_argument("--quick", action="store_true",
                   help="K/100 only, 4 time steps, 12 grains, 0.08 s runs, 2 seeds (under a minute)")
    p.add_argument("--output", metavar="F.json", help="results JSON (written after every cell; "
                   "a rerun with the same settings resumes it)")
    p.add_argument("--plots", metavar="DIR", help="write precision_work.png and precision_dt.png here")
    p.add_argument("--slip-ramp-factor", type=float, metavar="B",
                   help="contacts.slip_ramp_factor of every cell (default: the model's, 4); "
                        "Gear's friction ramp chatters in packed beds unless B > X_max / 0.3 "
                        "(docs/theory.md, \"The other integrators\")")


def settings_from(args) -> dict:
    """The study's settings (a copy of QUICK or FULL) with --slip-ramp-factor, checked."""
    s = json.loads(json.dumps(QUICK if args.quick else FULL))
    if args.slip_ramp_factor is not None:
        if not args.slip_ramp_factor > 1.0:
            raise ValueError(f"--slip-ramp-factor = {args.slip_ramp_factor:g} is out of range: "
                             "a ramp factor must be > 1")
        s["slip_ramp_factor"] = float(args.slip_ramp_factor)
    return s


def run(args) -> dict:
    """The study of the parsed options (:func:`run_study`; its JSON written as it goes)."""
    return run_study(settings_from(args), args.output)


def after(args, data) -> None:
    """``--plots DIR``: the figures of the result (:func:`plot`)."""
    if args.plots:
        for path in plot(data, args.plots):
            _log(f"wrote {path}")


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.precision`` (``refdem bench precision``):
    refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
