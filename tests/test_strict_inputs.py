"""Strict inputs and versioned files (issue 13, item 5): wrong-typed values, strict
configuration files with a format version, versioned and corrupt result files, the
explicit stability limit of the time step, absurd scenes and binary_impact's refusal."""

import copy
import json
import math
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from refdem.cli.main import main
from refdem.model._validate import ParameterError, check_int, check_range
from refdem.model.contact.laws import damping_coefficient
from refdem.model.contact.timestep import contact_time, max_stable_alpha, stable_time_step
from refdem.model.impact import LineScene, LineState, binary_impact, line_forces, line_step
from refdem.model.params import CONFIG_FORMAT, MAX_STEPS, DamperConfig
from refdem.model.presets import saeki2005
from refdem.run.results import RESULT_FORMAT, ResultFileError, SimulationResult

NUMERIC = {"float", "float | None", "int", "int | None"}


def numeric_fields(obj=None, prefix=""):
    """(dotted key, "Class.field") of every numeric field of the configuration."""
    obj = saeki2005() if obj is None else obj
    out = []
    for f in fields(obj):
        value = getattr(obj, f.name)
        if is_dataclass(value):
            out += numeric_fields(value, f"{prefix}{f.name}.")
        elif f.type in NUMERIC:
            out.append((f"{prefix}{f.name}", f"{type(obj).__name__}.{f.name}"))
    return out


FIELDS = numeric_fields()


def with_value(data: dict, key: str, value) -> dict:
    data = copy.deepcopy(data)
    *path, last = key.split(".")
    node = data
    for p in path:
        node = node[p]
    node[last] = value
    if key == "filling.mass_ratio":
        node["per_cavity"] = None
    elif key == "filling.per_cavity":
        node["mass_ratio"] = None
    return data


# --- a bool, a string, a list are not numbers ------------------------------------------

def test_every_section_has_numeric_fields_to_check():
    sections = {key.split(".")[0] for key, _ in FIELDS}
    assert sections == {"primary", "excitation", "cavities", "particle", "contacts", "filling",
                        "numerics"}
    assert len(FIELDS) >= 25


wrong = st.one_of(st.booleans(), st.sampled_from([np.True_, np.False_]),
                  st.text(max_size=8), st.sampled_from(["1e-5", "3", "0.5", "inf", b"1"]),
                  st.lists(st.floats(0.1, 10.0), max_size=3), st.just([[1.0]]),
                  st.just({"value": 1.0}))


@settings(max_examples=150, deadline=None)
@given(field=st.sampled_from(FIELDS), value=wrong)
def test_wrong_typed_value_is_refused_naming_the_field(field, value):
    key, name = field
    data = with_value(saeki2005().to_dict(), key, value)
    with pytest.raises(ParameterError) as info:
        DamperConfig.from_dict(data)
    exc = info.value
    assert exc.field == name, (key, value, str(exc))
    assert str(exc).startswith(f"{name} = {value!r} is not allowed: must be ")
    assert f"(got {type(value).__name__})" in str(exc)
    assert "\n" not in str(exc)
    # replace() (the --set path) checks the same
    with pytest.raises(ParameterError) as info:
        saeki2005().replace(**{key: value})
    assert info.value.field == name


def test_messages_name_the_type():
    with pytest.raises(ParameterError) as info:
        saeki2005().replace(**{"excitation.frequency": True})
    assert str(info.value) == ("Excitation.frequency = True is not allowed: must be a real "
                               "number (got bool)")
    with pytest.raises(ParameterError, match=r"Numerics.dt = '1e-5' .* \(got str\)"):
        DamperConfig.from_dict(with_value(saeki2005().to_dict(), "numerics.dt", "1e-5"))
    with pytest.raises(ParameterError, match=r"a scalar, not a list"):
        saeki2005().replace(**{"excitation.frequency": [8.3]})
    with pytest.raises(ParameterError, match=r"Cavities.count = True .* integer \(got bool\)"):
        saeki2005().replace(**{"cavities.count": True})


