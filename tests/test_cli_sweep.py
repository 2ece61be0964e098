"""refdem sweep and refdem figure from the command line."""

import csv
import json

import numpy as np
import pytest

from refdem.cli.main import main

# soft contacts (K / 100) keep the time step large and the tests fast
TINY = ["--per-cavity", "6", "--duration", "0.03", "--cavities", "1", "--no-progress",
        "--set", "contacts.particle_particle.stiffness=1e5",
        "--set", "contacts.particle_wall.stiffness=1.3e5"]


@pytest.fixture(autouse=True)
def cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))


def test_sweep_writes_table_and_plot_and_resumes(tmp_path, capsys):
    out = tmp_path / "sw"
    args = ["sweep", *TINY, "--frequencies", "8", "9", "--vary", "seed=0,1", "--out", str(out)]
    assert main(args) == 0
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert len(rows) == 4
    assert {r["numerics_seed"] for r in rows} == {"0", "1"}
    assert all(float(r["rms_x"]) > 0 for r in rows)
    assert (out / "sweep.png").stat().st_size > 1000
    assert len(list((out / "points").glob("*.npz"))) == 4
    first = (out / "sweep.csv").read_text()
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.npz")}
    assert main(args) == 0                        # resumes: nothing to run, same table
    assert (out / "sweep.csv").read_text() == first
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.npz")} == stamps


def test_sweep_frequency_range_and_bad_input(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["sweep", *TINY, "--frequency-range", "8", "8.5", "0.25", "--out", str(out)]) == 0
    freqs = [float(r["excitation_frequency"]) for r in csv.DictReader(open(out / "sweep.csv"))]
    np.testing.assert_allclose(freqs, [8.0, 8.25, 8.5])
    assert main(["sweep", *TINY, "--frequencies", "8", "-1", "--out", str(tmp_path / "b")]) == 2
    assert "Excitation.frequency = -1.0 is out of range" in capsys.readouterr().err
    assert main(["sweep", *TINY, "--frequencies", "8", "--vary", "nosuch=1,2",
                 "--out", str(tmp_path / "c")]) == 2


