"""The refdem command line."""

import json
import math
import re
import subprocess
import sys

import pytest

from refdem.cli.main import main
from refdem.cli.table import contact_table


def test_table_prints_table1(capsys):
    assert main(["table", "--no-simulate"]) == 0
    out = capsys.readouterr().out
    assert "particle-particle" in out and "particle-cylinder R=0.03" in out
    assert "0.89741" in out            # e of alpha = 0.077 (reduced mass, attraction allowed)
    assert "1.026928" in out           # K_cyl/K_flat at R = 0.03 m


def test_table_simulated_restitution_agrees():
    text = contact_table(speeds=(0.1,))
    row = next(line for line in text.splitlines() if line.startswith("particle-particle"))
    e_exact, e_sim = float(row.split()[5]), float(row.split()[6])
    assert e_sim == pytest.approx(e_exact, rel=1e-3)


def test_bad_argument_is_a_clear_error(capsys):
    assert main(["table", "--speeds", "-1"]) == 2
    assert "v = -1.0 is out of range" in capsys.readouterr().err


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "refdem.cli.main", "run", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "--no-attraction" in out


def test_contact_table_is_computed_in_the_run_layer():
    from refdem.run.contact_table import contact_table as compute
    data = compute(speeds=(0.1, 1.0), simulate=False)
    pp = data.rows[0]
    assert pp.name == "particle-particle" and pp.e_sim is None
    assert f"{pp.e_exact:.5f}" == "0.89741"
    assert len(pp.contact_times) == len(pp.max_overlaps) == 2
    assert data.dt == pytest.approx(data.rows[0].contact_times[1] / 50, rel=0.2)
    assert [f"{w.factor:.6f}" for w in data.wall_rows if w.radius == 0.03] == ["1.026928"]
    text = contact_table(speeds=(0.1, 1.0), simulate=False)
    assert f"{pp.stiffness:>13.4g}{pp.m_eff:>12.4g}" in text


def test_the_cli_computes_no_physics():
    """refdem.cli parses, calls refdem.run and prints: no contact law, no regex on messages."""
    from pathlib import Path

    import refdem.cli
    for path in Path(refdem.cli.__file__).parent.glob("*.py"):
        text = path.read_text()
        for name in ("refdem.model.contact", "refdem.model.impact", "import re\n"):
            assert name not in text, f"{path.name} uses {name.strip()}"


