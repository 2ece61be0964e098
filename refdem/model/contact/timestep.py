"""Hertz contact time and the time-step rule.

Elastic Hertz impact, m_eff delta'' = -K delta^(3/2), delta(0) = 0,
delta'(0) = v. Energy conservation gives the peak overlap
delta_max = (5 m_eff v^2/(4 K))^(2/5) and the duration::

    t_c = 2 (delta_max/v) I,   I = int_0^1 (1 - x^(5/2))^(-1/2) dx
                                 = (2/5) B(2/5, 1/2) = (2/5) Gamma(2/5) Gamma(1/2)/Gamma(9/10)

(substitute u = x^(5/2)), so t_c = C (m_eff/K)^(2/5) v^(-1/5) with
C = 2 I (5/4)^(2/5) = 3.2180655 (Johnson 1985, ch. 11, gives the equivalent
form 2.87 (m_eff^2/(R_eff E*^2 v))^(1/5)).
"""

from __future__ import annotations

import math

import numpy as np

from refdem.model._validate import check_range

#: I = int_0^1 (1 - x^(5/2))^(-1/2) dx = (2/5) B(2/5, 1/2), the Beta function from
#: math.gamma (the same double as scipy.special.beta(0.4, 0.5), which costs 0.2 s to import).
HERTZ_TIME_INTEGRAL = 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
#: t_c = HERTZ_CONTACT_TIME_CONSTANT (m_eff/K)^(2/5) v^(-1/5).
HERTZ_CONTACT_TIME_CONSTANT = float(2.0 * HERTZ_TIME_INTEGRAL * 1.25 ** 0.4)

#: Default number of time steps per (elastic) contact duration of the damper's
#: time-step rule. At the paper's alpha = 0.077 the velocity-Verlet impact
#: then recovers the restitution to 6e-4 and the contact time to 4e-4
#: relative; the error grows with alpha (8e-3 at alpha = 1) and falls as
#: dt^(5/4) (docs/theory.md gives the measured table). binary_impact uses
#: a finer default of its own (refdem.model.impact.IMPACT_STEPS_PER_CONTACT).
DEFAULT_STEPS_PER_CONTACT = 50

#: Impact speed (m/s) the damper's time-step rule assumes by default: above
#: the largest relative speed expected in the paper's runs (support speed
#: a w = 0.05 m/s, primary-system speeds below about 1 m/s). t_c varies as
#: v^(-1/5), so a faster impact is resolved with proportionally fewer steps.
DEFAULT_IMPACT_SPEED = 1.0

#: Largest overlap, as a fraction of the grain radius, for which refdem treats Hertz's
#: law (Eqs. 4, 9-11) as within its assumptions: the theory is that of a contact area
#: small against the bodies (contact radius a = sqrt(R_eff delta) << R_eff); at
#: delta = 0.1 r a is already 0.22 r between two grains and 0.32 r against a wall. An
#: output resting on a larger overlap (``refdem table --speeds 1e4``: 20 r) is flagged.
HERTZ_OVERLAP_LIMIT = 0.1


def contact_time(m_eff, K, v):
    """Duration t_c (s) of an elastic Hertz impact.

    t_c = 3.2181 (m_eff/K)^(2/5) v^(-1/5) for effective mass ``m_eff`` (kg),
    Hertz constant ``K`` (N/m^1.5) and impact speed ``v`` (m/s), all > 0 and
    broadcasting. The constant is derived in the module docstring.
    """
    m_eff = check_range("m_eff", m_eff, 0.0, lo_open=True, unit="kg")
    K = check_range("K", K, 0.0, lo_open=True, unit="N/m^1.5")
    v = check_range("v", v, 0.0, lo_open=True, unit="m/s")
    out = HERTZ_CONTACT_TIME_CONSTANT * (np.asarray(m_eff) / np.asarray(K)) ** 0.4 * np.asarray(v) ** -0.2
    return float(out) if np.ndim(out) == 0 else out


def max_overlap_elastic(m_eff, K, v):
    """Peak overlap (m) of an elastic Hertz impact: (5 m_eff v^2/(4 K))^(2/5)."""
    m_eff = check_range("m_eff", m_eff, 0.0, lo_open=True, unit="kg")
    K = check_range("K", K, 0.0, lo_open=True, unit="N/m^1.5")
    v = check_range("v", v, 0.0, lo_open=True, unit="m/s")
    out = (1.25 * np.asarray(m_eff) * np.asarray(v) ** 2 / np.asarray(K)) ** 0.4
    return float(out) if np.ndim(out) == 0 else out


