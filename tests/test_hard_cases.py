"""Hard cases: each stays accurate (to the stated tolerance) or stops with a clear error.

Issue 5, part 4. Every test asserts a measured quantity against a stated
tolerance; docs/hard_cases.md tabulates the cases, what refdem does and the
numbers measured. Scenes are tiny (one to a few dozen grains, or the
soft-contact scenes of tests/simhelpers.py) so that the file runs in well
under a minute; heavier variants are marked ``slow``.
"""

import math

import numpy as np
import pytest

from refdem.model import geometry
from refdem.model.contact import (alpha_from_restitution, contact_time, max_overlap_elastic,
                            restitution_from_alpha)
from refdem.model.errors import SimulationError
from refdem.model.impact import binary_impact
from refdem.model.energy import total_energy
from refdem.model.presets import table1_contact_model, table1_particle
from refdem.run.simulate import check_overlap, simulate
from refdem.model.scene import scene_from_configs

from .simhelpers import manual_run, small_config, soft_contacts

M = table1_particle().mass   # Table 1 grain mass, 1.3459e-4 kg
R_P = 0.003            # grain radius (m)
K_PP, K_PW = 1.0e7, 1.3e7


@pytest.fixture(autouse=True)
def packing_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))


def contacts_with(base=None, *, alpha=None, mu=None, scale=1.0, **changes):
    """Table 1 contacts (or ``base``) with alpha, mu and both stiffnesses scaled."""
    base = base if base is not None else table1_contact_model()
    return base.scaled(scale, alpha, mu, **changes)


def at_rest_config(contacts, gravity=9.81, **kw):
    """One grain scene, cavity at rest (prescribed, a = 0): single-grain and pair tests."""
    kw.setdefault("per_cavity", 1)
    return small_config(contacts=contacts, gravity=gravity, model="prescribed", amplitude=0.0, **kw)


def kinetic(state, scene):
    return float(0.5 * scene.m * np.sum(state.vel ** 2) + 0.5 * scene.inertia * np.sum(state.omega ** 2))


def drop(cfg, v, y0=None, steps=None, vx=0.0, record=None):
    """One grain released just above the floor at normal speed v (and tangential vx)."""
    y0 = R_P + 1e-6 if y0 is None else y0
    dt = cfg.time_step()
    steps = steps if steps is not None else int((1e-6 / v + 3 * contact_time(M, 1e4, v)) / dt)
    return manual_run(cfg, [[0.0, y0, 0.0]], [[vx, -v, 0.0]], steps=steps, record=record)


# ---------------------------------------------------------------------------
# 1. time step near the stability limit, and beyond it
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("no_attraction", [False, True])
def test_binary_impact_at_the_largest_accepted_step_stays_accurate(no_attraction):
    """dt = t_c/10 (the largest binary_impact accepts): |e - e_exact| < 0.01 for
    alpha up to 1.85 (e = 0.01 with attraction allowed), as refdem.model.impact.MAX_DT_FRACTION
    promises (measured worst 0.0094, at alpha = 1 with attraction: docs/hard_cases.md)."""
    alpha = np.array([0.0, 0.077, 0.3, 1.0, 1.5, 1.85])
    tc = contact_time(M, K_PW, 1.0)
    res = binary_impact(K_PW, M, alpha, 1.0, dt=0.1 * tc, no_attraction=no_attraction)
    err = np.abs(res.restitution - restitution_from_alpha(alpha, no_attraction))
    assert np.max(err) < 0.01
    assert np.all(np.isfinite(res.max_overlap))


@pytest.mark.parametrize("frac", [0.11, 0.3, 0.5, 0.55])
def test_binary_impact_beyond_the_accepted_step_is_refused(frac):
    """Beyond t_c/10 the results are wrong (e > 1 from 0.3 t_c): refused with the limit named."""
    tc = contact_time(M, K_PW, 1.0)
    with pytest.raises(ValueError, match=r"must be <= t_c/10 .* use a smaller dt"):
        binary_impact(K_PW, M, 0.077, 1.0, dt=frac * tc)
    with pytest.raises(ValueError, match=r"steps_per_contact = 5\.0 is out of range"):
        binary_impact(K_PW, M, 0.077, 1.0, steps_per_contact=5)


def test_damper_at_ten_steps_per_contact_stays_accurate():
    """The damper's floor rebound at dt = t_c(1 m/s)/10 (5 x the rule): e within 0.01 of the map."""
    contacts = contacts_with(alpha=0.3, mu=0.0)
    cfg = at_rest_config(contacts, gravity=0.0, steps_per_contact=10.0)
    state, *_ = drop(cfg, 1.0)
    e = state.vel[0, 1] / 1.0
    assert e == pytest.approx(restitution_from_alpha(0.3), abs=0.01)