def test_function_arguments_keep_taking_arrays_and_numbers():
    np.testing.assert_array_equal(check_range("v", [1.0, 2.0], 0.0), [1.0, 2.0])
    assert check_range("v", np.float32(2.0)) == 2.0 and check_range("v", 3) == 3.0
    assert check_range("v", np.array(2.0), scalar=True) == 2.0
    assert check_int("n", 3.0) == 3 and check_int("n", np.int64(4)) == 4
    for bad in (True, np.bool_(False), "1", [1.0, "2"], np.array([True, False]), b"1"):
        with pytest.raises(ParameterError, match="must be a real number"):
            check_range("v", bad)
    for bad in (True, "3", 2.5, [3]):
        with pytest.raises(ParameterError, match="must be an integer"):
            check_int("n", bad)
    with pytest.raises(ParameterError, match="scalar"):
        check_range("v", [1.0], scalar=True)
    assert saeki2005().replace(**{"excitation.frequency": 9}).excitation.frequency == 9.0


# --- strict configuration files ---------------------------------------------------------

def test_to_dict_is_unchanged_and_the_file_dict_carries_the_format():
    cfg = saeki2005()
    assert "format" not in cfg.to_dict()
    assert list(cfg.to_dict()) == [f.name for f in fields(cfg)]
    data = cfg.to_file_dict()
    assert data["format"] == CONFIG_FORMAT == "refdem-config-3"
    assert DamperConfig.from_dict(json.loads(json.dumps(data))) == cfg
    assert DamperConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.parametrize("change, message, field", [
    (lambda d: d.pop("numerics"), "missing section 'numerics'", "DamperConfig.numerics"),
    (lambda d: d.__setitem__("version", 99), "unknown key 'version'", "DamperConfig.version"),
    (lambda d: d["numerics"].pop("duration"), "numerics: missing key 'duration'",
     "Numerics.duration"),
    (lambda d: d["contacts"]["particle_wall"].__setitem__("alpah", 0.1),
     "contacts.particle_wall: unknown key 'alpah'; allowed: stiffness, alpha, friction",
     "ContactParams.alpah"),
    (lambda d: d["particle"]["material"].pop("density"),
     "particle.material: missing key 'density'", "ParticleMaterial.density"),
    (lambda d: d["excitation"].update(freq=8.0, amp=1.0), "unknown keys 'freq', 'amp'",
     "Excitation.freq"),
    (lambda d: d.__setitem__("format", "refdem-config-99"),
     "written by a newer refdem (format 'refdem-config-99'); this refdem reads refdem-config-1, "
     "refdem-config-2, refdem-config-3",
     "DamperConfig.format"),
    (lambda d: d.__setitem__("format", 1), "not a refdem configuration format",
     "DamperConfig.format"),
    (lambda d: d.__setitem__("cavities", [5, 0.03, 0.03]), "cavities = [5, 0.03, 0.03] is not "
     "allowed: must be a JSON object", "Cavities"),
])
def test_from_dict_refuses_unknown_and_names_missing_keys(change, message, field):
    data = saeki2005().to_file_dict()
    change(data)
    with pytest.raises(ParameterError) as info:
        DamperConfig.from_dict(data)
    assert message in str(info.value) and info.value.field == field
    assert "\n" not in str(info.value)


def test_every_committed_configuration_still_loads():
    root = Path(__file__).resolve().parents[1]
    files = sorted((root / "refdem/backends/conformance/golden").glob("*.json"))
    files += sorted((root / "docs/figures").glob("*.json"))
    found = 0

    def walk(obj):
        nonlocal found
        if isinstance(obj, dict):
            if "primary" in obj and "numerics" in obj:
                DamperConfig.from_dict(obj)
                found += 1
                return
            for v in obj.values():
                walk(v)
        elif isinstance(obj, list):
            for v in obj:
                walk(v)
    for path in files:
        walk(json.loads(path.read_text()))
    assert found >= 20


# --- versioned results and corrupt files ------------------------------------------------

def fake_result(config=None):
    t = np.linspace(0.0, 0.1, 11)
    snap = {"t": 0.05, "pos": np.zeros((2, 3)), "vel": np.ones((2, 3)), "omega": np.zeros((2, 3))}
    return SimulationResult(config or saeki2005(), t, np.sin(t), np.cos(t), t ** 2, energy=t,
                            energy_residual=0 * t, snapshots=[snap], rms_x=1e-3, dt=2e-6)


