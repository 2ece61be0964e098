"""``refdem figure``: one of the paper's figures (refdem.figures.paper.make_figure)."""

from __future__ import annotations

import argparse
import sys

from refdem.cli.config_args import ConfigError, directory_name
from refdem.cli.backend_args import add_backend_arg, backend_from_args, suggest_fast
from refdem.cli.parallel import add_parallel_args, check_parallel_args, run_with_pool
from refdem.run.sweep import MAX_BATCH

HELP = "reproduce one of the paper's figures (see --list)"

DESCRIPTION = """\
Compute (or resume) and draw one of the paper's figures. NAME's PNG and its
data (NAME.json and the sweep directories) go to DIR/NAME/ (DIR/NAME-quick/
with --quick; the tags below are added for another backend and for seed
ensembles); the points of every figure are kept in one store, DIR/points/,
so a point two figures share is computed once, and an interrupted figure
resumes when started again. At the paper's resolution a figure of responses
takes tens of minutes to hours on 2 cores (the times measured are in
docs/validation.md); --quick takes minutes.

At the paper's resolution every point runs until steady (--duration auto of
refdem run: the stationarity test, at most 40 s; Figs. 10-11 run 6 s); quick
figures run 0.6 s.

Which error a number carries: with one seed (the default, but for fig9) a
point is one run of one settled bed and its error bar (rms_x_stderr in
NAME.json) is that run's standard error (its block standard error is the
older, cruder estimate of the same: the noise of this bed's response over the
steady window) combined with the measured between-seed scatter of one run
(0.6 % of the rms at a = 1 mm; refdem bench stationarity, and the a = 1 mm
figures' 54 multi-seed points: 0.55 %). fig9 (a = 0.5 mm) runs 3 seeds per
point by default: its scatter is 1.3 % (up to 2.8 % near the peak), which a
one-seed error bar would understate. With --seeds N (N >= 2) every point
runs at N packing seeds: the rms drawn is their mean and its error bar the
between-seed standard error of the mean (it contains each run's own noise;
never less than the within-run part, nor than 0.6 % of the rms over
sqrt(N)), with rms_x_seed_sd and n_seeds beside it in NAME.json.
--resonance-seeds K (> N) runs the resonance points (each curve's largest rms
and its two grid neighbours; Figs. 14-15: each radius's peak) with K seeds,
the first N loaded from DIR/points.

Such a figure goes to DIR/NAME[-quick][-BACKEND][-seedsN][-resonanceK]/:
-BACKEND the name of a backend other than the reference (e.g. -refdem-numba
for --backend fast), -seedsN with N >= 2, -resonanceK with K > N."""

EPILOG = """\
examples:
  refdem figure --list
  refdem figure fig2                      # the zeta(R) curve: no simulation
  refdem figure fig8 --quick --workers 2
  refdem figure fig8 --quick --seeds 2 --resonance-seeds 4

exit status: 0 done, 1 a simulation stopped, 2 bad input (or DIR in use by another\nrefdem process), 130 interrupted (run the same command again to resume)."""

DEFAULT_OUT = "refdem-figures"


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``figure`` to the subparsers ``sub``."""
    p = sub.add_parser("figure", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("name", nargs="?", metavar="NAME",
                   help="fig2, fig3, fig6, ..., fig15 (see --list)")
    p.add_argument("--list", action="store_true", help="list the figures")
    p.add_argument("--quick", action="store_true",
                   help="fewer points and 0.6 s runs: checks the pipeline, not for quoting")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR", type=directory_name,
                   help=f"output directory (default: {DEFAULT_OUT})")
    p.add_argument("--no-progress", action="store_true", help="no progress report on stderr")
    p.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="run every point at N packing seeds (the figure's numerics.seed + 0, "
                        "..., N-1): error bars between seeds (default 1: one run's error "
                        "combined with the measured 0.6 %% between-seed scatter; fig9: 3; "
                        "--quick: 1)")
    p.add_argument("--resonance-seeds", type=int, default=None, metavar="K",
                   help="K >= N seeds at the resonance points of the response curves and of "
                        "the peak search (default: N)")
    add_parallel_args(p)
    add_backend_arg(p)
    return p


def cmd_figure(args) -> int:
    from refdem.figures.paper import FIGURES, check_figure_outputs, figure_seeds, make_figure
    from refdem.run.files import check_output_dir
    if args.list or not args.name:
        given = [opt for opt, used in (("NAME", args.name), ("--quick", args.quick),
                                       ("--no-progress", args.no_progress),
                                       ("--seeds", args.seeds is not None),
                                       ("--resonance-seeds", args.resonance_seeds is not None),
                                       ("--out", args.out != DEFAULT_OUT),
                                       ("--workers", args.workers is not None),
                                       ("--scheduler", args.scheduler),
                                       ("--max-batch", args.max_batch != MAX_BATCH),
                                       ("--backend", args.backend != "reference")) if used]
        if given and args.list:
            print(f"refdem figure: error: --list takes no other options (given: "
                  f"{', '.join(given)})", file=sys.stderr)
            return 2
        if given:
            print(f"refdem figure: error: NAME is missing ({', '.join(given)} given): name a "
                  "figure, one of those listed by refdem figure --list", file=sys.stderr)
            return 2
        for name, fig in FIGURES.items():
            print(f"{name:7} {fig.title}: {fig.description}")
        return 0
    try:
        if args.name not in FIGURES:
            raise ConfigError(f"figure {args.name!r} is not allowed: must be one of "
                              f"{', '.join(FIGURES)} (refdem figure --list)")
        check_parallel_args(args)
        seeds, resonance = figure_seeds(args.name, args.seeds, args.resonance_seeds,
                                        names=("--seeds", "--resonance-seeds"), quick=args.quick)
        backend = backend_from_args(args, "refdem figure")
        check_output_dir(args.out, "--out")
    except (ConfigError, ValueError) as exc:
        print(f"refdem figure: error: {exc}", file=sys.stderr)
        return 2

    def work(executor):
        # the figure's own files, checked under the lock, before any point and any note
        check_figure_outputs(args.name, args.out, args.quick, backend or None, seeds, resonance)
        if not args.no_progress:
            suggest_fast(args, "refdem figure")
        return make_figure(args.name, args.out, quick=args.quick, executor=executor,
                           progress=not args.no_progress, max_batch=args.max_batch,
                           backend=args.backend if backend else None, seeds=seeds,
                           resonance_seeds=resonance)[0]

    status, png = run_with_pool("figure", args, work)
    if status:
        return status
    print(f"wrote {png} and its data ({png.with_suffix('.json').name}, sweep directories)")
    return 0
