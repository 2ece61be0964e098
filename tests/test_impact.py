"""binary_impact: restitution, contact time and peak overlap of one collision; impact_summary,
the crossing analysis of a recorded impact."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from refdem import binary_impact
from refdem.model.impact import IncompleteImpactError, impact_summary
from refdem.model.contact import contact_time, max_overlap_elastic, restitution_from_alpha

from .reference import tsuji_impact_reference

K = 1.0e7
M_EFF = 6.7295e-5  # Table 1 particle-particle: m/2


@pytest.mark.parametrize("no_attraction", [False, True])
@given(alpha=st.floats(0.0, 1.0), v=st.floats(1e-3, 10.0))
def test_restitution_recovered_at_any_speed(alpha, v, no_attraction):
    res = binary_impact(K, M_EFF, alpha, v, no_attraction=no_attraction)
    assert res.restitution == pytest.approx(restitution_from_alpha(alpha, no_attraction), rel=1e-3)
    assert res.rebound_speed == pytest.approx(res.restitution * v, rel=1e-12)


@pytest.mark.parametrize("no_attraction", [False, True])
@pytest.mark.parametrize("alpha", [0.0, 0.077, 0.4, 1.0])
def test_contact_time_and_overlap_against_solve_ivp(alpha, no_attraction):
    e_ref, t_ref, d_ref = tsuji_impact_reference(alpha, no_attraction, K=K, m_eff=M_EFF, v=0.5)
    res = binary_impact(K, M_EFF, alpha, 0.5, no_attraction=no_attraction)
    assert res.restitution == pytest.approx(e_ref, rel=1e-3)
    assert res.contact_time == pytest.approx(t_ref, rel=1e-3)
    assert res.max_overlap == pytest.approx(d_ref, rel=1e-3)


@given(v=st.floats(1e-3, 10.0), K_=st.floats(1e5, 1e9), m=st.floats(1e-6, 1e-2))
def test_elastic_impact_matches_hertz_closed_form(v, K_, m):
    res = binary_impact(K_, m, 0.0, v)
    assert res.restitution == pytest.approx(1.0, rel=1e-6)
    assert res.contact_time == pytest.approx(contact_time(m, K_, v), rel=1e-4)
    assert res.max_overlap == pytest.approx(max_overlap_elastic(m, K_, v), rel=1e-4)


def test_peak_overlap_is_the_same_in_both_end_of_contact_conventions():
    """docs/theory.md Sec. 5.1: the peak overlap is the same whether the contact ends when the
    overlap returns to 0 (attraction allowed) or when the unclamped force does
    (no_attraction): the clamp max(f_damping, -f_elastic) can only act once delta' < 0, after
    the peak. binary_impact gives bitwise the same peak in both, wall and pair (measured:
    difference 0.0), while the contact times differ (measured +4.2 %, +14 %, +56 % at
    alpha = 0.077, 0.3, 1), and the peak is the independent solve_ivp one of both conventions
    (tests/reference.py, whose two peaks agree to 0.0 relative at alpha = 1) to 1e-3 (the default 500
    steps; measured 3.7e-5, 1.4e-4, 4.6e-4)."""
    alpha = np.array([0.077, 0.3, 1.0])
    refs = [tsuji_impact_reference(a, False, K=K, m_eff=M_EFF, v=1.0)[2] for a in alpha]
    # the independent peaks of the two conventions (checked at the strongest damping)
    assert tsuji_impact_reference(1.0, True, K=K, m_eff=M_EFF, v=1.0)[2] == pytest.approx(refs[2], rel=1e-12)
    for geometry in ("wall", "pair"):
        attract = binary_impact(K, M_EFF, alpha, 1.0, geometry=geometry)
        clamped = binary_impact(K, M_EFF, alpha, 1.0, no_attraction=True, geometry=geometry)
        np.testing.assert_array_equal(attract.max_overlap, clamped.max_overlap)
        assert np.all(clamped.contact_time < attract.contact_time * (1 - 0.04))  # the ends differ
        np.testing.assert_allclose(attract.max_overlap, refs, rtol=1e-3)


def test_pair_and_wall_geometries_agree():
    a = binary_impact(K, M_EFF, 0.3, 0.7, geometry="wall")
    b = binary_impact(K, M_EFF, 0.3, 0.7, geometry="pair")
    for name in ("restitution", "contact_time", "max_overlap"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=1e-9)


def test_vectorised_equals_one_at_a_time():
    alpha = np.array([0.0, 0.1, 0.5, 1.0])
    v = np.array([[1e-3], [1.0], [10.0]])
    res = binary_impact(K, M_EFF, alpha, v)
    assert res.restitution.shape == (3, 4)
    for i in range(3):
        for j in range(4):
            one = binary_impact(K, M_EFF, alpha[j], v[i, 0])
            assert res.restitution[i, j] == pytest.approx(one.restitution, rel=1e-12)
            assert res.contact_time[i, j] == pytest.approx(one.contact_time, rel=1e-12)


def test_error_falls_with_the_time_step():
    e_exact = restitution_from_alpha(0.5)
    errs = [abs(binary_impact(K, M_EFF, 0.5, 1.0, steps_per_contact=n).restitution - e_exact)
            for n in (25, 100, 400)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 5e-4 * e_exact


def test_user_time_step_and_history():
    t_c = contact_time(M_EFF, K, 1.0)
    res = binary_impact(K, M_EFF, 0.077, 1.0, dt=t_c / 200, record=True)
    assert res.dt == pytest.approx(t_c / 200)
    h = res.history
    assert h["overlap"].shape == (res.n_steps, 1)
    assert np.max(h["overlap"]) <= res.max_overlap * (1 + 1e-12)
    # Eq. (4) taken literally pulls at the end of the contact: a few percent of the peak
    assert h["force"].min() < 0.0
    assert h["force"].min() > -0.05 * h["force"].max()
    clamped = binary_impact(K, M_EFF, 0.077, 1.0, dt=t_c / 200, record=True, no_attraction=True)
    assert clamped.history["force"].min() >= 0.0


def scene_impact(damping_mass, wall, v=1.0, steps_per_contact=500):
    """A head-on impact at relative speed v through the whole damper model (Scene,
    compute_forces, velocity Verlet): two grains meeting in mid-cavity, or one grain hitting
    the floor; Table 1 contacts with the given damping mass, no friction, no gravity, at
    ``steps_per_contact`` steps per elastic contact time. Returns the restitution."""
    from .simhelpers import manual_run, small_config
    from refdem.model.presets import table1_contact_model
    contacts = table1_contact_model(damping_mass=damping_mass).scaled(friction=0.0)
    cfg = small_config(per_cavity=1 if wall else 2, contacts=contacts, gravity=0.0,
                       model="prescribed", amplitude=0.0)
    m, r = cfg.particle.mass, cfg.particle.radius
    if wall:
        m_eff, k_n = m, contacts.particle_wall.stiffness
        pos, vel = [[0.0, r + 1e-7, 0.0]], [[0.0, -v, 0.0]]
    else:
        m_eff, k_n = m / 2, contacts.particle_particle.stiffness
        pos = [[-r - 0.5e-7, 0.01, 0.0], [r + 0.5e-7, 0.01, 0.0]]
        vel = [[v / 2, 0.0, 0.0], [-v / 2, 0.0, 0.0]]
    t_c = contact_time(m_eff, k_n, v)
    dt = t_c / steps_per_contact
    state, forces, *_ = manual_run(cfg, pos, vel, dt=dt, steps=int((1e-7 / v + 1.3 * t_c) / dt))
    assert forces.n_contacts == 0                          # the contact has ended
    if wall:
        return state.vel[0, 1] / v
    return (state.vel[1, 0] - state.vel[0, 0]) / v


def test_tsuji_particle_mass_convention_through_the_scene():
    """docs/theory.md Sec. 1.7: with damping_mass = "particle" (Tsuji 1992: c_n = alpha
    sqrt(m K) with the particle mass for a pair too) the pair damping is sqrt(2) alpha in
    reduced-mass terms, so Table 1's alpha = 0.077 gives the pair restitution 0.85798 instead
    of 0.89741, and wall contacts are unchanged. Through the whole force path (a head-on pair
    and a floor impact in the damper scene, not the alpha -> e map) against the closed form
    e = exp(-pi z/sqrt(1 - z^2)), z = alpha_eff/sqrt(5) (Sec. 3.2), evaluated here.
    Measured at 500 steps per contact: pair +4.8e-6 (particle), -2.9e-5 (reduced); the floor
    -1.8e-5 relative in both; tolerance 2e-4 (Sec. 5.1: the attractive convention's error at
    500 steps is irregular, up to 5.3e-5 at this alpha), far below the 4.4 % between the two."""
    def closed(alpha_eff):
        z = alpha_eff / np.sqrt(5.0)
        return np.exp(-np.pi * z / np.sqrt(1.0 - z * z))

    e_particle, e_reduced = closed(np.sqrt(2.0) * 0.077), closed(0.077)
    assert e_particle == pytest.approx(0.85798, abs=5e-6)          # the documented digits
    assert e_reduced == pytest.approx(0.89741, abs=5e-6)
    assert scene_impact("particle", wall=False) == pytest.approx(e_particle, rel=2e-4)
    assert scene_impact("reduced", wall=False) == pytest.approx(e_reduced, rel=2e-4)
    assert scene_impact("particle", wall=True) == pytest.approx(e_reduced, rel=2e-4)


@pytest.mark.parametrize("kwargs, match", [
    (dict(K=-1.0), r"K = -1.0 is out of range: must be > 0"),
    (dict(m_eff=0.0), r"m_eff = 0.0 is out of range"),
    (dict(alpha=-0.2), r"alpha = -0.2 is out of range: must be >= 0"),
    (dict(v=0.0), r"v = 0.0 is out of range: must be > 0"),
    (dict(v=np.inf), r"v = inf is out of range"),
    (dict(dt=-1e-6), r"dt = -1e-06 is out of range"),
    (dict(dt=1e-3), r"dt = 0.001 is out of range: must be <= t_c/10"),
    (dict(geometry="sphere"), r"geometry = 'sphere' is not allowed"),
])
def test_bad_inputs(kwargs, match):
    args = dict(K=K, m_eff=M_EFF, alpha=0.1, v=1.0)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        binary_impact(**args)


def test_overdamped_attractive_contact_is_reported():
    with pytest.raises(RuntimeError, match="had not ended"):
        binary_impact(K, M_EFF, 3.0, 1.0, steps_per_contact=20)


def _linear_spring_dashpot(t, t0, v=0.8, w0=2.0e4, zeta=0.2):
    """Exact overlap, its rate and the unclamped force/m of a linear spring-dashpot impact
    at speed v touching at t0, free flight before and after; with its known answers."""
    wd = w0 * np.sqrt(1.0 - zeta ** 2)
    a = zeta * w0
    tc = np.pi / wd                                          # the overlap returns to 0
    e = np.exp(-zeta * np.pi / np.sqrt(1.0 - zeta ** 2))
    t_peak = np.arctan2(wd, a) / wd                          # rate = 0
    peak = v / wd * np.exp(-a * t_peak) * np.sin(wd * t_peak)
    t_force = np.arctan2(wd, a - w0 / (2.0 * zeta)) / wd     # w0^2 delta + 2 zeta w0 rate = 0
    s = t[:, None] - t0
    inside = (s > 0.0) & (s < tc)
    damp = np.exp(-a * s)
    delta = np.where(s <= 0.0, v * s, np.where(inside, v / wd * damp * np.sin(wd * s),
                                               -e * v * (s - tc)))
    in_rate = v * damp * (np.cos(wd * s) - a / wd * np.sin(wd * s))
    rate = np.where(s <= 0.0, v, np.where(inside, in_rate, -e * v))
    force = w0 ** 2 * delta + 2.0 * zeta * w0 * rate
    return delta, rate, force, dict(tc=tc, e=e, peak=peak, t_force=t_force)


def test_impact_summary_of_an_exact_linear_spring_dashpot_impact():
    """The exact impact sampled at 200 samples per contact, first touch inside a step at two
    phases (a batch of 2): e exactly (free flight after the contact), the contact time and the
    touch to the linear interpolation's O(dt^2), the parabolic peak better than the sampled one."""
    dt = _linear_spring_dashpot(np.zeros(1), 0.0)[3]["tc"] / 200
    t = np.arange(-5, 260) * dt
    t0 = np.array([0.3, 0.71]) * dt
    delta, rate, force, ref = _linear_spring_dashpot(t, t0)
    sampled = impact_summary(delta, rate, t)
    parabola = impact_summary(delta, rate, t, peak="parabola")
    assert sampled.restitution.shape == (2,)
    np.testing.assert_allclose(sampled.restitution, ref["e"], rtol=1e-12)
    np.testing.assert_allclose(sampled.impact_speed, 0.8, rtol=1e-15)
    np.testing.assert_allclose(sampled.contact_time, ref["tc"], rtol=1e-5)
    np.testing.assert_allclose(sampled.t_touch, t0, atol=1e-3 * dt)
    np.testing.assert_array_equal(sampled.touch_index, [6, 6])          # t[6] = dt > t0
    np.testing.assert_allclose(sampled.max_overlap, ref["peak"], rtol=1e-4)
    np.testing.assert_allclose(parabola.max_overlap, ref["peak"], rtol=1e-6)
    assert np.all(abs(parabola.max_overlap - ref["peak"]) < abs(sampled.max_overlap - ref["peak"]))
    # a uniform step instead of the times: sample 0 is t = 0, the same numbers 5 steps later
    uniform = impact_summary(delta, rate, dt=dt)
    np.testing.assert_allclose(uniform.t_touch, sampled.t_touch + 5 * dt, rtol=1e-12)
    np.testing.assert_allclose(uniform.contact_time, sampled.contact_time, rtol=1e-9)
    # one impact at a time: floats
    one = impact_summary(delta[:, 1], rate[:, 1], t)
    assert isinstance(one.restitution, float) and one.contact_time == sampled.contact_time[1]
    # the contact ends where a second signal (the unclamped force) first reaches 0
    clamped = impact_summary(delta, rate, t, end_signal=force)
    np.testing.assert_allclose(clamped.t_end - clamped.t_touch, ref["t_force"], rtol=1e-5)
    assert np.all(clamped.end_index < sampled.end_index)
    # the rebound read at the last sample (free flight: the same speed)
    np.testing.assert_allclose(impact_summary(delta, rate, t, rebound="last").restitution,
                               ref["e"], rtol=1e-12)


