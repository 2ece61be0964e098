"""LAMMPS input for a refdem scene: the same grains, walls and parameters in LAMMPS.

refdem writes the LAMMPS input for a refdem :class:`~refdem.model.params.DamperConfig`
itself, so that the peer comparison (``refdem bench lammps``, the test
``tests/test_lammps.py``) runs both codes with exactly the same numbers.
Target: LAMMPS's GRANULAR package, ``pair_style granular`` and ``fix
wall/gran/region granular``, as in the Debian 12 package ``lammps``
(LAMMPS 29 Sep 2021 - Update 2; binary ``lmp``). Every function here is a
pure function of its arguments except :func:`run_lammps` and
:func:`export`.

Scene
-----
The like-for-like scene is refdem's ``numerics.model = "prescribed"``: the
cavity follows x = a cos(wt) (or a sin(wt)) exactly. The paper's reduced
and full models couple the grains to the primary system (Eqs. 2-3); LAMMPS
has no such one-degree-of-freedom wall, so a coupled configuration is
refused (:func:`check_exportable`) and the CLI switches it to the prescribed
model with a note. Frame as refdem's: x excitation, y vertical (gravity
-y), cavity axis along y, floor at y = 0, lid at y = H. System s of a batch
sits at z = s * spacing (spacing = 2R + 10r, refdem's Verlet-list group
spacing), each with its own frequency, regions and wall fixes. Grains start
from refdem's settled packing (:func:`prescribed_initial_state`: the state
of ``refdem.run.simulate.simulate_batch`` at t = 0, bed at rest, cavity at
x = u(0)).

Parameter mapping (refdem -> LAMMPS)
------------------------------------
Hertz (paper Eqs. 4, 9-11). refdem: f = K delta^(3/2), K in N/m^1.5 (Table 1
gives K directly). LAMMPS ``hertz k_n``: f = k_n a delta with
a = sqrt(R_eff delta), i.e. f = k_n sqrt(R_eff) delta^(3/2), k_n in Pa.
So k_n = K / sqrt(R_eff) (:func:`hertz_kn`) with LAMMPS's own R_eff of each
contact:

* particle-particle: R_eff = r r/(r + r) = r/2;
* floor and lid (region faces of zero curvature): R_eff = r;
* cylinder side (``region cylinder ... side in``): LAMMPS gives the
  interior curved face a contact radius of -2R (a concave sphere of twice
  the cylinder radius, the mean of the curvatures 1/R and 0), so
  R_eff = r (-2R)/(r - 2R) = 2rR/(2R - r) (:func:`lammps_side_reff`).
  refdem uses the exact elliptical Hertz constant K_cyl = K zeta(R)/zeta_flat
  (Eq. 11, refdem.model.contact.hertz). ``side_wall="match"`` (default) sets the
  side wall's k_n = K_cyl / sqrt(2rR/(2R - r)), so that LAMMPS's side-wall
  Hertz constant equals refdem's exactly (a separate wall fix for the side);
  ``side_wall="native"`` uses the flat-wall k_n and LAMMPS's curvature, whose
  constant is K sqrt(2R/(2R - r)): 1.02598 K at R = 0.03 m, r = 0.003 m,
  against refdem's exact 1.02693 K (-0.09 %).

Damping (Tsuji). refdem: c_n = alpha sqrt(m K) delta^(1/4) with m the
damping mass of ``contacts.damping_mass`` ("reduced": m_eff = m/2 for two
grains, m for a wall). LAMMPS ``damping tsuji``: Fdamp = eta sqrt(m_eff k_n a)
v_n = eta sqrt(m_eff K) delta^(1/4) v_n, always with the reduced mass, and
the number given in the normal model's eta_n slot is read as a restitution
e and turned into eta by the polynomial fit
eta = 1.2728 - 4.2783 e + ... + 4.8218 e^6 (refdem.model.contact.damping.
lammps_tsuji_alpha). That polynomial approximates the exact alpha(e) divided
by sqrt(2) (Tsuji's particle-mass convention), so the "e" LAMMPS is given is
*not* the restitution it produces. The export therefore computes
alpha_L = alpha sqrt(m_damp/m_eff) (= alpha for the reduced convention,
alpha sqrt 2 for particle-particle in the "particle" convention) and gives
LAMMPS e_in = the root of polynomial(e_in) = alpha_L in [0, 1]
(:func:`tsuji_input`); the realised restitution is then refdem's
restitution_from_alpha(alpha_eff). Table 1's alpha = 0.077 gives
e_in = 0.85867 and a realised e = 0.8974 (checked by binary impacts in
tests/test_lammps.py). Measured with this LAMMPS version: ``damping tsuji``
with e = 0.5 gives a restitution of 0.616, refdem's e for alpha =
polynomial(0.5) = 0.3407, not 0.5. alpha = 0 exports ``damping velocity``
with eta_n = 0 (the polynomial does not reach 0). Attraction at the end of
a contact: both codes allow it by default (Eq. 4 literally);
``contacts.no_attraction=True`` exports LAMMPS's ``limit_damping``.

Friction (Eq. 5). refdem: Coulomb sliding, f_t = -mu f_n v_t/max(|v_t|, s),
regularised below a slip speed s (default s = b mu f_n dt/m_t per contact, b the
ramp factor contacts.slip_ramp_factor, 4 by default;
m_t = (2/7) m_eff, refdem.model.contact.laws.stable_slip_speed), no tangential
spring. LAMMPS needs a tangential model; the closest is ``tangential
linear_nohistory x_gamma,t mu``: f_t = -min(mu |f_n|, c_t |v_t|) v_t/|v_t|
with c_t = x_gamma,t eta sqrt(m_eff k_n a), i.e. the same regularised
Coulomb law with slip speed mu |f_n|/c_t, and no spring. c_t grows as
delta^(1/4) while refdem's m_t/(b dt) is constant, so they agree at one
overlap delta_ref: x_gamma,t is chosen (:func:`tangential_x_gamma`) so that
c_t = m_t/(b dt) there (b = ContactModel.slip_ramp_factor). Default delta_ref
(``friction_reference="weight"``): the static overlap (m g/K)^(2/3) of a
contact carrying one grain's weight, because in a resting or slowly driven
bed the regularisation decides how far a grain lags behind the wall that
carries it (lag speed = force/c_t). Measured on the q32 scene (32 grains,
first 22 ms of shaking from rest; refdem.studies.lammps.friction_reference_check
prints these): with delta_ref at the impact overlap instead (``"impact"``,
140 times larger, so c_t 3.5 times weaker at rest) LAMMPS's kinetic energy
trailed refdem's by 14.7 % after 2 ms (up to 10.5 % from 4 ms on); with
"weight" it is 4.0 % above at 2 ms and within 1.4 % from 4 to 22 ms (with
mu = 0: 0.01 % at 2 ms, within 0.64 % from 4 to 22 ms, where the chaotic
grain trajectories have drifted apart).
The price: c_t dt/m_t = 1/b at delta_ref (0.25 at the default b = 4) grows as
(delta/delta_ref)^(1/4), reaching 1 (a one-step stop) at b^4 delta_ref (256
delta_ref at b = 4: an impact at about 2 m/s) and the explicit limit 2 at
(2b)^4 delta_ref (4096 delta_ref, far beyond the damper's impacts; at the
factor 2 used until 2026-12-24 these were 16 and 256 delta_ref); beyond it the viscous branch
alternates in sign, bounded by mu |f_n|, only while such a contact sticks.
Sliding faster than the slip speeds (about 1e-4 m/s) is pure Coulomb in
both codes. With a fixed ``contacts.slip_speed`` s,
c_t = mu K delta_ref^(3/2)/s at delta_ref. Other differences: LAMMPS's
Coulomb limit uses |f_n| (also while the force is attractive), refdem
max(f_n, 0); LAMMPS evaluates velocity-dependent forces at the half-step
velocity of its velocity Verlet, refdem at the predicted full-step velocity
(both second order for the conservative part; the damping error is
O(dt), 8e-5 in e at 500 steps per contact, tests/test_lammps.py).

Rolling and twisting resistance: none in either (LAMMPS's default).
Gravity: ``fix gravity g vector 0 -1 0``. Integrator: ``fix nve/sphere``
(velocity Verlet with rotation; I = (2/5) m r^2 as refdem). Neighbours:
``neighbor (skin d) bin``, ``neigh_modify delay 0 every 1 check yes``, the
same skin as refdem's Verlet list. Moving walls: each system's side and cap
regions ``move v_ux NULL NULL`` with ``variable ux equal a*cos(w*time)``;
LAMMPS takes the wall velocity from the change of displacement over a step
(a backward difference, lagging refdem's exact du/dt by dt/2, a phase of
w dt/2 = 3e-5 rad at 8 Hz). Masses: ``atom_style sphere`` with diameter d
and density rho, m = (pi/6) d^3 rho as refdem.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from refdem.model._validate import check_choice, check_int, check_range
from refdem.model.contact.damping import LAMMPS_TSUJI_COEFFS, lammps_tsuji_alpha
from refdem.model.contact.laws import FRICTION_RAMP_FACTOR, ROLLING_SPHERE_MASS_FACTOR
from refdem.model.contact.timestep import max_overlap_elastic
from refdem.model.impact import IncompleteImpactError, impact_summary
from refdem.run.files import atomic_write_text

#: LAMMPS executables looked for, in order (Debian: lmp; CMake builds: lmp, lmp_serial, lmp_mpi).
LAMMPS_BINARIES = ("lmp", "lmp_serial", "lmp_mpi")
#: Environment variable naming the LAMMPS executable to use.
LAMMPS_ENV = "REFDEM_LAMMPS"
#: Side-wall conventions of :func:`mapping`.
SIDE_WALL_MODES = ("match", "native")
#: Overlaps at which the friction regularisations can be matched (reference_overlap).
FRICTION_REFERENCES = ("weight", "impact")


# ---------------------------------------------------------------------------
# Parameter conversions (pure)
# ---------------------------------------------------------------------------

def hertz_kn(K, r_eff):
    """LAMMPS ``hertz`` k_n (Pa) giving the Hertz constant K (N/m^1.5): k_n = K / sqrt(R_eff).

    LAMMPS: f = k_n sqrt(R_eff delta) delta; refdem: f = K delta^(3/2). R_eff in m.
    Raises ValueError unless K > 0 and r_eff > 0.
    """
    K = check_range("K", K, 0.0, lo_open=True, unit="N/m^1.5")
    r_eff = check_range("r_eff", r_eff, 0.0, lo_open=True, unit="m")
    return np.asarray(K, float) / np.sqrt(np.asarray(r_eff, float))


def hertz_constant(k_n, r_eff):
    """Inverse of :func:`hertz_kn`: K = k_n sqrt(R_eff) (N/m^1.5)."""
    return np.asarray(k_n, float) * np.sqrt(np.asarray(r_eff, float))


def lammps_side_reff(r, R):
    """R_eff (m) LAMMPS uses for a sphere of radius r inside ``region cylinder`` of radius R.

    RegCylinder::surface_interior gives the curved face a contact radius of
    -2R, and FixWallGran takes R_eff = r rwall/(r + rwall), so
    R_eff = 2 r R/(2R - r) (> r: a concave wall is softer-curved than a flat one).
    Raises ValueError unless r > 0 and R > r/2 (else R_eff is infinite or negative).
    """
    r = check_range("r", r, 0.0, lo_open=True, unit="m")
    R = check_range("R", R, 0.5 * r, lo_open=True, unit="m")
    return 2.0 * r * R / (2.0 * R - r)


def lammps_side_factor(r, R):
    """K_side/K_flat of LAMMPS's curved side wall at equal k_n: sqrt(2R/(2R - r))."""
    return math.sqrt(lammps_side_reff(r, R) / r)


