"""Contact laws (Eqs. 4, 5, 6, 12, 13): invariants checked with hypothesis."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from refdem.model.contact import (contact_forces, damping_coefficient, friction_force, normal_force,
                            stable_slip_speed, sum_per_particle)
from refdem.model.contact.laws import ROLLING_SPHERE_MASS_FACTOR
from refdem.model.geometry import pair_geometry

from .strategies import (RAMP, batches, contacts, friction_coefficients, log_uniform, normal_speeds,
                         slip_ratios, sticking_states, unit_vectors)

K = 1.0e7
M = 1.3459e-4
R = 0.003
C_N = float(damping_coefficient(0.077, M / 2, K))

def forces_of(pos_i, pos_j, vel_i, vel_j, om_i, om_j, mu=0.52, slip=RAMP, no_attraction=False,
              K=K, c_n=C_N, r=R):
    geom = pair_geometry(pos_i, pos_j, vel_i, vel_j, om_i, om_j, r, r)
    return geom, contact_forces(geom, K, c_n, mu, slip, r, r, no_attraction)


def test_pair_geometry_definitions():
    pos_i = np.array([[0.0, 0.0, 0.0]])
    pos_j = np.array([[0.0059, 0.0, 0.0]])
    vel_i = np.array([[0.2, 0.1, 0.0]])
    vel_j = np.array([[-0.1, 0.0, 0.3]])
    om_i = np.array([[0.0, 0.0, 10.0]])
    om_j = np.zeros((1, 3))
    g = pair_geometry(pos_i, pos_j, vel_i, vel_j, om_i, om_j, R, R)
    assert g.overlap[0] == pytest.approx(1e-4, rel=1e-9)          # Eq. (6)
    np.testing.assert_allclose(g.normal[0], [1, 0, 0])
    assert g.overlap_rate[0] == pytest.approx(0.3, rel=1e-12)      # approaching
    # contact point velocity of i: v_i + w_i x (r n) = (0.2, 0.1 + 0.03, 0)
    np.testing.assert_allclose(g.tangential_velocity[0], [0.0, 0.13, -0.3], atol=1e-12)


def test_coincident_centres_no_nan():
    p = np.zeros((2, 3))
    v = np.ones((2, 3))
    g = pair_geometry(p, p, v, -v, v, v, R, R)
    assert np.all(np.isfinite(g.normal)) and np.all(np.isfinite(g.tangential_velocity))
    f = contact_forces(g, K, C_N, 0.5, 1e-3, R, R)
    assert all(np.all(np.isfinite(x)) for x in f)


@given(batch=batches())
def test_newton_third_law_and_torques(batch):
    """Swapping i and j negates the force and swaps the torques (Newton's third law), for
    any contact state: grazing to 5 % overlaps, any normal speed, slips across the ramp.
    Exact: the swap negates p_j - p_i, v_i - v_j and n bit for bit and adds the spins in
    the other order (commutative), so every product is the same up to sign (measured: 0
    difference; asserted with array_equal)."""
    c = batch.contacts[0]
    pos_i, pos_j, vel_i, vel_j, om_i, om_j = batch.args
    _, f_ij = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=c.mu, r=c.r)
    _, f_ji = forces_of(pos_j, pos_i, vel_j, vel_i, om_j, om_i, K=c.K, c_n=c.c_n, mu=c.mu, r=c.r)
    np.testing.assert_array_equal(f_ji.force, -f_ij.force)
    np.testing.assert_array_equal(f_ji.torque_i, f_ij.torque_j)
    np.testing.assert_array_equal(f_ji.torque_j, f_ij.torque_i)
    # angular momentum about the contact point is conserved: torques about each centre
    # plus r x F of the forces cancel  (r_i n x f_t + r_j n x f_t = (r_i + r_j) n x f_t);
    # one rounding of each of the few products: 1e-14 of the largest torque r mu f_n
    # (measured: no difference at all over 5000 examples)
    n = (pos_j - pos_i) / np.linalg.norm(pos_j - pos_i, axis=1)[:, None]
    scale = c.r * c.mu * np.max(np.abs(f_ij.f_elastic + f_ij.f_damping), initial=0.0)
    np.testing.assert_allclose(f_ij.torque_i + f_ij.torque_j, 2 * c.r * np.cross(n, f_ij.friction),
                               rtol=1e-12, atol=1e-14 * scale + 1e-300)


@given(batch=batches(), no_attraction=st.booleans())
def test_force_splits_into_normal_and_coulomb_bounded_friction(batch, no_attraction):
    """The force on i is -(f_e + f_d) n plus a friction perpendicular to n with
    |f_t| <= mu max(f_e + f_d, 0) (Eq. 5, Coulomb bound, never from an attractive f_n), and
    the elastic part is Hertz's K delta^(3/2) (Eq. 4) at the drawn overlap (recovered from
    the positions: 2r - |p_j - p_i| loses up to ~1e-15 |p| absolute, i.e. a relative
    1.5 x 1e-15 |p|/delta in delta^1.5, which is the tolerance below; measured worst 0.32 of
    it over 8000 examples)."""
    c = batch.contacts[0]
    g, f = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=c.mu, r=c.r, no_attraction=no_attraction)
    f_n = f.f_elastic + f.f_damping
    delta = np.array([x.overlap for x in batch.contacts])
    reach = np.abs(batch.pos_i).max(axis=1) + np.abs(batch.pos_j).max(axis=1)
    np.testing.assert_allclose(f.f_elastic, c.K * delta ** 1.5,
                               rtol=1e-13 + np.max(1.5 * 1e-15 * reach / delta))
    # v_t = v_c - (v_c . n) n is normal to n only up to the rounding of the dot product, the
    # subtraction and n itself, ~7 ulp = 1.5e-15 of |v_c|, and f_t ~ mu f_n v_t/RAMP; the
    # dot product f_t . n adds 1e-15 |f_t|. So the friction's normal component is at most
    # mu |f_n| (1.5e-15 |v_c|/RAMP + 1e-15) (measured 0.19 of it over 5000 examples; with
    # 4e-16 |v_c| the thorough profile found 1.3 times that: no slip, approaching at 1 m/s,
    # the friction of the rounding noise in v_t); the normal force along n to that plus
    # 1e-15 |f_n| (measured 0.57 of it).
    v_c = np.linalg.norm(batch.vel_i - batch.vel_j, axis=1) + 2 * c.r * np.linalg.norm(
        batch.omega_i + batch.omega_j, axis=1)
    normal_part = c.mu * np.abs(f_n) * (1.5e-15 * v_c / RAMP + 1e-15) + 1e-300
    assert np.all(np.abs(np.einsum("ij,ij->i", f.friction, g.normal)) <= normal_part)
    along = np.einsum("ij,ij->i", f.force, g.normal)
    assert np.all(np.abs(along + f_n) <= 1e-15 * np.abs(f_n) + normal_part)
    assert np.all(np.linalg.norm(f.friction, axis=1) <= c.mu * np.maximum(f_n, 0.0) * (1 + 1e-12))
    if no_attraction:
        assert np.all(f_n >= 0.0)                      # clamped: never attractive


@given(c=contacts(), gap=log_uniform(1e-12, 1.0), rate=normal_speeds)
def test_zero_force_without_overlap(c, gap, rate):
    """Apart (delta = -gap r, from grazing to a radius) or just touching: exactly no force."""
    for overlap in (0.0, -0.0, -gap * c.r):
        for no_attraction in (False, True):
            f_e, f_d = normal_force(overlap, rate, c.K, c.c_n, no_attraction)
            assert f_e == 0.0 and f_d == 0.0


@given(c=contacts(), s=st.floats(0.01, 100.0))
def test_hertz_scaling(c, s):
    """Eq. (4)'s elastic part is K delta^(3/2) from grazing to large overlaps, so scaling
    the overlap by s scales it by s^(3/2) (a few roundings: 5.6e-16 measured over 5000
    examples, 1e-12 asserted; K delta^(3/2) itself to 4.4e-16, 1e-14 asserted)."""
    f1, _ = normal_force(c.overlap, 0.0, c.K, c.c_n)
    f2, _ = normal_force(s * c.overlap, 0.0, c.K, c.c_n)
    assert f2 == pytest.approx(s ** 1.5 * f1, rel=1e-12)
    assert f1 == pytest.approx(c.K * c.overlap ** 1.5, rel=1e-14)


@given(c=contacts())
def test_damping_part_and_its_power(c):
    """Eq. (4)'s damping part is c_n delta^(1/4) d(delta)/dt at any overlap, speed and alpha
    (overdamped included); its power f_d d(delta)/dt is never negative (damping never creates
    energy); the clamped convention only raises f_d, to no more than -f_e (never attractive)."""
    delta, rate = c.overlap, c.rate
    f_e, f_d = normal_force(delta, rate, c.K, c.c_n)
    assert f_d == pytest.approx(c.c_n * delta ** 0.25 * rate, rel=1e-12, abs=1e-300)
    assert f_d * rate >= 0.0                       # damping never creates energy
    f_e2, f_d2 = normal_force(delta, rate, c.K, c.c_n, no_attraction=True)
    assert f_e2 == f_e
    assert f_e2 + f_d2 >= 0.0                      # clamped: never attractive
    assert f_d2 * rate >= 0.0
    assert f_d2 >= f_d
    assert f_d2 == (f_d if f_e + f_d >= 0.0 else -f_e)   # and changed only where attractive


def test_no_attraction_only_changes_attractive_contacts():
    delta = np.full(4, 1e-6)
    rate = np.array([1.0, 0.0, -0.01, -100.0])
    f_e, f_d = normal_force(delta, rate, K, C_N)
    g_e, g_d = normal_force(delta, rate, K, C_N, no_attraction=True)
    attractive = f_e + f_d < 0
    assert attractive.tolist() == [False, False, False, True]
    np.testing.assert_array_equal(g_d[~attractive], f_d[~attractive])
    assert g_e[3] + g_d[3] == 0.0


def normal_forces():
    """A normal force: attractive or zero (friction must ignore it), or Hertz's K delta^(3/2)
    of a drawn contact (grazing to large)."""
    return st.one_of(st.just(0.0), log_uniform(1e-9, 10.0).map(lambda f: -f),
                     contacts().map(lambda c: c.K * c.overlap ** 1.5))


@given(f_n=normal_forces(), mu=friction_coefficients, slip_speed=log_uniform(1e-8, 1.0),
       ratio=slip_ratios, direction=unit_vectors())
def test_friction_bounded_and_dissipative(f_n, mu, slip_speed, ratio, direction):
    """Eq. (5) regularised: |f_t| = mu f_n min(|v_t|/s, 1) <= mu f_n at any slip, below, at
    and above the ramp's speed s; it opposes v_t (never creates energy); an attractive f_n
    gives no friction."""
    v = ratio * slip_speed * direction[None, :]
    f = friction_force(np.array([f_n]), v, mu, slip_speed)
    mag = np.linalg.norm(f)
    assert mag <= mu * max(f_n, 0.0) * (1 + 1e-12)        # |f_t| <= mu f_n
    assert mag == pytest.approx(mu * max(f_n, 0.0) * min(ratio, 1.0), rel=1e-12, abs=1e-300)
    assert np.dot(f[0], v[0]) <= 0.0                      # never creates energy
    if ratio > 0.0 and mag > 0.0:
        np.testing.assert_allclose(f[0] / mag, -direction, atol=1e-12)
    if f_n <= 0.0:
        assert mag == 0.0                                 # negative f_n never used


@given(f_n=normal_forces(), mu=friction_coefficients, slip_speed=log_uniform(1e-8, 1.0),
       ratios=st.tuples(slip_ratios, slip_ratios), directions=st.tuples(unit_vectors(), unit_vectors()),
       same_direction=st.booleans())
def test_friction_is_continuous_across_the_ramp(f_n, mu, slip_speed, ratios, directions,
                                                same_direction):
    """The regularised friction is Lipschitz with constant mu f_n/s everywhere, across the
    ramp's edge |v_t| = s as well: |f(v1) - f(v2)| <= (mu f_n/s) |v1 - v2| (v -> v/max(|v|, s)
    is s times the projection onto the ball of radius 1 of v/s, a 1-Lipschitz map). So
    friction jumps nowhere, and just below and above the edge (|v_t| = s (1 -+ 1e-9)) it
    differs from full Coulomb by at most mu f_n 1e-9. Tolerance: a few roundings of f,
    1e-12 mu f_n."""
    d2 = directions[0] if same_direction else directions[1]
    v = np.array([ratios[0] * slip_speed * directions[0], ratios[1] * slip_speed * d2])
    f = friction_force(np.full(2, f_n), v, mu, slip_speed)
    coulomb = mu * max(f_n, 0.0)
    jump = np.linalg.norm(f[0] - f[1])
    assert jump <= coulomb / slip_speed * np.linalg.norm(v[0] - v[1]) + 1e-12 * coulomb
    for ratio, force in zip(ratios, f):
        if abs(ratio - 1.0) <= 1e-9:
            assert np.linalg.norm(force) == pytest.approx(coulomb, rel=1.01e-9, abs=1e-300)


def test_friction_regimes():
    f_n, mu, slip = 2.0, 0.5, 1e-3
    v = np.array([[0.0, 0.0, 0.0], [0.5e-3, 0, 0], [1e-3, 0, 0], [0.3, 0.4, 0.0]])
    f = friction_force(np.full(4, f_n), v, mu, slip)
    np.testing.assert_array_equal(f[0], 0.0)                       # no direction invented
    np.testing.assert_allclose(f[1], [-0.5, 0, 0], rtol=1e-12)     # linear ramp: half of mu f_n
    np.testing.assert_allclose(f[2], [-1.0, 0, 0], rtol=1e-12)     # full Coulomb from the slip speed
    np.testing.assert_allclose(f[3], [-0.6, -0.8, 0.0], rtol=1e-12)  # Eq. (5): -mu f_n v/|v|


@given(state=sticking_states(), ratio=slip_ratios)
def test_stable_slip_speed_never_reverses_the_slip(state, ratio):
    """With the implicit slip speed s = 4 mu f_n dt/m_t, one explicit kick of friction brings
    the slip at most to zero, from any slip below, at or above the ramp's edge (v = ratio s),
    for any physical f_n, mu, m_t and dt; inside the ramp it removes a quarter of the slip
    (h = 1/4, docs/theory.md Sec. 1.9); beyond it the force is full Coulomb. Tolerance: a few
    roundings of v, 1e-12 v."""
    f_n, mu, m_t, dt = state.f_n, state.mu, state.m_t, state.dt
    s = stable_slip_speed(f_n, mu, m_t, dt)
    v = ratio * s
    f = friction_force(np.array([f_n]), np.array([[v, 0.0, 0.0]]), mu, s)[0, 0]
    v_after = v + f * dt / m_t
    assert v_after >= -1e-12 * v
    if ratio <= 1.0:
        assert v_after == pytest.approx(0.75 * v, rel=1e-12, abs=1e-300)
    else:
        assert f == pytest.approx(-mu * f_n, rel=1e-12)
        assert v_after == pytest.approx(v - s / 4, rel=1e-12, abs=1e-12 * v)


@given(state=sticking_states())
def test_sticking_contact_holds_a_sub_coulomb_load(state):
    """A contact loaded tangentially by F = phi mu f_n below the Coulomb limit (phi < 1),
    kicked step by step from rest with the implicit slip speed s = 4 s*, s* = mu f_n dt/m_t:
    friction holds the load. The slip obeys v_{k+1} = v_k + (dt/m_t)(F - mu f_n v_k/s)
    = v_k + (phi s - v_k)/4, so v_k = phi s (1 - (3/4)^k) exactly: it creeps at 4 phi s*
    (docs/theory.md Sec. 6), never reaches the ramp's edge (no sliding) and the friction
    there balances the load, |f_t| = phi mu f_n < mu f_n. Tolerance: the rounding of 60
    steps, 1e-13 relative (measured 5.6e-16 over 5000 examples, and the balance 4.4e-16 for
    1e-14 asserted); the strict v < s is asserted where 1 - phi is
    above the rounding (the thorough profile drew phi = 1 - 1.1e-16, where phi mu f_n
    rounds to mu f_n)."""
    f_n, mu, m_t, dt, phi = state.f_n, state.mu, state.m_t, state.dt, state.phi
    s = stable_slip_speed(f_n, mu, m_t, dt)
    assert s == pytest.approx(4 * mu * f_n * dt / m_t, rel=1e-15)
    load = phi * mu * f_n
    v = np.zeros((1, 3))
    for k in range(1, 61):
        f = friction_force(np.array([f_n]), v, mu, s)
        v = v + dt / m_t * (f + np.array([[load, 0.0, 0.0]]))
        assert v[0, 0] == pytest.approx(phi * s * (1 - 0.75 ** k), rel=1e-13, abs=1e-300)
        if phi < 1.0 - 1e-12:                                 # a margin above the rounding
            assert v[0, 0] < s                                # never slides
    f = friction_force(np.array([f_n]), np.array([[phi * s, 0.0, 0.0]]), mu, s)[0]
    np.testing.assert_allclose(f, [-load, 0.0, 0.0], rtol=1e-14, atol=1e-300)   # holds the load


def test_rolling_sphere_tangential_mass():
    """An impulse J at the contact changes the slip by J (7/2)/m_eff for rolling spheres."""
    m, r, I = M, R, 0.4 * M * R ** 2
    n = np.array([1.0, 0.0, 0.0])
    J = np.array([0.0, 1e-6, 0.0])  # on i, at its contact point r n; -J on j at -r n
    dv_i, dv_j = J / m, -J / m
    dw_i, dw_j = np.cross(r * n, J) / I, np.cross(-r * n, -J) / I
    g0 = pair_geometry(np.zeros((1, 3)), [2 * r * n], np.zeros((1, 3)), np.zeros((1, 3)),
                       np.zeros((1, 3)), np.zeros((1, 3)), r, r)
    g1 = pair_geometry(np.zeros((1, 3)), [2 * r * n], [dv_i], [dv_j], [dw_i], [dw_j], r, r)
    dslip = g1.tangential_velocity[0] - g0.tangential_velocity[0]
    m_eff = m / 2
    np.testing.assert_allclose(dslip, J / (ROLLING_SPHERE_MASS_FACTOR * m_eff), rtol=1e-12)


def rounding_tolerance(f, g, c, pos_scale, vel_scale, eps_in=1e-15):
    """Per-contact tolerance (N) on a force recomputed from inputs rounded anew (rotated,
    shifted or boosted), propagated to first order from an input rounding eps_in x scale
    (each rotated coordinate is a 3-term dot product with rounded entries of Q: about 4 ulp,
    9e-16): the overlap's error d(delta) = eps_in pos_scale moves f_e by
    1.5 f_e d(delta)/delta and f_d by 0.25 f_d d(delta)/delta; the contact-point velocity's
    error eps_in vel_scale moves f_d by c_n delta^(1/4) times it and f_t by mu f_n times it
    over the ramp's speed; and the normal's error eps_in pos_scale/(2r) turns the
    contact-point velocity by as much, which moves v_t by |v_c| times it. Measured worst
    ratio of the error to this bound: in each test's docstring (with eps_in = 4e-16 and no
    turn of the normal the rotation reached 1.08 of it, and the thorough profile found a
    shifted no-slip contact at 1.2 times it)."""
    d_delta = eps_in * pos_scale / g.overlap
    dv = eps_in * vel_scale * (1.0 + pos_scale / (2.0 * c.r))
    f_n = np.abs(f.f_elastic + f.f_damping)
    return (1.5 * f.f_elastic * d_delta + 0.25 * np.abs(f.f_damping) * d_delta
            + c.c_n * g.overlap ** 0.25 * dv
            + c.mu * (f_n * dv / RAMP + 1.5 * f_n * d_delta) + 1e-300)


def scales(batch):
    """Largest |position| and |contact-point velocity terms| of each contact of a batch."""
    c = batch.contacts[0]
    pos = np.maximum(np.abs(batch.pos_i).max(axis=1), np.abs(batch.pos_j).max(axis=1))
    vel = (np.abs(batch.vel_i).max(axis=1) + np.abs(batch.vel_j).max(axis=1)
           + 2 * c.r * (np.abs(batch.omega_i).max(axis=1) + np.abs(batch.omega_j).max(axis=1)))
    return pos, vel


@given(batch=batches(), angles=st.tuples(st.floats(-math.pi, math.pi), st.floats(-math.pi / 2, math.pi / 2),
                                         st.floats(-math.pi, math.pi)))
def test_rotation_objectivity(batch, angles):
    """Rotating positions, velocities and spins rotates forces and torques, at any contact
    state (grazing to large overlaps, slips across the ramp). The tolerance is the propagated
    rounding of rounding_tolerance (a rotated grazing contact's overlap is known only to
    ~1e-15 |p|); measured worst error/tolerance 0.75 (forces), 0.24 (torques), 0.41 (f_e)
    over 5000 examples."""
    c = batch.contacts[0]
    Q = Rotation.from_euler("zyx", angles).as_matrix()
    g, f = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=c.mu, r=c.r)
    _, fr = forces_of(*(a @ Q.T for a in batch.args), K=c.K, c_n=c.c_n, mu=c.mu, r=c.r)
    tol = rounding_tolerance(f, g, c, *scales(batch))
    assert np.all(np.linalg.norm(fr.force - f.force @ Q.T, axis=1) <= tol)
    assert np.all(np.linalg.norm(fr.torque_i - f.torque_i @ Q.T, axis=1) <= c.r * tol)
    assert np.all(np.abs(fr.f_elastic - f.f_elastic) <= tol)


@given(batch=batches(), shift=st.tuples(*(st.floats(-0.05, 0.05),) * 3),
       boost=st.tuples(*(st.floats(-1.0, 1.0),) * 3))
def test_galilean_invariance(batch, shift, boost):
    """Translating the pair and giving both grains the same extra velocity changes no force
    (Galilean invariance), to the propagated rounding (rounding_tolerance, with the shift and
    the boost in the scales); measured worst error/tolerance 0.11 over 5000 examples."""
    c = batch.contacts[0]
    pos_i, pos_j, vel_i, vel_j, om_i, om_j = batch.args
    g, f = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=c.mu, r=c.r)
    _, ft = forces_of(pos_i + shift, pos_j + shift, vel_i + boost, vel_j + boost, om_i, om_j,
                      K=c.K, c_n=c.c_n, mu=c.mu, r=c.r)
    pos, vel = scales(batch)
    tol = rounding_tolerance(f, g, c, pos + np.abs(shift).max(), vel + 2 * np.abs(boost).max())
    assert np.all(np.linalg.norm(ft.force - f.force, axis=1) <= tol)


@given(batch=batches(), no_attraction=st.booleans())
def test_damping_and_friction_never_create_energy(batch, no_attraction):
    """The power of the non-conservative parts on the relative motion is never positive, at
    any overlap, normal speed, slip (across the ramp) and alpha (overdamped too); and it is
    the power of the force pair and torques on the grains' actual motion. Tolerance: the
    rounding of that sum's terms, 1e-14 x |non-elastic force| x the velocity scale, plus the
    friction's normal component (v_t = v_c - (v_c . n) n is normal to n only to 4e-16 |v_c|,
    so f_t . n ~ mu f_n 4e-16 |v_c|/RAMP: with no real slip the friction of the rounding
    noise has any direction) times the normal speed. Hypothesis found that term: a contact
    approaching at 1 m/s with no slip gave 4.9e-14 W against 6e-30 W booked. Measured worst
    error/tolerance 0.46 over 5000 examples."""
    c = batch.contacts[0]
    g, f = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=c.mu, r=c.r, no_attraction=no_attraction)
    assert np.all(f.power_damping >= 0.0)
    assert np.all(f.power_friction >= 0.0)
    pos_i, pos_j, vel_i, vel_j, om_i, om_j = batch.args
    # power of the force pair on the actual motion: the non-elastic part removes energy
    n = g.normal
    f_nonelastic_i = -(f.f_damping)[:, None] * n + f.friction
    power = (np.einsum("ij,ij->i", f_nonelastic_i, vel_i) - np.einsum("ij,ij->i", f_nonelastic_i, vel_j)
             + np.einsum("ij,ij->i", f.torque_i, om_i) + np.einsum("ij,ij->i", f.torque_j, om_j))
    _, vel = scales(batch)
    f_n = np.abs(f.f_elastic + f.f_damping)
    atol = (1e-14 * (np.abs(f.f_damping) + np.linalg.norm(f.friction, axis=1)) * vel
            + c.mu * f_n * 4e-16 * vel / RAMP * vel + 1e-300)
    assert np.all(np.abs(power + f.power_damping + f.power_friction) <= atol)


@given(batch=batches())
def test_mu_zero_skips_friction(batch):
    """mu = 0: no friction, no torque, no friction power, and the normal force of mu > 0."""
    c = batch.contacts[0]
    _, f = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=0.0, r=c.r)
    _, g = forces_of(*batch.args, K=c.K, c_n=c.c_n, mu=0.5, r=c.r)
    assert np.all(f.friction == 0.0) and np.all(f.torque_i == 0.0) and np.all(f.power_friction == 0.0)
    np.testing.assert_array_equal(f.f_elastic + f.f_damping, g.f_elastic + g.f_damping)


def test_sum_per_particle_matches_loop():
    """Eq. (12): a pair adds f to i and -f to j, a wall its force to its particle; torques
    likewise (each end its own); without torques the torque sums are zeros."""
    rng = np.random.default_rng(4)
    n, P, W = 9, 60, 40
    i, j, w = rng.integers(0, 7, P), rng.integers(0, 7, P), rng.integers(0, 7, W)
    f_pp, t_i, t_j = rng.normal(size=(3, P, 3))
    f_w, t_w = rng.normal(size=(2, W, 3))
    force, torque = sum_per_particle(n, i, j, f_pp, w, f_w, t_i, t_j, t_w)
    ref_f, ref_t = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(P):
        ref_f[i[k]] += f_pp[k]
        ref_f[j[k]] -= f_pp[k]
        ref_t[i[k]] += t_i[k]
        ref_t[j[k]] += t_j[k]
    for k in range(W):
        ref_f[w[k]] += f_w[k]
        ref_t[w[k]] += t_w[k]
    np.testing.assert_allclose(force, ref_f, rtol=1e-13, atol=1e-14)
    np.testing.assert_allclose(torque, ref_t, rtol=1e-13, atol=1e-14)
    assert force.shape == torque.shape == (n, 3)
    force0, torque0 = sum_per_particle(n, i, j, f_pp, w, f_w)
    np.testing.assert_array_equal(force0, force)
    assert np.all(torque0 == 0.0) and torque0.shape == (n, 3)
    empty = np.zeros(0, np.int64)
    force_e, _ = sum_per_particle(n, empty, empty, np.zeros((0, 3)), empty, np.zeros((0, 3)))
    assert np.all(force_e == 0.0) and force_e.shape == (n, 3)


def test_implicit_coulomb_step_removes_a_quarter_of_a_small_pair_slip():
    """Two touching grains of the damper (Table 1, implicit Coulomb slip speed, no gravity)
    with a tangential slip s far below the ramp's slip speed: one explicit kick of the
    forces and torques of compute_forces over the scene's dt removes a quarter of the
    contact-point slip.

    Independent expectation: the ramp's friction is mu f_n s/s_slip with s_slip =
    4 mu f_n dt/m_t (docs/theory.md: the ramp factor 4, h = 1/4 per step), and rigid-body
    kinematics (the test's own: impulse F dt on i at +r n, -F dt on j at -r n, m,
    I = (2/5) m r^2) turn the impulse into a change of slip of 7 F dt/m, which is -s/4 only
    with m_t = (2/7) m/2. Tolerance 1e-9: one force evaluation, no integration error."""
    from refdem.model.forces import compute_forces
    from refdem.model.presets import saeki2005
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    cfg = saeki2005(n_cavities=1, per_cavity=2, gravity=0.0, model="prescribed", amplitude=0.0)
    dt = cfg.time_step()
    scene = scene_from_configs([cfg], dt)
    m, r = cfg.particle.mass, cfg.particle.radius
    I = 0.4 * m * r * r
    delta, s = 2e-6, 1e-7
    pos = np.array([[-(r - delta / 2), 0.015, 0.0], [r - delta / 2, 0.015, 0.0]])
    vel = np.array([[0.0, s / 2, 0.0], [0.0, -s / 2, 0.0]])
    state = State(0.0, pos, vel, np.zeros((2, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(2, np.int64), np.zeros(2, np.int64))
    f = compute_forces(state, scene, np.array([[0, 1]]))
    K, mu = cfg.contacts.particle_particle.stiffness, cfg.contacts.particle_particle.friction
    np.testing.assert_allclose(f.force[0, 0], -K * delta ** 1.5, rtol=1e-12)   # Eq. (4)
    n = np.array([1.0, 0.0, 0.0])

    def slip(v, w):
        v_c = v[0] - v[1] + r * np.cross(w[0] + w[1], n)
        return v_c - np.dot(v_c, n) * n
    v_new = vel + dt * f.force / m
    w_new = dt * f.torque / I
    before, after = slip(vel, np.zeros((2, 3))), slip(v_new, w_new)
    np.testing.assert_allclose(before, [0.0, s, 0.0], atol=1e-20)
    np.testing.assert_allclose(after, 0.75 * before, rtol=1e-9, atol=1e-9 * s)
    # and the friction is below full Coulomb: the slip is inside the ramp
    assert np.linalg.norm(f.force[0, 1:]) < mu * K * delta ** 1.5