def test_impact_summary_refuses_a_series_without_a_whole_contact():
    t = np.arange(300) * 1e-6
    delta, rate, _, _ = _linear_spring_dashpot(t, 20e-6)       # in contact from sample 21 to 180
    with pytest.raises(IncompleteImpactError, match="does not end"):
        impact_summary(delta[:100], rate[:100], t[:100])
    with pytest.raises(IncompleteImpactError, match="no sample enters contact"):
        impact_summary(delta[:20], rate[:20], t[:20])
    with pytest.raises(IncompleteImpactError, match="no sample enters contact"):
        impact_summary(delta[30:], rate[30:], t[30:])         # starts in contact
    with pytest.raises(ValueError, match="exactly one of t"):
        impact_summary(delta, rate, t, dt=1e-6)
    with pytest.raises(ValueError, match="normal_velocity has shape"):
        impact_summary(delta, rate[1:], t)


@pytest.mark.parametrize("no_attraction", [False, True])
def test_line_step_is_the_damper_integrator_on_one_coordinate(no_attraction):
    """binary_impact's line step (refdem.model.impact.line_step) is the scheme the damper
    runs: the same floor impact through the whole model (Scene, compute_forces,
    velocity_verlet_step, the one step loop) gives the same restitution and peak overlap
    to round-off, and the same contact time (to round-off with attraction allowed)."""
    import dataclasses

    from refdem.model.integrate import Observer, Stepping, advance
    from refdem.model.neighbors import VerletList
    from refdem.model.presets import saeki2005, table1_contact_model
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State

    alpha, v = 0.3, 0.5
    contacts = table1_contact_model().scaled(alpha=alpha, friction=0.0,
                                             no_attraction=no_attraction)
    cfg = saeki2005(n_cavities=1, per_cavity=1, contacts=contacts, gravity=0.0,
                    model="prescribed")
    m, r, K = cfg.particle.mass, cfg.particle.radius, contacts.particle_wall.stiffness
    dt = contact_time(m, K, v) / 200
    scene = dataclasses.replace(scene_from_configs([cfg], dt), amplitude=np.zeros(1))
    state = State(0.0, np.array([[0.0, r, 0.0]]), np.array([[0.0, -v, 0.0]]), np.zeros((1, 3)),
                  np.zeros(1), np.zeros(1), np.zeros(1, np.int64), np.zeros(1, np.int64))
    stepping = Stepping.start(state, scene, VerletList.for_scene(scene, cfg.numerics.skin))
    overlap, speed, unclamped = [0.0], [v], [0.0]

    def sample(s):
        y, vy = s.state.pos[0, 1], s.state.vel[0, 1]
        overlap.append(r - y)
        speed.append(-vy)
        delta = max(r - y, 0.0)
        unclamped.append(K * delta ** 1.5 + scene.c_flat * delta ** 0.25 * -vy)
        return len(overlap) > 50 and (overlap[-1] <= 0.0 or (no_attraction and unclamped[-1] <= 0))

    advance(stepping, 2000, (Observer(1, sample),))
    full = impact_summary(np.array(overlap), np.array(speed), dt=dt, impact_speed=v,
                          end_signal=np.array(unclamped) if no_attraction else None,
                          peak="parabola")
    line = binary_impact(K, m, alpha, v, dt=dt, no_attraction=no_attraction)
    assert full.restitution == pytest.approx(line.restitution, rel=1e-9)
    assert full.max_overlap == pytest.approx(line.max_overlap, rel=1e-9)
    if not no_attraction:
        assert full.contact_time == pytest.approx(line.contact_time, rel=1e-9)
    else:  # the end signal here is built from the final velocity, the line's from the
        # predicted one (which the 3-D step does not return): the end differs within a step
        assert full.contact_time == pytest.approx(line.contact_time, abs=dt)
