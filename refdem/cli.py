"""The ``refdem`` command.

``refdem run`` is the main job. Until the damper simulator lands it prints the
contact table of the paper's Table 1 materials: for each kind of contact the
Hertz constant, the damping coefficient, the restitution (closed form and
simulated by :func:`refdem.binary_impact`), the contact time, the peak overlap
and the time step of the default rule; then the side-wall stiffness versus
cavity radius (the paper's Figs. 2-3). ``refdem table`` prints the same.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from . import __version__
from .contact import (contact_time, cylinder_stiffness_factor, damping_coefficient,
                      max_overlap_elastic, restitution_from_alpha, time_step, zeta, zeta_flat)
from .contact.timestep import DEFAULT_IMPACT_SPEED, DEFAULT_STEPS_PER_CONTACT
from .impact import binary_impact
from .presets import table1_contact_model, table1_particle


def contact_table(speeds=(0.1, 1.0), radii=(0.02, 0.025, 0.03, 0.035, 0.038, 0.04),
                  no_attraction=False, damping_mass="reduced", simulate=True) -> str:
    """The Table 1 contact report as text (see the module docstring)."""
    particle = table1_particle()
    model = table1_contact_model(no_attraction=no_attraction, damping_mass=damping_mass)
    m = particle.mass
    r = particle.radius
    m_pp, m_pw = model.damping_masses(particle)
    lines = []
    out = lines.append
    out(f"refdem {__version__}: contact physics of the paper's Table 1 materials")
    out(f"particle: d = {particle.diameter:g} m, rho = {particle.material.density:g} kg/m^3, "
        f"m = {m:.5g} kg, I = {particle.moment_of_inertia:.5g} kg m^2")
    out(f"conventions: no_attraction = {no_attraction}, damping mass = {damping_mass!r} "
        f"(c_n = alpha sqrt(m K) delta^1/4)")
    out("")
    kinds = [
        ("particle-particle", model.particle_particle.stiffness, 0.5 * m, m_pp,
         model.particle_particle.alpha),
        ("particle-flat wall", model.particle_wall.stiffness, m, m_pw, model.particle_wall.alpha),
        ("particle-cylinder R=0.03", model.wall_stiffness(particle, 0.03), m, m_pw,
         model.particle_wall.alpha),
    ]
    head = (f"{'contact':<26}{'K (N/m^1.5)':>13}{'m_eff (kg)':>12}{'c_n':>11}{'alpha_eff':>10}"
            f"{'e exact':>9}{'e sim':>9}")
    for v in speeds:
        head += f"{'t_c@' + format(v, 'g'):>11}{'dmax@' + format(v, 'g'):>11}"
    out(head)
    for name, K, m_eff, m_damp, alpha in kinds:
        c_n = float(damping_coefficient(alpha, m_damp, K))
        # the law uses c_n = alpha sqrt(m_damp K); the restitution depends on
        # c_n/sqrt(m_eff K), the alpha of the reduced-mass convention
        alpha_eff = c_n / np.sqrt(m_eff * K)
        e = restitution_from_alpha(alpha_eff, no_attraction=no_attraction)
        row = f"{name:<26}{K:>13.4g}{m_eff:>12.4g}{c_n:>11.4g}{alpha_eff:>10.4f}{e:>9.5f}"
        if simulate:
            sim = binary_impact(K, m_eff, alpha_eff, speeds[0], no_attraction=no_attraction)
            row += f"{sim.restitution:>9.5f}"
        else:
            row += f"{'-':>9}"
        for v in speeds:
            row += f"{contact_time(m_eff, K, v):>11.4g}{max_overlap_elastic(m_eff, K, v):>11.4g}"
        out(row)
    dt = min(time_step(0.5 * m, model.particle_particle.stiffness),
             time_step(m, model.wall_stiffness(particle, min(radii))))
    out("")
    out(f"t_c: elastic Hertz contact time (s) at the impact speed given (m/s); dmax: its peak "
        f"overlap (m); e sim: binary_impact at {speeds[0]:g} m/s")
    out(f"time step rule: dt = t_c(v = {DEFAULT_IMPACT_SPEED:g} m/s)/{DEFAULT_STEPS_PER_CONTACT} "
        f"of the shortest contact = {dt:.4g} s")
    out("")
    out("side-wall stiffness versus cavity radius (paper Figs. 2-3), r = 0.003 m:")
    out(f"{'R (m)':>8}{'zeta (m^1/2)':>15}{'K_cyl (N/m^1.5)':>17}{'K_cyl/K_flat':>14}")
    for R in radii:
        out(f"{R:>8.4g}{zeta(r, R):>15.6g}{model.particle_wall.stiffness * cylinder_stiffness_factor(r, R):>17.6g}"
            f"{cylinder_stiffness_factor(r, R):>14.6f}")
    out(f"{'flat':>8}{zeta_flat(r):>15.6g}{model.particle_wall.stiffness:>17.6g}{1.0:>14.6f}")
    return "\n".join(lines)


def _add_table_args(p):
    p.add_argument("--speeds", type=float, nargs="+", default=[0.1, 1.0], metavar="V",
                   help="impact speeds in m/s for the contact time columns (default: 0.1 1.0)")
    p.add_argument("--radii", type=float, nargs="+",
                   default=[0.02, 0.025, 0.03, 0.035, 0.038, 0.04], metavar="R",
                   help="cavity radii in m for the side-wall stiffness table")
    p.add_argument("--no-attraction", action="store_true",
                   help="clamp the normal force at zero (changes the alpha -> e map)")
    p.add_argument("--damping-mass", choices=["reduced", "particle"], default="reduced",
                   help="mass in c_n = alpha sqrt(m K): reduced m_eff (default) or Tsuji's particle mass")
    p.add_argument("--no-simulate", action="store_true", help="skip the binary impact column")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="refdem",
        description="refdem: reference DEM model of a multi-unit particle damper (Saeki 2005).")
    parser.add_argument("--version", action="version", version=f"refdem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in [
        ("run", "the main job; for now prints the Table 1 contact table (as 'table')"),
        ("table", "restitution, contact time and stiffness of the Table 1 materials"),
    ]:
        p = sub.add_parser(name, help=help_text, description=help_text)
        _add_table_args(p)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        if args.command in ("run", "table"):
            print(contact_table(speeds=tuple(args.speeds), radii=tuple(args.radii),
                                no_attraction=args.no_attraction, damping_mass=args.damping_mass,
                                simulate=not args.no_simulate))
    except ValueError as exc:
        print(f"refdem: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
