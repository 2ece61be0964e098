"""Contact physics: Hertz stiffness (Eqs. 9-11), Tsuji damping <-> restitution,
contact laws (Eqs. 4, 5, 12, 13) and the contact time and time-step rule."""

from refdem.model.contact.damping import alpha_from_restitution, lammps_tsuji_alpha, restitution_from_alpha
from refdem.model.contact.hertz import (SQRT_128_9, ZetaTable, combined_modulus, cylinder_stiffness_factor,
                    ellipse_aspect, hertz_sphere_cylinder, hertz_sphere_plane,
                    hertz_sphere_sphere, zeta, zeta_flat)
from refdem.model.contact.laws import (ContactForces, contact_forces, contact_torque,
                   damping_coefficient, friction_force, normal_force,
                   stable_slip_speed, sum_per_particle)
from refdem.model.contact.timestep import (DEFAULT_IMPACT_SPEED, DEFAULT_STEPS_PER_CONTACT,
                       HERTZ_CONTACT_TIME_CONSTANT, contact_time, max_overlap_elastic, time_step)

__all__ = [
    "alpha_from_restitution", "lammps_tsuji_alpha", "restitution_from_alpha",
    "SQRT_128_9", "ZetaTable", "combined_modulus", "cylinder_stiffness_factor", "ellipse_aspect",
    "hertz_sphere_cylinder", "hertz_sphere_plane", "hertz_sphere_sphere", "zeta", "zeta_flat",
    "ContactForces", "contact_forces", "contact_torque", "damping_coefficient",
    "friction_force", "normal_force", "stable_slip_speed", "sum_per_particle",
    "DEFAULT_IMPACT_SPEED", "DEFAULT_STEPS_PER_CONTACT", "HERTZ_CONTACT_TIME_CONSTANT",
    "contact_time", "max_overlap_elastic", "time_step",
]