@pytest.mark.parametrize("mult", [25, 28])
def test_damper_beyond_the_stability_limit_stops_with_a_clear_error(mult):
    """dt = 0.5 and 0.56 t_c(1 m/s), above the damped stability limit (0.466 t_c at alpha =
    0.077): refused before anything runs, naming numerics.dt and the limit; forced, the run
    stops (here already while settling the bed) with a SimulationError that names the time
    step, never a NaN result or a scipy error."""
    from refdem.model._validate import ParameterError
    base = small_config(per_cavity=30, amplitude=0.003, frequency=10.0, duration=0.1)
    cfg = base.replace(**{"numerics.dt": mult * base.time_step()})
    with pytest.raises(ParameterError, match=r"Numerics\.dt = .* stability limit") as info:
        simulate(cfg, progress=False, cache=False)
    assert info.value.field == "Numerics.dt"
    with pytest.raises(SimulationError, match=r"not finite or beyond half the group spacing .*"
                       r"the time step is probably beyond the stability limit of the stiffest "
                       r"contact \(about t_c/2; .*\): reduce it"):
        simulate(cfg, progress=False, cache=False, force_dt=True)


# ---------------------------------------------------------------------------
# 2. impact at 5 m/s
# ---------------------------------------------------------------------------

def test_binary_impact_at_5_m_s_on_table1_contacts():
    """50 steps per contact at 5 m/s (the damper's rule with impact_speed = 5): e to 1e-3."""
    for geom, K, m_eff in (("wall", K_PW, M), ("pair", K_PP, M / 2)):
        res = binary_impact(K, m_eff, 0.077, 5.0, steps_per_contact=50, geometry=geom)
        assert res.restitution == pytest.approx(restitution_from_alpha(0.077), rel=1e-3)
        # peak overlap below the elastic one, close to it at this small alpha
        ratio = res.max_overlap / max_overlap_elastic(m_eff, K, 5.0)
        assert 0.9 < ratio < 1.0
    # the pair stays below the simulator's 5 % overlap guard, the wall impact does not
    assert max_overlap_elastic(M / 2, K_PP, 5.0) / R_P < 0.05 < max_overlap_elastic(M, K_PW, 5.0) / R_P


def test_time_step_rule_follows_numerics_impact_speed():
    cfg1 = small_config(contacts=table1_contact_model())
    cfg5 = cfg1.replace(**{"numerics.impact_speed": 5.0})
    assert cfg5.time_step() / cfg1.time_step() == pytest.approx(5.0 ** -0.2, rel=1e-12)


def test_damper_pair_impact_at_5_m_s_is_accurate():
    """Two grains meeting head-on at 5 m/s (relative) inside the cavity, Table 1 contacts,
    no gravity, friction on: the rebound speed is e(alpha) to 2e-3 and the overlap < 5 %."""
    contacts = table1_contact_model()
    cfg = at_rest_config(contacts, gravity=0.0, per_cavity=2, impact_speed=5.0)
    gap = 1e-6
    pos = [[-R_P - gap / 2, 0.015, 0.0], [R_P + gap / 2, 0.015, 0.0]]
    vel = [[2.5, 0.0, 0.0], [-2.5, 0.0, 0.0]]
    steps = int((gap / 5.0 + 2 * contact_time(M / 2, K_PP, 5.0)) / cfg.time_step())
    state, forces, ledger, overlap, _ = manual_run(cfg, pos, vel, steps=steps,
                                                   record=lambda s, f: f.max_overlap)
    e = (state.vel[1, 0] - state.vel[0, 0]) / 5.0
    assert e == pytest.approx(restitution_from_alpha(0.077), abs=2e-3)
    assert 0.04 < max(overlap) < 0.05


def drop_with_overlap_guard(cfg, v):
    """A floor drop at v with the run loop's overlap guard checked after every step."""
    scene = scene_from_configs([cfg], cfg.time_step())
    count = [0]

    def guard(state, forces):
        count[0] += 1
        check_overlap(state, scene, forces, count[0])
    drop(cfg, v, record=guard)


def test_damper_grain_dropped_at_5_m_s_on_the_floor_is_stopped_and_the_advice_works():
    """A 5 m/s floor impact overlaps 5.1 % of r (Table 1; elastic 5.3 %), beyond the model's
    small-overlap limit. At the default rule (1 m/s) the guard stops it and asks for
    numerics.impact_speed >= v; following that advice, the guard says the overlap is physical
    (before the fix of the guard's dt, the advice could never be satisfied: it compared with
    the step of m/2 on the wall's K, smaller than the rule's)."""
    cfg = at_rest_config(table1_contact_model(), gravity=0.0)
    with pytest.raises(SimulationError, match=r"not resolved by dt .* use dt <= .*"
                                              r"numerics.impact_speed >= ([0-9.]+)") as info:
        drop_with_overlap_guard(cfg, 5.0)
    import re
    v_advised = float(re.search(r"impact_speed >= ([0-9.]+)", str(info.value)).group(1))
    assert 5.0 < v_advised < 8.0
    cfg = cfg.replace(**{"numerics.impact_speed": v_advised})
    with pytest.raises(SimulationError, match=r"overlap reached 5\.\d+ % .* the overlap is physical"):
        drop_with_overlap_guard(cfg, 5.0)


