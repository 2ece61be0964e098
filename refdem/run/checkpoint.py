"""Whole-state checkpoints of a run, so that an interrupted run continues exactly.

A run of refdem.run.simulate.simulate_batch given ``state_file=PATH`` writes
there, every ``checkpoint_every`` seconds of wall time and when it is
interrupted, everything its step loop carries from one step to the next:

* the State (t, particle positions, velocities and spins, primary x and v,
  systems and groups, and an integrator's history such as Gear's
  derivatives), the forces the last step evaluated (velocity Verlet's next
  step starts from them: they are at the *predicted* velocity, so they cannot
  be recomputed from the state), and the step count;
* the neighbour list (candidate pairs, the positions of its last build and
  the number of builds), so that the list is rebuilt at the same steps;
* what the observers hold: the energy ledger (E0, E, the integrals, the last
  powers), the largest overlap, the records so far and the snapshots taken
  and still to take; the wall time spent.

Started again with the same configurations, code and backend, the run
continues from the file and ends with a result bit-identical to an
uninterrupted run (tests/test_checkpoint.py). A file of other configurations,
of another version of the simulator's code or of another backend is never
used (:func:`matches`). The file is written by refdem.run.files.atomic_write,
so a crash while writing leaves the previous checkpoint. Format
``refdem-checkpoint-1``: an .npz of plain arrays plus a JSON header ``meta``
(no pickles).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from refdem.model.energy import LEDGER_TERMS
from refdem.model.forces import Forces
from refdem.model.integrate import GearHistory
from refdem.run.files import atomic_write

#: The format written (and the only one read).
FORMAT = "refdem-checkpoint-1"

_STATE_ARRAYS = ("pos", "vel", "omega", "x", "v", "system", "group")
_FORCE_ARRAYS = ("force", "torque", "primary_force", "power_damping_pp", "power_damping_pw",
                 "power_friction_pp", "power_friction_pw", "contact_energy")


class CheckpointFileError(ValueError):
    """A checkpoint file that cannot be read; the message names the file and the cause."""


def simulator_code_hash() -> str:
    """Hash of the source of the modules a run's result depends on: the model and the run
    layer's simulate, observers, results, analysis, packing and checkpoint (this module)."""
    from refdem.run.packing import MODEL_DIR, RUN_DIR, source_hash
    return source_hash(MODEL_DIR.rglob("*.py"), *(RUN_DIR / f"{name}.py" for name in (
        "simulate", "observers", "results", "analysis", "packing", "checkpoint")))


def identity(configs, backend_label: str, backend_code: str, snapshot_times) -> dict:
    """What a checkpoint must match to be continued: the configurations (DamperConfig.to_dict),
    the simulator's code, the backend (label and code) and the snapshot times."""
    return {"configs": [c.to_dict() for c in configs], "code": simulator_code_hash(),
            "backend": backend_label, "backend_code": backend_code,
            "snapshot_times": sorted(float(t) for t in snapshot_times)}


def capture(stepping, ledger_obs, recorder, snapshots) -> tuple[dict, dict]:
    """Everything a run carries from one step to the next (module docstring), as
    (meta: a JSON-able dict, arrays: {name: ndarray}): what :func:`save` writes and
    :func:`put` puts back; :func:`subset` keeps some of its systems."""
    state, forces, nl = stepping.state, stepping.forces, stepping.neighbors
    arrays = {f"state_{k}": getattr(state, k) for k in _STATE_ARRAYS}
    arrays.update({f"forces_{k}": getattr(forces, k) for k in _FORCE_ARRAYS})
    history = state.integrator_state
    if isinstance(history, GearHistory):
        arrays.update({f"gear_{k}": v for k, v in history._asdict().items()})
    elif history is not None:
        raise ValueError(f"cannot checkpoint an integrator history of type {type(history).__name__}")
    ref = nl.reference_positions
    arrays["nl_pairs"] = nl.pairs
    if ref is not None:
        arrays["nl_ref"] = ref
    led = ledger_obs.ledger
    arrays["ledger_energy0"] = led.energy0
    arrays["ledger_energy"] = led.energy           # evaluated now if it was pending
    arrays["ledger_last_powers"] = np.array(led._last_powers, dtype=float)
    arrays.update({f"ledger_total_{k}": led.totals[k] for k in LEDGER_TERMS})
    n = recorder.count
    arrays["rec_t"] = recorder.t[:n]
    arrays.update({f"rec_{k}": a[:, :n] for k, a in recorder.series.items()})
    taken = []
    for s, snaps in enumerate(snapshots.taken):
        taken.append([snap["t"] for snap in snaps])
        for k, snap in enumerate(snaps):
            for name in ("pos", "vel", "omega"):
                arrays[f"snap{s}_{k}_{name}"] = snap[name]
    meta = {"t": state.t, "steps": stepping.steps,
            "max_overlap": forces.max_overlap, "n_contacts": int(forces.n_contacts),
            "builds": nl.builds, "gear": isinstance(history, GearHistory),
            "peak_overlap": ledger_obs.peak_overlap, "records": n,
            "snapshots_left": list(snapshots.times), "snapshots_taken": taken}
    return meta, arrays


