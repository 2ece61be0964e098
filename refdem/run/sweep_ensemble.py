"""A sweep point's numbers and their errors (refdem.run.sweep): one run, a seed ensemble.

:func:`summarize` gives one run's steady-state numbers; :func:`ensemble_summary`
makes a point's row from its runs at several packing seeds, with the error's parts
(between seeds, within a run; "Which error a number carries" in refdem.run.sweep);
:func:`check_seeds` checks the number of seeds asked for.
"""

from __future__ import annotations

import math

import numpy as np

from refdem.model._validate import ParameterError, check_int
from refdem.run.analysis import N_BLOCKS, SEED_SCATTER, window_rms
from refdem.run.results import SimulationResult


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
