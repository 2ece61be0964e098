"""The paper's parameter values (Saeki 2005, Table 1 and Section 4).

Table 1: acrylic-resin spheres of diameter 0.006 m and density 1190 kg/m^3,
friction coefficient 0.52, damping constant alpha = 0.077, Hertz constants
1.0e7 N/m^1.5 particle-particle and 1.3e7 N/m^1.5 particle-wall. The paper
gives the constants K directly, not the elastic moduli, so none are set here.
"""

from __future__ import annotations

from refdem.model.params import ContactModel, ContactParams, Particle, ParticleMaterial

#: Table 1 values.
TABLE1_DIAMETER = 0.006           # m
TABLE1_DENSITY = 1190.0           # kg/m^3
TABLE1_FRICTION = 0.52            # mu
TABLE1_ALPHA = 0.077              # Tsuji damping constant
TABLE1_K_PARTICLE_PARTICLE = 1.0e7  # N/m^1.5
TABLE1_K_PARTICLE_WALL = 1.3e7      # N/m^1.5

ACRYLIC = ParticleMaterial(density=TABLE1_DENSITY, name="acrylic resin (Table 1)")


def table1_particle() -> Particle:
    """The paper's grain: d = 0.006 m acrylic resin, rho = 1190 kg/m^3 (Table 1)."""
    return Particle(diameter=TABLE1_DIAMETER, material=ACRYLIC)


def table1_contact_model(**changes) -> ContactModel:
    """Table 1 contact parameters (mu = 0.52, alpha = 0.077, K = 1.0e7 / 1.3e7 N/m^1.5).

    Keyword arguments change ContactModel fields, e.g.
    ``table1_contact_model(no_attraction=True)``.
    """
    model = ContactModel(
        particle_particle=ContactParams(TABLE1_K_PARTICLE_PARTICLE, TABLE1_ALPHA, TABLE1_FRICTION),
        particle_wall=ContactParams(TABLE1_K_PARTICLE_WALL, TABLE1_ALPHA, TABLE1_FRICTION),
    )
    return model.with_(**changes) if changes else model


#: The experimental primary system of Section 4: M = 1.319 kg, c = 0.877 N s/m, k = 3493.2 N/m.
SAEKI2005_PRIMARY = dict(mass=1.319, damping=0.877, stiffness=3493.2)


def saeki2005(n_cavities=5, mass_ratio=0.098, radius=0.03, height=0.03, amplitude=0.001,
              frequency=8.3, *, phase="cos", per_cavity=None, contacts=None, **numerics):
    """The paper's damper (Section 4, Table 1) as a validated DamperConfig.

    Defaults are the case of Fig. 6: 5 cavities, lambda = 0.098,
    R = H = 0.03 m, a = 0.001 m, f = 8.3 Hz. ``per_cavity`` replaces
    ``mass_ratio`` by a grain count per cavity; ``contacts`` replaces the
    Table 1 ContactModel; any other keyword is a Numerics field (dt,
    duration, model, seed, ...).
    """
    import dataclasses

    from refdem.model.params import Cavities, DamperConfig, Excitation, Filling, Numerics, PrimarySystem
    fields = [f.name for f in dataclasses.fields(Numerics) if f.init]
    unknown = [name for name in numerics if name not in fields]
    if unknown:
        raise TypeError(f"saeki2005() got an unexpected keyword argument {unknown[0]!r}: it takes "
                        "n_cavities, mass_ratio, radius, height, amplitude, frequency, phase, "
                        f"per_cavity, contacts and the Numerics fields ({', '.join(fields)})")
    filling = Filling(per_cavity=per_cavity) if per_cavity is not None else Filling(mass_ratio=mass_ratio)
    return DamperConfig(
        primary=PrimarySystem(**SAEKI2005_PRIMARY),
        excitation=Excitation(amplitude=amplitude, frequency=frequency, phase=phase),
        cavities=Cavities(count=n_cavities, radius=radius, height=height),
        particle=table1_particle(),
        contacts=contacts if contacts is not None else table1_contact_model(),
        filling=filling,
        numerics=Numerics(**numerics),
    )
