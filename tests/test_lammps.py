"""The LAMMPS export (refdem.interop.lammps): the mapping's numbers, and LAMMPS runs of them.

Pure tests (always run): conversions round-trip, the Tsuji polynomial is
inverted exactly, the script and data file carry the mapped numbers, a
coupled model is refused. LAMMPS tests (skipped when no LAMMPS executable
is installed, e.g. in CI without ``apt-get install lammps``): binary impacts
run by LAMMPS from the exported contact lines give refdem's restitution,
contact time and peak overlap (refdem.model.impact.binary_impact) for grain-grain,
grain-floor and grain-cylinder-side contacts, and a whole exported scene
without friction follows refdem's kinetic energy.
"""

import math
import re

import numpy as np
import pytest

from refdem.interop import lammps as L
from refdem.model.contact import cylinder_stiffness_factor, restitution_from_alpha
from refdem.model.contact.damping import lammps_tsuji_alpha
from refdem.model.contact.laws import FRICTION_RAMP_FACTOR, ROLLING_SPHERE_MASS_FACTOR
from refdem.model.impact import binary_impact
from refdem.model.presets import saeki2005, table1_contact_model

LAMMPS = L.find_lammps()
#: the LAMMPS tests need an executable with the GRANULAR package (pair_style granular,
#: fix wall/gran/region granular, fix nve/sphere), as refdem.interop.lammps.lammps_info reports it
LAMMPS_GRANULAR = LAMMPS is not None and L.lammps_info(LAMMPS)["granular"]
needs_lammps = pytest.mark.skipif(
    not LAMMPS_GRANULAR,
    reason="no LAMMPS executable (lmp, lmp_serial, lmp_mpi or $REFDEM_LAMMPS) with the GRANULAR "
           "package installed: apt-get install lammps" if LAMMPS is None else
           f"{LAMMPS} has no GRANULAR package (pair_style granular, fix wall/gran/region)")

#: LAMMPS vs refdem binary impacts: absolute tolerance on e, relative on t_c and peak overlap.
#: Measured (LAMMPS 29 Sep 2021, 500 steps per contact): 8.3e-5 in e (LAMMPS damps at the
#: half-step velocity), 8.6e-5 in t_c and 1.4e-4 in the peak overlap (2.0e-4 in the particle-
#: mass/no-attraction case). 3e-4 sees a 0.25 % error in K (t_c and overlap ~ K^(-2/5): 1e-3).
E_TOL = 3e-4
REL_TOL = 3e-4


def scene_config(**kw):
    return saeki2005(n_cavities=3, per_cavity=320, model="prescribed", **kw)


def tiny_config(**kw):
    """The q32 scene of refdem bench (settles in seconds), prescribed model."""
    return saeki2005(n_cavities=1, per_cavity=32, radius=0.015, steps_per_contact=10.0,
                     model="prescribed", **kw)


# ---------------------------------------------------------------------------
# Pure
# ---------------------------------------------------------------------------

def test_hertz_conversion_round_trips_and_table1_values():
    r = 0.003
    for K, r_eff in ((1.0e7, r / 2), (1.3e7, r), (1.335e7, L.lammps_side_reff(r, 0.03))):
        assert L.hertz_constant(L.hertz_kn(K, r_eff), r_eff) == pytest.approx(K, rel=1e-15)
    # LAMMPS hertz: F = k_n sqrt(R_eff delta) delta == K delta^1.5
    k_n = L.hertz_kn(1.0e7, r / 2)
    assert k_n == pytest.approx(1.0e7 / math.sqrt(0.0015), rel=1e-15)
    delta = 1e-5
    assert k_n * math.sqrt(r / 2 * delta) * delta == pytest.approx(1.0e7 * delta ** 1.5, rel=1e-14)


