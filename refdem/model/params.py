"""Frozen, validated parameter dataclasses (SI units, float64).

Every field is checked on construction; a bad value raises a
refdem.model._validate.ParameterError (a ValueError) that names the class
and field, the value and the allowed range, e.g.::

    ParameterError: Particle.diameter = -0.006 is out of range: must be > 0 (m)

and carries them as its attributes ``field``, ``value`` and ``allowed``.

The damper as a whole (primary system, excitation, cavities) is configured in
later modules; this one holds the particle, wall and contact parameters the
contact physics needs.
"""

from __future__ import annotations

import functools
import math
import dataclasses
import typing
from dataclasses import dataclass, field, replace
from typing import NamedTuple

from refdem.model import integrate as _integrate
from refdem.model._validate import ParameterError, check_choice, check_int, check_range
from refdem.model.contact.laws import FRICTION_RAMP_FACTOR
from refdem.model.contact.hertz import (combined_modulus, cylinder_stiffness_factor, hertz_sphere_plane,
                            hertz_sphere_sphere)

#: How the Tsuji damping coefficient c_n = alpha sqrt(m K) picks its mass m.
DAMPING_MASS_CONVENTIONS = ("reduced", "particle")


def _unit(unit: str, **kw):
    """A dataclass field whose metadata gives its unit (:func:`config_units`): an SI unit
    such as "kg" or "N/m^1.5", "1" for a pure number, "text" for a choice among names,
    "bool" for a flag; ``kw`` as for dataclasses.field (e.g. ``default=``)."""
    return field(metadata={"unit": unit}, **kw)


def _field_range(obj, name, lo=None, hi=None, **kw):
    value = getattr(obj, name)
    checked = check_range(f"{type(obj).__name__}.{name}", value, lo, hi, scalar=True, **kw)
    object.__setattr__(obj, name, checked)


@dataclass(frozen=True)
class ParticleMaterial:
    """Material of the grains.

    density (kg/m^3, > 0); youngs_modulus (Pa, > 0) and poisson_ratio (in
    (-1, 0.5]) are optional: the paper gives Hertz constants K directly
    (Table 1), and the moduli are needed only to derive K from Eqs. (9)-(11).
    """

    density: float = _unit("kg/m^3")
    youngs_modulus: float | None = _unit("Pa", default=None)
    poisson_ratio: float | None = _unit("1", default=None)
    name: str = _unit("text", default="")

    def __post_init__(self):
        _field_range(self, "density", 0.0, lo_open=True, unit="kg/m^3")
        if self.youngs_modulus is not None:
            _field_range(self, "youngs_modulus", 0.0, lo_open=True, unit="Pa")
        if self.poisson_ratio is not None:
            _field_range(self, "poisson_ratio", -1.0, 0.5, lo_open=True)
        _check_name(self)


def _check_name(obj):
    if not isinstance(obj.name, str):
        raise ParameterError(f"{type(obj).__name__}.name = {obj.name!r} is not allowed: must be "
                             f"a string (got {type(obj.name).__name__})",
                             field=f"{type(obj).__name__}.name", value=obj.name, allowed="a string")


@dataclass(frozen=True)
class WallMaterial:
    """Material of the cavity walls: youngs_modulus (Pa, > 0; ``math.inf`` = rigid)
    and poisson_ratio (in (-1, 0.5])."""

    youngs_modulus: float = _unit("Pa")
    poisson_ratio: float = _unit("1")
    name: str = _unit("text", default="")

    def __post_init__(self):
        _field_range(self, "youngs_modulus", 0.0, lo_open=True, unit="Pa", allow_inf=True)
        _field_range(self, "poisson_ratio", -1.0, 0.5, lo_open=True)
        _check_name(self)


@dataclass(frozen=True)
class Particle:
    """A spherical grain: diameter (m, > 0) and material.

    Derived: radius r = d/2, mass m = (pi/6) d^3 rho, moment of inertia
    I = (2/5) m r^2 (uniform sphere).
    """

    diameter: float = _unit("m")
    material: ParticleMaterial

    def __post_init__(self):
        _field_range(self, "diameter", 0.0, lo_open=True, unit="m")
        if not isinstance(self.material, ParticleMaterial):
            raise ParameterError(f"Particle.material = {self.material!r} is not allowed: "
                                 "must be a ParticleMaterial", field="Particle.material",
                                 value=self.material, allowed="a ParticleMaterial")

    @property
    def radius(self) -> float:
        """r = d/2 (m)."""
        return 0.5 * self.diameter

    @property
    def mass(self) -> float:
        """m = (pi/6) d^3 rho (kg)."""
        return math.pi / 6.0 * self.diameter ** 3 * self.material.density

    @property
    def moment_of_inertia(self) -> float:
        """I = (2/5) m r^2 (kg m^2)."""
        return 0.4 * self.mass * self.radius ** 2


@dataclass(frozen=True)
class ContactParams:
    """Parameters of one kind of contact (particle-particle or particle-wall).

    stiffness: Hertz constant K of F = K delta^(3/2) (N/m^1.5, > 0); for the
        particle-wall kind, that of a flat wall (Eq. 10): the cylinder's is
        K times cylinder_stiffness_factor(r, R) (Eq. 11).
    alpha: Tsuji damping constant (dimensionless, >= 0) of
        c_n = alpha sqrt(m K) delta^(1/4) (Eq. 4).
    friction: Coulomb coefficient mu (>= 0) of Eq. (5).
    """

    stiffness: float = _unit("N/m^1.5")
    alpha: float = _unit("1")
    friction: float = _unit("1")

    def __post_init__(self):
        _field_range(self, "stiffness", 0.0, lo_open=True, unit="N/m^1.5")
        _field_range(self, "alpha", 0.0)
        _field_range(self, "friction", 0.0)


