"""The "parallel" options of ``refdem sweep`` and ``refdem figure``: --workers,
--scheduler, --max-batch, and the executor they ask for."""

from __future__ import annotations

from refdem.cli.config_args import ConfigError
from refdem.run.sweep import available_cores

#: Default of --max-batch (refdem.run.sweep.MAX_BATCH).
MAX_BATCH = 20


def add_parallel_args(p) -> None:
    g = p.add_argument_group("parallel")
    g.add_argument("--workers", type=int, default=None, metavar="N",
                   help=f"run batches in N local processes (default: one per core, "
                        f"{available_cores()} here; 1: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run batches on a Dask distributed cluster (needs refdem[cluster])")
    g.add_argument("--max-batch", type=int, default=MAX_BATCH, metavar="N",
                   help=f"largest number of systems integrated together (default {MAX_BATCH})")


def make_executor(args, n_points=None):
    """A concurrent.futures executor from --workers / --scheduler, or None (serial).

    --workers defaults to one process per core (:func:`available_cores`), so that a
    sweep keeps every core busy; never more processes than ``n_points`` (if known),
    and none for a single point.
    """
    if getattr(args, "scheduler", None):
        try:
            from dask.distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs Dask: pip install 'refdem[cluster]'") from None
        return Client(args.scheduler).get_executor()
    workers = getattr(args, "workers", None)
    if workers is None:
        workers = available_cores()
    elif workers < 1:
        raise ConfigError(f"--workers {workers} is not allowed: must be >= 1")
    if n_points is not None:
        workers = min(workers, n_points)
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        return ProcessPoolExecutor(workers)
    return None