def save(path, ident: dict, stepping, ledger_obs, recorder, snapshots, wall: float,
         extra: dict | None = None) -> Path:
    """Write the whole state of a run (module docstring) to ``path``, atomically.

    ``ident``: :func:`identity`; stepping: the run's refdem.model.integrate.Stepping;
    ledger_obs, recorder, snapshots: its refdem.run.observers objects; wall: the wall
    time spent so far (s); extra: more JSON-able header entries (a run-until-steady
    batch's systems still running)."""
    meta, arrays = capture(stepping, ledger_obs, recorder, snapshots)
    meta.update({**ident, "format": FORMAT, "wall": wall, **(extra or {})})
    text = np.array(json.dumps(meta))
    return atomic_write(path, lambda fh: np.savez(fh, meta=text, **arrays))


#: Arrays of :func:`capture` with one row per particle, and with one entry per system
#: (``ledger_last_powers`` is (terms, systems), ``rec_*`` (systems, records)).
_PER_PARTICLE = tuple(f"state_{k}" for k in ("pos", "vel", "omega", "system", "group")) + (
    "forces_force", "forces_torque", "nl_ref") + tuple(
    f"gear_{k}" for k in GearHistory._fields if not k.startswith("primary_"))
_PER_SYSTEM = ("state_x", "state_v", "forces_primary_force", "forces_power_damping_pp",
               "forces_power_damping_pw", "forces_power_friction_pp", "forces_power_friction_pw",
               "forces_contact_energy", "ledger_energy0", "ledger_energy") + tuple(
    f"ledger_total_{k}" for k in LEDGER_TERMS) + tuple(
    f"gear_{k}" for k in GearHistory._fields if k.startswith("primary_"))


def subset(meta: dict, arrays: dict, keep) -> tuple[dict, dict]:
    """The (meta, arrays) of :func:`capture` for the systems ``keep`` only (indices, in
    the order they keep: system keep[j] becomes system j): their particles, groups,
    neighbour pairs (renumbered, in their order), ledger, records and snapshots. The
    systems of a batch never interact, so the kept systems continue exactly as they
    would have in the whole batch (refdem.run.simulate: systems that are steady leave
    a run-until-steady batch)."""
    keep = [int(s) for s in keep]
    system = arrays["state_system"]
    mask = np.isin(system, keep)
    new_system = np.full(int(system.max(initial=-1)) + 1 if len(system) else 0, -1, np.int64)
    for j, s in enumerate(keep):
        if s < len(new_system):
            new_system[s] = j
    groups = np.unique(arrays["state_group"][mask])
    out = {}
    for name, a in arrays.items():
        if name in _PER_PARTICLE:
            out[name] = a[mask]
        elif name in _PER_SYSTEM:
            out[name] = a[keep]
        elif name == "ledger_last_powers":
            out[name] = a[:, keep]
        elif name.startswith("rec_") and name != "rec_t":
            out[name] = a[keep]
        elif name == "nl_pairs":
            index = np.cumsum(mask) - 1
            both = mask[a[:, 0]] & mask[a[:, 1]] if len(a) else np.zeros(0, bool)
            out[name] = index[a[both]].astype(a.dtype)
        elif name.startswith("snap"):
            continue
        else:
            out[name] = a
    out["state_system"] = new_system[system[mask]]
    out["state_group"] = np.searchsorted(groups, arrays["state_group"][mask]).astype(np.int64)
    taken = meta["snapshots_taken"]
    for j, s in enumerate(keep):
        for k in range(len(taken[s])):
            for what in ("pos", "vel", "omega"):
                out[f"snap{j}_{k}_{what}"] = arrays[f"snap{s}_{k}_{what}"]
    return {**meta, "snapshots_taken": [taken[s] for s in keep]}, out


