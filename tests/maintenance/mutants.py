"""The physics mutation suite: a maintained list of physics mutants, each killed by a physics test.

A maintainers' tool, run in a checkout: ``python -m tests.maintenance.mutants`` (``refdem
bench mutants`` before it moved out of the package).

Issue 16, item 2. Each :class:`Mutant` is one realistic error in the physics of
refdem/ (a sign, an exponent, a factor, a convention: the friction and torque
signs, delta^(1/4) in the damping, delta^(3/2) in Hertz, N_U in the reduced
model, m_eff, the side wall's Eq. 11 against the flat Eq. 10, the lid, gravity,
the slip ramp, the predictor of the velocity-dependent forces, the ledger's
terms, ...), written as the exact source text it replaces and its
replacement. Applying one (:func:`run_mutant`):

1. the original text must occur exactly once in the current source, else the
   list is stale and :class:`StaleMutantError` names the mutant;
2. refdem/, tests/ and pyproject.toml are copied to a temporary directory
   (docs/, tutorials/ and README.md linked), the mutated file is written into
   the copy, never into the tree;
3. pytest runs there on the chosen tests (``-q -rfE -p no:cacheprovider -n 0``,
   no ``-x``: every failing test is collected), with the copy first on
   PYTHONPATH, the copy as the working directory (so pytest's rootdir insertion
   also finds the copy) and REFDEM_CACHE in the temporary directory (a mutated
   packing is never cached for real runs), under a per-mutant timeout;
4. a small pytest plugin written into the copy (the probe) records the test
   ids that failed (or errored), their exceptions and the file of every refdem
   module imported, after every test and at the end of the session (a run
   stopped at its time limit keeps the failures of the tests that ended: a
   physics failure among them still kills): the run is refused unless
   ``refdem.__file__`` and every refdem module are the copy's and the mutated
   module was imported (otherwise the tests would have tested the unmutated
   code).

The failing tests are classified by :func:`is_golden_regression` and by the
exception they failed with: a mutant is *killed by physics* when at least one
failing test is not a golden regression (a comparison with stored data), i.e.
an independent physics test (a closed form, a conservation law, an independent
integration or a formula of the paper computed in the test), and failed by
physics evidence (:data:`PHYSICS_EVIDENCE`: a failed assertion or one of
refdem's physics guards). A test that failed because refdem refused the mutated
code's own input (:data:`INPUT_REFUSALS`) or crashed (a TypeError, an
ImportError, ...: :func:`crashed`) does not count.

Which tests run (``--suite``):

* ``targeted`` (default): each mutant's own ``kill_tests`` (the physics tests
  expected to kill it) plus :data:`GOLDEN_CHECK` (the conformance kit against
  its committed golden references), so the table shows both columns. About
  10-30 CPU-s per mutant.
* ``files``: the fixed list :data:`DEFAULT_TEST_FILES` for every mutant, an
  unbiased but costly table: 234 CPU-s unmutated (25 min of wall time on a
  loaded 2-core machine at nice 19), so about 2 CPU-hours for the whole list.
* ``--tests ID ...``: these test files or ids for every mutant.

A baseline run of the same selection on the unmutated copy comes first
(``--no-baseline`` skips it); a test that fails there is not counted as a kill.

Command line: ``python -m tests.maintenance.mutants [--mutants ID ...] [--list] [--suite
targeted|files] [--tests ID ...] [--timeout S] [--no-baseline] [--output
FILE.json]``. The exit status is 0 when every mutant run is killed by
physics, 1 otherwise. With ``--output`` the result is saved after the baseline
and after every mutant (``"complete": false`` until the end), and a run started
again with the same file, settings and commit (no uncommitted change) continues
where it stopped; a file of other settings or code is refused, never
overwritten.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

#: The checkout: refdem/ is the package, tests/ its tests (tests/maintenance/ this tool).
ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Mutant:
    """One physics mutant.

    id: short unique name; path: the file under refdem/ (e.g.
    ``model/contact/laws.py``); original: the exact source text replaced (must
    occur exactly once); replacement: what replaces it; breaks: the physics it
    breaks; kill_tests: pytest ids (file::function, a parameter in brackets
    optional) of the independent physics tests expected to kill it.
    """

    id: str
    path: str
    original: str
    replacement: str
    breaks: str
    kill_tests: tuple

    @property
    def module(self) -> str:
        """The dotted module name of ``path`` (refdem.model.contact.laws)."""
        return "refdem." + self.path[:-3].replace("/", ".")


LAWS, FORCES, GEOM = "model/contact/laws.py", "model/forces.py", "model/geometry.py"
SCENE, PARAMS, ENERGY = "model/scene.py", "model/params.py", "model/energy.py"
INTEG, HERTZ, DAMPING = "model/integrate.py", "model/contact/hertz.py", "model/contact/damping.py"

T_LAWS, T_SIM, T_HARD = "tests/test_laws.py", "tests/test_simulate.py", "tests/test_hard_cases.py"
T_INT, T_IMP, T_GEOM = "tests/test_integrators.py", "tests/test_impact.py", "tests/test_geometry.py"
T_HERTZ, T_DAMP = "tests/test_hertz.py", "tests/test_damping.py"

MUTANTS = (
    Mutant("friction-sign", LAWS,
           "    return -scale[..., None] * v_t",
           "    return scale[..., None] * v_t",
           "Coulomb friction (Eq. 5) pushes along the slip instead of against it",
           (f"{T_LAWS}::test_friction_regimes",
            f"{T_HARD}::test_mu_2_oblique_impact_sticks_and_rolls")),
    Mutant("torque-sign", LAWS,
           "[..., None] * cross(normal, f_t)",
           "[..., None] * cross(f_t, normal)",
           "the torque of friction (Eq. 13) is f_t x r n instead of r n x f_t",
           (f"{T_LAWS}::test_newton_third_law_and_torques",
            f"{T_HARD}::test_mu_2_oblique_impact_sticks_and_rolls")),
    Mutant("damping-quarter-power", LAWS,
           "np.sqrt(np.sqrt(delta)) * np.asarray(overlap_rate, float)",
           "np.sqrt(delta) * np.asarray(overlap_rate, float)",
           "Tsuji damping c_n delta^(1/2) d(delta)/dt instead of delta^(1/4) (Eq. 4)",
           (f"{T_LAWS}::test_damping_part_and_its_power",
            f"{T_IMP}::test_contact_time_and_overlap_against_solve_ivp")),
    Mutant("hertz-exponent", LAWS,
           "f_elastic = np.asarray(k_n, float) * delta * np.sqrt(delta)",
           "f_elastic = np.asarray(k_n, float) * delta",
           "the elastic force K delta instead of the Hertz K delta^(3/2) (Eq. 4)",
           (f"{T_LAWS}::test_hertz_scaling",
            f"{T_IMP}::test_elastic_impact_matches_hertz_closed_form")),
    Mutant("elastic-energy-factor", LAWS,
           "return 0.4 * np.asarray(k_n, float) * delta * delta * np.sqrt(delta)",
           "return 2.0 / 3.0 * np.asarray(k_n, float) * delta * delta * np.sqrt(delta)",
           "the ledger's contact energy (2/3) K delta^(5/2) instead of the work (2/5) K delta^(5/2)",
           (f"{T_SIM}::test_energy_never_increases_without_excitation_and_the_ledger_closes",)),
    Mutant("slip-ramp-width", LAWS,
           "FRICTION_RAMP_FACTOR = 4.0",
           "FRICTION_RAMP_FACTOR = 1.05",
           "the friction ramp 1.05 stopping speeds wide: one step nearly stops the slip, next "
           "to the marginal (chattering) Verlet mode of 1 (1 itself is refused by "
           "ContactModel's validation, which would kill the mutant without physics)",
           # tests/test_hard_cases.py::test_near_zero_slip_stops_without_chatter_and_rolls
           # does not see it (measured): the slip stops in one step, and does not reverse
           (f"{T_LAWS}::test_implicit_coulomb_step_removes_a_quarter_of_a_small_pair_slip",)),
    Mutant("slip-ramp-chatter", LAWS,
           "FRICTION_RAMP_FACTOR = 4.0",
           "FRICTION_RAMP_FACTOR = 2.0",
           "the friction ramp two stopping speeds wide (refdem's before 2026-12-24): stable for "
           "one contact, but grains with several sticking contacts chatter",
           ("tests/test_chatter.py::test_the_default_ramp_does_not_chatter_in_a_resting_bed",)),
    Mutant("rolling-mass-factor", LAWS,
           "ROLLING_SPHERE_MASS_FACTOR = 2.0 / 7.0",
           "ROLLING_SPHERE_MASS_FACTOR = 2.0 / 5.0",
           "the tangential effective mass (2/5) m_eff instead of (2/7) m_eff (rolling spheres)",
           (f"{T_LAWS}::test_rolling_sphere_tangential_mass",)),
    Mutant("pair-spin-sign", GEOM,
           "spin = r_i * (np.asarray(omega_i, float) + np.asarray(omega_j, float))",
           "spin = r_i * (np.asarray(omega_i, float) - np.asarray(omega_j, float))",
           "the contact-point velocity of a pair uses w_i - w_j (Eq. 6's slip: r (w_i + w_j) x n)",
           (f"{T_LAWS}::test_newton_third_law_and_torques",)),
    Mutant("nu-plus-one", SCENE,
           'multiplier=arr(lambda c: c.cavities.count if model == "reduced" else 1)',
           'multiplier=arr(lambda c: c.cavities.count + 1 if model == "reduced" else 1)',
           "the reduced model's force multiplier N_U + 1 instead of N_U (Eq. 3)",
           (f"{T_SIM}::test_momentum_exchange_conserves_total_momentum",
            f"{T_SIM}::test_full_model_with_identical_cavities_equals_reduced_model",
            f"{T_SIM}::test_full_model_has_one_packing_per_cavity_and_reduced_multiplies")),
    Mutant("nu-forgotten", FORCES,
           "minlength=S) * scene.multiplier",
           "minlength=S)",
           "the grains' force on the primary not multiplied by N_U (Eq. 3 as Eq. 2 of one cavity)",
           (f"{T_SIM}::test_momentum_exchange_conserves_total_momentum",
            f"{T_SIM}::test_full_model_has_one_packing_per_cavity_and_reduced_multiplies")),
    Mutant("m-eff-pair", PARAMS,
           'return (0.5 * m if self.damping_mass == "reduced" else m), m',
           'return (m if self.damping_mass == "reduced" else m), m',
           "the pair damping c_n = alpha sqrt(m K) with m instead of m_eff = m/2",
           (f"{T_HARD}::test_damper_pair_impact_at_5_m_s_is_accurate",)),
    Mutant("wall-damping-mass", SCENE,
           "c_flat=float(damping_coefficient(cm.particle_wall.alpha, m_pw, k_flat))",
           "c_flat=float(damping_coefficient(cm.particle_wall.alpha, m_pp, k_flat))",
           "the floor and lid damping with the pair's m/2 instead of a wall's m_eff = m",
           (f"{T_SIM}::test_particle_dropped_on_the_floor_rebounds_with_the_map_restitution",)),
    Mutant("tangential-mass-pair", SCENE,
           "m_t_pp=ROLLING_SPHERE_MASS_FACTOR * 0.5 * m,",
           "m_t_pp=ROLLING_SPHERE_MASS_FACTOR * m,",
           "the pair's tangential mass (2/7) m (a wall's) instead of (2/7) m/2: the pair's slip "
           "ramp half as wide",
           (f"{T_LAWS}::test_implicit_coulomb_step_removes_a_quarter_of_a_small_pair_slip",)),
    Mutant("side-wall-flat", PARAMS,
           "return float(k_flat * _cylinder_factor(float(particle.radius), float(cavity_radius)))",
           "return float(k_flat)",
           "the side wall's Hertz constant of the flat wall (Eq. 10) instead of zeta(R) (Eq. 11)",
           (f"{T_HERTZ}::test_side_wall_impact_peak_overlap_is_hertz_with_eq11_stiffness",)),
    Mutant("zeta-convex", HERTZ,
           "np.sqrt(2.0 * r_arr / (1.0 - r_arr / R_arr))",
           "np.sqrt(2.0 * r_arr / (1.0 + r_arr / R_arr))",
           "zeta(R) with A = (1/r + 1/R)/2, a convex cylinder, instead of the concave (1/r - 1/R)/2",
           (f"{T_HERTZ}::test_cylinder_stiffness_matches_independent_elliptic_solution",)),
    Mutant("restitution-map", DAMPING,
           "damping_ratio = np.asarray(alpha) / SQRT5",
           "damping_ratio = np.asarray(alpha) / 2.0",
           "the alpha -> e map with the linear oscillator's damping ratio alpha/2 instead of "
           "alpha/sqrt(5)",
           (f"{T_DAMP}::test_map_confirmed_by_solve_ivp",)),
    Mutant("inertia-factor", PARAMS,
           "return 0.4 * self.mass * self.radius ** 2",
           "return 2.0 / 3.0 * self.mass * self.radius ** 2",
           "the moment of inertia (2/3) m r^2 (a hollow sphere) instead of (2/5) m r^2",
           (f"{T_HARD}::test_mu_2_oblique_impact_sticks_and_rolls",)),
    Mutant("lid-ignored", GEOM,
           "idx = np.flatnonzero(pos[:, 1] > take(scene.lid_height, g) - r)",
           "idx = np.flatnonzero(pos[:, 1] > take(scene.lid_height, g) + r)",
           "the lid (Eq. 7) is looked for only beyond H + r: grains pass through it",
           (f"{T_HARD}::test_lid_reached_at_high_amplitude",)),
    Mutant("floor-detection", GEOM,
           "idx = np.flatnonzero(pos[:, 1] < r)",
           "idx = np.flatnonzero(pos[:, 1] < 0.0)",
           "the floor contact (Eq. 7) is looked for only once the centre is below the floor",
           (f"{T_HARD}::test_grain_squeezed_between_floor_and_grain_forces_balance",)),
    Mutant("side-wall-xy", GEOM,
           "dz = pos[:, 2] - axis_z\n    rho = np.sqrt(dx * dx + dz * dz)\n    overlap",
           "dz = pos[:, 1] - axis_z\n    rho = np.sqrt(dx * dx + dz * dz)\n    overlap",
           "Eq. (8)'s radial distance in the x-y plane, as printed, not in the horizontal x-z "
           "plane of the vertical cavity",
           (f"{T_GEOM}::test_side_wall_overlap_and_normal_in_xz_plane",)),
    Mutant("side-wall-normal", GEOM,
           "inv = 1.0 / np.where(on_axis, 1.0, rho)",
           "inv = -1.0 / np.where(on_axis, 1.0, rho)",
           "the side wall's normal points to the axis: the wall pulls the grain outwards",
           (f"{T_GEOM}::test_side_wall_overlap_and_normal_in_xz_plane",
            f"{T_HARD}::test_grain_squeezed_between_side_wall_and_a_fast_grain")),
    Mutant("wall-velocity-sign", GEOM,
           "v_rel[:, 0] -= wall_velocity_x",
           "v_rel[:, 0] += wall_velocity_x",
           "the grain's velocity relative to the moving cavity wall is v + V instead of v - V",
           (f"{T_GEOM}::test_wall_relative_motion_uses_the_primary_velocity_and_spin",)),
    Mutant("gravity-sign", FORCES,
           "force[:, 1] -= scene.m * scene.gravity",
           "force[:, 1] += scene.m * scene.gravity",
           "gravity (Eq. 1) points up",
           (f"{T_HARD}::test_grain_squeezed_between_floor_and_grain_forces_balance",)),
    Mutant("gravity-zero", SCENE,
           "dt=float(dt), gravity=first.numerics.gravity,",
           "dt=float(dt), gravity=0.0,",
           "the scene drops the configured gravity (Eq. 1 without m g)",
           (f"{T_HARD}::test_grain_squeezed_between_floor_and_grain_forces_balance",)),
    Mutant("predictor-grains", INTEG,
           "vel=vel_pred, omega=om_pred,",
           "vel=vel_h, omega=om_h,",
           "velocity Verlet evaluates the contact damping and friction at the half-step "
           "velocity instead of the predicted one (first order)",
           (f"{T_INT}::test_velocity_verlet_is_second_order_for_a_damped_grain_resting_on_the_floor",)),
    Mutant("predictor-primary", INTEG,
           "accelerations(mid, scene, new_forces, v_pred)",
           "accelerations(mid, scene, new_forces)",
           "velocity Verlet evaluates the primary dashpot c (x' - u') at the half-step velocity "
           "instead of the predicted one (first order)",
           (f"{T_INT}::test_velocity_verlet_is_second_order_with_a_heavily_damped_primary",)),
    Mutant("verlet-drift", INTEG,
           "pos_new = state.pos + dt * vel_h",
           "pos_new = state.pos + dt * state.vel",
           "velocity Verlet drifts with the old velocity instead of the half-step one",
           (f"{T_INT}::test_order_undamped_hertz_impact",)),
    Mutant("primary-dashpot-sign", INTEG,
           "return (forces.primary_force - scene.primary_damping * (v - du)",
           "return (forces.primary_force + scene.primary_damping * (v - du)",
           "the primary dashpot c (x' - u') of Eq. (3) pushes with the motion",
           (f"{T_INT}::test_order_primary_system_alone",)),
    Mutant("ledger-friction-pw", ENERGY,
           "mult * forces.power_friction_pp, mult * forces.power_friction_pw)",
           "mult * forces.power_friction_pp, 0.0 * forces.power_friction_pw)",
           "the ledger drops the friction dissipated at the walls",
           (f"{T_SIM}::test_energy_never_increases_without_excitation_and_the_ledger_closes",)),
    Mutant("ledger-support-sign", ENERGY,
           "support = -du * (scene.primary_stiffness",
           "support = du * (scene.primary_stiffness",
           "the ledger's work of the support (spring and dashpot on the moving base) mis-signed",
           (f"{T_SIM}::test_shaken_ledger_closes_and_rms_is_plausible",)),
    Mutant("ledger-rotation", ENERGY,
           "e = 0.5 * scene.m * v2 + 0.5 * scene.inertia * w2 + ",
           "e = 0.5 * scene.m * v2 + ",
           "the ledger's grain energy without the rotational kinetic energy (1/2) I w^2",
           (f"{T_SIM}::test_energy_never_increases_without_excitation_and_the_ledger_closes",)),
)

#: The fixed list of fast physics test files (``--suite files``), with the golden
#: regressions of the conformance kit kept in so that a table can show "killed only by
#: golden". 234 CPU-s unmutated with -n 0 (measured at 488ccc4).
DEFAULT_TEST_FILES = (
    "tests/test_hertz.py", "tests/test_laws.py", "tests/test_damping.py", "tests/test_geometry.py",
    "tests/test_impact.py", "tests/test_integrators.py", "tests/test_simulate.py",
    "tests/test_hard_cases.py", "tests/test_neighbors.py", "tests/test_chatter.py",
    "tests/test_conformance.py")

#: The golden regression added to every targeted selection: the reference backend against
#: the conformance kit's committed references (7 s of wall time unloaded).
GOLDEN_CHECK = "tests/test_conformance.py::test_reference_backend_reproduces_the_golden_references"

#: Test files whose every test compares with stored data: tests/test_conformance.py runs
#: backends (the reference, the loop implementation, float32 inputs, broken variants)
#: against the committed golden references of refdem/backends/conformance/golden, or
#: tests the kit's own machinery on them.
GOLDEN_FILES = ("tests/test_conformance.py",)
#: Single tests elsewhere that compare with a stored snapshot (none at present).
GOLDEN_TESTS: tuple = ()


def is_golden_regression(test_id: str) -> bool:
    """True when the test ``test_id`` (a pytest node id, ``tests/test_x.py::name[param]``)
    is a golden regression, False when it is an independent physics test.

    The rule: a golden regression compares the code's output with stored data
    (the committed golden references of the conformance kit, or any stored
    snapshot), so it fails for *any* change of the numbers, right or wrong,
    and says nothing about which physics is wrong. Every test in
    :data:`GOLDEN_FILES` (tests/test_conformance.py) is one, and so is each id
    in :data:`GOLDEN_TESTS` (its parameters ignored). Every other test of the
    physics test files asserts an independent expected value: a closed form,
    a conservation law, an independent integration (solve_ivp), a formula of
    the paper computed in the test, or an agreement between two
    configurations that physics requires (e.g. the full model with N_U equal
    cavities against the reduced model).
    """
    path, _, name = test_id.partition("::")
    base = name.split("[", 1)[0]
    return path in GOLDEN_FILES or f"{path}::{base}" in GOLDEN_TESTS


def killed_by_physics(failed) -> bool:
    """At least one of the failing test ids ``failed`` is not a golden regression."""
    return any(not is_golden_regression(t) for t in failed)


class StaleMutantError(ValueError):
    """A mutant's original text does not occur exactly once in the current source."""


