"""``refdem bench stepped``: shorter transients from a stepped-sine start, measured.

A sweep point started from rest (the settled bed at rest, the primary at rest at
x = 0) spends its first seconds on the transient of the primary system and of the
bed. An experimenter's stepped-sine test does not start each frequency from rest:
it changes the frequency of a running shaker, so that each point starts from the
steady state of its neighbour. This study measures what that saves and whether it
changes the answer. For one case (default: saeki2005 with 3 cavities, lambda =
0.098, R = H = 0.03 m, a = 1 mm, resonance near 7.8 Hz) and a list of frequencies
(default 7.4, 7.6, 7.8, 8.0, 8.2 Hz), every run with numerics.duration = "auto"
(run until the stationarity test of refdem.run.analysis accepts the window and the
rms's relative error is at most rms_target, or until max_duration), it runs

* **rest**: every frequency from rest (independent; each its own simulate_batch call,
  saved at once with its final state, so that an interrupt loses one run at most);
* **up**: the lowest frequency from rest (the rest run itself: a batch gives each
  system what it gives alone), each next one from the final state of the one
  below it (:func:`continue_from`);
* **down**: the same from the highest frequency downwards.

and reports, per frequency and start, the transient (the start of the steady
window, measured from the run's first record), the time run until the run stopped
(steady, or max_duration) and the rms of x with its error (one run's error: the
per-period fluctuation with its autocorrelation); the time a stepped start saves
against rest; z = (rms_stepped - rms_rest) / sqrt(e_stepped^2 + e_rest^2) (the
steady rms should not depend on the start: |z| < 2); and z of up against down at
each frequency, the hysteresis an experimenter would want to know about in a
nonlinear system. The caveat of that last one: a run's error is that of one bed;
another bed (packing seed) differs by about 0.6 % of the rms (SEED_SCATTER,
measured by refdem bench stationarity on 16 s runs), which a run's own error does
not contain, so a z of a few units that this scatter explains is not evidence of
hysteresis, and the verdict says so.

**The continued state** (:func:`continue_from`): positions, velocities and spins of
the grains and x, v of the primary are kept as they are; the time is shifted so
that the support's phase is continuous, 2 pi f_new t0 = 2 pi f_old t_old (mod 2
pi), so u(t0) at the new frequency is u at the old end. t0 is chosen in (-P_new,
0] (P_new = 1 / f_new): the new run's records start less than a period before
t = 0, the analysis counts whole periods from t = 0 and so drops that first
fraction of a period instead of treating it as a whole period (a start in [0,
P_new) would leave a part-period first "period" in the per-period mean squares,
biasing the rms by up to ~1 / n_periods of its square exactly in the runs whose
window starts at once). Times reported are measured from the run's first record
(the transient is steady_start - t0, the time run t[-1] - t0), so the fraction
dropped counts as time spent. The support velocity du/dt = -a w sin(w t) jumps at
the switch by -a (w_new - w_old) sin(phase): at most a 2 pi |f_new - f_old| (1.3
mm/s for a 0.2 Hz step at a = 1 mm, 2.6 % of the support's velocity amplitude),
felt only through the primary damper c (x' - u'); the support's acceleration jumps
by the ratio (f_new / f_old)^2. In the prescribed model the cavity is put on the
new trajectory (x = u, v = du/dt at t0). An integrator's private history (Gear's)
is dropped: it restarts from the forces, as for any state built afresh.

Each run is saved as it finishes (SimulationResult.save) with its final state (an
.npz of the State arrays, :func:`save_state`) under ``--out``; a rerun with the same
settings loads what is there and runs only what is missing (a chain continues from
its last saved state), so an interrupted study resumes without repeating a run.

Command line: ``refdem bench stepped [--backend fast] [--frequencies F ...]
[--max-duration S] [--rms-target R] [--seed N] [--out DIR] [--output FILE.json]
[--quick]``. ``--quick`` (a smoke test: 16 grains per cavity of R = 12 mm, contacts
100 times softer, 10 steps per contact, 3 frequencies, 1 s at most per run) checks
the pipeline, not the numbers.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from refdem.run.analysis import SEED_SCATTER
from refdem.studies import harness
from refdem.studies.harness import machine_info, merge_settings, source_info, source_text

DEFAULTS = dict(backend="fast", frequencies=[7.4, 7.6, 7.8, 8.0, 8.2], max_duration=12.0,
                rms_target=0.01, seed=0, out="refdem-stepped", case="default")
QUICK = dict(backend="fast", frequencies=[7.6, 7.8, 8.0], max_duration=0.5, rms_target=0.01,
             seed=0, out="refdem-stepped-quick", case="quick")
#: The chains: the order of the frequencies each one runs in (rest: all at once).
STARTS = ("rest", "up", "down")
#: |z| of a difference beyond which it is reported as such (with the runs' own errors,
#: and again with the between-seed scatter of one run added to each: z_seed_score).
Z_REPORTED = 2.0
STATE_FORMAT = "refdem-stepped-state-1"


# --- the continued state ------------------------------------------------------------------

def continue_from(state, config, previous=None):
    """The final state of one run prepared as the initial state of a run of ``config``.

    ``state``: a refdem.model.state.State (then ``previous``, the DamperConfig it was
    run with, is needed for its frequency) or a SimulationResult (its final_state and
    config). Returns a State with t = t0 in (-P_new, 0] such that 2 pi f_new t0 = 2 pi
    f_old t_old (mod 2 pi): the support u = a cos(2 pi f t) (or sin) is continuous;
    pos, vel, omega, x, v, system and group as they are (the prescribed model's cavity
    put on the new trajectory: x = u, v = du/dt); the integrator's private history
    dropped. See the module docstring for why t0 <= 0 and for the jump in du/dt.
    """
    from refdem.model.state import State
    if not isinstance(state, State):          # a SimulationResult
        previous = state.config if previous is None else previous
        state = state.final_state
        if state is None:
            raise ValueError("continue_from: the result has no final_state (a loaded result "
                             "does not keep it: use load_state on its saved state)")
    if previous is None:
        raise ValueError("continue_from: the previous run's config is needed for its frequency")
    a_old, a_new = previous.excitation, config.excitation
    if (a_old.amplitude, a_old.phase) != (a_new.amplitude, a_new.phase):
        raise ValueError(f"continue_from: the support's amplitude and phase must be the same "
                         f"(got a = {a_old.amplitude:g} m {a_old.phase} -> {a_new.amplitude:g} m "
                         f"{a_new.phase}): only the frequency steps")
    w_old = 2.0 * math.pi * a_old.frequency
    w_new = 2.0 * math.pi * a_new.frequency
    phase = math.fmod(w_old * float(state.t), 2.0 * math.pi)
    if phase < 0.0:
        phase += 2.0 * math.pi
    t0 = (phase - 2.0 * math.pi) / w_new if phase > 0.0 else 0.0   # in (-P_new, 0]
    new = state.replace(t=t0, pos=state.pos.copy(), vel=state.vel.copy(),
                        omega=state.omega.copy(), x=state.x.copy(), v=state.v.copy(),
                        integrator_state=None)
    if config.numerics.model == "prescribed":
        u, du = support(config, t0)
        new = new.replace(x=np.full_like(new.x, u), v=np.full_like(new.v, du))
    return new


def support(config, t):
    """(u, du/dt) of ``config``'s support at time t (s), as refdem.model.scene.Scene.support."""
    ex = config.excitation
    w = 2.0 * math.pi * ex.frequency
    if ex.phase == "sin":
        return ex.amplitude * math.sin(w * t), ex.amplitude * w * math.cos(w * t)
    return ex.amplitude * math.cos(w * t), -ex.amplitude * w * math.sin(w * t)