def test_lammps_side_wall_curvature_against_exact_zeta():
    r, R = 0.003, 0.03
    assert L.lammps_side_reff(r, R) == pytest.approx(1.0 / (1.0 / r - 1.0 / (2.0 * R)), rel=1e-15)
    native = L.lammps_side_factor(r, R)
    exact = cylinder_stiffness_factor(r, R)
    assert native == pytest.approx(1.025978, abs=1e-6)
    assert exact == pytest.approx(1.026928, abs=1e-6)
    assert abs(native / exact - 1.0) < 1e-3  # LAMMPS's -2R curvature is within 0.1 % here
    for R in (0.02, 0.04, 1.0):  # and tends to flat like the exact one
        assert abs(L.lammps_side_factor(r, R) / cylinder_stiffness_factor(r, R) - 1.0) < 3e-3


def test_tsuji_polynomial_is_monotone_and_inverted():
    e = np.linspace(0.0, 1.0, 10001)
    poly = np.asarray(lammps_tsuji_alpha(e))
    assert np.all(np.diff(poly) < 0.0)
    for alpha in (0.001, 0.077, 0.3, 1.0, L.TSUJI_ALPHA_MAX):
        e_in = L.tsuji_input(alpha)
        assert 0.0 <= e_in <= 1.0
        assert float(lammps_tsuji_alpha(e_in)) == pytest.approx(alpha, rel=1e-12, abs=1e-14)
    assert L.tsuji_input(0.077) == pytest.approx(0.858665, abs=1e-6)
    for bad in (0.0, 1.3):
        with pytest.raises(ValueError, match="alpha"):
            L.tsuji_input(bad)


def test_mapping_conventions():
    mp = L.mapping(scene_config())
    assert mp.particle_particle.K_lammps == pytest.approx(1.0e7, rel=1e-14)
    assert mp.floor_lid.K_lammps == pytest.approx(1.3e7, rel=1e-14)
    cm = table1_contact_model()
    from refdem.model.presets import table1_particle
    k_exact = cm.wall_stiffness(table1_particle(), 0.03)
    assert mp.side.K_lammps == pytest.approx(k_exact, rel=1e-14)        # "match"
    native = L.mapping(scene_config(), side_wall="native")
    assert native.side.k_n == native.floor_lid.k_n
    assert native.side.K_lammps == pytest.approx(1.3e7 * L.lammps_side_factor(0.003, 0.03), rel=1e-14)
    # reduced-mass convention: LAMMPS's eta is refdem's alpha; Tsuji's particle mass: x sqrt 2
    assert mp.particle_particle.alpha_lammps == pytest.approx(0.077, rel=1e-15)
    part = L.mapping(scene_config(contacts=table1_contact_model(damping_mass="particle")))
    assert part.particle_particle.alpha_lammps == pytest.approx(0.077 * math.sqrt(2), rel=1e-14)
    assert part.floor_lid.alpha_lammps == pytest.approx(0.077, rel=1e-15)
    # alpha = 0: damping velocity 0, no friction needed
    zero = L.mapping(scene_config(contacts=table1_contact_model().with_(
        particle_particle=table1_contact_model().particle_particle.__class__(1e7, 0.0, 0.0))))
    assert zero.particle_particle.e_input is None
    assert "damping velocity" in zero.particle_particle.normal_words(False)
    with pytest.raises(ValueError, match="side_wall"):
        L.mapping(scene_config(), side_wall="curved")


def test_tangential_damping_equals_refdem_regularisation_at_reference_overlap():
    cfg = scene_config()
    mp = L.mapping(cfg)
    for c in (mp.particle_particle, mp.floor_lid, mp.side):
        c_t = c.x_gamma_t * c.alpha_lammps * math.sqrt(c.m_eff * c.K_lammps) * c.delta_ref ** 0.25
        assert c_t == pytest.approx(ROLLING_SPHERE_MASS_FACTOR * c.m_eff
                                    / (FRICTION_RAMP_FACTOR * mp.dt), rel=1e-12)
        # reference: one grain's weight
        assert c.delta_ref == pytest.approx((mp.mass * 9.81 / c.K_lammps) ** (2 / 3), rel=1e-12)
    impact = L.mapping(cfg, friction_reference="impact")
    assert impact.particle_particle.delta_ref > 100 * mp.particle_particle.delta_ref
    # the configuration's own ramp factor, not the module's default, sets c_t = m_t/(b dt)
    wide = L.mapping(cfg.replace(contacts=cfg.contacts.with_(slip_ramp_factor=8.0)))
    for a, b in ((wide.particle_particle, mp.particle_particle), (wide.side, mp.side)):
        assert a.x_gamma_t == pytest.approx(b.x_gamma_t * FRICTION_RAMP_FACTOR / 8.0, rel=1e-12)
    no_mu = L.mapping(scene_config(contacts=table1_contact_model().with_(
        particle_wall=table1_contact_model().particle_wall.__class__(1.3e7, 0.077, 0.0))))
    assert no_mu.floor_lid.x_gamma_t == 0.0