def test_python_m_refdem_is_the_refdem_command():
    out = subprocess.run([sys.executable, "-m", "refdem", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for command in ("run", "sweep", "figure", "table", "bench", "conformance", "export-lammps"):
        assert command in out
    run = subprocess.run([sys.executable, "-m", "refdem", "run", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "Fig. 6" in run and "--dump-config" in run


def test_refdem_help_lists_every_command(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for command in ("run", "sweep", "figure", "table", "bench", "conformance", "export-lammps"):
        assert f"    {command} " in out or f"    {command}\n" in out, command
    assert main(["conformance", "--help"]) == 0
    assert "golden cases" in capsys.readouterr().out


def test_run_help_states_no_stale_numbers(capsys):
    import re
    assert main(["run", "--help"]) == 0
    out = capsys.readouterr().out
    assert "20-25" not in out
    assert not re.search(r"\d\s*minutes", out), "a run time in minutes that was not measured"
    assert "window: the second half of the run" not in out
    text = " ".join(out.split())
    assert "envelope rule" not in out          # the old window rule (before run-until-steady)
    assert "stationarity test" in text and "--duration auto" in text and "numerics.transient" in out
    assert "MSER" in text and "|z| < 2" in text
    # the times are the measured ones (tests/maintenance/times.py; tests/test_times.py checks
    # the values)
    assert "tests/maintenance/times.py" in text and "docs/performance.md" in text


@pytest.mark.parametrize("command, default", [
    ("run", "refdem-output"), ("sweep", "refdem-sweep"), ("figure", "refdem-figures"),
    ("export-lammps", "refdem-lammps")])
def test_out_default_in_the_help_is_the_real_one(command, default, capsys):
    from refdem.cli.main import build_parser
    assert build_parser().parse_args([command]).out == default
    assert main([command, "--help"]) == 0
    assert f"(default: {default})" in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("command, unused", [
    ("sweep", ["--checkpoint-every", "--plot-periods", "--no-cache", "--restart"]),
    ("export-lammps", ["--checkpoint-every", "--plot-periods", "--no-cache", "--dump-config",
                       "--duration", "--max-duration", "--rms-target", "--model", "--restart",
                       "--backend", "--workers"]),
])
def test_options_a_command_ignores_are_not_offered(command, unused, capsys):
    assert main([command, "--help"]) == 0
    usage = capsys.readouterr().out.split("\n\n")[0]
    assert usage.startswith(f"usage: refdem {command}") and "--config" in usage
    for option in unused:
        assert option not in usage, option
        assert main([command, option, "1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"refdem {command}: error: unrecognized arguments: {option}"), err
        assert err.rstrip().endswith(f"(see refdem {command} --help)")


# --- issue 15, item 3: the CLI surface ---------------------------------------------------

COMMANDS = ("run", "sweep", "figure", "table", "export-lammps", "bench", "conformance")


def _subcommands():
    import argparse

    from refdem.cli.main import build_parser
    action = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_refdem_help_lists_every_command_with_a_one_line_description(monkeypatch, capsys):
    assert set(_subcommands()) == set(COMMANDS)
    monkeypatch.setenv("COLUMNS", "80")           # a standard terminal
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    block = out.split("COMMAND\n", 1)[1].split("\n\n", 1)[0].splitlines()
    listed = [line.split()[0] for line in block if line.startswith("    ") and line[4] != " "]
    assert listed == list(_subcommands()), block
    assert len(block) == len(COMMANDS), f"a description takes more than one line:\n{out}"
    for line in block:
        assert len(line.split(maxsplit=1)) == 2, f"no description on the line: {line!r}"


def test_python_m_refdem_exits_with_the_command_status():
    done = subprocess.run([sys.executable, "-m", "refdem", "sweep", "--checkpoint-every", "1"],
                          capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.startswith("refdem sweep: error: unrecognized arguments: --checkpoint-every")
    assert subprocess.run([sys.executable, "-m", "refdem", "--version"], capture_output=True,
                          text=True).returncode == 0


def _commands_with(option):
    return sorted(name for name, parser in _subcommands().items()
                  if any(option in a.option_strings for a in parser._actions))


def test_dump_config_is_offered_by_run_and_sweep():
    assert _commands_with("--dump-config") == ["run", "sweep"]


# the sweep options make a sweep that would run for minutes: --dump-config must not start it
DUMP_ARGS = {"run": ["run", "--quick", "--radius", "0.034"],
             "sweep": ["sweep", "--quick", "--radius", "0.034", "--frequencies", "8", "9",
                       "--vary", "seed=0,1", "--seeds", "1", "--workers", "1"]}


@pytest.mark.parametrize("command", sorted(DUMP_ARGS))
def test_dump_config_writes_the_configuration_and_exits(command, tmp_path, monkeypatch, capsys):
    from refdem.model.params import DamperConfig
    from refdem.model.presets import saeki2005
    monkeypatch.chdir(tmp_path)                    # the default --out would be made here
    expected = saeki2005(radius=0.034, per_cavity=40, duration=0.3)
    path = tmp_path / "c.json"
    assert main([*DUMP_ARGS[command], "--dump-config", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"wrote the configuration to {path}" in out and f"--config {path}" in out
    assert DamperConfig.from_dict(json.loads(path.read_text())) == expected
    assert main([*DUMP_ARGS[command], "--dump-config", "-"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(path.read_text())
    # the file gives the configuration back, to the same command
    assert main([command, "--config", str(path), "--dump-config", "-"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(path.read_text())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]   # nothing ran
    assert main([*DUMP_ARGS[command], "--dump-config", ""]) == 2
    assert "--dump-config ''" in capsys.readouterr().err


def test_sweep_dump_config_checks_the_sweep_first(tmp_path, capsys):
    assert main(["sweep", "--frequencies", "8", "-1", "--dump-config", "-"]) == 2
    assert "[from --frequencies 8 -1]" in capsys.readouterr().err
    assert main(["sweep", "--vary", "nosuch=1,2", "--dump-config", "-"]) == 2


@pytest.mark.parametrize("args, message", [
    (["sweep", "--frequency", "9", "--frequencies", "8", "8.3"],
     "--frequency 9.0 sets excitation.frequency, which --frequencies 8 8.3 sets at every point"),
    (["sweep", "--set", "excitation.frequency=9", "--frequency-range", "8", "9", "0.5"],
     "--set excitation.frequency=9 sets excitation.frequency, which --frequency-range 8 9 0.5"),
    (["sweep", "--seed", "3", "--vary", "seed=0,1"], "--seed 3 sets numerics.seed"),
    (["sweep", "--radius", "0.03", "--vary", "cavities.radius=0.026,0.034"],
     "--radius 0.03 sets cavities.radius"),
    (["sweep", "--mass-ratio", "0.05", "--vary", "per_cavity=10,20"],
     "--mass-ratio 0.05 sets filling.mass_ratio, which --vary per_cavity=10,20 replaces by "
     "filling.per_cavity"),
    (["export-lammps", "--frequency", "9", "--frequencies", "8", "9"],
     "--frequency 9.0 sets excitation.frequency, which --frequencies 8 9 sets in every system"),
])
def test_an_option_the_sweep_would_override_is_refused(args, message, tmp_path, capsys):
    out = tmp_path / "taken"        # an --out that is a file: nothing can run, even unrefused
    out.write_text("not a directory")
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err
    assert "its value would be ignored" in err


def test_quick_is_overridden_by_a_sweep_without_complaint(capsys):
    assert main(["sweep", "--quick", "--vary", "per_cavity=10,20", "--dump-config", "-"]) == 0
    assert json.loads(capsys.readouterr().out)["filling"]["per_cavity"] == 40


@pytest.mark.parametrize("args, message", [
    (["--list", "--backend", "fast"], "--list does not use --backend"),
    (["--list", "--cases", "forces_bed_table1"], "--list does not use --cases"),
    (["--list", "--precision", "float32", "--verbose"],
     "--list does not use --precision, --verbose; drop them"),
    (["--regenerate", "--output", "{tmp}/rows.json"], "--regenerate does not use --output"),
    (["--regenerate", "--precision", "float64"], "--regenerate does not use --precision"),
    (["--regenerate", "--list"], "--regenerate does not use --list"),
    (["--regenerate", "--backend", "fast"], "--regenerate always uses the reference backend"),
])
def test_conformance_refuses_an_option_its_mode_ignores(args, message, tmp_path, capsys):
    golden = tmp_path / "golden"                    # never the package's golden cases
    argv = [a.format(tmp=tmp_path) for a in args]
    one_case = ["--cases", "forces_bed_table1"] if argv[0] == "--regenerate" else []
    assert main(["conformance", *argv, "--golden", str(golden), *one_case]) == 2
    err = capsys.readouterr().err
    assert err.startswith("refdem conformance: error: ") and message in err, err
    assert not golden.exists() and not (tmp_path / "rows.json").exists()


def _option_help(command, option):
    parser = _subcommands()[command]
    action = next(a for a in parser._actions if option in a.option_strings)
    return action.help % {"default": action.default} if "%" in action.help else action.help


def test_run_help_gives_the_stationarity_test_as_the_code_has_it(capsys):
    from refdem.model.presets import saeki2005
    from refdem.run import analysis
    from refdem.run.simulate import AUTO_CHUNK
    assert main(["run", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    config = saeki2005()
    num, decay = config.numerics, analysis.decay_time(config)
    assert analysis.MSER_MAX_FRACTION == 0.5 and "searched over the first half of the run" in text
    assert f"at least {analysis.MIN_WINDOW_PERIODS} whole periods" in text
    assert f"and {analysis.MIN_EFFECTIVE_PERIODS:g} independent ones" in text
    assert analysis.MIN_WINDOW_DECAY_TIMES == 1
    assert f"at least one free decay time 2M/c of the primary system ({decay:.3g} s" in text
    assert f"|z| < {analysis.STATIONARITY_Z:g} for both" in text
    assert f"{AUTO_CHUNK:g} s chunks" in text
    assert f"--rms-target (default {100 * num.rms_target:g} %)" in text
    assert f"--max-duration (default {num.max_duration:g} s)" in text
    # the claim that the default run cannot pass: its whole periods are shorter than 2M/c
    period = 1 / config.excitation.frequency
    whole = math.floor(num.duration / period) * period
    assert whole < decay
    assert (f"the default {num.duration:g} s run ({whole:.3g} s of whole periods at "
            f"{config.excitation.frequency:g} Hz) cannot pass") in text
    assert "enough whole periods" not in text          # the rule before it was stated


def test_the_run_report_states_the_window_rule_and_when_a_run_is_too_short():
    from refdem.cli.run import format_config, too_short_to_be_steady
    from refdem.model.presets import saeki2005
    from refdem.run.analysis import MIN_WINDOW_PERIODS, decay_time
    config = saeki2005()
    text = format_config(config)
    assert f"at least {MIN_WINDOW_PERIODS} periods and one decay time 2M/c = " \
           f"{decay_time(config):.3g} s" in text
    note = too_short_to_be_steady(config)
    assert note and "reported NOT steady" in note and "--duration auto" in note
    assert too_short_to_be_steady(saeki2005(duration=6.0)) is None
    assert too_short_to_be_steady(saeki2005(duration="auto")) is None
    assert too_short_to_be_steady(saeki2005(duration=1.0, model="prescribed")) is None
    transient = format_config(saeki2005(transient=1.0))
    assert "t >= 1 s (numerics.transient), judged by the stationarity test" in transient


# (flag, the preset's value it names as its default)
SHORTCUT_DEFAULTS = [("--frequency", "excitation.frequency"), ("--amplitude", "excitation.amplitude"),
                     ("--cavities", "cavities.count"), ("--radius", "cavities.radius"),
                     ("--height", "cavities.height"), ("--mass-ratio", "filling.mass_ratio"),
                     ("--duration", "numerics.duration"), ("--max-duration", "numerics.max_duration"),
                     ("--rms-target", "numerics.rms_target"), ("--seed", "numerics.seed")]


@pytest.mark.parametrize("flag, key", SHORTCUT_DEFAULTS)
def test_shortcut_defaults_in_the_help_are_the_presets(flag, key):
    from refdem.model.presets import saeki2005
    value = saeki2005()
    for part in key.split("."):
        value = getattr(value, part)
    for command in ("run", "sweep"):
        assert f"default {value:g})" in _option_help(command, flag) or \
               f"default {value:g}," in _option_help(command, flag), (command, flag)


def test_other_defaults_in_the_help_are_the_real_ones():
    from refdem.cli.main import build_parser
    from refdem.model.presets import saeki2005
    from refdem.run.sweep import MAX_BATCH
    config = saeki2005()
    dt = re.search(r"([0-9.e-]+) s for the Fig. 6 case", _option_help("run", "--dt"))
    assert float(dt.group(1)) == pytest.approx(config.time_step(), rel=5e-3)
    assert f"i.e. {config.particles_per_cavity} grains" in _option_help("run", "--mass-ratio")
    args = build_parser().parse_args(["run"])
    assert f"(default {args.checkpoint_every:g})" in _option_help("run", "--checkpoint-every")
    assert f"(default {args.plot_periods:g})" in _option_help("run", "--plot-periods")
    for command in ("sweep", "figure"):
        assert build_parser().parse_args([command]).max_batch == MAX_BATCH
        assert f"(default {MAX_BATCH})" in _option_help(command, "--max-batch")
    lammps = build_parser().parse_args(["export-lammps"])
    assert (lammps.steps, lammps.side_wall, lammps.friction_reference) == (0, "match", "weight")
    assert "(default 0: no run command)" in _option_help("export-lammps", "--steps")


def test_a_one_seed_error_is_described_as_it_is_computed():
    from refdem.run.analysis import SEED_SCATTER
    scatter = f"{100 * SEED_SCATTER:g} %"
    for command in ("sweep", "figure"):
        seeds = _option_help(command, "--seeds")
        assert "block error" not in seeds, seeds        # what the default was before SEED_SCATTER
        assert f"measured {scatter} between-seed scatter" in seeds


def test_figure_help_names_the_directories_a_figure_goes_to(tmp_path, capsys):
    from types import SimpleNamespace

    from refdem.figures.paper import check_figure_outputs
    assert main(["figure", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "DIR/NAME[-quick][-BACKEND][-seedsN][-resonanceK]/" in text
    assert "-refdem-numba for --backend fast" in text
    out = check_figure_outputs("fig8", tmp_path, True, SimpleNamespace(name="refdem-numba"), 2, 3)
    assert out.name == "fig8-quick-refdem-numba-seeds2-resonance3"


def test_export_lammps_help_gives_the_phase(capsys):
    assert main(["export-lammps", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "x = u = a cos(wt) (a sin(wt) with --phase sin" in text


INTERRUPT_RUN = ["run", "--model", "prescribed", "--cavities", "1", "--per-cavity", "5",
                 "--duration", "0.01", "--no-progress", "--no-cache"]


@pytest.mark.parametrize("delay", [0.02, 0.3, 1.0])
def test_a_ctrl_c_while_the_command_loads_is_one_line_and_status_130(tmp_path, delay):
    """SIGINT at any moment after the console script's entry starts (the first ones land
    in the imports of refdem, NumPy, matplotlib: a KeyboardInterrupt traceback before)."""
    code = ("import os, signal, sys, threading\n"
            "from refdem.cli import entry\n"
            f"threading.Timer({delay}, os.kill, (os.getpid(), signal.SIGINT)).start()\n"
            f"sys.exit(entry({INTERRUPT_RUN + ['--out', str(tmp_path / 'out')]!r}))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env={**__import__("os").environ,
                                            "REFDEM_CACHE": str(tmp_path / "cache")})
    assert "Traceback" not in done.stderr, done.stderr
    assert done.returncode in (0, 130), done.stderr    # 0: it finished before the signal
    if done.returncode == 130:
        assert done.stderr.strip().splitlines()[-1].startswith("refdem run: interrupted")


def test_entry_turns_an_uncaught_interrupt_into_status_130(monkeypatch, capsys):
    import refdem.cli
    import refdem.cli.main

    def stopped(argv):
        raise KeyboardInterrupt
    monkeypatch.setattr(refdem.cli.main, "main", stopped)
    assert refdem.cli.entry(["sweep", "--frequencies", "8"]) == 130
    assert capsys.readouterr().err.strip() == "refdem sweep: interrupted"


def test_a_closed_pipe_ends_quietly_with_status_141():
    """``refdem table --no-simulate | head -1``: the reader is gone before the table is
    written (no reader at all here, so the first write fails): no BrokenPipeError traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "refdem", "table", "--no-simulate"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert err == "", err


def test_table_flags_overlaps_beyond_hertz_and_only_those(capsys):
    """``refdem table --speeds 1e4``: a peak overlap of 20 r was printed as if fine."""
    from refdem.model.contact.timestep import HERTZ_OVERLAP_LIMIT
    from refdem.run.contact_table import contact_table as compute
    data = compute(speeds=(1.0, 1e4), simulate=False)
    r = data.particle.radius
    assert max(row.max_overlaps[0] for row in data.rows) < HERTZ_OVERLAP_LIMIT * r
    assert max(row.max_overlaps[1] for row in data.rows) > 20 * r
    assert len(data.notes) == 1 and data.notes[0].startswith(
        "at 10000 m/s the elastic peak overlap is 23.3 times the grain radius")
    assert main(["table", "--no-simulate", "--speeds", "0.1", "1e4"]) == 0
    notes = [line for line in capsys.readouterr().out.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "outside the model's range" in notes[0]
    assert compute(speeds=(0.1, 1.0), simulate=False).notes == ()