def by_id(ids=None):
    """The mutants of ``ids`` (all, in list order, for None); ValueError naming an unknown id."""
    if ids is None:
        return list(MUTANTS)
    known = {m.id: m for m in MUTANTS}
    unknown = [i for i in ids if i not in known]
    if unknown:
        raise ValueError(f"--mutants: unknown mutant {unknown[0]!r}; known: {', '.join(known)}")
    return [known[i] for i in ids]


def check_mutant(mutant: Mutant, root: Path = ROOT) -> str:
    """The mutated text of the mutant's file; StaleMutantError unless its original text
    occurs exactly once in ``root``/refdem/``path`` (and differs from the replacement)."""
    path = Path(root) / "refdem" / mutant.path
    if not path.is_file():
        raise StaleMutantError(f"mutant {mutant.id!r}: refdem/{mutant.path} does not exist: the "
                               "mutant list is stale")
    text = path.read_text(encoding="utf-8")
    n = text.count(mutant.original)
    if n != 1 or mutant.original == mutant.replacement:
        raise StaleMutantError(
            f"mutant {mutant.id!r}: its original text occurs {n} times in refdem/{mutant.path} "
            f"(must be exactly once): the mutant list is stale: {mutant.original!r}")
    return text.replace(mutant.original, mutant.replacement)