@dataclass(frozen=True)
class ContactModel:
    """The contact laws of the damper: both kinds of contact and the conventions.

    particle_particle, particle_wall: :class:`ContactParams`.
    no_attraction: clamp the normal force of Eq. (4) at zero (False: Eq. 4
        taken literally, the force may turn attractive at the end of a
        contact). The alpha <-> e map depends on it (refdem.model.contact.damping).
    damping_mass: "reduced" uses m_eff = m_i m_j/(m_i + m_j) in
        c_n = alpha sqrt(m K) (m/2 for two equal grains, m for a wall);
        "particle" uses the particle mass m as Tsuji et al. (1992) did, which
        multiplies the particle-particle damping by sqrt(2).
    cylinder_stiffness: "exact" uses zeta(R) of Eq. (11) for the side wall;
        "flat" uses the flat-wall constant of Eq. (10), as the paper does for
        R > 0.02 m.
    slip_speed: regularisation speed of Coulomb friction (m/s, > 0), or None
        for the implicit Coulomb law, whose slip speed is set per contact and
        step by refdem.model.contact.laws.stable_slip_speed.
    slip_ramp_factor: width of that implicit law's ramp in units of the one-step
        stopping speed mu f_n dt / m_t (> 1; default FRICTION_RAMP_FACTOR). The
        stability analysis behind the default holds for one contact per grain; a
        grain with several sticking contacts can make the friction force
        alternate in sign from step to step (docs/theory.md, "Friction chatter").
        Not used with a fixed ``slip_speed``.
    """

    particle_particle: ContactParams
    particle_wall: ContactParams
    no_attraction: bool = _unit("bool", default=False)
    damping_mass: str = _unit("text", default="reduced")
    cylinder_stiffness: str = _unit("text", default="exact")
    slip_speed: float | None = _unit("m/s", default=None)
    slip_ramp_factor: float = _unit("1", default=FRICTION_RAMP_FACTOR)

    def __post_init__(self):
        for name in ("particle_particle", "particle_wall"):
            if not isinstance(getattr(self, name), ContactParams):
                raise ParameterError(f"ContactModel.{name} = {getattr(self, name)!r} is not "
                                     "allowed: must be a ContactParams",
                                     field=f"ContactModel.{name}", value=getattr(self, name),
                                     allowed="a ContactParams")
        if not isinstance(self.no_attraction, bool):
            raise ParameterError(f"ContactModel.no_attraction = {self.no_attraction!r} is not "
                                 "allowed: must be True or False",
                                 field="ContactModel.no_attraction", value=self.no_attraction,
                                 allowed="True or False")
        check_choice("ContactModel.damping_mass", self.damping_mass, DAMPING_MASS_CONVENTIONS)
        check_choice("ContactModel.cylinder_stiffness", self.cylinder_stiffness, ("exact", "flat"))
        if self.slip_speed is not None:
            _field_range(self, "slip_speed", 0.0, lo_open=True, unit="m/s")
        _field_range(self, "slip_ramp_factor", 1.0, lo_open=True)

    def damping_masses(self, particle: Particle) -> tuple[float, float]:
        """Masses (kg) used in c_n = alpha sqrt(m K): (particle-particle, particle-wall)."""
        m = particle.mass
        return (0.5 * m if self.damping_mass == "reduced" else m), m

    def wall_stiffness(self, particle: Particle, cavity_radius: float) -> float:
        """Hertz constant (N/m^1.5) of the cylindrical side wall of radius R (m).

        particle_wall.stiffness times zeta(r, R)/sqrt(r/8) ("exact", Eq. 11),
        or the flat-wall constant itself ("flat", Eq. 10).
        """
        k_flat = self.particle_wall.stiffness
        if self.cylinder_stiffness == "flat":
            check_range("cavity_radius", cavity_radius, particle.radius, lo_open=True, unit="m")
            return k_flat
        return float(k_flat * _cylinder_factor(float(particle.radius), float(cavity_radius)))

    def with_(self, **changes) -> "ContactModel":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def scaled(self, stiffness_scale: float = 1.0, alpha=None, friction=None,
               **changes) -> "ContactModel":
        """Both contact kinds with every Hertz constant times ``stiffness_scale`` and, if
        given, the same ``alpha`` and ``friction`` (mu); other keywords as :meth:`with_`.

        E.g. ``table1_contact_model().scaled(0.01)`` (soft contacts, K / 100) or
        ``.scaled(alpha=0.0, friction=0.0)`` (elastic, frictionless).
        """
        check_range("ContactModel.scaled stiffness_scale", stiffness_scale, 0.0, lo_open=True)

        def one(c):
            return ContactParams(c.stiffness * stiffness_scale, c.alpha if alpha is None else alpha,
                                 c.friction if friction is None else friction)
        return replace(self, particle_particle=one(self.particle_particle),
                       particle_wall=one(self.particle_wall), **changes)


def contact_params_from_materials(particle: Particle, wall: WallMaterial, alpha: float,
                                  friction: float) -> tuple[ContactParams, ContactParams]:
    """Particle-particle and flat particle-wall ContactParams from elastic moduli.

    K_pp from Eq. (9) (hertz_sphere_sphere with equal radii) and K_pw from
    Eq. (10) (hertz_sphere_plane); needs the particle material's Young's
    modulus and Poisson ratio.
    """
    mat = particle.material
    if mat.youngs_modulus is None or mat.poisson_ratio is None:
        raise ParameterError("ParticleMaterial.youngs_modulus and poisson_ratio are needed to "
                             f"derive Hertz constants; got {mat.youngs_modulus!r} and "
                             f"{mat.poisson_ratio!r}",
                             field="ParticleMaterial", allowed="both given (not None)",
                             value={"youngs_modulus": mat.youngs_modulus,
                                    "poisson_ratio": mat.poisson_ratio},
                             related=("ParticleMaterial.youngs_modulus",
                                      "ParticleMaterial.poisson_ratio"))
    r = particle.radius
    e_pp = combined_modulus(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                            mat.poisson_ratio)
    e_pw = combined_modulus(mat.youngs_modulus, mat.poisson_ratio, wall.youngs_modulus,
                            wall.poisson_ratio)
    pp = ContactParams(float(hertz_sphere_sphere(r, r, e_pp)), alpha, friction)
    pw = ContactParams(float(hertz_sphere_plane(r, e_pw)), alpha, friction)
    return pp, pw




