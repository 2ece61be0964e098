"""`refdem bench shortcuts --quick`: every shortcut is measured, the exact ones are exact.

No assertion on speed (shared, noisy machines: docs/performance.md reads the
numbers); the assertions are on what must hold whatever the load: the
exact shortcuts change no trajectory, the full model's force is the sum of
the reduced systems' beds, the flat wall's constant is Eq. (10)'s.
"""

import json
import math

import pytest

from refdem.cli.bench import cmd_bench
from refdem.studies import harness
from refdem.studies import shortcuts as bench_shortcuts
from refdem.model.contact import cylinder_stiffness_factor


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    cache = tmp_path_factory.mktemp("refdem-cache")
    out = tmp_path_factory.mktemp("out") / "shortcuts.json"
    mp = pytest.MonkeyPatch()
    mp.setenv("REFDEM_CACHE", str(cache))
    try:
        assert cmd_bench(["shortcuts", "--quick", "--output", str(out)]) == 0
    finally:
        mp.undo()
    return json.loads(out.read_text())


def by_name(result):
    return {s["name"]: s for s in result["shortcuts"]}


def test_every_shortcut_is_measured_with_speed_and_error(result):
    assert result["format"] == "refdem-bench-shortcuts-1"
    assert "commit" in result["git"] and result["machine"]["nproc"] >= 1
    s = by_name(result)
    assert set(s) == {"mu0", "lid", "lid-skip", "side", "reduced", "flat"}
    for item in s.values():
        sp = item["speed"]
        for key in ("median_step_with_s", "median_step_without_s", "gain", "gain_paired_median"):
            assert math.isfinite(sp[key]) and sp[key] > 0, (item["name"], key)
    sc = result["scene"]
    assert sc["cavities"] == 2 and sc["grains_per_cavity"] == 32
    assert result["error_window"]["exact"]["steps"] == sc["window_steps"] == 200


def test_exact_shortcuts_change_no_trajectory(result):
    s = by_name(result)
    for name in ("mu0", "lid", "lid-skip", "side"):
        err = s[name]["error"]
        assert err["max_position_difference_over_r"] == 0.0, name
        assert err["primary_force_difference_relative"] == 0.0, name


def test_reduced_model_error_is_measured_against_the_full_model(result):
    err = by_name(result)["reduced"]["error"]
    scale = result["scene"]["rms_force_scale_n"]
    assert scale > 0
    # the full model's force is the sum of the beds' (prescribed motion): to round-off
    assert err["full_equals_mean_of_reduced_max_abs_n"] < 1e-12 * scale
    p = err["mean_power_w"]
    assert p["mean"] > 0 and math.isfinite(p["sd_relative"])
    assert math.isfinite(err["rms_force_bias_relative"]) and err["rms_force_bias_stderr"] > 0
    # the reduced model's mean power is N_U times one bed's, and their mean is the full
    # model's: the sum of the beds' forces on the (common, prescribed) cavity motion,
    # accumulated apart from the per-bed powers
    ex = result["error_window"]["exact"]
    assert ex["full_model_mean_power_w"] > 0
    assert p["mean"] == pytest.approx(ex["full_model_mean_power_w"], rel=1e-9)


def test_flat_wall_shortcut_uses_eq_10_and_keeps_the_time_step(result):
    fl = by_name(result)["flat"]
    # quick case: R = 0.015 m, r = 0.003 m
    assert fl["error"]["side_wall_k_ratio"] == pytest.approx(cylinder_stiffness_factor(0.003, 0.015))
    # the rule's dt is set by the particle-particle contact, so flat walls buy no step
    assert fl["speed"]["dt_gain"] == pytest.approx(1.0)
    for key in ("mean_power", "rms_force"):
        d = fl["error"][key]
        assert math.isfinite(d["relative_difference_mean"]) and len(d["per_packing"]) == 2


@pytest.mark.parametrize("args, name, value", [
    (["--window-periods", "0"], "--window-periods", "0.0"),
    (["--window-periods", "-1"], "--window-periods", "-1.0"),
    (["--warmup-periods", "-0.5"], "--warmup-periods", "-0.5"),
    (["--frequency", "0"], "--frequency", "0.0"),
    (["--frequency", "nan"], "--frequency", "nan"),
    (["--amplitude", "-0.01"], "--amplitude", "-0.01"),
    (["--block", "0"], "--block", "0"),
    (["--repeats", "-2"], "--repeats", "-2"),
])
def test_bad_settings_raise_value_error_naming_the_option_and_value(args, name, value):
    with pytest.raises(ValueError, match=rf"^{name} = {value} is out of range"):
        bench_shortcuts.settings_from(harness.study_parser(bench_shortcuts).parse_args(args))


