"""The laws of one contact as scalar code: the one source of the compiled backends.

The same laws as refdem.model.contact.laws, written for one contact with
Python floats and the :mod:`math` module only (no NumPy), so that the same
function runs in two places:

* the fast backend compiles it: ``kernels.contact`` is
  ``numba.njit(inline="always", ...)(scalar_law.contact)``, inlined into the
  force kernel (refdem.backends.fast.kernels);
* the plain-loop backend for students calls it as it is
  (refdem.backends.loop).

So the two run one law, and the conformance kit checks it twice: compiled
(``refdem conformance --backend fast``) and interpreted (``--backend
refdem.backends.loop:LoopBackend``). Its arithmetic is the fast kernels' own:
delta^(3/2) as delta * sqrt(delta), delta^(1/4) as sqrt(sqrt(delta)), in that
order of operations; edit it and the fast backend's numbers change. (Numba's
disk cache keys the kernels on their own file, not on this one: after an
edit here, delete refdem/backends/fast/__pycache__, or the compiled kernels
keep the old law; tests/test_scalar_law.py fails until then.)

The independent reference of the conformance kit's golden data
(refdem.backends.conformance.independent) does not use this module: its job
is to be written separately.
"""

from __future__ import annotations

import math

__all__ = ["contact"]


def contact(overlap, n0, n1, n2, vr0, vr1, vr2, s0, s1, s2, k, c, mu, m_t,
            dt, slip_speed, ramp_factor, frictionless, no_attraction):
    """The laws of one contact (Eqs. 4, 5, 13) with its kinematics (Eq. 6).

    Arguments (floats, SI units):

    * ``overlap`` delta (m), > 0 for a contact (<= 0 is taken as 0);
    * ``n0, n1, n2`` the unit normal n from particle i to its partner (a
      particle, or the wall: from i's centre towards the wall);
    * ``vr0, vr1, vr2`` the velocity of i's centre relative to its partner's
      (m/s): v_i - v_j, or v_i - (v_wall, 0, 0) for a wall;
    * ``s0, s1, s2`` the spin term s = r_i w_i + r_j w_j (m/s; r_i w_i for a
      wall, which does not turn), so that the contact point's relative
      velocity is v_c = v_rel + s x n (Eq. 6's kinematics); ignored when
      ``frictionless``;
    * ``k`` the Hertz stiffness k_n (N/m^1.5, Eqs. 9-11) and ``c`` the Tsuji
      coefficient c_n (N s m^(-5/4)) of the contact's kind;
    * ``mu`` the friction coefficient, ``m_t`` the tangential effective mass
      (kg);
    * ``dt`` the time step (s), ``slip_speed`` the friction ramp's slip speed
      (m/s; < 0: the implicit one of
      refdem.model.contact.laws.stable_slip_speed, ``ramp_factor`` mu f_n dt
      / m_t), ``ramp_factor`` ContactModel.slip_ramp_factor;
    * ``frictionless`` (bool): no friction at all (mu = 0 for every kind of
      the scene: no tangential velocity, force or torque);
      ``no_attraction`` (bool): the total normal force is clamped at zero
      (the damping part at -f_elastic).

    The laws: rate = v_c . n = d(delta)/dt; Eq. (4) f_n = k delta^(3/2) +
    c delta^(1/4) rate along -n; Eq. (5) the regularised Coulomb friction
    f_t = -mu max(f_n, 0) v_t / max(|v_t|, slip) on the tangential velocity
    v_t = v_c - rate n; Eq. (13) the torque of f_t on i is r_i n x f_t, on the
    partner r_j n x f_t.

    Returns the tuple (f0, f1, f2, t0, t1, t2, p_damping, p_friction,
    energy): the force on i, f_t - f_n n (N; its partner gets the opposite);
    n x f_t (N; times r_i the torque on i, times r_j that on the partner,
    Eq. 13); the damping power f_damping * rate and the friction power
    -f_t . v_t (W, >= 0); the elastic energy (2/5) k delta^(5/2) (J).
    """
    if frictionless:
        rate = vr0 * n0 + vr1 * n1 + vr2 * n2
        vt0 = vt1 = vt2 = 0.0
    else:
        # v_c = v_rel + s x n
        vc0 = vr0 + (s1 * n2 - s2 * n1)
        vc1 = vr1 + (s2 * n0 - s0 * n2)
        vc2 = vr2 + (s0 * n1 - s1 * n0)
        rate = vc0 * n0 + vc1 * n1 + vc2 * n2
        vt0 = vc0 - rate * n0
        vt1 = vc1 - rate * n1
        vt2 = vc2 - rate * n2
    delta = overlap if overlap > 0.0 else 0.0
    sq = math.sqrt(delta)
    f_e = k * delta * sq
    f_d = c * math.sqrt(sq) * rate
    if no_attraction and f_d < -f_e:
        f_d = -f_e
    f_n = f_e + f_d
    f0 = -f_n * n0
    f1 = -f_n * n1
    f2 = -f_n * n2
    ft0 = ft1 = ft2 = 0.0
    p_fric = 0.0
    if not frictionless:
        f_pos = f_n if f_n > 0.0 else 0.0
        if slip_speed < 0.0:
            slip = ramp_factor * mu * f_pos * dt / m_t
        else:
            slip = slip_speed
        speed = math.sqrt(vt0 * vt0 + vt1 * vt1 + vt2 * vt2)
        denom = speed if speed > slip else slip
        scale = mu * f_pos / denom if denom > 0.0 else 0.0
        ft0 = -scale * vt0
        ft1 = -scale * vt1
        ft2 = -scale * vt2
        f0 += ft0
        f1 += ft1
        f2 += ft2
        p_fric = -(ft0 * vt0 + ft1 * vt1 + ft2 * vt2)
    # n x f_t
    t0 = n1 * ft2 - n2 * ft1
    t1 = n2 * ft0 - n0 * ft2
    t2 = n0 * ft1 - n1 * ft0
    return f0, f1, f2, t0, t1, t2, f_d * rate, p_fric, 0.4 * k * delta * delta * sq