@functools.lru_cache(maxsize=4096)
def _cylinder_factor(r: float, R: float) -> float:
    """cylinder_stiffness_factor(r, R) (Eq. 11 over Eq. 10), solved once per (r, R)
    in a process: the zeta solve is a bisection, and a sweep asks for the same R often."""
    return float(cylinder_stiffness_factor(r, R))


@functools.lru_cache(maxsize=4096)
def _rule_time_step(particle, contacts, radius, numerics) -> float:
    """The default time-step rule of DamperConfig.time_step for the stiffest contact,
    computed once per (particle, contacts, cavity radius, numerics) in a process
    (the configuration's sections are frozen, hashable dataclasses)."""
    from refdem.model.contact.timestep import time_step
    m = particle.mass
    k_side = contacts.wall_stiffness(particle, radius)
    k_wall = max(k_side, contacts.particle_wall.stiffness)
    return float(min(time_step(0.5 * m, contacts.particle_particle.stiffness,
                               numerics.impact_speed, numerics.steps_per_contact),
                     time_step(m, k_wall, numerics.impact_speed, numerics.steps_per_contact)))


# ---------------------------------------------------------------------------
# The damper: primary system, excitation, cavities, filling, numerics
# ---------------------------------------------------------------------------

#: Models of the coupled system (paper Sections 2-3).
MODELS = ("reduced", "full", "prescribed")
#: Phase of the support motion: u = a cos(wt) (Eq. 2) or a sin(wt) (Section 5).
PHASES = ("cos", "sin")
#: Integrators available to the damper simulator.
INTEGRATORS = tuple(_integrate.INTEGRATORS)   # the names of refdem.model.integrate's, one list


@dataclass(frozen=True)
class PrimarySystem:
    """Single-degree-of-freedom primary system of Eq. (2): mass (M, kg, > 0),
    damping (c, N s/m, >= 0) and stiffness (k, N/m, >= 0)."""

    mass: float = _unit("kg")
    damping: float = _unit("N s/m")
    stiffness: float = _unit("N/m")

    def __post_init__(self):
        _field_range(self, "mass", 0.0, lo_open=True, unit="kg")
        _field_range(self, "damping", 0.0, unit="N s/m")
        _field_range(self, "stiffness", 0.0, unit="N/m")

    @property
    def natural_frequency(self) -> float:
        """f_n = sqrt(k/M)/(2 pi) (Hz) of the primary system alone."""
        return math.sqrt(self.stiffness / self.mass) / (2.0 * math.pi)

    @property
    def damping_ratio(self) -> float:
        """c/(2 sqrt(k M)); inf when k = 0."""
        denom = 2.0 * math.sqrt(self.stiffness * self.mass)
        return self.damping / denom if denom > 0 else math.inf


@dataclass(frozen=True)
class Excitation:
    """Harmonic support motion u = a cos(wt) or a sin(wt), w = 2 pi f.

    amplitude a (m, >= 0), frequency f (Hz, > 0), phase "cos" (Eq. 2,
    default) or "sin" (Section 5). In the "prescribed" model the cavity
    itself follows x = a cos(wt) (or sin).
    """

    amplitude: float = _unit("m")
    frequency: float = _unit("Hz")
    phase: str = _unit("text", default="cos")

    def __post_init__(self):
        _field_range(self, "amplitude", 0.0, unit="m")
        _field_range(self, "frequency", 0.0, lo_open=True, unit="Hz")
        check_choice("Excitation.phase", self.phase, PHASES)

    @property
    def angular_frequency(self) -> float:
        """w = 2 pi f (rad/s)."""
        return 2.0 * math.pi * self.frequency


@dataclass(frozen=True)
class Cavities:
    """The vertical cylindrical cavities: count N_U (>= 1), radius R (m, > 0)
    and height H of the lid above the floor (m, > 0; the highest point a
    particle can reach, paper Section 4)."""

    count: int = _unit("1")
    radius: float = _unit("m")
    height: float = _unit("m")

    def __post_init__(self):
        object.__setattr__(self, "count", check_int("Cavities.count", self.count, 1))
        _field_range(self, "radius", 0.0, lo_open=True, unit="m")
        _field_range(self, "height", 0.0, lo_open=True, unit="m")


@dataclass(frozen=True)
class Filling:
    """How many grains: give exactly one of mass_ratio (lambda = total
    particle mass / M, > 0) or per_cavity (grains in each cavity, >= 1).

    From lambda the total count is round(lambda M / m) and each cavity gets
    round(total / N_U) grains, so when the total does not divide evenly the
    realised mass ratio differs slightly; DamperConfig.mass_ratio reports the
    realised value.
    """

    mass_ratio: float | None = _unit("1", default=None)
    per_cavity: int | None = _unit("1", default=None)

    def __post_init__(self):
        if (self.mass_ratio is None) == (self.per_cavity is None):
            raise ParameterError(f"Filling: give exactly one of mass_ratio and per_cavity "
                                 f"(got mass_ratio = {self.mass_ratio!r}, per_cavity = "
                                 f"{self.per_cavity!r})", field="Filling",
                                 value={"mass_ratio": self.mass_ratio,
                                        "per_cavity": self.per_cavity},
                                 allowed="exactly one of mass_ratio and per_cavity",
                                 related=("Filling.mass_ratio", "Filling.per_cavity"))
        if self.mass_ratio is not None:
            _field_range(self, "mass_ratio", 0.0, lo_open=True)
        else:
            object.__setattr__(self, "per_cavity", check_int("Filling.per_cavity", self.per_cavity, 1))


