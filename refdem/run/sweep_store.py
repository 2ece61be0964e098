"""A sweep's files (refdem.run.sweep): the store of points, batch states, progress, manifest.

Every finished point is one file of the store, DIR/points/<id>.npz (the id:
refdem.run.sweep_plan.point_id), loaded by :func:`load_points` and checked against
its name (:func:`_load_point`; a :class:`CheckpointError` otherwise). DIR/sweep.json,
the manifest (:func:`sweep_manifest`, :func:`check_manifest`), records the sweep's
definition and its points. Each running batch keeps its whole-state checkpoint
``batch-<tag>.partial.npz`` with the list of its points beside it
(:func:`batch_state_file`, :func:`drop_batch_state`), found again by
:func:`_partial_batches` when an interrupted sweep starts again; each running
worker writes its batch's progress to DIR/.running-<k>.json (:func:`_write_progress`,
:func:`_read_progress`). The sweep's directory is locked while it runs (:func:`_lock_out`).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import sys
from pathlib import Path

from refdem.model.params import DamperConfig
from refdem.run.backend import backend_label
from refdem.run.files import LOCK_NAME, DirectoryLock, atomic_write_text
from refdem.run.results import SimulationResult, provenance
from refdem.run.sweep_table import SWEEP_UNITS, sweep_units


class CheckpointError(RuntimeError):
    """A checkpoint file or directory that cannot be trusted."""


#: Seconds between a worker's progress files, and between the sweep's progress lines.
PROGRESS_EVERY = 30.0


def _write_progress(path, partial_results):
    """Write {"t": simulated time reached, "duration": ...} for a running batch, atomically:
    the time of the systems still running (the latest of all: in a run-until-steady batch
    a system that left is stopped at its own end, earlier)."""
    try:
        t = max((float(r.t[-1]) for r in partial_results if len(r.t)), default=0.0)
        duration = max(r.config.numerics.max_time for r in partial_results)
        atomic_write_text(path, json.dumps({"t": t, "duration": duration}))
    except (OSError, IndexError, AttributeError, ValueError):
        pass  # progress is best effort: never stop a run for it


def _read_progress(path) -> float:
    """Fraction (0-1) of a running batch done, from its progress file; 0 if there is none yet."""
    try:
        data = json.loads(Path(path).read_text())
        return min(max(float(data["t"]) / float(data["duration"]), 0.0), 1.0)
    except (OSError, ValueError, KeyError, TypeError, ZeroDivisionError):
        return 0.0


def _save_points(batch_results, point_files):
    """Write each finished point to its file in the store (best effort: a worker whose
    store is not reachable, e.g. a cluster node without the shared file system, leaves
    it to the sweep)."""
    for res, path in zip(batch_results, point_files or ()):
        path = Path(path)
        if path.parent.is_dir():
            with contextlib.suppress(OSError):
                res.save(path)


def _batch_tag(batch_ids) -> str:
    """Name of a batch's files in the store: a hash of its point ids, in order."""
    return hashlib.sha256(" ".join(batch_ids).encode()).hexdigest()[:16]


def _lock_out(out_dir: Path):
    """The sweep's lock on its own directory: a refdem.run.files.DirectoryLock, or nothing
    when this process already holds it (refdem sweep locks DIR for the whole command)."""
    try:
        owner = json.loads((out_dir / LOCK_NAME).read_text())
    except (OSError, ValueError):
        owner = None
    if (isinstance(owner, dict) and owner.get("pid") == os.getpid()
            and owner.get("host") == socket.gethostname()):
        return contextlib.nullcontext()
    return DirectoryLock(out_dir, "refdem.run.sweep (" + " ".join(sys.argv) + ")")


def _load_point(path: Path, config: DamperConfig) -> SimulationResult:
    try:
        res = SimulationResult.load(path)
    except Exception as exc:  # any unreadable file is reported, never skipped
        raise CheckpointError(f"checkpoint {path} cannot be read ({type(exc).__name__}: {exc}); "
                              "delete it to recompute that point") from exc
    if res.config != config or not res.complete:
        raise CheckpointError(f"checkpoint {path} holds a different or incomplete run than its "
                              "name says; delete it to recompute that point")
    return res


