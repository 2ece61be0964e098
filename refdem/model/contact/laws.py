"""Contact laws as pure vectorised functions (paper Eqs. 4, 5, 12, 13).

Every function works on arrays of contacts: scalars per contact have shape
(n,), vectors shape (n, 3). No Python loop over contacts. The pipeline, for a
wall contact as for a particle pair, is::

    geometry (overlap, normal, overlap_rate, tangential_velocity; refdem.model.geometry, Eqs. 6-8)
      -> normal_force (elastic and damping parts)
      -> friction_force (Coulomb)
      -> contact_torque
      -> sum_per_particle (np.bincount scatter-add)

Sign conventions: ``normal`` is the unit vector from particle i to its
partner j (the paper's n_ij; for a wall, from the particle centre towards
the wall). ``overlap`` delta > 0 means contact (Eqs. 6-8). ``overlap_rate``
is d(delta)/dt, positive while approaching. The normal force *magnitude*
f_n = f_elastic + f_damping pushes i along -normal. ``tangential_velocity``
is the velocity of i's contact point relative to j's, minus its normal part.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from refdem.model.vectors import cross, dot

#: Tangential effective mass of two rolling uniform spheres is (2/7) m_eff:
#: 1/m_t = (1/m_i + 1/m_j) (1 + r^2 m/I) with I = (2/5) m r^2.
ROLLING_SPHERE_MASS_FACTOR = 2.0 / 7.0


def damping_coefficient(alpha, m_eff, k_n):
    """Tsuji damping coefficient c_n = alpha sqrt(m_eff k_n), in N s m^(-5/4).

    ``alpha`` dimensionless, ``m_eff`` in kg (m_i m_j/(m_i + m_j); m for a
    wall), ``k_n`` in N/m^1.5. Multiplies delta^(1/4) d(delta)/dt in Eq. (4).
    Broadcasts.
    """
    return np.asarray(alpha, float) * np.sqrt(np.asarray(m_eff, float) * np.asarray(k_n, float))


def normal_force(overlap, overlap_rate, k_n, c_n, no_attraction=False):
    """Normal contact force of the paper's Eq. (4), split into its two parts.

    f_elastic = k_n delta^(3/2) and f_damping = c_n delta^(1/4) d(delta)/dt,
    in N, for ``overlap`` delta (m), ``overlap_rate`` (m/s), ``k_n``
    (N/m^1.5) and ``c_n`` (N s m^(-5/4), see :func:`damping_coefficient`).
    All broadcast; contacts with delta <= 0 get exactly zero force.

    ``no_attraction=True`` clamps the total at zero: where the damping part
    would make f_elastic + f_damping negative (separating fast), f_damping is
    set to -f_elastic. The damping part's power f_damping * overlap_rate is
    never negative in either convention, so damping never creates energy.

    Returns ``(f_elastic, f_damping)``; the magnitude along -normal on
    particle i is their sum.
    """
    overlap = np.asarray(overlap, float)
    delta = np.maximum(overlap, 0.0)
    f_elastic = np.asarray(k_n, float) * delta * np.sqrt(delta)
    f_damping = np.asarray(c_n, float) * np.sqrt(np.sqrt(delta)) * np.asarray(overlap_rate, float)
    f_damping = np.where(overlap > 0.0, f_damping, 0.0)
    if no_attraction:
        f_damping = np.maximum(f_damping, -f_elastic)
    return f_elastic, f_damping


def elastic_energy(overlap, k_n):
    """Elastic energy stored in a Hertz contact, (2/5) k_n delta^(5/2) (J).

    The work of the elastic part of Eq. (4) from first touch: the integral of
    k_n delta^(3/2) d(delta). ``overlap`` delta (m; <= 0 gives 0), ``k_n``
    (N/m^1.5). Broadcasts.
    """
    delta = np.maximum(np.asarray(overlap, float), 0.0)
    return 0.4 * np.asarray(k_n, float) * delta * delta * np.sqrt(delta)


#: Width of the friction ramp in units of the one-step stopping speed
#: mu f_n dt/m_t (see stable_slip_speed; ContactModel.slip_ramp_factor, whose
#: default this is). 4 since 2026-12-24 (2 before: it chattered in packed beds).
FRICTION_RAMP_FACTOR = 4.0


def stable_slip_speed(f_n, mu, m_t, dt, factor=FRICTION_RAMP_FACTOR):
    """Slip speed of the friction ramp that keeps explicit stepping stable.

    s = factor * mu f_n dt / m_t (m/s), for normal force ``f_n`` (N),
    friction coefficient ``mu``, tangential effective mass ``m_t`` (kg;
    (2/7) m_eff for rolling spheres, see ROLLING_SPHERE_MASS_FACTOR) and
    time step ``dt`` (s). Broadcasts.

    Used as ``slip_speed`` in :func:`friction_force`: above s friction is
    full Coulomb sliding; below it, it acts as a viscous damper
    mu f_n / s = m_t / (factor dt), which removes h = 1/factor of a slip per
    step. With factor = 1 one Euler kick would stop the slip exactly (the
    implicit Coulomb law), but velocity Verlet with the force at the
    predicted velocity has the recurrence matrix [[1 - h/2, h^2/2 - h/2],
    [1, -h]], whose eigenvalue reaches -1 at h = 1: a marginal, alternating
    (chattering) mode. For one contact, factor 2 (h = 1/2) has the
    eigenvalues 0.64 and -0.39 and factor 4 (h = 1/4, the default) 0.78 and
    -0.16; one step never reverses the slip. A grain held by several
    sticking contacts couples them through its velocity and spin, so the
    rate of the coupled mode is larger than 1/factor: with factor 2 grains of
    a resting or shaken bed chatter (their friction flips sign every step,
    bounded by mu f_n) and the ledger books friction the scheme did not
    dissipate; with 3 fewer do, with 4 none were found (``refdem bench
    chatter``, docs/theory.md "Friction chatter"). A mode of a bed's sticking
    contacts chatters when its coupling number (refdem.model.sticking; 1 for
    one contact, 3.2-3.3 in the paper's deepest bed) reaches the factor. The price of a wider
    ramp is a faster creep under a static load, factor * phi * s* with
    s* = mu f_n dt / m_t (docs/theory.md Sec. 6).
    """
    return (factor * np.asarray(mu, float) * np.maximum(np.asarray(f_n, float), 0.0) * dt
            / np.asarray(m_t, float))


def friction_force(f_n, tangential_velocity, mu, slip_speed):
    """Coulomb friction of the paper's Eq. (5), regularised at small slip speed.

    f_t = -mu f_n v_t / max(|v_t|, slip_speed)   (N, shape (n, 3))

    ``f_n`` (N, shape (n,)) is the total normal force; a negative value
    (attraction, allowed by Eq. 4 taken literally) is treated as zero, so
    friction never uses a negative normal force. ``tangential_velocity`` v_t
    (m/s, shape (n, 3)), ``mu`` (>= 0) and ``slip_speed`` (m/s, > 0, scalar or
    (n,)) broadcast.

    Above ``slip_speed`` this is pure Coulomb sliding, |f_t| = mu f_n. Below
    it the force falls linearly to zero with |v_t|, so it is continuous, is 0
    at v_t = 0 (no direction is invented), never exceeds mu f_n and always
    opposes v_t: friction never creates energy. See :func:`stable_slip_speed`
    for the slip speed that makes this the implicit Coulomb law.
    """
    f_n = np.maximum(np.asarray(f_n, float), 0.0)
    v_t = np.asarray(tangential_velocity, float)
    speed = np.sqrt(dot(v_t, v_t))
    denom = np.maximum(speed, slip_speed)
    scale = np.divide(np.asarray(mu, float) * f_n, denom,
                      out=np.zeros(np.broadcast(f_n, denom).shape), where=denom > 0.0)
    return -scale[..., None] * v_t


def contact_torque(radius, normal, f_t):
    """Torque of a tangential force about a sphere's centre, paper Eq. (13).

    T = r n x f_t (N m, shape (..., n, 3)) for the lever arm ``r`` (m, scalar,
    (n,), or (k, n) for k ends of each contact at once: n x f_t is computed
    once), unit ``normal`` n towards the contact point (n, 3) and ``f_t``
    (N, (n, 3)).
    """
    return np.asarray(radius, float)[..., None] * cross(normal, f_t)


class ContactForces(NamedTuple):
    """Forces of a set of contacts, with their parts and energy rates.

    Shapes: scalars (n,), vectors (n, 3). ``force`` acts on particle i; its
    partner j gets -force (Newton's third law). Powers are in W and are >= 0.
    """

    f_elastic: np.ndarray       #: k_n delta^(3/2) (N)
    f_damping: np.ndarray       #: c_n delta^(1/4) d(delta)/dt (N), clamped if no_attraction
    friction: np.ndarray        #: tangential force on i (N, (n, 3))
    force: np.ndarray           #: total force on i: -(f_elastic + f_damping) normal + friction
    torque_i: np.ndarray        #: r_i n x friction (N m)
    torque_j: np.ndarray        #: r_j n x friction (N m): the partner's torque
    power_damping: np.ndarray   #: f_damping * overlap_rate (W), dissipated by normal damping
    power_friction: np.ndarray  #: -friction . tangential_velocity (W), dissipated by friction


def contact_forces(geometry, k_n, c_n, mu, slip_speed, r_i, r_j,
                   no_attraction=False, *, m_t=None, dt=None,
                   ramp_factor=FRICTION_RAMP_FACTOR):
    """Compose the laws for a set of contacts: Eqs. (4), (5) and (13).

    ``geometry`` a :class:`refdem.model.geometry.PairGeometry` (overlap,
    normal, overlap_rate, tangential_velocity) of particle pairs
    (:func:`refdem.model.geometry.pair_geometry`) or of walls (with ``r_j``
    = 0 as the wall does not rotate), ``k_n`` (N/m^1.5), ``c_n``
    (N s m^(-5/4)), ``mu`` and ``slip_speed`` (m/s) scalars or (n,). With
    ``slip_speed=None`` the implicit Coulomb slip speed
    :func:`stable_slip_speed` is used, which needs the tangential effective
    masses ``m_t`` (kg) and the time step ``dt`` (s), with the ramp ``ramp_factor``
    (ContactModel.slip_ramp_factor). With ``mu`` = 0 the
    friction and torque work is skipped. Returns :class:`ContactForces`.
    """
    f_e, f_d = normal_force(geometry.overlap, geometry.overlap_rate, k_n, c_n, no_attraction)
    f_n = f_e + f_d
    force = -f_n[:, None] * geometry.normal
    power_damping = f_d * geometry.overlap_rate
    if np.all(np.asarray(mu) == 0.0):
        zeros3 = np.zeros_like(force)
        return ContactForces(f_e, f_d, zeros3, force, zeros3, zeros3, power_damping,
                             np.zeros_like(f_e))
    if slip_speed is None:
        if m_t is None or dt is None:
            raise ValueError("contact_forces: slip_speed = None (implicit Coulomb) needs m_t and dt")
        slip_speed = stable_slip_speed(f_n, mu, m_t, dt, ramp_factor)
    f_t = friction_force(f_n, geometry.tangential_velocity, mu, slip_speed)
    force = force + f_t
    # Eq. (13) at both ends: T_i = r_i n x f_t, and T_j = r_j (-n) x (-f_t) = r_j n x f_t
    lever_arms = np.stack(np.broadcast_arrays(np.asarray(r_i, float), np.asarray(r_j, float),
                                              f_n)[:2])
    torque_i, torque_j = contact_torque(lever_arms, geometry.normal, f_t)
    power_friction = -dot(f_t, geometry.tangential_velocity)
    return ContactForces(f_e, f_d, f_t, force, torque_i, torque_j, power_damping, power_friction)


def sum_per_particle(n_particles, pair_i, pair_j, pair_force, wall_particle, wall_force,
                     pair_torque_i=None, pair_torque_j=None, wall_torque=None):
    """Total contact force and torque on each particle, paper Eq. (12) (torques: Eq. 13).

    F_i = sum of the forces of i's contacts: a particle pair (``pair_i``,
    ``pair_j``, (P,) int) whose force on i is ``pair_force`` f (P, 3) adds f
    to i and -f to j (Newton's third law); a wall contact adds its
    ``wall_force`` (W, 3) to its particle ``wall_particle`` (W,) int. Forces
    in N. T_i likewise: a pair adds ``pair_torque_i`` to i and
    ``pair_torque_j`` to j (each (P, 3), N m, Eq. 13), a wall its
    ``wall_torque`` (W, 3) to its particle; with no torques given (None:
    frictionless contacts, whose torques are exactly 0) no torque is summed.

    Returns ``(force, torque)``, each (n_particles, 3) (torque zeros without
    torques). Summed with np.bincount, one call per component over the
    contact ends in the order (i of every pair, j of every pair, walls), so
    each particle adds its terms in array order and the sums are
    reproducible; the ends are first packed component-major, so that each
    bincount reads contiguous weights. No Python loop over contacts.
    """
    n_pp = len(pair_i)
    owner = np.concatenate([pair_i, pair_j, wall_particle])
    with_torque = pair_torque_i is not None
    ends = np.empty((6 if with_torque else 3, len(owner)))
    ends[:3, :n_pp] = pair_force.T
    np.negative(pair_force.T, out=ends[:3, n_pp:2 * n_pp])
    ends[:3, 2 * n_pp:] = wall_force.T
    if with_torque:
        ends[3:, :n_pp] = pair_torque_i.T
        ends[3:, n_pp:2 * n_pp] = pair_torque_j.T
        ends[3:, 2 * n_pp:] = wall_torque.T
    summed = np.empty((n_particles, len(ends)))
    for c in range(len(ends)):
        summed[:, c] = np.bincount(owner, weights=ends[c], minlength=n_particles)
    torque = summed[:, 3:] if with_torque else np.zeros((n_particles, 3))
    return summed[:, :3], torque