#: eta of LAMMPS ``damping tsuji`` at e = 0 and e = 1 (the range of the polynomial).
TSUJI_ALPHA_MAX = float(np.polynomial.polynomial.polyval(0.0, LAMMPS_TSUJI_COEFFS))
TSUJI_ALPHA_MIN = float(np.polynomial.polynomial.polyval(1.0, LAMMPS_TSUJI_COEFFS))


def tsuji_input(alpha: float) -> float:
    """The "restitution" e_in to give LAMMPS ``damping tsuji`` so that its eta equals ``alpha``.

    Solves lammps_tsuji_alpha(e_in) = alpha on [0, 1] by bisection (the
    polynomial decreases monotonically there, from 1.2728 to 0.0003; a test
    checks it) to 1e-15. ``alpha`` is the damping constant of
    c_n = alpha sqrt(m_eff K) delta^(1/4) with the reduced mass. Raises
    ValueError outside the polynomial's range.
    """
    alpha = float(alpha)
    if not TSUJI_ALPHA_MIN <= alpha <= TSUJI_ALPHA_MAX:
        raise ValueError(f"alpha = {alpha!r} is out of range: LAMMPS damping tsuji reaches "
                         f"[{TSUJI_ALPHA_MIN:.4g}, {TSUJI_ALPHA_MAX:.5g}]")
    lo, hi = 0.0, 1.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(lammps_tsuji_alpha(mid)) > alpha:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)