def test_sweep_on_a_different_sweep_directory_is_refused(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", *TINY, "--frequencies", "8", "--out", str(out)]) == 0
    assert main(["sweep", *TINY, "--frequencies", "9", "--out", str(out)]) == 1
    assert "holds a different sweep" in capsys.readouterr().err


def test_figure_list_and_fig2(tmp_path, capsys):
    assert main(["figure", "--list"]) == 0
    listing = capsys.readouterr().out
    for name in ("fig2", "fig3", "fig6", "fig7", "fig8", "fig9", "fig10", "fig11", "fig12",
                 "fig13", "fig14", "fig15"):
        assert name in listing
    assert main(["figure", "fig2", "--out", str(tmp_path), "--no-progress"]) == 0
    data = json.loads((tmp_path / "fig2" / "fig2.json").read_text())
    assert np.all(np.diff(data["zeta"]) < 0)
    assert (tmp_path / "fig2" / "fig2.png").exists()
    assert main(["figure", "fig99", "--out", str(tmp_path)]) == 2


@pytest.mark.parametrize("argv, says", [
    (["--list", "--quick"], "--list takes no other options (given: --quick)"),
    (["--list", "fig8", "--workers", "2"], "(given: NAME, --workers)"),
    (["--list", "--backend", "fast"], "(given: --backend)"),
    (["--quick", "--seeds", "2"], "NAME is missing (--quick, --seeds given)"),
    (["--out", "elsewhere"], "NAME is missing (--out given)")])
def test_figure_list_refuses_the_options_it_would_ignore(argv, says, capsys):
    assert main(["figure", *argv]) == 2
    captured = capsys.readouterr()
    assert says in captured.err and captured.out == ""


def test_more_workers_than_cores_are_capped_with_a_note(capsys):
    import argparse

    from refdem.cli.parallel import make_executor
    from refdem.run.sweep import available_cores, executor_workers
    ex = make_executor(argparse.Namespace(workers=available_cores() + 3, scheduler=None,
                                          max_batch=20))
    try:
        assert (executor_workers(ex) if ex is not None else 1) == available_cores()
    finally:
        if ex is not None:
            ex.shutdown()
    assert f"--workers {available_cores() + 3} is more than the" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("name", ["fig6", "fig8", "fig10", "fig14"])
def test_figure_quick_runs(name, tmp_path):
    assert main(["figure", name, "--quick", "--out", str(tmp_path), "--no-progress"]) == 0
    assert (tmp_path / f"{name}-quick" / f"{name}.png").exists()


def test_sweep_bad_point_names_the_option(tmp_path, capsys):
    assert main(["sweep", *TINY, "--frequencies", "8", "-1", "--out", str(tmp_path / "b")]) == 2
    assert "[from --frequencies 8 -1]" in capsys.readouterr().err
    assert main(["sweep", *TINY, "--frequencies", "8", "--vary", "cavities.radius=0.03,0.001",
                 "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert "Cavities.radius = 0.001" in err and "[from --vary cavities.radius=0.03,0.001]" in err
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()


def test_a_sweeps_printout_gives_units_and_each_points_verdict(tmp_path, capsys):
    """The printed table: each header with its unit (the rms in mm, as refdem run prints
    it; the frequency in Hz), the values in those units, and a verdict per point ("-" and
    why for the prescribed model, which has no stationarity test)."""
    out = tmp_path / "p"
    assert main(["sweep", *TINY, "--model", "prescribed", "--frequencies", "8", "9",
                 "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = lines[0].split("  ")
    header = [h.strip() for h in header if h.strip()]
    assert header == ["excitation_frequency (Hz)", "rms_x (mm)", "rms_x_stderr (mm)",
                      "rms_relative (mm)", "rms_relative_stderr (mm)", "steady_start (s)",
                      "steady"]
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    for line, row in zip(lines[1:3], rows):
        cells = line.split()
        assert float(cells[0]) == float(row["excitation_frequency"])
        assert float(cells[1]) == pytest.approx(1e3 * float(row["rms_x"]), rel=1e-4)   # mm
        assert cells[-1] == "-" and row["settled"] == ""
    assert lines[3] == "-: no stationarity test (prescribed model: x = u is imposed, from half the run)"


def test_the_printed_verdict_follows_each_points_settled():
    from refdem.cli.sweep import format_table
    from refdem.model.presets import saeki2005
    from refdem.run.sweep_table import SweepResult
    cfg = saeki2005(duration=1.0)

    def row(f, settled):
        return {"point": 0, "excitation_frequency": f, "cavities_radius": 0.03, "rms_x": 0.00123,
                "rms_x_stderr": 1e-5, "rms_relative": 0.0005, "rms_relative_stderr": 2e-6,
                "steady_start": 0.25, "settled": settled, "n_blocks": 4}
    rows = [row(8.0, True), row(8.5, False), row(9.0, None)]
    configs = [cfg, cfg, cfg.replace(**{"numerics.transient": 0.5})]
    text = format_table(SweepResult(changes=[{}] * 3, configs=configs, results=[], rows=rows))
    lines = text.splitlines()
    assert lines[0].split() == ["excitation_frequency", "(Hz)", "cavities_radius", "(m)", "rms_x",
                                "(mm)", "rms_x_stderr", "(mm)", "rms_relative", "(mm)",
                                "rms_relative_stderr", "(mm)", "steady_start", "(s)", "steady"]
    assert lines[1].split() == ["8", "0.03", "1.23", "0.01", "0.5", "0.002", "0.25", "steady"]
    assert lines[2].endswith("  NOT steady") and lines[3].endswith("  -")
    assert len({len(line) for line in lines[:4]}) == 1                  # aligned columns
    assert lines[4].startswith("NOT steady: the stationarity test rejects")
    assert "--duration, or --duration auto" in lines[4]
    assert lines[5] == "-: no stationarity test (numerics.transient given)"