# ---------------------------------------------------------------------------
# 3. a densely packed bed: many simultaneous contacts
# ---------------------------------------------------------------------------

def dense_bed_config(**kw):
    return small_config(per_cavity=100, n_cavities=1, **kw)


def test_dense_bed_at_rest_creeps_only_at_the_regularised_friction_speed():
    """100 settled grains (2.4 contacts per grain, soft contacts). Without excitation the bed
    is not exactly at rest: the regularised Coulomb law cannot hold a static tangential load
    and creeps at up to 4 mu f_n dt/m_t (docs/theory.md Sec. 6). Measured over 0.03 s: every
    grain moves < 60 um and is slower than 2.5 mm/s (28 um and 0.96 mm/s), both halve with dt
    (ratio 0.5 +- 0.15), so the drift is the documented creep, not an instability; the total
    energy never increases (friction never creates energy) and the ledger residual is < 1e-7
    of m g d per grain (measured 2.7e-9, and 6.9e-10 at dt/2; 1.6e-3 with the friction ramp
    factor 2 used until 2026-12-24, whose chattering grains were booked as friction:
    docs/theory.md "Friction chatter")."""
    from refdem.run.packing import settled_packing
    cfg = dense_bed_config(amplitude=0.0)
    pos = settled_packing(cfg)
    n = len(pos)
    out = {}
    for fac in (1.0, 0.5):
        dt = fac * cfg.time_step()
        scene = scene_from_configs([cfg], dt)
        state, forces, ledger, rec, _ = manual_run(
            cfg, pos, dt=dt, steps=int(0.03 / dt),
            record=lambda s, f: (total_energy(s, scene, f)[0], f.n_contacts))
        E = np.array([e for e, _ in rec])
        scale = n * M * 9.81 * 2 * R_P
        assert rec[-1][1] > 2.0 * n                           # many simultaneous contacts
        assert np.max(np.diff(E)) <= 1e-9 * scale
        assert abs(ledger.residual[0]) < 1e-7 * scale
        out[fac] = (np.max(np.abs(state.pos - pos)), np.max(np.linalg.norm(state.vel, axis=1)))
    assert out[1.0][0] < 60e-6 and out[1.0][1] < 2.5e-3
    assert out[0.5][0] / out[1.0][0] == pytest.approx(0.5, abs=0.15)
    assert out[0.5][1] / out[1.0][1] == pytest.approx(0.5, abs=0.15)


def test_dense_bed_shaken_ledger_closes():
    """The same bed shaken (prescribed a = 2 mm at 10 Hz, 0.8 g) through the run loop and its
    guards: the energy residual stays below 3e-4 of the energy exchanged (measured 6.5e-5 with
    these soft contacts, whose dt is 6x the paper's). With the friction ramp factor 2 used
    until 2026-12-24 it was 1.4e-2 (the bound was 3e-2): the chatter of grains with several
    sticking contacts, booked as friction (docs/theory.md "Friction chatter")."""
    cfg = dense_bed_config(amplitude=0.002, frequency=10.0, duration=0.1, model="prescribed")
    res = simulate(cfg, progress=False)
    L = res.ledger
    # a dense bed shaken below fluidisation loses its energy mostly in sliding friction
    # (the grains rub, few impacts): measured 0.93 of the dissipation (friction_pp 0.61,
    # friction_pw 0.32; 1.92e-4 J in all)
    assert (L["friction_pp"] + L["friction_pw"]) / L["dissipated"] > 0.8
    assert abs(res.ledger["relative_residual"]) < 3e-4


# ---------------------------------------------------------------------------
# 4. a particle exactly on the cavity axis
# ---------------------------------------------------------------------------

