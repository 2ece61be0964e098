"""``refdem sweep``: frequency and parameter sweeps (refdem.run.sweep.sweep)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from refdem.cli.config_args import (ConfigError, add_config_args, add_dump_config_arg,
                                    build_config, check_not_swept, directory_name, dump_config,
                                    explain, parse_set, time_step_warning)
from refdem.cli.backend_args import add_backend_arg, backend_from_args, suggest_fast
from refdem.cli.parallel import add_parallel_args, check_parallel_args, run_with_pool
from refdem.run.files import check_output_dir, check_output_file

HELP = "sweeps of frequency and parameters (parallel, resumable)"

DESCRIPTION = """\
Run a sweep: the configuration of `refdem run` (same configuration options) at
every combination of the swept values. Points sharing a scene are integrated
together as batched systems. Each finished point is written at once to
DIR/points/; started again with the same command, the sweep skips what is
done (a DIR holding a different sweep is refused). Writes DIR/sweep.json (the
sweep's definition), DIR/sweep.csv, DIR/sweep.npz (with the configurations as
JSON) and DIR/sweep.png (rms of x versus frequency, with the primary system
alone). Each point's steady window is that of `refdem run` (the
stationarity test; see refdem run --help); --duration auto runs each point
until it is steady (or --max-duration), and the table says how long each ran
(duration) and why it stopped (stop_reason). It prints a row per point: the
swept values, the rms of x and of x - u (mm) with their errors, the window's
start (s) and the point's verdict (steady, NOT steady, or - where no
stationarity test applies: the prescribed model, a given numerics.transient);
sweep.csv holds every column (numbers in SI units, each named in sweep.json).

