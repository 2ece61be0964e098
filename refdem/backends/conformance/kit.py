"""Run the golden cases against a backend, compare with the stored references, report.

Error norms (one number per case and quantity):

* per-particle vectors (``force``, ``torque``, ``final_force``; (N, 3)):
  ``max_i |a_i - a_ref,i| / (|a_ref,i| + floor)``, the worst particle's
  error relative to its own force plus a floor (m g for forces): a grain
  whose force is wrong by a fraction of m g is caught however large the
  forces elsewhere in the bed (gravity applied twice or not at all fails);
* other arrays: ``max |a - a_ref| / max(max |a_ref|, floor)``, the largest
  error relative to the largest reference value, with a floor (below) so
  that an all-zero reference (friction with mu = 0) still catches a
  spurious non-zero result;
* ``n_contacts``: difference relative to the reference count;
  ``inputs_modified``: 1 if the backend wrote into its inputs (state,
  pairs, velocity overrides or scene arrays; it must be pure), else 0;
* ``t``: absolute difference in s.

Tolerances are stated per quantity in :data:`TOLERANCES`, with a float64
column (a correct double-precision implementation differs from the
reference only by the order of its floating-point sums: measured errors
are 1e-16 - 1e-13) and a float32 column for backends that compute in
single precision. The float32 values follow from the geometry: an overlap
of ~1e-6 m is the difference of positions of ~1e-2 m, so float32
(eps = 6e-8) loses ~1e-3 of it, and a Hertz force delta^(3/2) ~1.5e-3
(measured with the reference fed a state rounded to float32: 1.4e-3 for
the force, per particle; see docs/backends.md), so the float32 column is
1e-2 for every force-like quantity. Grazing contacts (overlap 1e-12 m) are below float32's
resolution: their case is float64 only and is skipped in the float32
column.
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from refdem import __version__
from refdem.backends.protocol import backend_name, check_backend, stepping_for
from refdem.backends.reference import REFERENCE
from refdem.model.energy import LEDGER_TERMS, EnergyLedger
from refdem.model.impact import impact_summary
from refdem.model.integrate import Stepping
from refdem.run.chunked import Observer, advance
from refdem.model.neighbors import VerletList
from refdem.model.scene import scene_from_configs
from refdem.model.state import State
from refdem.run.files import atomic_write, atomic_write_text
from refdem.backends.conformance import independent
from refdem.backends.conformance.cases import CaseSpec, all_cases, configs_from_json
from refdem.backends.conformance.independent import Check

GOLDEN_DIR = Path(__file__).with_name("golden")
PRECISIONS = ("float64", "float32")

#: quantity -> (float64 tolerance, float32 tolerance, floor of the normalisation, unit of the floor)
#: The floors are in units of the case's force scale F0 = m g (N), r (m), 1 m/s.
TOLERANCES = {
    # forces cases (force, torque: per particle; see the module docstring)
    "force": (1e-10, 1e-2, "F0"),
    "torque": (1e-10, 1e-2, "F0 r"),
    "primary_force": (1e-10, 1e-2, "F0"),
    "power_damping_pp": (1e-9, 1e-2, "F0 * 1 m/s"),
    "power_damping_pw": (1e-9, 1e-2, "F0 * 1 m/s"),
    "power_friction_pp": (1e-9, 1e-2, "F0 * 1 m/s"),
    "power_friction_pw": (1e-9, 1e-2, "F0 * 1 m/s"),
    "contact_energy": (1e-9, 1e-2, "F0 r"),
    "max_overlap": (1e-9, 1e-2, "1e-6"),
    "n_contacts": (0, 0, "1"),
    "inputs_modified": (0, 0, "-"),
    # step cases: the state after the steps, and the forces there
    "pos": (1e-12, 1e-5, "r"),
    "vel": (1e-9, 1e-3, "1 m/s"),
    "omega": (1e-9, 1e-3, "1 m/s / r"),
    "x": (1e-12, 1e-5, "r"),
    "v": (1e-9, 1e-3, "1 m/s"),
    "t": (1e-15, 1e-9, "s"),
    "final_force": (1e-9, 1e-2, "F0"),
    "final_primary_force": (1e-9, 1e-2, "F0"),
    # the energy ledger's integrals over the steps (refdem.model.energy.LEDGER_TERMS x systems):
    # through the backend's advance (Chunk.work) when it has one, else step by step
    "ledger_work": (1e-9, 1e-2, "0 J"),
    # impact cases
    "restitution": (1e-9, 1e-3, "1"),
    "contact_time": (1e-9, 1e-3, "t_ref"),
    "peak_overlap": (1e-9, 1e-3, "delta_ref"),
}
#: Trajectories amplify round-off (each contact is a stiff oscillator); over 100-200 steps
#: the float64 tolerances of the state are 1000 x those of a single step, the float32 ones
#: 10 x (TRAJECTORY_FACTOR_FLOAT32). Measured with the state rounded to float32 each
#: force evaluation: the errors grow from one step to 100-200 steps by x30 in vel and
#: x800 in pos, from single-step errors (vel 3.5e-7, pos 2.4e-11 r) far below the
#: single-step tolerances, so x10 leaves margin (docs/backends.md).
TRAJECTORY_FACTOR = 1000.0
TRAJECTORY_FACTOR_FLOAT32 = 10.0
TRAJECTORY_MIN_STEPS = 10

_FORCE_FIELDS = ("force", "torque", "primary_force", "power_damping_pp", "power_damping_pw",
                 "power_friction_pp", "power_friction_pw", "contact_energy", "max_overlap",
                 "n_contacts")
_STATE_FIELDS = ("pos", "vel", "omega", "x", "v", "t")
#: Quantities compared particle by particle (see the module docstring).
PER_PARTICLE = ("force", "torque", "final_force")


@dataclass
class Row:
    """One line of the report: a case, a quantity, its error and whether it passes."""

    case: str
    quantity: str
    error: float
    tol64: float
    tol32: float
    passed: bool
    note: str = ""
    skipped: bool = False


# ---------------------------------------------------------------- building blocks

def _state(inputs) -> State:
    return State(float(inputs["t"]), inputs["pos"].copy(), inputs["vel"].copy(),
                 inputs["omega"].copy(), inputs["x"].copy(), inputs["v"].copy(),
                 inputs["system"].copy(), inputs["group"].copy())


def _scales(scene):
    F0 = scene.m * 9.81
    return {"F0": F0, "F0 r": F0 * scene.r, "F0 * 1 m/s": F0, "r": scene.r, "1 m/s": 1.0,
            "1 m/s / r": 1.0 / scene.r, "1e-6": 1e-6, "1": 1.0, "s": None, "-": None,
            "t_ref": 0.0, "delta_ref": 0.0, "0 J": 0.0}


def _neighbors(scene):
    return VerletList.for_scene(scene, 0.1)


def _arrays_of(obj):
    """The ndarray fields of a State or Scene (to check that a backend leaves them alone)."""
    return {k: v for k, v in vars(obj).items() if isinstance(v, np.ndarray)}


def _run_forces(backend, case_inputs, scene):
    state = _state(case_inputs)
    pairs = case_inputs["pairs"].copy()
    kw = {}
    if "vel_override" in case_inputs:
        kw = dict(vel=case_inputs["vel_override"].copy(), omega=case_inputs["omega_override"].copy(),
                  v_primary=case_inputs["v_primary_override"].copy())
    inputs = {**{f"state.{k}": v for k, v in _arrays_of(state).items()},
              **{f"scene.{k}": v for k, v in _arrays_of(scene).items()}, "pairs": pairs, **kw}
    before = {k: np.array(v, copy=True) for k, v in inputs.items()}
    f = backend.compute_forces(state, scene, pairs, **kw)
    out = {k: np.asarray(getattr(f, k), float) for k in _FORCE_FIELDS}
    modified = any(not np.array_equal(before[k], inputs[k]) for k in before)
    out["inputs_modified"] = np.array(1.0 if modified else 0.0)
    return out


def _run_steps(backend, case_inputs, scene, steps):
    """``steps`` steps of the backend (in one ``advance`` call when it has one: the step
    loop runs it in a single chunk), with the energy ledger integrated over them."""
    stepping = _stepping(backend, case_inputs, scene)
    ledger = EnergyLedger()
    ledger.start(stepping.state, scene, stepping.forces)

    def observe(s):
        ledger.advance(s.state, s.scene, s.forces, s.scene.dt)

    def absorb(s, chunk):
        ledger.absorb(chunk.work, chunk.last_powers, s.state, s.scene, s.forces)

    advance(stepping, steps, (Observer(1, observe, absorb=absorb),))
    state, forces = stepping.state, stepping.forces
    out = {k: np.asarray(getattr(state, k), float) for k in _STATE_FIELDS}
    out["final_force"] = np.asarray(forces.force, float)
    out["final_primary_force"] = np.asarray(forces.primary_force, float)
    out["ledger_work"] = np.array([ledger.totals[k] for k in LEDGER_TERMS])
    return out


def _stepping(backend, case_inputs, scene) -> Stepping:
    """The case's initial state, stepped by the backend's own method (its step, and its
    advance when it has one; velocity Verlet with its forces when it has neither;
    refdem.backends.protocol)."""
    state = _state(case_inputs)
    return stepping_for(backend, state, scene, _neighbors(scene),
                        getattr(backend, "integrator", "velocity_verlet"))


def _run_impact(backend, case_inputs, scene, max_steps):
    """Integrate until the grains have touched and separated; restitution, contact time, peak overlap.

    The overlap is measured by the kit from the positions (Eqs. 6-8), not taken
    from the backend; its zero crossings are located by linear interpolation
    (refdem.model.impact.impact_summary; the run stops at the first sample out of contact).
    """
    stepping = _stepping(backend, case_inputs, scene)
    normal = case_inputs["normal"]
    r = scene.r
    R = float(scene.cavity_radius[0])

    def overlap_and_speed(s):
        if len(s.pos) == 2:
            d = s.pos[1] - s.pos[0]
            return 2 * r - np.linalg.norm(d), float(np.dot(s.vel[0] - s.vel[1], normal))
        p = s.pos[0]
        if normal[1] < 0:                                    # floor
            return r - p[1], float(np.dot(s.vel[0], normal))
        return np.hypot(p[0], p[2]) + r - R, float(np.dot(s.vel[0], normal))   # side wall

    ov, v_n = overlap_and_speed(stepping.state)
    ts, ovs, speeds = [stepping.state.t], [ov], [v_n]   # the series impact_summary reads
    touched = [False]

    def record(s):
        """After every step: the sample; True (stop) at the first sample out of contact."""
        ov, v_n = overlap_and_speed(s.state)
        touched[0] = touched[0] or ov > 0.0 >= ovs[-1]
        separated = touched[0] and ov <= 0.0 < ovs[-1]
        ts.append(s.state.t)
        ovs.append(ov)
        speeds.append(v_n)
        return separated

    if advance(stepping, max_steps, (Observer(1, record),)):
        # free flight after separation: the speed is constant (no gravity), so the
        # rebound speed is read at the first sample out of contact
        s = impact_summary(np.array(ovs), np.array(speeds), np.array(ts))
        return {"restitution": np.array(s.restitution),
                "contact_time": np.array(s.contact_time),
                "peak_overlap": np.array(s.max_overlap)}
    raise RuntimeError(f"impact did not end within {max_steps} steps")


def run_case(backend, spec: CaseSpec):
    """The backend's results for one case, as a dict of float64 arrays (same keys as the references)."""
    scene = scene_from_configs(spec.configs, spec.dt)
    if spec.kind == "forces":
        return _run_forces(backend, spec.inputs, scene)
    if spec.kind == "step":
        return _run_steps(backend, spec.inputs, scene, spec.steps)
    if spec.kind == "impact":
        return _run_impact(backend, spec.inputs, scene, spec.steps)
    raise ValueError(f"case kind = {spec.kind!r} is not allowed: must be forces, step or impact")


