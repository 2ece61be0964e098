"""The force computation: one pure function of (state, scene, candidate pairs).

:func:`compute_forces` is the single place where forces are computed, and
the function a faster backend replaces. It composes the named functions of
the paper's equations, for every contact at once, in a fixed pipeline:

1. geometry (:mod:`refdem.model.geometry`): particle pairs from the Verlet
   candidates, :func:`refdem.model.geometry.pair_geometry` (Eq. 6); the
   walls of each particle's cavity, :func:`refdem.model.geometry.wall_contacts`
   (side wall Eq. 8 and floor and lid Eq. 7), moving with the primary
   system, :func:`refdem.model.geometry.wall_relative_motion`;
2. only contacts with overlap > 0 are kept; particle-pair and wall contacts
   are concatenated into one set of arrays, each with its
   :class:`refdem.model.scene.ContactKind`;
3. one call of :func:`refdem.model.contact.laws.contact_forces`: normal
   force (Eq. 4, ``normal_force``), Coulomb friction (Eq. 5,
   ``friction_force``), torques (Eq. 13, ``contact_torque``);
4. sums per particle, :func:`refdem.model.contact.laws.sum_per_particle`
   (Eq. 12), gravity (Eq. 1), the x-force of the grains on the walls of each
   primary system (Eq. 3) and the elastic energy
   (:func:`refdem.model.contact.laws.elastic_energy`).

Model only what a scene needs: the lid and the side wall are only evaluated
for particles that touch them; with mu = 0 (both contact kinds) only the
normal law is evaluated: no spin gathers, no tangential velocity (the
overlap rate is v_rel . n, the spin term (w x n) . n being zero), no
tangential masses, no friction, and no torque sums (torques are exactly 0).
The gains are measured by ``refdem bench shortcuts`` (docs/performance.md),
which passes its own wall evaluations through ``walls=``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from refdem.model.contact.laws import contact_forces, elastic_energy, sum_per_particle
from refdem.model.geometry import (PairGeometry, concatenate_geometry, pair_geometry, wall_contacts,
                                   wall_relative_motion)
from refdem.model.scene import ContactKind
from refdem.model.vectors import take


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


def compute_forces(state, scene, pairs, vel=None, omega=None, v_primary=None, *,
                   walls=wall_contacts) -> Forces:
    """Forces, torques, force on the primary systems and energy rates.

    state: :class:`refdem.model.state.State`; scene: :class:`refdem.model.scene.Scene`;
    pairs: (P, 2) candidate pairs (i < j, sorted) from the Verlet list.
    vel, omega, v_primary: velocities to use instead of the state's (the
    integrator passes predicted velocities); default the state's own.
    walls: the wall evaluation, ``walls(state, scene) -> WallContacts``
    (default :func:`refdem.model.geometry.wall_contacts`; ``refdem bench shortcuts`` passes variants).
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
    pair = pair_geometry(None, None, take(vel, ci), take(vel, cj),
                         None if frictionless else take(omega, ci),
                         None if frictionless else take(omega, cj), r, r,
                         separation=take(d, touching))
    # ... and walls (Eqs. 7-8), which move with the primary system along x
    wall = walls(state, scene)
    wi = wall.particle
    w_rate, w_vt = wall_relative_motion(
        wall.normal, take(vel, wi), None if frictionless else take(omega, wi), r,
        take(v_primary, take(state.system, wi)))
    geom = concatenate_geometry(pair, PairGeometry(wall.overlap, wall.normal, w_rate, w_vt))
    kind = np.concatenate([np.full(n_pp, ContactKind.PAIR, np.int64), wall.kind])

    # 2. the laws, once for every contact (Eqs. 4, 5, 13)
    k = take(scene.type_k, kind)
    if frictionless:
        cf = contact_forces(geom, k, take(scene.type_c, kind), 0.0, scene.slip_speed, r, 0.0,
                            scene.no_attraction)
    else:
        cf = contact_forces(geom, k, take(scene.type_c, kind), take(scene.type_mu, kind),
                            scene.slip_speed, r, take(scene.type_r_j, kind), scene.no_attraction,
                            m_t=take(scene.type_m_t, kind), dt=scene.dt,
                            ramp_factor=scene.slip_ramp_factor)

    # 3. sums per particle (Eq. 12): pair contacts act on i (+) and j (-), walls on their particle
    # (no torques when frictionless: they are exactly 0)
    pp, pw = slice(0, n_pp), slice(n_pp, None)
    if frictionless:
        force, torque = sum_per_particle(n, ci, cj, cf.force[pp], wi, cf.force[pw])
    else:
        force, torque = sum_per_particle(n, ci, cj, cf.force[pp], wi, cf.force[pw],
                                         cf.torque_i[pp], cf.torque_j[pp], cf.torque_i[pw])
    force[:, 1] -= scene.m * scene.gravity

    # 4. the grains push the walls with -force; x-component per system (Eq. 3)
    w_sys = take(state.system, wi)
    primary_force = -np.bincount(w_sys, weights=cf.force[n_pp:, 0], minlength=S) * scene.multiplier

    sys_pp = take(state.system, ci)
    contact_system = np.concatenate([sys_pp, w_sys])
    contact_energy = np.bincount(contact_system, weights=elastic_energy(geom.overlap, k),
                                 minlength=S)
    return Forces(
        force=force, torque=torque, primary_force=primary_force,
        power_damping_pp=np.bincount(sys_pp, weights=cf.power_damping[:n_pp], minlength=S),
        power_damping_pw=np.bincount(w_sys, weights=cf.power_damping[n_pp:], minlength=S),
        power_friction_pp=np.bincount(sys_pp, weights=cf.power_friction[:n_pp], minlength=S),
        power_friction_pw=np.bincount(w_sys, weights=cf.power_friction[n_pp:], minlength=S),
        contact_energy=contact_energy,
        max_overlap=float(np.max(geom.overlap, initial=0.0) / r),
        n_contacts=len(geom.overlap),
    )
