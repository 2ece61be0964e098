"""The golden data against what is not the reference (refdem.backends.conformance.independent).

* the independent implementation builds its constants from the configuration
  alone: it imports only the standard library, NumPy and SciPy, and runs with
  every physics method and property of the configuration classes poisoned;
  its constants equal those of refdem's Scene to round-off;
* every committed golden case agrees with it (the kit's float64 tolerances,
  the ones a backend must meet) and with the closed forms and identities
  that apply to it;
* its own closed forms are right: the Hertz contact-time integral, the
  cylinder factor of Eq. (11) (against refdem's and its flat limit), the
  exact Hertz-Tsuji impact against the closed-form restitution;
* ``regenerate`` refuses to write golden data computed by a mutated
  reference (side wall given the flat-wall stiffness, N_U + 1, the pair
  damping mass m instead of m/2), naming the case, the quantity, both
  values and the tolerance, and writes nothing; the CLI exits with status 1,
  also when the mutant is an edit of a copy of the source.

Every tolerance is written next to the value measured on this repository.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.special import beta

import refdem.backends.conformance.kit as kit
import refdem.model.params as params
from refdem.backends.conformance import (GOLDEN_DIR, GoldenDisagreement, all_cases,
                                         independent_checks, load_golden, regenerate)
from refdem.backends.conformance import independent as ind
from refdem.cli.main import main
from refdem.model.contact.hertz import cylinder_stiffness_factor
from refdem.model.scene import scene_from_configs

GOLDEN = {spec.name: (spec, refs) for spec, refs in load_golden()}
MODULE = Path(ind.__file__)

#: Scene field -> Constants field.
SCENE_FIELDS = {"r": "r", "m": "m", "inertia": "inertia", "k_pp": "k_pp", "c_pp": "c_pp",
                "mu_pp": "mu_pp", "m_t_pp": "m_t_pp", "k_flat": "k_flat", "c_flat": "c_flat",
                "mu_pw": "mu_pw", "m_t_pw": "m_t_pw", "gravity": "gravity",
                "cavity_radius": "cavity_radius", "lid_height": "lid_height", "k_side": "k_side",
                "c_side": "c_side", "group_system": "group_system",
                "primary_mass": "primary_mass", "primary_damping": "primary_damping",
                "primary_stiffness": "primary_stiffness", "amplitude": "amplitude",
                "drive_angular_frequency": "drive", "multiplier": "multiplier",
                "sin_phase": "sin_phase"}


# ------------------------------------------------------------------ independence

def test_the_independent_module_imports_only_stdlib_numpy_scipy():
    import sys
    tree = ast.parse(MODULE.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "no relative imports"
            names.add(node.module)
    roots = {n.split(".")[0] for n in names}
    allowed = set(sys.stdlib_module_names) | {"numpy", "scipy", "__future__"}
    assert roots <= allowed, roots - allowed
    assert "refdem" not in roots


def _poison(monkeypatch):
    """Every method and property of the configuration classes that computes physics raises."""
    def boom(*a, **k):
        raise AssertionError("the independent implementation called refdem's physics")
    for cls, names in ((params.DamperConfig, ("time_step", "time_step_check", "check_time_step")),
                       (params.ContactModel, ("wall_stiffness", "damping_masses", "scaled"))):
        for name in names:
            monkeypatch.setattr(cls, name, boom)
    for cls, names in ((params.Particle, ("radius", "mass", "moment_of_inertia")),
                       (params.Excitation, ("angular_frequency",)),
                       (params.PrimarySystem, ("natural_frequency", "damping_ratio")),
                       (params.DamperConfig, ("particles_per_cavity", "total_particles",
                                              "mass_ratio"))):
        for name in names:
            monkeypatch.setattr(cls, name, property(boom))
    monkeypatch.setattr(params, "_cylinder_factor", boom)
    monkeypatch.setattr(params, "_rule_time_step", boom)


def test_poisoning_is_effective(monkeypatch):
    # the poison itself bites: without it the checks below would prove nothing
    spec, _ = GOLDEN["impact_side_wall_1ms"]
    _poison(monkeypatch)
    with pytest.raises(AssertionError, match="refdem's physics"):
        scene_from_configs(spec.configs, 2e-6)
    with pytest.raises(AssertionError, match="refdem's physics"):
        spec.dt


@pytest.mark.parametrize("name", ["forces_bed_table1", "forces_full_2x2", "impact_side_wall_1ms",
                                  "forces_bed_flat_fixed_slip_particle_mass",
                                  "trajectory_prescribed_rebuilds_400"])
def test_the_independent_implementation_reads_the_configuration_as_data(name, monkeypatch):
    spec, refs = GOLDEN[name]
    dt = spec.dt
    expected = ind.run_case(spec, dt)
    ind.cylinder_factor.cache_clear()
    _poison(monkeypatch)
    C = ind.constants(spec.configs)
    assert abs(C.dt / dt - 1) < 1e-14      # measured 4.6e-16 (the rule, computed here)
    got = ind.run_case(spec, dt)            # the same numbers without refdem's physics
    for q in expected:
        assert np.array_equal(got[q], expected[q]), q
    assert ind.closed_form_checks(spec, refs)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_constants_equal_the_scene_constants(name):
    spec, _ = GOLDEN[name]
    C = ind.constants(spec.configs)
    scene = scene_from_configs(spec.configs, spec.dt)
    for s_name, c_name in SCENE_FIELDS.items():
        a = np.asarray(getattr(C, c_name), float)
        b = np.asarray(getattr(scene, s_name), float)
        assert a.shape == b.shape, s_name
        rel = np.abs(a - b) / np.maximum(np.abs(b), 1e-300)
        # measured on the golden cases: 0 for every field but the side wall's (the same
        # IEEE operations; 1e-15 allows a few ulps of reordering), whose zeta comes from
        # quadrature here and from Carlson's R_D in refdem: k_side 4.2e-16, c_side 2.7e-16
        assert np.all(rel <= (2e-15 if s_name in ("k_side", "c_side") else 1e-15)), \
            (s_name, a, b)
    assert C.no_attraction is scene.no_attraction and C.prescribed is scene.prescribed
    assert C.slip_speed == scene.slip_speed
    assert C.ramp_factor == scene.slip_ramp_factor
    assert abs(C.dt / spec.dt - 1) <= 1e-14          # measured 4.6e-16


def test_the_constants_follow_the_conventions():
    # the damping mass convention, the flat side wall and the multiplier per model,
    # each against its formula (not against refdem)
    spec, _ = GOLDEN["forces_bed_flat_fixed_slip_particle_mass"]
    C = ind.constants(spec.configs)
    m = math.pi / 6 * 0.006 ** 3 * 1190.0
    assert C.m == m and C.inertia == 0.4 * m * 0.003 ** 2
    assert C.c_pp == pytest.approx(0.077 * math.sqrt(m * 1.0e7), rel=1e-15)   # "particle": m
    assert C.k_side == (C.k_flat,)                                            # "flat"
    assert C.multiplier == (1.0,) and C.slip_speed == 1e-3                   # prescribed
    C = ind.constants(GOLDEN["forces_bed_table1"][0].configs)
    assert C.c_pp == pytest.approx(0.077 * math.sqrt(0.5 * m * 1.0e7), rel=1e-15)   # m/2
    assert C.multiplier == (5.0,)                                            # reduced: N_U
    assert C.m_t_pp == pytest.approx(m / 7, rel=1e-15) and C.m_t_pw == pytest.approx(2 * m / 7, rel=1e-15)
    # K_cyl/K_flat at R/r = 8.5 (the lattice bed's cavity): above 1, near 1 + r/(4R)
    R = C.cavity_radius[0]
    assert 1 + 0.003 / (4 * R) < C.k_side[0] / C.k_flat < 1 + 0.003 / (2 * R)
    assert ind.constants(GOLDEN["forces_full_2x2"][0].configs).multiplier == (1.0, 1.0)


# ------------------------------------------------------------------ the golden data

def _margin(c):
    return c.error / c.tolerance if c.tolerance > 0 else (0.0 if c.error == 0 else math.inf)


@pytest.mark.parametrize("name", sorted(GOLDEN))
def test_every_golden_case_agrees_with_its_independent_checks(name):
    spec, refs = GOLDEN[name]
    checks = independent_checks(spec, refs)
    bad = [str(c) for c in checks if not c.passed]
    assert not bad, "\n".join(bad)
    # every reference quantity was compared with the independent implementation
    compared = {c.quantity.split("[")[0] for c in checks if "independent implementation" in c.against}
    assert compared == set(refs)
    # round-off only against the independent implementation, measured on these cases:
    # forces 1.2e-15 (forces_full_2x2, torque), one step 6.2e-16, impacts 1.0e-15,
    # trajectories 2.7e-12 (trajectory_prescribed_rebuilds_400, final_force; 5.4e-12 when
    # the independent side runs at its own dt, 4.6e-16 apart): the kit's tolerances
    # (1e-10 ... 1e-6) are far above; these bounds are about x 10 the measured
    worst = max(c.error for c in checks if "independent implementation" in c.against)
    assert worst <= (5e-11 if name.startswith("trajectory") else 1e-14), worst
    if spec.kind == "impact":
        assert {c.quantity for c in checks if "impact" in c.against} == \
            {"restitution", "contact_time", "peak_overlap"}


def test_the_closed_forms_cover_the_cases_they_apply_to():
    counts = {name: [c.quantity for c in ind.closed_form_checks(*GOLDEN[name])] for name in GOLDEN}
    assert all(counts[n] for n in GOLDEN)                  # every case has at least one
    # the seven isolated grains of the grazing case, force and torque each
    assert sum(q.startswith(("force[", "torque[")) for q in counts["forces_grazing_sticking_free"]) == 14
    assert "x[0]" in counts["trajectory_prescribed_rebuilds_400"]
    assert counts["forces_full_2x2"] == ["primary_force[0]", "primary_force[1]"]
    for name, (spec, _) in GOLDEN.items():             # the energy balance of every step case
        if spec.kind == "step":
            assert [q for q in counts[name] if q.startswith("ledger_work")] == \
                [f"ledger_work[:, {s}]" for s in range(len(spec.inputs["x"]))]


def test_the_restitution_map_of_the_e001_case_and_a_wrong_alpha():
    spec, refs = GOLDEN["forces_bed_mu2_e001_no_attraction"]
    checks = [c for c in ind.closed_form_checks(spec, refs) if c.quantity.startswith("alpha")]
    assert [c.quantity for c in checks] == ["alpha (pair)", "alpha (floor)"]
    assert all(c.passed for c in checks)          # measured 2.1e-12 against 1e-9
    # the attractive convention's alpha for e = 0.01 (sqrt 5 ln(100)/sqrt(pi^2 + ln^2 100),
    # 1.85) in a clamped scene gives e = 0.173 instead: refused
    wrong = math.sqrt(5) * math.log(100) / math.sqrt(math.pi ** 2 + math.log(100) ** 2)
    cm = spec.configs[0].contacts.scaled(alpha=wrong)
    bad = dataclasses.replace(spec, configs=[spec.configs[0].replace(contacts=cm)])
    errors = [c.error for c in ind.closed_form_checks(bad, refs) if c.quantity.startswith("alpha")]
    assert min(errors) > 0.1, errors


@pytest.mark.parametrize("name", ["step_bed_1", "trajectory_bed_200"])
def test_the_energy_balance_catches_a_ledger_booked_without_the_multiplier(name):
    # the grains' damping and friction booked once instead of N_U = 5 times: the balance
    # is then off by 4/5 of the grains' dissipation (measured 0.799 and 0.799 against the
    # tolerance 1.5e-2; the correct ledger gives 5.5e-3 and 1.0e-3)
    spec, refs = GOLDEN[name]
    bad = dict(refs, ledger_work=refs["ledger_work"] * np.array([[1], [1], [.2], [.2], [.2], [.2]]))
    good = [c for c in ind.closed_form_checks(spec, refs) if c.quantity.startswith("ledger")]
    wrong = [c for c in ind.closed_form_checks(spec, bad) if c.quantity.startswith("ledger")]
    assert all(c.passed for c in good) and not any(c.passed for c in wrong)
    assert all(c.error > 0.5 for c in wrong), [c.error for c in wrong]


def test_closed_form_margins_are_what_the_docs_say():
    # the measured errors the tolerances of CLOSED_FORM_TOLERANCES quote (x 2-3 margin):
    # restitution 7.9e-4, contact time 1.5e-4, peak overlap 3.9e-4 (relative)
    worst = {}
    for name, (spec, refs) in GOLDEN.items():
        if spec.kind == "impact":
            for c in ind.closed_form_checks(spec, refs):
                worst[c.quantity] = max(worst.get(c.quantity, 0.0), c.error)
    assert 7.0e-4 < worst["restitution"] < 8.0e-4          # measured 7.905e-4
    assert 1.4e-4 < worst["contact_time"] < 1.6e-4         # measured 1.492e-4
    assert 3.8e-4 < worst["peak_overlap"] < 3.9e-4         # measured 3.846e-4
    for q, w in worst.items():
        assert 2.0 <= ind.CLOSED_FORM_TOLERANCES[q] / w <= 3.5, q


# ------------------------------------------------------------------ the closed forms themselves

def test_hertz_time_integral_and_contact_time():
    # I = (2/5) B(2/5, 1/2) by the substitution u = x^(5/2); quadrature here: measured 3.3e-16
    assert abs(ind.hertz_time_integral() / (0.4 * beta(0.4, 0.5)) - 1) < 1e-14
    # t_c = 3.2181 (m/K)^(2/5) v^(-1/5) (Johnson 1985 ch. 11; ../PHYSICS.md)
    assert ind.contact_time(1.0, 1.0, 1.0) == pytest.approx(3.2181, abs=5e-5)
    # Table 1 at 0.1 m/s: about 1.7e-4 s particle-particle and 2.1e-4 s particle-wall
    m = math.pi / 6 * 0.006 ** 3 * 1190.0
    assert ind.contact_time(m / 2, 1e7, 0.1) == pytest.approx(1.7e-4, rel=0.03)   # 1.70e-4
    assert ind.contact_time(m, 1.3e7, 0.1) == pytest.approx(2.1e-4, rel=0.03)     # 2.09e-4


@pytest.mark.parametrize("no_attraction", [False, True])
def test_scaled_impact_against_the_closed_forms(no_attraction):
    e, tau_c, x_max = ind.scaled_impact(0.0, no_attraction)
    assert abs(e - 1) < 1e-12                                           # measured 4.1e-14
    assert abs(tau_c / (2 * ind.hertz_time_integral() * 1.25 ** 0.4) - 1) < 1e-8   # 3.1e-9
    assert abs(x_max / 1.25 ** 0.4 - 1) < 1e-11                         # measured 6.5e-13
    for alpha in (0.01, 0.077, 0.3, 1.0, 2.0, 2.2):
        e = ind.scaled_impact(alpha, no_attraction)[0]
        # measured up to 7.7e-12 over these alphas and both conventions
        assert abs(e - ind.restitution_closed_form(alpha, no_attraction)) < 1e-10, alpha
    # the clamped convention loses less (no attraction pulls the grains back)
    assert ind.scaled_impact(1.0, True)[0] > ind.scaled_impact(1.0, False)[0] + 0.1


def test_cylinder_factor_against_refdem_and_its_flat_limit():
    for R in (0.0031, 0.0035, 0.004, 0.005, 0.0075, 0.01, 0.015, 0.02, 0.03, 0.04, 0.1, 1.0,
              10.0, 1e3):
        # quadrature + Brent here, Carlson R_D + bisection in refdem: measured 4.4e-16
        assert abs(ind.cylinder_factor(0.003, R) / float(cylinder_stiffness_factor(0.003, R))
                   - 1) < 5e-15, R
    for R in (0.3, 3.0, 30.0, 300.0):
        # 1 + r/(4R) to leading order: (f - 1)/(r/4R) - 1 measured 0.71 r/R
        f = ind.cylinder_factor(0.003, R)
        assert abs((f - 1) / (0.003 / (4 * R)) - 1) < 0.003 / R, R


def test_bad_input_names_the_parameter_value_and_range():
    with pytest.raises(ValueError, match=r"R = 0.003 is out of range: must be > the grain radius r = 0.003"):
        ind.cylinder_factor(0.003, 0.003)
    with pytest.raises(ValueError, match=r"alpha = 3.0 is out of range: must be in \[0, sqrt\(5\)\)"):
        ind.restitution_closed_form(3.0)
    spec, _ = GOLDEN["forces_bed_mu0"]
    with pytest.raises(ValueError, match="spec.kind = 'nonsense' is not allowed: must be forces, step or impact"):
        ind.run_case(dataclasses.replace(spec, kind="nonsense"), dt=1e-6)
    cfgs = GOLDEN["forces_full_2x2"][0].configs
    other = cfgs[1].replace(**{"numerics.gravity": 1.0})
    with pytest.raises(ValueError, match=r"configs = numerics.gravity differs within the batch "
                                         r"\(1.0 and 9.81\): must be the same"):
        ind.constants([cfgs[0], other])


# ------------------------------------------------------------------ mutants are refused

@pytest.fixture
def golden_copy(tmp_path):
    d = tmp_path / "golden"
    shutil.copytree(GOLDEN_DIR, d)
    yield d


@pytest.fixture
def clear_config_caches():
    """The rule's dt and the cylinder factor are cached per configuration in a process:
    a mutant must neither see nor leave cached values."""
    params._rule_time_step.cache_clear()
    params._cylinder_factor.cache_clear()
    yield
    params._rule_time_step.cache_clear()
    params._cylinder_factor.cache_clear()


def _files(directory):
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())}


def _flat_side_wall(monkeypatch):
    # the side wall given the flat-wall stiffness: Eq. (10) instead of Eq. (11)
    monkeypatch.setattr(params.ContactModel, "wall_stiffness",
                        lambda self, particle, R: self.particle_wall.stiffness)


def _multiplier_plus_one(monkeypatch):
    # N_U + 1 in the scene the reference runs with (Eq. 3)
    build = kit.scene_from_configs

    def mutant(configs, dt):
        scene = build(configs, dt)
        return dataclasses.replace(scene, multiplier=scene.multiplier + 1.0)
    monkeypatch.setattr(kit, "scene_from_configs", mutant)


def _pair_damping_mass_m(monkeypatch):
    # the pair damping mass m instead of m/2 (reduced convention)
    monkeypatch.setattr(params.ContactModel, "damping_masses",
                        lambda self, particle: (particle.mass, particle.mass))


MUTANTS = {
    # mutant -> (cases regenerated, (case, quantity) that must be refused, with the closed
    # form that catches it besides the independent implementation)
    "flat_side_wall": (_flat_side_wall, ["forces_bed_table1", "impact_side_wall_1ms"],
                       [("forces_bed_table1", "force"), ("impact_side_wall_1ms", "contact_time")],
                       ("impact_side_wall_1ms", "contact_time")),
    "multiplier_plus_one": (_multiplier_plus_one, ["forces_bed_table1", "step_bed_1"],
                            [("forces_bed_table1", "primary_force"),
                             ("step_bed_1", "final_primary_force")],
                            ("forces_bed_table1", "primary_force[0]")),
    "pair_damping_mass_m": (_pair_damping_mass_m, ["impact_pair_1ms"],
                            [("impact_pair_1ms", "restitution")],
                            ("impact_pair_1ms", "restitution")),
}


@pytest.mark.parametrize("mutant", sorted(MUTANTS))
def test_regenerate_refuses_a_mutated_reference(mutant, golden_copy, clear_config_caches,
                                                monkeypatch):
    plant, cases, refused, by_closed_form = MUTANTS[mutant]
    # the unmutated reference first (it passes its checks; the committed JSON files are
    # rewritten in the current configuration format, the arrays are unchanged)
    assert regenerate(golden_copy, cases=cases) == [f"{c}: unchanged" for c in cases]
    before = _files(golden_copy)
    plant(monkeypatch)
    with pytest.raises(GoldenDisagreement) as info:
        regenerate(golden_copy, cases=cases)
    assert _files(golden_copy) == before                     # nothing written
    failures = info.value.failures
    message = str(info.value)
    assert "refusing to write the golden cases" in message and "nothing was written" in message
    for case, quantity in refused:
        hits = [c for c in failures if c.case == case and c.quantity.startswith(quantity)]
        assert hits, (case, quantity, message)
        c = hits[0]
        # the message gives case, quantity, both values, the error and the tolerance
        line = str(c)
        assert line in message and case in line and quantity in line
        assert repr(c.value) in line and repr(c.expected) in line
        assert f"tolerance {c.tolerance:.3g}" in line and c.error > c.tolerance
    # a closed form catches it too, not only the independent implementation
    case, quantity = by_closed_form
    assert any(c.case == case and c.quantity == quantity and "independent implementation"
               not in c.against for c in failures), message


def test_regenerate_refuses_from_the_command_line(golden_copy, clear_config_caches, monkeypatch,
                                                  capsys):
    _flat_side_wall(monkeypatch)
    before = _files(golden_copy)
    status = main(["conformance", "--regenerate", "--golden", str(golden_copy), "--cases",
                   "impact_side_wall_1ms"])
    err = capsys.readouterr().err
    assert status == 1
    assert "impact_side_wall_1ms: contact_time = " in err and "tolerance 0.0005" in err
    assert _files(golden_copy) == before


def test_the_golden_cases_are_the_generators_cases():
    # the checks above run on every committed case and every generator has one
    assert sorted(GOLDEN) == sorted(s.name for s in all_cases())


def test_the_reference_passes_regenerate_unchanged(golden_copy):
    # without a mutant the same code regenerates every impact case unchanged (and checked)
    names = [n for n, (s, _) in GOLDEN.items() if s.kind == "impact"]
    assert regenerate(golden_copy, cases=names) == [f"{n}: unchanged" for n in names]


#: Mutants planted in a copy of the source, as a user would edit it: (file, line, edit).
SOURCE_MUTANTS = {
    "multiplier_plus_one": ("refdem/model/scene.py",
                            'multiplier=arr(lambda c: c.cavities.count if model == "reduced" else 1),',
                            'multiplier=arr(lambda c: c.cavities.count + 1 if model == "reduced" else 1),'),
    "side_wall_eq10": ("refdem/model/params.py",
                       "return float(k_flat * _cylinder_factor(float(particle.radius), float(cavity_radius)))",
                       "return k_flat"),
}


@pytest.mark.parametrize("mutant,cases,expected", [
    ("multiplier_plus_one", ["forces_bed_table1"],
     "forces_bed_table1: primary_force[0] = "),
    ("side_wall_eq10", ["impact_side_wall_1ms"],
     "impact_side_wall_1ms: contact_time = "),
])
def test_regenerate_refuses_a_mutant_planted_in_the_source(mutant, cases, expected, tmp_path):
    import subprocess
    import sys
    root = Path(__file__).resolve().parents[1]
    tree = tmp_path / "src"
    shutil.copytree(root / "refdem", tree / "refdem",
                    ignore=shutil.ignore_patterns("__pycache__", "golden"))
    golden = tmp_path / "golden"
    shutil.copytree(GOLDEN_DIR, golden)
    path, line, edit = SOURCE_MUTANTS[mutant]
    text = (tree / path).read_text()
    assert text.count(line) == 1, (path, line)        # the mutant applies to this code
    (tree / path).write_text(text.replace(line, edit))
    before = _files(golden)
    run = subprocess.run([sys.executable, "-m", "refdem", "conformance", "--regenerate",
                          "--golden", str(golden), "--cases", *cases],
                         cwd=tmp_path, env={"PYTHONPATH": str(tree), "PATH": "/usr/bin:/bin"},
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 1, (run.stdout, run.stderr)
    assert "refusing to write the golden cases" in run.stderr and expected in run.stderr, run.stderr
    assert _files(golden) == before
