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

import numpy as np
from scipy.special import beta

from refdem.model._validate import check_range

#: I = int_0^1 (1 - x^(5/2))^(-1/2) dx = (2/5) B(2/5, 1/2).
HERTZ_TIME_INTEGRAL = float(0.4 * beta(0.4, 0.5))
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
