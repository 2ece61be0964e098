"""The "parallel" options of ``refdem sweep`` and ``refdem figure``: --workers,
--scheduler, --max-batch, and the executor they ask for."""

from __future__ import annotations

from refdem.cli.config_args import ConfigError

#: Default of --max-batch (refdem.run.sweep.MAX_BATCH).
MAX_BATCH = 20


def add_parallel_args(p) -> None:
    g = p.add_argument_group("parallel")
    g.add_argument("--workers", type=int, default=1, metavar="N",
                   help="run batches in N local processes (default 1: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run batches on a Dask distributed cluster (needs refdem[cluster])")
    g.add_argument("--max-batch", type=int, default=MAX_BATCH, metavar="N",
                   help=f"largest number of systems integrated together (default {MAX_BATCH})")


def make_executor(args):
    """A concurrent.futures executor from --workers / --scheduler, or None (serial)."""
    if getattr(args, "scheduler", None):
        try:
            from dask.distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs Dask: pip install 'refdem[cluster]'") from None
        return Client(args.scheduler).get_executor()
    if getattr(args, "workers", 1) and args.workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        return ProcessPoolExecutor(args.workers)
    return None
