"""Friction chatter in multi-contact grains and the ledger's friction booking
(refdem.studies.chatter, ``refdem bench chatter``; docs/theory.md, "Friction chatter").

Measured on the quick study's bed (16 grains per 12 mm cavity, soft contacts, settled
at the default factor 4, at rest), 400 steps: ramp factor 2 has 10 of 16 grains
chattering and the ledger books 62 times the friction work the scheme did; factor 4 has
none, and booked and discrete friction agree to 6e-4. (The bed settled at factor 2, at
commit 5676209: 4 of 16 and 12 times.)
"""

import numpy as np
import pytest

from refdem.model.scene import scene_from_configs
from refdem.run.simulate import initial_state
from refdem.studies import chatter
from refdem.studies.chatter import QUICK, case_config, chattering, discrete_work, measure


@pytest.fixture(scope="module")
def resting_bed():
    cfg = case_config({**QUICK, "shake_time": 0.1})
    state = initial_state([cfg], scene_from_configs([cfg], cfg.time_step()), progress=False)
    return cfg, state


def test_discrete_work_of_all_forces_is_the_kinetic_energy_change():
    """The identity the study rests on, checked on a made-up step: velocity Verlet's
    v_n+1 = v_n + (dt / 2m)(F_n + F_n+1) makes (dt / 4)(F_n + F_n+1) . (v_n + v_n+1)
    exactly 1/2 m (v_n+1^2 - v_n^2), per grain and with the multiplier; the primary's
    term has its own (already multiplied) force."""
    from refdem.model.state import State
    rng = np.random.default_rng(3)
    n, dt, m, inertia, M = 5, 1e-3, 0.2, 3e-4, 4.0
    F0, F1, T0, T1 = (rng.normal(size=(n, 3)) for _ in range(4))
    v0, w0 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    P0, P1, V0 = rng.normal(size=1), rng.normal(size=1), rng.normal(size=1)
    v1 = v0 + dt / (2 * m) * (F0 + F1)
    w1 = w0 + dt / (2 * inertia) * (T0 + T1)
    V1 = V0 + dt / (2 * M) * (P0 + P1)
    zeros = np.zeros(n, np.int64)

    def state(v, w, V):
        return State(0.0, np.zeros((n, 3)), v, w, np.zeros(1), V, zeros, zeros)
    mult = 3.0
    W = discrete_work((F0, T0, P0), (F1, T1, P1), state(v0, w0, V0),
                      state(v1, w1, V1), np.array([mult]), dt)
    dKE = (mult * (0.5 * m * np.sum(v1 ** 2 - v0 ** 2) + 0.5 * inertia * np.sum(w1 ** 2 - w0 ** 2))
           + 0.5 * M * float(np.sum(V1 ** 2 - V0 ** 2)))
    assert W == pytest.approx(dKE, rel=1e-12)


def test_chattering_counts_alternating_grains_only():
    k = np.arange(41)[:, None, None]
    steady = np.ones((41, 1, 3))
    flipping = np.where(k % 2 == 0, 1.0, -1.0) * np.ones((41, 1, 3))
    idle = np.zeros((41, 1, 3))
    assert chattering(np.concatenate([steady, flipping, idle], axis=1)) == (1, 2)


def test_ramp_factor_2_chatters_in_a_resting_bed_and_factor_4_does_not(resting_bed):
    """At ramp factor 2 grains with several sticking contacts flip their friction force
    every step and the ledger books many times the friction work the scheme did; at 4
    no grain chatters and the two agree (the ledger's residual falls with them)."""
    cfg, state = resting_bed
    two = measure(cfg, state, 2.0, 400)
    four = measure(cfg, state, 4.0, 400)
    assert two["chattering_grains"] >= 2                      # measured 10 of 16
    assert two["friction_booked"] > 4.0 * two["friction_discrete"] > 0.0   # measured 62x
    assert four["chattering_grains"] == 0
    assert four["friction_booked"] == pytest.approx(four["friction_discrete"], rel=3e-3)  # 6e-4
    # what is left with the discrete work booked is the conservative forces' error, the
    # same at both factors and far below the chattering ledger's residual
    assert abs(two["residual_discrete"]) < 1e-2 * abs(two["residual"])
    assert abs(four["residual"]) < 1e-2 * abs(two["residual"])