def error_norm(quantity, value, reference, scene) -> float:
    """The error of one quantity (see the module docstring)."""
    value = np.asarray(value, float)
    reference = np.asarray(reference, float)
    if value.shape != reference.shape:
        return float("inf")
    if not np.all(np.isfinite(value)):
        return float("inf")
    floor_name = TOLERANCES[quantity][2]
    floor = _scales(scene)[floor_name]
    if quantity in PER_PARTICLE and reference.ndim == 2:
        # each particle against its own vector plus the floor (see the module docstring)
        err = np.linalg.norm(value - reference, axis=1) / (np.linalg.norm(reference, axis=1) + floor)
        return float(np.max(err, initial=0.0))
    diff = float(np.max(np.abs(value - reference), initial=0.0))
    if floor_name in ("-", "s"):
        return diff
    scale = max(float(np.max(np.abs(reference), initial=0.0)), floor)
    return diff / scale if scale > 0 else diff


def tolerance(quantity, precision, kind, steps):
    t64, t32, _ = TOLERANCES[quantity]
    tol = t32 if precision == "float32" else t64
    if kind == "step" and steps >= TRAJECTORY_MIN_STEPS and quantity in TOLERANCES and \
            quantity not in ("t",):
        tol = tol * (TRAJECTORY_FACTOR if precision == "float64" else TRAJECTORY_FACTOR_FLOAT32)
    return tol


