"""Cavity walls: cylinder side (Eq. 8), floor and lid (Eq. 7).

Frame (docs/theory.md): x is the excitation direction, y is vertical
(gravity along -y), z is horizontal. A cavity's axis is parallel to y and
passes through (axis_x, ., axis_z); axis_x moves with the primary system.
The floor is the plane y = 0 and the lid the plane y = H.

The paper's Eq. (8) prints the radial distance with x and y; in this frame
it is measured in the x-z plane::

    delta_side = sqrt((x_i - x_M)^2 + (z_i - z_M)^2) + r - R      (Eq. 8)
    delta_floor = r - y_i,   delta_lid = y_i + r - H               (Eq. 7, s = distance to the plane)

Each function returns, per particle, the overlap (m; > 0 in contact) and
the unit normal from the particle centre towards the wall (the direction of
the paper's n_ij with the wall as j). A particle exactly on the cavity axis
has no defined radial direction; it cannot touch the side wall (R > r), and
the normal falls back to +x so that no NaN appears.

Wall velocity: every wall moves with the primary system, velocity V ex.
:func:`wall_relative_motion` gives the overlap rate and tangential velocity
of the contact point relative to the wall.
"""

from __future__ import annotations

import numpy as np

from refdem.model.contact.laws import contact_kinematics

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