def test_the_default_ramp_does_not_chatter_in_a_resting_bed(resting_bed):
    """The contact model's default ramp (FRICTION_RAMP_FACTOR, 4 since 2026-12-24): no grain
    of the resting bed chatters and the ledger books the friction the scheme dissipated,
    to 3e-3 (measured 6e-4)."""
    from refdem.model.params import ContactModel, ContactParams
    cfg, state = resting_bed
    default = ContactModel(ContactParams(1.0, 0.0, 0.0), ContactParams(1.0, 0.0, 0.0))
    assert cfg.contacts.slip_ramp_factor == default.slip_ramp_factor
    row = measure(cfg, state, default.slip_ramp_factor, 400)
    assert row["chattering_grains"] == 0 and row["grains_with_friction"] >= 10
    assert row["friction_booked"] == pytest.approx(row["friction_discrete"], rel=3e-3)


def test_without_friction_there_is_nothing_to_book(resting_bed):
    cfg, state = resting_bed
    frictionless = cfg.replace(contacts=cfg.contacts.scaled(friction=0.0))
    row = measure(frictionless, state, 2.0, 60)
    assert row["friction_booked"] == 0.0 and row["friction_discrete"] == 0.0
    assert row["chattering_grains"] == 0 and row["grains_with_friction"] == 0


def test_cli_refuses_a_ramp_factor_of_one(capsys):
    assert chatter.main(["--quick", "--factors", "1.0"]) == 2
    assert "must be > 1" in capsys.readouterr().err


def test_ramp_factor_below_one_is_refused_by_the_contact_model():
    from refdem.model._validate import ParameterError
    from refdem.model.presets import table1_contact_model
    with pytest.raises(ParameterError, match="slip_ramp_factor"):
        table1_contact_model().with_(slip_ramp_factor=1.0)


def test_a_shaken_state_of_another_configuration_is_made_again(tmp_path):
    """The shaken state is kept in --out; one made with another configuration (e.g. a
    refdem whose default ramp factor differed) is not reused."""
    from refdem.studies.stepped import load_state, save_state
    settings = {**QUICK, "shake_time": 0.01, "out": str(tmp_path)}
    logs = []
    cfg, _ = chatter.states(settings, logs.append)
    (path,) = tmp_path.glob("shaken_*.npz")
    chatter.states(settings, logs.append)
    assert "loaded" in logs[-1]
    state, meta = load_state(path)
    save_state(path, state, chatter.with_ramp(cfg, 2.0))
    chatter.states(settings, logs.append)
    assert "another configuration" in logs[-2]
    assert load_state(path)[1]["config"] == cfg          # made again, with this configuration


def test_discrete_work_identity_holds_for_refdems_integrator(resting_bed):
    """The identity checked on refdem's own steps, not on made-up ones: over 50 velocity
    Verlet steps (refdem.model.integrate) of the resting bed, shaken by nothing, the
    grains' kinetic energy (translation and spin, from the states) changes by
    (dt / 4)(F_n + F_n+1) . (v_n + v_n+1) summed over grains and steps, F the total force
    and torque each step used (gravity, elastic, damping, friction), to round-off (1e-9
    of the summed |terms|)."""
    from refdem.model.integrate import forces_init, velocity_verlet_step
    from refdem.model.neighbors import VerletList
    cfg, state = resting_bed
    dt = cfg.time_step()
    compute, last, scene = chatter.force_classes(cfg, dt)
    neighbors = VerletList.for_scene(scene, cfg.numerics.skin)
    forces = forces_init(state, scene, neighbors, compute)
    m, r = cfg.particle.mass, cfg.particle.radius
    inertia = 0.4 * m * r * r

    def kinetic(s):
        return 0.5 * m * np.sum(s.vel ** 2) + 0.5 * inertia * np.sum(s.omega ** 2)
    work = scale = 0.0
    ke0 = kinetic(state)
    for _ in range(50):
        new, new_forces = velocity_verlet_step(state, forces, scene, neighbors, compute)
        terms = np.concatenate([((forces.force + new_forces.force) * (state.vel + new.vel)).ravel(),
                                ((forces.torque + new_forces.torque) * (state.omega + new.omega)).ravel()])
        work += 0.25 * dt * terms.sum()
        scale += 0.25 * dt * np.abs(terms).sum()
        state, forces = new, new_forces
    assert abs((kinetic(state) - ke0) - work) < 1e-9 * scale