# ---------------------------------------------------------------- golden files

def _spec_json(spec: CaseSpec) -> dict:
    return {"name": spec.name, "kind": spec.kind, "description": spec.description,
            "steps": spec.steps, "dt": spec.dt, "extra": spec.extra,
            "configs": [c.to_dict() for c in spec.configs],
            "reference_backend": REFERENCE.name, "refdem_version": __version__}


def load_golden(directory=None) -> list[tuple[CaseSpec, dict]]:
    """The committed cases: (spec with its inputs, reference arrays), in the order of index.json."""
    directory = Path(directory) if directory is not None else GOLDEN_DIR
    index_path = directory / "index.json"
    if not index_path.exists():
        raise FileNotFoundError(f"no golden cases in {directory} (index.json missing); "
                                "run `refdem conformance --regenerate`")
    names = json.loads(index_path.read_text())["cases"]
    out = []
    for name in names:
        meta = json.loads((directory / f"{name}.json").read_text())
        with np.load(directory / f"{name}.npz") as data:
            inputs = {k[3:]: data[k] for k in data.files if k.startswith("in_")}
            refs = {k[4:]: data[k] for k in data.files if k.startswith("ref_")}
        spec = CaseSpec(meta["name"], meta["kind"], meta["description"],
                        configs_from_json(meta["configs"]), inputs, meta["steps"], meta["extra"])
        if abs(spec.dt - meta["dt"]) > 1e-15 * meta["dt"]:
            raise ValueError(f"golden case {name}: its configuration gives dt = {spec.dt!r}, the "
                             f"file says {meta['dt']!r} (the time-step rule changed: regenerate)")
        out.append((spec, refs))
    return out