def tangential_x_gamma(alpha_l, m_eff, K, dt, mu, delta_ref, slip_speed=None,
                       ramp_factor=FRICTION_RAMP_FACTOR):
    """LAMMPS ``tangential linear_nohistory`` x_gamma,t matching refdem's friction regularisation.

    LAMMPS's tangential damping is c_t = x eta sqrt(m_eff K) delta^(1/4)
    (eta = alpha_l, K the Hertz constant); its Coulomb law slides above the
    slip speed mu |f_n|/c_t. refdem's implicit Coulomb law (slip_speed None)
    has c_t = m_t/(ramp_factor dt), m_t = (2/7) m_eff; a fixed slip speed s
    has c_t = mu f_n/s. x is chosen so that the two c_t agree at the overlap
    ``delta_ref`` (m). Returns 0 when mu = 0 (no friction). Needs alpha_l > 0.
    """
    if mu == 0.0:
        return 0.0
    if not alpha_l > 0.0:
        raise ValueError(f"alpha = {alpha_l!r} is out of range: must be > 0 for friction "
                         f"(mu = {mu!r}) to be exported: LAMMPS scales its tangential damping "
                         "with the normal damping coefficient")
    if slip_speed is None:
        c_t = ROLLING_SPHERE_MASS_FACTOR * m_eff / (ramp_factor * dt)
    else:
        c_t = mu * K * delta_ref ** 1.5 / slip_speed
    return float(c_t / (alpha_l * math.sqrt(m_eff * K) * delta_ref ** 0.25))


@dataclass(frozen=True)
class ContactMap:
    """One kind of contact as LAMMPS sees it (the row of the mapping table).

    K: refdem's Hertz constant (N/m^1.5); r_eff: LAMMPS's R_eff (m); k_n:
    LAMMPS hertz k_n (Pa); K_lammps = k_n sqrt(r_eff); m_eff (kg); alpha:
    refdem's alpha; alpha_lammps: the eta LAMMPS must use (reduced mass);
    e_input: what goes into LAMMPS's eta_n slot (None: damping velocity 0);
    mu; x_gamma_t: tangential linear_nohistory x_gamma,t; delta_ref (m): the
    overlap at which its tangential damping equals refdem's.
    """

    name: str
    K: float
    r_eff: float
    k_n: float
    K_lammps: float
    m_eff: float
    alpha: float
    alpha_lammps: float
    e_input: float | None
    mu: float
    x_gamma_t: float
    delta_ref: float

    def normal_words(self, no_attraction: bool) -> str:
        """The words after ``pair_coeff * *`` or ``wall/gran/region granular``."""
        if self.e_input is None:
            damping = "damping velocity"
            eta = 0.0
        else:
            damping = "damping tsuji"
            eta = self.e_input
        words = (f"hertz {_num(self.k_n)} {_num(eta)} tangential linear_nohistory "
                 f"{_num(self.x_gamma_t)} {_num(self.mu)} {damping}")
        return words + (" limit_damping" if no_attraction else "")