def test_particle_exactly_on_the_axis():
    """A grain at x = z = 0 falls onto the floor and rebounds: stays exactly on the axis,
    never touches the side wall, no NaN; the side-wall geometry at the axis is finite."""
    contacts = soft_contacts()
    cfg = at_rest_config(contacts)
    state, forces, ledger, rec, _ = manual_run(
        cfg, [[0.0, 0.01, 0.0]], steps=4000, record=lambda s, f: (s.pos[0].copy(), f.n_contacts))
    pos = np.array([p for p, _ in rec])
    assert np.all(pos[:, [0, 2]] == 0.0)
    assert np.all(np.isfinite(pos))
    assert max(n for _, n in rec) == 1       # the floor only
    ov, nrm = geometry.side_wall(np.zeros((1, 3)), 0.0, 0.0, 0.03, R_P)
    assert ov[0] == pytest.approx(R_P - 0.03) and np.all(np.isfinite(nrm))


# ---------------------------------------------------------------------------
# 5. grazing contacts
# ---------------------------------------------------------------------------

def test_grazing_pair_contact_conserves_momentum_and_creates_no_energy():
    """Two grains pass each other at 0.5 m/s tangentially with a 1e-3 um overlap (and a
    1 mm/s approach): momentum conserved to 1e-15 N s, kinetic energy only decreases,
    angular momentum about the origin conserved to 1e-6 relative (the lever-arm
    error of the contact point is delta/r)."""
    contacts = table1_contact_model()
    cfg = at_rest_config(contacts, gravity=0.0, per_cavity=2)
    d = 2 * R_P - 1e-9
    pos = np.array([[0.0, 0.015, 0.0], [d, 0.015, 0.0]])
    vel = np.array([[5e-4, 0.25, 0.0], [-5e-4, -0.25, 0.0]])
    scene = scene_from_configs([cfg], cfg.time_step())

    def rec(s, f):
        L = M * np.cross(s.pos, s.vel).sum(axis=0) + scene.inertia * s.omega.sum(axis=0)
        return s.vel.sum(axis=0) * M, kinetic(s, scene), L, f.n_contacts, f.power_friction_pp[0]
    L0 = M * np.cross(pos, vel).sum(axis=0)
    state, forces, ledger, out, _ = manual_run(cfg, pos, vel, steps=400, record=rec)
    p = np.array([o[0] for o in out])
    E = np.array([o[1] for o in out])
    L = np.array([o[2] for o in out])
    assert sum(o[3] for o in out) > 0                      # they did touch
    np.testing.assert_allclose(p, 0.0, atol=1e-15)
    assert np.all(np.diff(E) <= 1e-12 * E[0])
    assert np.all(np.array([o[4] for o in out]) >= 0.0)
    assert np.max(np.abs(L - L0)) < 1e-6 * np.abs(L0).max()


def test_grazing_floor_contact_slides_without_energy_gain():
    """A grain sliding at 0.5 m/s along the floor with a 1e-9 m overlap and no gravity:
    no NaN, kinetic energy never increases, the grain never leaves the cavity floor region."""
    cfg = at_rest_config(table1_contact_model(), gravity=0.0)
    scene = scene_from_configs([cfg], cfg.time_step())
    state, forces, ledger, E, _ = manual_run(
        cfg, [[-0.01, R_P - 1e-9, 0.0]], [[0.5, 0.0, 0.0]], steps=2000,
        record=lambda s, f: kinetic(s, scene))
    E = np.array(E)
    assert np.all(np.isfinite(E)) and np.all(np.diff(E) <= 1e-12 * E[0])
    assert E[-1] <= E[0]


# ---------------------------------------------------------------------------
# 6. zero and near-zero tangential speed: sticking
# ---------------------------------------------------------------------------

def test_grain_at_rest_on_the_floor_gets_no_tangential_force():
    """Exactly zero slip: friction is exactly 0 (no direction invented), the grain stays put."""
    cfg = at_rest_config(table1_contact_model())
    # start at the static overlap: K delta^1.5 = m g
    delta = (M * 9.81 / K_PW) ** (2 / 3)
    state, forces, *_ = manual_run(cfg, [[0.004, R_P - delta, -0.002]], steps=2000)
    assert np.all(state.vel[:, [0, 2]] == 0.0) and np.all(state.omega == 0.0)
    assert abs(state.vel[0, 1]) < 1e-6
    np.testing.assert_array_equal(state.pos[0, [0, 2]], [0.004, -0.002])


