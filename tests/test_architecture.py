"""docs/architecture.md against the code: the table "paper equation -> function".

The tables of section "Paper equation -> function" are parsed out of the
document, so the document and this test cannot disagree. Every function
named there must exist, and must be *called* where the equation is used,
found by recording the code objects that run (sys.setprofile; nothing is
patched):

* Eqs. (4)-(8), (12), (13): refdem.model.forces.compute_forces on a bed with
  every kind of contact (particle pairs, floor, lid, curved side wall; mu > 0,
  so friction and torques are evaluated): the conformance kit's golden case
  ``forces_bed_table1``;
* Eqs. (9)-(11): building the scene (refdem.model.scene.scene_from_configs).
  Eq. (11) on the paper's Table 1 configuration (the side wall's constant
  is Table 1's K_pw times zeta(r, R)/sqrt(r/8)); Eqs. (9)-(10) only exist in
  the code where the Hertz constants are derived from elastic moduli (Table 1
  gives K directly), so they are traced from materials to the scene
  (refdem.model.params.contact_params_from_materials, DamperConfig,
  scene_from_configs), and the scene's constants are checked to be the values
  of those functions;
* Eqs. (1)-(3): one step of refdem.model.integrate.INTEGRATORS['velocity_verlet']
  on the reduced model (Eq. 3, N_U = 5) and on the full model (Eq. 2).
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys
from pathlib import Path

import numpy as np
import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "architecture.md"
SECTION = "Paper equation -> function"

#: Where each equation's functions must be called.
FORCES_EQS = {4, 5, 6, 7, 8, 12, 13}
SCENE_EQS = {9, 10, 11}
STEP_EQS = {1, 2, 3}


# ---------------------------------------------------------------------------
# The document
# ---------------------------------------------------------------------------

def _equations(label: str) -> set[int]:
    """'(4)' -> {4}; '(7), (8)' -> {7, 8}; '(1)-(3)' -> {1, 2, 3}."""
    eqs = set()
    for a, b in re.findall(r"\((\d+)\)(?:\s*-\s*\((\d+)\))?", label):
        eqs.update(range(int(a), int(b or a) + 1))
    return eqs


def parse_tables(text: str):
    """The tables of the section SECTION: a list of tables, each a list of
    (label, equations, [function names]) rows.

    A row's first cell is its equation label, its last cell the backticked
    fully qualified names of the functions.
    """
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines)
                  if line.startswith("## ") and SECTION in line), None)
    assert start is not None, f"{DOC.name}: no section '## ... {SECTION}'"
    end = next((i for i in range(start + 1, len(lines)) if lines[i].startswith("## ")), len(lines))
    tables, rows, in_table = [], [], False
    for line in lines[start + 1:end] + [""]:
        if line.startswith("|"):
            in_table = True
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
            if set(cells[0]) <= set("-: ") or not _equations(cells[0]):
                continue   # the header and the rule under it
            rows.append((cells[0], _equations(cells[0]), re.findall(r"`([^`]+)`", cells[-1])))
        elif in_table:
            tables.append(rows)
            rows, in_table = [], False
    return tables


TABLES = parse_tables(DOC.read_text(encoding="utf-8"))
#: (label, equations, function) for every function of every table.
ENTRIES = [(label, eqs, name) for table in TABLES for label, eqs, names in table for name in names]


def test_the_main_table_has_one_row_per_equation():
    assert len(TABLES) >= 1
    main = TABLES[0]
    labels = [label for label, _, _ in main]
    assert [sorted(eqs) for _, eqs, _ in main] == [[n] for n in range(1, 14)], labels
    for label, _, names in main:
        assert names, f"Eq. {label}: no function named"
        # "the one function"; Eq. (7) is two planes, floor and lid
        assert len(names) == (2 if label == "(7)" else 1), (label, names)


@pytest.mark.parametrize("label, eqs, name", ENTRIES, ids=[f"{e[0]} {e[2]}" for e in ENTRIES])
def test_row_belongs_to_one_place(label, eqs, name):
    assert name.startswith("refdem.model."), f"{name}: the equations live in refdem.model"
    assert eqs <= FORCES_EQS or eqs <= SCENE_EQS or eqs <= STEP_EQS, \
        f"row {label}: its equations are checked in different places; split the row"


# ---------------------------------------------------------------------------
# Names -> functions
# ---------------------------------------------------------------------------

def resolve(name: str):
    """The object of a fully qualified name: the longest importable module prefix, then attributes."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        for attr in parts[k:]:
            obj = getattr(obj, attr)
        return obj
    raise ImportError(name)