@dataclass(frozen=True)
class LammpsMapping:
    """Every number of a refdem scene that goes into the LAMMPS input (:func:`mapping`)."""

    particle_particle: ContactMap
    floor_lid: ContactMap
    side: ContactMap
    side_wall: str
    refdem_side_factor: float
    lammps_side_factor: float
    no_attraction: bool
    radius: float
    diameter: float
    density: float
    mass: float
    dt: float
    gravity: float
    skin: float
    cavity_radius: float
    height: float
    spacing: float
    friction_reference: str

    def to_dict(self) -> dict:
        return asdict(self)


def _alpha_and_input(alpha, m_damp, m_eff):
    """(alpha for LAMMPS's reduced-mass convention, its e_in or None for alpha = 0)."""
    alpha_l = alpha * math.sqrt(m_damp / m_eff)
    if alpha_l == 0.0:
        return 0.0, None
    return alpha_l, tsuji_input(alpha_l)


def check_exportable(config) -> None:
    """Raise ValueError if the configuration cannot be run like for like by LAMMPS."""
    if config.numerics.model != "prescribed":
        raise ValueError(
            f"Numerics.model = {config.numerics.model!r} is not allowed here: the LAMMPS export "
            "is of the prescribed cavity motion x = a cos(wt) (model 'prescribed'); the reduced "
            "and full models couple the grains to the primary system, which LAMMPS lacks")
    if config.numerics.integrator != "velocity_verlet":  # pragma: no cover - only one exists
        raise ValueError("only velocity_verlet has a LAMMPS counterpart (fix nve/sphere)")


def reference_overlap(config, m_eff, K, friction_reference="weight"):
    """Overlap (m) at which LAMMPS's tangential damping is matched to refdem's.

    "weight": the static overlap (m g/K)^(2/3) of a contact carrying one
    grain's weight (the resting bed, where the regularisation decides how
    well a grain sticks; falls back to "impact" without gravity);
    "impact": the elastic peak overlap at numerics.impact_speed.
    """
    if friction_reference not in FRICTION_REFERENCES:
        raise ValueError(f"friction_reference = {friction_reference!r} is not allowed: must be "
                         f"one of {FRICTION_REFERENCES}")
    g = config.numerics.gravity
    if friction_reference == "weight" and g > 0:
        return (config.particle.mass * g / K) ** (2.0 / 3.0)
    return max_overlap_elastic(m_eff, K, config.numerics.impact_speed)


def mapping(config, side_wall: str = "match", friction_reference: str = "weight") -> LammpsMapping:
    """The LAMMPS numbers of a DamperConfig (see the module docstring for each rule).

    ``side_wall``: "match" (LAMMPS's side-wall Hertz constant made equal to
    refdem's, default) or "native" (flat-wall k_n with LAMMPS's -2R
    curvature). ``friction_reference``: the overlap at which the friction
    regularisations are matched (:func:`reference_overlap`). Pure.
    """
    if side_wall not in SIDE_WALL_MODES:
        raise ValueError(f"side_wall = {side_wall!r} is not allowed: must be one of {SIDE_WALL_MODES}")
    p = config.particle
    cm = config.contacts
    r, m = p.radius, p.mass
    R = config.cavities.radius
    dt = config.time_step()
    m_pp_damp, m_pw_damp = cm.damping_masses(p)

    def contact(name, params, K, r_eff, m_eff, m_damp, k_n=None):
        alpha_l, e_in = _alpha_and_input(params.alpha, m_damp, m_eff)
        k_n = float(hertz_kn(K, r_eff)) if k_n is None else k_n
        K_l = float(hertz_constant(k_n, r_eff))
        delta_ref = reference_overlap(config, m_eff, K_l, friction_reference)
        x = tangential_x_gamma(alpha_l, m_eff, K_l, dt, params.friction, delta_ref, cm.slip_speed,
                               cm.slip_ramp_factor)
        return ContactMap(name, float(K), r_eff, k_n, K_l, m_eff, params.alpha, alpha_l, e_in,
                          params.friction, x, delta_ref)

    pp = contact("particle-particle", cm.particle_particle, cm.particle_particle.stiffness,
                 0.5 * r, 0.5 * m, m_pp_damp)
    flat = contact("floor and lid", cm.particle_wall, cm.particle_wall.stiffness, r, m, m_pw_damp)
    K_side = cm.wall_stiffness(p, R)
    r_side = lammps_side_reff(r, R)
    side = contact("cylinder side", cm.particle_wall, K_side, r_side, m, m_pw_damp,
                   k_n=None if side_wall == "match" else flat.k_n)
    return LammpsMapping(
        particle_particle=pp, floor_lid=flat, side=side, side_wall=side_wall,
        refdem_side_factor=K_side / cm.particle_wall.stiffness,
        lammps_side_factor=lammps_side_factor(r, R),
        no_attraction=cm.no_attraction, radius=r, diameter=p.diameter,
        density=p.material.density, mass=m, dt=dt, gravity=config.numerics.gravity,
        skin=config.numerics.skin * p.diameter, cavity_radius=R, height=config.cavities.height,
        spacing=2.0 * R + 10.0 * r, friction_reference=friction_reference,
    )