@pytest.mark.parametrize("slip", [1e-9, 1e-6, 1e-3])
def test_near_zero_slip_stops_without_chatter_and_rolls(slip):
    """A grain resting on the floor given a tiny tangential speed: friction stops the slip
    within the ramp (the contact-point slip never reverses sign: no chatter) and the grain
    then rolls at 5/7 of the speed, energy never increasing. 5/7 is exact (angular momentum
    about the contact point: the one friction impulse changes v and r omega by J/m and
    (5/2) J/m): measured v/(5/7 v0) - 1 = 0, 0, -1.3e-15 and a final slip of 2.1e-16 to
    2.2e-16 of v0, never negative (round-off of v + r omega); tolerances 1e-14 and 1e-15."""
    cfg = at_rest_config(table1_contact_model())
    scene = scene_from_configs([cfg], cfg.time_step())
    delta = (M * 9.81 / K_PW) ** (2 / 3)

    def rec(s, f):
        return s.vel[0, 0] + R_P * s.omega[0, 2], kinetic(s, scene) + M * 9.81 * s.pos[0, 1]
    state, forces, ledger, out, _ = manual_run(cfg, [[0.0, R_P - delta, 0.0]], [[slip, 0.0, 0.0]],
                                               steps=3000, record=rec)
    s = np.array([o[0] for o in out])
    E = np.array([o[1] for o in out])
    assert np.all(s >= -1e-15 * slip)          # never reverses (measured min +2.1e-16)
    assert abs(s[-1]) < 1e-15 * slip            # stopped (measured 2.2e-16)
    assert state.vel[0, 0] == pytest.approx(5 / 7 * slip, rel=1e-14)   # measured 1.3e-15
    assert np.max(np.diff(E)) <= 1e-9 * M * 9.81 * R_P


def grain_on_an_accelerating_floor(mu, amplitude, frequency=1.0, steps=400):
    """One grain at rest on the floor (static overlap, soft contacts, friction mu) of a cavity
    that moves as x = a cos(wt) from t = 0 (prescribed, cos phase: at rest at first, then
    accelerating at A = -a w^2 cos(wt), nearly constant over the 5.5 ms run at 1 Hz).
    Returns (config, dt, record array of t, v_x, omega_z, the floor's velocity after each step)."""
    cfg = at_rest_config(contacts_with(soft_contacts(), mu=mu), gravity=9.81)
    cfg = cfg.replace(**{"excitation.amplitude": amplitude, "excitation.frequency": frequency})
    m, k_floor = cfg.particle.mass, cfg.contacts.particle_wall.stiffness
    delta = (m * 9.81 / k_floor) ** (2 / 3)
    state, forces, ledger, out, _ = manual_run(
        cfg, [[amplitude, R_P - delta, 0.0]], x=amplitude, steps=steps,
        record=lambda s, f: (s.t, s.vel[0, 0], s.omega[0, 2], s.v[0]))
    return cfg, cfg.time_step(), np.array(out)


@pytest.mark.parametrize("mu, amplitude", [(0.52, 0.05), (0.52, 0.1), (0.2, 0.05)])
def test_static_tangential_load_creeps_at_4_phi_s_star(mu, amplitude):
    """docs/theory.md Sec. 6: under a static tangential load F = phi mu f_n the regularised
    Coulomb law with refdem's ramp (FRICTION_RAMP_FACTOR = 4) creeps at 4 phi s*, with
    s* = mu f_n dt/m_t. Through the whole scene: a grain resting on a floor that accelerates at
    A must be given m_t A by friction at its contact point to roll with it (m_t = (2/7) m for a
    sphere on a wall: 1/m_t = 1/m + r^2/I), so phi = m_t |A|/(mu m g); the contact point slips
    back against A at 4 phi s* (= 4 |A| dt, whatever mu). phi = 0.11, 0.22 and 0.29 here.
    Measured after the first 100 steps (the ramp's transient, eigenvalue 0.78 per step):
    the slip is 4 phi s* to 1.23e-5 relative in all three (the load is not quite static: it
    grows by 6e-4 over the run and the creep follows it about four steps late,
    4 dt d(ln A)/dt = 1.3e-5 at the end); tolerance 3e-5."""
    cfg, dt, rec = grain_on_an_accelerating_floor(mu, amplitude)
    t, vx, wz, V = rec.T
    m, g = cfg.particle.mass, 9.81
    w = 2 * math.pi * cfg.excitation.frequency
    A = -amplitude * w * w * np.cos(w * t)                      # the floor's acceleration
    m_t = 1.0 / (1.0 / m + R_P ** 2 / (0.4 * m * R_P ** 2))     # = (2/7) m
    s_star = mu * m * g * dt / m_t
    phi = m_t * np.abs(A) / (mu * m * g)
    assert 0.1 < phi.min() and phi.max() < 0.3                   # in the ramp, far from sliding
    slip = vx + R_P * wz - V                                    # contact point relative to the floor
    np.testing.assert_allclose(slip[100:], -np.sign(A[100:]) * 4 * phi[100:] * s_star, rtol=3e-5)