#: The probe, a pytest plugin written into the copy: records the failing test ids, their
#: exceptions and where every refdem module imported came from, after every test (so a
#: run stopped at its time limit keeps the failures it saw) and at the session's end.
PROBE = '''
import json, os, sys

_failed, _errors, _passed, _exceptions = [], [], [0], {}


def _name(t):
    return f"{t.__module__}.{t.__qualname__}"


def _leaves(exc):
    if isinstance(exc, BaseExceptionGroup):   # hypothesis reports several failures so
        return [leaf for e in exc.exceptions for leaf in _leaves(e)]
    return [exc]


def pytest_exception_interact(node, call, report):
    if report.nodeid in _exceptions:     # the first phase's (a call's failure, not its teardown's)
        return
    exc = call.excinfo.value
    _exceptions[report.nodeid] = {"type": _name(type(exc)),
                                  "classes": sorted({_name(c) for leaf in _leaves(exc)
                                                     for c in type(leaf).__mro__})}
    _dump()             # after the report's own dump: the exception would wait for teardown


def _dump(exitstatus=None):
    mods = {name: getattr(m, "__file__", None) for name, m in list(sys.modules.items())
            if name == "refdem" or name.startswith("refdem.")}
    path = os.environ["REFDEM_MUTANT_PROBE"]
    with open(path + ".tmp", "w") as fh:
        json.dump({"failed": _failed, "errors": sorted(set(_errors) - set(_failed)),
                   "passed": _passed[0], "complete": exitstatus is not None,
                   "exitstatus": None if exitstatus is None else int(exitstatus),
                   "modules": mods, "exceptions": _exceptions}, fh)
    os.replace(path + ".tmp", path)     # a run killed at its time limit keeps what it saw


def pytest_runtest_logreport(report):
    if report.failed:
        (_failed if report.when == "call" else _errors).append(report.nodeid)
    elif report.passed and report.when == "call":
        _passed[0] += 1
    if report.failed or report.when == "teardown":
        _dump()


def pytest_collectreport(report):
    if report.failed:
        _errors.append(report.nodeid or "<collection>")


def pytest_sessionfinish(session, exitstatus):
    _dump(exitstatus)
'''