def code_of(name: str):
    obj = resolve(name)
    if isinstance(obj, property):
        obj = obj.fget
    obj = inspect.unwrap(obj)
    assert inspect.isfunction(obj), f"{name} is a {type(obj).__name__}, not a function"
    return obj.__code__


@pytest.mark.parametrize("name", sorted({e[2] for e in ENTRIES}))
def test_named_function_exists(name):
    code_of(name)


def test_every_refdem_name_in_the_document_exists():
    """Every backticked refdem.x.y of docs/architecture.md (walk-through included) resolves."""
    names = sorted(set(re.findall(r"`(refdem(?:\.[A-Za-z_]\w*)+)`", DOC.read_text(encoding="utf-8"))))
    assert len(names) > 20
    missing = []
    for name in names:
        try:
            resolve(name)
        except (ImportError, AttributeError) as exc:
            missing.append(f"{name} ({type(exc).__name__}: {exc})")
    assert not missing, "docs/architecture.md names what does not exist:\n" + "\n".join(missing)


# ---------------------------------------------------------------------------
# Tracing
# ---------------------------------------------------------------------------

def called(fn, *args, **kwargs):
    """(set of the code objects of every Python function called while fn runs, fn's result)."""
    seen = set()

    def profile(frame, event, arg):
        if event == "call":
            seen.add(frame.f_code)

    previous = sys.getprofile()
    sys.setprofile(profile)
    try:
        result = fn(*args, **kwargs)
    finally:
        sys.setprofile(previous)
    return seen, result


def test_tracing_sees_nested_calls_and_only_those():
    from refdem.model.contact import laws

    def run():
        return laws.normal_force(np.array([1e-6]), np.array([0.1]), 1e7, 1.0)

    seen, _ = called(run)
    assert laws.normal_force.__code__ in seen
    assert laws.friction_force.__code__ not in seen


def _case(name):
    from refdem.backends.conformance.cases import all_cases
    return next(c for c in all_cases() if c.name == name)


def _state(inputs):
    from refdem.model.state import State
    return State(float(inputs["t"]), inputs["pos"], inputs["vel"], inputs["omega"], inputs["x"],
                 inputs["v"], inputs["system"], inputs["group"])


def _scene(case):
    from refdem.model.scene import scene_from_configs
    return scene_from_configs(case.configs, case.dt)


@pytest.fixture(scope="module")
def bed():
    """The golden case forces_bed_table1: 27 grains, Table 1 contacts, reduced model (N_U = 5)."""
    case = _case("forces_bed_table1")
    return case, _state(case.inputs), _scene(case), case.inputs["pairs"]


def test_the_bed_has_every_contact_kind(bed):
    """Pairs, floor, lid and side wall in contact, friction on: else the trace proves little."""
    _, state, scene, pairs = bed
    r = scene.r
    rel = state.relative_positions()
    d = rel[pairs[:, 1]] - rel[pairs[:, 0]]
    assert np.any(2 * r - np.sqrt(np.einsum("ij,ij->i", d, d)) > 0), "no particle pair in contact"
    assert np.any(r - rel[:, 1] > 0), "no grain on the floor"
    assert np.any(rel[:, 1] + r - scene.lid_height[state.group] > 0), "no grain at the lid"
    rho = np.hypot(rel[:, 0], rel[:, 2])
    assert np.any(rho + r - scene.cavity_radius[state.group] > 0), "no grain at the side wall"
    assert scene.mu_pp > 0 and scene.mu_pw > 0


@pytest.fixture(scope="module")
def forces_trace(bed):
    from refdem.model.forces import compute_forces
    _, state, scene, pairs = bed
    seen, forces = called(compute_forces, state, scene, pairs)
    assert forces.n_contacts > 0 and np.any(forces.torque != 0.0)
    return seen


def _materials_config(case):
    """The bed's configuration with Hertz constants derived from elastic moduli (Eqs. 9-10)."""
    from refdem.model.params import (ContactModel, Particle, ParticleMaterial, WallMaterial,
                                     contact_params_from_materials)
    cfg = case.configs[0]
    grain = Particle(cfg.particle.diameter, ParticleMaterial(cfg.particle.material.density,
                                                             youngs_modulus=3.2e9, poisson_ratio=0.35))
    pp, pw = contact_params_from_materials(grain, WallMaterial(3.2e9, 0.35), alpha=0.077,
                                           friction=0.52)
    return cfg.replace(particle=grain, contacts=ContactModel(pp, pw))