def _numbers(line):
    return [float(w) for w in line.split() if re.fullmatch(r"-?[0-9.]+(e[-+]?[0-9]+)?", w)]


def test_script_carries_the_mapped_numbers():
    from refdem.model.state import State
    configs = [scene_config(frequency=f) for f in (7.0, 9.0)]
    mp = L.mapping(configs[0])
    n = 4
    pos = np.array([[0.001 * i, 0.003 + 0.006 * i, 0.0] for i in range(2 * n)])
    state = State(0.0, pos, np.zeros_like(pos), np.zeros_like(pos), np.zeros(2), np.zeros(2),
                  np.repeat([0, 1], n), np.repeat([0, 1], n))
    text = L.input_script(configs, state, mp, steps=10)
    lines = text.splitlines()
    pc = next(ln for ln in lines if ln.startswith("pair_coeff"))
    k_n, e_in, x, mu = _numbers(pc)[:4]
    assert L.hertz_constant(k_n, 0.0015) == pytest.approx(1.0e7, rel=1e-15)
    assert restitution_from_alpha(float(lammps_tsuji_alpha(e_in))) == pytest.approx(
        restitution_from_alpha(0.077), abs=1e-12)
    assert mu == 0.52 and x == pytest.approx(mp.particle_particle.x_gamma_t, rel=1e-15)
    side = next(ln for ln in lines if ln.startswith("fix side1"))
    assert "group" not in side and " sys1 " in side and "region side1" in side
    assert L.hertz_constant(_numbers(side)[0], L.lammps_side_reff(0.003, 0.03)) == pytest.approx(
        mp.side.K_lammps, rel=1e-15)
    assert "variable ux1 equal 0.001*cos(56.548667764616276*time)" in lines
    assert "group sys1 id 5:8" in lines
    assert "fix gravity all gravity 9.8100000000000005 vector 0 -1 0" in lines
    assert f"timestep {configs[0].time_step():.17g}" in lines
    assert lines[-1] == "run 10"
    data = L.data_file(state, mp, 0.001).splitlines()
    assert "8 atoms" in data
    atoms = [ln.split() for ln in data[data.index("Atoms # sphere") + 2:data.index("Velocities") - 1]]
    xyz = np.array([[float(v) for v in a[4:7]] for a in atoms])
    expect = pos.copy()
    expect[n:, 2] += mp.spacing
    np.testing.assert_array_equal(xyz, expect)
    assert all(float(a[2]) == 0.006 and float(a[3]) == 1190.0 for a in atoms)


def test_coupled_model_refused():
    with pytest.raises(ValueError, match="prescribed"):
        L.check_exportable(saeki2005())


def test_cli_export(tmp_path, monkeypatch):
    from refdem.cli.main import main
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "exp"
    status = main(["export-lammps", "--per-cavity", "32", "--radius", "0.015", "--cavities", "1",
                   "--set", "numerics.steps_per_contact=10", "--frequencies", "8", "9",
                   "--out", str(out), "--no-progress"])
    assert status == 0
    script = (out / "in.refdem").read_text()
    assert script.count("wall/gran/region") == 4 and "read_data data.refdem" in script
    assert "64 atoms" in (out / "data.refdem").read_text()
    assert "| cylinder side |" in (out / "mapping.md").read_text()
    assert main(["export-lammps", "--out", str(out), "--steps", "-1"]) == 2