def mapping_table(mp: LammpsMapping) -> str:
    """The mapping as a Markdown table (one row per kind of contact)."""
    head = ("| contact | K refdem (N/m^1.5) | LAMMPS R_eff (m) | LAMMPS k_n (Pa) | K LAMMPS "
            "| m_eff (kg) | alpha refdem | eta LAMMPS | e given to tsuji | mu | x_gamma,t "
            "| delta_ref (m) |")
    lines = [head, "|" + "---|" * 12]
    for c in (mp.particle_particle, mp.floor_lid, mp.side):
        e_in = "velocity 0" if c.e_input is None else f"{c.e_input:.6f}"
        lines.append(f"| {c.name} | {c.K:.6g} | {c.r_eff:.6g} | {c.k_n:.6g} | {c.K_lammps:.6g} "
                     f"| {c.m_eff:.5g} | {c.alpha:g} | {c.alpha_lammps:.6g} | {e_in} | {c.mu:g} "
                     f"| {c.x_gamma_t:.4g} | {c.delta_ref:.3g} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Scene files (pure text)
# ---------------------------------------------------------------------------

def _num(x) -> str:
    """A float as LAMMPS reads it back exactly (17 significant digits)."""
    return f"{float(x):.17g}"


def prescribed_initial_state(configs, progress=None):
    """The state of the prescribed model at t = 0: settled beds at rest, cavity at x = u(0).

    As refdem.run.simulate.simulate_batch sets it up (refdem.run.simulate.prescribed_start:
    particles shifted by u(0) with their cavity). Returns (state, scene).
    """
    from refdem.run.simulate import initial_state, prescribed_start
    from refdem.model.scene import scene_from_configs
    for c in configs:
        check_exportable(c)
    scene = scene_from_configs(configs, configs[0].time_step())
    state = initial_state(configs, scene, progress=progress)
    return prescribed_start(state, scene), scene


def box_bounds(mp: LammpsMapping, n_systems: int, amplitude: float) -> tuple:
    """((xlo, xhi), (ylo, yhi), (zlo, zhi)) of a batch: every cavity, its motion and a margin."""
    margin = 2.0 * mp.diameter
    R = mp.cavity_radius
    xr = R + amplitude + margin
    return ((-xr, xr), (-margin, mp.height + margin),
            (-R - margin, (n_systems - 1) * mp.spacing + R + margin))


def data_file(state, mp: LammpsMapping, amplitude: float, title: str = "refdem scene") -> str:
    """LAMMPS data file (atom_style sphere) of a refdem State: system s shifted to z = s spacing.

    Atoms: id type diameter density x y z; Velocities: id vx vy vz wx wy wz.
    Atom ids are 1 + the refdem particle index, so system s holds a
    contiguous id range.
    """
    S = state.n_systems
    (xlo, xhi), (ylo, yhi), (zlo, zhi) = box_bounds(mp, S, amplitude)
    pos = state.pos.copy()
    pos[:, 2] += state.system * mp.spacing
    n = len(pos)
    out = [f"LAMMPS data file: {title} (written by refdem.interop.lammps)", "",
           f"{n} atoms", "1 atom types", "",
           f"{_num(xlo)} {_num(xhi)} xlo xhi", f"{_num(ylo)} {_num(yhi)} ylo yhi",
           f"{_num(zlo)} {_num(zhi)} zlo zhi", "", "Atoms # sphere", ""]
    d, rho = _num(mp.diameter), _num(mp.density)
    for i in range(n):
        out.append(f"{i + 1} 1 {d} {rho} {_num(pos[i, 0])} {_num(pos[i, 1])} {_num(pos[i, 2])}")
    out += ["", "Velocities", ""]
    for i in range(n):
        v, w = state.vel[i], state.omega[i]
        out.append(f"{i + 1} {_num(v[0])} {_num(v[1])} {_num(v[2])} "
                   f"{_num(w[0])} {_num(w[1])} {_num(w[2])}")
    return "\n".join(out) + "\n"


def wall_lines(index: int, mp: LammpsMapping, z: float, amplitude: float, omega: float,
               phase: str = "cos", group: str = "all", moving: bool = True) -> list[str]:
    """Variable, regions and wall fixes of one cavity (system ``index``, axis at x = u(t), z).

    The side (``open 1 open 2``: caps removed) and the floor and lid
    (``open 3``: side removed) are separate regions so that each gets its own
    k_n (the side's matched to refdem's exact Eq. 11 constant).
    """
    R, H = mp.cavity_radius, mp.height
    s = index
    lines = []
    move = ""
    if moving:
        trig = "cos" if phase == "cos" else "sin"
        lines.append(f"variable ux{s} equal {_num(amplitude)}*{trig}({_num(omega)}*time)")
        move = f" move v_ux{s} NULL NULL"
    lines += [
        f"region side{s} cylinder y 0 {_num(z)} {_num(R)} 0 {_num(H)} side in open 1 open 2"
        f"{move} units box",
        f"region caps{s} cylinder y 0 {_num(z)} {_num(R)} 0 {_num(H)} side in open 3"
        f"{move} units box",
        f"fix side{s} {group} wall/gran/region granular "
        f"{mp.side.normal_words(mp.no_attraction)} region side{s}",
        f"fix caps{s} {group} wall/gran/region granular "
        f"{mp.floor_lid.normal_words(mp.no_attraction)} region caps{s}",
    ]
    return lines


def header_lines(mp: LammpsMapping, data_path: str) -> list[str]:
    """Units, atoms, pair style, neighbour list, integrator and gravity (common to every script)."""
    return [
        "units si",
        "atom_style sphere",
        "atom_modify map array",
        "boundary f f f",
        "newton on",
        "comm_modify vel yes",
        f"read_data {data_path}",
        "pair_style granular",
        f"pair_coeff * * {mp.particle_particle.normal_words(mp.no_attraction)}",
        f"neighbor {_num(mp.skin)} bin",
        "neigh_modify delay 0 every 1 check yes",
        f"timestep {_num(mp.dt)}",
        "fix integrate all nve/sphere",
    ] + ([f"fix gravity all gravity {_num(mp.gravity)} vector 0 -1 0"] if mp.gravity > 0 else [])


def input_script(configs, state, mp: LammpsMapping, data_path: str = "data.refdem",
                 steps: int = 0, thermo_every: int | None = None) -> str:
    """The LAMMPS input of a batch of prescribed-model systems (one cavity each).

    ``state`` is the refdem State the data file was written from (for the
    atom id range of each system); ``steps`` > 0 appends ``run steps``.
    Thermo prints step, time, atoms, kinetic energy and the number of
    particle-particle contacts (compute contact/atom, summed: twice the pairs).
    """
    for c in configs:
        check_exportable(c)
    S = len(configs)
    if state.n_systems != S:
        raise ValueError(f"the state holds {state.n_systems} systems, the configs {S}")
    cfg0 = configs[0]
    lines = [f"# refdem {_version()}: LAMMPS input of {S} system(s), "
             f"{cfg0.particles_per_cavity} grains each, prescribed cavity motion x = a "
             f"{cfg0.excitation.phase}(w t)",
             "# parameter mapping: refdem/interop/lammps.py docstring and docs/performance.md",
             *[f"# system {s}: f = {c.excitation.frequency:.12g} Hz, a = {c.excitation.amplitude:g} m, "
               f"z = {s * mp.spacing:.6g} m" for s, c in enumerate(configs)],
             *header_lines(mp, data_path)]
    ids = np.arange(1, state.n_particles + 1)
    for s, c in enumerate(configs):
        mine = ids[state.system == s]
        lo, hi = int(mine.min()), int(mine.max())
        if hi - lo + 1 != len(mine):
            raise ValueError(f"system {s}: its particles are not a contiguous id range")
        group = f"sys{s}" if S > 1 else "all"
        if S > 1:
            lines.append(f"group sys{s} id {lo}:{hi}")
        lines += wall_lines(s, mp, s * mp.spacing, c.excitation.amplitude,
                            c.excitation.angular_frequency, c.excitation.phase, group)
    lines += [
        "compute contacts all contact/atom",
        "compute n_contacts all reduce sum c_contacts",
        "thermo_style custom step time atoms ke c_n_contacts",
        "thermo_modify norm no lost error flush yes",
        f"thermo {thermo_every or max(steps, 1000)}",
    ]
    if steps > 0:
        lines.append(f"run {steps}")
    return "\n".join(lines) + "\n"


def _version() -> str:
    from refdem import __version__
    return __version__


def export(configs, directory, state=None, *, steps: int = 0, side_wall: str = "match",
           friction_reference: str = "weight", progress=None) -> dict:
    """Write ``in.refdem``, ``data.refdem`` and ``mapping.md`` for a batch of configs.

    ``state`` defaults to :func:`prescribed_initial_state` (settles the beds
    once, cached). Returns {"input": path, "data": path, "mapping": path,
    "mapping_dict": the LammpsMapping as a dict}.
    """
    steps = check_int("steps", steps, lo=0)
    configs = list(configs)
    for c in configs:
        check_exportable(c)
    if state is None:
        state, _ = prescribed_initial_state(configs, progress=progress)
    mp = mapping(configs[0], side_wall, friction_reference)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    amp = max(c.excitation.amplitude for c in configs)
    data = directory / "data.refdem"
    atomic_write_text(data, data_file(state, mp, amp))
    script = directory / "in.refdem"
    atomic_write_text(script, input_script(configs, state, mp, data.name, steps=steps))
    table = directory / "mapping.md"
    atomic_write_text(table, mapping_table(mp) + "\n")
    return {"input": script, "data": data, "mapping": table, "mapping_dict": mp.to_dict()}


# ---------------------------------------------------------------------------
# Binary impacts in LAMMPS (the mapping's check)
# ---------------------------------------------------------------------------

IMPACT_KINDS = ("pair", "floor", "side")


def impact_script(mp: LammpsMapping, kind: str, speed: float, dt: float, n_steps: int,
                  gap: float = 1e-6) -> str:
    """LAMMPS input of one normal impact at ``speed`` (m/s), no gravity, walls at rest.

    ``kind``: "pair" (two grains head-on along x, each at speed/2), "floor"
    (a grain falling on the floor of the cavity's cap region) or "side" (a
    grain moving radially, +x, into the cavity's side region at mid-height).
    The contact lines are those of the scene (:meth:`ContactMap.normal_words`,
    :func:`wall_lines`). Thermo prints every step: step, x1, y1, vx1, vy1,
    x2, vx2 (grain 2 only for "pair").
    """
    if kind not in IMPACT_KINDS:
        raise ValueError(f"kind = {kind!r} is not allowed: must be one of {IMPACT_KINDS}")
    check_range("speed", speed, 0.0, lo_open=True, unit="m/s")
    check_range("dt", dt, 0.0, lo_open=True, unit="s")
    n_steps = check_int("n_steps", n_steps, lo=1)
    check_range("gap", gap, 0.0, lo_open=True, unit="m")
    r, d = mp.radius, mp.diameter
    R, H = mp.cavity_radius, mp.height
    m = 2.0 * d
    lines = ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
             "newton on", "comm_modify vel yes",
             f"region box block {_num(-R - m)} {_num(R + m)} {_num(-m)} {_num(H + m)} "
             f"{_num(-R - m)} {_num(R + m)} units box",
             "create_box 1 box"]
    y_mid = 0.5 * H
    if kind == "pair":
        atoms = [(-r - 0.5 * gap, y_mid, 0.0, 0.5 * speed, 0.0),
                 (r + 0.5 * gap, y_mid, 0.0, -0.5 * speed, 0.0)]
    elif kind == "floor":
        atoms = [(0.0, r + gap, 0.0, 0.0, -speed)]
    else:
        atoms = [(R - r - gap, y_mid, 0.0, speed, 0.0)]
    for x, y, z, _, _ in atoms:
        lines.append(f"create_atoms 1 single {_num(x)} {_num(y)} {_num(z)} units box")
    lines.append(f"set type 1 diameter {_num(d)}")
    lines.append(f"set type 1 density {_num(mp.density)}")
    for k, (_, _, _, vx, vy) in enumerate(atoms, start=1):
        lines.append(f"velocity all set {_num(vx)} {_num(vy)} 0 units box" if len(atoms) == 1 else
                     f"group g{k} id {k}\nvelocity g{k} set {_num(vx)} {_num(vy)} 0 units box")
    lines += ["pair_style granular",
              f"pair_coeff * * {mp.particle_particle.normal_words(mp.no_attraction)}",
              f"neighbor {_num(mp.skin)} bin", "neigh_modify delay 0 every 1 check yes",
              f"timestep {_num(dt)}", "fix integrate all nve/sphere"]
    if kind != "pair":
        lines += wall_lines(0, mp, 0.0, 0.0, 0.0, moving=False)
    lines += ["variable x1 equal x[1]", "variable y1 equal y[1]",
              "variable vx1 equal vx[1]", "variable vy1 equal vy[1]"]
    if kind == "pair":
        lines += ["variable x2 equal x[2]", "variable vx2 equal vx[2]",
                  "thermo_style custom step v_x1 v_y1 v_vx1 v_vy1 v_x2 v_vx2"]
    else:
        lines += ["thermo_style custom step v_x1 v_y1 v_vx1 v_vy1"]
    lines += ["thermo_modify format float %.17g", "thermo 1", f"run {n_steps}"]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class LammpsImpact:
    """Restitution, contact time (s) and peak overlap (m) of a LAMMPS impact."""

    kind: str
    restitution: float
    contact_time: float
    max_overlap: float
    dt: float


