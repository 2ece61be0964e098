"""The ``refdem`` command (console script ``refdem``, entry point :func:`entry`;
``python -m refdem``).

One module per subcommand (run, sweep, figure, table, bench, conformance,
export_lammps), the configuration options they share (config_args) and the
parallel ones (parallel); main builds the parser and dispatches. The CLI
parses, calls the run layer and prints: it computes no physics.

This package's own module imports nothing but the standard library, so that
:func:`entry` is running before refdem's modules (and NumPy, SciPy,
matplotlib) are imported: a Ctrl-C while they load ends the command with the
one-line message and exit status 130 like one later on, not with a traceback.
"""

import sys


def entry(argv=None) -> int:
    """The console script: :func:`refdem.cli.main.main`, imported here, with a Ctrl-C
    during the import (or anywhere it is not caught) ending in one line and status 130."""
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        from refdem.cli.main import main
        return main(argv)
    except KeyboardInterrupt:
        return interrupted(argv)


def interrupted(argv) -> int:
    """Print ``refdem COMMAND: interrupted`` on stderr; return 130 (SIGINT or SIGTERM)."""
    command = next((a for a in argv if not a.startswith("-")), None)
    prog = f"refdem {command}" if command else "refdem"
    try:
        print(f"\n{prog}: interrupted", file=sys.stderr, flush=True)
    except (OSError, ValueError):   # stderr closed: the status says it
        pass
    return 130