_STATE_ARRAYS = ("pos", "vel", "omega", "x", "v", "system", "group")


def save_state(path, state, config, backend_label="") -> Path:
    """Write a State (its arrays and t) as .npz, atomically, with the config it ends."""
    from refdem.run.files import atomic_write
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    meta = {"format": STATE_FORMAT, "t": float(state.t), "config": config.to_dict(),
            "backend": backend_label}
    arrays = {k: np.asarray(getattr(state, k)) for k in _STATE_ARRAYS}
    text = np.array(json.dumps(meta))
    return atomic_write(path, lambda fh: np.savez(fh, meta=text, **arrays))


def load_state(path):
    """(State, meta dict) of a :func:`save_state` file."""
    from refdem.model.params import DamperConfig
    from refdem.model.state import State
    with np.load(path, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != STATE_FORMAT:
            raise ValueError(f"{path}: not a {STATE_FORMAT} file")
        arrays = {k: data[k] for k in _STATE_ARRAYS}
    meta["config"] = DamperConfig.from_dict(meta["config"], stored_result=True)
    return State(t=meta["t"], **arrays), meta


# --- the study ----------------------------------------------------------------------------

def case_config(settings, frequency):
    """The DamperConfig of one run of the study's case at ``frequency`` (Hz)."""
    kw = dict(frequency=float(frequency), duration="auto",
              max_duration=float(settings["max_duration"]),
              rms_target=float(settings["rms_target"]), seed=int(settings["seed"]))
    if settings["case"] == "quick":   # the small soft bed
        return harness.damper_config("soft16", **kw)
    return harness.damper_config(n_cavities=3, mass_ratio=0.098, radius=0.03, height=0.03, **kw)


def _name(f) -> str:
    return f"f{float(f):g}Hz"


class Store:
    """The runs of one study under DIR: DIR/START/fF.npz (SimulationResult) and
    DIR/START/fF.state.npz (its final state). A result counts as done only with its
    state beside it and when its config and backend are the ones asked for."""

    def __init__(self, out, backend_label):
        self.out, self.backend = Path(out), backend_label

    def paths(self, start, f):
        d = self.out / start
        return d / f"{_name(f)}.npz", d / f"{_name(f)}.state.npz"

    def load(self, start, f, config):
        """(result with its final_state, or None if not (validly) saved)."""
        from refdem.run.results import SimulationResult
        res_path, st_path = self.paths(start, f)
        if not (res_path.exists() and st_path.exists()):
            return None
        res = SimulationResult.load(res_path)
        state, meta = load_state(st_path)
        if res.config != config or meta["config"] != config or res.backend != self.backend:
            raise ValueError(f"{res_path} is a run of other settings (config or backend "
                             f"{res.backend}): use another --out or delete {self.out}")
        res.final_state = state
        return res

    def save(self, start, f, res):
        res_path, st_path = self.paths(start, f)
        res_path.parent.mkdir(parents=True, exist_ok=True)
        save_state(st_path, res.final_state, res.config, res.backend)   # the state first:
        res.save(res_path)                                              # the result marks done


def run_record(res, origin) -> dict:
    """One run's numbers (times from its first record t[0])."""
    t0 = float(res.t[0])
    return {"from": origin, "start_time_s": t0,
            "transient_s": float(res.steady_start) - t0,
            "time_run_s": float(res.t[-1]) - t0,
            "stop_reason": res.stop_reason, "settled": res.settled,
            "steady_reason": res.steady_reason,
            "rms_x": float(res.rms_x), "rms_x_stderr": float(res.rms_x_stderr),
            "wall_time_s": float(res.wall_time)}


def z_score(a, b) -> float:
    """(rms_a - rms_b) / sqrt(e_a^2 + e_b^2) of two run records (nan without errors)."""
    e = math.hypot(a["rms_x_stderr"], b["rms_x_stderr"])
    return (a["rms_x"] - b["rms_x"]) / e if e > 0 and math.isfinite(e) else float("nan")


def z_seed_score(a, b) -> float:
    """z of :func:`z_score` with each run's error combined with the between-seed scatter
    of one run, refdem.run.analysis.SEED_SCATTER x its rms (the error a one-seed point
    of a sweep carries, refdem.run.sweep): a difference that another bed would make
    as well is not evidence of hysteresis."""
    e = math.sqrt(sum(rec["rms_x_stderr"] ** 2 + (SEED_SCATTER * rec["rms_x"]) ** 2
                      for rec in (a, b)))
    return (a["rms_x"] - b["rms_x"]) / e if e > 0 and math.isfinite(e) else float("nan")


def study(settings, log, progress=True) -> dict:
    from refdem.run.backend import backend_label, resolve_backend
    from refdem.run.simulate import simulate_batch
    source = source_info()
    freqs = [float(f) for f in settings["frequencies"]]
    backend = None if settings["backend"] == "reference" else settings["backend"]
    label = backend_label(resolve_backend(backend))
    store = Store(settings["out"], label)
    configs = {f: case_config(settings, f) for f in freqs}
    runs = {s: {} for s in STARTS}            # start -> frequency -> SimulationResult
    origin = {s: {} for s in STARTS}
    walls = {s: 0.0 for s in STARTS}
    ran = {s: 0 for s in STARTS}
    def run(start, f, prev=None):
        """The run of ``start`` at f (from rest, or from the final state of the chain's
        run at ``prev``), loaded if saved, else made and saved at once."""
        res = store.load(start, f, configs[f])
        if res is None:
            if prev is None:
                log(f"{start}: {f:g} Hz from rest")
                kw = {}
            else:
                log(f"{start}: {f:g} Hz from the final state at {prev:g} Hz")
                kw = {"initial": continue_from(runs[start][prev], configs[f])}
            t_wall = time.perf_counter()
            res = simulate_batch([configs[f]], backend=backend, progress=progress,
                                 label=f"{start} {f:g} Hz: ", **kw)[0]
            walls[start] += time.perf_counter() - t_wall
            ran[start] += 1
            store.save(start, f, res)
        runs[start][f] = res
        origin[start][f] = "rest" if prev is None else f"{prev:g} Hz"

    # (a) every frequency from rest and (b) the up chain, interleaved so that each stepped
    # run can be compared as soon as it is made; then (c) the down chain. One run per
    # simulate_batch call, saved at once with its final state: an interrupted study loses
    # at most the run in progress (a batch of the runs from rest, resumed from its
    # checkpoint, would give the systems that finished before the interrupt without
    # their final state: refdem.run.simulate keeps them as result files only).
    for k, f in enumerate(freqs):
        run("rest", f)
        if k == 0:
            runs["up"][f], origin["up"][f] = runs["rest"][f], "rest"   # the chain's first point
        else:
            run("up", f, freqs[k - 1])
    down = freqs[::-1]
    runs["down"][down[0]], origin["down"][down[0]] = runs["rest"][down[0]], "rest"
    for prev, f in zip(down, down[1:]):
        run("down", f, prev)
    rows = []
    for f in freqs:
        row = {"frequency_hz": f}
        for s in STARTS:
            row[s] = run_record(runs[s][f], origin[s][f])
        rest = row["rest"]
        for s in ("up", "down"):
            stepped = row[s]["from"] != "rest"
            row[f"{s}_stepped"] = stepped
            row[f"z_{s}_rest"] = z_score(row[s], rest) if stepped else None
            row[f"saved_run_{s}_s"] = rest["time_run_s"] - row[s]["time_run_s"] if stepped else None
            row[f"saved_transient_{s}_s"] = (rest["transient_s"] - row[s]["transient_s"]
                                            if stepped else None)
        row["z_up_down"] = z_score(row["up"], row["down"])
        row["z_seed_up_down"] = z_seed_score(row["up"], row["down"])
        rows.append(row)
    totals = {s: sum(r[s]["time_run_s"] for r in rows) for s in STARTS}

    def steady(*recs):
        return all(rec["stop_reason"] == "steady" for rec in recs)

    # the verdicts compare steady runs only: the rms of a run stopped at max_duration is
    # that of a window the test refused
    vs_rest = [r[f"z_{s}_rest"] for r in rows for s in ("up", "down")
               if r[f"{s}_stepped"] and steady(r[s], r["rest"]) and math.isfinite(r[f"z_{s}_rest"])]
    judged = [r for r in rows if steady(r["up"], r["down"]) and math.isfinite(r["z_up_down"])]
    return {"format": "refdem-bench-stepped-1", "command": "refdem bench stepped",
            "settings": settings, "backend_name": label, "machine": machine_info(),
            "git": source, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "wall_time_s": walls, "runs_made": ran, "rows": rows,
            "total_time_run_s": totals,
            "stepped_within_2_sigma_of_rest": sum(abs(z) < Z_REPORTED for z in vs_rest),
            "stepped_compared": len(vs_rest),
            "hysteresis": {
                "judged": [r["frequency_hz"] for r in judged],
                "beyond_2_errors": [r["frequency_hz"] for r in judged
                                    if abs(r["z_up_down"]) >= Z_REPORTED],
                "beyond_between_seed_scatter": [
                    r["frequency_hz"] for r in judged
                    if abs(r["z_seed_up_down"]) >= Z_REPORTED],
                "max_abs_z": max((abs(r["z_up_down"]) for r in judged), default=float("nan"))},
            "not_steady": [f"{s} {r['frequency_hz']:g} Hz" for r in rows for s in STARTS
                           if r[s]["stop_reason"] != "steady" and (s == "rest" or r[f"{s}_stepped"])]}


def _mm(v):
    return f"{1e3 * v:.3f}" if v is not None and math.isfinite(v) else "nan"


def _z(v):
    return "-" if v is None else (f"{v:+.1f}" if math.isfinite(v) else "nan")


def _s(v):
    return "-" if v is None else f"{v:+.2f}"


def report(result) -> str:
    s = result["settings"]
    lines = [f"refdem bench stepped: {len(s['frequencies'])} frequencies from rest, stepping up "
             f"and stepping down; case {s['case']}, seed {s['seed']}, backend {result['backend_name']}, "
             f"duration auto (max {s['max_duration']:g} s, rms target {s['rms_target']:g})",
             "",
             "| f (Hz) | start | from | transient (s) | time run (s) | stop | rms x (mm) "
             "| saved run (s) | saved transient (s) | z vs rest |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        for st in STARTS:
            run = r[st]
            if st != "rest" and not r[f"{st}_stepped"]:
                continue                        # the chain's first point is the rest run
            lines.append(
                f"| {r['frequency_hz']:g} | {st} | {run['from']} | {run['transient_s']:.2f} "
                f"| {run['time_run_s']:.2f} | {run['stop_reason']} "
                f"| {_mm(run['rms_x'])} +- {_mm(run['rms_x_stderr'])} "
                f"| {_s(r.get(f'saved_run_{st}_s'))} | {_s(r.get(f'saved_transient_{st}_s'))} "
                f"| {_z(r.get(f'z_{st}_rest'))} |")
    lines += ["", "| f (Hz) | rms up (mm) | rms down (mm) | z up - down | z with seed scatter |",
              "|---|---|---|---|---|"]
    for r in result["rows"]:
        lines.append(f"| {r['frequency_hz']:g} | {_mm(r['up']['rms_x'])} +- "
                     f"{_mm(r['up']['rms_x_stderr'])} | {_mm(r['down']['rms_x'])} +- "
                     f"{_mm(r['down']['rms_x_stderr'])} | {_z(r['z_up_down'])} "
                     f"| {_z(r.get('z_seed_up_down'))} |")
    tot = result["total_time_run_s"]
    lines += ["",
              "(transient: the start of the steady window from the run's first record; time run: "
              "simulated time until the run stopped; +- one run's own standard error; z in units "
              "of the combined error; a stepped run's first record is less than one period "
              "before t = 0, see the module docstring)",
              f"simulated time of the whole sweep: from rest {tot['rest']:.1f} s, stepping up "
              f"{tot['up']:.1f} s, stepping down {tot['down']:.1f} s",
              f"steady rms independent of the start: {result['stepped_within_2_sigma_of_rest']} of "
              f"{result['stepped_compared']} stepped runs within 2 combined errors of the run "
              f"from rest (the steady pairs only)"]
    h = result["hysteresis"]
    n_f = len(result["rows"])
    unjudged = n_f - len(h["judged"])
    if not h["judged"]:
        lines.append("hysteresis: not judged (at no frequency are both the up and the down run "
                     "steady)")
    elif not h["beyond_2_errors"]:
        where = "every frequency" if not unjudged else f"the {len(h['judged'])} frequencies judged"
        lines.append(f"hysteresis: none seen: up and down agree within 2 combined errors at "
                     f"{where} (largest |z| {h['max_abs_z']:.1f})")
    else:
        beyond = ", ".join(f"{f:g}" for f in h["beyond_2_errors"])
        lines.append(
            f"hysteresis: up and down differ by more than 2 combined errors at {beyond} Hz "
            f"(largest |z| {h['max_abs_z']:.1f}). Caveat: one seed is one bed, and the errors are "
            f"one run's own; another packing seed scatters by {100 * SEED_SCATTER:g} % of the rms "
            f"(refdem.run.analysis.SEED_SCATTER, measured by refdem bench stationarity), so only "
            f"a difference beyond {Z_REPORTED:g} errors with that scatter added is evidence" + (
                f": at {', '.join(f'{f:g}' for f in h['beyond_between_seed_scatter'])} "
                f"Hz, a candidate for a check over several seeds"
                if h["beyond_between_seed_scatter"] else
                f"; none is beyond that (z with the seed scatter: "
                f"{', '.join(_z(r['z_seed_up_down']) for r in result['rows'] if r['frequency_hz'] in h['judged'])}): "
                f"no evidence of hysteresis"))
    if h["judged"] and unjudged:
        lines.append(f"({unjudged} frequencies not judged: the up or the down run not steady)")
    if result["not_steady"]:
        lines.append("not steady by max_duration (their times are bounds, their rms less "
                     "certain): " + ", ".join(result["not_steady"]))
    w = result["wall_time_s"]
    lines.append("wall time of the runs made now: " + ", ".join(
        f"{k} {v:.0f} s ({result['runs_made'][k]} runs)" for k, v in w.items()))
    lines.append(source_text(result["git"]))
    return "\n".join(lines)


#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = __doc__.split("\n\n")[0].strip()


def add_arguments(p) -> None:
    """The options of ``refdem bench stepped``."""
    p.add_argument("--backend", help="who integrates the shaking (default fast; reference)")
    p.add_argument("--frequencies", type=float, nargs="+", metavar="F",
                   help=f"Hz, in increasing order (default "
                        f"{' '.join(map(str, DEFAULTS['frequencies']))})")
    p.add_argument("--max-duration", type=float, metavar="S",
                   help=f"the longest a run shakes (s; default {DEFAULTS['max_duration']:g})")
    p.add_argument("--rms-target", type=float, metavar="R",
                   help=f"relative error of the rms a run aims at (default {DEFAULTS['rms_target']:g})")
    p.add_argument("--seed", type=int, metavar="N", help="packing seed (default 0)")
    p.add_argument("--out", metavar="DIR", help=f"the runs, resumable (default {DEFAULTS['out']})")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")
    p.add_argument("--quick", action="store_true",
                   help="a smoke test: 16 grains per 12 mm cavity, soft contacts, 3 frequencies, "
                        f"{QUICK['max_duration']:g} s at most per run")


def settings_from(args) -> dict:
    s = merge_settings(args, DEFAULTS, QUICK)
    s["frequencies"] = [float(f) for f in s["frequencies"]]
    if len(s["frequencies"]) < 2:
        raise ValueError("--frequencies: need at least 2 frequencies to step")
    if any(b <= a for a, b in zip(s["frequencies"], s["frequencies"][1:])):
        raise ValueError(f"--frequencies {s['frequencies']}: must be increasing")
    case_config(s, s["frequencies"][0])     # a bad setting fails before any settling
    return s


def run(args) -> dict:
    """The study of the parsed options (:func:`study`)."""
    return study(settings_from(args), harness.log_stderr)


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.stepped`` (``refdem bench stepped``):
    refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