def read_meta(path) -> dict:
    """The JSON header of a checkpoint; :class:`CheckpointFileError` if the file cannot be read."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4)
    except OSError as exc:
        raise CheckpointFileError(f"checkpoint {path} cannot be read ({exc.strerror or exc})") from None
    if head != b"PK\x03\x04":
        raise CheckpointFileError(f"checkpoint {path} is not an .npz archive (truncated, or "
                                  "another kind of file)")
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise CheckpointFileError(f"checkpoint {path} cannot be read ({type(exc).__name__}: "
                                  f"{exc}); delete it to start the run afresh") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointFileError(f"checkpoint {path} is not a {FORMAT} file (format "
                                  f"{meta.get('format') if isinstance(meta, dict) else None!r})")
    return meta


def matches(meta: dict, ident: dict) -> bool:
    """True if a checkpoint's header is of the run ``ident`` (:func:`identity`)."""
    return all(meta.get(k) == v for k, v in ident.items())


def differences(meta: dict, ident: dict) -> list[str]:
    """What differs between a checkpoint's header and the run ``ident``, in words
    (the configuration fields first)."""
    out = []
    old, new = meta.get("configs") or [], ident["configs"]
    if len(old) != len(new):
        out.append(f"{len(old)} systems instead of {len(new)}")
    for a, b in zip(old, new):
        out += [f"{k} = {va!r} (now {vb!r})" for k, va, vb in _flat_diff(a, b)]
    for key, what in (("code", "the simulator's code"), ("backend", "the backend"),
                      ("backend_code", "the backend's code"), ("snapshot_times", "the snapshot times")):
        if meta.get(key) != ident[key]:
            out.append(f"{what} changed")
    return out


def _flat_diff(a, b, prefix=""):
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            yield from _flat_diff(a.get(k), b.get(k), f"{prefix}{k}.")
    elif a != b:
        yield prefix[:-1], a, b