@dataclass(frozen=True)
class Numerics:
    """Time integration settings.

    dt: time step (s, > 0), or None for the rule dt = t_c(impact_speed) /
        steps_per_contact of the stiffest contact (refdem.model.contact.time_step).
    impact_speed: the impact speed (m/s, > 0) the rule assumes.
    steps_per_contact: steps per elastic contact time in the rule (>= 5).
    duration: simulated time after settling (s, > 0), or "auto": run until steady
        (refdem.run.simulate): the run extends in chunks of AUTO_CHUNK s, continuing
        exactly, until the stationarity test (refdem.run.analysis.stationarity) accepts
        its window and the rms's relative standard error is at most rms_target, or
        until max_duration, where it stops and says that it is not steady.
    max_duration: the longest a "auto" run shakes (s, > 0; unused with a number).
    rms_target: the relative standard error of the rms a "auto" run aims at
        (in (0, 1); unused with a number).
    transient: time discarded before the steady-state statistics (s, >= 0
        and < duration; None: the window of the stationarity test,
        refdem.run.analysis.stationarity, see refdem.run.simulate).
    model: "reduced" (one cavity, force times N_U, Eq. 3), "full" (every
        cavity with its own packing, Eq. 2) or "prescribed" (the cavity
        follows x = a cos(wt) exactly).
    integrator: "velocity_verlet" (default), "symplectic_euler", "gear" or
        "rk4" (refdem.model.integrate; docs/performance.md compares them). With
        "gear" the energy ledger reads the forces at Gear's predicted state
        (its only evaluation), so its residual is large (5 % at 50 steps
        per contact) and the 5 % energy guard may stop the run: use it to
        study the integrator, not for validation runs.
    seed: random seed of the filling (int >= 0).
    gravity: g (m/s^2, >= 0), acting along -y.
    skin: Verlet-list skin as a fraction of the particle diameter (> 0).
    record_every: store x and u every this many steps (>= 1).
    """

    dt: float | None = _unit("s", default=None)
    impact_speed: float = _unit("m/s", default=1.0)
    steps_per_contact: float = _unit("1", default=50.0)
    duration: float | str = _unit("s", default=3.0)
    transient: float | None = _unit("s", default=None)
    model: str = _unit("text", default="reduced")
    integrator: str = _unit("text", default="velocity_verlet")
    seed: int = _unit("1", default=0)
    gravity: float = _unit("m/s^2", default=9.81)
    skin: float = _unit("1", default=0.1)
    record_every: int = _unit("1", default=10)
    max_duration: float = _unit("s", default=20.0)
    rms_target: float = _unit("1", default=0.01)

    def __post_init__(self):
        if self.dt is not None:
            _field_range(self, "dt", 0.0, lo_open=True, unit="s")
        _field_range(self, "impact_speed", 0.0, lo_open=True, unit="m/s")
        _field_range(self, "steps_per_contact", 5.0)
        if isinstance(self.duration, str):
            if self.duration != "auto":
                raise ParameterError(f"Numerics.duration = {self.duration!r} is not allowed: "
                                     "must be a number of seconds (> 0) or 'auto'",
                                     field="Numerics.duration", value=self.duration,
                                     allowed="> 0 (s) or 'auto'")
        else:
            _field_range(self, "duration", 0.0, lo_open=True, unit="s")
        _field_range(self, "max_duration", 0.0, lo_open=True, unit="s")
        _field_range(self, "rms_target", 0.0, 1.0, lo_open=True, hi_open=True)
        if self.transient is not None:
            _field_range(self, "transient", 0.0, self.max_time, hi_open=True, unit="s")
        check_choice("Numerics.model", self.model, MODELS)
        check_choice("Numerics.integrator", self.integrator, INTEGRATORS)
        object.__setattr__(self, "seed", check_int("Numerics.seed", self.seed, 0))
        _field_range(self, "gravity", 0.0, unit="m/s^2")
        _field_range(self, "skin", 0.0, 2.0, lo_open=True)
        object.__setattr__(self, "record_every", check_int("Numerics.record_every", self.record_every, 1))

    @property
    def auto(self) -> bool:
        """True when the run is to go on until steady (duration = "auto")."""
        return self.duration == "auto"

    @property
    def max_time(self) -> float:
        """The longest the run shakes (s): duration, or max_duration when it is "auto"."""
        return self.max_duration if self.auto else self.duration


#: The largest support acceleration a (2 pi f)^2 and gravity a configuration may ask for
#: (m/s^2, 10^5 g): the paper's case shakes at 2.7 m/s^2 and the tests trip the overlap
#: guard with a 1 m stroke at 8.3 Hz (2.7e3 m/s^2); 1e300 m would overflow the arithmetic.
MAX_ACCELERATION = 1.0e6

#: Densest packing fraction a random settled bed is assumed to reach when
#: checking that the grains fit under the lid (random close packing ~0.64;
#: a bed in a narrow cylinder is looser, so this is the optimistic bound).
MAX_PACKING_FRACTION = 0.64