@pytest.mark.parametrize("mu", [0.52, 0.2])
def test_free_sphere_on_an_accelerating_floor_moves_at_2_7_of_its_acceleration(mu):
    """docs/simulator.md Sec. 5 (Verlet lists): a free sphere on a floor that accelerates at A
    moves with (2/7) A, the floor's direction, and spins up at r domega_z/dt = (5/7) A (it rolls:
    friction m dv/dt = f, torque I domega/dt = r f, no slip: dv/dt + r domega/dt = A). Through
    the whole scene: the grain's velocity and spin changes between steps 50 and 400 are 2/7 and
    5/7 of the floor's (the exact du/dt), to 1e-5 (measured 3.4e-6 for both mu: the creep of
    test_static_tangential_load_creeps_at_4_phi_s_star grows with the load, 4 dt dA/dt, and
    v_x = (2/7)(V + slip) exactly)."""
    cfg, dt, rec = grain_on_an_accelerating_floor(mu, 0.05)
    t, vx, wz, V = rec.T
    dV = V[-1] - V[50]
    assert dV < 0                                                # the floor accelerates along -x
    assert (vx[-1] - vx[50]) / dV == pytest.approx(2 / 7, rel=1e-5)
    assert R_P * (wz[-1] - wz[50]) / dV == pytest.approx(5 / 7, rel=1e-5)


def test_pyramid_held_by_friction_and_collapses_without():
    """Three grains on the floor, 0.5 mm apart, a fourth on top of them: with mu = 0.52
    friction holds the pyramid: the top grain sinks by < 60 um in 0.1 s (soft contacts,
    measured 41 um, 36 um at half dt: elastic compression plus the slip of the regularised
    Coulomb law while the load builds up and its creep afterwards); with mu = 0 it
    collapses (sinks 4.1 mm).
    Total energy never increases in either."""
    from refdem.model.energy import total_energy as E_tot
    gap = 5e-4
    a = (2 * R_P + gap) / math.sqrt(3.0)                 # circumradius of the base triangle
    base = np.array([[a * math.cos(t), R_P, a * math.sin(t)] for t in (0, 2 * math.pi / 3, 4 * math.pi / 3)])
    h = math.sqrt((2 * R_P) ** 2 - a ** 2)
    top = np.array([[0.0, R_P + h, 0.0]])
    pos = np.vstack([base, top])
    sink = {}
    for mu in (0.52, 0.0):
        cfg = at_rest_config(contacts_with(soft_contacts(), mu=mu), per_cavity=4)
        scene = scene_from_configs([cfg], cfg.time_step())
        steps = int(0.1 / cfg.time_step())
        state, forces, ledger, E, _ = manual_run(cfg, pos, steps=steps,
                                                 record=lambda s, f: E_tot(s, scene, f)[0])
        E = np.array(E)
        sink[mu] = pos[3, 1] - state.pos[3, 1]
        assert np.max(np.diff(E)) <= 1e-6 * M * 9.81 * R_P
    assert sink[0.52] < 60e-6
    assert sink[0.0] > 1e-3


# ---------------------------------------------------------------------------
# 7. mu = 0 and mu = 2
# ---------------------------------------------------------------------------

def oblique_floor_impact(mu, v=0.5):
    cfg = at_rest_config(contacts_with(mu=mu), gravity=0.0)
    scene = scene_from_configs([cfg], cfg.time_step())
    state, *_ = drop(cfg, v, vx=v, steps=int((1e-6 / v + 2 * contact_time(M, K_PW, v))
                                               / cfg.time_step()))
    return state, scene


def test_mu_0_oblique_impact_keeps_tangential_speed_and_no_spin():
    state, scene = oblique_floor_impact(0.0)
    assert state.vel[0, 1] > 0                               # rebounded
    assert state.vel[0, 0] == 0.5                            # exactly
    assert np.all(state.omega == 0.0)
    assert state.vel[0, 1] / 0.5 == pytest.approx(restitution_from_alpha(0.077), abs=2e-3)


def test_mu_2_oblique_impact_sticks_and_rolls():
    """mu = 2 at 45 degrees: the slip stops during the contact (mu (1 + e) > 2/7), so the
    grain leaves rolling: v_x = 5/7 v_x0 to 1e-6, contact-point slip < 2e-6 v (measured
    1.8e-7 and 4.5e-7: the slip left in the ramp when the contact ends. With the ramp
    factor 2 used before 2026-12-24 they were 1.9e-12 and 4.8e-12: the ramp 4 stopping
    speeds wide lets a slip decay by 0.78 per step instead of 0.64, so more of it is left
    when the contact ends, docs/theory.md "Friction chatter"); normal restitution unchanged
    to 2e-3; kinetic energy lost, never gained."""
    state, scene = oblique_floor_impact(2.0)
    v = 0.5
    assert state.vel[0, 0] == pytest.approx(5 / 7 * v, rel=1e-6)
    assert abs(state.vel[0, 0] + R_P * state.omega[0, 2]) < 2e-6 * v
    assert state.vel[0, 1] / v == pytest.approx(restitution_from_alpha(0.077), abs=2e-3)
    assert kinetic(state, scene) < 0.5 * M * 2 * v * v