# ---------------------------------------------------------------------------
# LAMMPS runs
# ---------------------------------------------------------------------------

@needs_lammps
@pytest.mark.parametrize("kind", L.IMPACT_KINDS)
@pytest.mark.parametrize("speed", [0.1, 1.0])
def test_lammps_impact_matches_binary_impact(kind, speed, tmp_path):
    mp = L.mapping(scene_config())
    c = {"pair": mp.particle_particle, "floor": mp.floor_lid, "side": mp.side}[kind]
    got = L.lammps_impact(mp, kind, speed, tmp_path)
    ref = binary_impact(c.K, c.m_eff, c.alpha, speed)
    assert got.restitution == pytest.approx(ref.restitution, abs=E_TOL)
    assert got.restitution == pytest.approx(restitution_from_alpha(0.077), abs=E_TOL)
    assert got.contact_time == pytest.approx(ref.contact_time, rel=REL_TOL)
    assert got.max_overlap == pytest.approx(ref.max_overlap, rel=REL_TOL)


@needs_lammps
@pytest.mark.parametrize("kind", ["pair", "floor"])
def test_lammps_impact_particle_mass_convention_no_attraction(kind, tmp_path):
    cm = table1_contact_model(damping_mass="particle", no_attraction=True)
    mp = L.mapping(scene_config(contacts=cm))
    c = {"pair": mp.particle_particle, "floor": mp.floor_lid}[kind]
    assert "limit_damping" in c.normal_words(mp.no_attraction)
    got = L.lammps_impact(mp, kind, 0.5, tmp_path)
    ref = binary_impact(c.K, c.m_eff, c.alpha_lammps, 0.5, no_attraction=True)
    assert got.restitution == pytest.approx(ref.restitution, abs=E_TOL)
    assert got.max_overlap == pytest.approx(ref.max_overlap, rel=REL_TOL)
    # the contact time is not compared here: with no_attraction binary_impact ends the contact
    # when the force reaches 0, impact_from_thermo when the overlap does (the force-free drift
    # out of the last overlap adds 4-6 %); it is only checked to be the longer of the two
    assert got.contact_time > ref.contact_time


@needs_lammps
def test_lammps_native_side_wall_uses_minus_2R_curvature(tmp_path):
    """Side-wall contact time with LAMMPS's own curvature: t_c ~ K^(-2/5), K = K_flat sqrt(2R/(2R-r))."""
    match = L.mapping(scene_config())
    native = L.mapping(scene_config(), side_wall="native")
    t_match = L.lammps_impact(match, "side", 0.3, tmp_path / "m").contact_time
    t_native = L.lammps_impact(native, "side", 0.3, tmp_path / "n").contact_time
    expect = (native.side.K_lammps / match.side.K_lammps) ** -0.4
    assert t_native / t_match == pytest.approx(expect, rel=2e-5)
    assert native.side.K_lammps / match.side.K_lammps == pytest.approx(1.025978 / 1.026928, abs=2e-6)