@dataclass(frozen=True)
class DamperConfig:
    """The whole multi-unit particle damper (frozen, validated).

    Checks across fields on construction: R > r, H > 2r, and the grains of
    one cavity fit under the lid even at a packing fraction of
    MAX_PACKING_FRACTION (a configuration that cannot exist is refused
    before anything runs).
    """

    primary: PrimarySystem
    excitation: Excitation
    cavities: Cavities
    particle: Particle
    contacts: ContactModel
    filling: Filling
    numerics: Numerics = Numerics()

    def __post_init__(self):
        for name, cls in (("primary", PrimarySystem), ("excitation", Excitation),
                          ("cavities", Cavities), ("particle", Particle),
                          ("contacts", ContactModel), ("filling", Filling),
                          ("numerics", Numerics)):
            if not isinstance(getattr(self, name), cls):
                raise ParameterError(f"DamperConfig.{name} = {getattr(self, name)!r} is not "
                                     f"allowed: must be a {cls.__name__}",
                                     field=f"DamperConfig.{name}", value=getattr(self, name),
                                     allowed=f"a {cls.__name__}")
        r = self.particle.radius
        R, H = self.cavities.radius, self.cavities.height
        if not R > r:
            raise ParameterError(f"Cavities.radius = {R!r} is out of range: must be > the "
                                 f"particle radius r = {r!r} (m)", field="Cavities.radius",
                                 value=R, allowed=f"> the particle radius r = {r!r} (m)",
                                 related=("Particle.diameter",))
        if not H > 2.0 * r:
            raise ParameterError(f"Cavities.height = {H!r} is out of range: must be > the "
                                 f"particle diameter {2 * r!r} (m)", field="Cavities.height",
                                 value=H, allowed=f"> the particle diameter {2 * r!r} (m)",
                                 related=("Particle.diameter",))
        ex = self.excitation
        accel = ex.amplitude * ex.angular_frequency ** 2
        beyond = (f"is above {MAX_ACCELERATION:g} m/s^2 (10^5 g), beyond any shaker and beyond "
                  "what the explicit step and the small-overlap contact model resolve")
        if not accel <= MAX_ACCELERATION:
            raise ParameterError(
                f"Excitation: a = {ex.amplitude!r} m at f = {ex.frequency!r} Hz is out of range: "
                f"the support's peak acceleration a (2 pi f)^2 = {accel:.3g} m/s^2 {beyond}",
                field="Excitation", value={"amplitude": ex.amplitude, "frequency": ex.frequency},
                allowed=f"a (2 pi f)^2 <= {MAX_ACCELERATION:g} m/s^2",
                related=("Excitation.amplitude", "Excitation.frequency"))
        if not self.numerics.gravity <= MAX_ACCELERATION:
            raise ParameterError(
                f"Numerics.gravity = {self.numerics.gravity!r} is out of range: {beyond}",
                field="Numerics.gravity", value=self.numerics.gravity,
                allowed=f"<= {MAX_ACCELERATION:g} (m/s^2)")
        n = self.particles_per_cavity
        bed_volume = n * (math.pi / 6.0) * self.particle.diameter ** 3 / MAX_PACKING_FRACTION
        cavity_volume = math.pi * R ** 2 * H
        if bed_volume > cavity_volume:
            raise ParameterError(
                f"Filling: {n} particles per cavity do not fit under the lid: even at a packing "
                f"fraction of {MAX_PACKING_FRACTION} they need {bed_volume:.4g} m^3 but the cavity "
                f"(R = {R:g} m, H = {H:g} m) holds {cavity_volume:.4g} m^3",
                field="Filling", value={"particles_per_cavity": n},
                allowed=f"a bed of at most {cavity_volume:.4g} m^3 (the cavity) at a packing "
                        f"fraction of {MAX_PACKING_FRACTION}",
                related=("Cavities.radius", "Cavities.height", "Particle.diameter")
                + (() if self.filling.per_cavity is not None else
                   ("Cavities.count", "PrimarySystem.mass", "ParticleMaterial.density")))
        if self.filling.mass_ratio is not None and n < 1:
            need = self.particle.mass * self.cavities.count / self.primary.mass
            raise ParameterError(f"Filling.mass_ratio = {self.filling.mass_ratio!r} is out of "
                                 f"range: it gives no particle per cavity (need >= {need:.3g})",
                                 field="Filling.mass_ratio", value=self.filling.mass_ratio,
                                 allowed=f">= {need:.3g} (one particle per cavity)",
                                 related=("Cavities.count", "PrimarySystem.mass",
                                          "Particle.diameter", "ParticleMaterial.density"))

    @property
    def particles_per_cavity(self) -> int:
        """Grains in each cavity (see Filling for the rounding rule)."""
        if self.filling.per_cavity is not None:
            return self.filling.per_cavity
        total = round(self.filling.mass_ratio * self.primary.mass / self.particle.mass)
        return int(round(total / self.cavities.count))

    @property
    def total_particles(self) -> int:
        """N_U times particles_per_cavity."""
        return self.cavities.count * self.particles_per_cavity

    @property
    def mass_ratio(self) -> float:
        """Realised lambda = total particle mass / M."""
        return self.total_particles * self.particle.mass / self.primary.mass

    def time_step(self) -> float:
        """numerics.dt, or the default rule for the stiffest contact of the scene (s)."""
        if self.numerics.dt is not None:
            return self.numerics.dt
        return _rule_time_step(self.particle, self.contacts, self.cavities.radius, self.numerics)

    def time_step_check(self) -> "TimeStepCheck":
        """The step against the rule and the stability limit (a :class:`TimeStepCheck`).

        dt = time_step(); dt_rule = the rule's step t_c(impact_speed)/steps_per_contact
        of the stiffest contact; dt_limit = the explicit stability limit of the
        scene's contacts at numerics.impact_speed, the smaller of particle-particle
        (m_eff = m/2) and particle-wall (m_eff = m, the stiffer of the side wall and
        the floor) by refdem.model.contact.timestep.stable_time_step, with each
        kind's alpha and damping mass (ContactModel.damping_masses).
        """
        from refdem.model.contact.timestep import stable_time_step
        m, c, v = self.particle.mass, self.contacts, self.numerics.impact_speed
        m_pp, m_pw = c.damping_masses(self.particle)
        k_wall = max(c.wall_stiffness(self.particle, self.cavities.radius), c.particle_wall.stiffness)
        limits = {"particle_particle": stable_time_step(0.5 * m, c.particle_particle.stiffness, v,
                                                        c.particle_particle.alpha, m_pp),
                  "particle_wall": stable_time_step(m, k_wall, v, c.particle_wall.alpha, m_pw)}
        kind = min(limits, key=limits.get)
        dt_rule = _rule_time_step(self.particle, self.contacts, self.cavities.radius,
                                  self.numerics)
        return TimeStepCheck(self.time_step(), dt_rule, limits[kind], kind,
                             self.numerics.steps_per_contact)

    def check_time_step(self, force: bool = False) -> "TimeStepCheck":
        """:meth:`time_step_check`, refusing a step above the stability limit unless ``force``.

        Raises ParameterError naming numerics.dt (when set) or, when the rule's
        own step is unstable (a large alpha at few steps_per_contact), the alpha
        of the limiting contact kind; the message gives dt, the limit and the
        remedy. A dt above the rule's step but stable is accepted: print
        ``check.warning()`` (None when there is nothing to say).
        """
        check = self.time_step_check()
        self.check_primary_step(check.dt)
        if force or check.dt <= check.dt_limit:
            return check
        kind = check.kind.replace("_", "-")
        limit_txt = (f"the explicit stability limit {check.dt_limit:.4g} s of the {kind} contact "
                     f"(alpha = {getattr(self.contacts, check.kind).alpha:g}, impact speed "
                     f"{self.numerics.impact_speed:g} m/s; refdem.model.contact.timestep."
                     "stable_time_step)")
        if self.numerics.dt is not None:
            raise ParameterError(
                f"Numerics.dt = {check.dt!r} is out of range: must be <= {check.dt_limit:.4g} s, "
                f"{limit_txt}; the rule gives {check.dt_rule:.4g} s (leave dt unset), or force it "
                "(force=True, or --force-dt on the command line)", field="Numerics.dt", value=check.dt,
                allowed=f"<= {check.dt_limit:.4g} (s)",
                related=("ContactParams.stiffness", "Numerics.impact_speed"))
        need = check.rule_steps * check.dt / check.dt_limit
        raise ParameterError(
            f"ContactParams.alpha = {getattr(self.contacts, check.kind).alpha!r} makes the rule's "
            f"step dt = {check.dt:.4g} s (steps_per_contact = {check.rule_steps:g}) unstable: above "
            f"{limit_txt}; use steps_per_contact > {need:.3g} or a smaller alpha",
            field="ContactParams.alpha", value=getattr(self.contacts, check.kind).alpha,
            allowed=f"stable at steps_per_contact = {check.rule_steps:g}",
            related=("Numerics.steps_per_contact",))

    def primary_step_limit(self) -> float:
        """The largest step (s) at which velocity Verlet integrates the primary system of
        Eq. (2)-(3) stably: with its velocity predictor the recurrence of the linear
        oscillator M x'' + c x' + k x = 0 is stable for W^2/4 + G < 1 (W = dt sqrt(k/M),
        G = c dt/M; the matrix of refdem.model.contact.timestep.stable_time_step), i.e.
        dt < 2/(gamma + sqrt(gamma^2 + omega^2)), gamma = c/M, omega^2 = k/M (inf for
        k = c = 0). The grains only add mass, which lowers both; the prescribed model
        integrates no primary system (inf)."""
        if self.numerics.model == "prescribed":
            return math.inf
        M, c, k = self.primary.mass, self.primary.damping, self.primary.stiffness
        gamma, omega = c / M, math.sqrt(k / M)
        return math.inf if gamma == 0.0 and omega == 0.0 else 2.0 / (gamma + math.hypot(gamma, omega))

    def check_primary_step(self, dt: float) -> None:
        """Refuse a primary system that the step ``dt`` (s) cannot integrate (it would blow
        up at the first steps, whatever the grains do): ParameterError naming
        PrimarySystem.stiffness (or .damping), the value and the largest the step allows,
        k < 4 (M - c dt)/dt^2 and c < M/dt - k dt/4 (:meth:`primary_step_limit`). Not
        subject to ``force``: that overrides the contacts' limit, whose excess costs
        accuracy first; a linear oscillator beyond its limit always diverges."""
        if dt < self.primary_step_limit():
            return
        M, c, k = self.primary.mass, self.primary.damping, self.primary.stiffness
        why = (f"the step dt = {dt:.4g} s cannot integrate the primary system (M = {M:g} kg, "
               f"c = {c:g} N s/m, k = {k:g} N/m): velocity Verlet needs k dt^2/(4M) + c dt/M < 1 "
               "(DamperConfig.primary_step_limit)")
        k_max = 4.0 * (M - c * dt) / dt ** 2
        if k_max > 0.0 and k >= k_max:
            raise ParameterError(
                f"PrimarySystem.stiffness = {k!r} is out of range: must be < {k_max:.4g} N/m, {why}",
                field="PrimarySystem.stiffness", value=k, allowed=f"< {k_max:.4g} (N/m)",
                related=("Numerics.dt",))
        c_max = M / dt - 0.25 * k * dt
        raise ParameterError(
            f"PrimarySystem.damping = {c!r} is out of range: must be < {max(c_max, 0.0):.4g} N s/m, "
            f"{why}", field="PrimarySystem.damping", value=c,
            allowed=f"< {max(c_max, 0.0):.4g} (N s/m)", related=("Numerics.dt",))

    def step_count(self, settle_time: float = 0.0) -> float:
        """Steps of a run, (settle_time + numerics.duration)/dt (settle_time in s: the
        settling time limit, refdem.run.packing.SETTLE_MAX_TIME, for a bed not yet
        cached; settling steps at twice dt, so this bounds the count from above)."""
        return (float(settle_time) + self.numerics.max_time) / self.time_step()

    def check_step_count(self, settle_time: float = 0.0, max_steps: float = None) -> float:
        """:meth:`step_count`, refused above ``max_steps`` (default MAX_STEPS = 1e10)
        with the numbers: a stiffness of 1e300 makes dt = 7e-123 s and the run
        would never end. Raises ParameterError naming numerics.duration or the
        stiffness (or numerics.dt when set), whichever is out of proportion."""
        limit = MAX_STEPS if max_steps is None else max_steps
        n = self.step_count(settle_time)
        if n <= limit:
            return n
        dt = self.time_step()
        txt = (f"{n:.3g} steps of dt = {dt:.3g} s for {settle_time:g} s of settling (at most) and "
               f"numerics.duration = {self.numerics.max_time:g} s: more than the {limit:.3g} "
               "a run can take (days at the fastest step)")
        if (float(settle_time) + min(self.numerics.max_time, 1.0)) / dt <= limit:
            raise ParameterError(f"Numerics.duration = {self.numerics.duration!r} is out of "
                                 f"range: {txt}; use a duration <= {limit * dt - settle_time:.3g} s",
                                 field="Numerics.duration", value=self.numerics.duration,
                                 allowed=f"<= {limit * dt - settle_time:.3g} (s)",
                                 related=("Numerics.dt",))
        if self.numerics.dt is not None:
            raise ParameterError(f"Numerics.dt = {dt!r} is out of range: {txt}; use a larger dt "
                                 "or leave it unset (the contact-time rule)", field="Numerics.dt",
                                 value=dt, allowed=f">= {n * dt / limit:.3g} (s)",
                                 related=("Numerics.duration",))
        stiff = max(self.contacts.particle_particle.stiffness, self.contacts.particle_wall.stiffness)
        raise ParameterError(f"DamperConfig: {txt}; the time step is absurdly small (contact "
                             f"stiffness K = {stiff:.3g} N/m^1.5, particle mass "
                             f"{self.particle.mass:.3g} kg): check the units", field="ContactParams.stiffness", value=stiff,
                             allowed=f"a time step giving <= {limit:.3g} steps",
                             related=("Numerics.dt", "Particle.diameter",
                                      "ParticleMaterial.density"))

    def replace(self, **changes) -> "DamperConfig":
        """A copy with fields changed; dotted names reach into sections:
        ``cfg.replace(**{"excitation.frequency": 9.0, "numerics.seed": 2})``."""
        top = {}
        nested: dict[str, dict] = {}
        for key, value in changes.items():
            if "." in key:
                section, field_name = key.split(".", 1)
                nested.setdefault(section, {})[field_name] = value
            else:
                top[key] = value
        for section, fields in nested.items():
            if not hasattr(self, section):
                raise ParameterError(f"DamperConfig has no section {section!r}",
                                     field=f"DamperConfig.{section}", value=fields,
                                     allowed="one of the sections "
                                             f"{list(self.__dataclass_fields__)}")
            obj = top.get(section, getattr(self, section))
            sub_nested = {k: v for k, v in fields.items() if "." in k}
            flat = {k: v for k, v in fields.items() if "." not in k}
            for key, value in sub_nested.items():
                sub, name = key.split(".", 1)
                flat[sub] = replace(flat.get(sub, getattr(obj, sub)), **{name: value})
            unknown = set(flat) - {f for f in obj.__dataclass_fields__}
            if unknown:
                name = sorted(unknown)[0]
                raise ParameterError(f"{type(obj).__name__} has no field {name!r}; "
                                     f"fields: {sorted(obj.__dataclass_fields__)}",
                                     field=f"{type(obj).__name__}.{name}", value=flat[name],
                                     allowed=f"one of the fields {sorted(obj.__dataclass_fields__)}")
            if section == "filling" and ("mass_ratio" in flat) != ("per_cavity" in flat):
                # setting one of the two replaces the other
                flat.setdefault("per_cavity" if "mass_ratio" in flat else "mass_ratio", None)
            top[section] = replace(obj, **flat)
        return replace(self, **top)

    def to_dict(self) -> dict:
        """Plain nested dict (JSON-serialisable) of every field."""
        from dataclasses import asdict
        return asdict(self)

    def to_file_dict(self) -> dict:
        """:meth:`to_dict` with the file format first: ``{"format": CONFIG_FORMAT, ...}``,
        what refdem writes to a configuration file (--dump-config). to_dict itself
        carries no version: it is hashed into the ids of stored sweep points."""
        return {"format": CONFIG_FORMAT, **self.to_dict()}

    @classmethod
    def from_dict(cls, data: dict, *, stored_result: bool = False) -> "DamperConfig":
        """Inverse of :meth:`to_dict` and :meth:`to_file_dict`, strict.

        Every section and every field of a section must be present (a file
        without "numerics" is refused, not run with the default 3 s), and no
        other key is allowed (a misspelt or unknown key, e.g. "version", is
        refused naming it and the allowed ones). The optional top-level
        "format" must be a version this refdem reads (CONFIG_FORMATS); a file
        of an older format gets the fields added since (ADDED_FIELDS) with the
        values its runs used. ``stored_result=True`` is for the configuration
        inside one of refdem's result files (:meth:`to_dict`, which carries no
        format): written by any refdem version, it gets the added fields it
        lacks the same way. A configuration without "format" that is not a stored
        result (one written by hand) must name every field: a missing one is
        refused, never filled with an old value. Raises ParameterError (a
        ValueError) in one line.
        """
        _check_format(data)
        body = {k: v for k, v in data.items() if k != "format"}
        fmt = data.get("format")
        for version, sections in ADDED_FIELDS.items():   # an older file: its fields, plus the new
            if (stored_result and fmt is None) or (
                    fmt is not None and CONFIG_FORMATS.index(fmt) < CONFIG_FORMATS.index(version)):
                for section, added in sections.items():
                    if isinstance(body.get(section), dict):
                        body[section] = {**added, **body[section]}
        _check_keys("configuration", body, cls, extra=("format",))
        sec = {}
        for name, sub in (("primary", PrimarySystem), ("excitation", Excitation),
                          ("cavities", Cavities), ("filling", Filling), ("numerics", Numerics)):
            _check_keys(name, body[name], sub)
            sec[name] = sub(**body[name])
        p, c = body["particle"], body["contacts"]
        _check_keys("particle", p, Particle)
        _check_keys("particle.material", p["material"], ParticleMaterial)
        _check_keys("contacts", c, ContactModel)
        for kind in ("particle_particle", "particle_wall"):
            _check_keys(f"contacts.{kind}", c[kind], ContactParams)
        return cls(
            particle=Particle(p["diameter"], ParticleMaterial(**p["material"])),
            contacts=ContactModel(ContactParams(**c["particle_particle"]),
                                  ContactParams(**c["particle_wall"]),
                                  **{k: v for k, v in c.items()
                                     if k not in ("particle_particle", "particle_wall")}),
            **sec)