@pytest.mark.parametrize("mu", [0.0, 2.0])
def test_shaken_bed_with_extreme_friction_ledger_closes(mu):
    """mu = 0 and mu = 2 in a shaken bed (20 grains, a = 3 mm, 12 Hz): residual < 5e-3."""
    cfg = small_config(per_cavity=20, duration=0.08, amplitude=0.003, frequency=12.0,
                       contacts=contacts_with(soft_contacts(), mu=mu), model="prescribed")
    res = simulate(cfg, progress=False)
    assert abs(res.ledger["relative_residual"]) < 5e-3
    fr = res.ledger["friction_pp"] + res.ledger["friction_pw"]
    # mu = 0: no friction work at all; mu = 2: friction is most of the loss (measured 0.85
    # of the dissipation, 1.87e-6 of 2.20e-6 J; with mu = 0 the loss is all normal damping)
    assert fr == 0.0 if mu == 0.0 else fr / res.ledger["dissipated"] > 0.6


# ---------------------------------------------------------------------------
# 8. e close to 0 and e = 1
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("no_attraction", [False, True])
def test_restitution_0_01(no_attraction):
    """e = 0.01 (alpha 1.85 with attraction, 10.7 without): binary_impact to 2e-4 at its
    default resolution, 2e-3 at the damper's 50 steps; a damper floor drop to 2e-3."""
    alpha = alpha_from_restitution(0.01, no_attraction)
    fine = binary_impact(K_PW, M, alpha, 1.0, no_attraction=no_attraction)
    coarse = binary_impact(K_PW, M, alpha, 1.0, steps_per_contact=50, no_attraction=no_attraction)
    assert fine.restitution == pytest.approx(0.01, abs=2e-4)
    assert coarse.restitution == pytest.approx(0.01, abs=2e-3)
    cfg = at_rest_config(contacts_with(alpha=alpha, mu=0.0, no_attraction=no_attraction),
                         gravity=0.0)
    state, *_ = drop(cfg, 1.0)
    assert state.vel[0, 1] / 1.0 == pytest.approx(0.01, abs=2e-3)


def elastic_gas_energy_error(steps_per_contact, steps_factor=1):
    """Max |E - E0| / KE0 of 12 grains bouncing in a closed cavity with e = 1, mu = 0."""
    contacts = contacts_with(soft_contacts(), alpha=0.0, mu=0.0)
    cfg = small_config(per_cavity=12, contacts=contacts, model="prescribed", amplitude=0.0,
                       steps_per_contact=steps_per_contact)
    rng = np.random.default_rng(11)
    from .test_simulate import random_gas
    pos, vel, _ = random_gas(12, rng)
    scene = scene_from_configs([cfg], cfg.time_step())
    steps = int(0.08 / cfg.time_step())
    state, forces, ledger, E, _ = manual_run(cfg, pos, vel, steps=steps,
                                             record=lambda s, f: (total_energy(s, scene, f)[0], f.n_contacts))
    n = sum(c for _, c in E)
    E = np.array([e for e, _ in E])
    ke0 = 0.5 * M * np.sum(vel ** 2)
    return np.max(np.abs(E - E[0])) / ke0, n


def test_restitution_1_conserves_energy_to_the_integrators_accuracy():
    """alpha = 0, mu = 0: E = KE + PE + contact energy is conserved to 2e-4 of the kinetic
    energy (12 grains, 0.08 s, many impacts) and the error falls as dt^2 (x 1/4 at half dt,
    measured 0.25 +- 0.05)."""
    err50, n = elastic_gas_energy_error(50)
    err100, _ = elastic_gas_energy_error(100)
    assert n > 100
    assert err50 < 2e-4
    assert 0.15 < err100 / err50 < 0.35


# ---------------------------------------------------------------------------
# 9. contact stiffness 100 x the paper's
# ---------------------------------------------------------------------------

def test_stiffness_100x_time_step_adapts_and_restitution_is_kept():
    """K x 100: the rule's dt shrinks by 100^(-2/5) exactly; a floor drop at 0.5 m/s
    recovers e(alpha) to 2e-3 and binary_impact at the rule's 50 steps to 1e-3."""
    cfg1 = at_rest_config(contacts_with(mu=0.0), gravity=0.0)
    cfg100 = at_rest_config(contacts_with(mu=0.0, scale=100.0), gravity=0.0)
    assert cfg100.time_step() / cfg1.time_step() == pytest.approx(100 ** -0.4, rel=1e-12)
    state, *_ = drop(cfg100, 0.5, steps=int((1e-6 / 0.5 + 2 * contact_time(M, 100 * K_PW, 0.5))
                                            / cfg100.time_step()))
    e = state.vel[0, 1] / 0.5
    assert e == pytest.approx(restitution_from_alpha(0.077), abs=2e-3)
    res = binary_impact(100 * K_PW, M, 0.077, 1.0, steps_per_contact=50)
    assert res.restitution == pytest.approx(restitution_from_alpha(0.077), abs=1e-3)