def _arrays(path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as d:
            return {k: d[k] for k in d.files if k != "meta"}
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise CheckpointFileError(f"checkpoint {path} cannot be read ({type(exc).__name__}: "
                                  f"{exc}); delete it to start the run afresh") from None


def _state_from(meta, a, template, where="checkpoint"):
    try:
        history = (GearHistory(**{k: a[f"gear_{k}"] for k in GearHistory._fields})
                   if meta["gear"] else None)
        return template.replace(t=meta["t"], integrator_state=history,
                                **{k: a[f"state_{k}"] for k in _STATE_ARRAYS})
    except (KeyError, TypeError) as exc:
        raise CheckpointFileError(f"{where} is incomplete ({type(exc).__name__}: "
                                  f"{exc}); delete it to start the run afresh") from None


def save_state(path, state) -> Path:
    """A State alone (t, its arrays and an integrator's history) as an .npz that
    :func:`load_state` reads, written atomically: a run-until-steady batch's finished
    system keeps its final_state beside its result this way (refdem.run.simulate), so
    that a continued batch returns it as an uninterrupted one does."""
    history = state.integrator_state
    meta = {"format": FORMAT, "state_only": True, "t": float(state.t),
            "gear": isinstance(history, GearHistory)}
    arrays = {f"state_{k}": np.asarray(getattr(state, k)) for k in _STATE_ARRAYS}
    if isinstance(history, GearHistory):
        arrays.update({f"gear_{k}": v for k, v in history._asdict().items()})
    elif history is not None:
        raise ValueError(f"cannot save an integrator history of type {type(history).__name__}")
    text = np.array(json.dumps(meta))
    return atomic_write(path, lambda fh: np.savez(fh, meta=text, **arrays))


def load_state(path, template):
    """The State of a checkpoint (``template``: any State, whose class is used)."""
    return _state_from(read_meta(path), _arrays(path), template, f"checkpoint {path}")


def put(meta, a, stepping, ledger_obs, recorder, snapshots, where="checkpoint") -> None:
    """Put a captured state (:func:`capture`, :func:`subset`) into a freshly started run
    (the objects :func:`capture` takes, built for the same configurations)."""
    state = _state_from(meta, a, stepping.state, where)
    try:
        if state.pos.shape != stepping.state.pos.shape:
            raise ValueError(f"{len(state.pos)} particles, the run has {len(stepping.state.pos)}")
        forces = Forces(**{k: a[f"forces_{k}"] for k in _FORCE_ARRAYS},
                        max_overlap=meta["max_overlap"], n_contacts=meta["n_contacts"])
        nl = stepping.neighbors
        nl.pairs = a["nl_pairs"]
        nl._ref = a.get("nl_ref")
        nl.builds = meta["builds"]
        stepping.state, stepping.forces, stepping.steps = state, forces, meta["steps"]
        led = ledger_obs.ledger
        led.energy0, led._energy, led._now = a["ledger_energy0"], a["ledger_energy"], None
        led._last_powers = tuple(a["ledger_last_powers"])
        led.totals = {k: a[f"ledger_total_{k}"] for k in LEDGER_TERMS}
        ledger_obs.peak_overlap = meta["peak_overlap"]
        n = meta["records"]
        recorder.t[:n] = a["rec_t"]
        for k, arr in recorder.series.items():
            arr[:, :n] = a[f"rec_{k}"]
        recorder.count = n
        snapshots.times = list(meta["snapshots_left"])
        snapshots.taken = [[{"t": t, **{name: a[f"snap{s}_{k}_{name}"]
                                        for name in ("pos", "vel", "omega")}}
                            for k, t in enumerate(times)]
                           for s, times in enumerate(meta["snapshots_taken"])]
    except (KeyError, ValueError, TypeError, IndexError) as exc:
        raise CheckpointFileError(f"{where} is incomplete or does not fit this run "
                                  f"({type(exc).__name__}: {exc}); delete it to start afresh") from None


def restore(path, stepping, ledger_obs, recorder, snapshots) -> float:
    """Put a checkpoint's state into a freshly started run (the objects :func:`save`
    takes, built for the same configurations); returns the wall time it had spent."""
    meta, a = read_meta(path), _arrays(path)
    put(meta, a, stepping, ledger_obs, recorder, snapshots, f"checkpoint {path}")
    return float(meta["wall"])


class DeferredInterrupts:
    """A context manager under which SIGINT and SIGTERM only set :attr:`requested`; the
    run's checkpoint observer acts on it at the end of a step, where the state is whole
    (so that what it writes continues exactly), and raises KeyboardInterrupt.

    A repeated signal raises at once only when it comes ESCALATE_AFTER s or more after
    the first (a user pressing Ctrl-C again because the run did not stop): the signals
    that arrive together (a terminal's Ctrl-C to the whole process group and the pool's
    SIGTERM to its workers, a pool terminating its other workers) must not cut the save
    short. A signal the process ignores (SIG_IGN: a background job's SIGINT, a pool
    worker's) stays ignored. Outside the main thread (where Python cannot catch signals)
    it does nothing.

    A signal is deferred, never dropped: one that arrived after the block's last look at
    :attr:`requested` (the block ended normally without acting on it) is raised again
    when the block ends, to the handler restored then. A block that ends by an exception
    keeps it (KeyboardInterrupt: the request was acted on; another error, e.g. a guard's
    SimulationError, is what the caller must see). Dropped, the signal would leave a
    sweep's worker, told to stop just as its batch ended, waiting for more work instead of
    exiting (refdem.run.simulate looks once more at the end of a run, so that this is
    left to the last few instructions)."""

    SIGNALS = ("SIGINT", "SIGTERM")
    ESCALATE_AFTER = 2.0

    def __init__(self):
        self.requested = None
        self.first = None
        self._old = {}

    def _handler(self, signum, frame):
        import time
        now = time.monotonic()
        if self.requested is not None:
            if now - self.first >= self.ESCALATE_AFTER:
                raise KeyboardInterrupt
            return
        self.requested, self.first = signum, now

    def __enter__(self):
        import signal
        import threading
        if threading.current_thread() is threading.main_thread():
            for name in self.SIGNALS:
                sig = getattr(signal, name, None)
                if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
                    self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, exc_type, exc, tb):
        import signal
        caught = bool(self._old)
        for sig, old in self._old.items():
            signal.signal(sig, old if old is not None else signal.SIG_DFL)
        self._old = {}
        if caught and self.requested is not None and exc_type is None:
            if signal.getsignal(self.requested) in (signal.SIG_DFL, None):
                raise KeyboardInterrupt    # as inside the block: not a kill without cleanup
            signal.raise_signal(self.requested)   # not acted on: to the restored handler
        return False