def copy_tree(root: Path, dest: Path) -> None:
    """refdem/, tests/ and pyproject.toml copied into ``dest``; docs/, tutorials/, README.md
    linked (read only by a few tests); no __pycache__."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis")
    shutil.copytree(root / "refdem", dest / "refdem", ignore=ignore)
    shutil.copytree(root / "tests", dest / "tests", ignore=ignore)
    shutil.copy2(root / "pyproject.toml", dest / "pyproject.toml")
    for name in ("docs", "tutorials", "README.md"):
        if (root / name).exists():
            (dest / name).symlink_to(root / name)
    (dest / "refdem_mutant_probe.py").write_text(PROBE, encoding="utf-8")


def selection(mutant, suite, tests):
    """The pytest ids a mutant runs: ``tests`` if given, else the suite's."""
    if tests:
        return list(tests)
    if suite == "files":
        return list(DEFAULT_TEST_FILES)
    ids = list(mutant.kill_tests) if mutant is not None else []
    return ids + ([GOLDEN_CHECK] if GOLDEN_CHECK not in ids else [])


def run_tests(copy: Path, ids, timeout: float, module=None) -> dict:
    """pytest on ``ids`` in the copy at ``copy``; returns the probe's record plus
    ``status`` ("ran" or "timeout"), ``cpu_s`` (the child's CPU time), ``wall_s`` and the
    last lines of the output. RuntimeError when the probe shows that the tests did not
    import the copy (or not ``module``, the mutated one)."""
    probe = copy / "probe.json"
    if probe.exists():
        probe.unlink()
    env = dict(os.environ)
    inherited = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    env["PYTHONPATH"] = os.pathsep.join([str(copy)] + inherited)
    env["REFDEM_CACHE"] = str(copy / "cache")
    env["REFDEM_MUTANT_PROBE"] = str(probe)
    cmd = [sys.executable, "-m", "pytest", "-q", "-rfE", "-p", "no:cacheprovider", "-n", "0",
           "-p", "refdem_mutant_probe", *ids]
    t0, c0 = time.perf_counter(), os.times()
    proc = subprocess.Popen(cmd, cwd=copy, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
        status = "ran"
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)       # our own child's group, by its id
        out, _ = proc.communicate()
        status = "timeout"
    except BaseException:       # Ctrl-C, a stop: the child has its own session and would
        os.killpg(proc.pid, signal.SIGKILL)       # go on testing in a deleted directory
        proc.wait()
        raise
    c1 = os.times()
    rec = {"status": status, "wall_s": time.perf_counter() - t0,
           "cpu_s": (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system),
           "tail": out.strip().splitlines()[-3:]}
    if status == "timeout" and not probe.exists():     # stopped before its first test ended
        rec.update(failed=[], errors=[], passed=0, exceptions={}, complete=False,
                   mutated_module_imported=False)
        return rec
    if not probe.exists():
        raise RuntimeError(f"the tests did not run (no probe record); pytest said: {out[-2000:]}")
    rec.update(json.loads(probe.read_text()))   # at a timeout: the tests that ended in time
    return checked_record(rec, copy, module)


