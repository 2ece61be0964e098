"""``refdem sweep``: frequency and parameter sweeps (refdem.run.sweep.sweep)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from refdem.cli.config_args import (ConfigError, add_config_args, build_config, explain,
                                    parse_set)
from refdem.cli.backend_args import add_backend_arg, backend_from_args, suggest_fast
from refdem.cli.parallel import add_parallel_args, make_executor
from refdem.model.errors import SimulationError

HELP = "frequency and parameter sweeps (batched, resumable, parallel)"

DESCRIPTION = """\
Run a sweep: the configuration of `refdem run` (same configuration options) at
every combination of the swept values. Points sharing a scene are integrated
together as batched systems. Each finished point is written at once to
DIR/points/; started again with the same command, the sweep skips what is
done (a DIR holding a different sweep is refused). Writes DIR/sweep.json (the
sweep's definition), DIR/sweep.csv, DIR/sweep.npz (with the configurations as
JSON) and DIR/sweep.png (rms of x versus frequency, with the primary system
alone). Each point's steady window is that of `refdem run` (the envelope
rule; see refdem run --help)."""

EPILOG = """\
examples:
  refdem sweep --quick --frequencies 7.5 8 8.5 9 --out sw
  refdem sweep --frequency-range 7 9.6 0.2 --vary cavities.radius=0.026,0.034 --workers 2
  refdem sweep --frequencies 8 8.3 --vary seed=0,1,2 --scheduler tcp://10.0.0.5:8786

exit status: 0 done, 1 a simulation stopped or the checkpoints in DIR do not
fit (the message says which), 2 bad input, 130 interrupted (run the same
command again to resume)."""

QUICK_HELP = ("a short smoke test: every point with 40 grains per cavity and 0.3 s of shaking "
              "(still in its transient: not the paper's rms); other options override it")

DEFAULT_OUT = "refdem-sweep"


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``sweep`` to the subparsers ``sub``."""
    p = sub.add_parser("sweep", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p, QUICK_HELP)
    out = p.add_argument_group("output")
    out.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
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
    add_parallel_args(p)
    add_backend_arg(p)
    return p


def parse_vary(text, base):
    """``FIELD=V1,V2,...`` -> (dotted key, [values]); FIELD may be a short name."""
    if "=" not in text:
        raise ConfigError(f"--vary {text!r}: expected FIELD=V1,V2,...")
    key, values = text.split("=", 1)
    from refdem.run.sweep import SHORTCUTS as SWEEP_SHORTCUTS
    key = SWEEP_SHORTCUTS.get(key.strip(), key.strip())
    parsed = []
    k = key
    for v in values.split(","):
        k, value = parse_set(f"{key}={v.strip()}", base)
        parsed.append(value)
    return k, parsed


def cmd_sweep(args) -> int:
    from refdem.run.sweep import CheckpointError, expand, sweep
    executor = None
    try:
        config = build_config(args)
        if args.frequency_range:
            lo, hi, step = args.frequency_range
            if not (step > 0 and hi >= lo > 0):
                raise ConfigError(f"--frequency-range {lo} {hi} {step}: need 0 < LO <= HI and STEP > 0")
            freqs = list(np.round(np.arange(lo, hi + 0.5 * step, step), 10))
            freq_source = "--frequency-range " + " ".join(f"{v:g}" for v in args.frequency_range)
        else:
            freqs = args.frequencies
            freq_source = "--frequencies " + " ".join(f"{v:g}" for v in freqs or [])
        axes, sources = {}, {}
        for text in args.vary or []:
            key, values = parse_vary(text, config)
            axes[key], sources[key] = values, f"--vary {text}"
        try:
            expand(config, freqs, **axes)        # validate every point before anything runs
        except ValueError as exc:
            swept = {k: (None, s) for k, s in sources.items()}
            if freqs:
                swept["excitation.frequency"] = (None, freq_source)
            raise ConfigError(explain(exc, swept, config)) from None
        backend = backend_from_args(args, "refdem sweep")
        n_points = len(expand(config, freqs, **axes))
        executor = make_executor(args, n_points)
    except (ConfigError, ValueError) as exc:
        print(f"refdem sweep: error: {exc}", file=sys.stderr)
        return 2
    suggest_fast(args, "refdem sweep")
    try:
        result = sweep(config, freqs, out=args.out, executor=executor, max_batch=args.max_batch,
                       progress=not args.no_progress, backend=args.backend if backend else None,
                       **axes)
    except CheckpointError as exc:
        print(f"refdem sweep: checkpoint problem: {exc}", file=sys.stderr)
        return 1
    except SimulationError as exc:
        print(f"refdem sweep: a simulation stopped: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\nrefdem sweep: interrupted; finished points are in {args.out}/points, run the "
              "same command again to resume", file=sys.stderr)
        return 130
    finally:
        if executor is not None and hasattr(executor, "shutdown"):
            executor.shutdown()
    from refdem.figures.plotting import plot_sweep
    png = plot_sweep(result, Path(args.out) / "sweep.png")
    cols = [c for c in result.rows[0] if c not in ("point",)]
    print("  ".join(f"{c:>14}" for c in cols[:6]))
    for row in result.rows:
        print("  ".join(f"{row[c]:>14.5g}" if isinstance(row[c], float) else f"{str(row[c]):>14}"
                        for c in cols[:6]))
    print(f"wrote {args.out}/sweep.csv, sweep.npz, {png.name} and points/")
    return 0
