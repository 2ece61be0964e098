"""A sweep's table (refdem.run.sweep): its rows, their units, CSV and .npz files.

:class:`SweepResult` holds the points, their results and a row per point (and per
run, with several seeds), made by :func:`_tabulate`; :data:`SWEEP_UNITS` and
:data:`FIELD_UNITS` (the configuration fields', from their metadata) give each column's
unit (:func:`sweep_units`);
:func:`write_table` writes rows as CSV.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from refdem.model.params import DamperConfig, config_units
from refdem.run.files import atomic_write
from refdem.run.results import provenance
from refdem.run.sweep_ensemble import ENSEMBLE_QUANTITIES, ensemble_summary, summarize


#: The unit of each column of a sweep's table (sweep.csv, sweep.npz): the numbers of
#: :func:`summarize` and :func:`ensemble_summary` ("1": a pure number).
SWEEP_UNITS = {
    "point": "1", "numerics_seed": "1", "rms_x": "m", "rms_x_stderr": "m",
    "rms_relative": "m", "rms_relative_stderr": "m", "steady_start": "s", "settled": "bool",
    "n_blocks": "1", "mean_power": "W", "energy_relative_residual": "1", "duration": "s",
    "stop_reason": "text", "steady_reason": "text", "n_seeds": "1",
    "error_includes_seeds": "bool",
    **{f"{q}_{part}": "m" for q in ENSEMBLE_QUANTITIES
       for part in ("seed_sd", "seed_stderr", "run_stderr")},
}


#: The unit of every configuration field, by its dotted name (a column of the table is the
#: field's dotted name with "_" for "."): read from the parameter classes' own field
#: metadata (refdem.model.params.config_units), nested sections included.
FIELD_UNITS = config_units()


def sweep_units(columns) -> dict:
    """{column: unit} for the columns of a sweep's table: SWEEP_UNITS, FIELD_UNITS for a
    configuration field's column (e.g. "excitation_frequency": "Hz",
    "contacts_particle_wall_friction": "1"), "SI" for another name with "_", "text" for
    a label (a figure's "curve")."""
    fields = {name.replace(".", "_"): unit for name, unit in FIELD_UNITS.items()}
    out = {}
    for c in columns:
        out[c] = SWEEP_UNITS.get(c) or fields.get(c) or ("SI" if "_" in c else "text")
    return out


def write_table(path, rows, names=None) -> Path:
    """Write rows (dicts) as a CSV table, atomically; names: the columns (default: the
    first row's keys)."""
    path = Path(path)
    names = list(rows[0].keys()) if names is None else list(names)

    def write(fh):
        w = csv.DictWriter(fh, fieldnames=names, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow(row)
    return atomic_write(path, write, mode="w")


@dataclass
class SweepResult:
    """The points of a sweep, their results and a table of steady-state numbers.

    ``changes``, ``configs``, ``rows``: one per point (a row: :func:`ensemble_summary`
    of the point's runs, with the point's changes as columns). ``results``: each
    point's run at its own numerics.seed (with ``seeds`` = 1 its only run).
    ``seeds``: runs per point; ``seed_results`` and ``seed_rows``: every run, point
    after point (run j is point j // seeds at numerics.seed = the point's seed +
    j % seeds), a seed row holding "point", "numerics_seed", the point's changes and
    the run's own :func:`summarize` numbers.
    """

    changes: list
    configs: list
    results: list
    rows: list = field(default_factory=list)
    seeds: int = 1
    seed_results: list = field(default_factory=list)
    seed_rows: list = field(default_factory=list)

    def column(self, name):
        """The column ``name`` of the table, one value per point: shape (points,)."""
        return np.array([row[name] for row in self.rows])

    def seed_column(self, name):
        """The column ``name`` of the runs' rows, shape (points, seeds): row k holds
        point k's runs, at numerics.seed = its seed + 0, 1, ..."""
        return np.array([row[name] for row in self.seed_rows]).reshape(-1, self.seeds)

    def write_csv(self, path) -> Path:
        return write_table(path, self.rows)

    def write_seeds_csv(self, path) -> Path:
        """Every run's row (``seed_rows``) as a CSV table."""
        return write_table(path, self.seed_rows)

    def save(self, path) -> Path:
        """The table as .npz, with the configurations as JSON metadata."""
        path = Path(path)
        meta = {"configs": [c.to_dict() for c in self.configs], "changes": self.changes,
                "format": "refdem-sweep-1", **provenance(),
                "units": sweep_units(self.rows[0])}
        if self.seeds > 1:
            meta["seeds"] = self.seeds
        arrays = {}
        for name in self.rows[0]:
            values = self.column(name)
            if values.dtype.kind in "fiub":
                arrays[name] = values
        text = np.array(json.dumps(meta, default=str))
        return atomic_write(path, lambda fh: np.savez(fh, meta=text, **arrays))


def _field_value(config: DamperConfig, name: str):
    """The value of a dotted configuration field (e.g. "excitation.frequency"), or NaN if
    name is not a field (a label such as a figure's "curve")."""
    value = config
    for part in name.split("."):
        if not hasattr(value, part):
            return float("nan")
        value = getattr(value, part)
    return value


def _tabulate(points, runs, results, seeds, n_blocks) -> SweepResult:
    """The :class:`SweepResult` of finished runs: a row per run (point, numerics_seed, the
    point's changes, :func:`summarize`) and a row per point (its changes,
    :func:`ensemble_summary` of its runs)."""
    changes = [p[0] for p in points]
    configs = [p[1] for p in points]
    columns = list(dict.fromkeys(name for ch in changes for name in ch))   # union, in order

    def labels(k, config):
        # a column a point's changes lack: the point's own value of that field, else NaN
        row = {name.replace(".", "_"): changes[k][name] if name in changes[k]
               else _field_value(config, name) for name in columns}
        row.setdefault("excitation_frequency", config.excitation.frequency)
        return row

    summaries = [summarize(res, n_blocks=n_blocks) for res in results]
    seed_rows = []
    for j, (_, run_config) in enumerate(runs):
        row = {"point": j // seeds, "numerics_seed": None, **labels(j // seeds, run_config)}
        row["numerics_seed"] = run_config.numerics.seed    # the run's, not the point's
        seed_rows.append({**row, **summaries[j]})
    rows = [{"point": k, **labels(k, cfg),
             **ensemble_summary(summaries[k * seeds:(k + 1) * seeds])}
            for k, cfg in enumerate(configs)]
    return SweepResult(changes=changes, configs=configs, results=results[::seeds], rows=rows,
                       seeds=seeds, seed_results=results, seed_rows=seed_rows)
