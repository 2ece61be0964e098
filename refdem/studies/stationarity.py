"""``refdem bench stationarity``: does a steady-state test accept only windows that are steady?

The data: long runs (``--duration``, default 16 s) of configurations near
and away from the primary system's resonance (:data:`CASES`), each with
several packing seeds, run on the fast backend (any backend: ``--backend``).
Each run's x(t) is kept in DIR/series/ (``CASE-seedS.npz``: t, x, u and the
configuration), independent of the analysis code, so that a changed test is
re-validated on the same runs in seconds (``--analyse-only``).

The reference value of a run is the rms of x over its last half (8-16 s by
default: five or more decay times 2M/c of the primary system after the
start) with its error from :func:`refdem.run.analysis.stationarity`'s
autocorrelation-corrected variance. For every run the study then makes the
decisions a 3 s figure run and a run-until-steady run would make:

* the envelope rule on the first 3 s (the figures' old rule): the window
  it picks and its block standard error;
* :func:`refdem.run.analysis.stationarity` on the first T seconds, T = 2, 2.5,
  ... up to half the run: the window it picks (MSER truncation) and whether
  it accepts it;

and counts, for each, the windows it accepted whose rms differs from the
long run's by more than 2 combined standard errors (a false acceptance:
the window was not steady, or its error bar was too small), and those it
rejected. docs/validation.md quotes the table this prints.

Command line: ``refdem bench stationarity [--out DIR] [--duration D]
[--seeds S ...] [--cases NAME ...] [--backend fast] [--workers N]
[--analyse-only] [--output FILE.json] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from refdem.studies import harness
from refdem.studies.harness import machine_info, source_info

#: The long-run cases: name -> saeki2005 keywords. Near resonance (the peaks of Figs. 8,
#: 12 and 13, the issue's 8.0 Hz point), on its flanks and away from it.
CASES = {
    "c3-l098-8.0": dict(n_cavities=3, mass_ratio=0.098, frequency=8.0),
    "c3-l098-7.8": dict(n_cavities=3, mass_ratio=0.098, frequency=7.8),
    "c3-l058-8.0": dict(n_cavities=3, mass_ratio=0.058, frequency=8.0),
    "c5-l058-8.0": dict(n_cavities=5, mass_ratio=0.058, frequency=8.0),
    "c5-l098-8.3": dict(n_cavities=5, mass_ratio=0.098, frequency=8.3),
    "c4-l098-7.4": dict(n_cavities=4, mass_ratio=0.098, frequency=7.4),
    "c5-l098-9.2": dict(n_cavities=5, mass_ratio=0.098, frequency=9.2),
    "c3-l098-R038-8.0": dict(n_cavities=3, mass_ratio=0.098, radius=0.038, frequency=8.0),
}
DEFAULTS = dict(out="refdem-stationarity", duration=16.0, seeds=[0, 1], cases=list(CASES),
                backend="fast", workers=None)
QUICK = dict(out="refdem-stationarity-quick", duration=1.2, seeds=[0, 1], cases=["q32"],
             backend="fast", workers=None)
#: The quick smoke case: 32 grains in a small cavity, a coarse step (seconds to settle).
QUICK_CASE = dict(n_cavities=5, per_cavity=32, radius=0.015, frequency=8.3,
                  steps_per_contact=10)


def case_config(name, seed, duration):
    """The DamperConfig of a case (:data:`CASES`, or "q32") and seed, run for ``duration`` s."""
    kw = dict(QUICK_CASE) if name == "q32" else dict(CASES[name])
    return harness.damper_config(**kw, seed=int(seed), duration=float(duration))


def series_path(out, name, seed) -> Path:
    return Path(out) / "series" / f"{name}-seed{int(seed)}.npz"


def save_series(path, result, backend_label, code) -> Path:
    """Keep a run's t, x, u and configuration (what the analysis needs), atomically."""
    from refdem.run.files import atomic_write
    meta = json.dumps({"config": result.config.to_dict(), "backend": backend_label,
                       "code": code, "dt": result.dt, "wall_time": result.wall_time,
                       "format": "refdem-series-1"})
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda fh: np.savez(fh, meta=np.array(meta), t=result.t,
                                                  x=result.x, u=result.u))


