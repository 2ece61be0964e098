"""The geometry of the contacts: particle pairs (Eq. 6), cylinder side (Eq. 8), floor and lid (Eq. 7).

What the contact laws (refdem.model.contact.laws) need of every contact:
its overlap delta (m, > 0 in contact), its unit normal, its overlap rate
d(delta)/dt and its tangential velocity (:class:`PairGeometry`), for the
particle pairs (:func:`pair_geometry`) and for the walls
(:func:`wall_contacts`, then :func:`wall_relative_motion`, which move with
the primary system); and whether a centre is inside its cavity
(:func:`inside_cavity`).

Sign conventions: ``normal`` is the unit vector from particle i to its
partner j (the paper's n_ij; for a wall, from the particle centre towards
the wall). ``overlap_rate`` is positive while approaching.
``tangential_velocity`` is the velocity of i's contact point relative to
j's, minus its normal part.

Frame (docs/theory.md): x is the excitation direction, y is vertical
(gravity along -y), z is horizontal. A cavity's axis is parallel to y and
passes through (axis_x, ., axis_z); axis_x moves with the primary system.
The floor is the plane y = 0 and the lid the plane y = H.

The paper's Eq. (8) prints the radial distance with x and y; in this frame
it is measured in the x-z plane::

    delta_side = sqrt((x_i - x_M)^2 + (z_i - z_M)^2) + r - R      (Eq. 8)
    delta_floor = r - y_i,   delta_lid = y_i + r - H               (Eq. 7, s = distance to the plane)

Each wall function returns, per particle, the overlap (m; > 0 in contact) and
the unit normal from the particle centre towards the wall (the direction of
the paper's n_ij with the wall as j). A particle exactly on the cavity axis
has no defined radial direction; it cannot touch the side wall (R > r), and
the normal falls back to +x so that no NaN appears.

Wall velocity: every wall moves with the primary system, velocity V ex.
:func:`wall_relative_motion` gives the overlap rate and tangential velocity
of the contact point relative to the wall.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from refdem.model.scene import ContactKind, side_wall_kind
from refdem.model.vectors import cross, dot, take


# ---------------------------------------------------------------- particle pairs (Eq. 6)

class PairGeometry(NamedTuple):
    """Kinematics of sphere pairs (Eq. 6). Shapes: scalars (n,), vectors (n, 3)."""

    overlap: np.ndarray             #: delta = r_i + r_j - |p_j - p_i| (m)
    normal: np.ndarray              #: unit vector from i to j
    overlap_rate: np.ndarray        #: d(delta)/dt (m/s), > 0 approaching
    tangential_velocity: np.ndarray  #: contact-point velocity of i relative to j, tangential part (m/s)


#: Normal used when two centres coincide (|p_j - p_i| = 0): any unit vector is
#: a valid choice; a fixed one keeps the force finite and deterministic.
FALLBACK_NORMAL = np.array([0.0, 1.0, 0.0])


def pair_geometry(pos_i, pos_j, vel_i, vel_j, omega_i, omega_j, r_i, r_j, separation=None):
    """Overlap, normal, overlap rate and tangential velocity of sphere pairs, paper Eq. (6).

    delta_n = r_i + r_j - |p_j - p_i| (m; Eq. 6 with r_i = r_j = r: 2r - |p_j - p_i|).
    Positions (m), velocities (m/s) and angular velocities (rad/s) are
    (n, 3); radii (m) are (n,) or scalars. The contact point of i is
    p_i + r_i n, so the relative contact-point velocity is
    v_i - v_j + (r_i w_i + r_j w_j) x n. Coincident centres use
    FALLBACK_NORMAL, so no NaN is produced. ``separation`` may pass
    pos_j - pos_i when the caller has it already (then pos_i, pos_j are not
    read). ``omega_i = omega_j = None`` (frictionless contacts, mu = 0):
    the spins cannot change the overlap rate ((w x n) . n = 0) and no
    tangential velocity is computed (``tangential_velocity`` is None).
    """
    d = np.asarray(pos_j, float) - np.asarray(pos_i, float) if separation is None else separation
    overlap, normal = pair_overlap(d, r_i, r_j)
    v_rel = np.asarray(vel_i, float) - np.asarray(vel_j, float)
    if omega_i is None:
        spin = None
    elif np.isscalar(r_i) and np.isscalar(r_j) and r_i == r_j:   # the paper's equal grains
        spin = r_i * (np.asarray(omega_i, float) + np.asarray(omega_j, float))
    else:
        spin = (np.atleast_1d(np.asarray(r_i, float))[:, None] * omega_i
                + np.atleast_1d(np.asarray(r_j, float))[:, None] * omega_j)
    overlap_rate, v_t = contact_kinematics(normal, v_rel, spin)
    return PairGeometry(overlap, normal, overlap_rate, v_t)


def pair_overlap(separation, r_i, r_j):
    """Overlap r_i + r_j - |d| (Eq. 6) and unit normal d/|d| of sphere pairs, d = p_j - p_i (n, 3).

    Coincident centres get FALLBACK_NORMAL, so no NaN is produced.
    """
    d = separation
    dist = np.sqrt(dot(d, d))
    safe = dist > 0.0
    normal = np.where(safe[:, None], d / np.where(safe, dist, 1.0)[:, None], FALLBACK_NORMAL)
    return np.asarray(r_i, float) + np.asarray(r_j, float) - dist, normal


def contact_kinematics(normal, v_rel, spin):
    """Overlap rate and tangential velocity of contacts, particle pairs and walls alike.

    ``normal`` (n, 3) unit, from i towards its partner; ``v_rel`` (n, 3) the
    velocity of i's centre relative to the partner's centre (or to the wall);
    ``spin`` (n, 3) = r_i w_i + r_j w_j (r_j w_j = 0 for a wall). The contact
    point velocity of i relative to the partner's is v_c = v_rel + spin x n;
    returns (overlap_rate = v_c . n, tangential_velocity = v_c - (v_c . n) n).
    ``spin=None`` (frictionless contacts): (v_rel . n, None), as (spin x n) . n = 0.
    """
    if spin is None:
        return dot(v_rel, normal), None
    v_c = v_rel + cross(spin, normal)
    rate = dot(v_c, normal)
    return rate, v_c - rate[:, None] * normal


def concatenate_geometry(*parts: PairGeometry) -> PairGeometry:
    """One PairGeometry of the contacts of several (particle pairs, then walls), in order."""
    if len(parts) == 1:
        return parts[0]
    tangential = (None if parts[0].tangential_velocity is None
                  else np.concatenate([g.tangential_velocity for g in parts]))
    return PairGeometry(np.concatenate([g.overlap for g in parts]),
                        np.concatenate([g.normal for g in parts]),
                        np.concatenate([g.overlap_rate for g in parts]), tangential)


# ---------------------------------------------------------------- walls (Eqs. 7-8)

#: Normal used for a particle exactly on the cavity axis.
AXIS_FALLBACK_NORMAL = np.array([1.0, 0.0, 0.0])
FLOOR_NORMAL = np.array([0.0, -1.0, 0.0])
LID_NORMAL = np.array([0.0, 1.0, 0.0])


def side_wall(pos, axis_x, axis_z, cavity_radius, r):
    """Overlap and outward normal of particles against the cylinder side (Eq. 8).

    pos (n, 3) in m; axis_x, axis_z, cavity_radius (m) scalars or (n,) (the
    axis and radius of each particle's cavity); r particle radius (m).
    Returns (overlap (n,), normal (n, 3)); the normal is horizontal, from the
    axis through the particle centre.
    """
    dx = pos[:, 0] - axis_x
    dz = pos[:, 2] - axis_z
    rho = np.sqrt(dx * dx + dz * dz)
    overlap = rho + r - cavity_radius
    on_axis = rho == 0.0
    inv = 1.0 / np.where(on_axis, 1.0, rho)
    normal = np.zeros_like(pos)
    normal[:, 0] = np.where(on_axis, AXIS_FALLBACK_NORMAL[0], dx * inv)
    normal[:, 2] = np.where(on_axis, AXIS_FALLBACK_NORMAL[2], dz * inv)
    return overlap, normal


def floor(pos, r):
    """Overlap r - y of particles against the floor y = 0 (Eq. 7); normal -y."""
    overlap = r - pos[:, 1]
    return overlap, np.broadcast_to(FLOOR_NORMAL, pos.shape)


def lid(pos, lid_height, r):
    """Overlap y + r - H of particles against the lid y = H (Eq. 7); normal +y."""
    overlap = pos[:, 1] + r - lid_height
    return overlap, np.broadcast_to(LID_NORMAL, pos.shape)


class WallContacts(NamedTuple):
    """Particle-wall contacts with overlap > 0 (Eqs. 7-8); W contacts.

    particle (W,) int: the particle of each contact; overlap (W,) m; normal
    (W, 3) unit, from the particle towards the wall; kind (W,) int: the
    contact's index in the Scene's tables (ContactKind.FLAT_WALL, or
    ContactKind.SIDE_WALL + group).
    """

    particle: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    kind: np.ndarray


def wall_contacts(state, scene) -> WallContacts:
    """The particle-wall contacts of every cavity: side wall (Eq. 8), floor and lid (Eq. 7).

    Model only what a scene needs: the side wall's square root is taken only
    for grains within r of it, the lid only for grains within r of it. The
    contacts come in the order side wall, floor, lid, each in particle order.
    """
    pos = state.pos
    r = scene.r
    g = state.group
    axis_x = take(state.x, state.system)
    R = take(scene.cavity_radius, g)
    parts = []
    # side wall (Eq. 8): only particles within r of it need the square root
    dx = pos[:, 0] - axis_x
    dz = pos[:, 2]
    near = np.flatnonzero(dx * dx + dz * dz > (R - r) ** 2)
    if len(near):
        ov, nrm = side_wall(take(pos, near), take(axis_x, near), 0.0, take(R, near), r)
        hit = ov > 0.0
        idx = near[hit]
        parts.append((idx, ov[hit], nrm[hit], side_wall_kind(take(g, idx))))
    # floor (Eq. 7)
    idx = np.flatnonzero(pos[:, 1] < r)
    if len(idx):
        ov, nrm = floor(take(pos, idx), r)
        parts.append((idx, ov, nrm, np.full(len(idx), ContactKind.FLAT_WALL, np.int64)))
    # lid (Eq. 7): only particles that reach it
    idx = np.flatnonzero(pos[:, 1] > take(scene.lid_height, g) - r)
    if len(idx):
        ov, nrm = lid(take(pos, idx), take(scene.lid_height, take(g, idx)), r)
        parts.append((idx, ov, nrm, np.full(len(idx), ContactKind.FLAT_WALL, np.int64)))
    if not parts:
        return WallContacts(np.zeros(0, np.int64), np.zeros(0), np.zeros((0, 3)),
                            np.zeros(0, np.int64))
    return WallContacts(*(np.concatenate([np.asarray(p[k]) for p in parts]) for k in range(4)))


def wall_relative_motion(normal, vel, omega, r, wall_velocity_x):
    """Overlap rate and tangential slip of particle-wall contacts.

    normal (n, 3) from the particle to the wall; vel, omega (n, 3); r (m);
    wall_velocity_x (n,) the x-velocity of each contact's wall (the primary
    system's). The contact point moves at vel + omega x (r n); relative to
    the wall its velocity is that minus V ex. Returns (overlap_rate (n,),
    positive approaching, tangential_velocity (n, 3)). ``omega=None``
    (frictionless walls): the spin cannot change the overlap rate, and the
    tangential velocity is not computed (None).
    """
    v_rel = np.array(vel, dtype=float, copy=True)
    v_rel[:, 0] -= wall_velocity_x
    return contact_kinematics(normal, v_rel, None if omega is None else r * omega)


def inside_cavity(pos, axis_x, axis_z, cavity_radius, lid_height, tolerance=0.0):
    """Boolean (n,): particle centres inside the cavity volume (tolerance in m)."""
    dx = pos[:, 0] - axis_x
    dz = pos[:, 2] - axis_z
    rho = np.sqrt(dx * dx + dz * dz)
    return (rho <= cavity_radius + tolerance) & (pos[:, 1] >= -tolerance) & \
        (pos[:, 1] <= lid_height + tolerance)
