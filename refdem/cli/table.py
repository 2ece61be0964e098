"""``refdem table``: the contact table of the paper's Table 1 materials.

The numbers come from :func:`refdem.run.contact_table.contact_table`; this
module only lays them out: for each kind of contact the Hertz constant, the
damping coefficient, the restitution (closed form and simulated by
:func:`refdem.binary_impact`), the contact time, the peak overlap and the time
step of the default rule; then the side-wall stiffness versus cavity radius
(the paper's Figs. 2-3).
"""

from __future__ import annotations

import argparse
import sys

from refdem import __version__
from refdem.run.contact_table import RADII, SPEEDS, ContactTable
from refdem.run.contact_table import contact_table as compute_contact_table

HELP = "contact constants, restitution and time step of Table 1"

DESCRIPTION = """\
The contact physics of the paper's Table 1 materials: for each kind of contact
(particle-particle, particle-flat wall, particle-cylinder of R = 0.03 m) the
Hertz constant K, the effective mass, the damping coefficient c_n, the alpha
that sets the restitution, the restitution in closed form and simulated by a
binary impact (at the first speed), and the elastic contact time and peak
overlap at each impact speed; the time step of the default rule; then the
side-wall stiffness versus cavity radius (the paper's Figs. 2-3)."""


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``table`` to the subparsers ``sub``."""
    p = sub.add_parser("table", help=HELP, description=DESCRIPTION)
    p.add_argument("--speeds", type=float, nargs="+", default=list(SPEEDS), metavar="V",
                   help="impact speeds in m/s for the contact time columns; the first is that of "
                        f"the simulated restitution (default: {' '.join(map(str, SPEEDS))})")
    p.add_argument("--radii", type=float, nargs="+", default=list(RADII), metavar="R",
                   help="cavity radii in m for the side-wall stiffness table; the smallest sets "
                        f"the time step (default: {' '.join(f'{r:g}' for r in RADII)})")
    p.add_argument("--no-attraction", action="store_true",
                   help="clamp the normal force at zero (changes the alpha -> e map)")
    p.add_argument("--damping-mass", choices=["reduced", "particle"], default="reduced",
                   help="mass in c_n = alpha sqrt(m K): reduced m_eff (default) or Tsuji's particle mass")
    p.add_argument("--no-simulate", action="store_true", help="skip the binary impact column")
    return p


def format_contact_table(table: ContactTable) -> str:
    """The text of ``refdem table`` for a :class:`refdem.run.contact_table.ContactTable`."""
    particle = table.particle
    speeds = table.speeds
    lines = []
    out = lines.append
    out(f"refdem {__version__}: contact physics of the paper's Table 1 materials")
    out(f"particle: d = {particle.diameter:g} m, rho = {particle.material.density:g} kg/m^3, "
        f"m = {particle.mass:.5g} kg, I = {particle.moment_of_inertia:.5g} kg m^2")
    out(f"conventions: no_attraction = {table.no_attraction}, damping mass = "
        f"{table.damping_mass!r} (c_n = alpha sqrt(m K) delta^1/4)")
    out("")
    head = (f"{'contact':<26}{'K (N/m^1.5)':>13}{'m_eff (kg)':>12}{'c_n':>11}{'alpha_eff':>10}"
            f"{'e exact':>9}{'e sim':>9}")
    for v in speeds:
        head += f"{'t_c@' + format(v, 'g'):>11}{'dmax@' + format(v, 'g'):>11}"
    out(head)
    for row in table.rows:
        line = (f"{row.name:<26}{row.stiffness:>13.4g}{row.m_eff:>12.4g}{row.c_n:>11.4g}"
                f"{row.alpha_eff:>10.4f}{row.e_exact:>9.5f}")
        line += f"{row.e_sim:>9.5f}" if row.e_sim is not None else f"{'-':>9}"
        for t_c, dmax in zip(row.contact_times, row.max_overlaps):
            line += f"{t_c:>11.4g}{dmax:>11.4g}"
        out(line)
    out("")
    out(f"t_c: elastic Hertz contact time (s) at the impact speed given (m/s); dmax: its peak "
        f"overlap (m); e sim: binary_impact at {speeds[0]:g} m/s")
    out(f"time step rule: dt = t_c(v = {table.impact_speed:g} m/s)/{table.steps_per_contact} "
        f"of the shortest contact = {table.dt:.4g} s")
    for note in table.notes:
        out(f"note: {note}")
    out("")
    out(f"side-wall stiffness versus cavity radius (paper Figs. 2-3), r = {particle.radius:g} m:")
    out(f"{'R (m)':>8}{'zeta (m^1/2)':>15}{'K_cyl (N/m^1.5)':>17}{'K_cyl/K_flat':>14}")
    for w in table.wall_rows:
        out(f"{w.radius:>8.4g}{w.zeta:>15.6g}{w.stiffness:>17.6g}{w.factor:>14.6f}")
    flat = table.flat_wall
    out(f"{'flat':>8}{flat.zeta:>15.6g}{flat.stiffness:>17.6g}{flat.factor:>14.6f}")
    return "\n".join(lines)


def contact_table(speeds=SPEEDS, radii=RADII, no_attraction=False, damping_mass="reduced",
                  simulate=True) -> str:
    """The text of ``refdem table``: :func:`refdem.run.contact_table.contact_table`, formatted."""
    return format_contact_table(compute_contact_table(
        speeds=speeds, radii=radii, no_attraction=no_attraction, damping_mass=damping_mass,
        simulate=simulate))


def cmd_table(args) -> int:
    try:
        text = contact_table(speeds=tuple(args.speeds), radii=tuple(args.radii),
                             no_attraction=args.no_attraction, damping_mass=args.damping_mass,
                             simulate=not args.no_simulate)
    except ValueError as exc:
        print(f"refdem table: error: {exc}", file=sys.stderr)
        return 2
    print(text)
    return 0