@needs_lammps
def test_exported_scene_without_friction_follows_refdem(tmp_path, monkeypatch):
    """A whole exported scene (32 grains, moving cavity, gravity): kinetic energy within 1e-3."""
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path / "cache"))
    from refdem.studies.lammps import build_refdem_run
    pw = table1_contact_model().particle_wall
    pp = table1_contact_model().particle_particle
    cm = table1_contact_model().with_(particle_particle=pp.__class__(pp.stiffness, pp.alpha, 0.0),
                                      particle_wall=pw.__class__(pw.stiffness, pw.alpha, 0.0))
    cfgs = [tiny_config(contacts=cm)]
    state, scene = L.prescribed_initial_state(cfgs)
    mp = L.mapping(cfgs[0])
    every, total = 100, 600
    script = L.input_script(cfgs, state, mp, steps=total, thermo_every=every)
    out = L.run_lammps(script, tmp_path / "run",
                       files={"data.refdem": L.data_file(state, mp, cfgs[0].excitation.amplitude)})
    rows = L.thermo_rows(out)
    run = build_refdem_run("q32", cfgs, state, scene)
    for k in range(1, total // every + 1):
        run.advance(every)
        ke = 0.5 * scene.m * float(np.sum(run.state.vel ** 2))
        assert rows[k, 0] == k * every
        assert rows[k, 3] == pytest.approx(ke, rel=1e-3)


@needs_lammps
def test_bench_lammps_quick(tmp_path, monkeypatch, capsys):
    """``refdem bench lammps --quick`` runs both codes and writes well-formed JSON (no speed assertion)."""
    import json
    from refdem.cli.bench import cmd_bench
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "lammps.json"
    assert cmd_bench(["lammps", "--quick", "--output", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["format"] == "refdem-bench-lammps-1"
    assert [(r["code"], r["systems"]) for r in data["runs"]] == [
        ("refdem", 1), ("refdem fast", 1), ("refdem", 4), ("refdem fast", 4), ("LAMMPS", 1),
        ("LAMMPS", 4)]
    assert set(data["ratios_by_backend"]) == {"reference", "fast"}
    fa = data["fast_aims"]
    assert fa["single_ratio"] > 0 and fa["batch_ratio"] > 0 and isinstance(fa["batch_met"], bool)
    for r in data["runs"]:
        assert r["particles"] == 32 * r["systems"] and len(r["block_times_s"]) == 2
        assert all(t > 0 for t in r["block_times_s"])
    assert set(data["ratios"]["per_systems"]) == {"1", "4"}
    assert isinstance(data["aim_met"], bool)
    for row in data["impact_check"]:
        assert abs(row["restitution_lammps"] - row["restitution_refdem"]) < E_TOL
    for p in data["plausibility"]:  # same simulated time; kinetic energies of the same order
        assert p["lammps"]["t_s"] == pytest.approx(p["refdem"]["t_s"], rel=1e-6)
        assert 0.5 < p["lammps"]["kinetic_energy_J"] / p["refdem"]["kinetic_energy_J"] < 2.0
    assert "aim" in capsys.readouterr().out


@pytest.mark.parametrize("call, name", [
    (lambda: L.hertz_kn(-1.0e7, 0.0015), "K"),
    (lambda: L.hertz_kn(1.0e7, 0.0), "r_eff"),
    (lambda: L.lammps_side_reff(0.003, 0.0015), "R"),      # R = r/2: R_eff infinite
    (lambda: L.lammps_side_reff(0.003, 0.001), "R"),       # R < r/2: R_eff negative
    (lambda: L.lammps_side_reff(-0.003, 0.03), "r"),
    (lambda: L.tangential_x_gamma(0.0, 1e-4, 1e7, 1e-6, 0.52, 1e-6), "alpha"),
    (lambda: L.impact_script(L.mapping(scene_config()), "floor", 0.0, 1e-7, 100), "speed"),
    (lambda: L.impact_script(L.mapping(scene_config()), "floor", 1.0, -1e-7, 100), "dt"),
    (lambda: L.impact_script(L.mapping(scene_config()), "floor", 1.0, 1e-7, 0), "n_steps"),
    (lambda: L.lammps_impact(L.mapping(scene_config()), "floor", 1.0, "unused",
                             steps_per_contact=0), "steps_per_contact"),
    (lambda: L.lammps_impact(L.mapping(scene_config()), "floor", -1.0, "unused"), "speed"),
    (lambda: L.export([scene_config()], "unused", state=object(), steps=-1), "steps"),
])
def test_bad_input_raises_value_error_naming_the_parameter(call, name):
    with pytest.raises(ValueError, match=rf"^{name} = \S+ is (out of range|not allowed)"):
        call()


def test_tangential_x_gamma_message_quotes_alpha():
    with pytest.raises(ValueError, match=r"alpha = 0\.0 is out of range: must be > 0 .*mu = 0\.52"):
        L.tangential_x_gamma(0.0, 1e-4, 1e7, 1e-6, 0.52, 1e-6)
