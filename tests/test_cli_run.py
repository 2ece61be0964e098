"""``refdem run`` (the main job), ``refdem bench`` (its studies' subcommands) and refdem.figures.plotting.

Every simulation here is tiny (8 grains in one cavity, 0.02 s of shaking,
a coarse time step of t_c/10) and the settled packing is cached in a
directory shared by the module, so each test takes seconds.
"""

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

from refdem.cli.main import main
from refdem.figures.plotting import linear_response, linear_response_signal
from refdem.model.presets import saeki2005
from refdem.run.simulate import SimulationError, SimulationResult

TINY = ["--per-cavity", "8", "--duration", "0.02", "--cavities", "1", "--no-progress",
        "--set", "numerics.steps_per_contact=10"]


def _printed_mm(out, label):
    m = re.search(rf"^\s*{re.escape(label)}\s+([-+0-9.eE]+) mm", out, re.M)
    assert m, f"no {label!r} line in:\n{out}"
    return float(m.group(1))


def test_run_writes_result_and_plot(tmp_path, cache, capsys):
    out_dir = tmp_path / "out"
    argv = ["run", *TINY, "--out", str(out_dir), "--frequency", "9.0",
            "--set", "contacts.particle_wall.alpha=0.1", "--set", "particle.material.density=1200",
            "--set", "numerics.steps_per_contact=5"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert (out_dir / "run.npz").is_file() and (out_dir / "run.png").stat().st_size > 10_000
    assert not (out_dir / "run.partial.npz").exists()
    assert list(cache.glob("packing-*.npz")), "the packing was not cached in $REFDEM_CACHE"

    res = SimulationResult.load(out_dir / "run.npz")
    expected = saeki2005(n_cavities=1, per_cavity=8, frequency=9.0, duration=0.02,
                         steps_per_contact=5).replace(
        **{"contacts.particle_wall.alpha": 0.1, "particle.material.density": 1200.0})
    assert res.config == expected
    assert res.complete and len(res.snapshots) == 2

    rms_x, rms_rel = _printed_mm(out, "rms x"), _printed_mm(out, "rms x - u")
    for v in (rms_x, rms_rel):
        assert math.isfinite(v) and v > 0
    assert rms_x == pytest.approx(1e3 * res.rms_x, rel=1e-3)
    for word in ("particles per cavity", "realised mass ratio", "dt =", "reduced",
                 "primary system alone", "rigid added mass", "energy balance", "residual",
                 "friction pp / pw", "normal damping pp / pw"):
        assert word in out
    # the fastest impact's resolution, and a warning only below MIN_STEPS_PER_CONTACT (this
    # tiny run's rule asks for 5 steps per contact at the rule's impact speed, so it is
    # below unless its fastest impact is 4 times slower than that speed: measured 11.6 steps;
    # with the rule's 10 it was 27 at the friction ramp factor 4, below 20 at 2)
    from refdem.run.observers import MIN_STEPS_PER_CONTACT, steps_per_contact_at
    steps = steps_per_contact_at(res.config, res.impact_speed_estimate, res.dt)
    assert f"resolved by {steps:.3g} steps of dt" in out
    assert ("WARNING: fewer than 20 steps per contact" in out) == (steps < MIN_STEPS_PER_CONTACT)
    assert steps < MIN_STEPS_PER_CONTACT


def test_set_reaches_nested_fields(tmp_path, capsys):
    path = tmp_path / "c.json"
    assert main(["run", "--set", "excitation.frequency=9.0", "--set",
                 "contacts.particle_wall.alpha=0.1", "--set", "numerics.model=full",
                 "--set", "particle.material.density=2500", "--set", "numerics.dt=null",
                 "--set", "excitation.phase=sin", "--dump-config", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["excitation"]["frequency"] == 9.0
    assert data["excitation"]["phase"] == "sin"
    assert data["contacts"]["particle_wall"]["alpha"] == 0.1
    assert data["contacts"]["particle_particle"]["alpha"] == 0.077  # untouched
    assert data["numerics"]["model"] == "full"
    assert data["particle"]["material"]["density"] == 2500
    assert data["numerics"]["dt"] is None


def test_shortcuts_quick_and_precedence(tmp_path):
    path = tmp_path / "c.json"
    assert main(["run", "--quick", "--mass-ratio", "0.05", "--amplitude", "0.0005", "--radius",
                 "0.035", "--height", "0.04", "--model", "prescribed", "--seed", "3",
                 "--phase", "sin", "--dt", "1e-6", "--no-attraction",
                 "--set", "numerics.duration=0.5", "--dump-config", str(path)]) == 0
    data = json.loads(path.read_text())
    # --quick sets per_cavity = 40 and duration 0.3 s; later options override it
    assert data["filling"] == {"mass_ratio": 0.05, "per_cavity": None}
    assert data["numerics"]["duration"] == 0.5
    assert data["excitation"] == {"amplitude": 0.0005, "frequency": 8.3, "phase": "sin"}
    assert data["cavities"] == {"count": 5, "radius": 0.035, "height": 0.04}
    assert data["numerics"]["model"] == "prescribed" and data["numerics"]["seed"] == 3
    assert data["numerics"]["dt"] == 1e-6 and data["contacts"]["no_attraction"] is True
    assert main(["run", "--quick", "--dump-config", str(path)]) == 0
    data = json.loads(path.read_text())
    assert data["filling"]["per_cavity"] == 40 and data["numerics"]["duration"] == 0.3


def test_default_is_the_fig6_case(tmp_path):
    path = tmp_path / "c.json"
    assert main(["run", "--dump-config", str(path)]) == 0
    assert json.loads(path.read_text()) == {"format": "refdem-config-3", **saeki2005().to_dict()}


def test_dump_config_and_config_round_trip(tmp_path, capsys):
    first, second = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["run", *TINY, "--set", "contacts.particle_particle.friction=0.3",
                 "--dump-config", str(first)]) == 0
    assert main(["run", "--config", str(first), "--dump-config", str(second)]) == 0
    assert json.loads(first.read_text()) == json.loads(second.read_text())
    # options on top of --config
    assert main(["run", "--config", str(first), "--seed", "7", "--dump-config", str(second)]) == 0
    data = json.loads(second.read_text())
    assert data["numerics"]["seed"] == 7
    assert data["contacts"]["particle_particle"]["friction"] == 0.3
    capsys.readouterr()
    assert main(["run", "--config", str(first), "--dump-config", "-"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(first.read_text())


@pytest.mark.parametrize("args, named", [
    (["--frequency", "-1"], "Excitation.frequency = -1.0"),
    (["--set", "numerics.model=foo"], "Numerics.model = 'foo'"),
    (["--set", "nosuch.field=1"], "nosuch"),
    (["--set", "excitation.nosuch=1"], "nosuch"),
    (["--set", "contacts.particle_wall.alpha=-1"], "contacts.particle_wall.alpha=-1"),
    (["--set", "contacts.particle_wall=1"], "contacts.particle_wall"),
    (["--set", "frequency=9"], "frequency"),
    (["--set", "excitation.frequency"], "SECTION.FIELD=VALUE"),
    (["--cavities", "0"], "Cavities.count = 0"),
    (["--per-cavity", "5000"], "5000 particles per cavity"),
    (["--set", "numerics.seed=1.5"], "Numerics.seed = 1.5"),
    (["--set", "numerics.transient=5"], "Numerics.transient = 5.0"),
    (["--radius", "0.002"], "Cavities.radius = 0.002"),
    (["--frequency", "abc"], "--frequency"),
    (["--model", "foo"], "--model"),
    (["--mass-ratio", "0.1", "--per-cavity", "3"], "--per-cavity"),
    (["--config", "/nonexistent/config.json"], "/nonexistent/config.json"),
])
def test_bad_values_exit_2_with_a_clear_message(args, named, tmp_path, capsys):
    assert main(["run", *args, "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert named in err
    assert "Traceback" not in err
    assert not (tmp_path / "never").exists()


def test_bad_config_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"primary": {"mass": 1.0}}')
    assert main(["run", "--config", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err
    bad.write_text("not json")
    assert main(["run", "--config", str(bad)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_error_line_names_the_range(capsys):
    assert main(["run", "--frequency", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert "must be > 0 (Hz)" in err and "--frequency" in err


def test_help_is_useful(capsys):
    assert main(["run", "--help"]) == 0
    out = capsys.readouterr().out
    for word in ("Fig. 6", "run.npz", "run.png", "run.partial.npz", "--set", "--quick",
                 "examples:", "refdem run --quick", "--dump-config", "--config"):
        assert word in out
    assert main([]) == 0
    assert "bench" in capsys.readouterr().out


def test_simulation_error_exits_1(tmp_path, cache, monkeypatch, capsys):
    import refdem.run.simulate as sim

    def boom(config, **kw):
        raise SimulationError("overlap reached 6 % of the particle radius; use dt <= 1e-6 s")

    monkeypatch.setattr(sim, "simulate", boom)
    assert main(["run", *TINY, "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "simulation stopped" in err and "dt <= 1e-6 s" in err


@pytest.mark.parametrize("reason, status, words", [
    ("did not settle", 1, "settling failed"), ("does not fit", 2, "error")])
def test_a_bed_that_cannot_be_prepared_exits_by_its_reason(tmp_path, cache, monkeypatch, capsys,
                                                          reason, status, words):
    """packing's BedNotPrepared: a bed that does not settle is a failed simulation (1), one
    that does not fit is bad input (2); the message says which."""
    import refdem.run.simulate as sim
    from refdem.model.errors import BedNotPrepared

    def unprepared(config, **kw):
        raise BedNotPrepared(reason, f"the bed {reason}")

    monkeypatch.setattr(sim, "simulate", unprepared)
    assert main(["run", *TINY, "--out", str(tmp_path)]) == status
    err = capsys.readouterr().err
    assert words in err and f"the bed {reason}" in err


def test_table_subcommand_unchanged(capsys):
    assert main(["table", "--no-simulate"]) == 0
    out = capsys.readouterr().out
    assert "particle-particle" in out and "1.026928" in out


def test_bench_parses_its_arguments_and_runs_the_study_named(monkeypatch):
    """``refdem bench [options]`` is the speed study (refdem.studies.registry.DEFAULT),
    ``refdem bench STUDY [options]`` that study: parsed by one argparse parser with a
    subcommand per registered study, then run by refdem.studies.harness."""
    from refdem.studies import precision, speed
    calls = []
    monkeypatch.setattr(speed, "run", lambda args: calls.append(("speed", args.quick, args.cases))
                        or {})
    monkeypatch.setattr(speed, "report", lambda result: "")
    monkeypatch.setattr(precision, "run", lambda args: calls.append(("precision", args.quick))
                        or {})
    monkeypatch.setattr(precision, "report", lambda result: "")
    monkeypatch.setattr(precision, "after", lambda args, result: None)
    assert main(["bench", "--quick", "--cases", "q32"]) == 0
    assert main(["bench", "speed", "--quick", "--cases", "q32"]) == 0
    assert main(["bench", "precision", "--quick"]) == 0
    assert calls == [("speed", True, ["q32"]), ("speed", True, ["q32"]), ("precision", True)]


def test_bench_refuses_an_unknown_study_and_options_before_the_study(capsys):
    assert main(["bench", "nosuch"]) == 2
    assert "invalid choice: 'nosuch'" in capsys.readouterr().err
    assert main(["bench", "--quick", "precision"]) == 2
    assert "options before the study name 'precision'" in capsys.readouterr().err


def test_bench_help_lists_every_registered_study(capsys):
    from refdem.studies import registry
    assert main(["bench", "--help"]) == 0
    out = capsys.readouterr().out
    for study in registry.STUDIES:
        assert f"    {study.name} " in out, study.name
    assert "--cases" in out                       # the default study's options
    assert main(["bench", "precision", "--help"]) == 0
    assert "usage: refdem bench precision" in capsys.readouterr().out


def test_bench_missing_is_a_clear_error(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "refdem.studies.speed", None)  # import fails as if absent
    assert main(["bench"]) == 1
    assert "refdem.studies.speed" in capsys.readouterr().err


def test_help_imports_no_study():
    """``refdem --help``, ``refdem run --help`` and building the parser import no module of
    refdem.studies (the times ``refdem run --help`` quotes are package data: refdem.cli.times)."""
    code = ("import sys, contextlib, io\n"
            "from refdem.cli.main import build_parser, main\n"
            "build_parser()\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    assert main(['--help']) == 0 and main(['run', '--help']) == 0\n"
            "print(sorted(m for m in sys.modules if m.startswith('refdem.studies')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


# --- the primary-alone reference of refdem.figures.plotting --------------------------

@pytest.mark.parametrize("phase", ["cos", "sin"])
@pytest.mark.parametrize("added", [0.0, 0.13])
def test_linear_response_solves_the_sdof_equation(phase, added):
    cfg = saeki2005(phase=phase)
    M = cfg.primary.mass + added
    c, k = cfg.primary.damping, cfg.primary.stiffness
    a, w = cfg.excitation.amplitude, cfg.excitation.angular_frequency
    t = np.linspace(0.0, 4.0 / cfg.excitation.frequency, 4001)[:-1]  # four whole periods
    x = linear_response_signal(cfg, t, added)
    trig, dtrig, ddtrig = ((np.cos, lambda s: -np.sin(s), lambda s: -np.cos(s)) if phase == "cos"
                           else (np.sin, np.cos, lambda s: -np.sin(s)))
    lin = linear_response(cfg, added)
    arg = w * t + lin["phase"]
    v = lin["amplitude"] * w * dtrig(arg)
    acc = lin["amplitude"] * w ** 2 * ddtrig(arg)
    u, du = a * trig(w * t), a * w * dtrig(w * t)
    residual = M * acc + c * (v - du) + k * (x - u)
    assert np.max(np.abs(residual)) < 1e-10 * k * lin["amplitude"]
    assert lin["rms_x"] == pytest.approx(np.sqrt(np.mean(x ** 2)), rel=1e-9)
    assert lin["rms_relative"] == pytest.approx(np.sqrt(np.mean((x - u) ** 2)), rel=1e-9)
    assert lin["amplitude_relative"] == pytest.approx(
        np.max(np.abs(x - u)), rel=1e-3)


def test_linear_response_of_the_paper_primary():
    cfg = saeki2005()
    lin = linear_response(cfg)
    # near resonance (f_n = 8.19 Hz), a = 1 mm gives |X| of about 33 mm
    assert 0.030 < lin["amplitude"] < 0.036
    stiff = cfg.replace(**{"primary.stiffness": 1e9})
    assert linear_response(stiff)["amplitude"] == pytest.approx(cfg.excitation.amplitude, rel=1e-4)
    with pytest.raises(ValueError, match="added_mass"):
        linear_response(cfg, -1.0)


def test_fig6_linear_references_23_6_mm_and_5_52_mm():
    """docs/validation.md, Fig. 6 (the default configuration: a = 1 mm, f = 8.3 Hz, 5 cavities,
    lambda = 0.098): the primary system alone would give rms x = 23.6 mm and the grains as a
    rigid added mass 5.52 mm. The closed form of the steady state of M x'' + c (x' - u') +
    k (x - u) = 0 under u = a cos(wt), |X| = a sqrt((k^2 + (c w)^2)/((k - M w^2)^2 + (c w)^2)),
    rms = |X|/sqrt(2), evaluated here from the preset's M, c, k, a, f, with M + 960 m for the
    rigid grains: 23.622 mm and 5.5168 mm (the documented digits to their last place), and
    refdem's linear_response / sdof_rms (what `refdem run` and the figures print) equal them
    to 1e-12 (measured 0 and 2e-16)."""
    from refdem.run.analysis import sdof_rms
    cfg = saeki2005()
    M, c, k = cfg.primary.mass, cfg.primary.damping, cfg.primary.stiffness
    a, w = cfg.excitation.amplitude, 2.0 * math.pi * cfg.excitation.frequency
    grains = cfg.total_particles * cfg.particle.mass
    assert cfg.total_particles == 960 and grains == pytest.approx(0.0980 * M, rel=1e-3)

    def rms(mass):
        return a * math.sqrt((k ** 2 + (c * w) ** 2) / ((k - mass * w * w) ** 2 + (c * w) ** 2)
                             ) / math.sqrt(2.0)

    alone, rigid = rms(M), rms(M + grains)
    assert alone == pytest.approx(23.6e-3, abs=0.05e-3)
    assert rigid == pytest.approx(5.52e-3, abs=0.005e-3)
    assert linear_response(cfg)["rms_x"] == pytest.approx(alone, rel=1e-12)
    assert linear_response(cfg, grains)["rms_x"] == pytest.approx(rigid, rel=1e-12)
    assert sdof_rms(cfg) == pytest.approx(alone, rel=1e-12)
    assert sdof_rms(cfg, rigid_grains=True) == pytest.approx(rigid, rel=1e-12)


def test_bad_value_is_explained_by_the_option_that_set_it(tmp_path, capsys):
    never = str(tmp_path / "never")
    # two fields of the same name (ContactParams.alpha): only the refused one is named
    assert main(["run", "--set", "contacts.particle_particle.alpha=0.1",
                 "--set", "contacts.particle_wall.alpha=-1", "--out", never]) == 2
    err = capsys.readouterr().err
    assert "ContactParams.alpha = -1.0 is out of range: must be >= 0" in err
    assert err.strip().endswith("[from --set contacts.particle_wall.alpha=-1]")
    # a check across fields names every option it depends on
    assert main(["run", "--per-cavity", "5000", "--radius", "0.02", "--seed", "3",
                 "--out", never]) == 2
    err = capsys.readouterr().err
    assert "[from --per-cavity 5000, --radius 0.02]" in err
    assert main(["run", "--quick", "--set", "numerics.transient=0.5", "--out", never]) == 2
    assert "Numerics.transient = 0.5" in capsys.readouterr().err


def test_explain_reads_the_error_attributes_not_its_message():
    from refdem.cli.config_args import explain
    from refdem.model._validate import ParameterError
    base = saeki2005()
    overrides = {"excitation.frequency": (-1.0, "--frequency -1.0"),
                 "numerics.seed": (3, "--seed 3")}
    exc = ParameterError("any wording at all", field="Excitation.frequency", value=-1.0,
                         allowed="> 0 (Hz)")
    assert explain(exc, overrides, base) == "any wording at all [from --frequency -1.0]"
    exc = ParameterError("Numerics: something", field="Numerics", value=None)
    assert explain(exc, overrides, base) == "Numerics: something [from --seed 3]"
    assert explain(ValueError("Excitation.frequency = -1.0"), overrides, base) == \
        "Excitation.frequency = -1.0"


def test_run_duration_auto_runs_and_keeps_the_particles_at_its_end(tmp_path, cache, capsys):
    """refdem run --duration auto failed ('could not convert string to float: auto'): the
    snapshot at the end of the shaking was asked for at t = numerics.duration."""
    out_dir = tmp_path / "auto"
    assert main(["run", *TINY, "--duration", "auto", "--max-duration", "0.02",
                 "--out", str(out_dir)]) == 0
    out = capsys.readouterr().out
    assert "NOT steady by --max-duration 0.02 s" in out and "run longer (--max-duration)" in out
    res = SimulationResult.load(out_dir / "run.npz")
    assert res.stop_reason == "max_duration" and res.config.numerics.duration == "auto"
    assert len(res.snapshots) == 2 and res.snapshots[0]["t"] == 0.0
    assert res.snapshots[1]["t"] == pytest.approx(res.t[-1], abs=2 * res.config.numerics.record_every * res.dt)
    assert res.snapshots[1]["pos"].shape == (8, 3)


def test_the_default_run_resolves_its_impacts_without_a_warning():
    """The paper's preset: the stiffest contact (the side wall, K_cyl) with the lightest pair
    (m/2) at the rule's 1 m/s, in steps of the preset's dt, against the closed form of the
    Hertz contact time t_c = 2.9432 delta_max / v, delta_max = (5 m v^2 / (4 K))^(2/5)
    (Johnson 1985; refdem.model.contact.timestep agrees to 3e-5); the 1.3 m/s the default
    run's largest overlap corresponds to stays far above the warning's 20 steps."""
    from refdem.run.observers import MIN_STEPS_PER_CONTACT, steps_per_contact_at
    cfg = saeki2005()
    c, p = cfg.contacts, cfg.particle
    K = max(c.particle_particle.stiffness, c.particle_wall.stiffness,
            c.wall_stiffness(p, cfg.cavities.radius))
    for v in (1.0, 1.3):
        delta = (5 * 0.5 * p.mass * v ** 2 / (4 * K)) ** 0.4
        assert steps_per_contact_at(cfg, v, cfg.time_step()) == pytest.approx(
            2.9432 * delta / v / cfg.time_step(), rel=1e-4)
    assert steps_per_contact_at(cfg, 1.3, cfg.time_step()) > 2 * MIN_STEPS_PER_CONTACT


PRESCRIBED_5 = ["--model", "prescribed", "--cavities", "1", "--per-cavity", "5",
                "--duration", "0.01", "--no-progress", "--set", "numerics.steps_per_contact=10"]


def test_a_given_dt_gets_step_advice_not_impact_speed_advice(tmp_path, cache, capsys):
    """With --dt given, numerics.impact_speed changes nothing: the advice is a smaller dt,
    one that resolves the measured impact by MIN_STEPS_PER_CONTACT steps."""
    from refdem.run.observers import MIN_STEPS_PER_CONTACT
    assert main(["run", *PRESCRIBED_5, "--dt", "4e-5", "--force-dt",
                 "--out", str(tmp_path / "dt")]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if "WARNING: fewer than" in ln)
    assert "impact_speed" not in line
    steps = float(re.search(r"resolved by ([0-9.]+) steps of dt", line).group(1))
    advised = float(re.search(r"lower numerics.dt to ([0-9.e+-]+) s \(--dt\)", line).group(1))
    assert advised == pytest.approx(4e-5 * steps / MIN_STEPS_PER_CONTACT, rel=0.02)
    # the configuration line names the field as the configuration does (friction, not mu)
    assert "particle-particle K = 1e+07 N/m^1.5, alpha = 0.077, friction = 0.52" in out


def test_a_run_that_is_not_steady_qualifies_its_ratio_and_prescribed_has_none(tmp_path, cache,
                                                                             capsys):
    reduced = [a if a != "prescribed" else "reduced" for a in PRESCRIBED_5]   # the same bed
    assert main(["run", *reduced, "--out", str(tmp_path / "r")]) == 0
    line = next(ln for ln in capsys.readouterr().out.splitlines() if "/ without grains" in ln)
    assert line.endswith("(the run is NOT steady: its rms is a transient's, the other two are "
                         "steady states; run longer or use --duration auto)")
    assert main(["run", *PRESCRIBED_5, "--out", str(tmp_path / "p")]) == 0
    assert "/ without grains" not in capsys.readouterr().out      # x = u is imposed there


def test_null_for_a_number_is_named_as_null_not_nan(tmp_path, capsys):
    assert main(["run", *PRESCRIBED_5, "--set", "excitation.frequency=null",
                 "--out", str(tmp_path / "n")]) == 2
    err = capsys.readouterr().err
    assert "Excitation.frequency = None is not allowed: must be a real number" in err
    assert "nan" not in err


def test_a_corrupt_partial_file_note_reads_as_one_sentence(tmp_path, cache, capsys):
    out_dir = tmp_path / "c"
    out_dir.mkdir()
    (out_dir / "run.partial.npz").write_bytes(b"PK\x03\x04 not really a zip archive")
    assert main(["run", *PRESCRIBED_5, "--out", str(out_dir)]) == 0
    note = next(ln for ln in capsys.readouterr().err.splitlines() if "run.partial.npz" in ln)
    assert note.endswith(": removed it, starting afresh") and "delete it" not in note, note
