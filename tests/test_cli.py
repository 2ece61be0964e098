"""The refdem command line."""

import subprocess
import sys

import pytest

from refdem.cli.main import contact_table, main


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