def _sections(cls) -> dict:
    """{field name: dataclass} of the fields of the dataclass ``cls`` that are themselves
    sections (DamperConfig.particle, Particle.material, ContactModel.particle_wall, ...)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)
            if isinstance(hints[f.name], type) and dataclasses.is_dataclass(hints[f.name])}


@functools.lru_cache(maxsize=None)
def _units_of(cls) -> tuple:
    sections = _sections(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.name in sections:
            out += [(f"{f.name}.{name}", unit) for name, unit in _units_of(sections[f.name])]
        else:
            out.append((f.name, f.metadata.get("unit")))
    return tuple(out)


def config_units(section=DamperConfig) -> dict:
    """{dotted field name: unit} of every field reachable from the dataclass ``section``
    (default DamperConfig), nested sections included, read from each field's metadata
    (its "unit", given where the field is declared), e.g. {"primary.mass": "kg", ...,
    "excitation.frequency": "Hz", "particle.material.density": "kg/m^3",
    "contacts.particle_wall.stiffness": "N/m^1.5", "numerics.model": "text", ...}:
    an SI unit, "1" for a pure number, "text" for a choice among names, "bool" for a
    flag (None for a field declared without one: tests/test_params.py refuses that).
    A fresh dict, in the order of the fields."""
    return dict(_units_of(section))


def field_unit(name: str, section=DamperConfig) -> str:
    """The unit of the dotted field ``name`` of ``section`` (:func:`config_units`), e.g.
    field_unit("excitation.frequency") == "Hz", field_unit("density", ParticleMaterial)
    == "kg/m^3"; ParameterError (a ValueError) naming the fields for another name."""
    units = config_units(section)
    if name not in units:
        raise ParameterError(f"{section.__name__} has no field {name!r}; fields: "
                             f"{', '.join(units)}", field=f"{section.__name__}.{name}",
                             value=name, allowed=f"one of the fields {list(units)}")
    return units[name]


#: Most steps a run may take (DamperConfig.check_step_count). The default Fig. 6
#: run is 1.4e6 steps of 2.19e-6 s for 3 s, plus at most 1.1e6 settling steps (5 s
#: at twice dt); 1e10 is 4000 times that, days of computing even at the fastest
#: per-step cost of a tiny bed (~10 us): a scene beyond it is a unit mistake
#: (a stiffness of 1e300 gives dt = 7e-123 s), not a run.
MAX_STEPS = 1e10


class TimeStepCheck(NamedTuple):
    """The time step of a configuration against its rule and stability limit (s).

    dt: the step used; dt_rule: the rule's, t_c(impact_speed)/steps_per_contact;
    dt_limit: the explicit stability limit of the limiting contact ``kind``
    ("particle_particle" or "particle_wall"); rule_steps: numerics.steps_per_contact.
    """

    dt: float
    dt_rule: float
    dt_limit: float
    kind: str
    rule_steps: float

    @property
    def steps_per_contact(self) -> float:
        """Steps per rule contact time t_c(impact_speed) at dt."""
        return self.rule_steps * self.dt_rule / self.dt

    def warning(self):
        """A one-line warning when dt is above the rule's step (else None), e.g.
        "dt = 8.1e-06 s is 3.7 times the rule's step 2.187e-06 s (contact resolved by
        13.5 steps instead of 50)"."""
        if self.dt <= self.dt_rule * (1.0 + 1e-9):
            return None
        return (f"dt = {self.dt:.4g} s is {self.dt / self.dt_rule:.3g} times the rule's step "
                f"{self.dt_rule:.4g} s (contact resolved by {self.steps_per_contact:.3g} steps "
                f"instead of {self.rule_steps:g}; stability limit {self.dt_limit:.4g} s)")


