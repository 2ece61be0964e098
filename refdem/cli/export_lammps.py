"""``refdem export-lammps``: the LAMMPS input of a refdem scene.

The configuration options are refdem.cli.config_args's (those of ``refdem
run`` that matter for the scene); the LAMMPS options and the export itself
are refdem.interop.lammps's (add_export_args, cmd_export).
"""

from __future__ import annotations

import argparse

from refdem.cli.config_args import add_config_args, build_config

HELP = "write the LAMMPS input of a scene (prescribed motion)"

DESCRIPTION = """\
Write the LAMMPS input of a refdem scene: in.refdem (pair_style granular,
fix wall/gran/region granular, moving regions), data.refdem (the settled bed
of refdem.run.packing at t = 0, settled once and cached like refdem run's) and
mapping.md (every converted number). The configuration options are those of
`refdem run` that shape the scene; the scene is always the prescribed cavity
motion x = a cos(wt) (numerics.model = prescribed; a coupled model given by
--config or --set is switched to it with a note, as LAMMPS has no primary
system). The input has no run command unless --steps is given. Run it with
`lmp -in in.refdem` in the output directory."""

EPILOG = """\
examples:
  refdem export-lammps --per-cavity 32 --radius 0.015 --cavities 1 --out lmp
  refdem export-lammps --frequencies 7.5 8.3 9 --steps 100000

exit status: 0 written, 1 settling failed, 2 bad input."""

#: Shortcuts of refdem run that do not change the exported scene.
NOT_OFFERED = ("--duration", "--model")

QUICK_HELP = "a small bed: 40 grains per cavity; other options override it"

DEFAULT_OUT = "refdem-lammps"


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``export-lammps`` to the subparsers ``sub``."""
    from refdem.interop.lammps import add_export_args
    p = sub.add_parser("export-lammps", help=HELP, description=DESCRIPTION,
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_config_args(p, QUICK_HELP, exclude=NOT_OFFERED)
    out = p.add_argument_group("output")
    out.add_argument("--out", metavar="DIR", default=DEFAULT_OUT,
                     help=f"output directory (default: {DEFAULT_OUT})")
    out.add_argument("--no-progress", action="store_true",
                     help="no settling progress on stderr")
    p.set_defaults(dump_config=None)   # refdem.interop.lammps.cmd_export reads it
    add_export_args(p)
    return p


def cmd_export_lammps(args) -> int:
    from refdem.interop.lammps import cmd_export
    return cmd_export(args, build_config)
