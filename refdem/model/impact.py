"""Binary impact simulator: the contact law integrated through one collision.

Two spheres head-on (``geometry="pair"``, each of mass 2 m_eff, moving
towards each other at relative speed v) or a sphere of mass m_eff against a
fixed flat wall (``geometry="wall"``) are integrated along their line of
centres with the law of :mod:`refdem.model.contact.laws` (``normal_force``,
Eq. 4) and velocity Verlet, the integrator the damper uses, written on one
coordinate (:func:`line_step`: every impact of a call has its own K, m_eff,
alpha, v and dt, which one Scene cannot hold) and run by the one step loop
(refdem.model.integrate.advance, an Observer records and ends it). A test
runs the same floor impact through the whole model (Scene, compute_forces,
velocity_verlet_step) and gets the same restitution to round-off. The two
geometries have the same relative motion, so they give the same numbers to
round-off (a test checks it).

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

:func:`impact_summary` is that analysis on its own, a pure function of a
recorded series (overlap and normal velocity against time): where the
contact starts and ends, e = -v_out/v_in, the contact time and the peak
overlap. binary_impact, the conformance kit's impact cases
(refdem.backends.conformance.kit), the LAMMPS impacts (refdem.interop.lammps.impact_from_thermo)
and ``refdem bench precision`` (refdem.studies.precision.impact_restitution)
all use it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from refdem.model._validate import ParameterError, check_choice, check_range
from refdem.model.contact.laws import damping_coefficient, normal_force
from refdem.model.contact.timestep import contact_time, max_stable_alpha, stable_time_step
from refdem.model.integrate import Observer, Stepping, advance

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


def _out(x, shape):
    x = np.asarray(x).reshape(shape)
    return x.item() if x.ndim == 0 else x


class IncompleteImpactError(ValueError):
    """A recorded series in which no contact starts, or the contact does not end."""


@dataclass(frozen=True)
class ImpactSummary:
    """Outcome of :func:`impact_summary`; arrays of shape ``overlap.shape[1:]``, or floats.

    Attributes: ``restitution`` (e = -v_out/v_in), ``contact_time`` (s,
    t_end - t_touch), ``max_overlap`` (m, >= 0), ``impact_speed`` (v_in, m/s),
    ``rebound_speed`` (-v_out, m/s, positive when the bodies separate),
    ``t_touch`` and ``t_end`` (s, the interpolated crossings), ``touch_index``
    (first sample in contact) and ``end_index`` (first sample after the
    contact has ended).
    """

    restitution: np.ndarray | float
    contact_time: np.ndarray | float
    max_overlap: np.ndarray | float
    impact_speed: np.ndarray | float
    rebound_speed: np.ndarray | float
    t_touch: np.ndarray | float
    t_end: np.ndarray | float
    touch_index: np.ndarray | int
    end_index: np.ndarray | int


def _crossing(y0, y1):
    """Numerator and denominator of the fraction of a step at which y0 -> y1 falls through 0.

    num/den = y0/(y0 - y1) clipped to [0, 1]; 1 when y does not fall (num = den = 1).
    """
    drop = y0 - y1
    falls = drop > 0.0
    return np.where(falls, np.clip(y0, 0.0, np.where(falls, drop, 1.0)), 1.0), \
        np.where(falls, drop, 1.0)


def impact_summary(overlap, normal_velocity, t=None, *, dt=None, impact_speed=None,
                   end_signal=None, peak="sampled", rebound="end"):
    """Restitution, contact time and peak overlap of recorded binary impacts (a pure function).

    The crossing analysis shared by :func:`binary_impact`, the conformance
    kit's impact cases, the LAMMPS impacts (:func:`refdem.interop.lammps.impact_from_thermo`)
    and ``refdem bench precision``. Axis 0 is time; any further axes are
    independent impacts, analysed at once.

    overlap : (S, *batch) array (m), S >= 2 samples in time order: the normal
        overlap delta, > 0 in contact.
    normal_velocity : same shape (m/s): d(delta)/dt, the relative normal
        velocity, positive while the bodies approach.
    t : sample times (s), shape (S,) or (S, *batch); or instead
    dt : a uniform step (s), scalar or batch shape, sample k at t = k dt.
        Give exactly one of t and dt.
    impact_speed : v_in (m/s, > 0), scalar or batch shape; default the
        normal velocity at the first sample (before first touch).
    end_signal : optional, overlap's shape: a second quantity whose first
        non-positive sample also ends the contact, e.g. the unclamped normal
        force (N) under no_attraction, which returns to zero while delta > 0.
    peak : "sampled", the largest sample of delta in the contact; or
        "parabola", also the vertex of the parabola through the three samples
        around each discrete maximum (no first-order sampling error).
    rebound : "end", v_out at the first sample after the contact; or "last",
        at the last sample (free flight after the contact: for integrators
        whose velocity still rings for some steps after separation, and
        records whose crossing sample may hold a residual force).

    The contact starts at the first sample with delta > 0 whose predecessor
    has delta <= 0 and ends at the first later sample with delta <= 0 (its
    predecessor > 0), or with end_signal <= 0. Both crossings are located by
    linear interpolation of delta between the two samples around them (of
    end_signal if that ended the contact with delta still > 0): with t,
    t_i + (t_(i+1) - t_i) y_i/(y_i - y_(i+1)); with dt, (i + y_i/(y_i - y_(i+1))) dt
    (y = -delta at the touch); the fraction is clipped to [0, 1]. A series that starts in contact is
    only analysed from its next touch. e = -v_out/v_in; the peak is taken
    over the samples from touch to end and is at least 0.

    Returns an :class:`ImpactSummary`. Raises IncompleteImpactError (a
    ValueError) if a series has no touch or its contact does not end, and
    ValueError for inconsistent shapes or options.
    """
    check_choice("peak", peak, {"sampled", "parabola"})
    check_choice("rebound", rebound, {"end", "last"})
    if (t is None) == (dt is None):
        raise ValueError("impact_summary: give exactly one of t (sample times) and dt "
                         "(a uniform step)")
    ov = np.asarray(overlap, float)
    if ov.ndim == 0 or ov.shape[0] < 2:
        raise ValueError(f"overlap has shape {ov.shape}: must be (samples, ...) with at least "
                         "2 samples")
    S, batch = ov.shape[0], ov.shape[1:]
    ov = ov.reshape(S, -1)
    n = ov.shape[1]

    def series(name, a):
        a = np.asarray(a, float)
        if a.shape != (S,) + batch:
            raise ValueError(f"{name} has shape {a.shape}: must be overlap's, {(S,) + batch}")
        return a.reshape(S, n)

    vel = series("normal_velocity", normal_velocity)
    sig = None if end_signal is None else series("end_signal", end_signal)
    cols = np.arange(n)
    k = np.arange(S)[:, None]

    # first touch: sample k1 enters contact
    up = (ov[1:] > 0.0) & (ov[:-1] <= 0.0)
    k1 = np.argmax(up, axis=0) + 1
    has_touch = np.any(up, axis=0)
    # end: sample k2 >= k1 leaves contact (delta falls through 0, or end_signal <= 0)
    down = np.zeros((S, n), bool)
    down[1:] = (ov[1:] <= 0.0) & (ov[:-1] > 0.0)
    stop = down if sig is None else down | (sig <= 0.0)
    stop &= k >= k1
    k2 = np.argmax(stop, axis=0)
    has_end = np.any(stop, axis=0)
    for ok, what in ((has_touch, "no sample enters contact (overlap > 0 after <= 0)"),
                     (has_end, "the contact does not end within the series")):
        if not np.all(ok):
            i = int(np.flatnonzero(~ok)[0])
            where = f" (impact {i} of {n})" if batch else ""
            raise IncompleteImpactError(f"impact_summary: {what}{where}")

    # linear interpolation of the crossings, as num/den fractions of a step
    num1, den1 = _crossing(-ov[k1 - 1, cols], -ov[k1, cols])
    num2, den2 = _crossing(ov[k2 - 1, cols], ov[k2, cols])
    if sig is not None:
        by_signal = ov[k2, cols] > 0.0
        snum, sden = _crossing(sig[k2 - 1, cols], sig[k2, cols])
        num2, den2 = np.where(by_signal, snum, num2), np.where(by_signal, sden, den2)
    if dt is not None:
        step = np.broadcast_to(np.asarray(dt, float), batch).reshape(n)
        t_touch = (k1 - 1 + num1 / den1) * step
        t_end = (k2 - 1 + num2 / den2) * step
    else:
        tt = np.asarray(t, float)
        if tt.shape not in ((S,), (S,) + batch):
            raise ValueError(f"t has shape {tt.shape}: must be ({S},) or overlap's, {(S,) + batch}")
        tt = np.broadcast_to(tt.reshape(S, -1), (S, n))

        def at(i, num, den):
            t0 = tt[i, cols]
            return t0 + (tt[i + 1, cols] - t0) * num / den
        t_touch = at(k1 - 1, num1, den1)
        t_end = at(k2 - 1, num2, den2)

    # peak overlap over the samples k1 .. k2
    in_contact = (k >= k1) & (k <= k2)
    peak_overlap = np.max(np.where(in_contact, ov, 0.0), axis=0)
    if peak == "parabola" and S >= 3:
        y0, y1, y2 = ov[:-2], ov[1:-1], ov[2:]
        at_peak = (y1 > y0) & (y1 >= y2) & in_contact[1:-1] & (k[1:-1] < k2)
        curv = y0 - 2.0 * y1 + y2
        safe = np.where(curv < 0.0, curv, -1.0)
        vertex = np.where(curv < 0.0, y1 - 0.125 * (y2 - y0) ** 2 / safe, y1)
        peak_overlap = np.maximum(peak_overlap, np.max(np.where(at_peak, vertex, 0.0), axis=0))

    v_in = vel[0] if impact_speed is None else np.broadcast_to(
        np.asarray(check_range("impact_speed", impact_speed, 0.0, lo_open=True, unit="m/s")),
        batch).reshape(n)
    rebound_speed = -vel[k2 if rebound == "end" else S - 1, cols]
    return ImpactSummary(
        restitution=_out(rebound_speed / v_in, batch),
        contact_time=_out(t_end - t_touch, batch),
        max_overlap=_out(peak_overlap, batch),
        impact_speed=_out(v_in, batch),
        rebound_speed=_out(rebound_speed, batch),
        t_touch=_out(t_touch, batch),
        t_end=_out(t_end, batch),
        touch_index=_out(k1, batch),
        end_index=_out(k2, batch),
    )


class LineState(NamedTuple):
    """Two bodies on their line of centres (n impacts at once): positions x1, x2 (m)
    and velocities v1, v2 (m/s), (n,) each; the overlap is x1 - x2."""

    x1: np.ndarray
    x2: np.ndarray
    v1: np.ndarray
    v2: np.ndarray


class LineScene(NamedTuple):
    """The constants of n line impacts, (n,) each: K (N/m^1.5), c_n (N s m^-5/4),
    inverse masses inv_m1, inv_m2 (1/kg; 0 for a fixed wall), time step dt (s), and
    the no_attraction convention (bool)."""

    K: np.ndarray
    c_n: np.ndarray
    inv_m1: np.ndarray
    inv_m2: np.ndarray
    dt: np.ndarray
    no_attraction: bool


class LineForces(NamedTuple):
    """Eq. (4) along the line, (n,) each: overlap (m), overlap_rate (m/s), force (N,
    pushing body 1 back and body 2 forward) and the unclamped force f_e + f_d (N)."""

    overlap: np.ndarray
    overlap_rate: np.ndarray
    force: np.ndarray
    unclamped: np.ndarray


def line_forces(state: LineState, line: LineScene, v1=None, v2=None) -> LineForces:
    """The normal force of Eq. (4) (:func:`refdem.model.contact.laws.normal_force`) of
    each impact at ``state``, at the velocities v1, v2 (default the state's)."""
    v1 = state.v1 if v1 is None else v1
    v2 = state.v2 if v2 is None else v2
    overlap = state.x1 - state.x2
    rate = v1 - v2
    f_e, f_d = normal_force(overlap, rate, line.K, line.c_n)       # Eq. (4) as printed
    unclamped = f_e + f_d
    if line.no_attraction:
        f_e, f_d = normal_force(overlap, rate, line.K, line.c_n, no_attraction=True)
    return LineForces(overlap, rate, f_e + f_d, unclamped)


def line_step(state: LineState, forces: LineForces, line: LineScene, neighbors=None):
    """One velocity-Verlet step of the line impacts, with the damping at the predicted
    velocity: the scheme of refdem.model.integrate.velocity_verlet_step on one
    coordinate (tests/test_impact.py checks that both give the same impact to
    round-off). Returns (LineState, LineForces); ``neighbors`` is unused."""
    dt, f = line.dt, forces.force
    # force f pushes body 1 back (-) and body 2 forward (+)
    v1h = state.v1 - 0.5 * dt * f * line.inv_m1
    v2h = state.v2 + 0.5 * dt * f * line.inv_m2
    moved = LineState(state.x1 + dt * v1h, state.x2 + dt * v2h, v1h, v2h)
    new = line_forces(moved, line, v1h - 0.5 * dt * f * line.inv_m1,
                      v2h + 0.5 * dt * f * line.inv_m2)
    return moved._replace(v1=v1h - 0.5 * dt * new.force * line.inv_m1,
                          v2=v2h + 0.5 * dt * new.force * line.inv_m2), new


def _check_stable(K, m_eff, alpha, v, dt, steps_per_contact):
    """Refuse impacts whose step is above stable_time_step (the explicit scheme would blow up)."""
    limit = stable_time_step(m_eff, K, v, alpha)
    bad = np.broadcast_to(np.asarray(dt) > np.asarray(limit), np.broadcast_shapes(
        *(np.shape(a) for a in (K, m_eff, alpha, v, dt))))
    if not np.any(bad):
        return
    i = np.unravel_index(int(np.flatnonzero(bad)[0]), bad.shape) if bad.ndim else ()
    K_, m_, a_, v_, dt_ = (float(np.broadcast_to(x, bad.shape)[i]) for x in (K, m_eff, alpha, v, dt))
    t_c = contact_time(m_, K_, v_)
    a_max = max_stable_alpha(m_, K_, v_, dt_)
    where = "" if not bad.ndim else f" (impact {int(np.ravel_multi_index(i, bad.shape))})"
    steps = t_c / dt_
    raise ParameterError(
        f"alpha = {a_!r}{where} is out of range: must be <= {a_max:.4g} for dt = {dt_:.4g} s "
        f"({steps:.4g} steps per contact time t_c = {t_c:.4g} s): the explicit step is "
        f"unstable for this damping (its limit is {stable_time_step(m_, K_, v_, a_):.4g} s = "
        f"t_c/{t_c / stable_time_step(m_, K_, v_, a_):.4g}); use a smaller dt (more "
        f"steps_per_contact) or a smaller alpha", field="alpha", value=a_,
        allowed=f"<= {a_max:.4g} at dt = {dt_:.4g} s", related=("dt",))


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
    no_attraction : clamp the normal force at zero (see refdem.model.contact.damping).
    geometry : "wall" (sphere on a fixed flat wall) or "pair" (two equal spheres).
    record : keep the time history.

    Returns an :class:`ImpactResult` with ``restitution``, ``contact_time``,
    ``max_overlap`` and the rest. Raises ValueError for bad input, and a
    ParameterError naming alpha (its value and the largest stable alpha at that
    step) when the step is above the explicit stability limit for the damping
    (refdem.model.contact.timestep.stable_time_step: the result would be
    garbage, e.g. e = 3.24 for alpha = 1000 at the default 500 steps, whose
    limit is 1/845 of t_c); and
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
    _check_stable(K, m_eff, alpha, v, dt, steps_per_contact)
    shape = np.broadcast_shapes(*(np.shape(a) for a in (K, m_eff, alpha, v, dt)))
    K, m_eff, alpha, v, dt, t_c = (np.broadcast_to(np.asarray(a, float), shape).ravel().copy()
                                   for a in (K, m_eff, alpha, v, dt, t_c))
    n = K.size
    c_n = damping_coefficient(alpha, m_eff, K)

    # Bodies 1 and 2 on a line; overlap = x1 - x2. Body 2 is the wall (inverse mass 0)
    # or a sphere of mass 2 m_eff; body 1 has mass m_eff (wall) or 2 m_eff (pair).
    if geometry == "wall":
        line = LineScene(K, c_n, 1.0 / m_eff, np.zeros(n), dt, no_attraction)
        state = LineState(np.zeros(n), np.zeros(n), v.copy(), np.zeros(n))
    else:
        line = LineScene(K, c_n, 0.5 / m_eff, 0.5 / m_eff, dt, no_attraction)
        state = LineState(np.zeros(n), np.zeros(n), 0.5 * v, -0.5 * v)
    stepping = Stepping(state, line_forces(state, line), line, None, line_step)
    # the series impact_summary analyses: sample 0 is first touch (t = 0), sample k is after
    # step k; the normal velocity is the one after the step (v_(n+1)), not the predicted one
    rec_overlap = [stepping.forces.overlap]
    rec_speed = [state.v1 - state.v2]
    rec_force = [stepping.forces.unclamped]
    hist = {"t": [], "overlap": [], "overlap_rate": [], "force": []} if record else None
    active = np.ones(n, bool)

    def observe(s):
        """After every step: the sample; True (stop) once every contact has ended."""
        nonlocal active
        f = s.forces
        rec_overlap.append(f.overlap)
        rec_speed.append(s.state.v1 - s.state.v2)
        if no_attraction:
            rec_force.append(f.unclamped)
        # end of contact (when to stop; impact_summary locates it between the samples):
        # the overlap reaches 0, or with no_attraction the unclamped force does
        ended = f.overlap <= 0.0
        if no_attraction:
            ended |= f.unclamped <= 0.0
        active = active & ~ended
        if record:
            hist["t"].append(s.steps * dt.copy())
            hist["overlap"].append(f.overlap.copy())
            hist["overlap_rate"].append(f.overlap_rate.copy())
            hist["force"].append(f.force.copy())
        return not np.any(active)

    max_steps = int(np.ceil(np.max(MAX_CONTACT_TIMES * t_c / dt)))
    advance(stepping, max_steps, (Observer(1, observe),))
    if np.any(active):
        i = int(np.flatnonzero(active)[0])
        raise RuntimeError(
            f"binary_impact: the contact with alpha = {alpha[i]!r} had not ended after "
            f"{MAX_CONTACT_TIMES} elastic contact times; with attraction allowed alpha must be "
            f"< sqrt(5) for a rebound")
    history = None
    if record:
        history = {key: np.asarray(val) for key, val in hist.items()}
    s = impact_summary(np.array(rec_overlap), np.array(rec_speed), dt=dt, impact_speed=v,
                       end_signal=np.array(rec_force) if no_attraction else None,
                       peak="parabola")
    return ImpactResult(
        restitution=_out(s.restitution, shape),
        contact_time=_out(s.contact_time, shape),
        max_overlap=_out(s.max_overlap, shape),
        rebound_speed=_out(s.rebound_speed, shape),
        impact_speed=_out(v, shape),
        dt=_out(dt, shape),
        n_steps=_out(s.end_index, shape),
        history=history,
    )