def _two_grain_state(pos):
    from refdem.model.state import State
    n = len(pos)
    return State(0.0, np.asarray(pos, float), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(1),
                 np.zeros(1), np.zeros(n, np.int64), np.zeros(n, np.int64))


def test_one_contact_has_coupling_number_one():
    """One pair in mid-cavity, and one grain on the floor: the coupling number of their
    sticking friction is 1 (the one-contact analysis: h = 1/b per step), in the contact's
    two tangential directions; every other mode is 0. Independent value: m_t (7/2m + 7/2m)
    = 1 for a pair (m_t = (2/7) m/2), m_t 7/(2m) = 1 on a wall (m_t = (2/7) m)."""
    from refdem.model.presets import saeki2005
    cfg = saeki2005(n_cavities=1, per_cavity=2, gravity=0.0, model="prescribed", amplitude=0.0)
    r, delta = cfg.particle.radius, 2e-6
    pair = _two_grain_state([[-(r - delta / 2), 0.015, 0.0], [r - delta / 2, 0.015, 0.0]])
    on_floor = _two_grain_state([[0.0, r - delta, 0.0], [0.0, 0.015, 0.0]])
    for state in (pair, on_floor):
        c = chatter.friction_coupling(cfg, state)
        np.testing.assert_allclose(c["X"][-2:], [1.0, 1.0], rtol=1e-6)
        assert np.all(np.abs(c["X"][:-2]) < 1e-6)
        assert c["max_contacts"] == 1 and c["asymmetry"] < 1e-6


def _coupling_from_kinematics(cfg, state):
    """The independent construction: X = b dt eig(M^-1/2 sum_c (m_t / (b dt)) J_c^T J_c
    M^-1/2), J_c the tangential part of Eq. 6's contact-point velocity, P [I, -r [n]x] for
    grain i and P [-I, -r [n]x] for j (P = 1 - n n^T), P [I, -r [n]x] on a wall; only pairs
    and the floor (the states below touch nothing else)."""
    m, r = cfg.particle.mass, cfg.particle.radius
    n = state.n_particles
    Gamma = np.zeros((6 * n, 6 * n))

    def block(normal, sign):
        P = np.eye(3) - np.outer(normal, normal)
        nx = np.array([[0, -normal[2], normal[1]], [normal[2], 0, -normal[0]],
                       [-normal[1], normal[0], 0]])
        return np.hstack([sign * P, -r * P @ nx])
    contacts = []
    for i in range(n):
        for j in range(i + 1, n):
            d = state.pos[j] - state.pos[i]
            if np.linalg.norm(d) < 2 * r:
                normal = d / np.linalg.norm(d)
                J = np.zeros((3, 6 * n))
                J[:, 6 * i:6 * i + 6], J[:, 6 * j:6 * j + 6] = block(normal, 1.0), block(normal, -1.0)
                contacts.append((J, (2 / 7) * m / 2))
        if state.pos[i, 1] < r:
            J = np.zeros((3, 6 * n))
            J[:, 6 * i:6 * i + 6] = block(np.array([0.0, -1.0, 0.0]), 1.0)
            contacts.append((J, (2 / 7) * m))
    for J, m_t in contacts:
        Gamma += m_t * J.T @ J
    w = np.tile(np.r_[np.full(3, m ** -0.5), np.full(3, (0.4 * m * r * r) ** -0.5)], n)
    return np.linalg.eigvalsh(w[:, None] * Gamma * w[None, :]), len(contacts)


