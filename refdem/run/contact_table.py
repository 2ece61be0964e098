"""The contact physics of the paper's Table 1 materials, as numbers (``refdem table``).

:func:`contact_table` computes, for each kind of contact (particle-particle,
particle-flat wall, particle-cylinder of R = 0.03 m), the Hertz constant K,
the effective mass of the impact, the damping coefficient
c_n = alpha sqrt(m K) of the damping-mass convention, the alpha of the
reduced-mass convention that sets the restitution, the restitution in closed
form (refdem.model.contact.damping.restitution_from_alpha) and simulated
(refdem.model.impact.binary_impact at the first speed), and the elastic
contact time and peak overlap at each impact speed; then the time step of
the default rule for the shortest contact of the smallest radius, and the
side-wall stiffness versus cavity radius (zeta(r, R) of Eq. 11; the paper's
Figs. 2-3). refdem.cli.table prints it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from refdem.model.contact import (contact_time, cylinder_stiffness_factor, damping_coefficient,
                                  max_overlap_elastic, restitution_from_alpha, time_step, zeta,
                                  zeta_flat)
from refdem.model.contact.timestep import (DEFAULT_IMPACT_SPEED, DEFAULT_STEPS_PER_CONTACT,
                                           HERTZ_OVERLAP_LIMIT)
from refdem.model.impact import binary_impact
from refdem.model.params import Particle
from refdem.model.presets import table1_contact_model, table1_particle

#: Defaults of :func:`contact_table` (and of ``refdem table``).
SPEEDS = (0.1, 1.0)
RADII = (0.02, 0.025, 0.03, 0.035, 0.038, 0.04)
#: Cavity radius (m) of the table's particle-cylinder row.
CYLINDER_ROW_RADIUS = 0.03


@dataclass(frozen=True)
class ContactRow:
    """One kind of contact.

    stiffness K (N/m^1.5); m_eff: effective mass of the impact (kg);
    c_n: damping coefficient of the law (N s m^-5/4); alpha_eff =
    c_n/sqrt(m_eff K), the alpha that sets the restitution; e_exact: the
    closed-form restitution; e_sim: binary_impact's at the first speed (None
    when not simulated); contact_times, max_overlaps: the elastic contact
    time (s) and peak overlap (m) at each impact speed.
    """

    name: str
    stiffness: float
    m_eff: float
    c_n: float
    alpha_eff: float
    e_exact: float
    e_sim: float | None
    contact_times: tuple
    max_overlaps: tuple


@dataclass(frozen=True)
class WallRow:
    """Side-wall stiffness at one cavity radius R (m): zeta(r, R) (m^1/2), the
    Hertz constant K_cyl (N/m^1.5) and K_cyl/K_flat."""

    radius: float
    zeta: float
    stiffness: float
    factor: float


@dataclass(frozen=True)
class ContactTable:
    """Everything ``refdem table`` prints (see the module docstring).

    flat_wall: the flat-wall limit (radius inf, zeta = sqrt(r/8), K_flat, 1).
    dt: the time step of the default rule, t_c(impact_speed)/steps_per_contact
    of the shortest of the particle-particle contact and the side wall of the
    smallest radius. notes: one sentence for each output that rests on an
    assumption its inputs break (a peak overlap above HERTZ_OVERLAP_LIMIT r).
    """

    particle: Particle
    no_attraction: bool
    damping_mass: str
    speeds: tuple
    simulated: bool
    rows: tuple
    dt: float
    impact_speed: float
    steps_per_contact: int
    wall_rows: tuple
    flat_wall: WallRow
    notes: tuple = ()


def contact_table(speeds=SPEEDS, radii=RADII, no_attraction=False, damping_mass="reduced",
                  simulate=True) -> ContactTable:
    """The contact physics of the Table 1 materials (module docstring).

    speeds: impact speeds (m/s, > 0; the first one is that of the simulated
    restitution); radii: cavity radii (m) of the side-wall table; no_attraction,
    damping_mass: the conventions of refdem.model.params.ContactModel;
    simulate: run binary_impact for each kind (else e_sim is None).
    Bad values raise refdem.model._validate.ParameterError.
    """
    speeds, radii = tuple(speeds), tuple(radii)
    particle = table1_particle()
    model = table1_contact_model(no_attraction=no_attraction, damping_mass=damping_mass)
    m = particle.mass
    r = particle.radius
    m_pp, m_pw = model.damping_masses(particle)
    kinds = [
        ("particle-particle", model.particle_particle.stiffness, 0.5 * m, m_pp,
         model.particle_particle.alpha),
        ("particle-flat wall", model.particle_wall.stiffness, m, m_pw, model.particle_wall.alpha),
        (f"particle-cylinder R={CYLINDER_ROW_RADIUS:g}",
         model.wall_stiffness(particle, CYLINDER_ROW_RADIUS), m, m_pw, model.particle_wall.alpha),
    ]
    rows = []
    for name, K, m_eff, m_damp, alpha in kinds:
        c_n = float(damping_coefficient(alpha, m_damp, K))
        # the law uses c_n = alpha sqrt(m_damp K); the restitution depends on
        # c_n/sqrt(m_eff K), the alpha of the reduced-mass convention
        alpha_eff = c_n / np.sqrt(m_eff * K)
        e = restitution_from_alpha(alpha_eff, no_attraction=no_attraction)
        e_sim = None
        if simulate:
            e_sim = binary_impact(K, m_eff, alpha_eff, speeds[0],
                                  no_attraction=no_attraction).restitution
        times, overlaps = [], []
        for v in speeds:
            times.append(contact_time(m_eff, K, v))
            overlaps.append(max_overlap_elastic(m_eff, K, v))
        rows.append(ContactRow(name, K, m_eff, c_n, alpha_eff, e, e_sim, tuple(times),
                               tuple(overlaps)))
    notes = tuple(overlap_notes(rows, speeds, r))
    dt = min(time_step(0.5 * m, model.particle_particle.stiffness),
             time_step(m, model.wall_stiffness(particle, min(radii))))
    k_flat = model.particle_wall.stiffness
    wall_rows = tuple(WallRow(R, zeta(r, R), k_flat * cylinder_stiffness_factor(r, R),
                              cylinder_stiffness_factor(r, R)) for R in radii)
    return ContactTable(particle=particle, no_attraction=no_attraction,
                        damping_mass=damping_mass, speeds=speeds, simulated=bool(simulate),
                        rows=tuple(rows), dt=dt, impact_speed=DEFAULT_IMPACT_SPEED,
                        steps_per_contact=DEFAULT_STEPS_PER_CONTACT, wall_rows=wall_rows,
                        flat_wall=WallRow(float("inf"), zeta_flat(r), k_flat, 1.0),
                        notes=notes)


def overlap_notes(rows, speeds, r):
    """A sentence for each impact speed (m/s) at which some row's elastic peak overlap
    exceeds HERTZ_OVERLAP_LIMIT times the grain radius r (m): there the contact times,
    overlaps (and a restitution simulated at that speed) lie outside Hertz's law."""
    for q, v in enumerate(speeds):
        worst = max(rows, key=lambda row: row.max_overlaps[q])
        ratio = worst.max_overlaps[q] / r
        if ratio > HERTZ_OVERLAP_LIMIT:
            sim = " and the simulated restitution" if q == 0 and worst.e_sim is not None else ""
            yield (f"at {v:g} m/s the elastic peak overlap is {ratio:.3g} times the grain radius "
                   f"({worst.name}): Hertz's law (Eqs. 4, 9-11) assumes an overlap small against "
                   f"the radius (refdem flags above {HERTZ_OVERLAP_LIMIT:g} r), so the contact "
                   f"times and overlaps at {v:g} m/s{sim} are outside the model's range")
