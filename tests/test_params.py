"""Parameter dataclasses and the Table 1 preset."""

import dataclasses
import math

import numpy as np
import pytest

from refdem.model.contact import cylinder_stiffness_factor
from refdem.model.params import (ContactModel, ContactParams, Particle, ParticleMaterial, WallMaterial,
                           contact_params_from_materials)
from refdem.model.presets import table1_contact_model, table1_particle


def test_table1_values():
    p = table1_particle()
    assert p.diameter == 0.006 and p.material.density == 1190.0
    assert p.radius == 0.003
    assert p.mass == pytest.approx(1.3459e-4, rel=1e-4)                    # PHYSICS.md
    assert p.moment_of_inertia == pytest.approx(0.4 * p.mass * 0.003 ** 2, rel=1e-14)
    c = table1_contact_model()
    assert c.particle_particle == ContactParams(1.0e7, 0.077, 0.52)
    assert c.particle_wall == ContactParams(1.3e7, 0.077, 0.52)


def test_mass_ratio_counts_of_physics_md():
    m = table1_particle().mass
    assert 564 * m / 1.319 == pytest.approx(0.0575, abs=1e-4)
    assert 957 * m / 1.319 == pytest.approx(0.0976, abs=1e-4)


def test_frozen():
    p = table1_particle()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.diameter = 0.01


def test_damping_mass_conventions():
    p = table1_particle()
    assert table1_contact_model().damping_masses(p) == (pytest.approx(p.mass / 2), pytest.approx(p.mass))
    tsuji = table1_contact_model(damping_mass="particle")
    assert tsuji.damping_masses(p) == (pytest.approx(p.mass), pytest.approx(p.mass))


def test_wall_stiffness_exact_and_flat():
    p = table1_particle()
    exact = table1_contact_model()
    flat = table1_contact_model(cylinder_stiffness="flat")
    assert exact.wall_stiffness(p, 0.03) == pytest.approx(1.3e7 * cylinder_stiffness_factor(0.003, 0.03))
    assert flat.wall_stiffness(p, 0.03) == 1.3e7
    for model in (exact, flat):
        with pytest.raises(ValueError, match="R|cavity_radius"):
            model.wall_stiffness(p, 0.002)


def test_from_materials_reproduces_eqs_9_and_10():
    E, nu = 3.2e9, 0.35
    p = Particle(0.006, ParticleMaterial(1190.0, E, nu))
    pp, pw = contact_params_from_materials(p, WallMaterial(E, nu), 0.077, 0.52)
    r = 0.003
    assert pp.stiffness == pytest.approx(math.sqrt(2 * r) / 3 * E / (1 - nu ** 2), rel=1e-12)
    assert pw.stiffness == pytest.approx(4 * math.sqrt(r) / 3 * E / (2 * (1 - nu ** 2)), rel=1e-12)
    with pytest.raises(ValueError, match="youngs_modulus"):
        contact_params_from_materials(table1_particle(), WallMaterial(E, nu), 0.077, 0.52)