#: The format of the configuration files refdem writes (DamperConfig.to_file_dict);
#: CONFIG_FORMATS: those DamperConfig.from_dict reads.
CONFIG_FORMAT = "refdem-config-3"
CONFIG_FORMATS = ("refdem-config-1", "refdem-config-2", CONFIG_FORMAT)
#: Fields added by each format, with the value an older file (or a result's configuration,
#: which carries no format) gets: refdem-config-2 added run-until-steady's two settings,
#: refdem-config-3 the friction ramp's factor (files before it were run with 2.0).
ADDED_FIELDS = {"refdem-config-2": {"numerics": {"max_duration": 20.0, "rms_target": 0.01}},
                "refdem-config-3": {"contacts": {"slip_ramp_factor": 2.0}}}


def _check_format(data):
    if not isinstance(data, dict):
        raise ParameterError(f"a configuration must be a JSON object of sections, got "
                             f"{type(data).__name__}", field="DamperConfig", value=None,
                             allowed="a JSON object")
    if "format" not in data:
        return
    fmt = data["format"]
    if fmt in CONFIG_FORMATS:
        return
    prefix = CONFIG_FORMAT.rsplit("-", 1)[0] + "-"
    newest = int(CONFIG_FORMAT[len(prefix):])
    if isinstance(fmt, str) and fmt.startswith(prefix) and fmt[len(prefix):].isdigit() \
            and int(fmt[len(prefix):]) > newest:
        why = f"written by a newer refdem (format {fmt!r}); this refdem reads {', '.join(CONFIG_FORMATS)}"
    else:
        why = f"format = {fmt!r} is not a refdem configuration format; this refdem reads " \
              f"{', '.join(CONFIG_FORMATS)}"
    raise ParameterError(f"configuration {why}", field="DamperConfig.format", value=fmt,
                         allowed=f"one of {list(CONFIG_FORMATS)}")