def load_series(path):
    """(meta dict, t, x, u) of a file written by :func:`save_series`."""
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != "refdem-series-1":
            raise ValueError(f"{path}: not a refdem-series-1 file")
        return meta, data["t"], data["x"], data["u"]


def run_long(settings, progress=True):
    """Run every (case, seed) whose series file is missing (a refdem.run.sweep of them, on
    ``settings['backend']``, points saved in DIR/runs as they finish) and write their series."""
    from refdem.run.backend import backend_label, resolve_backend
    from refdem.run.checkpoint import simulator_code_hash
    from refdem.run.sweep import available_cores, process_pool, sweep_points
    out = Path(settings["out"])
    todo = [(name, s) for name in settings["cases"] for s in settings["seeds"]
            if not series_path(out, name, s).exists()]
    if not todo:
        return
    points = [({"case": name, "numerics.seed": int(s)},
               case_config(name, s, settings["duration"])) for name, s in todo]
    backend = settings["backend"]
    workers = settings["workers"] or available_cores()
    executor = process_pool(workers) if workers > 1 else None
    try:
        res = sweep_points(points, out=out / "runs", executor=executor, backend=backend,
                           progress=progress)
    finally:
        if executor is not None:
            executor.shutdown()
    label = backend_label(resolve_backend(backend))
    for (name, s), result in zip(todo, res.results):
        save_series(series_path(out, name, s), result, label, simulator_code_hash())


#: The decision times (s) at which the test is tried on the start of each long run.
CHECK_TIMES = tuple(np.round(np.arange(2.0, 8.01, 0.5), 2))
#: The old figures' run length (s), on which the envelope rule is judged.
OLD_DURATION = 3.0


def _z(a, ea, b, eb):
    e = math.hypot(ea, eb)
    return (a - b) / e if e > 0 and np.isfinite(e) else float("nan")


def analyse_series(meta, t, x, check_times=CHECK_TIMES, old_duration=OLD_DURATION,
                   rms_target=None):
    """The decisions on one long run (module docstring); lengths in m, times in s."""
    from refdem.model.params import DamperConfig
    from refdem.run.analysis import (MIN_WINDOW_DECAY_TIMES, decay_time,
                                     envelope_steady_start, stationarity, steady_rms)
    cfg = DamperConfig.from_dict(meta["config"], stored_result=True)
    period = 1.0 / cfg.excitation.frequency
    T = float(t[-1])
    target = cfg.numerics.rms_target if rms_target is None else rms_target
    ref = stationarity(t, x, period, start=math.ceil(0.5 * T / period) * period)
    out = {"frequency": cfg.excitation.frequency, "duration": T,
           "reference": {"start": ref.start, "rms": ref.rms, "stderr": ref.stderr,
                         "tau": ref.tau, "steady": ref.steady, "reason": ref.reason}}
    sel = t < old_duration
    env = envelope_steady_start(t[sel], x[sel], period)
    start = env if np.isfinite(env) else math.ceil(0.5 * old_duration / period) * period
    old = steady_rms(t[sel], x[sel], period, start)
    new_on_old = stationarity(t[sel], x[sel], period, start=start,
                              min_window=MIN_WINDOW_DECAY_TIMES * decay_time(cfg))
    out["envelope"] = {"settled": bool(np.isfinite(env)), "start": start, "rms": old.rms,
                       "stderr": old.stderr, "z": _z(old.rms, old.stderr, ref.rms, ref.stderr),
                       "test_on_its_window": new_on_old.steady,
                       "test_reason": new_on_old.reason}
    checks, auto = [], None
    for tc in check_times:
        if tc > 0.5 * T:
            break
        s = t <= tc + 1e-9
        st = stationarity(t[s], x[s], period,
                          min_window=MIN_WINDOW_DECAY_TIMES * decay_time(cfg))
        z = _z(st.rms, st.stderr, ref.rms, ref.stderr)
        done = bool(st.steady and st.stderr <= target * st.rms)
        checks.append({"t": float(tc), "start": st.start, "rms": st.rms, "stderr": st.stderr,
                       "steady": st.steady, "done": done, "z": z, "reason": st.reason})
        if done and auto is None:
            auto = checks[-1]
    out["checks"] = checks
    out["auto"] = auto
    return out