def impact_from_thermo(rows: np.ndarray, kind: str, mp: LammpsMapping, speed: float,
                       dt: float) -> LammpsImpact:
    """Analyse the thermo rows of :func:`impact_script` (columns as it prints them).

    The overlap is r + r - |x2 - x1| (pair), r - y (floor) or |x| + r - R
    (side); the contact time is the time with overlap > 0 (crossings
    interpolated linearly), the restitution the normal rebound speed at the
    last row (free flight) over ``speed``: refdem.model.impact.impact_summary.
    """
    r, R = mp.radius, mp.cavity_radius
    # overlap and its rate (positive approaching) along the line of the impact
    if kind == "pair":
        overlap = 2.0 * r - (rows[:, 5] - rows[:, 1])
        rate = rows[:, 3] - rows[:, 6]
    elif kind == "floor":
        overlap = r - rows[:, 2]
        rate = -rows[:, 4]
    else:                                  # the grain moves along +x into the wall at x = R
        overlap = np.abs(rows[:, 1]) + r - R
        rate = rows[:, 3]
    t = rows[:, 0] * dt
    try:
        s = impact_summary(overlap, rate, t, impact_speed=speed, rebound="last")
    except IncompleteImpactError:
        raise RuntimeError(f"LAMMPS {kind} impact: the contact did not start and end within "
                           "the run") from None
    return LammpsImpact(kind, float(s.restitution), float(s.contact_time), float(s.max_overlap),
                        dt)


