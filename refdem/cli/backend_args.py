"""The --backend option of ``refdem run``, ``sweep``, ``figure`` and ``bench``.

``--backend reference`` (default: the NumPy model, the oracle), ``fast`` (the
compiled backend, refdem.backends.fast; ``pip install 'refdem[fast]'``) or
``module:attribute`` (any backend implementing refdem.backends.protocol).
"""

from __future__ import annotations

import importlib.util
import sys

from refdem.cli.config_args import ConfigError

HELP = ("who integrates the shaking: 'reference' (default; the NumPy model), 'fast' (compiled "
        "with Numba: pip install 'refdem[fast]'; checked against the reference by refdem "
        "conformance --backend fast) or MODULE:ATTRIBUTE (any backend of refdem.backends.protocol)")


def add_backend_arg(p, default="reference") -> None:
    p.add_argument("--backend", default=default, metavar="NAME", help=HELP)


def backend_from_args(args, command: str, log=None):
    """The backend object of --backend (None: the reference), compiled or loaded from
    Numba's cache here so that its time is reported; ConfigError if it cannot be loaded."""
    from refdem.run.backend import backend_name, resolve_backend, warm_up
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    spec = getattr(args, "backend", None)
    try:
        backend = resolve_backend(spec)
    except ImportError as exc:
        raise ConfigError(f"--backend {spec}: {exc}") from None
    except (ValueError, AttributeError, TypeError) as exc:
        raise ConfigError(f"--backend {spec}: {exc}") from None
    rep = warm_up(backend)
    if rep:
        how = "loaded from Numba's cache" if rep.get("cached") else "compiled (cached for next time)"
        log(f"{command}: backend {backend_name(backend)}: kernels {how} in {rep['seconds']:.1f} s")
    return backend


def fast_installed() -> bool:
    """True if the fast backend can be used (Numba is importable)."""
    return importlib.util.find_spec("numba") is not None


def suggest_fast(args, command: str, log=None) -> None:
    """For the long commands: say that the fast backend is installed and how to use it."""
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    if getattr(args, "backend", "reference") in (None, "reference") and fast_installed():
        log(f"{command}: note: the fast backend is installed; add --backend fast to run this "
            "much faster (the same model compiled with Numba, checked against this reference by "
            "refdem conformance --backend fast; docs/backends.md)")