def test_result_round_trip_and_format(tmp_path):
    path = fake_result().save(tmp_path / "run.npz")
    back = SimulationResult.load(path)
    assert back.config == saeki2005() and back.rms_x == 1e-3
    np.testing.assert_array_equal(back.snapshots[0]["vel"], np.ones((2, 3)))
    with np.load(path) as data:
        assert json.loads(str(data["meta"]))["format"] == RESULT_FORMAT == "refdem-result-1"


def _rewrite_meta(path, out, change):
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    change(meta)
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(out, **arrays)
    return out


@pytest.mark.parametrize("change, message", [
    (lambda m: m.__setitem__("format", "refdem-result-99"),
     "written by a newer refdem (format 'refdem-result-99'); this refdem reads refdem-result-1"),
    (lambda m: m.pop("format"), "not a refdem result (format None"),
    (lambda m: m.pop("ledger"), "not a complete refdem result (no 'ledger'"),
    (lambda m: m["config"].__setitem__("version", 2), "its configuration is refused: "
     "configuration: unknown key 'version'"),
])
def test_result_metadata_is_checked(tmp_path, change, message):
    path = _rewrite_meta(fake_result().save(tmp_path / "run.npz"), tmp_path / "bad.npz", change)
    with pytest.raises(ResultFileError) as info:
        SimulationResult.load(path)
    assert str(info.value).startswith(f"{path}: ") and message in str(info.value)