Which error a number carries: with one seed (the default) a point is one run
of one settled bed, and its rms_x_stderr is that run's standard error (the
noise of this bed's response over the steady window, with its
autocorrelation; the block standard error is the older, cruder estimate)
combined with the measured between-seed scatter of one run, 0.6 % of the
rms (SEED_SCATTER, refdem.run.analysis; refdem bench stationarity):
another packing seed settles another bed, whose steady rms differs by about
that much; such rows have error_includes_seeds = False (the seed part is an
estimate, not measured at that point). With --seeds N (N >= 2) every point
runs at numerics.seed = its seed + 0, ..., N-1 (batched together, each run
saved in DIR/points): rms_x is the mean of the N runs, rms_x_stderr the
between-seed standard error of that mean (it contains each run's own noise;
never reported below the within-run part rms_x_run_stderr, nor below 0.6 % of
the rms over sqrt(N): two or three seeds' scatter is itself uncertain), beside
rms_x_seed_sd, rms_x_seed_stderr and n_seeds (the same for rms_relative);
each run's own row is in DIR/sweep_seeds.csv."""

EPILOG = """\
examples:
  refdem sweep --quick --frequencies 7.5 8 8.5 9 --out sw
  refdem sweep --frequency-range 7 9.6 0.2 --vary cavities.radius=0.026,0.034 --workers 2
  refdem sweep --frequencies 8 8.3 --vary seed=0,1,2 --scheduler tcp://10.0.0.5:8786
  refdem sweep --quick --frequencies 7.8 8 8.2 --seeds 4 --out sw4
  refdem sweep --quick --radius 0.034 --dump-config base.json
      write the base configuration and exit (sweep it with --config base.json)

A point that stops (a guard, a bed that does not fit) is reported with its
reason; every other point is computed and saved. SIGINT or SIGTERM stops the
sweep within seconds: queued batches are cancelled, running ones save their
state in DIR/points, finished points are kept. DIR is locked while the sweep
runs (a second sweep there is refused).

exit status: 0 done, 1 a simulation stopped or the checkpoints in DIR do not
fit (the message says which), 2 bad input (or DIR in use by another refdem
process), 130 interrupted (run the same command again to resume)."""

QUICK_HELP = ("a short smoke test: every point with 40 grains per cavity and 0.3 s of shaking "
              "(still in its transient: not the paper's rms); other options override it")

DEFAULT_OUT = "refdem-sweep"


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``sweep`` to the subparsers ``sub``."""
    p = sub.add_parser("sweep", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_dump_config_arg(add_config_args(p, QUICK_HELP),
                        "the base configuration (that of every point before its swept values)")
    out = p.add_argument_group("output")
    out.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, type=directory_name,
                     help=f"output directory (default: {DEFAULT_OUT})")
    out.add_argument("--no-progress", action="store_true", help="no progress report on stderr")
    g = p.add_argument_group("sweep")
    fg = g.add_mutually_exclusive_group()
    fg.add_argument("--frequencies", type=float, nargs="+", metavar="F",
                    help="excitation frequencies (Hz; default: the configuration's one)")
    fg.add_argument("--frequency-range", type=float, nargs=3, metavar=("LO", "HI", "STEP"),
                    help="frequencies LO, LO+STEP, ..., HI (Hz)")
    g.add_argument("--vary", action="append", metavar="FIELD=V1,V2,...",
                   help="also sweep a configuration field (repeatable), e.g. "
                        "--vary cavities.radius=0.026,0.034 or --vary seed=0,1 (short names: "
                        "those of refdem.run.sweep.SHORTCUTS)")
    g.add_argument("--seeds", type=int, default=1, metavar="N",
                   help="run every point at N packing seeds (numerics.seed + 0, ..., N-1) and "
                        "report their mean and between-seed standard error (default 1: one "
                        "run, its error combined with the measured 0.6 %% between-seed "
                        "scatter); not with a swept seed")
    add_parallel_args(p)
    add_backend_arg(p)
    return p


#: Most points one refdem sweep may have (--frequency-range, --vary): a request beyond
#: it is refused before anything is allocated.
MAX_POINTS = 100_000


def parse_vary(text, base):
    """``FIELD=V1,V2,...`` -> (dotted key, [values]); FIELD may be a short name. Each value
    is parsed as --set parses one (refdem.cli.config_args.parse_set); an empty value is
    refused."""
    if "=" not in text:
        raise ConfigError(f"--vary {text!r}: expected FIELD=V1,V2,...")
    key, values = text.split("=", 1)
    from refdem.run.sweep import SHORTCUTS as SWEEP_SHORTCUTS
    key = SWEEP_SHORTCUTS.get(key.strip(), key.strip())
    parsed = []
    k = key
    for n, v in enumerate(values.split(","), 1):
        if not v.strip():
            raise ConfigError(f"--vary {text}: value {n} is empty; expected FIELD=V1,V2,...")
        try:
            k, value = parse_set(f"{key}={v.strip()}", base)
        except ConfigError as exc:
            raise ConfigError(str(exc).replace(f"--set {key}={v.strip()}", f"--vary {text}")) from None
        parsed.append(value)
    return k, parsed


def frequency_range(lo, hi, step):
    """The frequencies of --frequency-range LO HI STEP (Hz): LO, LO+STEP, ..., HI, rounded
    to 1e-10 Hz; ConfigError for a non-finite value, an empty range or more than
    :data:`MAX_POINTS` frequencies (counted before any array is made)."""
    text = f"--frequency-range {lo:g} {hi:g} {step:g}"
    if not all(math.isfinite(v) for v in (lo, hi, step)):
        raise ConfigError(f"{text}: every value must be a finite number (Hz)")
    if not (step > 0 and hi >= lo > 0):
        raise ConfigError(f"{text}: need 0 < LO <= HI and STEP > 0")
    count = math.ceil((hi - lo) / step + 0.5)         # the length of the arange below
    if count > MAX_POINTS:
        raise ConfigError(f"{text}: makes {count:.4g} frequencies, more than the {MAX_POINTS} "
                          "points a sweep may have; use a larger STEP")
    return [float(f) for f in np.round(np.arange(lo, hi + 0.5 * step, step), 10)]


def _sweep_inputs(args):
    """(config, frequencies, axes {field: values}, number of points) from the options,
    every point validated; ConfigError or ValueError otherwise (--seeds too: an int >= 1,
    and 1 when numerics.seed is swept)."""
    from refdem.run.sweep import expand
    check_parallel_args(args)
    seeds = getattr(args, "seeds", 1)
    if seeds < 1:
        raise ConfigError(f"--seeds {seeds} is not allowed: must be >= 1 (runs per point, one "
                          "per packing seed)")
    config = build_config(args)
    if args.frequency_range:
        freqs = frequency_range(*args.frequency_range)
        freq_source = "--frequency-range " + " ".join(f"{v:g}" for v in args.frequency_range)
    else:
        freqs = args.frequencies
        freq_source = "--frequencies " + " ".join(f"{v:g}" for v in freqs or [])
    axes, sources = {}, {}
    if freqs:
        sources["excitation.frequency"] = freq_source
    for text in args.vary or []:
        key, values = parse_vary(text, config)
        if key in sources:
            raise ConfigError(f"--vary {text} and {sources[key]} both sweep {key}; give its "
                              "values once")
        axes[key], sources[key] = values, f"--vary {text}"
    check_not_swept(args, config, sources)
    if seeds > 1 and len(axes.get("numerics.seed", ())) > 1:
        raise ConfigError(f"--seeds {seeds} and {sources['numerics.seed']} both vary "
                          "numerics.seed; give one (--seeds N runs each point at its seed + 0, "
                          "..., N-1)")
    n_points = math.prod(len(v) for v in axes.values()) * (len(freqs) if freqs else 1)
    if n_points * seeds > MAX_POINTS:
        runs = f" x {seeds} seeds" if seeds > 1 else ""
        raise ConfigError(f"the sweep would have {n_points} points{runs} "
                          f"({', '.join(sources.values())}), more than the {MAX_POINTS} allowed; "
                          "sweep fewer values")
    try:
        expand(config, freqs, **axes)        # validate every point before anything runs
    except ValueError as exc:
        swept = {k: (None, s) for k, s in sources.items()}
        raise ConfigError(explain(exc, swept, config)) from None
    return config, freqs, axes, n_points


def _check_outputs(out) -> None:
    """Every location refdem sweep writes, checked before anything runs (OutputError)."""
    out = check_output_dir(out, "--out")
    for name in ("sweep.json", "sweep.csv", "sweep.npz", "sweep.png", "sweep_seeds.csv"):
        check_output_file(out / name, "--out")
    check_output_dir(out / "points", "--out")


def _point_time_step_warnings(config, freqs, axes, most=3) -> None:
    """The warning of a dt above the rule's step for the swept points whose time step
    differs from the base configuration's (e.g. --vary numerics.dt=...), each once."""
    from refdem.run.sweep import expand
    base = config.time_step_check().warning()
    seen = {}
    for changes, cfg in expand(config, freqs, **axes):
        text = cfg.time_step_check().warning()
        if text and text != base and text not in seen:
            seen[text] = changes
    for k, (text, changes) in enumerate(seen.items()):
        if k == most:
            print(f"refdem sweep: warning: and {len(seen) - most} more points with a dt above "
                  "the rule's step", file=sys.stderr)
            break
        what = ", ".join(f"{key}={v}" for key, v in changes.items())
        print(f"refdem sweep: warning: point {what}: {text}", file=sys.stderr)


#: The result columns of the printed table (after the swept ones), and those printed in mm
#: as `refdem run` prints them (sweep.csv and sweep.npz keep SI: m).
PRINTED_COLUMNS = ("rms_x", "rms_x_stderr", "rms_relative", "rms_relative_stderr",
                   "steady_start")
MM_COLUMNS = ("rms_x", "rms_x_stderr", "rms_relative", "rms_relative_stderr")


def verdict(settled) -> str:
    """A point's verdict from its ``settled``: "steady", "NOT steady", or "-" (None: no
    stationarity test, the prescribed model or a given numerics.transient)."""
    return {True: "steady", False: "NOT steady"}.get(None if settled is None else bool(settled), "-")


def format_table(result) -> str:
    """The table refdem sweep prints: a row per point with the swept columns, the rms of x
    and of x - u (mm) with their errors, the window's start (s) and the point's verdict
    (:func:`verdict`); each header with its unit (refdem.run.sweep_table.sweep_units;
    none for a pure number, a name or a flag), and a note for a point NOT steady or
    not tested."""
    from refdem.run.sweep_table import SWEEP_UNITS, sweep_units
    first = result.rows[0]
    swept = [c for c in first if c != "point" and c not in SWEEP_UNITS]
    cols = swept + [c for c in PRINTED_COLUMNS if c in first]
    units = sweep_units(cols)

    def header(c):
        unit = "mm" if c in MM_COLUMNS else units[c]
        return c if unit in ("1", "text", "bool") else f"{c} ({unit})"

    def cell(c, value):
        if isinstance(value, (float, np.floating)):
            return f"{1e3 * value if c in MM_COLUMNS else value:.5g}"
        return str(value)

    table = [[header(c) for c in cols] + ["steady"]]
    table += [[cell(c, row[c]) for c in cols] + [verdict(row["settled"])] for row in result.rows]
    width = [max(10, *(len(line[k]) for line in table)) for k in range(len(table[0]))]
    lines = ["  ".join(f"{text:>{w}}" for text, w in zip(line, width)) for line in table]
    settled = [row["settled"] for row in result.rows]
    if any(s is False for s in settled):
        auto = all(cfg.numerics.auto for cfg in result.configs)
        lines.append("NOT steady: the stationarity test rejects the point's window (its "
                     "steady_reason: in sweep.csv), the transient may not be over: its rms is "
                     "not a steady state; run longer ("
                     + ("--max-duration" if auto else "--duration, or --duration auto") + ")")
    if any(s is None for s in settled):
        why = sorted({"numerics.transient given" if cfg.numerics.transient is not None
                      else "prescribed model: x = u is imposed, from half the run"
                      for cfg, s in zip(result.configs, settled) if s is None})
        lines.append(f"-: no stationarity test ({'; '.join(why)})")
    return "\n".join(lines)


def cmd_sweep(args) -> int:
    from refdem.run.sweep import sweep
    try:
        config, freqs, axes, n_points = _sweep_inputs(args)
        if args.dump_config is not None:
            time_step_warning("refdem sweep", config)
            return dump_config("refdem sweep", config, args.dump_config,
                               "sweep from it with: refdem sweep --config {path} and the "
                               "sweep options (--frequencies, --vary, --seeds: not in the file)")
        backend = backend_from_args(args, "refdem sweep")
        _check_outputs(args.out)
    except (ConfigError, ValueError) as exc:
        print(f"refdem sweep: error: {exc}", file=sys.stderr)
        return 2
    time_step_warning("refdem sweep", config)
    _point_time_step_warnings(config, freqs, axes)

    def work(executor):
        suggest_fast(args, "refdem sweep")
        result = sweep(config, freqs, out=args.out, executor=executor, max_batch=args.max_batch,
                       progress=not args.no_progress, backend=args.backend if backend else None,
                       force_dt=args.force_dt, seeds=args.seeds, **axes)
        from refdem.figures.plotting import plot_sweep
        return result, plot_sweep(result, Path(args.out) / "sweep.png")

    status, done = run_with_pool("sweep", args, work, n_points * args.seeds)
    if status:
        return status
    result, png = done
    print(format_table(result))
    if args.seeds > 1:
        print(f"rms_x_stderr: the between-seed standard error of the mean over {args.seeds} "
              "seeds (rms_x_seed_sd, rms_x_run_stderr: in sweep.csv); steady: every seed's run")
    print(f"wrote {args.out}/sweep.csv, sweep.npz, {png.name}"
          + (", sweep_seeds.csv" if args.seeds > 1 else "") + " and points/")
    return 0
