"""Frozen, validated parameter dataclasses (SI units, float64).

Every field is checked on construction; a bad value raises a ValueError that
names the class and field, the value and the allowed range, e.g.::

    ValueError: Particle.diameter = -0.006 is out of range: must be > 0 (m)

The damper as a whole (primary system, excitation, cavities) is configured in
later modules; this one holds the particle, wall and contact parameters the
contact physics needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ._validate import check_choice, check_range
from .contact.hertz import (combined_modulus, cylinder_stiffness_factor, hertz_sphere_plane,
                            hertz_sphere_sphere)

#: How the Tsuji damping coefficient c_n = alpha sqrt(m K) picks its mass m.
DAMPING_MASS_CONVENTIONS = ("reduced", "particle")


def _field_range(obj, name, lo=None, hi=None, **kw):
    value = getattr(obj, name)
    checked = check_range(f"{type(obj).__name__}.{name}", value, lo, hi, **kw)
    object.__setattr__(obj, name, checked)


@dataclass(frozen=True)
class ParticleMaterial:
    """Material of the grains.

    density (kg/m^3, > 0); youngs_modulus (Pa, > 0) and poisson_ratio (in
    (-1, 0.5]) are optional: the paper gives Hertz constants K directly
    (Table 1), and the moduli are needed only to derive K from Eqs. (9)-(11).
    """

    density: float
    youngs_modulus: float | None = None
    poisson_ratio: float | None = None
    name: str = ""

    def __post_init__(self):
        _field_range(self, "density", 0.0, lo_open=True, unit="kg/m^3")
        if self.youngs_modulus is not None:
            _field_range(self, "youngs_modulus", 0.0, lo_open=True, unit="Pa")
        if self.poisson_ratio is not None:
            _field_range(self, "poisson_ratio", -1.0, 0.5, lo_open=True)


@dataclass(frozen=True)
class WallMaterial:
    """Material of the cavity walls: youngs_modulus (Pa, > 0; ``math.inf`` = rigid)
    and poisson_ratio (in (-1, 0.5])."""

    youngs_modulus: float
    poisson_ratio: float
    name: str = ""

    def __post_init__(self):
        _field_range(self, "youngs_modulus", 0.0, lo_open=True, unit="Pa", allow_inf=True)
        _field_range(self, "poisson_ratio", -1.0, 0.5, lo_open=True)


@dataclass(frozen=True)
class Particle:
    """A spherical grain: diameter (m, > 0) and material.

    Derived: radius r = d/2, mass m = (pi/6) d^3 rho, moment of inertia
    I = (2/5) m r^2 (uniform sphere).
    """

    diameter: float
    material: ParticleMaterial

    def __post_init__(self):
        _field_range(self, "diameter", 0.0, lo_open=True, unit="m")
        if not isinstance(self.material, ParticleMaterial):
            raise ValueError(f"Particle.material = {self.material!r} is not allowed: "
                             "must be a ParticleMaterial")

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

    stiffness: float
    alpha: float
    friction: float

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
        contact). The alpha <-> e map depends on it (refdem.contact.damping).
    damping_mass: "reduced" uses m_eff = m_i m_j/(m_i + m_j) in
        c_n = alpha sqrt(m K) (m/2 for two equal grains, m for a wall);
        "particle" uses the particle mass m as Tsuji et al. (1992) did, which
        multiplies the particle-particle damping by sqrt(2).
    cylinder_stiffness: "exact" uses zeta(R) of Eq. (11) for the side wall;
        "flat" uses the flat-wall constant of Eq. (10), as the paper does for
        R > 0.02 m.
    slip_speed: regularisation speed of Coulomb friction (m/s, > 0), or None
        for the implicit Coulomb law, whose slip speed is set per contact and
        step by refdem.contact.laws.stable_slip_speed.
    """

    particle_particle: ContactParams
    particle_wall: ContactParams
    no_attraction: bool = False
    damping_mass: str = "reduced"
    cylinder_stiffness: str = "exact"
    slip_speed: float | None = None

    def __post_init__(self):
        for name in ("particle_particle", "particle_wall"):
            if not isinstance(getattr(self, name), ContactParams):
                raise ValueError(f"ContactModel.{name} = {getattr(self, name)!r} is not allowed: "
                                 "must be a ContactParams")
        if not isinstance(self.no_attraction, bool):
            raise ValueError(f"ContactModel.no_attraction = {self.no_attraction!r} is not "
                             "allowed: must be True or False")
        check_choice("ContactModel.damping_mass", self.damping_mass, DAMPING_MASS_CONVENTIONS)
        check_choice("ContactModel.cylinder_stiffness", self.cylinder_stiffness, ("exact", "flat"))
        if self.slip_speed is not None:
            _field_range(self, "slip_speed", 0.0, lo_open=True, unit="m/s")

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
        return float(k_flat * cylinder_stiffness_factor(particle.radius, cavity_radius))

    def with_(self, **changes) -> "ContactModel":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def contact_params_from_materials(particle: Particle, wall: WallMaterial, alpha: float,
                                  friction: float) -> tuple[ContactParams, ContactParams]:
    """Particle-particle and flat particle-wall ContactParams from elastic moduli.

    K_pp from Eq. (9) (hertz_sphere_sphere with equal radii) and K_pw from
    Eq. (10) (hertz_sphere_plane); needs the particle material's Young's
    modulus and Poisson ratio.
    """
    mat = particle.material
    if mat.youngs_modulus is None or mat.poisson_ratio is None:
        raise ValueError("ParticleMaterial.youngs_modulus and poisson_ratio are needed to derive "
                         f"Hertz constants; got {mat.youngs_modulus!r} and {mat.poisson_ratio!r}")
    r = particle.radius
    e_pp = combined_modulus(mat.youngs_modulus, mat.poisson_ratio, mat.youngs_modulus,
                            mat.poisson_ratio)
    e_pw = combined_modulus(mat.youngs_modulus, mat.poisson_ratio, wall.youngs_modulus,
                            wall.poisson_ratio)
    pp = ContactParams(float(hertz_sphere_sphere(r, r, e_pp)), alpha, friction)
    pw = ContactParams(float(hertz_sphere_plane(r, e_pw)), alpha, friction)
    return pp, pw


__all__ = ["ParticleMaterial", "WallMaterial", "Particle", "ContactParams", "ContactModel",
           "contact_params_from_materials", "DAMPING_MASS_CONVENTIONS"]
