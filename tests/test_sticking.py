"""The coupling number of sticking contacts (refdem.model.sticking; docs/theory.md, "Friction
chatter"): the matrix built from Eq. 6's kinematics is the one the model's forces make, its
bound holds, and a run warns when a bed's friction can chatter.

The independent references: refdem.studies.chatter.friction_coupling measures the matrix
through compute_forces (probing each velocity component; tests/test_chatter.py checks it
against a hand-built heap), one contact's X = 1 from the masses, and the bound X_max <= a
grain's most contacts, proved in refdem.model.sticking's docstring."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from refdem.model.integrate import INTEGRATORS
from refdem.model.neighbors import VerletList, brute_force_pairs
from refdem.model.presets import saeki2005
from refdem.model.scene import scene_from_configs
from refdem.model.state import State
from refdem.model.sticking import (contacts_per_grain, coupling_matrix, coupling_number,
                                   critical_rate, spectral_radius, sticking_recurrence)
from refdem.run.simulate import initial_state, simulate
from refdem.studies import chatter
from refdem.studies.chatter import QUICK, case_config


@pytest.fixture(scope="module")
def quick_bed():
    cfg = case_config({**QUICK, "shake_time": 0.1})
    scene = scene_from_configs([cfg], cfg.time_step())
    state = initial_state([cfg], scene, progress=False)
    pairs = VerletList.for_scene(scene, cfg.numerics.skin).update(state.relative_positions(),
                                                                  state.group)
    return cfg, scene, state, pairs


def test_the_matrix_is_the_one_the_models_forces_make(quick_bed):
    """Every eigenvalue of coupling_matrix over the touching grains equals the measured
    one (friction_coupling, through compute_forces) to 1e-6 (the probes' round-off; 1e-9
    measured), X_max = 2.631 for the quick study's resting bed, and coupling_number is
    its largest."""
    cfg, scene, state, pairs = quick_bed
    measured = chatter.friction_coupling(cfg, state)
    A = coupling_matrix(state, scene, pairs).toarray()
    assert np.abs(A - A.T).max() <= 1e-14 * np.abs(A).max()     # symmetric to round-off
    touching = np.flatnonzero(contacts_per_grain(state, scene, pairs))
    assert len(touching) == measured["n_touching"]
    dof = (6 * touching[:, None] + np.arange(6)).ravel()
    np.testing.assert_allclose(np.linalg.eigvalsh(A[np.ix_(dof, dof)]), measured["X"], atol=1e-6)
    assert coupling_number(state, scene, pairs)[0] == pytest.approx(measured["X_max"], rel=1e-8)
    assert measured["X_max"] == pytest.approx(2.631, abs=1e-3)
    assert contacts_per_grain(state, scene, pairs).max() == measured["max_contacts"]


def test_systems_are_blocks_of_their_own(quick_bed):
    """Two systems in one batch, the quick bed and one touching pair mid-cavity: each gets
    its own X_max, the bed's 2.631 and the pair's 1 (not the batch's largest for both)."""
    cfg, _, state, _ = quick_bed
    both = scene_from_configs([cfg, cfg], cfg.time_step())
    r = cfg.particle.radius
    pair = np.array([[-(r - 1e-7), 0.006, 0.0], [r - 1e-7, 0.006, 0.0]])
    n = state.n_particles + 2
    two = State(0.0, np.concatenate([state.pos, pair]), np.zeros((n, 3)), np.zeros((n, 3)),
                np.zeros(2), np.zeros(2), np.repeat([0, 1], [state.n_particles, 2]),
                np.repeat([0, 1], [state.n_particles, 2]))
    pairs = VerletList.for_scene(both, cfg.numerics.skin).update(two.relative_positions(), two.group)
    X = coupling_number(two, both, pairs)
    single = chatter.friction_coupling(cfg, state)["X_max"]
    np.testing.assert_allclose(X, [single, 1.0], rtol=1e-8)


def _cluster(offsets, corner):
    """Grains at ``offsets`` (in radii) from a point mid-cavity, or (``corner``) from a
    point 0.9 radius above the floor and two from the side wall, pushed back inside the
    cavity to at most half a radius into a wall: pairs overlap as they fall, and in the
    corner some grains touch the floor and the side wall."""
    cfg = saeki2005(n_cavities=1, per_cavity=len(offsets), gravity=0.0, model="prescribed",
                    amplitude=0.0)
    r, R = cfg.particle.radius, cfg.cavities.radius
    centre = [R - 2 * r, 0.9 * r, 0.0] if corner else [0.0, 0.015, 0.0]
    pos = np.asarray(offsets, float) * r + centre
    rho = np.hypot(pos[:, 0], pos[:, 2])
    outside = rho > R - 0.5 * r
    pos[outside, 0] *= (R - 0.5 * r) / rho[outside]
    pos[outside, 2] *= (R - 0.5 * r) / rho[outside]
    pos[:, 1] = np.clip(pos[:, 1], 0.5 * r, cfg.cavities.height - 0.5 * r)
    n = len(pos)
    state = State(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(n, np.int64), np.zeros(n, np.int64))
    return cfg, scene_from_configs([cfg], cfg.time_step()), state


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*(st.floats(-3.0, 3.0) for _ in range(3))), min_size=2, max_size=9),
       st.booleans())