@pytest.mark.parametrize("make, match", [
    (lambda: Particle(-0.006, ParticleMaterial(1190.0)), r"Particle.diameter = -0.006 is out of range: must be > 0 \(m\)"),
    (lambda: Particle(0.006, "acrylic"), r"Particle.material = 'acrylic' is not allowed"),
    (lambda: ParticleMaterial(0.0), r"ParticleMaterial.density = 0.0 is out of range"),
    (lambda: ParticleMaterial(1190.0, youngs_modulus=-1.0), r"ParticleMaterial.youngs_modulus = -1.0"),
    (lambda: ParticleMaterial(1190.0, poisson_ratio=0.7), r"ParticleMaterial.poisson_ratio = 0.7 is out of range: must be > -1 and <= 0.5"),
    (lambda: WallMaterial(np.nan, 0.3), r"WallMaterial.youngs_modulus = nan"),
    (lambda: ContactParams(0.0, 0.077, 0.52), r"ContactParams.stiffness = 0.0 is out of range: must be > 0"),
    (lambda: ContactParams(1e7, -0.1, 0.52), r"ContactParams.alpha = -0.1"),
    (lambda: ContactParams(1e7, 0.077, -0.5), r"ContactParams.friction = -0.5"),
    (lambda: ContactParams("stiff", 0.077, 0.5), r"ContactParams.stiffness = 'stiff' is not allowed"),
    (lambda: table1_contact_model(damping_mass="tsuji"), r"ContactModel.damping_mass = 'tsuji' is not allowed"),
    (lambda: table1_contact_model(cylinder_stiffness="curved"), r"ContactModel.cylinder_stiffness"),
    (lambda: table1_contact_model(no_attraction="yes"), r"ContactModel.no_attraction = 'yes'"),
    (lambda: table1_contact_model(slip_speed=0.0), r"ContactModel.slip_speed = 0.0 is out of range"),
    (lambda: ContactModel(ContactParams(1e7, 0.1, 0.5), None), r"ContactModel.particle_wall = None"),
])
def test_bad_values_rejected(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_wall_may_be_rigid():
    assert WallMaterial(math.inf, 0.3).youngs_modulus == math.inf


def test_contact_model_scaled():
    from refdem.model.presets import table1_contact_model
    base = table1_contact_model()
    soft = base.scaled(0.01, friction=0.0)
    assert soft.particle_particle.stiffness == pytest.approx(1e5)
    assert soft.particle_wall.stiffness == pytest.approx(1.3e5)
    assert soft.particle_wall.alpha == base.particle_wall.alpha
    assert soft.particle_particle.friction == soft.particle_wall.friction == 0.0
    assert base.scaled(no_attraction=True).no_attraction
    with pytest.raises(ValueError, match="stiffness_scale = -1"):
        base.scaled(-1.0)


# --- structured errors: ParameterError -------------------------------------------------

def _error(make):
    with pytest.raises(ValueError) as info:
        make()
    return info.value


@pytest.mark.parametrize("make, field, value, allowed, message", [
    (lambda: Particle(-0.006, ParticleMaterial(1190.0)), "Particle.diameter", -0.006, "> 0 (m)",
     "Particle.diameter = -0.006 is out of range: must be > 0 (m)"),
    (lambda: ParticleMaterial("abc"), "ParticleMaterial.density", "abc", "a real number",
     "ParticleMaterial.density = 'abc' is not allowed: must be a real number (got str)"),
    (lambda: WallMaterial(1e9, 0.7), "WallMaterial.poisson_ratio", 0.7, "> -1 and <= 0.5",
     "WallMaterial.poisson_ratio = 0.7 is out of range: must be > -1 and <= 0.5"),
    (lambda: table1_contact_model(damping_mass="foo"), "ContactModel.damping_mass", "foo",
     "one of ['particle', 'reduced']",
     "ContactModel.damping_mass = 'foo' is not allowed: must be one of ['particle', 'reduced']"),
    (lambda: ContactModel(ContactParams(1e7, 0.1, 0.5), ContactParams(1e7, 0.1, 0.5),
                          no_attraction=1), "ContactModel.no_attraction", 1, "True or False",
     "ContactModel.no_attraction = 1 is not allowed: must be True or False"),
])
def test_parameter_error_carries_field_value_and_allowed(make, field, value, allowed, message):
    from refdem.model._validate import ParameterError
    exc = _error(make)
    assert isinstance(exc, ParameterError) and isinstance(exc, ValueError)
    assert (exc.field, exc.value, exc.allowed) == (field, value, allowed)
    assert str(exc) == message
    assert exc.related == ()


def test_parameter_error_of_the_damper_config():
    from refdem.model._validate import ParameterError, check_int
    from refdem.model.presets import saeki2005
    cfg = saeki2005()
    exc = _error(lambda: cfg.replace(**{"numerics.seed": 1.5}))
    assert (exc.field, exc.value, exc.allowed) == ("Numerics.seed", 1.5, "an integer")
    exc = _error(lambda: cfg.replace(**{"cavities.count": 0}))
    assert (exc.field, exc.value, exc.allowed) == ("Cavities.count", 0, "an integer >= 1")
    assert str(exc) == "Cavities.count = 0 is out of range: must be an integer >= 1"
    exc = _error(lambda: cfg.replace(**{"numerics.transient": 5.0}))
    assert (exc.field, exc.value, exc.allowed) == ("Numerics.transient", 5.0, ">= 0 and < 3 (s)")
    # checks across fields: the class as the field, the fields it depends on as related
    exc = _error(lambda: cfg.replace(**{"filling.per_cavity": 5000}))
    assert isinstance(exc, ParameterError)
    assert exc.field == "Filling" and exc.value == {"particles_per_cavity": 5000}
    assert "Cavities.radius" in exc.related and "PrimarySystem.mass" not in exc.related
    assert str(exc).startswith("Filling: 5000 particles per cavity do not fit under the lid")
    exc = _error(lambda: cfg.replace(**{"cavities.radius": 0.002}))
    assert (exc.field, exc.value) == ("Cavities.radius", 0.002)
    assert exc.related == ("Particle.diameter",)
    exc = _error(lambda: cfg.replace(**{"filling.per_cavity": None}))
    assert exc.field == "Filling" and exc.value == {"mass_ratio": None, "per_cavity": None}
    exc = _error(lambda: cfg.replace(**{"excitation.nosuch": 1}))
    assert (exc.field, exc.value) == ("Excitation.nosuch", 1)
    # a function argument: its name
    exc = _error(lambda: check_int("n", 3, lo=5))
    assert (exc.field, exc.value) == ("n", 3)


def test_parameter_error_survives_pickling():
    """A worker process of a sweep sends its errors back pickled."""
    import pickle

    from refdem.model._validate import check_range
    exc = _error(lambda: check_range("v", np.array([1.0, -2.0]), 0.0, lo_open=True, unit="m/s"))
    assert str(exc) == "v = -2.0 (element 1) is out of range: must be > 0 (m/s)"
    back = pickle.loads(pickle.dumps(exc))
    assert type(back) is type(exc) and str(back) == str(exc)
    assert (back.field, back.value, back.allowed) == ("v", -2.0, "> 0 (m/s)")


# --- units: every field's, from its own metadata (refdem.model.params.config_units) ---

def _param_dataclasses():
    import refdem.model.params as params
    return [obj for obj in vars(params).values()
            if isinstance(obj, type) and dataclasses.is_dataclass(obj)
            and obj.__module__ == params.__name__]


def test_every_field_of_every_section_has_a_unit():
    from refdem.model.params import DamperConfig, WallMaterial
    import typing
    classes = _param_dataclasses()
    assert DamperConfig in classes and WallMaterial in classes and len(classes) >= 11
    missing = []
    for cls in classes:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if isinstance(hints[f.name], type) and dataclasses.is_dataclass(hints[f.name]):
                continue                                    # a section: its own fields count
            unit = f.metadata.get("unit")
            if not (isinstance(unit, str) and unit.strip()):
                missing.append(f"{cls.__name__}.{f.name}")
    assert not missing, f"fields without a unit in their metadata: {missing}"


def _flat(d, prefix=""):
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def test_config_units_names_every_field_reachable_from_a_damper_config():
    from refdem.model.params import config_units, field_unit
    from refdem.model.presets import saeki2005
    units = config_units()
    assert list(units) == list(_flat(saeki2005().to_dict()))     # the same fields, in order
    assert all(isinstance(u, str) and u for u in units.values())
    assert units["excitation.frequency"] == "Hz" and units["primary.damping"] == "N s/m"
    assert units["particle.material.density"] == "kg/m^3"
    assert units["contacts.particle_wall.stiffness"] == "N/m^1.5"
    assert units["contacts.no_attraction"] == "bool" and units["numerics.model"] == "text"
    assert units["filling.mass_ratio"] == units["contacts.particle_particle.friction"] == "1"
    assert field_unit("numerics.gravity") == "m/s^2"
    assert field_unit("youngs_modulus", WallMaterial) == "Pa"
    units["excitation.frequency"] = "changed"                      # a fresh dict each call
    assert config_units()["excitation.frequency"] == "Hz"
    with pytest.raises(ValueError, match="DamperConfig has no field 'particle.density'"):
        field_unit("particle.density")


def _sections_of(obj, prefix=""):
    """(dotted prefix, section object) for obj and every section inside it."""
    yield prefix, obj
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from _sections_of(value, f"{prefix}{f.name}.")


def test_the_units_agree_with_those_the_range_checks_name():
    """Every field with a physical unit refuses -1 naming that same unit (the validation's
    own text, refdem.model._validate.check_range): the metadata cannot drift from it."""
    from refdem.model._validate import ParameterError
    from refdem.model.params import config_units
    from refdem.model.presets import saeki2005
    units = config_units()
    checked = []
    sections = [*_sections_of(saeki2005()), ("wall.", WallMaterial(2.0e9, 0.3))]
    for prefix, obj in sections:
        for f in dataclasses.fields(obj):
            unit = units.get(prefix + f.name, f.metadata.get("unit"))
            if unit in (None, "1", "text", "bool") or dataclasses.is_dataclass(getattr(obj, f.name)):
                continue
            with pytest.raises(ParameterError) as info:
                dataclasses.replace(obj, **{f.name: -1.0})
            assert info.value.allowed.endswith(f"({unit})"), (prefix + f.name, info.value.allowed)
            checked.append(prefix + f.name)
    assert {"excitation.frequency", "primary.damping", "particle.material.density",
            "contacts.slip_speed", "numerics.transient", "wall.youngs_modulus"} <= set(checked)