def test_a_window_shorter_than_one_step_is_refused_before_any_packing(capsys):
    # the default case's dt is ~1e-5 s: 1e-9 periods at 8.3 Hz round to 0 steps
    assert bench_shortcuts.main(["--window-periods", "1e-9"]) == 2
    err = capsys.readouterr().err
    assert "--window-periods = 1e-09 is out of range: must be >" in err


def _wall_scene_and_states():
    """A batch of 3 systems with unlike cavities (radius, lid) and states whose grains
    touch the side wall, floor and lid, none of them, or only the floor (lid out of reach)."""
    import numpy as np

    from refdem.model.presets import saeki2005
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    configs = [saeki2005(n_cavities=1, per_cavity=8, radius=R, height=H, steps_per_contact=10.0)
               for R, H in ((0.015, 0.03), (0.02, 0.025), (0.015, 0.02))]
    scene = scene_from_configs(configs, configs[0].time_step())
    r = scene.r
    rng = np.random.default_rng(11)
    n = 600
    group = rng.integers(0, 3, n).astype(np.int64)
    system = group.copy()
    x = np.array([0.004, -0.002, 0.0])
    R, H = scene.cavity_radius[group], scene.lid_height[group]
    rho = rng.uniform(0.0, R - r + 0.4 * r)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    pos = np.column_stack([x[system] + rho * np.cos(phi), rng.uniform(r - 0.4 * r, H - r + 0.4 * r),
                           rho * np.sin(phi)])
    pos[0] = [x[0], 0.5 * scene.lid_height[0], 0.0]           # on the axis
    zeros = np.zeros((n, 3))
    states = {"side, floor and lid": State(0.0, pos, zeros, zeros, x, np.zeros(3), system, group)}
    # no wall touched: every grain well inside its cavity
    inside = pos.copy()
    inside[:, 0] = x[system] + 0.5 * (pos[:, 0] - x[system]) * (R - r) / np.maximum(R, rho)
    inside[:, 2] = 0.5 * pos[:, 2] * (R - r) / np.maximum(R, rho)
    inside[:, 1] = 2 * r
    states["no contact"] = State(0.0, inside, zeros, zeros, x, np.zeros(3), system, group)
    # a low bed: the lid out of reach of every grain (lid-skip skips the test), floor touched
    low = pos.copy()
    low[:, 1] = np.minimum(pos[:, 1], np.min(scene.lid_height) - 2 * r)
    states["lid out of reach"] = State(0.0, low, zeros, zeros, x, np.zeros(3), system, group)
    return scene, states


@pytest.mark.parametrize("variant", sorted(bench_shortcuts.WALL_VARIANTS))
def test_wall_variants_give_the_model_s_contacts_in_its_order(variant):
    """Each variant of the study is refdem.model.geometry.wall_contacts without one filter:
    the same contacts (particle, overlap, normal, kind), bit for bit, in the same order."""
    import functools

    import numpy as np

    from refdem.model.forces import compute_forces
    from refdem.model.geometry import wall_contacts
    from refdem.model.neighbors import VerletList
    from refdem.model.scene import ContactKind, side_wall_kind
    fn = bench_shortcuts.WALL_VARIANTS[variant]
    scene, states = _wall_scene_and_states()
    for what, state in states.items():
        ref, got = wall_contacts(state, scene), fn(state, scene)
        assert got._fields == ref._fields
        for name, a, b in zip(ref._fields, ref, got):
            assert a.dtype == b.dtype and a.shape == b.shape, (what, name)
            assert np.array_equal(a, b), (what, name)
        flat = ref.kind == ContactKind.FLAT_WALL
        y, H = state.pos[ref.particle, 1], scene.lid_height[state.group[ref.particle]]
        lid, floor = np.count_nonzero(flat & (y > 0.5 * H)), np.count_nonzero(flat & (y < 0.5 * H))
        if what == "side, floor and lid":
            # every kind of wall contact is there to compare: each cavity's side wall, floor, lid
            assert set(ref.kind[~flat]) == {int(side_wall_kind(g)) for g in range(3)}
            assert lid > 5 and floor > 5
        if what == "no contact":
            assert len(ref.particle) == 0
        if what == "lid out of reach":
            assert lid == 0 and floor > 5
            assert np.max(state.pos[:, 1]) < np.min(scene.lid_height) - scene.r
        # through compute_forces' walls= argument: the same forces
        pairs = VerletList.for_scene(scene, 0.2).update(state.relative_positions(), state.group)
        fa = compute_forces(state, scene, pairs)
        fb = functools.partial(compute_forces, walls=fn)(state, scene, pairs)
        for name, a, b in zip(fa._fields, fa, fb):
            assert np.array_equal(a, b), (what, name)
