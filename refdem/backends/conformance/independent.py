"""An independent reference for the golden cases: constants, laws and integrator written again.

The golden data (``golden/``) are what refdem's reference backend computes.
A physics error in the reference at the moment they are regenerated would
become the truth that every backend is checked against. This module is the
second opinion the kit asks for before it writes them
(:func:`refdem.backends.conformance.kit.regenerate`) and that
tests/test_independent.py asks for on the committed data:

* :func:`constants` builds **every** constant of a case from the
  configurations' fields and the paper's formulas: grain radius, mass and
  inertia (m = (pi/6) d^3 rho, I = (2/5) m r^2); the Hertz constants of the
  pair, the flat walls and the side wall, the latter through the paper's
  zeta(R) of Eq. (11), computed here by quadrature of the complete elliptic
  integrals and a root search (refdem uses Carlson's R_D and a bisection);
  the Tsuji coefficients c = alpha sqrt(m_eff K) with m_eff = m/2 or m
  (Eq. 4, the ``damping_mass`` convention); the tangential masses of two
  rolling spheres (1/m_t = (1/m_i + 1/m_j)(1 + m r^2/I)); the friction
  ramp's slip speed b mu f_n dt / m_t with the configuration's ramp factor b
  (ContactModel.slip_ramp_factor, default 4; docs/theory.md Sec. 2); the
  multiplier N_U of Eq. (3) (1 in the full and prescribed models); gravity;
  the support motion; and the time step of the rule
  dt = t_c(v_impact)/steps_per_contact of the stiffest contact, with the
  Hertz contact-time constant computed by quadrature.
* :func:`forces` evaluates Eqs. (4)-(8), (12), (13) one contact at a time
  with Python floats, finding the contacts itself among all pairs of a
  cavity (it ignores the kit's candidate list).
* :func:`run_case` integrates with its own velocity-Verlet loop (the scheme
  the golden step cases pin, docs/backends.md: the velocity-dependent forces
  at the predicted velocity), its own energy ledger (trapezoidal rule) and
  its own analysis of an impact (linear interpolation of the crossings).
* :func:`closed_form_checks` compares a case's reference numbers with
  closed forms and identities that need no simulation (restitution, contact
  time and peak overlap of the impacts against the exact Hertz-Tsuji
  impact; the forces of the isolated contacts of the grazing case; the
  momentum balance primary_force = -N_U sum F_x; the energy balance of the
  step cases; the prescribed motion).

What it takes from refdem: nothing but the configuration objects it is
given (refdem.model.params dataclasses, read as data: no method or property
of them that computes something is called; tests/test_independent.py runs it
with those poisoned) and the case's input arrays. It imports only the
standard library, NumPy and SciPy (a test checks its imports).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numpy as np

LEDGER_ORDER = ("support_work", "dashpot", "damping_pp", "damping_pw", "friction_pp",
                "friction_pw")


# ---------------------------------------------------------------------------------------
# Hertz: contact time and the cylinder factor, by quadrature
# ---------------------------------------------------------------------------------------

@lru_cache(maxsize=1)
def hertz_time_integral() -> float:
    """I = int_0^1 (1 - x^(5/2))^(-1/2) dx, by Gauss-Jacobi quadrature of the (1 - x)^(-1/2)
    singularity (QUADPACK's algebraic weight); the smooth factor ((1 - x)/(1 - x^(5/2)))^(1/2)
    tends to (2/5)^(1/2) at x = 1."""
    from scipy import integrate   # here, not at import: `refdem --help` imports this module

    def smooth(x):
        return math.sqrt((1.0 - x) / (1.0 - x ** 2.5)) if x < 1.0 else math.sqrt(0.4)
    value, _ = integrate.quad(smooth, 0.0, 1.0, weight="alg", wvar=(0.0, -0.5),
                              epsabs=0.0, epsrel=1.2e-14)
    return value


def contact_time(m_eff, K, v) -> float:
    """Elastic Hertz impact m_eff d'' = -K d^(3/2) at speed v: duration 2 (d_max/v) I with
    d_max = (5 m_eff v^2/(4 K))^(2/5) (energy conservation), in s."""
    return 2.0 * peak_overlap_elastic(m_eff, K, v) / v * hertz_time_integral()


def peak_overlap_elastic(m_eff, K, v) -> float:
    """(5 m_eff v^2/(4 K))^(2/5), m: the kinetic energy m v^2/2 turned into (2/5) K d^(5/2)."""
    return (1.25 * m_eff * v * v / K) ** 0.4


def _ellipse_integrals(t):
    """K = int dth/w, J_s = int sin^2/w, J_c = int cos^2/w over [0, pi/2], with
    w = sqrt(cos^2 + t^2 sin^2) = sqrt(1 - m sin^2), m = 1 - t^2 (t = b/a of the ellipse).
    K - E = m J_s and E/(1 - m) - K = m J_c/(1 - m): no cancellation at small m."""
    from scipy import integrate

    def q(f):
        return integrate.quad(f, 0.0, 0.5 * math.pi, epsabs=0.0, epsrel=1e-13, limit=400)[0]

    def w(th):
        return math.sqrt(math.cos(th) ** 2 + t * t * math.sin(th) ** 2)
    return (q(lambda th: 1.0 / w(th)), q(lambda th: math.sin(th) ** 2 / w(th)),
            q(lambda th: math.cos(th) ** 2 / w(th)))


@lru_cache(maxsize=64)
def cylinder_factor(r: float, R: float) -> float:
    """K_cyl/K_flat of a sphere (radius r) inside a concave cylinder of radius R > r.

    Johnson, Contact Mechanics (1985) Sec. 4.2 / ../PHYSICS.md: relative curvatures
    A = (1/r - 1/R)/2, B = 1/(2r); the ellipse's m = e^2 solves
    B/A = [E/(1 - m) - K]/[K - E] = J_c/(t^2 J_s); then
    K_cyl = (2/3) pi E* A^(-1/2) sqrt(K - E)/(e K^(3/2)) and K_flat = (4/3) E* sqrt(r), so

        K_cyl/K_flat = (pi/2) sqrt(J_s) / (sqrt(A r) K^(3/2))

    (1 for R = inf: J_s = pi/4, K = pi/2, A r = 1/2). The paper's zeta of Eq. (11) is
    sqrt(r/8) times this. The root is found in log t by Brent's method.
    """
    if not R > r:
        raise ValueError(f"R = {R!r} is out of range: must be > the grain radius r = {r!r} (m)")
    from scipy import optimize
    target = R / (R - r)                                 # B/A

    def f(u):
        t = math.exp(u)
        _, js, jc = _ellipse_integrals(t)
        return jc / (t * t * js) - target
    u = optimize.brentq(f, math.log(1e-6), 0.0, xtol=1e-15, rtol=4 * np.finfo(float).eps,
                        maxiter=200)
    K, js, _ = _ellipse_integrals(math.exp(u))
    return 0.5 * math.pi * math.sqrt(js) / (math.sqrt(0.5 * (1.0 - r / R)) * K ** 1.5)


# ---------------------------------------------------------------------------------------
# the constants of a batch of configurations
# ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Constants:
    """Every number the cases need, from the configurations' fields (see :func:`constants`).

    Per cavity (groups, in the order of the batch): cavity_radius, lid_height, k_side,
    c_side, group_system. Per system: primary_mass, primary_damping, primary_stiffness,
    amplitude, drive (rad/s), sin_phase, multiplier.
    """

    r: float
    m: float
    inertia: float
    k_pp: float
    c_pp: float
    mu_pp: float
    m_t_pp: float
    k_flat: float
    c_flat: float
    mu_pw: float
    m_t_pw: float
    no_attraction: bool
    slip_speed: float | None
    ramp_factor: float          #: width of the friction ramp in units of mu f_n dt / m_t
    gravity: float
    dt: float
    prescribed: bool
    cavity_radius: tuple
    lid_height: tuple
    k_side: tuple
    c_side: tuple
    group_system: tuple
    primary_mass: tuple
    primary_damping: tuple
    primary_stiffness: tuple
    amplitude: tuple
    drive: tuple
    sin_phase: tuple
    multiplier: tuple


def grain(cfg):
    """(r, m, I) of the configuration's grain: d/2, (pi/6) d^3 rho, (2/5) m r^2."""
    d = float(cfg.particle.diameter)
    r = 0.5 * d
    m = math.pi / 6.0 * d ** 3 * float(cfg.particle.material.density)
    return r, m, 0.4 * m * r * r


def side_wall_stiffness(cfg, R) -> float:
    """Hertz constant of the side wall: the flat wall's (Eq. 10) times K_cyl/K_flat (Eq. 11),
    or the flat wall's itself with ``cylinder_stiffness="flat"``."""
    k_flat = float(cfg.contacts.particle_wall.stiffness)
    if cfg.contacts.cylinder_stiffness == "flat":
        return k_flat
    return k_flat * cylinder_factor(grain(cfg)[0], float(R))


def time_step(cfg) -> float:
    """numerics.dt, or t_c(impact_speed)/steps_per_contact of the stiffest contact: pairs
    (m_eff = m/2, K_pp) and walls (m_eff = m, the stiffer of the side wall and the floor)."""
    if cfg.numerics.dt is not None:
        return float(cfg.numerics.dt)
    _, m, _ = grain(cfg)
    c, v = cfg.contacts, float(cfg.numerics.impact_speed)
    k_wall = max(side_wall_stiffness(cfg, cfg.cavities.radius), float(c.particle_wall.stiffness))
    t_c = min(contact_time(0.5 * m, float(c.particle_particle.stiffness), v),
              contact_time(m, k_wall, v))
    return t_c / float(cfg.numerics.steps_per_contact)


def constants(configs, dt=None) -> Constants:
    """The Constants of a batch of configurations (the golden cases' ``configs``).

    ``dt`` (s): the step to use; default the rule's (:func:`time_step` of the first
    configuration, as the kit does). The configurations must share the grain, the
    contact model and the numerics' model and gravity (ValueError naming the field).
    """
    first = configs[0]
    for name, get in (("particle", lambda c: c.particle), ("contacts", lambda c: c.contacts),
                      ("numerics.model", lambda c: c.numerics.model),
                      ("numerics.gravity", lambda c: c.numerics.gravity)):
        for c in configs[1:]:
            if get(c) != get(first):
                raise ValueError(f"configs = {name} differs within the batch ({get(c)!r} and "
                                 f"{get(first)!r}): must be the same for every configuration")
    r, m, inertia = grain(first)
    cm = first.contacts
    if cm.damping_mass not in ("reduced", "particle"):
        raise ValueError(f"contacts.damping_mass = {cm.damping_mass!r} is not allowed: must be "
                         "'reduced' or 'particle'")
    model = first.numerics.model
    # Tsuji (Eq. 4): c = alpha sqrt(m_eff K); m_eff = m m/(m + m) = m/2 for two grains
    # ("reduced") or the grain's mass m (Tsuji et al. 1992, "particle"); m for a wall.
    m_damp_pp = m * m / (m + m) if cm.damping_mass == "reduced" else m
    # tangential effective mass of rolling uniform spheres: 1/m_t = (1/m_i + 1/m_j)(1 + m r^2/I)
    roll = 1.0 + m * r * r / inertia
    m_t_pp = 1.0 / ((1.0 / m + 1.0 / m) * roll)
    m_t_pw = 1.0 / ((1.0 / m) * roll)
    groups, R_g, H_g, sys_g = [], [], [], []
    for s, c in enumerate(configs):
        n = c.cavities.count if model == "full" else 1
        for _ in range(n):
            R_g.append(float(c.cavities.radius))
            H_g.append(float(c.cavities.height))
            sys_g.append(s)
            groups.append(c)
    k_pp = float(cm.particle_particle.stiffness)
    k_flat = float(cm.particle_wall.stiffness)
    a_pp, a_pw = float(cm.particle_particle.alpha), float(cm.particle_wall.alpha)
    k_side = tuple(side_wall_stiffness(c, R) for c, R in zip(groups, R_g))
    return Constants(
        r=r, m=m, inertia=inertia,
        k_pp=k_pp, c_pp=a_pp * math.sqrt(m_damp_pp * k_pp),
        mu_pp=float(cm.particle_particle.friction), m_t_pp=m_t_pp,
        k_flat=k_flat, c_flat=a_pw * math.sqrt(m * k_flat),
        mu_pw=float(cm.particle_wall.friction), m_t_pw=m_t_pw,
        no_attraction=bool(cm.no_attraction),
        slip_speed=None if cm.slip_speed is None else float(cm.slip_speed),
        ramp_factor=float(cm.slip_ramp_factor),
        gravity=float(first.numerics.gravity),
        dt=float(time_step(first) if dt is None else dt),
        prescribed=(model == "prescribed"),
        cavity_radius=tuple(R_g), lid_height=tuple(H_g), k_side=k_side,
        c_side=tuple(a_pw * math.sqrt(m * k) for k in k_side), group_system=tuple(sys_g),
        primary_mass=tuple(float(c.primary.mass) for c in configs),
        primary_damping=tuple(float(c.primary.damping) for c in configs),
        primary_stiffness=tuple(float(c.primary.stiffness) for c in configs),
        amplitude=tuple(float(c.excitation.amplitude) for c in configs),
        drive=tuple(2.0 * math.pi * float(c.excitation.frequency) for c in configs),
        sin_phase=tuple(c.excitation.phase == "sin" for c in configs),
        multiplier=tuple(float(c.cavities.count) if model == "reduced" else 1.0
                         for c in configs),
    )


def support(C: Constants, t):
    """Support (or prescribed cavity) motion of each system at t: lists u, du/dt.
    u = a cos(w t) (Eq. 2) or a sin(w t) (Section 5)."""
    u, du = [], []
    for a, w, sin_phase in zip(C.amplitude, C.drive, C.sin_phase):
        ph = w * t
        if sin_phase:
            u.append(a * math.sin(ph))
            du.append(a * w * math.cos(ph))
        else:
            u.append(a * math.cos(ph))
            du.append(a * w * -math.sin(ph))
    return u, du


# ---------------------------------------------------------------------------------------
# the force function, one contact at a time
# ---------------------------------------------------------------------------------------

def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def contact(C: Constants, overlap, n, v_rel, spin, K, c, mu, m_t):
    """One contact, Eqs. (4), (5), (13): n from the grain to its partner, v_rel the grain's
    centre velocity relative to the partner's, spin = r (w_i + w_j) (r w_i for a wall).

    Returns (force on the grain, n x f_t, damping power, friction power, elastic energy).
    """
    s = _cross(spin, n)
    vc = (v_rel[0] + s[0], v_rel[1] + s[1], v_rel[2] + s[2])
    rate = _dot(vc, n)                                     # d(delta)/dt, > 0 approaching
    vt = (vc[0] - rate * n[0], vc[1] - rate * n[1], vc[2] - rate * n[2])
    f_el = K * overlap ** 1.5                              # Hertz
    f_d = c * overlap ** 0.25 * rate                       # Tsuji
    if C.no_attraction and f_el + f_d < 0.0:
        f_d = -f_el
    f_n = f_el + f_d
    ft = (0.0, 0.0, 0.0)
    if mu > 0.0:
        f_pos = f_n if f_n > 0.0 else 0.0                  # never a negative normal force
        slip = C.slip_speed if C.slip_speed is not None else C.ramp_factor * mu * f_pos * C.dt / m_t
        speed = math.sqrt(_dot(vt, vt))
        denom = speed if speed > slip else slip
        if denom > 0.0:
            k = -mu * f_pos / denom                        # Coulomb, ramped below the slip speed
            ft = (k * vt[0], k * vt[1], k * vt[2])
    force = (-f_n * n[0] + ft[0], -f_n * n[1] + ft[1], -f_n * n[2] + ft[2])
    return force, _cross(n, ft), f_d * rate, -_dot(ft, vt), 0.4 * K * overlap ** 2.5


def _pairs_by_group(group):
    """All pairs i < j of grains of the same cavity."""
    members = {}
    for i, g in enumerate(group):
        members.setdefault(g, []).append(i)
    return [(a[p], a[q]) for a in members.values() for p in range(len(a))
            for q in range(p + 1, len(a))]


def forces(C: Constants, pos, vel, omega, x, v_wall, system, group, pairs=None):
    """Forces of Eqs. (4)-(8), (12), (13) and gravity, as the golden ``forces`` cases store them.

    pos, vel, omega: (N, 3); x, v_wall: (S,) the cavities' axes and velocities along x;
    system, group: (N,) ints. ``pairs``: the candidate pairs to look at (default every pair
    of a cavity). Returns a dict of arrays: force, torque, primary_force (times N_U),
    power_damping_pp/pw, power_friction_pp/pw, contact_energy, max_overlap (/r), n_contacts.
    """
    P = [tuple(map(float, p)) for p in np.asarray(pos, float)]
    V = [tuple(map(float, p)) for p in np.asarray(vel, float)]
    W = [tuple(map(float, p)) for p in np.asarray(omega, float)]
    X = [float(a) for a in x]
    VW = [float(a) for a in v_wall]
    sysl = [int(s) for s in system]
    grp = [int(g) for g in group]
    n, S, r = len(P), len(X), C.r
    F = [[0.0, 0.0, 0.0] for _ in range(n)]
    T = [[0.0, 0.0, 0.0] for _ in range(n)]
    prim = [0.0] * S
    pd_pp, pd_pw, pf_pp, pf_pw, energy = ([0.0] * S for _ in range(5))
    max_ov, count = 0.0, 0
    two_r_sq = 4.0 * r * r
    for i, j in (_pairs_by_group(grp) if pairs is None else pairs):
        d = (P[j][0] - P[i][0], P[j][1] - P[i][1], P[j][2] - P[i][2])
        d2 = _dot(d, d)
        if not d2 < two_r_sq:
            continue
        dist = math.sqrt(d2)
        ov = 2.0 * r - dist                                 # Eq. (6)
        nrm = (d[0] / dist, d[1] / dist, d[2] / dist) if dist > 0.0 else (0.0, 1.0, 0.0)
        v_rel = (V[i][0] - V[j][0], V[i][1] - V[j][1], V[i][2] - V[j][2])
        spin = (r * (W[i][0] + W[j][0]), r * (W[i][1] + W[j][1]), r * (W[i][2] + W[j][2]))
        f, nxf, pd, pf, e = contact(C, ov, nrm, v_rel, spin, C.k_pp, C.c_pp, C.mu_pp, C.m_t_pp)
        for k in range(3):
            F[i][k] += f[k]
            F[j][k] -= f[k]
            T[i][k] += r * nxf[k]                            # Eq. (13) at both ends:
            T[j][k] += r * nxf[k]                            # r (-n) x (-f_t) = r n x f_t
        s = sysl[i]
        pd_pp[s] += pd
        pf_pp[s] += pf
        energy[s] += e
        max_ov = max(max_ov, ov)
        count += 1
    for i in range(n):
        g, s = grp[i], sysl[i]
        R, H = C.cavity_radius[g], C.lid_height[g]
        dx, dz = P[i][0] - X[s], P[i][2]
        rho = math.sqrt(dx * dx + dz * dz)
        walls = []
        if rho + r - R > 0.0:                                # Eq. (8)
            walls.append((rho + r - R, (dx / rho, 0.0, dz / rho), C.k_side[g], C.c_side[g]))
        if r - P[i][1] > 0.0:                                # Eq. (7), floor y = 0
            walls.append((r - P[i][1], (0.0, -1.0, 0.0), C.k_flat, C.c_flat))
        if P[i][1] + r - H > 0.0:                            # Eq. (7), lid y = H
            walls.append((P[i][1] + r - H, (0.0, 1.0, 0.0), C.k_flat, C.c_flat))
        for ov, nrm, K, c in walls:
            v_rel = (V[i][0] - VW[s], V[i][1], V[i][2])
            spin = (r * W[i][0], r * W[i][1], r * W[i][2])
            f, nxf, pd, pf, e = contact(C, ov, nrm, v_rel, spin, K, c, C.mu_pw, C.m_t_pw)
            for k in range(3):
                F[i][k] += f[k]
                T[i][k] += r * nxf[k]
            prim[s] -= f[0]                                  # the grain pushes the wall back
            pd_pw[s] += pd
            pf_pw[s] += pf
            energy[s] += e
            max_ov = max(max_ov, ov)
            count += 1
    for i in range(n):
        F[i][1] -= C.m * C.gravity                           # Eq. (1)
    arr = np.asarray
    return {"force": arr(F, float).reshape(n, 3), "torque": arr(T, float).reshape(n, 3),
            "primary_force": arr([p * mult for p, mult in zip(prim, C.multiplier)], float),
            "power_damping_pp": arr(pd_pp, float), "power_damping_pw": arr(pd_pw, float),
            "power_friction_pp": arr(pf_pp, float), "power_friction_pw": arr(pf_pw, float),
            "contact_energy": arr(energy, float), "max_overlap": np.array(max_ov / r),
            "n_contacts": np.array(float(count))}


# ---------------------------------------------------------------------------------------
# the integrator and the ledger
# ---------------------------------------------------------------------------------------

class _State(NamedTuple):
    t: float
    pos: np.ndarray
    vel: np.ndarray
    omega: np.ndarray
    x: np.ndarray
    v: np.ndarray


def _primary_acc(C, prim_force, x, v, t):
    """Eq. (3) (Eq. 2 in the full model): (N_U F - c (v - du) - k (x - u))/M per system."""
    u, du = support(C, t)
    return np.array([(prim_force[s] - C.primary_damping[s] * (v[s] - du[s])
                      - C.primary_stiffness[s] * (x[s] - u[s])) / C.primary_mass[s]
                     for s in range(len(x))])


def _evaluate(C, st, system, group, vel=None, omega=None, v_wall=None, pairs=None):
    return forces(C, st.pos, st.vel if vel is None else vel,
                  st.omega if omega is None else omega, st.x,
                  st.v if v_wall is None else v_wall, system, group, pairs)


def step(C: Constants, st: _State, f, system, group, pairs=None):
    """One velocity-Verlet step of grains and primary systems; returns (state, forces).

    v_half = v + dt/2 a; p_new = p + dt v_half; the forces at p_new are evaluated with
    the predicted velocities v_half + dt/2 a (grains, spins, primary), then
    v_new = v_half + dt/2 a_new. In the prescribed model x, V follow u(t) exactly.
    The primary's acceleration at the start uses its own V, at the end the predicted one.
    """
    dt, h = C.dt, 0.5 * C.dt
    a, al = f["force"] / C.m, f["torque"] / C.inertia
    vel_h, om_h = st.vel + h * a, st.omega + h * al
    t_new = st.t + dt
    pos_new = st.pos + dt * vel_h
    if C.prescribed:
        u, du = support(C, t_new)
        x_new, v_h = np.array(u), np.array(du)
        v_pred = v_h
    else:
        A = _primary_acc(C, f["primary_force"], st.x, st.v, st.t)
        v_h = st.v + h * A
        x_new = st.x + dt * v_h
        v_pred = v_h + h * A
    mid = _State(t_new, pos_new, vel_h, om_h, x_new, v_h)
    f_new = _evaluate(C, mid, system, group, vel_h + h * a, om_h + h * al, v_pred, pairs)
    a_n, al_n = f_new["force"] / C.m, f_new["torque"] / C.inertia
    if C.prescribed:
        v_new = v_h
    else:
        v_new = v_h + h * _primary_acc(C, f_new["primary_force"], x_new, v_pred, t_new)
    return _State(t_new, pos_new, vel_h + h * a_n, om_h + h * al_n, x_new, v_new), f_new


def powers(C: Constants, st: _State, f):
    """The ledger's powers (W) per system, in LEDGER_ORDER: work of the support,
    primary dashpot, and N_U times the grains' damping and friction (pairs, walls).
    Prescribed model: the drive's work -F_walls . V, no dashpot."""
    u, du = support(C, st.t)
    S = len(st.x)
    if C.prescribed:
        sup = [-f["primary_force"][s] * st.v[s] for s in range(S)]
        dash = [0.0] * S
    else:
        sup = [-du[s] * (C.primary_stiffness[s] * (st.x[s] - u[s])
                         + C.primary_damping[s] * (st.v[s] - du[s])) for s in range(S)]
        dash = [C.primary_damping[s] * (st.v[s] - du[s]) ** 2 for s in range(S)]
    mult = np.array(C.multiplier)
    return np.array([sup, dash, mult * f["power_damping_pp"], mult * f["power_damping_pw"],
                     mult * f["power_friction_pp"], mult * f["power_friction_pw"]], float)


def _initial_state(inputs):
    return _State(float(inputs["t"]), np.array(inputs["pos"], float),
                  np.array(inputs["vel"], float), np.array(inputs["omega"], float),
                  np.array(inputs["x"], float), np.array(inputs["v"], float))


def _close_pairs(st, group, reach):
    """Same-cavity pairs whose centres are within ``reach`` (m): a pre-selection of the pairs
    ``forces`` looks at, valid while no grain moves more than (reach - 2r)/2."""
    pos = st.pos
    out = []
    for i, j in _pairs_by_group([int(g) for g in group]):
        d = pos[j] - pos[i]
        if float(d @ d) < reach * reach:
            out.append((i, j))
    return out


def run_steps(C: Constants, inputs, steps):
    """``steps`` steps from the case's state: the golden step quantities (dict of arrays)."""
    system, group = inputs["system"], inputs["group"]
    st = _initial_state(inputs)
    reach = 2.2 * C.r                                         # pre-selection, renewed below
    anchor, pairs = st.pos.copy(), _close_pairs(st, group, reach)
    f = _evaluate(C, st, system, group, pairs=pairs)
    p_last = powers(C, st, f)
    work = np.zeros_like(p_last)
    for _ in range(steps):
        moved = np.max(np.linalg.norm(st.pos - anchor, axis=1), initial=0.0)
        if moved > 0.25 * (reach - 2.0 * C.r):                # renew well before it is stale
            anchor, pairs = st.pos.copy(), _close_pairs(st, group, reach)
        st, f = step(C, st, f, system, group, pairs)
        p = powers(C, st, f)
        work += 0.5 * C.dt * (p_last + p)                     # trapezoidal rule
        p_last = p
    return {"pos": st.pos, "vel": st.vel, "omega": st.omega, "x": st.x, "v": st.v,
            "t": np.array(st.t), "final_force": f["force"],
            "final_primary_force": f["primary_force"], "ledger_work": work}


def crossings(ts, ovs, speeds):
    """Restitution, contact time and peak overlap of a recorded impact: first touch (a sample
    with overlap > 0 after one <= 0), end (the first later sample with overlap <= 0), both
    times by linear interpolation of the overlap; e = -(normal speed at the end)/(at the
    first sample); the peak is the largest sampled overlap."""
    k1 = next(k for k in range(1, len(ovs)) if ovs[k] > 0.0 >= ovs[k - 1])
    k2 = next(k for k in range(k1, len(ovs)) if ovs[k] <= 0.0 < ovs[k - 1])

    def cross(k, y0, y1):
        return ts[k - 1] + (ts[k] - ts[k - 1]) * (y0 / (y0 - y1))
    t_touch = cross(k1, -ovs[k1 - 1], -ovs[k1])
    t_end = cross(k2, ovs[k2 - 1], ovs[k2])
    return {"restitution": np.array(-speeds[k2] / speeds[0]),
            "contact_time": np.array(t_end - t_touch),
            "peak_overlap": np.array(max(ovs[k1:k2 + 1]))}


def run_impact(C: Constants, inputs, max_steps):
    """A binary impact from the case's state, stepped until the first sample out of contact
    after a touch; the overlap and normal speed are measured from the positions (pair: 2r -
    |p_1 - p_0|; floor: r - y; side wall: sqrt(x^2 + z^2) + r - R)."""
    system, group = inputs["system"], inputs["group"]
    normal = [float(a) for a in inputs["normal"]]
    st = _initial_state(inputs)
    r, R = C.r, C.cavity_radius[0]

    def measure(s):
        if len(s.pos) == 2:
            d = s.pos[1] - s.pos[0]
            return 2 * r - math.sqrt(float(d @ d)), float((s.vel[0] - s.vel[1]) @ normal)
        p = s.pos[0]
        if normal[1] < 0:
            return r - float(p[1]), float(s.vel[0] @ normal)
        return math.hypot(float(p[0]), float(p[2])) + r - R, float(s.vel[0] @ normal)

    f = _evaluate(C, st, system, group)
    ov, sp = measure(st)
    ts, ovs, speeds, touched = [st.t], [ov], [sp], False
    for _ in range(max_steps):
        st, f = step(C, st, f, system, group)
        ov, sp = measure(st)
        touched = touched or ov > 0.0 >= ovs[-1]
        ended = touched and ov <= 0.0 < ovs[-1]
        ts.append(st.t)
        ovs.append(ov)
        speeds.append(sp)
        if ended:
            return crossings(ts, ovs, speeds)
    raise RuntimeError(f"impact did not end within max_steps = {max_steps} steps")


def run_case(spec, dt=None):
    """The golden quantities of one case (a CaseSpec: kind, configs, inputs, steps),
    computed from scratch. ``dt`` default: the rule's (:func:`time_step`)."""
    C = constants(spec.configs, dt)
    inputs = spec.inputs
    if spec.kind == "forces":
        kw = {}
        if "vel_override" in inputs:
            kw = dict(vel=inputs["vel_override"], omega=inputs["omega_override"],
                      v_wall=inputs["v_primary_override"])
        out = _evaluate(C, _initial_state(inputs), inputs["system"], inputs["group"], **kw)
        out["inputs_modified"] = np.array(0.0)
        return out
    if spec.kind == "step":
        return run_steps(C, inputs, spec.steps)
    if spec.kind == "impact":
        return run_impact(C, inputs, spec.steps)
    raise ValueError(f"spec.kind = {spec.kind!r} is not allowed: must be forces, step or impact")


# ---------------------------------------------------------------------------------------
# closed forms
# ---------------------------------------------------------------------------------------

def restitution_closed_form(alpha, no_attraction=False) -> float:
    """e of a Hertz-Tsuji impact with c = alpha sqrt(m_eff K) (damping ratio z = alpha/sqrt 5):
    exp(-pi z/sqrt(1 - z^2)) when the contact ends at delta = 0 (Antypov & Elliott 2011);
    exp(-2 z arccos(z)/sqrt(1 - z^2)) when the force is clamped at zero (Schwager &
    Poeschel 2007). Underdamped (z < 1) only: ValueError otherwise."""
    z = alpha / math.sqrt(5.0)
    if not 0.0 <= z < 1.0:
        raise ValueError(f"alpha = {alpha!r} is out of range: must be in [0, sqrt(5)) (the "
                         "underdamped Tsuji contact) for the closed form")
    if no_attraction:
        return math.exp(-2.0 * z * math.acos(z) / math.sqrt(1.0 - z * z)) if z > 0 else 1.0
    return math.exp(-math.pi * z / math.sqrt(1.0 - z * z))


@lru_cache(maxsize=64)
def scaled_impact(alpha: float, no_attraction: bool = False):
    """The Hertz-Tsuji impact x'' = -(x^(3/2) + alpha x^(1/4) x'), x(0) = 0, x'(0) = 1
    (the force clamped at >= 0 with ``no_attraction``), integrated by scipy's DOP853
    (rtol 1e-12) until x returns to 0, as the kit measures an impact: (e, tau_c, x_max),
    e = -x'(end), in the units delta = L x, t = T tau with T = (m_eff/K)^(2/5) v^(-1/5),
    L = v T. The start is the series x = tau - (4/9) alpha tau^(9/4) at tau = 1e-8.
    Checked against the closed forms (e at any alpha; tau_c = 2 I (5/4)^(2/5) and
    x_max = (5/4)^(2/5) at alpha = 0) by tests/test_independent.py."""
    from scipy import integrate
    tau0 = 1e-8
    y0 = [tau0 - 4.0 / 9.0 * alpha * tau0 ** 2.25, 1.0 - alpha * tau0 ** 1.25]

    def rhs(t, y):
        x = max(y[0], 0.0)
        f = x ** 1.5 + alpha * x ** 0.25 * y[1]
        return [y[1], -(max(f, 0.0) if no_attraction else f)]

    def ends(t, y):
        return y[0]
    ends.terminal, ends.direction = True, -1

    def peak(t, y):
        return y[1]
    peak.direction = -1
    sol = integrate.solve_ivp(rhs, (0.0, 1e3), y0, method="DOP853", rtol=1e-12, atol=1e-15,
                              events=(ends, peak))
    if sol.t_events[0].size == 0:
        raise RuntimeError(f"scaled impact at alpha = {alpha!r} did not end by tau = 1e3")
    return (-float(sol.y_events[0][0][1]), float(sol.t_events[0][0]),
            float(sol.y_events[1][0][0]))


class Check(NamedTuple):
    """One comparison of a golden number with an independent one.

    case, quantity; against: what the independent number is; value: the golden (reference)
    number; expected: the independent number; error: the measure compared with
    ``tolerance`` (its definition in ``measure``); passed.
    """

    case: str
    quantity: str
    against: str
    value: float
    expected: float
    error: float
    tolerance: float
    measure: str

    @property
    def passed(self) -> bool:
        return bool(self.error <= self.tolerance)

    def __str__(self):
        return (f"{self.case}: {self.quantity} = {self.value!r} (golden, from the reference) "
                f"against {self.expected!r} ({self.against}): {self.measure} {self.error:.3g}, "
                f"tolerance {self.tolerance:.3g}")


#: Tolerances of the closed-form checks (dimensionless, the measure of each Check), with
#: the largest value measured on the golden cases of this repository (tests/test_independent.py
#: re-measures them; docs/backends.md). The golden impacts are integrated at the time-step
#: rule's 50 steps per contact, so they differ from the exact impact by the discretisation
#: error, which the tolerances leave room for (x 2-3), and no more.
CLOSED_FORM_TOLERANCES = {
    # |e - e_exact|; measured up to 7.9e-4 (impact_pair_approach_1ms, alpha = 0.077)
    "restitution": 2e-3,
    # |t_c / t_c,exact - 1|; measured up to 1.5e-4 (impact_pair_1ms)
    "contact_time": 5e-4,
    # |d / d_exact - 1|; measured up to 3.9e-4 (impact_side_wall_1ms)
    "peak_overlap": 1e-3,
    # per grain |F - F_closed| / (|F_closed| + m g), m g r for torques; measured up to
    # 5.0e-17 and 1.4e-16 (grain 6, round-off)
    "isolated_force": 1e-14,
    "isolated_torque": 1e-14,
    # |primary_force + N_U sum F_x| / (N_U sum |F_x| + m g); measured up to 9.0e-17
    "momentum": 1e-14,
    # |x - u(t)| / r and |V - du/dt(t)| / (1 m/s); measured 0 (both evaluate a cos(w t))
    "prescribed_motion": 1e-14,
    # |dt / dt_rule - 1|, the kit's dt against the rule computed here; measured up to 4.4e-16
    "dt": 1e-14,
    # |E - E0 - W_in + D| / max(|W_in|, D, |E - E0|) of the step cases, E from the golden
    # states, W_in and D from the golden ledger_work; measured 8.5e-4 - 5.5e-3 (step_bed_1:
    # velocity Verlet's error over one step, against that step's small exchange: the same
    # 5.5e-3 at the friction ramp factors 2 and 4; the trajectories 8.5e-4 - 1.3e-3 at 4,
    # 1.0e-3 - 1.8e-3 at 2)
    "energy_balance": 1.5e-2,
    # |e(alpha of the case) - e named by the case|, e from the exact scaled impact; measured
    # 2.1e-12 (e = 0.01, clamped, overdamped); up to 1.9e-11 for e in 0.05 - 0.5, both
    # conventions, with alpha from refdem.model.contact.damping.alpha_from_restitution
    "restitution_map": 1e-9,
}

#: Cases whose damping constant was set from a restitution coefficient (cases.py): the e
#: their alpha must give in the exact Hertz-Tsuji impact (the restitution-to-alpha map).
RESTITUTION_TARGETS = {"forces_bed_mu2_e001_no_attraction": 0.01}


def _impact_mass_and_stiffness(spec, C):
    """(m_eff, K, c) of the one contact of an impact case."""
    geometry = spec.extra["geometry"]
    if geometry == "pair":
        return 0.5 * C.m, C.k_pp, C.c_pp
    if geometry == "floor":
        return C.m, C.k_flat, C.c_flat
    return C.m, C.k_side[0], C.c_side[0]


def _impact_checks(spec, refs, C):
    m_eff, K, c = _impact_mass_and_stiffness(spec, C)
    v = float(spec.extra["speed"])
    alpha = c / math.sqrt(m_eff * K)                 # the damping constant this contact has
    name = spec.name
    if alpha == 0.0:
        how = ("elastic Hertz impact, closed form: e = 1, t_c = 2 I d_max / v, "
               "d_max = (5 m_eff v^2 / 4 K)^(2/5)")
        e, t_c, d_max = 1.0, contact_time(m_eff, K, v), peak_overlap_elastic(m_eff, K, v)
    else:
        e_ode, tau_c, x_max = scaled_impact(alpha, C.no_attraction)
        T = (m_eff / K) ** 0.4 * v ** -0.2
        t_c, d_max = T * tau_c, v * T * x_max
        if alpha < math.sqrt(5.0):
            e = restitution_closed_form(alpha, C.no_attraction)
            how = (f"Hertz-Tsuji impact at alpha_eff = {alpha:.6g}: e in closed form, t_c and "
                   "d_max from the exact scaled impact (solve_ivp)")
        else:
            e = e_ode
            how = f"Hertz-Tsuji impact at alpha_eff = {alpha:.6g}, exact scaled impact (solve_ivp)"
    out = []
    got = float(refs["restitution"])
    out.append(Check(name, "restitution", how, got, e, abs(got - e),
                     CLOSED_FORM_TOLERANCES["restitution"], "|e - e_exact|"))
    for q, exact in (("contact_time", t_c), ("peak_overlap", d_max)):
        got = float(refs[q])
        out.append(Check(name, q, how, got, exact, abs(got / exact - 1.0),
                         CLOSED_FORM_TOLERANCES[q], "relative error"))
    return out


def _momentum_checks(spec, refs, C, force_key, primary_key):
    """Newton's third law and Eq. (3): the grains' x-force on the walls of system s is
    -sum_i F_i,x (the pair forces cancel, gravity is along y), times N_U."""
    force = np.asarray(refs[force_key], float)
    system = np.asarray(spec.inputs["system"])
    out = []
    for s, mult in enumerate(C.multiplier):
        sel = system == s
        expected = -mult * float(np.sum(force[sel, 0]))
        got = float(refs[primary_key][s])
        scale = mult * float(np.sum(np.abs(force[sel, 0]))) + C.m * 9.81   # the kit's F0 = m g
        out.append(Check(spec.name, f"{primary_key}[{s}]",
                         f"-N_U sum F_x (N_U = {mult:g}, Newton's third law, Eq. 3)", got,
                         expected, abs(got - expected) / scale,
                         CLOSED_FORM_TOLERANCES["momentum"], "|difference| / (N_U sum|F_x| + m g)"))
    return out


def energy(C: Constants, t, pos, vel, omega, x, v, system, group):
    """E of each system (J): N_U times the grains' kinetic, rotational, gravitational and
    Hertz energy (2/5) K d^(5/2), plus 1/2 M V^2 + 1/2 k (x - u)^2 of the primary (not
    in the prescribed model)."""
    f = forces(C, pos, vel, omega, x, v, system, group)
    u, _ = support(C, t)
    S = len(x)
    E = [C.multiplier[s] * float(f["contact_energy"][s]) for s in range(S)]
    for i in range(len(pos)):
        s = int(system[i])
        E[s] += C.multiplier[s] * (0.5 * C.m * float(vel[i] @ vel[i])
                                   + 0.5 * C.inertia * float(omega[i] @ omega[i])
                                   + C.m * C.gravity * float(pos[i][1]))
    if not C.prescribed:
        for s in range(S):
            E[s] += (0.5 * C.primary_mass[s] * float(v[s]) ** 2
                     + 0.5 * C.primary_stiffness[s] * (float(x[s]) - u[s]) ** 2)
    return np.array(E)


def _energy_checks(spec, refs, C):
    """The energy balance E(t) - E(0) = W_in - D of each system over the steps, with E
    from the golden initial and final states and W_in, D from the golden ledger_work."""
    I = spec.inputs
    E0 = energy(C, float(I["t"]), I["pos"], I["vel"], I["omega"], I["x"], I["v"],
                I["system"], I["group"])
    E1 = energy(C, float(refs["t"]), refs["pos"], refs["vel"], refs["omega"], refs["x"],
                refs["v"], I["system"], I["group"])
    W = np.asarray(refs["ledger_work"], float)
    out = []
    for s in range(len(E0)):
        w_in, dissipated, dE = float(W[0, s]), float(np.sum(W[1:, s])), float(E1[s] - E0[s])
        scale = max(abs(w_in), abs(dissipated), abs(dE))
        out.append(Check(spec.name, f"ledger_work[:, {s}]", "energy balance E - E0 = W_in - D "
                         f"(E - E0 = {dE!r} J from the states)", w_in - dissipated, dE,
                         abs(dE - w_in + dissipated) / scale,
                         CLOSED_FORM_TOLERANCES["energy_balance"],
                         "|E - E0 - W_in + D| / max(|W_in|, D, |E - E0|)"))
    return out


def _prescribed_checks(spec, refs, C):
    t = float(refs["t"])
    u, du = support(C, t)
    out = []
    for s in range(len(u)):
        out.append(Check(spec.name, f"x[{s}]", f"u(t) = a cos(w t) at t = {t!r} s",
                         float(refs["x"][s]), u[s], abs(float(refs["x"][s]) - u[s]) / C.r,
                         CLOSED_FORM_TOLERANCES["prescribed_motion"], "|difference| / r"))
        out.append(Check(spec.name, f"v[{s}]", f"du/dt at t = {t!r} s", float(refs["v"][s]),
                         du[s], abs(float(refs["v"][s]) - du[s]) / 1.0,
                         CLOSED_FORM_TOLERANCES["prescribed_motion"], "|difference| / (1 m/s)"))
    return out


def _coulomb(mu, f_n, vt, slip):
    """Eq. (5) with the ramp: -mu f_n vt / max(|vt|, slip)."""
    f_n = max(f_n, 0.0)
    speed = math.sqrt(_dot(vt, vt))
    denom = max(speed, slip)
    k = -mu * f_n / denom if denom > 0 else 0.0
    return (k * vt[0], k * vt[1], k * vt[2])


def isolated_contacts(spec, C):
    """Closed-form force and torque of each grain of the grazing case that has one contact
    or none, written out for its geometry (docs of cases._grazing_case): {grain: (F, T)}.

    Each is Hertz + Tsuji along the one normal (f_n = K d^(3/2) + c d^(1/4) d'), Coulomb
    friction against the slip, torque r n x f_t, and -m g along y.
    """
    p, vel, om = spec.inputs["pos"], spec.inputs["vel"], spec.inputs["omega"]
    vw = float(spec.inputs["v"][0])
    r, m, g, dt = C.r, C.m, C.gravity, C.dt
    H = C.lid_height[0]
    mg = m * g
    out = {}

    def slip_of(mu, f_n, m_t):
        if C.slip_speed is not None:
            return C.slip_speed
        return C.ramp_factor * mu * max(f_n, 0.0) * dt / m_t

    # grains 0 and 1: the grazing pair along x (normal +x from 0 to 1)
    d = float(p[1][0] - p[0][0])
    ov = 2 * r - d
    rate = float(vel[0][0] - vel[1][0])                   # (w x n) . n = 0
    # contact-point slip: v_rel + r (w0 + w1) x x_hat, less its x part
    w = r * (om[0] + om[1])
    vt = (0.0, float(vel[0][1] - vel[1][1]) + float(w[2]), float(vel[0][2] - vel[1][2]) - float(w[1]))
    f_n = C.k_pp * ov ** 1.5 + C.c_pp * ov ** 0.25 * rate
    ft = _coulomb(C.mu_pp, f_n, vt, slip_of(C.mu_pp, f_n, C.m_t_pp))
    tq = (0.0, -r * ft[2], r * ft[1])                     # r x_hat x f_t
    out[0] = ((-f_n, ft[1] - mg, ft[2]), tq)
    out[1] = ((f_n, -ft[1] - mg, -ft[2]), tq)
    # grains 2, 3, 4: on the floor (normal -y): overlap r - y, rate -v_y
    for i in (2, 3, 4):
        ov = r - float(p[i][1])
        rate = -float(vel[i][1])
        f_n = C.k_flat * ov ** 1.5 + C.c_flat * ov ** 0.25 * rate
        # contact point at -r y_hat: slip v - V_wall x_hat + w x (-r y_hat), horizontal
        vt = (float(vel[i][0]) - vw + r * float(om[i][2]), 0.0, float(vel[i][2]) - r * float(om[i][0]))
        ft = _coulomb(C.mu_pw, f_n, vt, slip_of(C.mu_pw, f_n, C.m_t_pw))
        out[i] = ((ft[0], f_n - mg, ft[2]), (-r * ft[2], 0.0, r * ft[0]))   # r (-y) x f_t
    # grain 5: free
    out[5] = ((0.0, -mg, 0.0), (0.0, 0.0, 0.0))
    # grain 6: under the lid, on the axis (normal +y): overlap y + r - H, rate v_y
    ov = float(p[6][1]) + r - H
    rate = float(vel[6][1])
    f_n = C.k_flat * ov ** 1.5 + C.c_flat * ov ** 0.25 * rate
    vt = (float(vel[6][0]) - vw - r * float(om[6][2]), 0.0, float(vel[6][2]) + r * float(om[6][0]))
    ft = _coulomb(C.mu_pw, f_n, vt, slip_of(C.mu_pw, f_n, C.m_t_pw))
    out[6] = ((ft[0], -f_n - mg, ft[2]), (r * ft[2], 0.0, -r * ft[0]))
    return out


def _isolated_checks(spec, refs, C):
    """The grains of the grazing case with one contact or none, against their closed forms,
    in the kit's per-grain measure |F - F_closed| / (|F_closed| + m g) (m g r for torques)."""
    out = []
    mg = C.m * C.gravity
    for i, (F, T) in isolated_contacts(spec, C).items():
        for q, expected, floor in (("force", F, mg), ("torque", T, mg * C.r)):
            got = np.asarray(refs[q][i], float)
            exp = np.asarray(expected, float)
            err = float(np.linalg.norm(got - exp) / (np.linalg.norm(exp) + floor))
            k = int(np.argmax(np.abs(got - exp)))
            out.append(Check(spec.name, f"{q}[{i}, {k}]", "closed form of its one contact "
                             "(Hertz + Tsuji + Coulomb, r n x f_t, -m g)" if i != 5 else
                             "free grain: -m g only", float(got[k]), float(exp[k]), err,
                             CLOSED_FORM_TOLERANCES[f"isolated_{q}"],
                             "|F - F_closed| / (|F_closed| + m g) of the grain"))
    return out


def closed_form_checks(spec, refs):
    """Every closed-form and identity check that applies to a case (list of :class:`Check`):

    * impacts: restitution, contact time and peak overlap against the exact Hertz-Tsuji
      impact (closed forms at alpha = 0; :func:`scaled_impact` and the closed-form e
      otherwise), with m_eff and K of the contact from the configuration;
    * forces and step cases: primary_force = -N_U sum_i F_i,x per system (momentum);
    * step cases: the energy balance E - E0 = W_in - D of the golden states and ledger;
    * the grazing case: the forces of its isolated grains (:func:`isolated_contacts`);
    * the cases of :data:`RESTITUTION_TARGETS`: their alpha gives the e they name;
    * prescribed-model step cases: x = u(t), V = du/dt at the final time.
    """
    C = constants(spec.configs)
    if spec.kind == "impact":
        return _impact_checks(spec, refs, C)
    out = []
    if spec.name in RESTITUTION_TARGETS:
        target = RESTITUTION_TARGETS[spec.name]
        for kind, m_eff, K, c in (("pair", 0.5 * C.m, C.k_pp, C.c_pp),
                                  ("floor", C.m, C.k_flat, C.c_flat)):
            alpha = c / math.sqrt(m_eff * K)
            e = scaled_impact(alpha, C.no_attraction)[0]
            out.append(Check(spec.name, f"alpha ({kind})", f"e = {target!r} named by the case: "
                             "the exact Hertz-Tsuji impact at this alpha gives e = "
                             f"{e!r}", alpha, target, abs(e - target),
                             CLOSED_FORM_TOLERANCES["restitution_map"], "|e(alpha) - e|"))
    if spec.kind == "forces":
        out += _momentum_checks(spec, refs, C, "force", "primary_force")
        if spec.name == "forces_grazing_sticking_free":
            out += _isolated_checks(spec, refs, C)
    elif spec.kind == "step":
        out += _momentum_checks(spec, refs, C, "final_force", "final_primary_force")
        out += _energy_checks(spec, refs, C)
        if C.prescribed:
            out += _prescribed_checks(spec, refs, C)
    return out