def test_coupling_is_positive_semidefinite_and_bounded_by_the_contacts_of_a_grain(offsets, corner):
    """For any cluster (grains overlapping as they fall, mid-cavity or in the corner of
    the floor and the side wall): A is symmetric and positive semi-definite (friction only
    dissipates), and X_max <= the most contacts of one grain (the bound of
    refdem.model.sticking, whose proof holds for any positions); with one contact, X = 1."""
    cfg, scene, state = _cluster(offsets, corner)
    pairs = brute_force_pairs(state.pos, state.group, 2.0 * cfg.particle.radius)
    A = coupling_matrix(state, scene, pairs).toarray()
    assert np.abs(A - A.T).max() <= 1e-14 * max(np.abs(A).max(), 1e-300)
    X = np.linalg.eigvalsh(A)
    z = contacts_per_grain(state, scene, pairs)
    assert X[0] > -1e-12 * max(1.0, X[-1])
    assert X[-1] <= z.max() + 1e-9
    if z.sum() == 1:
        assert X[-1] == pytest.approx(1.0, rel=1e-9)          # one contact: X = 1


def test_the_corner_clusters_touch_the_walls():
    """The corner placement of the property test does make wall contacts (floor and side
    wall), so the bound is checked with them too: a cluster of three grains at the
    corner point touches both, and its wall contacts count."""
    from refdem.model.geometry import wall_contacts
    from refdem.model.scene import ContactKind
    cfg, scene, state = _cluster([(0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 1.9, 0.0)], True)
    walls = wall_contacts(state, scene)
    assert ContactKind.FLAT_WALL in walls.kind and np.any(walls.kind >= ContactKind.SIDE_WALL)
    pairs = brute_force_pairs(state.pos, state.group, 2.0 * cfg.particle.radius)
    z = contacts_per_grain(state, scene, pairs)
    assert z.sum() == 2 * 2 + len(walls.particle)        # two pairs, each counted twice
    assert 1.0 < coupling_number(state, scene, pairs)[0] <= z.max()


def _quick(factor):
    cfg = case_config({**QUICK, "shake_time": 0.002})
    return cfg.replace(contacts=cfg.contacts.with_(slip_ramp_factor=factor))


def test_a_run_warns_when_its_beds_friction_can_chatter(tmp_path, monkeypatch):
    """The quick bed (X_max = 2.66 settled at factor 2) at ramp factor 2 would chatter:
    simulate warns once, naming X_max, the factor and what to set, at the caller's line;
    at the default 4 it does not warn, nor at 2 under symplectic Euler (critical rate 2:
    X_max < 2 x 2). Under Gear (critical rate 0.3) the default 4 warns (X_max >= 1.2)
    and says to set more than X_max / 0.3."""
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path))
    with pytest.warns(RuntimeWarning, match=r"system 0: .*X_max = 2\.[0-9]+ >= "
                                            r"contacts\.slip_ramp_factor = 2 ") as record:
        simulate(_quick(2.0), progress=False)
    assert len(record) == 1 and record[0].filename == __file__
    gear = _quick(4.0).replace(**{"numerics.integrator": "gear"})
    with pytest.warns(RuntimeWarning, match=r"X_max = 2\.[0-9]+ >= 0\.3 x contacts\."
                                            r"slip_ramp_factor = 1\.2 .*under gear.* above "
                                            r"X_max / 0\.3, e\.g\. 11") as record:
        simulate(gear, progress=False)
    assert len(record) == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        simulate(_quick(4.0), progress=False)
        simulate(_quick(2.0).replace(**{"numerics.integrator": "symplectic_euler"}), progress=False)
        simulate(gear.replace(contacts=gear.contacts.with_(slip_ramp_factor=11.0)), progress=False)