# ---------------------------------------------------------------------------
# Running LAMMPS
# ---------------------------------------------------------------------------

def find_lammps(binary: str | None = None) -> str | None:
    """Path of the LAMMPS executable: ``binary``, $REFDEM_LAMMPS, or the first of
    LAMMPS_BINARIES on PATH; None when there is none."""
    for name in ([binary] if binary else []) + [os.environ.get(LAMMPS_ENV)] + list(LAMMPS_BINARIES):
        if name:
            path = shutil.which(name)
            if path:
                return path
    return None


def lammps_environment() -> dict:
    """The environment LAMMPS runs in: one OpenMP thread (serial, one core)."""
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = "1"
    return env


def lammps_info(binary: str) -> dict:
    """Version line and installed packages of a LAMMPS executable (from ``lmp -h``)."""
    out = subprocess.run([binary, "-h"], capture_output=True, text=True, timeout=60,
                         env=lammps_environment()).stdout
    version = next((ln.strip() for ln in out.splitlines() if ln.strip().startswith("Large-scale")),
                   "")
    m = re.search(r"Large-scale Atomic/Molecular Massively Parallel Simulator - (.+)", out)
    packages = []
    if "Installed packages:" in out:
        block = out.split("Installed packages:", 1)[1].split("List of individual", 1)[0]
        packages = block.split()
    styles_ok = all(s in out for s in ("granular", "wall/gran/region", "nve/sphere"))
    return {"binary": binary, "version": m.group(1).strip() if m else version,
            "packages": packages, "granular": "GRANULAR" in packages and styles_ok}


