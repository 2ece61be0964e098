"""Independent reference solutions used by several tests (scipy solve_ivp)."""

import numpy as np
from scipy.integrate import solve_ivp


def tsuji_impact_reference(alpha, no_attraction=False, K=1e7, m_eff=6.7295e-5, v=1.0):
    """Integrate m delta'' = -K d^1.5 - alpha sqrt(mK) d^0.25 d' to the end of contact.

    Tight DOP853 integration with a terminal event: delta = 0 (attraction
    allowed) or the signed unclamped force = 0 (no attraction). Returns
    (restitution, contact_time, max_overlap).
    """
    c = alpha * np.sqrt(m_eff * K)

    def signed_force(d, dd):
        a = abs(d)
        return K * np.sign(d) * a ** 1.5 + c * a ** 0.25 * dd

    def rhs(t, y):
        f = signed_force(y[0], y[1])
        if no_attraction:
            f = max(f, 0.0)
        return [y[1], -f / m_eff]

    if no_attraction:
        def end(t, y):
            return signed_force(y[0], y[1]) if t > 0 else 1.0
    else:
        def end(t, y):
            return y[0]
    end.terminal = True
    end.direction = -1
    t_scale = (m_eff / K) ** 0.4 * v ** -0.2
    sol = solve_ivp(rhs, [1e-300, 2000 * t_scale], [0.0, v], events=end, rtol=1e-12,
                    atol=[1e-14 * v * t_scale, 1e-14 * v], method="DOP853", dense_output=True)
    t_end = sol.t_events[0][0]
    v_end = sol.y_events[0][0][1]
    t = np.linspace(0.0, t_end, 40001)
    d = sol.sol(t)[0]
    k = int(np.argmax(d))
    # refine the maximum: the velocity is zero there
    from scipy.optimize import brentq
    lo, hi = t[max(k - 1, 0)], t[min(k + 1, len(t) - 1)]
    t_peak = brentq(lambda s: sol.sol(s)[1], lo, hi, xtol=1e-18)
    return -v_end / v, t_end, float(sol.sol(t_peak)[0])