def checked_record(rec, copy: Path, module=None) -> dict:
    """The probe's record ``rec`` (with ``status`` and its ``modules``: name -> file) checked
    against the copy at ``copy``: RuntimeError if a refdem module came from outside the copy
    (the tests would have tested the unmutated code), or, in a run that ended, if refdem or
    the mutated ``module`` was never imported. A run stopped at its time limit before a test
    that ended had imported them keeps no failure (none can be the mutant's). Returns the
    record without ``modules``, with ``refdem_file`` and ``mutated_module_imported``."""
    rec = dict(rec)
    mods = rec.pop("modules")
    status = rec["status"]
    foreign = sorted(n for n, f in mods.items() if f is not None
                     and not Path(f).resolve().is_relative_to(Path(copy).resolve()))
    if foreign or ("refdem" not in mods and status != "timeout"):
        raise RuntimeError(f"the tests imported refdem from outside the mutated copy {copy} "
                           f"({', '.join(foreign[:3]) or 'refdem not imported'}): a mutant run "
                           "would test the unmutated code")
    rec["refdem_file"] = mods.get("refdem")
    rec["mutated_module_imported"] = "refdem" in mods and (module is None or module in mods)
    if not rec["mutated_module_imported"]:
        if status != "timeout":
            raise RuntimeError(f"the tests never imported {module}, the mutated module")
        rec.update(failed=[], errors=[], exceptions={})
    return rec