def test_truncated_or_corrupt_result_is_one_error_naming_the_file(tmp_path):
    blob = fake_result().save(tmp_path / "run.npz").read_bytes()
    bad = tmp_path / "bad.npz"
    for n in (0, 1, 100, len(blob) // 2, len(blob) - 22, len(blob) - 1):
        bad.write_bytes(blob[:n])
        with pytest.raises(ResultFileError) as info:
            SimulationResult.load(bad)
        assert str(info.value).startswith(f"{bad}: truncated or corrupt file")
    flipped = bytearray(blob)
    flipped[len(blob) // 3] ^= 0xFF
    bad.write_bytes(bytes(flipped))
    with pytest.raises(ResultFileError, match=str(bad)):
        SimulationResult.load(bad)
    with np.load(tmp_path / "run.npz") as data:
        arrays = {k: data[k] for k in data.files if k != "x"}
    np.savez(bad, **arrays)
    with pytest.raises(ResultFileError, match="not a complete refdem result .*x"):
        SimulationResult.load(bad)
    arrays["meta"] = np.array("{not json")
    arrays["x"] = arrays["t"]
    np.savez(bad, **arrays)
    with pytest.raises(ResultFileError, match="corrupt metadata"):
        SimulationResult.load(bad)
    with pytest.raises(ResultFileError, match="no such file"):
        SimulationResult.load(tmp_path / "missing.npz")


# --- the explicit stability limit ---------------------------------------------------------

def amplification(W, G):
    """The one-step matrix of velocity Verlet with the force at the predicted velocity for
    a = -omega^2 x - gamma v, on (x, v dt, a dt^2); W = omega dt, G = gamma dt."""
    cols = []
    for x, v, a in np.eye(3):
        vh = v + 0.5 * a
        x1 = x + vh
        a1 = -W * W * x1 - G * (vh + 0.5 * a)
        cols.append([x1, vh + 0.5 * a1, a1])
    return np.array(cols).T


@pytest.mark.parametrize("zeta", [0.0, 0.03, 0.4, 1.0, 4.0, 400.0])
def test_stability_limit_is_the_spectral_radius_crossing(zeta):
    W = 2.0 / (np.sqrt(1.0 + 4.0 * zeta ** 2) + 2.0 * zeta)      # W^2/4 + 2 zeta W = 1
    radius = [max(abs(np.linalg.eigvals(amplification(w, 2 * zeta * w)))) for w in
              np.linspace(1e-3, 1.0, 200) * W]
    assert max(radius) <= 1.0 + 1e-9           # stable all the way up to the limit
    assert max(abs(np.linalg.eigvals(amplification(1.01 * W, 2 * zeta * 1.01 * W)))) > 1.0
    # the formula: dt = 2/(gamma + sqrt(gamma^2 + omega^2)) at the overlap the impact reaches
    m, K, v = 6.7295e-5, 1e7, 1.0
    alpha = zeta * 2.0 * np.sqrt(1.5)
    dt = stable_time_step(m, K, v, alpha)
    d_el = (1.25 * m * v * v / K) ** 0.4
    d_damp = (1.25 * m * v / max(alpha * np.sqrt(m * K), 1e-300)) ** 0.8
    omega = np.sqrt(1.5 * K * np.sqrt(min(d_el, d_damp)) / m)
    assert dt * omega == pytest.approx(W, rel=1e-12)


def test_stability_limit_matches_the_documented_elastic_value():
    m, K, v = 6.7295e-5, 1e7, 1.0
    t_c = contact_time(m, K, v)
    assert stable_time_step(m, K, v) / t_c == pytest.approx(2 / 4.0302, rel=1e-4)
    assert stable_time_step(m, K, v, 0.077) / t_c == pytest.approx(0.466, abs=1e-3)
    assert stable_time_step(m, K, v, 1.0) / t_c == pytest.approx(0.2355, abs=1e-3)
    a = max_stable_alpha(m, K, v, 0.1 * t_c)
    assert stable_time_step(m, K, v, a) == pytest.approx(0.1 * t_c, rel=1e-9)
    assert max_stable_alpha(m, K, v, 0.6 * t_c) == 0.0


@pytest.mark.parametrize("m, K, v", [(6.7295e-5, 1e7, 1.0), (1e-3, 1e5, 1e-3), (1e-6, 1e9, 10.0)])
def test_omega_max_t_c_is_the_closed_form_4_0302(m, K, v):
    """docs/theory.md Sec. 3.4: omega_max t_c = 4.0302 at any (m_eff, K, v), so dt < 0.496 t_c.
    Derived here, independently of refdem: the tangent stiffness (3/2) K delta_max^(1/2) at the
    elastic peak delta_max = (5 m v^2/(4 K))^(2/5) gives omega_max = sqrt(3/2) (5/4)^(1/10)
    (K/m)^(2/5) v^(1/5), and t_c = 2 (2/5) B(2/5, 1/2) (5/4)^(2/5) (m/K)^(2/5) v^(-1/5)
    (Sec. 3.3), so omega_max t_c = (4/5) B(2/5, 1/2) sqrt(15/8) = 4.030245528... for every
    (m, K, v). refdem's contact time times this omega_max, and 2/(stable_time_step/t_c), are
    that number to 1e-12 (measured 9e-16 and 1.1e-15); the documented digits to their last
    place (4.0302, 0.496)."""
    from scipy.special import beta
    closed = 0.8 * beta(0.4, 0.5) * np.sqrt(15.0 / 8.0)
    assert closed == pytest.approx(4.0302, abs=5e-5)
    assert 2.0 / closed == pytest.approx(0.496, abs=5e-4)
    t_c = contact_time(m, K, v)
    assert t_c == pytest.approx(0.8 * beta(0.4, 0.5) * 1.25 ** 0.4 * (m / K) ** 0.4 * v ** -0.2,
                                rel=1e-12)
    d_max = (1.25 * m * v * v / K) ** 0.4
    omega_max = np.sqrt(1.5 * K * np.sqrt(d_max) / m)
    assert omega_max * t_c == pytest.approx(closed, rel=1e-12)
    assert stable_time_step(m, K, v) / t_c == pytest.approx(2.0 / closed, rel=1e-12)


def impact_run(alpha, dt, m=6.7295e-5, K=1e7, v=1.0, steps=3000):
    """A damped floor impact (attraction allowed) with line_step; (steps taken, the largest
    speed after the first step, the overlap at the end)."""
    line = LineScene(np.array([K]), np.array([damping_coefficient(alpha, m, K)]),
                     np.array([1.0 / m]), np.zeros(1), np.array([dt]), False)
    state = LineState(np.zeros(1), np.zeros(1), np.array([v]), np.zeros(1))
    forces, top = line_forces(state, line), 0.0
    for k in range(steps):
        state, forces = line_step(state, forces, line)
        top = max(top, abs(state.v1[0]))
        if forces.overlap[0] <= 0.0:
            break
    return k + 1, top, forces.overlap[0]


@pytest.mark.parametrize("alpha", [5.0, 30.0, 300.0])
def test_impact_just_below_the_limit_is_stable_and_above_blows_up(alpha):
    m, K, v = 6.7295e-5, 1e7, 1.0
    limit = stable_time_step(m, K, v, alpha)
    steps, top, overlap = impact_run(alpha, 0.98 * limit)
    # overdamped (alpha > sqrt 5): the overlap creeps back, never below 0, never faster than v
    assert steps == 3000 and overlap > 0.0 and top < v
    steps, top, overlap = impact_run(alpha, 1.5 * limit)
    assert steps < 10 and top > 2.0 * v       # the step amplifies: energy created, spurious exit


# --- the time step of a configuration -----------------------------------------------------

def test_config_dt_above_the_limit_is_refused_unless_forced():
    cfg = saeki2005()
    check = cfg.check_time_step()
    assert check.dt == check.dt_rule == cfg.time_step() and check.warning() is None
    assert check.dt_limit / (50 * check.dt_rule) == pytest.approx(0.466, abs=2e-3)
    big = cfg.replace(**{"numerics.dt": 1.1 * check.dt_limit})
    with pytest.raises(ParameterError) as info:
        big.check_time_step()
    assert info.value.field == "Numerics.dt" and "stability limit" in str(info.value)
    assert big.check_time_step(force=True).dt == big.numerics.dt
    # above the rule's step but stable: accepted, with a warning that says by how much
    slow = cfg.replace(**{"numerics.dt": 3.7 * check.dt_rule})
    text = slow.check_time_step().warning()
    assert "is 3.7 times the rule's step" in text and "resolved by 13.5 steps" in text
    # the rule's own step unstable for a large alpha: names alpha and the remedy
    damped = cfg.replace(**{"contacts.particle_particle.alpha": 2.0,
                            "numerics.steps_per_contact": 5})
    with pytest.raises(ParameterError, match=r"ContactParams.alpha = 2.0 .* steps_per_contact >"):
        damped.check_time_step()


def test_absurd_stiffness_and_duration_are_refused_with_the_numbers():
    cfg = saeki2005()
    assert cfg.check_step_count(5.0) < 1e7
    stiff = cfg.replace(**{"contacts.particle_particle.stiffness": 1e300})
    with pytest.raises(ParameterError, match=r"e\+123 steps of dt = .*e-123 s") as info:
        stiff.check_step_count(5.0)
    assert info.value.field == "ContactParams.stiffness"
    long = cfg.replace(**{"numerics.duration": 1e9})
    with pytest.raises(ParameterError,
                       match=r"Numerics.duration = 1000000000.0 .* use a duration <= 2.19e\+04 s"):
        long.check_step_count(5.0)
    assert MAX_STEPS == 1e10


# --- binary_impact ------------------------------------------------------------------------

def test_binary_impact_refuses_an_unstable_damping():
    with pytest.raises(ParameterError) as info:
        binary_impact(1.3e7, 1.346e-4, 1000, 1.0)
    exc = info.value
    assert exc.field == "alpha" and exc.value == 1000.0
    a_max = max_stable_alpha(1.346e-4, 1.3e7, 1.0, contact_time(1.346e-4, 1.3e7, 1.0) / 500)
    assert f"must be <= {a_max:.4g}" in str(exc) and 400 < a_max < 600
    with pytest.raises(ParameterError, match=r"impact 1"):
        binary_impact(1.3e7, 1.346e-4, np.array([0.1, 1000.0]), 1.0)
    e = binary_impact(1.3e7, 1.346e-4, 0.9 * a_max, 1.0, no_attraction=True).restitution
    assert abs(e) < 0.2                     # accepted, and no energy created


# --- through the command line -------------------------------------------------------------

def _one_line(capsys):
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    return err


def test_cli_refuses_a_bool_for_a_number(capsys):
    assert main(["run", "--set", "excitation.frequency=true", "--dump-config", "-"]) == 2
    err = _one_line(capsys)
    assert err.startswith("refdem run: error: Excitation.frequency = True is not allowed")
    assert "(got bool)" in err and "--set excitation.frequency=true" in err


def test_cli_config_truncated_npz_or_corrupt_json_is_one_line(tmp_path, capsys):
    blob = fake_result().save(tmp_path / "run.npz").read_bytes()
    bad = tmp_path / "truncated.npz"
    bad.write_bytes(blob[: len(blob) // 2])
    assert main(["run", "--config", str(bad), "--dump-config", "-"]) == 2
    assert str(bad) in _one_line(capsys)
    js = tmp_path / "cut.json"
    js.write_text(json.dumps(saeki2005().to_file_dict())[:200])
    assert main(["run", "--config", str(js), "--dump-config", "-"]) == 2
    assert "corrupt or truncated JSON" in _one_line(capsys)
    js.write_text(json.dumps({**saeki2005().to_file_dict(), "format": "refdem-config-99"}))
    assert main(["run", "--config", str(js), "--dump-config", "-"]) == 2
    assert "written by a newer refdem" in _one_line(capsys)


def test_cli_refuses_absurd_stiffness_and_unstable_dt_before_running(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["run", "--set", "contacts.particle_particle.stiffness=1e300",
                 "--out", str(out)]) == 2
    assert "e-123 s" in _one_line(capsys)
    assert main(["run", "--dt", "1e-4", "--out", str(out)]) == 2
    assert "Numerics.dt = 0.0001 is out of range" in _one_line(capsys)
    assert not out.exists()


# --- the primary system's own stability limit (issue: a stiffness that passes, then explodes) ---

def _primary_growth(cfg, dt, steps=400):
    """|x| after ``steps`` velocity-Verlet steps of the model's own integrator, the primary
    system started at x = 1 mm with one grain floating on the cavity axis (no gravity, no
    contact): the primary alone, as refdem.model.integrate steps it."""
    from refdem.model.integrate import INTEGRATORS
    from refdem.model.neighbors import VerletList
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    scene = scene_from_configs([cfg], dt)
    state = State(0.0, np.array([[1e-3, 0.5 * cfg.cavities.height, 0.0]]), np.zeros((1, 3)),
                  np.zeros((1, 3)), np.array([1e-3]), np.zeros(1), np.zeros(1, np.int64),
                  np.zeros(1, np.int64))
    vv = INTEGRATORS["velocity_verlet"]
    nl = VerletList.for_scene(scene, 0.1)
    forces = vv.init(state, scene, nl)
    from refdem.model.errors import SimulationError
    for _ in range(steps):
        try:
            state, forces = vv.step(state, forces, scene, nl)
        except SimulationError:      # the cavity left its grain behind: it has blown up
            return math.inf
    return abs(float(state.x[0]))


@pytest.mark.parametrize("damping", [0.0, 0.877, 200.0])
def test_primary_step_limit_is_where_the_models_integrator_turns_unstable(damping):
    base = saeki2005(n_cavities=1, per_cavity=1, amplitude=0.0, gravity=0.0,
                     model="reduced").replace(**{"primary.damping": damping})
    dt = base.time_step()
    k = 4.0 * (base.primary.mass - damping * dt) / dt ** 2       # the limit at this dt
    below = base.replace(**{"primary.stiffness": 0.98 * k})
    above = base.replace(**{"primary.stiffness": 1.02 * k})
    assert below.primary_step_limit() > dt > above.primary_step_limit()
    assert _primary_growth(below, dt) < 2e-3                     # bounded
    assert _primary_growth(above, dt) > 1.0                      # grows without bound
    below.check_time_step()
    with pytest.raises(ParameterError, match=r"PrimarySystem.stiffness = .* must be < ") as err:
        above.check_time_step(force=True)                        # force is for the contacts
    assert err.value.field == "PrimarySystem.stiffness"


def test_cli_refuses_a_primary_stiffness_the_step_cannot_integrate(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["run", "--model", "reduced", "--cavities", "1", "--per-cavity", "5",
                 "--duration", "0.01", "--no-progress", "--set", "primary.stiffness=1e30",
                 "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert "PrimarySystem.stiffness = 1e+30 is out of range: must be < 1.103e+12 N/m" in line
    assert "primary.stiffness" in line and not out.exists()
    # the prescribed model integrates no primary system: its stiffness does not matter
    assert saeki2005(model="prescribed").replace(
        **{"primary.stiffness": 1e30}).primary_step_limit() == float("inf")