def _partial_batches(store_dir: Path, ids, todo, max_batch) -> list:
    """Batches of ``todo`` (point indices) whose saved state is in the store (a sweep
    interrupted before), to be run again as they were so that they continue from it;
    the saved state of a batch whose points are all done is removed, and so is the list
    of points of a batch that saved no state."""
    free: dict[str, list[int]] = {}
    for i in todo:
        free.setdefault(ids[i], []).append(i)
    done_ids = set(ids) - set(free)
    batches = []
    for sidecar in sorted(store_dir.glob("batch-*.partial.json")):
        try:
            batch_ids = json.loads(sidecar.read_text())["points"]
            if not isinstance(batch_ids, list) or not all(isinstance(x, str) for x in batch_ids):
                continue
        except (OSError, ValueError, KeyError, TypeError):
            continue
        state = sidecar.with_suffix(".npz")
        if sidecar.name != f"batch-{_batch_tag(batch_ids)}.partial.json":
            continue
        if not state.exists() or all(pid in done_ids or (store_dir / f"{pid}.npz").exists()
                                     for pid in batch_ids):
            for f in (state, sidecar):   # stale: no state was saved, or every point is done
                with contextlib.suppress(OSError):
                    f.unlink()
            continue
        if (len(batch_ids) <= max_batch
                and all(len(free.get(pid, ())) >= batch_ids.count(pid) for pid in batch_ids)):
            batches.append([free[pid].pop(0) for pid in batch_ids])
    return batches

def sweep_manifest(definition, changes, ids, backend_obj) -> dict:
    """What DIR/sweep.json records: the sweep's ``definition`` (JSON-able; None: the points'
    ``changes``), its backend, its points' ids, the provenance and each column's unit."""
    return {**(definition if definition is not None else {"changes": changes}),
            "backend": backend_label(backend_obj), "points": ids, **provenance(),
            "units": {**sweep_units({name.replace(".", "_") for ch in changes
                                     for name in ch}), **SWEEP_UNITS}}


def check_manifest(out_dir: Path, manifest: dict) -> None:
    """Write ``manifest`` (:func:`sweep_manifest`) to DIR/sweep.json, or, when the file is
    there, check that it lists the same points: a :class:`CheckpointError` when it is not
    JSON or lists others (DIR holds a different sweep)."""
    mpath = out_dir / "sweep.json"
    if not mpath.exists():
        atomic_write_text(mpath, json.dumps(manifest, indent=1, default=str))
        return
    try:
        old = json.loads(mpath.read_text())
    except ValueError as exc:
        raise CheckpointError(f"{mpath} is not valid JSON ({exc})") from exc
    if not isinstance(old, dict) or old.get("points") != manifest["points"]:
        raise CheckpointError(f"{out_dir} holds a different sweep (its sweep.json lists other "
                              "points: other values, or results of another version of the "
                              "simulator); use another output directory")


def point_file(store_dir: Path, pid: str) -> Path:
    """The file of the point ``pid`` (refdem.run.sweep_plan.point_id) in the store."""
    return store_dir / f"{pid}.npz"


def load_points(store_dir: Path, ids, configs) -> list:
    """The stored result of each point (ids and configs: one per point), None where the
    store has none; a file that cannot be trusted raises CheckpointError (:func:`_load_point`)."""
    results: list = [None] * len(configs)
    for i, (pid, cfg) in enumerate(zip(ids, configs)):
        path = point_file(store_dir, pid)
        if path.exists():
            results[i] = _load_point(path, cfg)
    return results


def batch_state_path(store_dir: Path, batch_ids) -> Path:
    """The whole-state checkpoint of the batch of points ``batch_ids`` (in order) in the store."""
    return store_dir / f"batch-{_batch_tag(batch_ids)}.partial.npz"


def batch_state_file(store_dir: Path, batch_ids) -> Path:
    """:func:`batch_state_path`, with the batch's list of point ids written beside it (the
    .json sidecar, best effort) so that :func:`_partial_batches` finds it again."""
    path = batch_state_path(store_dir, batch_ids)
    sidecar = path.with_suffix(".json")
    if not sidecar.exists():
        with contextlib.suppress(OSError):
            atomic_write_text(sidecar, json.dumps({"points": list(batch_ids)}))
    return path


def drop_batch_state(path: Path) -> None:
    """Remove a batch's state file and its sidecar (the batch finished or is split)."""
    for f in (path, path.with_suffix(".json")):
        with contextlib.suppress(OSError):
            f.unlink()