def check(backend=REFERENCE, precision=None, cases=None, directory=None, progress=None) -> list[Row]:
    """Run every golden case (or those named in ``cases``) against ``backend``; one Row per quantity.

    ``precision`` ("float64" or "float32") picks the tolerance column; default the
    backend's ``precision`` attribute, else float64. A case that raises fails with
    the exception in its note.
    """
    check_backend(backend)
    precision = precision or getattr(backend, "precision", "float64")
    if precision not in PRECISIONS:
        raise ValueError(f"precision = {precision!r} is not allowed: must be one of {PRECISIONS}")
    golden = load_golden(directory)
    known = [s.name for s, _ in golden]
    if cases:
        unknown = sorted(set(cases) - set(known))
        if unknown:
            raise ValueError(f"cases = {unknown} are not golden cases: must be among {known}")
        golden = [(s, r) for s, r in golden if s.name in cases]
    rows = []
    for spec, refs in golden:
        t0 = time.perf_counter()
        if precision == "float32" and spec.extra.get("float32", True) is False:
            rows.append(Row(spec.name, "(float64 only)", float("nan"), float("nan"), float("nan"),
                            True, "not run in float32: its overlaps are below float32's "
                            "resolution", skipped=True))
            continue
        scene = scene_from_configs(spec.configs, spec.dt)
        try:
            got = run_case(backend, spec)
        except Exception as exc:  # noqa: BLE001 - a failing backend is reported, not fatal
            rows.append(Row(spec.name, "(run)", float("inf"), float("nan"), float("nan"), False,
                            f"{type(exc).__name__}: {exc}"[:200]))
            continue
        for q, ref in refs.items():
            err = error_norm(q, got.get(q, np.full_like(ref, np.nan)), ref, scene)
            tol = tolerance(q, precision, spec.kind, spec.steps)
            t64, t32 = tolerance(q, "float64", spec.kind, spec.steps), \
                tolerance(q, "float32", spec.kind, spec.steps)
            rows.append(Row(spec.name, q, err, t64, t32, bool(err <= tol)))
        if progress:
            progress(f"{spec.name}: {time.perf_counter() - t0:.2f} s")
    return rows