#: Exceptions that mean the mutant made refdem refuse its own input (a validated field's
#: default out of its range, say), not that a test saw wrong physics.
INPUT_REFUSALS = ("refdem.model._validate.ParameterError",)
#: Exceptions (and their subclasses) by which a test reports wrong physics: a failed
#: assertion (assert, numpy.testing, pytest.approx; pytest.fail and "DID NOT RAISE" are
#: _pytest.outcomes.Failed) or one of refdem's physics guards (a run stopped by the
#: overlap or energy guard, a bed that does not come to rest, an impact that never ends).
#: Any other exception (TypeError, ImportError, NameError, KeyError, a warning turned into
#: an error...) is a crash: the mutated code did not run far enough to be judged.
PHYSICS_EVIDENCE = ("builtins.AssertionError", "_pytest.outcomes.Failed",
                    "refdem.model.errors.SimulationError", "refdem.model.errors.BedNotPrepared",
                    "refdem.model.impact.IncompleteImpactError")


def _record(exceptions, test_id) -> dict:
    rec = exceptions.get(test_id)
    if isinstance(rec, str):            # the probe's older record: the type's name only
        return {"type": rec, "classes": [rec]}
    return rec or {"type": None, "classes": []}


def refused_inputs(failed, exceptions) -> list:
    """The failed test ids whose exception (``exceptions``: id -> the probe's record,
    {"type": "module.QualName", "classes": [the names of its classes]}) is one of
    INPUT_REFUSALS: such a failure does not kill a mutant by physics (a mutated default
    that validation refuses fails every test that builds a configuration, whatever the
    physics)."""
    return [t for t in failed if _record(exceptions, t)["type"] in INPUT_REFUSALS]


def crashed(failed, exceptions) -> dict:
    """The failed test ids (other than refused inputs) whose exception is no evidence of
    physics (none of its classes, nor of its sub-exceptions', is in PHYSICS_EVIDENCE), as
    {id: the exception's type name, or "no exception recorded"}: they do not kill a
    mutant by physics."""
    refused = set(refused_inputs(failed, exceptions))
    out = {}
    for t in failed:
        rec = _record(exceptions, t)
        if t not in refused and not set(rec["classes"]) & set(PHYSICS_EVIDENCE):
            out[t] = rec["type"] or "no exception recorded"
    return out


def run_mutant(mutant, ids, timeout, root=ROOT, baseline_failures=()) -> dict:
    """Apply ``mutant`` to a copy of the package and run the tests ``ids`` on it; the
    table's row (see :func:`study`)."""
    mutated = check_mutant(mutant, root)
    with tempfile.TemporaryDirectory(prefix=f"refdem-mutant-{mutant.id}-") as tmp:
        copy = Path(tmp)
        copy_tree(Path(root), copy)
        (copy / "refdem" / mutant.path).write_text(mutated, encoding="utf-8")
        rec = run_tests(copy, ids, timeout, module=mutant.module)
    failed = [t for t in rec["failed"] + rec["errors"] if t not in set(baseline_failures)]
    exceptions = rec.get("exceptions", {})
    refused = refused_inputs(failed, exceptions)
    crashes = crashed(failed, exceptions)
    physics = [t for t in failed if not is_golden_regression(t) and t not in refused
               and t not in crashes]
    return {"id": mutant.id, "path": f"refdem/{mutant.path}", "breaks": mutant.breaks,
            "tests": ids, "status": rec["status"], "failed": failed, "physics_failed": physics,
            "golden_failed": [t for t in failed if is_golden_regression(t)],
            "input_refused": refused,
            "crashed": {t: e for t, e in crashes.items() if not is_golden_regression(t)},
            "passed": rec["passed"], "killed": bool(failed),
            # a physics failure is a kill even when the run later hit its time limit:
            # the tests that ended before it were judged in full
            "killed_by_physics": bool(physics),
            "cpu_s": rec["cpu_s"], "wall_s": rec["wall_s"], "tail": rec["tail"]}


def _clean(git) -> bool:
    """Whether the checkout ``git`` (refdem.studies.harness.git_info) is a commit with no
    uncommitted change: only then can a saved row be known to be of this code."""
    return git.get("commit") is not None and git.get("dirty") is False