def test_the_measured_coupling_is_eq6s_kinematics_and_below_the_contact_bound():
    """A heap of four grains: three touching on the floor, one on top of them (nine
    contacts): the coupling numbers measured through compute_forces equal those built
    from Eq. 6's kinematics by hand, to 1e-6 (the probes' round-off); X_max lies between
    1 and the bound, the most contacts of a grain (here 4), and is above 2: this heap
    chatters at the old factor 2."""
    from refdem.model.presets import saeki2005
    cfg = saeki2005(n_cavities=1, per_cavity=4, gravity=0.0, model="prescribed", amplitude=0.0)
    r, delta = cfg.particle.radius, 1e-6
    base = [[(2 * r - delta) / np.sqrt(3) * np.cos(a), r - delta, (2 * r - delta) / np.sqrt(3) * np.sin(a)]
            for a in (0.1, 0.1 + 2 * np.pi / 3, 0.1 + 4 * np.pi / 3)]
    side = (2 * r - delta) / np.sqrt(3)
    top = [0.0, r - delta + np.sqrt((2 * r - 2 * delta) ** 2 - side ** 2), 0.0]
    state = _two_grain_state(base + [top])
    c = chatter.friction_coupling(cfg, state)
    expected, n_contacts = _coupling_from_kinematics(cfg, state)
    assert n_contacts == 9
    np.testing.assert_allclose(c["X"], np.sort(expected), atol=1e-6)
    assert c["max_contacts"] == 4 and c["asymmetry"] < 1e-6
    assert 2.0 < c["X_max"] < c["max_contacts"]


def test_the_coupling_number_predicts_the_chatter_threshold(resting_bed):
    """The linear analysis's prediction, checked by stepping: the resting bed's coupling
    number X_max (2.63 measured, 6 contacts at most) sets the ramp factor at which its
    friction chatters. Over these 400 steps, 10 % below it the ledger books many times the
    friction the scheme dissipated (measured 44x), 10 % above the two agree (measured
    8.3e-4); over 1500 steps, 33x and 1.8e-4 at 10 % and 6.7x and 2.0e-4 at 3 % either side
    were measured (docs/theory.md), so the threshold is X_max."""
    cfg, state = resting_bed
    c = chatter.friction_coupling(cfg, state)
    assert 2.0 < c["X_max"] < 4.0 and c["X_max"] <= c["max_contacts"]
    below = measure(cfg, state, 0.9 * c["X_max"], 400)
    above = measure(cfg, state, 1.1 * c["X_max"], 400)
    assert below["friction_booked"] > 3.0 * below["friction_discrete"] > 0.0
    assert above["friction_booked"] == pytest.approx(above["friction_discrete"], rel=3e-3)


@pytest.mark.parametrize("integrator", ["gear", "symplectic_euler"])
def test_the_critical_rate_predicts_the_chatter_threshold_of_other_integrators(resting_bed,
                                                                              integrator):
    """The same bed stepped by Gear and by symplectic Euler: their friction chatters below
    b = X_max / h_c (h_c = 0.3 and 2, refdem.model.sticking.critical_rate), i.e. at 7.9
    and 1.18 (10 % below), and not at 9.6 and 1.45 (10 % above). Measured over 400 steps:
    7 of 16 grains chatter below for both, none above; Gear's ledger residual is 6.0e-3 of
    the energy exchanged below, -4.1e-6 above (symplectic Euler's, first order in dt,
    is 5e-4 either side). At the default b = 4 Gear chatters on this bed (12 of 16 grains,
    residual 1.7e-2): `refdem bench chatter --quick --integrator gear`."""
    from refdem.model.sticking import critical_rate
    cfg, state = resting_bed
    b_c = chatter.friction_coupling(cfg, state)["X_max"] / critical_rate(integrator)
    below = measure(cfg, state, 0.9 * b_c, 400, integrator)
    above = measure(cfg, state, 1.1 * b_c, 400, integrator)
    assert below["chattering_grains"] >= 3 and above["chattering_grains"] == 0
    assert below["integrator"] == integrator and np.isnan(below["friction_discrete"])
    if integrator == "gear":
        assert below["residual"] / below["exchange"] > 1e-3
        assert abs(above["residual"] / above["exchange"]) < 1e-4