# ---------------------------------------------------------------------------
# 10. a particle squeezed between the wall and another particle
# ---------------------------------------------------------------------------

def test_grain_squeezed_between_floor_and_grain_forces_balance():
    """Two grains stacked on the axis under gravity, Table 1 contacts, started at the static
    overlaps K_pw d^1.5 = 2 m g and K_pp d^1.5 = m g: the net force on each grain is < 1e-9 m g
    and in 5 ms neither moves by more than 1e-12 m (the forces balance exactly)."""
    cfg = at_rest_config(table1_contact_model(), per_cavity=2)
    mg = M * 9.81
    d_floor = (2 * mg / K_PW) ** (2 / 3)
    d_pair = (mg / K_PP) ** (2 / 3)
    y0 = R_P - d_floor
    pos = np.array([[0.0, y0, 0.0], [0.0, y0 + 2 * R_P - d_pair, 0.0]])
    state, forces, ledger, net, _ = manual_run(cfg, pos, steps=int(0.005 / cfg.time_step()),
                                               record=lambda s, f: np.abs(f.force).max())
    assert max(net) < 1e-9 * mg
    assert np.max(np.abs(state.pos - pos)) < 1e-12


def test_grain_squeezed_between_side_wall_and_a_fast_grain():
    """Grain A touches the side wall, grain B hits it at 1 m/s from the axis side (no gravity):
    no NaN, largest overlap below the 5 % guard (measured 1.3 %), B bounces back, the total
    energy (kinetic + contact) only decreases, and A ends inside the cavity."""
    cfg = at_rest_config(table1_contact_model(), gravity=0.0, per_cavity=2)
    scene = scene_from_configs([cfg], cfg.time_step())
    Rc = cfg.cavities.radius
    pos = [[Rc - R_P, 0.015, 0.0], [Rc - 3 * R_P - 1e-6, 0.015, 0.0]]
    vel = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]
    state, forces, ledger, out, _ = manual_run(
        cfg, pos, vel, steps=int(1e-3 / cfg.time_step()),
        record=lambda s, f: (f.max_overlap, total_energy(s, scene, f)[0]))
    ov = max(o[0] for o in out)
    E = np.array([o[1] for o in out])
    E_in = 0.5 * M * np.sum(np.square(vel))          # B's kinetic energy before the impact
    assert np.all(np.isfinite(state.pos))
    assert ov < 0.05
    assert state.vel[1, 0] < 0
    assert E[0] <= E_in * (1 + 1e-9)
    assert np.max(np.diff(E)) <= 1e-9 * E[0] and E[-1] < E_in
    rel = state.relative_positions()
    assert np.all(geometry.inside_cavity(rel, 0.0, 0.0, Rc, cfg.cavities.height))


# ---------------------------------------------------------------------------
# 11. the lid reached at high amplitude
# ---------------------------------------------------------------------------

def test_lid_reached_at_high_amplitude():
    """12 grains in a narrow cavity (R = 12 mm, H = 15 mm) shaken at a = 5 mm, 15 Hz (4.5 g):
    grains hit the lid (a lid contact in > 1 % of the steps; measured 4 %), none passes it (largest lid
    overlap < 10 % of r with these soft contacts; measured 5.1 %), and the energy balance
    closes to 5e-3 (measured 7e-4)."""
    from refdem.run.packing import settled_packing
    a = 0.005
    cfg = small_config(per_cavity=12, radius=0.012, height=0.015, amplitude=a, frequency=15.0,
                       model="prescribed")
    pos = settled_packing(cfg).copy()
    pos[:, 0] += a                     # the cavity starts on its trajectory, x = u(0) = a
    H = cfg.cavities.height

    def lid_overlap(s, f):
        return float(np.max(s.pos[:, 1]) + R_P - H)
    state, forces, ledger, lid, _ = manual_run(cfg, pos, x=a, steps=int(0.1 / cfg.time_step()),
                                               record=lid_overlap)
    lid = np.array(lid)
    assert np.count_nonzero(lid > 0) > 0.01 * len(lid)
    assert lid.max() < 0.1 * R_P
    assert abs(ledger.relative_residual[0]) < 5e-3
    rel = state.relative_positions()
    assert np.all(geometry.inside_cavity(rel, 0.0, 0.0, 0.012, H))