def analyse(settings):
    """Every series in DIR/series analysed (:func:`analyse_series`) and the counts."""
    out = Path(settings["out"])
    runs = []
    for name in settings["cases"]:
        for s in settings["seeds"]:
            path = series_path(out, name, s)
            if not path.exists():
                continue
            meta, t, x, _ = load_series(path)
            runs.append({"case": name, "seed": int(s), "backend": meta["backend"],
                         "code": meta["code"], **analyse_series(meta, t, x)})
    if not runs:
        raise ValueError(f"no long runs in {out / 'series'}: run without --analyse-only first")
    floor = seed_scatter(runs)
    for r in runs:                  # z again with the between-seed part added to both errors
        ref = r["reference"]
        for c in r["checks"] + [r["envelope"]]:
            c["z_with_seeds"] = _z(c["rms"], math.hypot(c["stderr"], floor * c["rms"]),
                                   ref["rms"], math.hypot(ref["stderr"], floor * ref["rms"]))
    acc = [c for r in runs for c in r["checks"] if c["steady"]]
    rej = [c for r in runs for c in r["checks"] if not c["steady"]]
    false_acc = [c for c in acc if abs(c["z"]) > 2]
    false_acc_seeds = [c for c in acc if abs(c["z_with_seeds"]) > 2]
    env_bad = [r for r in runs if abs(r["envelope"]["z"]) > 2]
    autos = [r["auto"] for r in runs if r["auto"] is not None]
    summary = {
        "runs": len(runs), "decisions": len(acc) + len(rej), "accepted": len(acc),
        "false_acceptances": len(false_acc),
        "false_acceptance_rate": len(false_acc) / len(acc) if acc else float("nan"),
        "seed_scatter": floor,
        "false_acceptances_with_seeds": len(false_acc_seeds),
        "false_acceptance_rate_with_seeds": (len(false_acc_seeds) / len(acc) if acc
                                             else float("nan")),
        "envelope_off_by_more_than_2_errors_with_seeds": sum(
            abs(r["envelope"]["z_with_seeds"]) > 2 for r in runs),
        "envelope_off_by_more_than_2_errors": len(env_bad),
        "envelope_windows_the_test_rejects": sum(not r["envelope"]["test_on_its_window"]
                                                 for r in runs),
        "auto_stopped": len(autos),
        "auto_off_by_more_than_2_errors": sum(abs(a["z"]) > 2 for a in autos),
    }
    return {"runs": runs, "summary": summary}


def seed_scatter(runs) -> float:
    """The relative between-seed standard deviation of one run's long-run rms, pooled over
    the cases with two or more seeds: sqrt(mean over cases of the sample variance of
    rms / mean rms). It is what a single run's own error leaves out (another packing,
    and the bed's slow creep, give another steady rms); NaN without two seeds."""
    by_case = {}
    for r in runs:
        by_case.setdefault(r["case"], []).append(r["reference"]["rms"])
    var = [np.var(v, ddof=1) / np.mean(v) ** 2 for v in by_case.values() if len(v) >= 2]
    return float(math.sqrt(np.mean(var))) if var else float("nan")