def _check_keys(where: str, data, cls, extra=()):
    """``data`` must be a dict with exactly the fields of dataclass ``cls`` (plus ``extra``)."""
    names = list(cls.__dataclass_fields__)
    if not isinstance(data, dict):
        raise ParameterError(f"{where} = {data!r} is not allowed: must be a JSON object with the "
                             f"keys {', '.join(names)} (got {type(data).__name__})",
                             field=f"{cls.__name__}", value=data,
                             allowed=f"an object with the keys {names}")
    unknown = [k for k in data if k not in names]
    if unknown:
        raise ParameterError(f"{where}: unknown key{'s' if len(unknown) > 1 else ''} "
                             f"{', '.join(map(repr, unknown))}; allowed: "
                             f"{', '.join(names + list(extra))}",
                             field=f"{cls.__name__}.{unknown[0]}", value=data[unknown[0]],
                             allowed=f"one of the keys {names + list(extra)}")
    missing = [k for k in names if k not in data]
    if missing:
        kind = "section" if cls is DamperConfig else "key"
        raise ParameterError(f"{where}: missing {kind}{'s' if len(missing) > 1 else ''} "
                             f"{', '.join(map(repr, missing))} (a configuration file names every "
                             f"{kind}: write one with refdem run --dump-config)",
                             field=f"{cls.__name__}.{missing[0]}", value=None,
                             allowed=f"every key of {names}")
