"""The ``refdem`` command (console script ``refdem``, entry point ``refdem.cli.entry``,
which imports and calls :func:`main`; also ``python -m refdem``).

This module only builds the parser and dispatches; each subcommand is a
module of refdem.cli:

``refdem run``            refdem.cli.run: the main job (the paper's Fig. 6 case)
``refdem sweep``          refdem.cli.sweep: frequency and parameter sweeps
``refdem figure``         refdem.cli.figure: the paper's figures
``refdem table``          refdem.cli.table: the contact table of the Table 1 materials
``refdem bench``          refdem.cli.bench: the studies of refdem.studies.registry
``refdem conformance``    refdem.cli.conformance: a backend against the golden cases
``refdem export-lammps``  refdem.cli.export_lammps: the LAMMPS input of a scene

The configuration options shared by run, sweep and export-lammps are
refdem.cli.config_args's. The CLI computes no physics: it parses, calls the
run layer (refdem.run) and prints.
"""

from __future__ import annotations

import argparse
import signal
import sys
import warnings

from refdem import __version__
from refdem.run.progress import log_to_stderr, stop_logging_to_stderr
from refdem.cli import bench, conformance, export_lammps, figure, run, sweep, table

#: Subcommands that parse their own arguments: name -> (help, main(argv)).
FORWARDED = {
    "bench": (bench.HELP, bench.cmd_bench),
    "conformance": (conformance.HELP, conformance.main),
}


class Parser(argparse.ArgumentParser):
    """argparse with a usage error in one line (and where to read more), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        """argparse's, with an option the command does not take named with the command
        (``refdem sweep: error: unrecognized arguments: ...``)."""
        args, extras = self.parse_known_args(args, namespace)
        if extras:
            command = getattr(args, "command", None)
            prog = f"{self.prog} {command}" if command else self.prog
            self.exit(2, f"{prog}: error: unrecognized arguments: {' '.join(extras)} (see "
                         f"{prog} --help)\n")
        return args


class CommandListFormatter(argparse.HelpFormatter):
    """argparse's help layout, with room for the longest command name in the list of
    commands: argparse measures the names at the list's indentation, not at the one
    more level it prints them at, so ``export-lammps`` had its description on the next
    line."""

    def add_argument(self, action):
        super().add_argument(action)
        if isinstance(action, argparse._SubParsersAction) and action.help is not argparse.SUPPRESS:
            self._action_max_length += self._indent_increment


def build_parser() -> argparse.ArgumentParser:
    """The parser of ``refdem``; bench and conformance are listed but parse their own arguments."""
    parser = Parser(
        prog="refdem", formatter_class=CommandListFormatter,
        description="refdem: reference DEM model of a multi-unit particle damper (Saeki 2005).",
        epilog="refdem COMMAND --help describes each command.")
    parser.add_argument("--version", action="version", version=f"refdem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    run.add_parser(sub).set_defaults(handler=run.cmd_run)
    sweep.add_parser(sub).set_defaults(handler=sweep.cmd_sweep)
    figure.add_parser(sub).set_defaults(handler=figure.cmd_figure)
    table.add_parser(sub).set_defaults(handler=table.cmd_table)
    export_lammps.add_parser(sub).set_defaults(handler=export_lammps.cmd_export_lammps)
    for name, (help_text, _) in FORWARDED.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def _exit_code(exc: SystemExit) -> int:
    """The status of argparse's SystemExit: --help or --version (0) or a usage error (2)."""
    return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """A library warning on the command line: one line, no source location."""
    print(f"refdem: warning: {message}", file=sys.stderr if file is None else file, flush=True)


def main(argv=None) -> int:
    """Entry point of the ``refdem`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    shown = warnings.showwarning
    warnings.showwarning = _show_warning
    # the library's progress lines and notes (loggers under "refdem", INFO) on stderr, the
    # message alone, one line each: what the command printed before it used logging
    handler = log_to_stderr()
    # SIGTERM (a scheduler's kill, a terminal closing) ends a command as Ctrl-C does: it saves
    # what it can (a run's state, a sweep's finished points) and exits with status 130
    term = signal.signal(signal.SIGTERM, _sigterm_as_interrupt)
    try:
        code = _main(argv)
        sys.stdout.flush()          # a closed pipe shows here, not in the exit's flush
        return code
    except KeyboardInterrupt:       # one the command did not catch (a Ctrl-C while it loads)
        from refdem.cli import interrupted
        return interrupted(argv)
    except BrokenPipeError:
        return _output_closed()
    finally:
        warnings.showwarning = shown
        stop_logging_to_stderr(handler)
        signal.signal(signal.SIGTERM, term)


#: Exit status when the reader of the output went away (``refdem table | head -1``):
#: 128 + SIGPIPE, what a shell reports for a command that a closed pipe stopped.
EXIT_OUTPUT_CLOSED = 141


def _output_closed() -> int:
    """The reader of stdout closed it: stop quietly (no traceback, no second error when
    Python flushes stdout at exit) with :data:`EXIT_OUTPUT_CLOSED`."""
    import os
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):   # stdout is no file (a test's capture)
        pass
    return EXIT_OUTPUT_CLOSED


def _sigterm_as_interrupt(signum, frame):
    raise KeyboardInterrupt


def _main(argv) -> int:
    if argv and argv[0] in FORWARDED:
        try:
            return FORWARDED[argv[0]][1](argv[1:])
        except SystemExit as exc:  # its argparse: --help or a usage error
            return _exit_code(exc)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return _exit_code(exc)
    if args.command is None:
        parser.print_help()
        return 0
    return args.handler(args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