def run_lammps(script: str, workdir, binary: str | None = None, timeout: float = 3600.0,
               files: dict | None = None) -> str:
    """Run LAMMPS on ``script`` (text) in ``workdir`` (one serial process, one thread).

    ``files`` ({name: text}) are written to workdir first. Returns the screen
    output; raises RuntimeError (with the end of the output) if LAMMPS fails.
    """
    binary = find_lammps(binary)
    if binary is None:
        raise RuntimeError("no LAMMPS executable found (apt-get install lammps, or set "
                           f"${LAMMPS_ENV})")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for name, text in (files or {}).items():
        (workdir / name).write_text(text)
    (workdir / "in.lammps").write_text(script)
    proc = subprocess.run([binary, "-in", "in.lammps", "-log", "none", "-nocite"], cwd=workdir,
                          capture_output=True, text=True, timeout=timeout,
                          env=lammps_environment())
    if proc.returncode != 0 or "ERROR" in proc.stdout:
        tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-15:])
        raise RuntimeError(f"LAMMPS failed (exit {proc.returncode}):\n{tail}")
    return proc.stdout


def thermo_rows(output: str) -> np.ndarray:
    """The numeric thermo rows of the last run in LAMMPS screen output, (rows, columns)."""
    blocks = re.split(r"^\s*Step\b.*$", output, flags=re.M)
    if len(blocks) < 2:
        raise RuntimeError("no thermo output in the LAMMPS output")
    rows = []
    for line in blocks[-1].splitlines():
        if line.startswith("Loop time"):
            break
        parts = line.split()
        if not parts:
            continue
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            break
    return np.array(rows)


LOOP_RE = re.compile(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
CPU_RE = re.compile(r"([0-9.]+)% CPU use with (\d+) MPI tasks x (\d+) OpenMP threads")


def loop_times(output: str) -> list[dict]:
    """Every ``Loop time`` line of LAMMPS output: seconds, procs, steps, atoms (and CPU %)."""
    cpus = [float(m.group(1)) for m in CPU_RE.finditer(output)]
    out = []
    for k, m in enumerate(LOOP_RE.finditer(output)):
        out.append({"seconds": float(m.group(1)), "procs": int(m.group(2)),
                    "steps": int(m.group(3)), "atoms": int(m.group(4)),
                    "cpu_percent": cpus[k] if k < len(cpus) else None})
    return out


def lammps_impact(mp: LammpsMapping, kind: str, speed: float, workdir,
                  steps_per_contact: int = 500, binary: str | None = None) -> LammpsImpact:
    """Run one binary impact in LAMMPS (:func:`impact_script`) and analyse it.

    dt = t_c/steps_per_contact (t_c of refdem.model.contact.contact_time for the
    contact's m_eff and LAMMPS's K), 3 t_c simulated. steps_per_contact must
    be >= 10, the resolution refdem.model.impact.binary_impact accepts.
    """
    from refdem.model.contact.timestep import contact_time
    check_choice("kind", kind, set(IMPACT_KINDS))
    speed = check_range("speed", speed, 0.0, lo_open=True, unit="m/s")
    steps_per_contact = check_range("steps_per_contact", steps_per_contact, 10.0)
    c = {"pair": mp.particle_particle, "floor": mp.floor_lid, "side": mp.side}[kind]
    t_c = contact_time(c.m_eff, c.K_lammps, speed)
    dt = t_c / steps_per_contact
    gap = 1e-3 * speed * t_c
    n = int(3 * steps_per_contact)
    out = run_lammps(impact_script(mp, kind, speed, dt, n, gap=gap), Path(workdir) / kind, binary)
    return impact_from_thermo(thermo_rows(out), kind, mp, speed, dt)
