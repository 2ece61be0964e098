"""``refdem figure``: one of the paper's figures (refdem.figures.paper.make_figure)."""

from __future__ import annotations

import argparse
import sys

from refdem.cli.config_args import ConfigError, directory_name
from refdem.cli.backend_args import add_backend_arg, backend_from_args, suggest_fast
from refdem.cli.parallel import add_parallel_args, check_parallel_args, run_with_pool

HELP = "reproduce one of the paper's figures (refdem figure --list)"

DESCRIPTION = """\
Compute (or resume) and draw one of the paper's figures. NAME's PNG and its
data (NAME.json and the sweep directories) go to DIR/NAME/ (DIR/NAME-quick/
with --quick); the points of every figure are kept in one store, DIR/points/,
so a point two figures share is computed once, and an interrupted figure
resumes when started again. At the paper's resolution a figure of responses
takes tens of minutes to hours on 2 cores (the times measured are in
docs/validation.md); --quick takes minutes."""

EPILOG = """\
examples:
  refdem figure --list
  refdem figure fig2                      # the zeta(R) curve: no simulation
  refdem figure fig8 --quick --workers 2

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
    add_parallel_args(p)
    add_backend_arg(p)
    return p


def cmd_figure(args) -> int:
    from refdem.figures.paper import FIGURES, check_figure_outputs, make_figure
    from refdem.run.files import check_output_dir
    if args.list or not args.name:
        for name, fig in FIGURES.items():
            print(f"{name:7} {fig.title}: {fig.description}")
        return 0
    try:
        if args.name not in FIGURES:
            raise ConfigError(f"figure {args.name!r} is not allowed: must be one of "
                              f"{', '.join(FIGURES)} (refdem figure --list)")
        check_parallel_args(args)
        backend = backend_from_args(args, "refdem figure")
        check_output_dir(args.out, "--out")
    except (ConfigError, ValueError) as exc:
        print(f"refdem figure: error: {exc}", file=sys.stderr)
        return 2

    def work(executor):
        # the figure's own files, checked under the lock, before any point and any note
        check_figure_outputs(args.name, args.out, args.quick, backend or None)
        if not args.no_progress:
            suggest_fast(args, "refdem figure")
        return make_figure(args.name, args.out, quick=args.quick, executor=executor,
                           progress=not args.no_progress, max_batch=args.max_batch,
                           backend=args.backend if backend else None)[0]

    status, png = run_with_pool("figure", args, work)
    if status:
        return status
    print(f"wrote {png} and its data ({png.with_suffix('.json').name}, sweep directories)")
    return 0