def passed(rows) -> bool:
    return bool(rows) and all(r.passed for r in rows)


def report(rows, backend=None, precision="float64", verbose=False) -> str:
    """The table: each case, each quantity (all of them with ``verbose``, else each case's worst
    margin and every failure), its error, the tolerances and pass/fail."""
    lines = []
    if backend is not None:
        lines.append(f"backend: {backend_name(backend)}   tolerance column: {precision}")
    head = f"{'case':40s} {'quantity':22s} {'error':>10s} {'tol f64':>9s} {'tol f32':>9s}  result"
    lines += [head, "-" * len(head)]
    by_case = {}
    for r in rows:
        by_case.setdefault(r.case, []).append(r)
    for case, rs in by_case.items():
        if verbose:
            shown = rs
        else:
            def margin(r):
                tol = r.tol32 if precision == "float32" else r.tol64
                return r.error / tol if tol > 0 else (0.0 if r.error == 0 else np.inf)
            shown = [r for r in rs if not r.passed] or [max(rs, key=margin)]
        for r in shown:
            lines.append(f"{case:40s} {r.quantity:22s} {r.error:10.2e} {r.tol64:9.1e} {r.tol32:9.1e}  "
                         f"{'skip' if r.skipped else 'pass' if r.passed else 'FAIL'}"
                         + (f"  {r.note}" if r.note else ""))
    n_fail = len({r.case for r in rows if not r.passed})
    n_skip = len({r.case for r in rows if r.skipped})
    lines.append("-" * len(head))
    lines.append(f"{len(by_case) - n_fail - n_skip} of {len(by_case) - n_skip} cases pass"
                 + (f", {n_skip} not run in this precision" if n_skip else "")
                 + ("" if verbose else " (worst quantity of each case shown; --verbose for all)"))
    return "\n".join(lines)


class GoldenDisagreement(ValueError):
    """The reference's numbers for a golden case disagree with its independent check
    (:func:`independent_checks`); ``failures`` holds the failing :class:`Check` rows."""

    def __init__(self, failures):
        self.failures = list(failures)
        cases = sorted({c.case for c in self.failures})
        one = len(cases) == 1
        lines = [f"refusing to write the golden cases: {len(cases)} case{'' if one else 's'} "
                 f"({', '.join(cases)}) {'disagrees' if one else 'disagree'} with "
                 f"{'its' if one else 'their'} independent checks (nothing was written):"]
        lines += [f"  {c}" for c in self.failures]
        super().__init__("\n".join(lines))


class _Scales:
    """The two numbers of a scene that the kit's error norms read (m, r), from the
    independent constants, so that the comparison does not go through refdem's Scene."""

    def __init__(self, C):
        self.m, self.r = C.m, C.r


def independent_checks(spec: CaseSpec, refs: dict) -> list[Check]:
    """Compare a case's reference numbers with what does not come from the reference.

    * the time step: ``spec.dt`` (refdem's rule) against the rule computed by
      :mod:`refdem.backends.conformance.independent` from the configuration
      (tolerance CLOSED_FORM_TOLERANCES["dt"]);
    * every reference quantity against the independent implementation
      (``independent.run_case``: its own constants, laws, velocity Verlet, ledger and
      impact analysis), in the kit's error norm with the kit's float64 tolerance, the
      one any backend must meet;
    * the closed forms and identities of ``independent.closed_form_checks``.

    Returns one :class:`Check` per comparison; ``[c for c in checks if not c.passed]``
    are the disagreements.
    """
    C = independent.constants(spec.configs)
    checks = [Check(spec.name, "dt", "the time-step rule computed from the configuration "
                    "(independent)", float(spec.dt), C.dt, abs(float(spec.dt) / C.dt - 1.0),
                    independent.CLOSED_FORM_TOLERANCES["dt"], "relative difference")]
    other = independent.run_case(spec, dt=float(spec.dt))
    scales = _Scales(C)
    for q, ref in refs.items():
        ref = np.asarray(ref, float)
        got = np.asarray(other[q], float)
        err = error_norm(q, got, ref, scales)
        if got.shape == ref.shape and ref.size:
            k = int(np.argmax(np.abs(got - ref).ravel()))
            where = "" if ref.ndim == 0 else str([int(i) for i in np.unravel_index(k, ref.shape)])
            value, expected = float(ref.ravel()[k]), float(got.ravel()[k])
        else:
            where, value, expected = "", float("nan"), float("nan")
        checks.append(Check(spec.name, q + where, "the independent implementation "
                            "(refdem.backends.conformance.independent)", value, expected, err,
                            tolerance(q, "float64", spec.kind, spec.steps),
                            "kit error norm (docs/backends.md)"))
    return checks + independent.closed_form_checks(spec, refs)


