"""``refdem bench``: the studies of refdem.studies.registry, one argparse subcommand each.

``refdem bench STUDY [options]`` runs a study (``refdem bench STUDY --help``: its options);
``refdem bench [options]`` without a study name is ``refdem bench speed [options]``, the
speed of a step. The parser is built here from the registry, each study adding its own
options (its ``add_arguments``); the study chosen then runs through
refdem.studies.harness.run_parsed. The studies are imported only when ``refdem bench``
runs, and then only the default one and the one named, never for ``refdem --help``.
"""

from __future__ import annotations

import argparse
import sys

from refdem import __version__

HELP = "speed of the simulator, and studies (refdem bench --help)"


class StudyMissing(Exception):
    """A study module of the registry that this installation does not have."""


def _load(study):
    try:
        return study.load()
    except ModuleNotFoundError as exc:
        if exc.name != study.module:
            raise  # the study exists but one of its own imports is missing
        raise StudyMissing(f"refdem bench: error: the study module {study.module} is not "
                           f"available in this installation of refdem {__version__}") from None


def build_parser(argv=()) -> argparse.ArgumentParser:
    """The parser of ``refdem bench``: the default study's options (speed), and a
    subcommand per study of refdem.studies.registry.STUDIES, listed from the registry.
    Only the default study and the studies named in ``argv`` are imported (their
    options added; StudyMissing if one is not installed): a study that is not run costs
    nothing, and one whose imports fail breaks only itself."""
    from refdem.studies import harness, registry
    default = registry.by_name(registry.DEFAULT)
    module = _load(default)
    parser = argparse.ArgumentParser(
        prog="refdem bench", formatter_class=getattr(module, "FORMATTER", argparse.HelpFormatter),
        description=f"{module.DESCRIPTION} 'refdem bench [options]' is 'refdem bench "
                    f"{default.name} [options]'; 'refdem bench STUDY --help' describes each study.")
    harness.study_parser(module, parser)
    sub = parser.add_subparsers(dest="study", metavar="STUDY", title="studies")
    named = set(argv)
    for study in registry.STUDIES:
        if study.name not in named:     # listed by its summary; its options when named
            sub.add_parser(study.name, help=study.summary, add_help=False)
            continue
        mod = _load(study)
        p = sub.add_parser(study.name, help=study.summary, description=mod.DESCRIPTION,
                           formatter_class=getattr(mod, "FORMATTER", argparse.HelpFormatter))
        harness.study_parser(mod, p)
        p.set_defaults(study_parser=p)
    return parser


def cmd_bench(argv) -> int:
    """``refdem bench ARGS``: parse ARGS (:func:`build_parser`) and run the study named
    (refdem.studies.registry.DEFAULT when none is); returns the exit status."""
    from refdem.studies import harness, registry
    argv = list(argv)
    try:
        parser = build_parser(argv)
    except StudyMissing as exc:
        print(exc, file=sys.stderr)
        return 1
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help or a usage error
        return exc.code if isinstance(exc.code, int) or exc.code is None else 2
    name = args.study or registry.DEFAULT
    if args.study is not None and argv[0] != args.study:
        # options before the study name are the default study's, which does not run
        print(f"refdem bench: error: options before the study name {args.study!r} are "
              f"'refdem bench {registry.DEFAULT}' options: give the study's after its name "
              f"(see refdem bench {args.study} --help)", file=sys.stderr)
        return 2
    study_parser = getattr(args, "study_parser", parser)
    return harness.run_parsed(registry.by_name(name).load(), study_parser, args)
