"""The compiled kernels of the fast backend (Numba, float64).

The same equations as the reference (refdem.model), written one contact and
one particle at a time, so that Numba compiles them to plain loops:

* :data:`contact` the laws of one contact: Eq. (4) (normal force, Tsuji
  damping, optional clamp), Eq. (5) (regularised Coulomb friction with the
  implicit slip speed of refdem.model.contact.laws.stable_slip_speed) and
  Eq. (13) (torques), with the contact kinematics of Eq. (6): the shared
  scalar law refdem.backends.scalar_law.contact, compiled and inlined (the
  loop backend, refdem.backends.loop, runs the same Python function);
* :func:`forces` every contact of a batch: particle pairs from a candidate
  list (Eq. 6), the side wall (Eq. 8), floor and lid (Eq. 7), the sums per
  particle (Eq. 12), gravity (Eq. 1), the x-force of the grains on each
  primary system (Eq. 3) and the energy rates of refdem.model.energy;
* :func:`build_pairs` the Verlet list's rebuild by a cell list per cavity
  (the reference uses scipy's cKDTree; the pairs are the same set, sorted
  by (i, j) in both);
* :func:`run_steps` ``n`` steps of velocity Verlet with the velocity
  predictor of refdem.model.integrate.velocity_verlet_step, the neighbour
  list's check and rebuild, the energy ledger's trapezoidal integrals of
  refdem.model.energy.powers, stopping early at the first step whose
  largest overlap exceeds a limit.

Packed inputs (built by refdem.backends.fast._Packed; each row or entry has a
name below, so no kernel indexes a table by a bare number):

* ``kind_table`` (N_KT, K): rows KT_K, KT_C, KT_MU, KT_M_T, KT_R_J (k_n,
  c_n, mu, m_t, r_j) per contact kind, columns refdem.model.scene.ContactKind:
  KIND_PAIR, KIND_FLAT_WALL (floor and lid), KIND_SIDE_WALL + g (the side
  wall of cavity g);
* ``group_table`` (N_GR, G): rows GR_RADIUS (cavity radius R), GR_LID (lid
  height H), per group (cavity);
* ``system_table`` (N_SY, S): rows SY_M, SY_C, SY_K (primary mass, damping,
  stiffness), SY_AMP, SY_W (support amplitude, drive angular frequency),
  SY_SIN (sin phase: 1.0, cos: 0.0), SY_MULT (the multiplier N_U);
* ``scalars`` (N_SC,): SC_R, SC_M, SC_I (particle radius, mass, inertia),
  SC_G (gravity), SC_DT (time step), SC_SLIP (slip speed; < 0: the implicit
  one), SC_RAMP (the implicit ramp's factor, ContactModel.slip_ramp_factor);
* ``flags`` (N_FL,) int 0/1: FL_FRICTIONLESS, FL_NO_ATTRACTION,
  FL_PRESCRIBED.

Outputs: ``fs`` (N_FS, S) per system: rows FS_PRIMARY (primary force),
FS_DAMP_PP, FS_DAMP_PW (damping power pp, pw), FS_FRIC_PP, FS_FRIC_PW
(friction power pp, pw), FS_ENERGY (contact energy); the ledger's powers
(:func:`powers`' ``out``, :func:`run_steps`' ``work`` and ``last_powers``)
(N_PW, S): rows PW_SUPPORT, PW_DASHPOT, PW_DAMP_PP, PW_DAMP_PW, PW_FRIC_PP,
PW_FRIC_PW, the order of refdem.model.energy.LEDGER_TERMS.

The kernels hold no deliberate-error switch: the conformance kit's tests plant
their errors in a patched copy of this module's (and the law's) source
(tests/planted.py).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from refdem.backends import scalar_law
from refdem.model.scene import ContactKind

# rows of kind_table (the contact constants of each kind)
KT_K, KT_C, KT_MU, KT_M_T, KT_R_J = range(5)
N_KT = 5
# columns of kind_table: refdem.model.scene.ContactKind (the side wall of group g: KIND_SIDE_WALL + g)
KIND_PAIR = int(ContactKind.PAIR)
KIND_FLAT_WALL = int(ContactKind.FLAT_WALL)
KIND_SIDE_WALL = int(ContactKind.SIDE_WALL)
# rows of group_table (per group: cavity)
GR_RADIUS, GR_LID = range(2)
N_GR = 2
# rows of system_table
SY_M, SY_C, SY_K, SY_AMP, SY_W, SY_SIN, SY_MULT = range(7)
N_SY = 7
# entries of scalars
SC_R, SC_M, SC_I, SC_G, SC_DT, SC_SLIP, SC_RAMP = range(7)
N_SC = 7
# entries of flags
FL_FRICTIONLESS, FL_NO_ATTRACTION, FL_PRESCRIBED = range(3)
N_FL = 3
# rows of fs (per-system force results)
FS_PRIMARY, FS_DAMP_PP, FS_DAMP_PW, FS_FRIC_PP, FS_FRIC_PW, FS_ENERGY = range(6)
N_FS = 6
# rows of the ledger's powers (powers' out, run_steps' work and last_powers), in the order of
# refdem.model.energy.LEDGER_TERMS: support work, dashpot, damping pp, pw, friction pp, pw
PW_SUPPORT, PW_DASHPOT, PW_DAMP_PP, PW_DAMP_PW, PW_FRIC_PP, PW_FRIC_PW = range(6)
N_PW = 6
# status of run_steps
STATUS_DONE, STATUS_OVERLAP, STATUS_BAD_POSITION = 0, 1, 2

CACHE = True


#: The laws of one contact, Eqs. (4), (5), (13) with the kinematics of Eq. (6): the shared
#: scalar source refdem.backends.scalar_law.contact compiled (the loop backend calls the
#: same Python function), inlined into :func:`forces`.
contact = njit(cache=CACHE, inline="always", error_model="numpy")(scalar_law.contact)


@njit(cache=CACHE, error_model="numpy")
def forces(pos, vel, omega, x, v_primary, system, group, pairs, n_pairs,
           kind_table, group_table, system_table, scalars, flags, force, torque, fs):
    """Forces, torques and per-system results of every contact (compute_forces' pipeline).

    pos, vel, omega (N, 3); x, v_primary (S,) the primary displacement and
    the velocity used for the walls; pairs (>= n_pairs, 2) candidates
    (i < j). Overwrites force, torque (N, 3) and fs (N_FS, S). Returns
    (largest overlap / r, number of contacts).
    """
    n = pos.shape[0]
    r = scalars[SC_R]
    m = scalars[SC_M]
    dt = scalars[SC_DT]
    slip_speed = scalars[SC_SLIP]
    ramp_factor = scalars[SC_RAMP]
    frictionless = flags[FL_FRICTIONLESS] != 0
    no_attraction = flags[FL_NO_ATTRACTION] != 0
    force[:, :] = 0.0
    torque[:, :] = 0.0
    fs[:, :] = 0.0
    cut2 = (2.0 * r) ** 2
    max_ov = 0.0
    count = 0
    k_pp = kind_table[KT_K, KIND_PAIR]
    c_pp = kind_table[KT_C, KIND_PAIR]
    mu_pp = kind_table[KT_MU, KIND_PAIR]
    mt_pp = kind_table[KT_M_T, KIND_PAIR]
    rj_pp = kind_table[KT_R_J, KIND_PAIR]
    for p in range(n_pairs):
        i = pairs[p, 0]
        j = pairs[p, 1]
        d0 = pos[j, 0] - pos[i, 0]
        d1 = pos[j, 1] - pos[i, 1]
        d2 = pos[j, 2] - pos[i, 2]
        dist2 = d0 * d0 + d1 * d1 + d2 * d2
        if not dist2 < cut2:
            continue
        dist = math.sqrt(dist2)
        if dist > 0.0:
            inv = 1.0 / dist          # one division (the reference divides three times)
            n0 = d0 * inv
            n1 = d1 * inv
            n2 = d2 * inv
        else:
            n0, n1, n2 = 0.0, 1.0, 0.0     # FALLBACK_NORMAL
        overlap = (r + r) - dist
        f0, f1, f2, t0, t1, t2, p_damp, p_fric, energy = contact(
            overlap, n0, n1, n2,
            vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1], vel[i, 2] - vel[j, 2],
            r * (omega[i, 0] + omega[j, 0]), r * (omega[i, 1] + omega[j, 1]),
            r * (omega[i, 2] + omega[j, 2]),
            k_pp, c_pp, mu_pp, mt_pp, dt, slip_speed, ramp_factor, frictionless, no_attraction)
        force[i, 0] += f0
        force[i, 1] += f1
        force[i, 2] += f2
        force[j, 0] -= f0
        force[j, 1] -= f1
        force[j, 2] -= f2
        if not frictionless:
            torque[i, 0] += r * t0
            torque[i, 1] += r * t1
            torque[i, 2] += r * t2
            torque[j, 0] += rj_pp * t0
            torque[j, 1] += rj_pp * t1
            torque[j, 2] += rj_pp * t2
        s = system[i]
        fs[FS_DAMP_PP, s] += p_damp
        fs[FS_FRIC_PP, s] += p_fric
        fs[FS_ENERGY, s] += energy
        if overlap > max_ov:
            max_ov = overlap
        count += 1
    mu_w = kind_table[KT_MU, KIND_FLAT_WALL]     # mu and m_t: one for every wall
    mt_w = kind_table[KT_M_T, KIND_FLAT_WALL]
    for i in range(n):
        g = group[i]
        s = system[i]
        R = group_table[GR_RADIUS, g]
        H = group_table[GR_LID, g]
        vw = v_primary[s]
        vr0 = vel[i, 0] - vw
        vr1 = vel[i, 1]
        vr2 = vel[i, 2]
        s0 = r * omega[i, 0]
        s1 = r * omega[i, 1]
        s2 = r * omega[i, 2]
        fx_wall = 0.0
        dx = pos[i, 0] - x[s]
        dz = pos[i, 2]
        y = pos[i, 1]
        for wall in range(3):       # side wall (Eq. 8), floor and lid (Eq. 7)
            overlap = 0.0
            n0, n1, n2, kk = 0.0, 0.0, 0.0, KIND_FLAT_WALL
            if wall == 0:
                rho2 = dx * dx + dz * dz
                if rho2 > (R - r) ** 2:
                    rho = math.sqrt(rho2)
                    overlap = rho + r - R
                    if rho == 0.0:
                        n0 = 1.0           # AXIS_FALLBACK_NORMAL
                    else:
                        inv = 1.0 / rho
                        n0 = dx * inv
                        n2 = dz * inv
                    kk = KIND_SIDE_WALL + g
            elif wall == 1:
                if y < r:
                    overlap = r - y
                    n1 = -1.0
            elif y > H - r:
                overlap = y + r - H
                n1 = 1.0
            if not overlap > 0.0:
                continue
            res = contact(overlap, n0, n1, n2, vr0, vr1, vr2, s0, s1, s2,
                          kind_table[KT_K, kk], kind_table[KT_C, kk], mu_w, mt_w, dt, slip_speed,
                          ramp_factor, frictionless, no_attraction)
            fx_wall += _wall_sum(i, s, r, res, force, torque, fs)
            if overlap > max_ov:
                max_ov = overlap
            count += 1
        fs[FS_PRIMARY, s] += fx_wall
        force[i, 1] -= m * scalars[SC_G]
    for s in range(fs.shape[1]):
        fs[FS_PRIMARY, s] = -fs[FS_PRIMARY, s] * system_table[SY_MULT, s]
    return max_ov / r, count


@njit(cache=CACHE, inline="always", error_model="numpy")
def _wall_sum(i, s, r, res, force, torque, fs):
    """Add one wall contact's results (:func:`contact`) to particle i and system s
    (a wall does not turn: only i gets a torque, r n x f_t); returns its x-force."""
    f0, f1, f2, t0, t1, t2, p_damp, p_fric, energy = res
    force[i, 0] += f0
    force[i, 1] += f1
    force[i, 2] += f2
    torque[i, 0] += r * t0
    torque[i, 1] += r * t1
    torque[i, 2] += r * t2
    fs[FS_DAMP_PW, s] += p_damp
    fs[FS_FRIC_PW, s] += p_fric
    fs[FS_ENERGY, s] += energy
    return f0


@njit(cache=CACHE, error_model="numpy")
def support(system_table, s, t):
    """(u, du/dt) of system s at time t (refdem.model.scene.Scene.support)."""
    amp = system_table[SY_AMP, s]
    w = system_table[SY_W, s]
    phase = w * t
    if system_table[SY_SIN, s] != 0.0:
        return amp * math.sin(phase), amp * w * math.cos(phase)
    return amp * math.cos(phase), amp * w * -math.sin(phase)


@njit(cache=CACHE, error_model="numpy")
def primary_acc(system_table, fs, s, t, x, v, prescribed):
    """dv/dt of system s: Eq. (3) (refdem.model.integrate.primary_acceleration), or
    -w^2 u in the prescribed model."""
    u, du = support(system_table, s, t)
    if prescribed:
        return -system_table[SY_W, s] ** 2 * u
    return ((fs[FS_PRIMARY, s] - system_table[SY_C, s] * (v - du)
             - system_table[SY_K, s] * (x - u)) / system_table[SY_M, s])


@njit(cache=CACHE, error_model="numpy")
def powers(system_table, fs, t, x, v, prescribed, out):
    """The ledger's powers (refdem.model.energy.powers) into out (N_PW, S) (rows PW_*), W."""
    for s in range(x.shape[0]):
        u, du = support(system_table, s, t)
        mult = system_table[SY_MULT, s]
        if prescribed:
            out[PW_SUPPORT, s] = -fs[FS_PRIMARY, s] * v[s]
            out[PW_DASHPOT, s] = 0.0
        else:
            c = system_table[SY_C, s]
            out[PW_SUPPORT, s] = -du * (system_table[SY_K, s] * (x[s] - u) + c * (v[s] - du))
            out[PW_DASHPOT, s] = c * (v[s] - du) ** 2
        out[PW_DAMP_PP, s] = mult * fs[FS_DAMP_PP, s]
        out[PW_DAMP_PW, s] = mult * fs[FS_DAMP_PW, s]
        out[PW_FRIC_PP, s] = mult * fs[FS_FRIC_PP, s]
        out[PW_FRIC_PW, s] = mult * fs[FS_FRIC_PW, s]


@njit(cache=CACHE, error_model="numpy")
def positions_ok(rel, half_spacing):
    """True if every position is finite and within half the group spacing of its axis
    (refdem.model.neighbors.VerletList._check_positions)."""
    for i in range(rel.shape[0]):
        ax = abs(rel[i, 0])
        az = abs(rel[i, 2])
        far = ax if ax > az else az
        y = rel[i, 1]
        if not (far < half_spacing and abs(y) < 1e100):   # NaN fails every comparison
            return False
    return True


@njit(cache=CACHE, error_model="numpy")
def build_pairs(rel, group, n_groups, reach):
    """All pairs (i < j) of the same group with |p_i - p_j| <= reach, sorted by (i, j).

    A cell list per group: cells of side >= reach (doubled until there are at
    most 8 n_g + 27 cells of a group), cell coordinates clamped to the grid
    (a contraction: two points within reach stay in adjacent cells), each
    particle's candidates from its 27 neighbour cells. Returns (pairs (P, 2)
    int64, P).
    """
    n = rel.shape[0]
    lo = np.full((n_groups, 3), np.inf)
    hi = np.full((n_groups, 3), -np.inf)
    count_g = np.zeros(n_groups, np.int64)
    for i in range(n):
        g = group[i]
        count_g[g] += 1
        for a in range(3):
            if rel[i, a] < lo[g, a]:
                lo[g, a] = rel[i, a]
            if rel[i, a] > hi[g, a]:
                hi[g, a] = rel[i, a]
    dims = np.ones((n_groups, 3), np.int64)
    side = np.full(n_groups, reach)
    offset = np.zeros(n_groups + 1, np.int64)
    for g in range(n_groups):
        if count_g[g] == 0:
            offset[g + 1] = offset[g]
            continue
        h = reach
        while True:
            total = 1
            for a in range(3):
                dims[g, a] = int((hi[g, a] - lo[g, a]) / h) + 1
                total *= dims[g, a]
            if total <= 8 * count_g[g] + 27:
                break
            h *= 2.0
        side[g] = h
        offset[g + 1] = offset[g] + total
    n_cells = offset[n_groups]
    cell = np.empty(n, np.int64)
    cx = np.empty((n, 3), np.int64)
    for i in range(n):
        g = group[i]
        for a in range(3):
            c = int((rel[i, a] - lo[g, a]) / side[g])
            cx[i, a] = min(max(c, 0), dims[g, a] - 1)
        cell[i] = offset[g] + (cx[i, 0] * dims[g, 1] + cx[i, 1]) * dims[g, 2] + cx[i, 2]
    start = np.zeros(n_cells + 1, np.int64)
    for i in range(n):
        start[cell[i] + 1] += 1
    for c in range(n_cells):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(n, np.int64)
    for i in range(n):               # ascending i: each cell lists its particles in order
        items[fill[cell[i]]] = i
        fill[cell[i]] += 1
    reach2 = reach * reach
    cap = 8 * n + 16
    pairs = np.empty((cap, 2), np.int64)
    P = 0
    cand = np.empty(n, np.int64)
    for i in range(n):
        g = group[i]
        nc = 0
        for ax in range(max(cx[i, 0] - 1, 0), min(cx[i, 0] + 2, dims[g, 0])):
            for ay in range(max(cx[i, 1] - 1, 0), min(cx[i, 1] + 2, dims[g, 1])):
                for az in range(max(cx[i, 2] - 1, 0), min(cx[i, 2] + 2, dims[g, 2])):
                    c = offset[g] + (ax * dims[g, 1] + ay) * dims[g, 2] + az
                    for q in range(start[c], start[c + 1]):
                        j = items[q]
                        if j <= i:
                            continue
                        d0 = rel[j, 0] - rel[i, 0]
                        d1 = rel[j, 1] - rel[i, 1]
                        d2 = rel[j, 2] - rel[i, 2]
                        if d0 * d0 + d1 * d1 + d2 * d2 <= reach2:
                            cand[nc] = j
                            nc += 1
        if nc == 0:
            continue
        js = np.sort(cand[:nc])
        if P + nc > cap:
            while P + nc > cap:
                cap *= 2
            grown = np.empty((cap, 2), np.int64)
            grown[:P] = pairs[:P]
            pairs = grown
        for q in range(nc):
            pairs[P, 0] = i
            pairs[P, 1] = js[q]
            P += 1
    return pairs[:P].copy(), P


@njit(cache=CACHE, error_model="numpy")
def relative_positions(pos, x, system, rel):
    """rel = pos - (x[system], 0, 0) (refdem.model.state.State.relative_positions)."""
    for i in range(pos.shape[0]):
        rel[i, 0] = pos[i, 0] - x[system[i]]
        rel[i, 1] = pos[i, 1]
        rel[i, 2] = pos[i, 2]


@njit(cache=CACHE, error_model="numpy")
def run_steps(n_steps, t, pos, vel, omega, x, v, system, group, force, torque, fs,
              pairs, n_pairs, ref, reach, half_skin, half_spacing, n_groups,
              kind_table, group_table, system_table, scalars, flags,
              work, last_powers, stop_overlap):
    """Up to ``n_steps`` velocity-Verlet steps (refdem.model.integrate.velocity_verlet_step).

    Advances pos, vel, omega (N, 3), x, v (S,) in place; force, torque, fs
    enter as the forces at the start and leave as those of the last step
    (at the predicted velocities). The neighbour list (pairs, n_pairs, ref
    the positions of its build) is checked after every move and rebuilt
    when a particle moved more than half the skin (refdem.model.neighbors).
    ``work`` (N_PW, S) accumulates the trapezoidal integrals of the ledger's
    powers, ``last_powers`` (N_PW, S) leaves as the powers of the last step
    (it is recomputed from the start state on entry).

    Returns (steps, t, pairs, n_pairs, builds, peak_overlap, max_overlap,
    n_contacts, contact_steps (n_contacts summed over the steps), status): status STATUS_OVERLAP after the first step whose
    largest overlap / r exceeds ``stop_overlap``; STATUS_BAD_POSITION when a
    rebuild finds a position that is not finite or outside the cavities'
    spacing (the run has blown up; that step is left half done and not
    counted, and the caller raises the neighbour list's error).
    """
    n = pos.shape[0]
    S = x.shape[0]
    m = scalars[SC_M]
    inertia = scalars[SC_I]
    dt = scalars[SC_DT]
    prescribed = flags[FL_PRESCRIBED] != 0
    half = 0.5 * dt
    half_skin2 = half_skin * half_skin
    rel = np.empty((n, 3))
    vel_p = np.empty((n, 3))
    om_p = np.empty((n, 3))
    v_h = np.empty(S)
    v_p = np.empty(S)
    A = np.empty(S)
    p_now = np.empty((N_PW, S))
    powers(system_table, fs, t, x, v, prescribed, last_powers)
    builds = 0
    peak = 0.0
    max_ov = 0.0
    n_contacts = 0
    contact_steps = 0
    status = STATUS_DONE
    steps = 0
    for _ in range(n_steps):
        # first half kick, drift (particles and primary)
        for s in range(S):
            A[s] = primary_acc(system_table, fs, s, t, x[s], v[s], prescribed)
        t_new = t + dt
        for i in range(n):
            for a in range(3):
                acc = force[i, a] / m
                alpha = torque[i, a] / inertia
                vh = vel[i, a] + half * acc
                oh = omega[i, a] + half * alpha
                vel[i, a] = vh
                omega[i, a] = oh
                pos[i, a] = pos[i, a] + dt * vh
                vel_p[i, a] = vh + half * acc
                om_p[i, a] = oh + half * alpha
        for s in range(S):
            if prescribed:
                u, du = support(system_table, s, t_new)
                x[s] = u
                v_h[s] = du
                v_p[s] = du
            else:
                v_h[s] = v[s] + half * A[s]
                x[s] = x[s] + dt * v_h[s]
                v_p[s] = v_h[s] + half * A[s]
        t = t_new
        # neighbour list: rebuild when a particle moved more than skin / 2
        relative_positions(pos, x, system, rel)
        moved = False
        for i in range(n):
            d0 = rel[i, 0] - ref[i, 0]
            d1 = rel[i, 1] - ref[i, 1]
            d2 = rel[i, 2] - ref[i, 2]
            if d0 * d0 + d1 * d1 + d2 * d2 > half_skin2:
                moved = True
                break
        if moved:
            if not positions_ok(rel, half_spacing):
                status = STATUS_BAD_POSITION
                break
            pairs, n_pairs = build_pairs(rel, group, n_groups, reach)
            ref[:, :] = rel
            builds += 1
        # forces at the new positions and predicted velocities; second half kick
        max_ov, n_contacts = forces(pos, vel_p, om_p, x, v_p, system, group, pairs, n_pairs,
                                    kind_table, group_table, system_table, scalars, flags,
                                    force, torque, fs)
        for i in range(n):
            for a in range(3):
                vel[i, a] = vel[i, a] + half * (force[i, a] / m)
                omega[i, a] = omega[i, a] + half * (torque[i, a] / inertia)
        for s in range(S):
            if prescribed:
                v[s] = v_h[s]
            else:
                v[s] = v_h[s] + half * primary_acc(system_table, fs, s, t, x[s], v_p[s], False)
        powers(system_table, fs, t, x, v, prescribed, p_now)
        for q in range(N_PW):
            for s in range(S):
                work[q, s] += 0.5 * dt * (last_powers[q, s] + p_now[q, s])
                last_powers[q, s] = p_now[q, s]
        steps += 1
        contact_steps += n_contacts
        if max_ov > peak:
            peak = max_ov
        if max_ov > stop_overlap:
            status = STATUS_OVERLAP
            break
    return steps, t, pairs, n_pairs, builds, peak, max_ov, n_contacts, contact_steps, status