@pytest.fixture(scope="module")
def scene_traces(bed):
    """(Table 1: scene_from_configs alone, materials: from the moduli to the scene, its scene)."""
    from refdem.model import params
    from refdem.model.scene import scene_from_configs
    case = bed[0]

    def cold(fn, *args):
        # the side-wall factor is solved once per (r, R) in a process (params._cylinder_factor):
        # trace a build that solves it, not one that finds it in the cache
        params._cylinder_factor.cache_clear()
        params._rule_time_step.cache_clear()
        return called(fn, *args)

    table1, scene = cold(scene_from_configs, case.configs, case.dt)
    assert scene.cavity_radius[0] > scene.r and case.configs[0].contacts.cylinder_stiffness == "exact"
    materials, m_scene = cold(lambda: scene_from_configs([_materials_config(case)], case.dt))
    return table1, materials, m_scene


@pytest.fixture(scope="module")
def step_traces(bed):
    """{equation: set of code objects} of one velocity-Verlet step, reduced (Eq. 3) and full (Eq. 2)."""
    from refdem.model.integrate import INTEGRATORS
    from refdem.model.neighbors import VerletList
    integ = INTEGRATORS["velocity_verlet"]
    out = {}
    for eq, case in ((3, bed[0]), (2, _case("forces_full_2x2"))):
        state, scene = _state(case.inputs), _scene(case)
        cfg = case.configs[0]
        if eq == 3:
            assert cfg.numerics.model == "reduced" and np.all(scene.multiplier == cfg.cavities.count > 1)
        else:
            assert cfg.numerics.model == "full" and np.all(scene.multiplier == 1)
        nl = VerletList.for_scene(scene, cfg.numerics.skin)
        forces = integ.init(state, scene, nl)
        seen, (new_state, _) = called(integ.step, state, forces, scene, nl)
        assert not np.array_equal(new_state.x, state.x)   # the primary system moved
        out[eq] = seen
    return out


def _where(eqs):
    """The traces an entry's equations are checked in: (trace name, equation) pairs."""
    out = []
    for eq in sorted(eqs):
        if eq in FORCES_EQS:
            out.append(("compute_forces", eq))
        elif eq == 11:
            out += [("scene (Table 1)", eq), ("scene (materials)", eq)]
        elif eq in SCENE_EQS:
            out.append(("scene (materials)", eq))
        elif eq == 1:
            out += [("step (reduced)", eq), ("step (full)", eq)]
        else:
            out.append(("step (full)" if eq == 2 else "step (reduced)", eq))
    return out


@pytest.mark.parametrize("label, eqs, name", ENTRIES, ids=[f"{e[0]} {e[2]}" for e in ENTRIES])
def test_named_function_is_called(label, eqs, name, request):
    code = code_of(name)
    traces = {}
    for where, _ in _where(eqs):
        if where == "compute_forces":
            traces[where] = request.getfixturevalue("forces_trace")
        elif where.startswith("scene"):
            table1, materials, _ = request.getfixturevalue("scene_traces")
            traces[where] = table1 if where == "scene (Table 1)" else materials
        else:
            steps = request.getfixturevalue("step_traces")
            traces[where] = steps[3] if where == "step (reduced)" else steps[2]
    not_called = [where for where, seen in traces.items() if code not in seen]
    assert not not_called, f"Eq. {label}: {name} is not called in {', '.join(not_called)}"


def test_hertz_sphere_cylinder_is_not_what_runs(scene_traces):
    """Sec. 3's note: the scene takes Eq. (11) through zeta and the flat-wall constant;
    the closed form with E*, hertz_sphere_cylinder, is not called."""
    table1, materials, _ = scene_traces
    code = code_of("refdem.model.contact.hertz.hertz_sphere_cylinder")
    assert code not in table1 and code not in materials
    assert code_of("refdem.model.contact.hertz.zeta") in table1


def test_scene_holds_the_values_of_eqs_9_to_11(bed, scene_traces):
    """The materials scene's constants are those of the functions the table names."""
    from refdem.model.contact.hertz import (combined_modulus, hertz_sphere_plane,
                                            hertz_sphere_sphere, zeta, zeta_flat)
    _, _, scene = scene_traces
    r, R = scene.r, float(scene.cavity_radius[0])
    e_star = combined_modulus(3.2e9, 0.35, 3.2e9, 0.35)
    assert scene.k_pp == pytest.approx(float(hertz_sphere_sphere(r, r, e_star)), rel=1e-15)
    assert scene.k_flat == pytest.approx(float(hertz_sphere_plane(r, e_star)), rel=1e-15)
    assert scene.k_side[0] == pytest.approx(scene.k_flat * zeta(r, R) / zeta_flat(r), rel=1e-14)
    assert scene.k_side[0] > scene.k_flat   # a concave wall is stiffer than a flat one
