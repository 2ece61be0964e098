"""Binary impact simulator: the contact law integrated through one collision.

Two spheres head-on (``geometry="pair"``, each of mass 2 m_eff, moving
towards each other at relative speed v) or a sphere of mass m_eff against a
fixed flat wall (``geometry="wall"``) are integrated along their line of
centres with the force code of :mod:`refdem.contact.laws` and velocity
Verlet, the integrator the damper uses. The two geometries have the same
relative motion, so they give the same numbers to round-off (a test checks
it).

Velocity Verlet with a velocity-dependent force (the Tsuji damping) needs a
velocity at the new time before the force there is known; the force is
evaluated at the predicted velocity v_pred = v_(n+1/2) + (dt/2) a_n, which
keeps the scheme second order (the half-step velocity alone would make the
damping first order in dt).

The impact starts at first touch (delta = 0) at t = 0. It ends when the
normal force returns to zero: with attraction allowed, when delta crosses 0;
with ``no_attraction=True``, when the unclamped force f_elastic + f_damping
crosses 0 (delta is then still positive and the bodies separate freely).
The end time and the peak overlap are located between steps by linear and
parabolic interpolation, so the sampling adds no first-order error; the
integration error itself falls as dt^2 for alpha = 0 and as dt^(5/4) for
alpha > 0 (the delta^(1/4) damping is not smooth at first touch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._validate import check_choice, check_range
from .contact.laws import damping_coefficient, normal_force
from .contact.timestep import contact_time

#: Default resolution of binary_impact: steps per elastic contact time. The
#: Tsuji damping force grows as delta^(1/4) from first touch, which is not
#: smooth, so the error of a fixed-step integrator falls as dt^(5/4) rather
#: than dt^2 once alpha > 0. 500 steps keep the restitution, contact time and
#: peak overlap within 1e-3 of the exact values for every alpha in [0, 1] and
#: both conventions (worst measured: 6.4e-4 in e at alpha = 1; see docs/theory.md).
IMPACT_STEPS_PER_CONTACT = 500

#: An impact that has not ended after this many elastic contact times is an error.
MAX_CONTACT_TIMES = 200

#: Largest time step binary_impact accepts, as a fraction of the elastic contact
#: time t_c: at least 10 steps per contact. Up to t_c/10 the restitution stays
#: within 0.01 of the exact map for every alpha in [0, 1.85] (e down to 0.01) and
#: both conventions (tests/test_hard_cases.py); beyond, the error grows fast with
#: alpha, and well before the elastic stability limit 0.496 t_c the result is
#: garbage (e = 0.5 instead of 0.01 at t_c/5 and alpha = 1.85; e > 1, energy
#: created, at 0.3-0.45 t_c): docs/hard_cases.md.
MAX_DT_FRACTION = 0.1


@dataclass(frozen=True)
class ImpactResult:
    """Outcome of :func:`binary_impact`; arrays of the broadcast input shape, or floats.

    Attributes: ``restitution`` (rebound/impact relative speed), ``contact_time``
    (s, duration of non-zero force), ``max_overlap`` (m), ``rebound_speed``
    (m/s, relative), ``impact_speed`` (m/s), ``dt`` (s) and ``n_steps`` (steps
    taken). With ``record=True``, ``history`` holds arrays ``t``,
    ``overlap``, ``overlap_rate`` and ``force`` of shape (steps, n), n the
    number of impacts, sampled after each step (the first row is t = dt;
    t = 0 is first touch, overlap 0).
    """

    restitution: np.ndarray | float
    contact_time: np.ndarray | float
    max_overlap: np.ndarray | float
    rebound_speed: np.ndarray | float
    impact_speed: np.ndarray | float
    dt: np.ndarray | float
    n_steps: np.ndarray | int
    history: dict | None = None


def _crossing_fraction(y0, y1):
    """Fraction in [0, 1] of a step at which the linear interpolant of y0 -> y1 reaches 0."""
    drop = y0 - y1
    return np.clip(np.where(drop > 0.0, y0 / np.where(drop > 0.0, drop, 1.0), 1.0), 0.0, 1.0)


def _out(x, shape):
    x = np.asarray(x).reshape(shape)
    return x.item() if x.ndim == 0 else x


def binary_impact(K, m_eff, alpha, v, dt=None, no_attraction=False, *, geometry="wall",
                  steps_per_contact=IMPACT_STEPS_PER_CONTACT, record=False):
    """Simulate one normal impact with the Hertz-Tsuji law of Eq. (4).

    Parameters (all broadcast together, so many impacts run at once):

    K : Hertz constant (N/m^1.5), > 0.
    m_eff : effective mass (kg), > 0: m_i m_j/(m_i + m_j), or m for a wall.
    alpha : Tsuji damping constant (dimensionless), >= 0; c_n = alpha sqrt(m_eff K).
    v : impact (relative normal) speed (m/s), > 0.
    dt : time step (s); default t_c(m_eff, K, v)/steps_per_contact with t_c
        the elastic Hertz contact time. Must not exceed MAX_DT_FRACTION t_c
        = t_c/10 (well below the explicit stability limit near t_c/2, the
        results are already garbage there).
    no_attraction : clamp the normal force at zero (see refdem.contact.damping).
    geometry : "wall" (sphere on a fixed flat wall) or "pair" (two equal spheres).
    record : keep the time history.

    Returns an :class:`ImpactResult` with ``restitution``, ``contact_time``,
    ``max_overlap`` and the rest. Raises ValueError for bad input and
    RuntimeError if a contact does not end within MAX_CONTACT_TIMES t_c
    (alpha near or above the critical sqrt(5) with attraction allowed).
    """
    check_choice("geometry", geometry, {"wall", "pair"})
    K = check_range("K", K, 0.0, lo_open=True, unit="N/m^1.5")
    m_eff = check_range("m_eff", m_eff, 0.0, lo_open=True, unit="kg")
    alpha = check_range("alpha", alpha, 0.0)
    v = check_range("v", v, 0.0, lo_open=True, unit="m/s")
    steps_per_contact = check_range("steps_per_contact", steps_per_contact, 1.0 / MAX_DT_FRACTION)
    t_c = contact_time(m_eff, K, v)
    if dt is None:
        dt = np.asarray(t_c) / steps_per_contact
    else:
        dt = check_range("dt", dt, 0.0, lo_open=True, unit="s")
        ratio = np.asarray(dt) / np.asarray(t_c)
        if np.any(ratio > MAX_DT_FRACTION * (1.0 + 1e-12)):
            worst = float(np.max(ratio))
            raise ValueError(f"dt = {float(np.max(dt))!r} is out of range: must be <= t_c/10 "
                             f"(t_c = elastic contact time; this dt is {worst:.3g} t_c): at "
                             "fewer than 10 steps per contact the restitution is wrong by more "
                             "than 0.01, and near t_c/2 the integration creates energy; use a "
                             "smaller dt or the default (dt=None)")
    shape = np.broadcast_shapes(*(np.shape(a) for a in (K, m_eff, alpha, v, dt)))
    K, m_eff, alpha, v, dt, t_c = (np.broadcast_to(np.asarray(a, float), shape).ravel().copy()
                                   for a in (K, m_eff, alpha, v, dt, t_c))
    n = K.size
    c_n = damping_coefficient(alpha, m_eff, K)

    # Bodies 1 and 2 on a line; overlap = x1 - x2. Body 2 is the wall (inverse mass 0)
    # or a sphere of mass 2 m_eff; body 1 has mass m_eff (wall) or 2 m_eff (pair).
    if geometry == "wall":
        inv_m1, inv_m2 = 1.0 / m_eff, np.zeros(n)
        x1, v1, x2, v2 = np.zeros(n), v.copy(), np.zeros(n), np.zeros(n)
    else:
        inv_m1 = inv_m2 = 0.5 / m_eff
        x1, v1, x2, v2 = np.zeros(n), 0.5 * v, np.zeros(n), -0.5 * v

    def force(x1, x2, v1, v2):
        overlap = x1 - x2
        rate = v1 - v2
        f_e, f_d = normal_force(overlap, rate, K, c_n, no_attraction)
        f_unclamped = f_e + c_n * np.sqrt(np.sqrt(np.maximum(overlap, 0.0))) * rate
        return overlap, rate, f_e + f_d, f_unclamped

    overlap, rate, f, f_raw = force(x1, x2, v1, v2)
    active = np.ones(n, bool)
    t_end = np.full(n, np.nan)
    rebound = np.full(n, np.nan)
    peak = np.zeros(n)
    prev_overlap = np.zeros(n)   # overlap one step before the current one
    steps = np.zeros(n, int)
    hist = {"t": [], "overlap": [], "overlap_rate": [], "force": []} if record else None
    max_steps = int(np.ceil(np.max(MAX_CONTACT_TIMES * t_c / dt)))
    for k in range(1, max_steps + 1):
        # force f pushes body 1 back (-) and body 2 forward (+)
        v1h = v1 - 0.5 * dt * f * inv_m1
        v2h = v2 + 0.5 * dt * f * inv_m2
        x1n = x1 + dt * v1h
        x2n = x2 + dt * v2h
        v1p = v1h - 0.5 * dt * f * inv_m1
        v2p = v2h + 0.5 * dt * f * inv_m2
        overlap_n, rate_n, f_n, f_raw_n = force(x1n, x2n, v1p, v2p)
        v1n = v1h - 0.5 * dt * f_n * inv_m1
        v2n = v2h + 0.5 * dt * f_n * inv_m2
        # end of contact
        # the force returns to zero between the samples; locate the zero linearly in the
        # quantity that crosses: the overlap if it went negative, else the unclamped force
        crossed = overlap_n <= 0.0
        ended = active & (crossed | (f_raw_n <= 0.0)) if no_attraction else active & crossed
        by_overlap = _crossing_fraction(overlap, overlap_n)
        frac = np.where(crossed, by_overlap, _crossing_fraction(f_raw, f_raw_n)) \
            if no_attraction else by_overlap
        # peak overlap: parabola through the three samples around the discrete maximum
        at_peak = active & (overlap > prev_overlap) & (overlap >= overlap_n)
        if np.any(at_peak):
            y0, y1, y2 = prev_overlap, overlap, overlap_n
            curv = y0 - 2.0 * y1 + y2
            safe = np.where(curv < 0.0, curv, -1.0)
            vertex = np.where(curv < 0.0, y1 - 0.125 * (y2 - y0) ** 2 / safe, y1)
            peak = np.where(at_peak, np.maximum(peak, vertex), peak)
        peak = np.where(active, np.maximum(peak, overlap_n), peak)
        t_end = np.where(ended, (k - 1 + frac) * dt, t_end)
        rebound = np.where(ended, (v2n - v1n), rebound)
        steps = np.where(active, k, steps)
        active = active & ~ended
        prev_overlap = overlap
        x1, x2, v1, v2 = x1n, x2n, v1n, v2n
        overlap, rate, f, f_raw = overlap_n, rate_n, f_n, f_raw_n
        if record:
            hist["t"].append(k * dt.copy())
            hist["overlap"].append(overlap.copy())
            hist["overlap_rate"].append(rate.copy())
            hist["force"].append(f.copy())
        if not np.any(active):
            break
    if np.any(active):
        i = int(np.flatnonzero(active)[0])
        raise RuntimeError(
            f"binary_impact: the contact with alpha = {alpha[i]!r} had not ended after "
            f"{MAX_CONTACT_TIMES} elastic contact times; with attraction allowed alpha must be "
            f"< sqrt(5) for a rebound")
    history = None
    if record:
        history = {key: np.asarray(val) for key, val in hist.items()}
    return ImpactResult(
        restitution=_out(rebound / v, shape),
        contact_time=_out(t_end, shape),
        max_overlap=_out(peak, shape),
        rebound_speed=_out(rebound, shape),
        impact_speed=_out(v, shape),
        dt=_out(dt, shape),
        n_steps=_out(steps, shape),
        history=history,
    )