def time_step(m_eff, K, v_impact=DEFAULT_IMPACT_SPEED, steps_per_contact=DEFAULT_STEPS_PER_CONTACT):
    """Time step (s) from the rule dt = t_c(v_impact)/steps_per_contact.

    The rule resolves the shortest contact expected: that of the stiffest,
    lightest pair (pass the smallest m_eff/K of the scene) at the fastest
    impact speed assumed, ``v_impact`` (m/s, default 1 m/s, see
    DEFAULT_IMPACT_SPEED). ``steps_per_contact`` (default 50) sets accuracy;
    the explicit stability limit is near t_c/2, far above it.
    """
    steps = check_range("steps_per_contact", steps_per_contact, 1.0)
    return contact_time(m_eff, K, v_impact) / steps


def stable_time_step(m_eff, K, v, alpha=0.0, m_damping=None):
    """Largest stable time step (s) of the damper's velocity Verlet for a Hertz-Tsuji impact.

    m_eff (kg), K (N/m^1.5), impact speed v (m/s), Tsuji alpha (>= 0) of
    c_n = alpha sqrt(m_damping K) (Eq. 4; m_damping defaults to m_eff, the
    "reduced" convention; the "particle" one passes the particle mass);
    all broadcast.

    The scheme (refdem.model.integrate.velocity_verlet_step; line_step in
    refdem.model.impact) with the velocity-dependent force read at the
    predicted velocity, for the contact linearised about an overlap delta
    (m a = -k x - c v, k = (3/2) K delta^(1/2) the tangent stiffness,
    c = c_n delta^(1/4)), maps (x, v dt, a dt^2) by the matrix::

        [[1,       1,                 1/2             ],
         [-W^2/2,  1 - (W^2 + G)/2,   1/2 - W^2/4 - G/2],
         [-W^2,   -(W^2 + G),        -W^2/2 - G        ]]

    with W = omega dt, omega^2 = k/m_eff, G = gamma dt, gamma = c/m_eff. Its
    characteristic polynomial p has p(-1) = -4 (1 - W^2/4 - G) and the
    instability is always an eigenvalue leaving through -1 (checked by
    tests/test_strict_inputs.py against the eigenvalues), so the step is stable
    for W^2/4 + G < 1::

        dt < 2/(gamma + sqrt(gamma^2 + omega^2))

    (2/omega undamped). gamma/omega = alpha sqrt(m_damping/m_eff)/sqrt(3/2) does
    not depend on delta and both grow as delta^(1/4), so the limit is set at
    the largest overlap of the impact, bounded by the elastic peak
    (5 m_eff v^2/(4 K))^(2/5) and by the damping alone, (5 m_eff v/(4 c_n))^(4/5)
    (each force alone stops the approach); the smaller is used. At alpha = 0
    this is 2/omega_max = 0.4963 t_c (docs/theory.md Sec. 3.4); the paper's
    alpha = 0.077 lowers it to 0.466 t_c, alpha = 1 to 0.235 t_c.
    """
    m_eff = check_range("m_eff", m_eff, 0.0, lo_open=True, unit="kg")
    K = check_range("K", K, 0.0, lo_open=True, unit="N/m^1.5")
    v = check_range("v", v, 0.0, lo_open=True, unit="m/s")
    alpha = check_range("alpha", alpha, 0.0)
    m_d = m_eff if m_damping is None else check_range("m_damping", m_damping, 0.0, lo_open=True,
                                                      unit="kg")
    m_eff, K, v, alpha, m_d = (np.asarray(a, float) for a in (m_eff, K, v, alpha, m_d))
    c_n = alpha * np.sqrt(m_d * K)
    d_el = (1.25 * m_eff * v ** 2 / K) ** 0.4
    with np.errstate(divide="ignore", over="ignore"):
        d_damp = np.where(c_n > 0, (1.25 * m_eff * v / np.where(c_n > 0, c_n, 1.0)) ** 0.8, np.inf)
    delta = np.minimum(d_el, d_damp)
    omega = np.sqrt(1.5 * K * np.sqrt(delta) / m_eff)
    gamma = c_n * delta ** 0.25 / m_eff
    out = 2.0 / (gamma + np.sqrt(gamma ** 2 + omega ** 2))
    return float(out) if np.ndim(out) == 0 else out


def max_stable_alpha(m_eff, K, v, dt, m_damping=None) -> float:
    """The largest Tsuji alpha (>= 0) for which ``dt`` (s) is stable by :func:`stable_time_step`
    (scalars; bisection, the limit falls monotonically with alpha); 0.0 when dt is
    unstable even undamped."""
    dt = float(check_range("dt", dt, 0.0, lo_open=True, unit="s"))
    if stable_time_step(m_eff, K, v, 0.0, m_damping) <= dt:
        return 0.0
    lo, hi = 0.0, 1.0
    while stable_time_step(m_eff, K, v, hi, m_damping) > dt:
        lo, hi = hi, 2.0 * hi
        if hi > 1e300:
            return float("inf")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if stable_time_step(m_eff, K, v, mid, m_damping) > dt:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-12 * hi:
            break
    return lo