INTEGRATOR_NAMES = tuple(INTEGRATORS)


def test_the_critical_rates_are_those_of_the_recurrences_closed_forms():
    """Independent values: velocity Verlet's alternating root is -1 at h = 1 (the
    one-contact analysis of stable_slip_speed); symplectic Euler's 1 - h at h = 2; Gear's
    det(M + 1) = 2 - (20/3) h (a root at -1) vanishes at h = 3/10; RK4's R(h) = 1 again
    where h^3 - 4 h^2 + 12 h - 24 = 0 (h = 2.7853), a root of +1: it grows, it does not
    alternate."""
    assert critical_rate("velocity_verlet") == pytest.approx(1.0, abs=1e-9)
    assert np.min(np.linalg.eigvals(sticking_recurrence("velocity_verlet", 1.0))) == pytest.approx(-1.0)
    assert critical_rate("symplectic_euler") == pytest.approx(2.0, abs=1e-9)
    assert critical_rate("gear") == pytest.approx(0.3, abs=1e-9)
    for h in (0.0, 0.1, 0.3, 0.7):
        assert np.linalg.det(sticking_recurrence("gear", h) + np.eye(4)) == pytest.approx(
            2.0 - 20.0 * h / 3.0, abs=1e-12)
    real = [z.real for z in np.roots([1.0, -4.0, 12.0, -24.0]) if abs(z.imag) < 1e-12]
    assert critical_rate("rk4") == pytest.approx(real[0], abs=1e-9)
    assert sticking_recurrence("rk4", real[0])[0, 0] == pytest.approx(1.0)
    for name in INTEGRATOR_NAMES:          # stable below, unstable above
        h_c = critical_rate(name)
        assert spectral_radius(sticking_recurrence(name, 0.99 * h_c)) < 1.0
        assert spectral_radius(sticking_recurrence(name, 1.01 * h_c)) > 1.0
    with pytest.raises(ValueError, match="integrator = 'leapfrog'"):
        sticking_recurrence("leapfrog", 0.5)


@pytest.mark.parametrize("integrator", INTEGRATOR_NAMES)
def test_each_integrator_steps_a_sticking_contact_by_its_recurrence(integrator):
    """One grain resting on the floor (one contact: X = 1, so h = 1/b) slips at 1e-6 m/s,
    far inside its ramp (8e-5 m/s): stepped by the reference's own integrator at the
    default b = 4, its friction (the only force along x) changes per step by the dominant
    eigenvalue of sticking_recurrence(integrator, 1/4): 0.7844, 0.75, -0.8879 (Gear's
    friction alternates, decaying), 0.7790. Measured to 1e-6 after 40 steps; Gear's
    start-up (zero higher derivatives) and its second root 0.779 make it converge slowly:
    -0.8890 after 80 steps, within 1e-5 after 120, and its friction reaches round-off
    after 250."""
    from refdem.model.forces import compute_forces
    from refdem.model.neighbors import VerletList
    cfg = saeki2005(n_cavities=1, per_cavity=1, model="prescribed", amplitude=0.0,
                    integrator=integrator)
    assert cfg.contacts.slip_ramp_factor == 4.0
    p, K = cfg.particle, cfg.contacts.particle_wall.stiffness
    delta = (p.mass * cfg.numerics.gravity / K) ** (2.0 / 3.0)       # the static overlap
    state = State(0.0, np.array([[0.0, p.radius - delta, 0.0]]), np.array([[1e-6, 0.0, 0.0]]),
                  np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.zeros(1, np.int64),
                  np.zeros(1, np.int64))
    scene = scene_from_configs([cfg], cfg.time_step())
    neighbors = VerletList.for_scene(scene, cfg.numerics.skin)
    method = INTEGRATORS[integrator]
    forces = method.init(state, scene, neighbors, compute_forces)
    f_x = []
    for _ in range(150 if integrator == "gear" else 40):
        state, forces = method.step(state, forces, scene, neighbors, compute_forces)
        f_x.append(forces.force[0, 0])
    eig = np.linalg.eigvals(sticking_recurrence(integrator, 0.25))
    dominant = eig[np.argmax(np.abs(eig))].real
    assert f_x[-1] / f_x[-2] == pytest.approx(dominant, rel=1e-5 if integrator == "gear" else 1e-6)
