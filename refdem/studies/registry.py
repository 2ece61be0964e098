"""The studies ``refdem bench`` runs: one list, read by the command (refdem.cli.bench builds
a subcommand of each), by the docs (docs/architecture.md lists every one, tests/test_bench.py
checks it) and by the tests.

Each entry names its module as text: this module imports no study (``refdem --help`` and
``refdem bench --help``'s list stay cheap); :meth:`Study.load` imports it when it runs.
A study module provides what refdem.studies.harness runs (``DESCRIPTION``,
``add_arguments``, ``run``, ``report``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass


@dataclass(frozen=True)
class Study:
    """One study: its name (``refdem bench NAME``), its module (dotted, imported by
    :meth:`load`) and what it measures, in one line."""

    name: str
    module: str
    summary: str

    def load(self):
        """The study's module, imported now."""
        return importlib.import_module(self.module)


#: Every study of ``refdem bench``; ``refdem bench`` without a name runs the first (speed).
STUDIES = (
    Study("speed", "refdem.studies.speed",
          "how fast the simulator steps (particle-steps per second), 1 system and a batch"),
    Study("precision", "refdem.studies.precision",
          "speed against error: integrator x time step x stiffness"),
    Study("shortcuts", "refdem.studies.shortcuts",
          "what each 'model only what a scene needs' shortcut saves and costs"),
    Study("lammps", "refdem.studies.lammps",
          "refdem against LAMMPS (GRANULAR, Hertz + Tsuji) on the same scene"),
    Study("agreement", "refdem.studies.agreement",
          "a backend's long-run statistics against the reference's (rms over seeds, ledger, "
          "decorrelation)"),
    Study("stationarity", "refdem.studies.stationarity",
          "the steady-state test against long runs (false acceptances, the envelope rule, run "
          "until steady)"),
    Study("stepped", "refdem.studies.stepped",
          "stepped-sine starts (from the neighbouring frequency's steady state) against starts "
          "from rest: transient saved, rms agreement, hysteresis"),
    Study("chatter", "refdem.studies.chatter",
          "does friction alternate from step to step in multi-contact grains, and does the "
          "ledger book the friction the scheme dissipated (per ramp factor)"),
)

#: The study ``refdem bench`` runs when no study is named.
DEFAULT = STUDIES[0].name


def names() -> list[str]:
    """The names of :data:`STUDIES`, in order."""
    return [s.name for s in STUDIES]


def by_name(name: str, default=KeyError):
    """The :class:`Study` named ``name``; KeyError (naming the studies) if there is none,
    unless a ``default`` is given."""
    for s in STUDIES:
        if s.name == name:
            return s
    if default is KeyError:
        raise KeyError(f"no study {name!r} (studies: {', '.join(names())})")
    return default


def by_module(module: str):
    """The :class:`Study` whose module is ``module`` (dotted), or None."""
    return next((s for s in STUDIES if s.module == module), None)
