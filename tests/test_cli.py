"""The refdem command line."""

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
    assert "README.md" in out


@pytest.mark.parametrize("command, default", [
    ("run", "refdem-output"), ("sweep", "refdem-sweep"), ("figure", "refdem-figures"),
    ("export-lammps", "refdem-lammps")])
def test_out_default_in_the_help_is_the_real_one(command, default, capsys):
    from refdem.cli.main import build_parser
    assert build_parser().parse_args([command]).out == default
    assert main([command, "--help"]) == 0
    assert f"(default: {default})" in " ".join(capsys.readouterr().out.split())


@pytest.mark.parametrize("command, unused", [
    ("sweep", ["--checkpoint-every", "--plot-periods", "--no-cache", "--dump-config"]),
    ("export-lammps", ["--checkpoint-every", "--plot-periods", "--no-cache", "--dump-config",
                       "--duration", "--model"]),
])
def test_options_a_command_ignores_are_not_offered(command, unused, capsys):
    assert main([command, "--help"]) == 0
    usage = capsys.readouterr().out.split("\n\n")[0]
    assert usage.startswith(f"usage: refdem {command}") and "--config" in usage
    for option in unused:
        assert option not in usage, option
        assert main([command, option, "1"]) == 2
        assert f"unrecognized arguments: {option}" in capsys.readouterr().err
