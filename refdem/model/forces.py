"""The force computation: one pure function of (state, scene, candidate pairs).

:func:`compute_forces` is the single place where forces are computed, and
the function a faster backend replaces. It composes the fixed pipeline of
refdem.model.contact.laws for every contact at once:

1. geometry: particle pairs from the Verlet candidates (Eq. 6), the side
   wall (Eq. 8), the floor and the lid (Eq. 7) of each particle's cavity;
2. only contacts with overlap > 0 are kept; particle-pair and wall contacts
   are concatenated into one set of arrays;
3. one call of :func:`refdem.model.contact.laws.contact_forces`: normal force
   (Eq. 4), Coulomb friction (Eq. 5), torques (Eq. 13);
4. sums per particle with np.bincount (Eq. 12), gravity (Eq. 1), and the
   x-force of the grains on the walls of each primary system (Eq. 3).

Model only what a scene needs: the lid and the side wall are only evaluated
for particles that touch them; with mu = 0 (both contact kinds) only the
normal law is evaluated: no spin gathers, no tangential velocity (the
overlap rate is v_rel . n, the spin term (w x n) . n being zero), no
tangential masses, no friction, and no torque sums (torques are exactly 0).
The gains are measured by ``refdem bench shortcuts`` (docs/performance.md).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from refdem.model import geometry
from refdem.model.contact.laws import (PairGeometry, contact_forces, contact_kinematics, dot, pair_overlap,
                           sum_per_particle)


def take(a, idx):
    """a[idx] along the first axis: np.take is several times faster than fancy indexing
    for (n, 3) row gathers in NumPy 2 (measured in docs/performance.md); same values."""
    return np.take(a, idx, axis=0)


class Forces(NamedTuple):
    """Result of :func:`compute_forces`. N particles, S systems.

    force, torque: (N, 3) total force (N, contacts and gravity) and torque
    (N m) on each particle. primary_force: (S,) x-force of the grains on the
    cavity walls of each primary system, already multiplied by the scene's
    multiplier (N_U in the reduced model), the right-hand side of Eq. (3).
    The energy rates (W, (S,), >= 0) and contact_energy (J, (S,), elastic
    energy (2/5) k delta^(5/2) stored in contacts) are those of the
    simulated grains, *not* multiplied. max_overlap: largest overlap / r.
    n_contacts: number of active contacts.
    """

    force: np.ndarray
    torque: np.ndarray
    primary_force: np.ndarray
    power_damping_pp: np.ndarray
    power_damping_pw: np.ndarray
    power_friction_pp: np.ndarray
    power_friction_pw: np.ndarray
    contact_energy: np.ndarray
    max_overlap: float
    n_contacts: int


def _wall_contacts(state, scene, lid="near", side="near"):
    """Particle-wall contacts with overlap > 0: (particle index, overlap, normal, contact type).

    compute_forces uses the defaults: the side wall's square root only for
    grains within r of it, the lid only for grains within r of it.
    ``side="all"``, ``lid="all"`` evaluate every grain (the same contacts, in
    the same order), and ``lid="skip"`` skips even the lid's test when the
    highest grain is below min(H) - r: the variants ``refdem bench
    shortcuts`` times against the defaults (docs/performance.md).
    """
    pos = state.pos
    r = scene.r
    g = state.group
    axis_x = take(state.x, state.system)
    R = take(scene.cavity_radius, g)
    idx_parts, ov_parts, n_parts, type_parts = [], [], [], []
    # side wall (Eq. 8): only particles within r of it need the square root
    dx = pos[:, 0] - axis_x
    dz = pos[:, 2]
    near = (np.flatnonzero(dx * dx + dz * dz > (R - r) ** 2) if side == "near"
            else np.arange(len(pos)))
    if len(near):
        ov, nrm = geometry.side_wall(take(pos, near), take(axis_x, near), 0.0, take(R, near), r)
        hit = ov > 0.0
        idx = near[hit]
        idx_parts.append(idx), ov_parts.append(ov[hit]), n_parts.append(nrm[hit])
        type_parts.append(2 + take(g, idx))
    # floor and lid (Eq. 7): the lid only for particles that reach it
    y = pos[:, 1]
    idx = np.flatnonzero(y < r)
    if len(idx):
        ov, nrm = geometry.floor(take(pos, idx), r)
        idx_parts.append(idx), ov_parts.append(ov), n_parts.append(nrm)
        type_parts.append(np.ones(len(idx), np.int64))
    if lid == "all":
        ov, nrm = geometry.lid(pos, take(scene.lid_height, g), r)
        idx = np.flatnonzero(ov > 0.0)
        if len(idx):
            idx_parts.append(idx), ov_parts.append(ov[idx]), n_parts.append(nrm[idx])
            type_parts.append(np.ones(len(idx), np.int64))
    elif lid == "near" or float(np.max(y, initial=-np.inf)) > float(np.min(scene.lid_height)) - r:
        idx = np.flatnonzero(y > scene.lid_height[g] - r)
        if len(idx):
            ov, nrm = geometry.lid(take(pos, idx), take(scene.lid_height, take(g, idx)), r)
            idx_parts.append(idx), ov_parts.append(ov), n_parts.append(nrm)
            type_parts.append(np.ones(len(idx), np.int64))
    if not idx_parts:
        return None
    if len(idx_parts) == 1:
        return idx_parts[0], ov_parts[0], np.asarray(n_parts[0]), type_parts[0]
    return (np.concatenate(idx_parts), np.concatenate(ov_parts), np.concatenate(n_parts),
            np.concatenate(type_parts))


def compute_forces(state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces:
    """Forces, torques, force on the primary systems and energy rates.

    state: :class:`refdem.model.state.State`; scene: :class:`refdem.model.state.Scene`;
    pairs: (P, 2) candidate pairs (i < j, sorted) from the Verlet list.
    vel, omega, v_primary: velocities to use instead of the state's (the
    integrator passes predicted velocities); default the state's own.
    Pure: reads its arguments, returns a new :class:`Forces`.
    """
    vel = state.vel if vel is None else vel
    omega = state.omega if omega is None else omega
    v_primary = state.v if v_primary is None else v_primary
    n = state.n_particles
    S = state.n_systems
    r = scene.r
    pos = state.pos
    frictionless = scene.mu_pp == 0.0 and scene.mu_pw == 0.0

    # 1. geometry: particle pairs in contact (Eq. 6) ...
    pi, pj = pairs[:, 0], pairs[:, 1]
    d = take(pos, pj) - take(pos, pi)
    dist2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2]
    touching = np.flatnonzero(dist2 < (2.0 * r) ** 2)
    ci, cj = take(pi, touching), take(pj, touching)
    n_pp = len(ci)
    overlap, normal = pair_overlap(take(d, touching), r, r)
    v_rel = take(vel, ci) - take(vel, cj)
    spin = None if frictionless else r * (take(omega, ci) + take(omega, cj))
    ctype = np.zeros(n_pp, np.int64)
    # ... and walls (Eqs. 7-8), which move with the primary system along x
    walls = _wall_contacts(state, scene)
    if walls is None:
        wi = np.zeros(0, np.int64)
    else:
        wi, w_overlap, w_normal, w_type = walls
        w_vrel = take(vel, wi)
        w_vrel[:, 0] -= take(v_primary, take(state.system, wi))
        overlap = np.concatenate([overlap, w_overlap])
        normal = np.concatenate([normal, w_normal])
        v_rel = np.concatenate([v_rel, w_vrel])
        if not frictionless:
            spin = np.concatenate([spin, r * take(omega, wi)])
        ctype = np.concatenate([ctype, w_type])
    if frictionless:   # mu = 0: the normal law only; (w x n) . n = 0
        rate, v_t = dot(v_rel, normal), None
    else:
        rate, v_t = contact_kinematics(normal, v_rel, spin)
    geom = PairGeometry(overlap, normal, rate, v_t)

    # 2. the laws, once for every contact (Eqs. 4, 5, 13)
    k = take(scene.type_k, ctype)
    if frictionless:
        cf = contact_forces(geom, k, take(scene.type_c, ctype), 0.0, scene.slip_speed, r, 0.0,
                            scene.no_attraction)
    else:
        cf = contact_forces(geom, k, take(scene.type_c, ctype), take(scene.type_mu, ctype),
                            scene.slip_speed, r, take(scene.type_r_j, ctype), scene.no_attraction,
                            m_t=take(scene.type_m_t, ctype), dt=scene.dt)

    # 3. sums per particle (Eq. 12): pair contacts act on i (+) and j (-), walls on i;
    # forces and torques of every contact end, component-major so that each
    # bincount reads contiguous weights
    owner = np.concatenate([ci, cj, wi])
    FT = np.empty((3 if frictionless else 6, len(owner)))
    FT[:3, :n_pp] = cf.force[:n_pp].T
    np.negative(cf.force[:n_pp].T, out=FT[:3, n_pp:2 * n_pp])
    FT[:3, 2 * n_pp:] = cf.force[n_pp:].T
    if not frictionless:
        FT[3:, :n_pp] = cf.torque_i[:n_pp].T
        FT[3:, n_pp:2 * n_pp] = cf.torque_j[:n_pp].T
        FT[3:, 2 * n_pp:] = cf.torque_i[n_pp:].T
    summed = sum_per_particle(owner, FT.T, n)
    force = summed[:, :3]
    torque = np.zeros((n, 3)) if frictionless else summed[:, 3:]
    force[:, 1] -= scene.m * scene.gravity

    # 4. the grains push the walls with -force; x-component per system (Eq. 3)
    w_sys = take(state.system, wi)
    primary_force = -np.bincount(w_sys, weights=cf.force[n_pp:, 0], minlength=S) * scene.multiplier

    sys_pp = take(state.system, ci)
    delta = np.maximum(overlap, 0.0)
    energy = 0.4 * k * delta * delta * np.sqrt(delta)
    contact_energy = np.bincount(np.concatenate([sys_pp, w_sys]), weights=energy, minlength=S)
    return Forces(
        force=force, torque=torque, primary_force=primary_force,
        power_damping_pp=np.bincount(sys_pp, weights=cf.power_damping[:n_pp], minlength=S),
        power_damping_pw=np.bincount(w_sys, weights=cf.power_damping[n_pp:], minlength=S),
        power_friction_pp=np.bincount(sys_pp, weights=cf.power_friction[:n_pp], minlength=S),
        power_friction_pw=np.bincount(w_sys, weights=cf.power_friction[n_pp:], minlength=S),
        contact_energy=contact_energy,
        max_overlap=float(np.max(overlap, initial=0.0) / r),
        n_contacts=len(overlap),
    )