def regenerate(directory=None, cases=None) -> list[str]:
    """Recompute the references with the reference backend and write them; say what changed.

    Returns lines: per case "new", "unchanged", "inputs changed" or the largest change
    of each reference quantity (in the kit's error norm), and "removed" for cases that
    no longer exist. ``cases`` limits the regeneration to those names.

    Before anything is written, every case's new references go through
    :func:`independent_checks`; if one disagrees, :class:`GoldenDisagreement` (a
    ValueError) is raised naming each case, quantity, the two values, the error and the
    tolerance, and no file is written.
    """
    directory = Path(directory) if directory is not None else GOLDEN_DIR
    directory.mkdir(parents=True, exist_ok=True)
    old = {}
    if (directory / "index.json").exists():
        try:
            old = {s.name: (s, r) for s, r in load_golden(directory)}
        except (OSError, ValueError, KeyError) as exc:
            old = {}
            # the report below then calls every case new: worth telling whoever regenerates
            warnings.warn(f"the old golden cases in {directory} are unreadable ({exc}); writing "
                          "them afresh (the report cannot say what changed)", RuntimeWarning,
                          stacklevel=2)
    specs = all_cases()
    if cases:
        unknown = sorted(set(cases) - {s.name for s in specs})
        if unknown:
            raise ValueError(f"cases = {unknown} are not defined in refdem.backends.conformance.cases")
    computed = [(spec, run_case(REFERENCE, spec)) for spec in specs
                if not cases or spec.name in cases]
    failures = [c for spec, refs in computed for c in independent_checks(spec, refs)
                if not c.passed]
    if failures:
        raise GoldenDisagreement(failures)
    lines = []
    for spec, refs in computed:
        scene = scene_from_configs(spec.configs, spec.dt)
        if spec.name not in old:
            lines.append(f"{spec.name}: new")
        else:
            o_spec, o_refs = old[spec.name]
            same_inputs = (set(o_spec.inputs) == set(spec.inputs) and all(
                np.array_equal(o_spec.inputs[k], spec.inputs[k]) for k in spec.inputs))
            if not same_inputs:
                lines.append(f"{spec.name}: inputs changed")
            changes = {q: error_norm(q, refs[q], o_refs[q], scene) if q in o_refs else float("inf")
                       for q in refs}
            moved = {q: e for q, e in changes.items() if e > 0}
            lines.append(f"{spec.name}: unchanged" if not moved else
                         f"{spec.name}: changed " + ", ".join(f"{q} {e:.2e}" for q, e in moved.items()))
        arrays = {f"in_{k}": np.asarray(v) for k, v in spec.inputs.items()}
        arrays.update({f"ref_{k}": np.asarray(v) for k, v in refs.items()})
        atomic_write(directory / f"{spec.name}.npz", lambda fh: np.savez_compressed(fh, **arrays))
        atomic_write_text(directory / f"{spec.name}.json", json.dumps(_spec_json(spec), indent=1) + "\n")
    names = [s.name for s in specs]
    missing = [n for n in names if not (directory / f"{n}.npz").exists()]
    if missing:
        raise FileNotFoundError(f"golden cases {missing} are missing in {directory}: regenerate them")
    for name in ([] if cases else sorted(set(old) - set(names))):
        lines.append(f"{name}: removed")
        for ext in (".json", ".npz"):
            (directory / f"{name}{ext}").unlink(missing_ok=True)
    atomic_write_text(directory / "index.json", json.dumps({"cases": names}, indent=1) + "\n")
    return lines
