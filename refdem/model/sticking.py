"""The stability of the friction ramp in a network of sticking contacts: the coupling number.

The implicit Coulomb law of Eq. (5) (refdem.model.contact.laws.stable_slip_speed)
is linear below its ramp: with the slip speed s = b mu f_n dt / m_t proportional
to f_n, a sticking contact's friction is

    f_t = -(m_t / (b dt)) v_t          (N; v_t the contact point's slip, Eq. 6)

whatever its normal force. A bed whose loaded contacts all stick therefore feels
the friction G = -Gamma u, linear in the grains' velocities and spins u (6N), with

    Gamma = sum_c (m_t,c / (b dt)) J_c^T J_c,

J_c (3 x 6N) the tangential part of contact c's relative contact-point velocity:
P [I, -r_i [n]x] on grain i and P [-I, -r_j [n]x] on grain j of a pair (P = 1 -
n n^T, [n]x the matrix of n x ., n from i towards the contact point), P [I, -r
[n]x] on a grain at a wall (the wall held still). Stepped explicitly, each mode of
M^-1/2 Gamma M^-1/2 (M the grains' masses and moments of inertia) is a scalar
slip obeying dv/dt = -(h / dt) v with the per-step rate h = X / b, where X is an
eigenvalue of the dimensionless, symmetric, positive semi-definite

    A = M^-1/2 (sum_c m_t,c J_c^T J_c) M^-1/2,

and each integrator steps that equation by a linear recurrence of its own
(:func:`sticking_recurrence`). The mode is stable while the recurrence's spectral
radius is below 1, i.e. while h is below the integrator's :func:`critical_rate`
h_c: 1 for velocity Verlet with the forces at the predicted velocities (refdem's
default; its alternating root reaches -1 there: the one-contact recurrence of
stable_slip_speed), 2 for symplectic Euler (1 - h = -1), 0.300 for Gear's 5-value
predictor-corrector (an alternating root, -1 at h = 3/10) and 2.785 for RK4 (its
root, the Taylor polynomial of exp(-h), is positive: it grows, it does not
alternate). So a mode whose **coupling number** X is at least h_c b chatters (its
friction flips sign every step, or for RK4 its slip runs away to the ramp's edge;
docs/theory.md, "Friction chatter"). X depends on the contact network only, not on
b, dt, mu or the normal forces. One contact (a pair, m_t = (2/7) m/2, or a
grain on a wall, m_t = (2/7) m) has X = 1, the one-contact analysis's h = 1/b.
Contacts add: for every u, u^T A u <= sum_i z_i |u_i|^2 (a pair's term is at most
|u_i|^2 + |u_j|^2, a wall's |u_i|^2), so X_max <= the largest number of contacts
of one grain, z_max; the paper's deepest bed (3 cavities, lambda 0.098, R = H =
0.03 m) has X_max 3.2-3.3 with z_max = 8 (``refdem bench chatter``).

Used by refdem.run.simulate, which warns when a settled bed's X_max reaches h_c
times the configuration's ramp factor for its integrator, and checked against the model's own forces by
refdem.studies.chatter.friction_coupling (the same matrix measured through
compute_forces).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from refdem.model.geometry import pair_overlap, wall_contacts
from refdem.model.scene import ContactKind


def tangential_jacobian(normal, lever_arm, sign=1.0):
    """The 3 x 6 blocks of a contact end's slip: v_t = P (sign v + lever_arm w x n), i.e.
    P [sign I, -lever_arm [n]x] for each contact (``normal`` (C, 3) unit, ``lever_arm`` (C,)
    m, ``sign`` +1 for grain i or a wall contact's grain, -1 for grain j of a pair).
    Returns (C, 3, 6)."""
    n = np.asarray(normal, float)
    P = np.eye(3)[None] - n[:, :, None] * n[:, None, :]
    nx = np.zeros((len(n), 3, 3))
    nx[:, 0, 1], nx[:, 0, 2] = -n[:, 2], n[:, 1]
    nx[:, 1, 0], nx[:, 1, 2] = n[:, 2], -n[:, 0]
    nx[:, 2, 0], nx[:, 2, 1] = -n[:, 1], n[:, 0]
    arm = np.broadcast_to(np.asarray(lever_arm, float), (len(n),))
    return np.concatenate([sign * P, -arm[:, None, None] * (P @ nx)], axis=2)


def _friction_contacts(state, scene, pairs):
    """The contacts with friction and a positive overlap: (i (C,), j (P,) the partners of
    the first P, which are the pairs, normals (C, 3), m_t (C,))."""
    pos, r = state.pos, scene.r
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    overlap, normal = pair_overlap(pos[pairs[:, 1]] - pos[pairs[:, 0]], r, r)
    touching = overlap > 0.0
    pi, pj = pairs[touching, 0], pairs[touching, 1]
    walls = wall_contacts(state, scene)
    kinds = np.concatenate([np.full(len(pi), ContactKind.PAIR, np.int64), walls.kind])
    keep = np.asarray(scene.type_mu, float)[kinds] > 0.0
    i = np.concatenate([pi, walls.particle])[keep]
    normals = np.concatenate([normal[touching], walls.normal])[keep]
    m_t = np.asarray(scene.type_m_t, float)[kinds][keep]
    return i, pj[keep[:len(pi)]], normals, m_t


def contacts_per_grain(state, scene, pairs) -> np.ndarray:
    """The number of contacts with friction of each grain, (N,) int: z_i, whose largest
    bounds the coupling number (module docstring)."""
    i, j, _, _ = _friction_contacts(state, scene, pairs)
    return np.bincount(np.concatenate([i, j]), minlength=state.n_particles)


def coupling_matrix(state, scene, pairs):
    """The matrix A of the module docstring for every grain of ``state`` (its velocities
    ignored: the network of its contacts at its positions), as a scipy.sparse CSR matrix
    (6N x 6N, grain i's velocity in rows 6i..6i+2, its spin in 6i+3..6i+5). ``pairs``:
    candidate pairs (P, 2) as compute_forces takes them. Only contacts with friction (mu >
    0 for their kind) and a positive overlap count. Systems and cavities do not share
    contacts, so A is block diagonal in them."""
    from scipy.sparse import coo_matrix
    n, r = state.n_particles, scene.r
    i, j, normals, m_t = _friction_contacts(state, scene, pairs)
    n_pairs = len(j)
    J_i = tangential_jacobian(normals, r)
    J_j = tangential_jacobian(normals[:n_pairs], r, sign=-1.0)
    ends = [(i, J_i, i, J_i, m_t), (j, J_j, j, J_j, m_t[:n_pairs]),
            (i[:n_pairs], J_i[:n_pairs], j, J_j, m_t[:n_pairs]),
            (j, J_j, i[:n_pairs], J_i[:n_pairs], m_t[:n_pairs])]
    weight = np.r_[np.full(3, scene.m ** -0.5), np.full(3, scene.inertia ** -0.5)]
    rows, cols, vals = [], [], []
    for a, Ja, b, Jb, mt in ends:
        block = mt[:, None, None] * np.einsum("cki,ckj->cij", Ja, Jb) * weight[:, None] * weight[None, :]
        rows.append((6 * a[:, None, None] + np.arange(6)[None, :, None]).repeat(6, axis=2).ravel())
        cols.append((6 * b[:, None, None] + np.arange(6)[None, None, :]).repeat(6, axis=1).ravel())
        vals.append(block.ravel())
    return coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(6 * n, 6 * n)).tocsr()


def coupling_number(state, scene, pairs) -> np.ndarray:
    """The largest coupling number X_max of each system's sticking contacts, (S,): the
    largest eigenvalue of :func:`coupling_matrix` over the grains of that system (0 for a
    system without contacts with friction). A mode of X >= contacts.slip_ramp_factor
    chatters under velocity Verlet, of X >= critical_rate(integrator) times it under
    another (module docstring). Dense eigenvalues for small
    systems, ARPACK (scipy.sparse.linalg.eigsh, to 1e-6: a threshold needs no more) for
    large ones, and the dense ones when ARPACK does not converge."""
    from scipy.sparse.linalg import ArpackNoConvergence, eigsh
    A = coupling_matrix(state, scene, pairs)
    out = np.zeros(state.n_systems)
    for s in range(state.n_systems):
        dof = (6 * np.flatnonzero(state.system == s)[:, None] + np.arange(6)).ravel()
        block = A[dof][:, dof]
        if block.nnz == 0:
            continue
        if len(dof) > 60:
            try:
                out[s] = float(eigsh(block, k=1, which="LA", return_eigenvectors=False, tol=1e-6)[0])
                continue
            except ArpackNoConvergence:
                pass
        out[s] = float(np.linalg.eigvalsh(block.toarray())[-1])
    return out


__all__ = ["tangential_jacobian", "contacts_per_grain", "coupling_matrix", "coupling_number",
           "sticking_recurrence", "spectral_radius", "critical_rate"]


def sticking_recurrence(integrator: str, h: float) -> np.ndarray:
    """The matrix that advances one sticking mode, dv/dt = -(h / dt) v (v its slip, m/s;
    h = X / b the per-step rate, dimensionless), by one step of ``integrator``
    (refdem.model.integrate.INTEGRATORS), each written from its step's equations:

    - "velocity_verlet", the force at the predicted velocity v_n + dt a_n: on (v_n,
      dt a_n), dt a_n+1 = -h (v_n + dt a_n), v_n+1 = v_n + (dt a_n + dt a_n+1) / 2;
    - "symplectic_euler", the force at v_n: v_n+1 = (1 - h) v_n;
    - "gear" (GEAR_COEFFICIENTS 19/90, 3/4, 1, 1/2, 1/12), the force at the predicted
      velocity: on the scaled (v, dt a, dt^2 b, dt^3 c) the Pascal-triangle predictor,
      then D = -h v_P - (dt a)_P and v += (3/8) D, dt a = -h v_P, dt^2 b += (3/2) D,
      dt^3 c += D;
    - "rk4", the force at each stage's velocity: v_n+1 = R(h) v_n, R(h) = 1 - h + h^2/2
      - h^3/6 + h^4/24.

    Returns a (k, k) array (k = 2, 1, 4, 1). A ValueError for another integrator."""
    from refdem.model.integrate import GEAR_COEFFICIENTS
    h = float(h)
    if integrator == "velocity_verlet":
        return np.array([[1.0 - h / 2.0, (1.0 - h) / 2.0], [-h, -h]])
    if integrator == "symplectic_euler":
        return np.array([[1.0 - h]])
    if integrator == "rk4":
        return np.array([[1.0 - h + h * h / 2.0 - h ** 3 / 6.0 + h ** 4 / 24.0]])
    if integrator == "gear":
        _, g1, _, g3, g4 = GEAR_COEFFICIENTS
        predict = np.array([[1.0, 1.0, 0.5, 1.0 / 6.0], [0.0, 1.0, 1.0, 0.5],
                            [0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 0.0, 1.0]])
        a_eval = -h * predict[0]
        D = a_eval - predict[1]
        return np.vstack([predict[0] + (g1 / 2.0) * D, a_eval, predict[2] + 3.0 * g3 * D,
                          predict[3] + 12.0 * g4 * D])
    raise ValueError(f"sticking_recurrence integrator = {integrator!r}: the sticking "
                     "recurrence is known for 'velocity_verlet', 'symplectic_euler', 'gear' "
                     "and 'rk4'")


def spectral_radius(matrix) -> float:
    """The largest modulus of the eigenvalues of a square ``matrix`` (dimensionless)."""
    return float(np.max(np.abs(np.linalg.eigvals(np.atleast_2d(matrix)))))


@lru_cache(maxsize=None)
def critical_rate(integrator: str) -> float:
    """h_c of ``integrator``: the smallest per-step rate h > 0 at which a sticking mode's
    recurrence (:func:`sticking_recurrence`) has spectral radius 1, found by a scan of
    (0, 4] in steps of 1e-3 and bisection to 1e-12. Measured: 1 (velocity Verlet), 2
    (symplectic Euler), 0.3 (Gear: 3/10), 2.7853 (RK4). A mode of coupling number X
    chatters when X >= h_c * contacts.slip_ramp_factor."""
    def unstable(h):
        return spectral_radius(sticking_recurrence(integrator, h)) >= 1.0
    grid = np.arange(1, 4001) * 1e-3
    hi = next((float(h) for h in grid if unstable(h)), None)
    if hi is None:
        return float("inf")
    lo = hi - 1e-3
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return hi