def report(result) -> str:
    """A markdown table per run, then the counts."""
    lines = ["| case | seed | long run: rms (mm), window | envelope, 3 s: rms (mm), z; the test "
             "on its window | run until steady: stopped at (s), rms (mm), z | accepted "
             "windows: false / all |", "|---|---|---|---|---|---|"]
    for r in result["runs"]:
        ref, env, auto = r["reference"], r["envelope"], r["auto"]
        acc = [c for c in r["checks"] if c["steady"]]
        bad = sum(abs(c["z"]) > 2 for c in acc)
        auto_txt = (f"{auto['t']:g}, {1e3 * auto['rms']:.2f} +- {1e3 * auto['stderr']:.2f}, "
                    f"z = {auto['z']:+.1f}" if auto else "not by 8 s")
        lines.append(
            f"| {r['case']} | {r['seed']} | {1e3 * ref['rms']:.2f} +- {1e3 * ref['stderr']:.2f}, "
            f"{ref['start']:.1f}-{r['duration']:.1f} s | {1e3 * env['rms']:.2f} +- "
            f"{1e3 * env['stderr']:.2f} from {env['start']:.2f} s, z = {env['z']:+.1f}; "
            f"{'accepts' if env['test_on_its_window'] else 'rejects'} | {auto_txt} | "
            f"{bad} / {len(acc)} |")
    s = result["summary"]
    lines += ["", f"runs {s['runs']}; decisions {s['decisions']}, accepted {s['accepted']}, "
              f"false acceptances (|z| > 2 against the long run) {s['false_acceptances']} "
              f"(rate {s['false_acceptance_rate']:.3f}); with the between-seed scatter of one run "
              f"({100 * s['seed_scatter']:.2f} %) added to the errors: "
              f"{s['false_acceptances_with_seeds']} (rate "
              f"{s['false_acceptance_rate_with_seeds']:.3f}); the envelope rule's 3 s value off by "
              f"more than 2 errors in {s['envelope_off_by_more_than_2_errors']} of {s['runs']} "
              f"runs ({s['envelope_off_by_more_than_2_errors_with_seeds']} with the seed scatter), "
              f"its window rejected by the test in "
              f"{s['envelope_windows_the_test_rejects']}; run until steady stopped by 8 s in "
              f"{s['auto_stopped']} runs, off by more than 2 errors in "
              f"{s['auto_off_by_more_than_2_errors']}"]
    return "\n".join(lines)


#: The parser's description and its layout (refdem.studies.harness.study_parser).
DESCRIPTION = __doc__.split("\n\n")[0]
FORMATTER = argparse.RawDescriptionHelpFormatter


def add_arguments(p) -> None:
    """The options of ``refdem bench stationarity``."""
    p.add_argument("--out", metavar="DIR", help=f"long runs' directory (default {DEFAULTS['out']})")
    p.add_argument("--duration", type=float, help="length of each long run (s, default 16)")
    p.add_argument("--seeds", type=int, nargs="+", help="packing seeds (default 0 1)")
    p.add_argument("--cases", nargs="+", choices=list(CASES), metavar="NAME",
                   help=f"cases (default all: {', '.join(CASES)})")
    p.add_argument("--backend", help="backend of the long runs (default fast)")
    p.add_argument("--workers", type=int, help="worker processes (default: the cores)")
    p.add_argument("--analyse-only", action="store_true",
                   help="analyse the runs in DIR/series, run nothing")
    p.add_argument("--quick", action="store_true", help="a smoke test: a 32-grain bed, 1.2 s")
    p.add_argument("--output", metavar="FILE.json", help="write the analysis as JSON")


def run(args):
    settings = dict(QUICK if args.quick else DEFAULTS)
    for key in ("out", "duration", "seeds", "cases", "backend", "workers"):
        if getattr(args, key) is not None:
            settings[key] = getattr(args, key)
    if settings["duration"] <= 0:
        raise ValueError(f"--duration = {settings['duration']!r} is out of range: must be > 0 (s)")
    if not args.analyse_only:
        run_long(settings)
    result = analyse(settings)
    result.update(settings=settings, machine=machine_info(), source=source_info())
    return result


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.stationarity`` (``refdem bench
    stationarity``): refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