def not_resumable(previous, settings, git):
    """Why ``previous`` (an earlier --output of this command) may not be continued by a run
    of ``settings`` on the code ``git`` (refdem.studies.harness.git_info), or None when it
    may: it must have this command's format, the same settings and the same commit, with
    no uncommitted change in either (a mutant's result is only valid for the code it
    mutated)."""
    if not isinstance(previous, dict) or previous.get("format") != "refdem-bench-mutants-1" \
            or previous.get("listing"):
        return "it is not a result of tests.maintenance.mutants"
    if previous.get("settings") != settings:
        return f"it was run with other settings ({previous.get('settings')})"
    if not _clean(git):
        return ("this checkout has uncommitted changes or no git commit, so a saved row "
                "cannot be known to be of this code")
    if previous.get("git") != git:
        return f"it was run on other code ({previous.get('git')})"
    return None


def study(settings, log, save=None, previous=None) -> dict:
    """The table's data: the baseline and one row per mutant (:func:`run_mutant`).

    ``save(result)``, if given, is called with the result so far after the baseline and
    after every mutant (``"complete": False`` until the last), so an interrupted run loses
    at most the mutant it was running; ``previous``, a saved result that
    :func:`not_resumable` accepts, is continued: its baseline and rows are kept and only the
    mutants it lacks run."""
    from refdem.studies.harness import git_info
    mutants = by_id(settings["mutants"])
    for m in mutants:
        check_mutant(m)                 # a stale list fails before anything runs
    if settings["list"]:
        return {"format": "refdem-bench-mutants-1", "listing": True,
                "mutants": [m.__dict__ | {"kill_tests": list(m.kill_tests)} for m in mutants]}
    suite, tests, timeout = settings["suite"], settings["tests"], float(settings["timeout"])
    git, started = git_info(), time.strftime("%Y-%m-%dT%H:%M:%S%z")
    if previous is not None:
        why = not_resumable(previous, settings, git)
        if why is not None:
            raise ValueError(f"the --output file cannot be continued: {why}; give another "
                             "file name (it is not overwritten)")
    elif save is not None and not _clean(git):
        log("note: uncommitted changes (or no git commit): the --output file is saved after "
            "every mutant but an interrupted run cannot be continued")
    done = {r["id"]: r for r in (previous or {}).get("rows", [])}
    baseline = (previous or {}).get("baseline")

    def result(rows, complete):
        return {"format": "refdem-bench-mutants-1", "listing": False, "settings": settings,
                "git": git, "time": (previous or {}).get("time", started),
                "complete": complete, "baseline": baseline, "rows": rows,
                "all_killed_by_physics": all(r["killed_by_physics"] for r in rows),
                "cpu_s": sum(r["cpu_s"] for r in rows)}
    if previous is not None and previous.get("complete"):
        log("the --output file holds a complete run of these settings on this code: "
            "nothing to run (remove the file to run again)")
    elif done:
        log(f"continuing: {len(done)} of {len(mutants)} mutants done in the --output file")
    if settings["baseline"] and baseline is None:
        ids = sorted({t for m in mutants for t in selection(m, suite, tests)})
        log(f"baseline: the unmutated copy on {len(ids)} test ids")
        with tempfile.TemporaryDirectory(prefix="refdem-mutant-baseline-") as tmp:
            copy_tree(ROOT, Path(tmp))
            rec = run_tests(Path(tmp), ids, timeout)
        baseline = {"failed": rec["failed"] + rec["errors"], "passed": rec["passed"],
                    "status": rec["status"], "cpu_s": rec["cpu_s"], "wall_s": rec["wall_s"],
                    # why each failed, so that a flaky test on unmutated code can be found
                    "exceptions": {t: rec.get("exceptions", {}).get(t)
                                   for t in rec["failed"] + rec["errors"]},
                    "tail": rec.get("tail", [])}
        if rec["status"] == "timeout":
            log(f"WARNING: the baseline reached the time limit ({timeout:g} s) after "
                f"{rec['passed']} passed: a mutant failing a test it never reached counts "
                "that failure as a kill (raise --timeout)")
        log(f"baseline: {rec['passed']} passed, {len(baseline['failed'])} failed "
            f"({rec['cpu_s']:.0f} CPU-s)"
            + "".join(f"\n    {t}: {baseline['exceptions'][t]}" for t in baseline["failed"]))
        if save is not None:
            save(result([], False))
    rows = []
    for k, m in enumerate(mutants, 1):
        if m.id in done:
            rows.append(done[m.id])
            continue
        log(f"[{k}/{len(mutants)}] {m.id}: {m.breaks}")
        row = run_mutant(m, selection(m, suite, tests), timeout,
                         baseline_failures=baseline["failed"] if baseline else ())
        log(f"    {'killed by physics' if row['killed_by_physics'] else 'NOT killed by physics'}"
            f" ({len(row['failed'])} failed, {row['cpu_s']:.0f} CPU-s, {row['wall_s']:.0f} s"
            + (", stopped at the time limit" if row["status"] == "timeout" else "") + ")")
        rows.append(row)
        if save is not None and k < len(mutants):
            save(result(rows, False))
    return result(rows, True)


def _short(test_id):
    path, _, name = test_id.partition("::")
    return f"{Path(path).stem.removeprefix('test_')}::{name}"


