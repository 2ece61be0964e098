"""``refdem bench agreement``: does a backend give the reference's statistics on long runs?

The bed is chaotic: two correct float64 codes that differ only in the order
of their floating-point sums follow the same trajectory for a few
milliseconds and then decorrelate, so a long run can only be compared in
its statistics. This study runs the Fig. 6 case (saeki2005: 5 cavities,
lambda = 0.098, R = H = 0.03 m, a = 1 mm) at several frequencies (default
7.0, 8.3 and 9.6 Hz) and packing seeds with the reference and with another
backend (default ``fast``), each point a refdem.run.sweep point (batched,
saved as it finishes, resumed when the study is run again with the same
``--out``), and reports per frequency:

* each backend's mean steady rms of x over the seeds and its standard error
  from the between-seed scatter (which contains each run's own block
  error), and z = (mean_b - mean_ref) / sqrt(se_b^2 + se_ref^2): the
  difference in units of the combined statistical error (|z| < 2 at the
  95 % level if the backends agree);
* the energy ledger's relative residual of every run (both backends close
  the balance to the integrator's accuracy, so the two should be alike);
* the first records of each seed, which start from the same settled bed:
  the largest |x_b - x_ref| / max |x_ref| over the first 1 ms and the time
  at which it first exceeds 1e-6 (the decorrelation).

Command line: ``refdem bench agreement [--backend fast] [--frequencies F ...]
[--seeds S ...] [--duration D] [--workers N] [--out DIR] [--output FILE.json]
[--quick]``. ``--quick`` (a smoke test: 2 seeds, 0.2 s runs of a 32-grain
filling) checks the pipeline, not the agreement.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

from refdem.studies import harness
from refdem.studies.harness import machine_info, merge_settings, source_info

DEFAULTS = dict(backend="fast", frequencies=[7.0, 8.3, 9.6], seeds=[0, 1, 2, 3], duration=None,
                per_cavity=None, workers=None, out="refdem-agreement")
QUICK = dict(backend="fast", frequencies=[8.3], seeds=[0, 1], duration=0.2, per_cavity=32,
             workers=None, out="refdem-agreement-quick")
#: |x_b - x_ref| / max |x_ref| above which two runs of one seed count as decorrelated.
DECORRELATED = 1e-6


def configs(settings):
    """The points: (changes, DamperConfig) for every frequency and seed."""
    kw = {}
    if settings["duration"] is not None:
        kw["duration"] = float(settings["duration"])
    if settings["per_cavity"] is not None:
        kw["per_cavity"] = int(settings["per_cavity"])
    return [({"excitation.frequency": float(f), "numerics.seed": int(s)},
             harness.damper_config(frequency=float(f), seed=int(s), **kw))
            for f in settings["frequencies"] for s in settings["seeds"]]


def _executor(workers, n_points):
    """A pool of refdem.run.sweep.process_pool (its workers stop with their parent), or None."""
    from refdem.run.sweep import available_cores, process_pool     # the CLI's default too
    n = available_cores() if workers is None else int(workers)
    n = min(n, n_points)
    return process_pool(n) if n > 1 else None


def mean_and_error(values):
    """Mean, standard error of the mean from the scatter (nan for one value), scatter."""
    v = np.asarray(values, float)
    if len(v) < 2:
        return float(v.mean()), float("nan"), float("nan")
    sd = float(np.std(v, ddof=1))
    return float(v.mean()), sd / math.sqrt(len(v)), sd


def first_records(ref, other, window=1e-3):
    """(largest relative |x difference| over the first ``window`` s, time of the first
    record where it exceeds DECORRELATED (nan: never within the run))."""
    n = min(len(ref.x), len(other.x))
    scale = float(np.max(np.abs(ref.x[:n]))) or 1.0
    diff = np.abs(other.x[:n] - ref.x[:n]) / scale
    early = ref.t[:n] <= window
    over = np.flatnonzero(diff > DECORRELATED)
    return (float(np.max(diff[early], initial=0.0)),
            float(ref.t[over[0]]) if len(over) else float("nan"))


def study(settings, log) -> dict:
    from refdem.run.backend import backend_label, resolve_backend
    from refdem.run.sweep import sweep_points
    source = source_info()           # the code the run starts with, not what HEAD is at its end
    points = configs(settings)
    backends = ["reference", settings["backend"]]
    runs, walls = {}, {}
    out = Path(settings["out"])
    for name in backends[::-1]:          # the fast one first: its numbers come early
        log(f"{name}: {len(points)} points ({len(settings['frequencies'])} frequencies x "
            f"{len(settings['seeds'])} seeds)")
        t0 = time.perf_counter()
        executor = _executor(settings["workers"], len(points))
        try:
            res = sweep_points(points, out=out / name, executor=executor,
                               backend=None if name == "reference" else name, progress=True)
        finally:
            if executor is not None:
                executor.shutdown()
        walls[name] = time.perf_counter() - t0
        runs[name] = res.results
    label = backend_label(resolve_backend(settings["backend"]))
    rows = []
    for f in settings["frequencies"]:
        idx = [k for k, (ch, _) in enumerate(points) if ch["excitation.frequency"] == float(f)]
        row = {"frequency_hz": float(f)}
        for name in backends:
            vals = [runs[name][k].rms_x for k in idx]
            mean, se, sd = mean_and_error(vals)
            row[name] = {"rms_x": vals, "rms_x_stderr_block": [runs[name][k].rms_x_stderr for k in idx],
                         "mean": mean, "stderr": se, "seed_scatter": sd,
                         "relative_residual": [float(runs[name][k].ledger["relative_residual"])
                                               for k in idx],
                         "steady_start": [runs[name][k].steady_start for k in idx]}
        a, b = row["reference"], row[settings["backend"]]
        comb = math.hypot(a["stderr"], b["stderr"])
        row["difference"] = b["mean"] - a["mean"]
        row["combined_stderr"] = comb
        row["z"] = row["difference"] / comb if comb > 0 else float("nan")
        early = [first_records(runs["reference"][k], runs[settings["backend"]][k]) for k in idx]
        row["first_ms_max_relative_difference"] = [e[0] for e in early]
        row["decorrelation_time_s"] = [e[1] for e in early]
        rows.append(row)
    return {"format": "refdem-bench-agreement-1", "command": "refdem bench agreement",
            "settings": settings, "backend_name": label, "machine": machine_info(),
            "git": source, "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "wall_time_s": walls, "rows": rows,
            "all_within_2_sigma": all(abs(r["z"]) < 2.0 for r in rows if math.isfinite(r["z"]))}


def report(result) -> str:
    b = result["settings"]["backend"]
    lines = [f"refdem bench agreement: reference against {b} ({result['backend_name']}), "
             f"Fig. 6 case, seeds {result['settings']['seeds']}",
             "| f (Hz) | reference rms x (mm) | " + b + " rms x (mm) | difference (mm) | z | "
             "max residual ref / " + b + " | first 1 ms max |dx|/max|x| | decorrelated after (ms) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        ra, rb = r["reference"], r[b]
        dec = [d for d in r["decorrelation_time_s"] if math.isfinite(d)]
        lines.append(
            f"| {r['frequency_hz']:g} | {1e3 * ra['mean']:.3f} +- {1e3 * ra['stderr']:.3f} "
            f"| {1e3 * rb['mean']:.3f} +- {1e3 * rb['stderr']:.3f} | {1e3 * r['difference']:+.3f} "
            f"| {r['z']:+.2f} | {max(map(abs, ra['relative_residual'])):.1e} / "
            f"{max(map(abs, rb['relative_residual'])):.1e} "
            f"| {max(r['first_ms_max_relative_difference']):.1e} "
            f"| {(1e3 * min(dec)) if dec else float('nan'):.1f}-{(1e3 * max(dec)) if dec else float('nan'):.1f} |")
    w = result["wall_time_s"]
    lines.append("(+- the standard error of the mean over the seeds, from their scatter; z in units "
                 "of the combined error)")
    lines.append("wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in w.items())
                 + (f" (ratio {w['reference'] / w[b]:.1f})" if w.get(b) else ""))
    lines.append("agreement within 2 combined standard errors at every frequency: "
                 + ("yes" if result["all_within_2_sigma"] else "NO"))
    return "\n".join(lines)


#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = __doc__.split("\n\n")[0].strip()


def add_arguments(p) -> None:
    """The options of ``refdem bench agreement``."""
    p.add_argument("--backend", help="the backend compared with the reference (default fast)")
    p.add_argument("--frequencies", type=float, nargs="+", metavar="F",
                   help=f"Hz (default {' '.join(map(str, DEFAULTS['frequencies']))})")
    p.add_argument("--seeds", type=int, nargs="+", metavar="S",
                   help=f"packing seeds (default {' '.join(map(str, DEFAULTS['seeds']))})")
    p.add_argument("--duration", type=float, metavar="D",
                   help="run length (s; default the Fig. 6 case's)")
    p.add_argument("--per-cavity", type=int, metavar="N", help="grains per cavity instead of lambda")
    p.add_argument("--workers", type=int, metavar="N", help="processes (default one per core)")
    p.add_argument("--out", metavar="DIR", help=f"the points, resumable (default {DEFAULTS['out']})")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")
    p.add_argument("--quick", action="store_true", help="a smoke test: " + ", ".join(
        f"{k} {v}" for k, v in QUICK.items() if k in ("seeds", "duration", "per_cavity")))


def settings_from(args) -> dict:
    s = merge_settings(args, DEFAULTS, QUICK)
    if len(s["seeds"]) < 2:
        raise ValueError(f"--seeds {s['seeds']}: need at least 2 seeds for a between-seed error")
    if s["workers"] is not None and s["workers"] < 1:
        raise ValueError(f"--workers {s['workers']} is not allowed: must be >= 1")
    return s


def run(args) -> dict:
    """The study of the parsed options (:func:`study`)."""
    return study(settings_from(args), harness.log_stderr)


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.agreement`` (``refdem bench agreement``):
    refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
