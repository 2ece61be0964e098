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
from pathlib import Path

import numpy as np

from refdem.studies.speed import machine_info, source_info, study_main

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
    from refdem.model.presets import saeki2005
    kw = dict(QUICK_CASE) if name == "q32" else dict(CASES[name])
    return saeki2005(**kw, seed=int(seed), duration=float(duration))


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