def report(result) -> str:
    if result["listing"]:
        lines = [f"{len(result['mutants'])} physics mutants (python -m tests.maintenance.mutants --list)", ""]
        for m in result["mutants"]:
            lines.append(f"{m['id']} (refdem/{m['path']}): {m['breaks']}")
            lines.append(f"    killed by: {', '.join(m['kill_tests'])}")
        return "\n".join(lines)
    rows = result["rows"]
    lines = [f"tests.maintenance.mutants: {len(rows)} physics mutants, suite "
             f"{result['settings']['suite'] if not result['settings']['tests'] else 'as given'}",
             ""]
    b = result["baseline"]
    if b is not None:
        lines += [f"baseline (unmutated copy): {b['passed']} passed, {len(b['failed'])} failed"
                  + (" (stopped at the time limit: its failures are partial)"
                     if b.get("status") == "timeout" else "")
                  + (f" ({', '.join(map(_short, b['failed']))}: not counted as kills)"
                     if b["failed"] else ""), ""]
    lines += ["| mutant | file | tests that failed | killed by physics | CPU (s) |",
              "|---|---|---|---|---|"]
    for r in rows:
        timeout = (f"(time limit reached after {r['passed']} passed) "
                   if r["status"] == "timeout" else "")
        if not r["failed"]:
            failed = timeout + "none"
        else:
            refused = r.get("input_refused", [])
            crashes = r.get("crashed", {})
            failed = timeout + ", ".join([_short(t) for t in r["physics_failed"]]
                               + [f"{_short(t)} (golden)" for t in r["golden_failed"]]
                               + [f"{_short(t)} (input refused)" for t in refused
                                  if t not in r["golden_failed"]]
                               + [f"{_short(t)} (crashed: {e.rsplit('.', 1)[-1]})"
                                  for t, e in crashes.items() if t not in refused])
        why = [name for name, hit in (("golden only", r["golden_failed"]),
                                      ("input refused", r.get("input_refused")),
                                      ("crashed", r.get("crashed"))) if hit]
        verdict = "yes" if r["killed_by_physics"] else "no: " + ", ".join(why) if why else "no"
        lines.append(f"| {r['id']} | {r['path'].removeprefix('refdem/')} | {failed} | {verdict} "
                     f"| {r['cpu_s']:.0f} |")
    n_ok = sum(r["killed_by_physics"] for r in rows)
    lines += ["", f"{n_ok} of {len(rows)} mutants killed by physics tests"
              + ("" if n_ok == len(rows) else
                 ": NOT killed by physics: " + ", ".join(r["id"] for r in rows
                                                         if not r["killed_by_physics"])),
              f"CPU time of the mutant runs: {result['cpu_s']:.0f} s"
              + (f" (+ {b['cpu_s']:.0f} s baseline)" if b is not None else "")]
    from refdem.studies.harness import source_text
    lines.append(source_text(result["git"]))
    return "\n".join(lines)


def build_parser():
    p = argparse.ArgumentParser(prog="python -m tests.maintenance.mutants",
                                description=__doc__.split("\n\n")[0].strip())
    p.add_argument("--mutants", nargs="+", metavar="ID", help="run only these (default: all)")
    p.add_argument("--list", action="store_true", help="list the mutants and their kill tests")
    p.add_argument("--suite", choices=("targeted", "files"), default="targeted",
                   help="targeted (default): each mutant's kill tests and the golden check; files: "
                        "the fixed list of physics test files for every mutant (costly)")
    p.add_argument("--tests", nargs="+", metavar="ID",
                   help="run these test files or ids for every mutant instead")
    p.add_argument("--timeout", type=float, default=1800.0, metavar="S",
                   help="per-mutant time limit of the test run (wall s; default 1800); the "
                        "failures of the tests that ended before it count")
    p.add_argument("--no-baseline", dest="baseline", action="store_false",
                   help="skip the run of the same tests on the unmutated copy")
    p.add_argument("--output", metavar="FILE.json",
                   help="write the results as JSON, after every mutant; the same command "
                        "again with this file continues an interrupted run")
    return p


def main(argv=None) -> int:
    """``python -m tests.maintenance.mutants ...``; the exit status (1 also when a mutant
    run was not killed by physics)."""
    from refdem.studies.harness import log_stderr, study_main, write_json
    box = {}

    def run(args):
        if not args.output:
            return run_locked(args, None)
        # one process at a time per --output file: two runs saving after every mutant would
        # overwrite each other's results (the lock is the kernel's: released however we end)
        from refdem.run.files import DirectoryLock
        out = Path(args.output)
        real = out.resolve()   # a symlink's lock is its target's
        with DirectoryLock(real.parent, f"tests.maintenance.mutants --output {out}",
                           name=f".{real.name}.lock", target=out, option="--output"):
            result = run_locked(args, out)
            try:
                write_json(out, result)   # the final result, still under the lock
            except OSError as exc:        # a full disk: the report still shows, then status 1
                print(report(result))
                raise RuntimeError(f"could not write the results to {out} ({exc}); the saves "
                                   "after each mutant are what it holds") from None
        return result

    def run_locked(args, out):
        settings = {"mutants": args.mutants, "list": args.list, "suite": args.suite,
                    "tests": args.tests, "timeout": args.timeout, "baseline": args.baseline}
        save = previous = None
        if out is not None and out.exists():   # an interrupted run of these settings continues
            try:
                previous = json.loads(out.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise ValueError(f"--output {out} exists and is not a result of this "
                                 f"command ({exc}); give another file name") from exc
            if args.list and not (isinstance(previous, dict) and previous.get("listing")):
                raise ValueError(f"--output {out} holds a run's results, which --list would "
                                 "overwrite; give another file name")
        if args.list:
            previous = None
        elif out is not None:

            def save(partial):
                write_json(out, partial)
        box["result"] = study(settings, log_stderr, save=save, previous=previous)
        return box["result"]
    code = study_main(build_parser(), argv, run, report, write_output=False)
    result = box.get("result")
    if code == 0 and result is not None and not result["listing"] \
            and not result["all_killed_by_physics"]:
        return 1
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
