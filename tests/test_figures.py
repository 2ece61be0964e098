"""The figures' peak search (Figs. 14-15) and their shared store of points."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from refdem.figures import paper as figures
from refdem.figures.paper import PAPER_FREQUENCIES, PEAK_START, next_frequencies, peak_search
from refdem.model.presets import table1_contact_model

#: Table 1 contacts with K / 100 for the beds whose verdict (fits or not) is tested: the
#: verdict is the same, and the time step 6.3 times longer, so they settle in seconds
SOFT = table1_contact_model().scaled(0.01)

GRID = list(PAPER_FREQUENCIES)
RADII = [0.026, 0.030, 0.034, 0.038]


@st.composite
def single_peaked(draw):
    """A response with one strict maximum on GRID, and a contiguous start window."""
    n = len(GRID)
    k = draw(st.integers(0, n - 1))
    rises = draw(st.lists(st.floats(1e-3, 1.0), min_size=n, max_size=n))
    values = np.empty(n)
    values[k] = 10.0
    for j in range(k - 1, -1, -1):
        values[j] = values[j + 1] - rises[j]
    for j in range(k + 1, n):
        values[j] = values[j - 1] - rises[j]
    lo = draw(st.integers(0, n - 1))
    hi = draw(st.integers(lo, n - 1))
    return values, k, GRID[lo:hi + 1]


@settings(max_examples=200, deadline=None)
@given(single_peaked())
def test_peak_search_finds_the_grid_maximum_of_a_single_peaked_response(case):
    values, k, start = case
    calls = []

    def rms_at(freqs):
        calls.append(list(freqs))
        return [values[GRID.index(f)] for f in freqs]
    f_peak, rms_peak, sampled = peak_search(rms_at, GRID, start)
    assert f_peak == GRID[k] and rms_peak == values[k]
    # it samples the start window, then only the grid points between it and the peak,
    # plus one beyond the peak when the window does not already bracket it (two, on both
    # sides, when the window is a single frequency)
    lo, hi = GRID.index(start[0]), GRID.index(start[-1])
    need = set(range(min(lo, k), max(hi, k) + 1))
    assert need <= {GRID.index(f) for f in sampled}
    assert len(sampled) <= len(need) + (2 if len(start) == 1 else 1)
    assert all(len(c) <= 2 for c in calls[1:])
    assert len({f for c in calls for f in c}) == sum(len(c) for c in calls)   # nothing twice


def test_next_frequencies_steps_outwards_only_from_an_end():
    assert next_frequencies({7.6: 1.0, 7.8: 3.0, 8.0: 2.0}, GRID) == []
    assert next_frequencies({7.6: 3.0, 7.8: 2.0}, GRID) == [7.4]
    assert next_frequencies({7.6: 1.0, 7.8: 2.0}, GRID) == [8.0]
    assert next_frequencies({7.0: 5.0, 7.2: 1.0}, GRID) == []            # end of the grid
    assert next_frequencies({8.0: 1.0}, GRID) == [7.8, 8.2]
    with pytest.raises(ValueError, match="subset of the grid"):
        next_frequencies({8.3: 1.0}, GRID)
    assert set(PEAK_START) <= set(GRID)


def _fake_sweep_points(rms, runs=None):
    """A stand-in for refdem.run.sweep.sweep_points: rms(config) per point, no simulation."""
    from refdem.run.sweep import SweepResult

    def fake(points, out, progress, **kw):
        if runs is not None:
            runs.append((out.name, [p[0] for p in points]))
        configs = [p[1] for p in points]
        seeds = kw.get("seeds", 1)
        rows = [{"rms_x": rms(c), "rms_x_stderr": 0.01, "settled": True,
                 "energy_relative_residual": 1e-4, "rms_x_seed_sd": 0.02 if seeds > 1 else np.nan,
                 "n_seeds": seeds} for c in configs]
        return SweepResult(changes=[p[0] for p in points], configs=configs,
                           results=[None] * len(configs), rows=rows)
    return fake


def test_peak_figure_runs_the_search_in_rounds(tmp_path, monkeypatch):
    """fig14's compute with a fake sweep (a parabola per radius): each radius's peak on the
    grid is found; each round runs every curve's and radius's next points as one sweep."""
    peak = dict(zip(RADII, [7.4, 7.8, 8.4, 8.0]))   # a peak frequency per radius
    monkeypatch.setattr(figures, "PAPER_RADII", tuple(RADII))
    runs = []
    monkeypatch.setattr(figures, "sweep_points", _fake_sweep_points(
        lambda c: 1.0 - (c.excitation.frequency - peak[c.cavities.radius]) ** 2, runs))
    monkeypatch.setattr(figures, "_does_not_fit", lambda cfg, progress, store=None: None)
    compute = figures.FIGURES["fig14"].compute
    data = compute(tmp_path, False, {}, False)
    assert len(data["curves"]) == 4
    labels = [c["label"] for c in data["curves"]]
    for c in data["curves"]:
        assert c["peak_frequency"] == [peak[R] for R in c["R"]]
        assert c["peak_rms"] == [1.0] * 4
        assert np.allclose(c["caption_rms"], [1.0 - (8.3 - peak[R]) ** 2 for R in c["R"]])
    # round 0: every curve and radius at 7.8, 8.0, 8.3; round 1: 7.6 for R = 0.026 and
    # 0.030, 8.2 for 0.034 and 0.038; then R = 0.026 (peak 7.4) steps down to 7.4 and 7.2,
    # R = 0.034 (peak 8.4) up to 8.4 and 8.6; the same in every curve, all in one sweep
    expected = [{(R, f) for R in RADII for f in sorted(set(PEAK_START) | {8.3})},
                {(0.026, 7.6), (0.030, 7.6), (0.034, 8.2), (0.038, 8.2)},
                {(0.026, 7.4), (0.034, 8.4)}, {(0.026, 7.2), (0.034, 8.6)}]
    assert [name.split("-")[0] for name, _ in runs] == ["round0", "round1", "round2", "round3"]
    for (name, changes), want in zip(runs, expected):
        got = [(ch["curve"], ch["cavities.radius"], ch["excitation.frequency"]) for ch in changes]
        assert sorted(got) == sorted((lab, R, f) for lab in labels for R, f in want)
        assert name.startswith(f"{name.split('-')[0]}-{len(changes)}points-")
    sampled = (tmp_path / "sampled.csv").read_text().splitlines()
    assert sampled[0].split(",") == list(figures.SAMPLED_COLUMNS)
    assert len(sampled) == 1 + sum(len(ch) for _, ch in runs)
    json.dumps(data)    # the figure's data is plain JSON
    figures.FIGURES["fig14"].plot(data, tmp_path / "fig14.png")
    assert (tmp_path / "fig14.png").stat().st_size > 10_000


def test_figures_under_one_directory_share_one_store_of_points(tmp_path, monkeypatch):
    seen = []
    fig = figures.FIGURES["fig2"]
    monkeypatch.setitem(figures.FIGURES, "fig2", figures.Figure(
        fig.name, fig.title, fig.description,
        compute=lambda out, quick, kw, prog: seen.append(kw) or fig.compute(out, quick, kw, prog),
        plot=fig.plot))
    figures.make_figure("fig2", tmp_path, progress=False)
    figures.make_figure("fig2", tmp_path / "other", progress=False)
    assert [kw["points_dir"] for kw in seen] == [tmp_path / "points", tmp_path / "other" / "points"]


def test_a_point_without_a_steady_rms_is_never_the_peak():
    assert next_frequencies({7.8: float("nan"), 8.0: 2.0, 8.2: 1.0}, GRID) == []
    with pytest.raises(ValueError, match="no finite rms"):
        next_frequencies({7.8: float("nan")}, GRID)


def test_a_radius_whose_bed_does_not_fit_is_left_out_and_reported(tmp_path, monkeypatch):
    def rms(c):
        assert c.cavities.radius != 0.026 or c.particles_per_cavity < 300
        return 1.0 - (c.excitation.frequency - 8.0) ** 2

    def fits(cfg, progress, store=None):   # the rule of refdem.run.packing, without settling
        if cfg.particles_per_cavity > 300 and cfg.cavities.radius < 0.028:
            return "Filling: 320 particles per cavity do not fit under the lid"
        return None
    monkeypatch.setattr(figures, "sweep_points", _fake_sweep_points(rms))
    monkeypatch.setattr(figures, "_does_not_fit", fits)
    monkeypatch.setattr(figures, "PAPER_RADII", tuple(RADII))
    data = figures.FIGURES["fig14"].compute(tmp_path, False, {}, False)
    by_label = {c["label"]: c for c in data["curves"]}
    full = by_label["3 cavities, lambda 0.098"]
    assert full["R"] == RADII[1:] and list(full["left_out"]) == ["0.026"]
    assert len(full["peak_rms"]) == 3
    assert by_label["3 cavities, lambda 0.058"]["R"] == RADII
    figures.FIGURES["fig14"].plot(data, tmp_path / "fig14.png")
    # with an executor the beds are checked on its workers: the same verdicts
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(2) as ex:
        par = figures.FIGURES["fig14"].compute(tmp_path / "par", False, {"executor": ex}, True)
    assert [c["left_out"] for c in par["curves"]] == [c["left_out"] for c in data["curves"]]
    assert par["curves"] == data["curves"]


def test_does_not_fit_reads_the_packing_verdict():
    from refdem.model.presets import saeki2005
    tiny = saeki2005(per_cavity=2, radius=0.01, height=0.007, contacts=SOFT)
    assert figures._does_not_fit(tiny, False) is None
    crowded = saeki2005(per_cavity=10, radius=0.01, height=0.007, contacts=SOFT)
    assert "do not fit under the lid" in figures._does_not_fit(crowded, False)


def test_a_bed_that_does_not_fit_is_settled_once_per_store(tmp_path, monkeypatch):
    """The verdict is kept in the store (named by config + code hash): a second figure run
    reads it instead of settling the bed again; another configuration is settled anew."""
    from refdem.run import packing
    from refdem.model.presets import saeki2005
    crowded = saeki2005(per_cavity=10, radius=0.01, height=0.007, contacts=SOFT)
    why = figures._does_not_fit(crowded, False, store=tmp_path)
    assert "do not fit under the lid" in why
    assert len(list(tmp_path.glob("unfit-*.txt"))) == 1

    def no_settling(*a, **kw):
        raise AssertionError("the bed was settled again")
    monkeypatch.setattr(packing, "settled_packing", no_settling)
    assert figures._does_not_fit(crowded, False, store=tmp_path) == why
    with pytest.raises(AssertionError, match="settled again"):
        figures._does_not_fit(crowded.replace(**{"cavities.radius": 0.0101}), False, store=tmp_path)


def test_a_bed_that_does_not_come_to_rest_is_left_out_with_its_reason(tmp_path, monkeypatch):
    """packing's BedNotPrepared 'did not settle' is a verdict like 'does not fit' (reported,
    kept in the store); any other error of packing still stops the figure."""
    from refdem.run import packing
    from refdem.model.errors import BedNotPrepared
    from refdem.model.presets import saeki2005
    cfg = saeki2005(per_cavity=2, radius=0.01, height=0.007, contacts=SOFT)

    def restless(*a, **kw):
        raise BedNotPrepared(BedNotPrepared.DID_NOT_SETTLE, "the bed did not settle within 2.0 s "
                             "(max speed 0.0048 m/s > 0.002 m/s)")
    monkeypatch.setattr(packing, "settled_packing", restless)
    assert "did not settle" in figures._does_not_fit(cfg, False, store=tmp_path)
    assert len(list(tmp_path.glob("unfit-*.txt"))) == 1

    from refdem.model.errors import SimulationError

    def broken(*a, **kw):
        raise SimulationError("settling produced NaN at t = 0.01 s")
    monkeypatch.setattr(packing, "settled_packing", broken)
    with pytest.raises(SimulationError, match="NaN"):
        figures._does_not_fit(cfg.replace(**{"cavities.radius": 0.011}), False, store=tmp_path)


def test_beds_are_checked_in_parallel_on_a_process_pool(tmp_path, monkeypatch):
    """The real settling on two worker processes gives the serial verdicts."""
    from concurrent.futures import ProcessPoolExecutor
    from refdem.model.presets import saeki2005
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path / "cache"))
    tiny = saeki2005(per_cavity=2, radius=0.01, height=0.007, contacts=SOFT)
    beds = {("tiny", 0.01): tiny, ("crowded", 0.01): saeki2005(per_cavity=10, radius=0.01,
                                                                height=0.007, contacts=SOFT)}
    serial = figures._bed_verdicts(beds, None, False, tmp_path / "a")
    with ProcessPoolExecutor(2) as ex:
        par = figures._bed_verdicts(beds, ex, False, tmp_path / "b")
    assert par == serial
    assert serial[("tiny", 0.01)] is None and "do not fit" in serial[("crowded", 0.01)]


def test_a_point_not_steady_is_drawn_with_an_open_marker(tmp_path, monkeypatch):
    """_plot_response marks the points whose stationarity test failed (settled False) with
    an open marker and a legend entry; a curve without such points has none."""
    drawn = {}
    monkeypatch.setattr(figures, "_save",
                        lambda fig, path, **kw: drawn.setdefault(path.name, fig))
    f = [7.8, 8.0, 8.2]
    curve = {"label": "lambda 0.098", "frequency": f, "rms_x": [0.029, 0.0095, 0.006],
             "rms_x_stderr": [1e-4, 5e-5, 4e-5], "n_seeds": [3, 3, 3],
             "settled": [False, True, True], "reference_f": f,
             "primary_alone": [0.01, 0.05, 0.01], "rigid_grains": [0.05, 0.01, 0.005]}
    figures._plot_response({"curves": [curve]}, tmp_path / "a.png", "t")
    figures._plot_response({"curves": [{**curve, "settled": [True] * 3}]}, tmp_path / "b.png", "t")
    for name, expected in (("a.png", [(7.8, 29.0)]), ("b.png", [])):
        ax = drawn[name].axes[0]
        open_markers = [line for line in ax.get_lines() if line.get_markerfacecolor() == "white"]
        points = [(x, y) for line in open_markers for x, y in zip(line.get_xdata(), line.get_ydata())]
        assert len(points) == len(expected)
        for (x, y), (xe, ye) in zip(points, expected):
            assert (x, y) == (pytest.approx(xe), pytest.approx(ye))
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert any("not steady" in lab for lab in labels) == bool(expected)


def test_figure_table_writes_each_rms_with_its_error_seeds_duration_and_verdict():
    response = {"curves": [
        {"label": "a", "frequency": [7.8, 8.0], "rms_x": [0.029, 0.01385],
         "rms_x_stderr": [1.2e-4, 8e-5], "n_seeds": [3, 1], "duration": [20.0, 13.5],
         "settled": [False, True]},
        {"label": "b", "frequency": [8.0], "rms_x": [float("nan")], "rms_x_stderr": [float("nan")]}]}
    assert figures.figure_table(response) == (
        "| f (Hz) | rms x, a (mm) | rms x, b (mm) |\n|---|---|---|\n"
        "| 7.8 | 29.00 +- 0.12 (3 seeds, 20.0 s, not steady) | - |\n"
        "| 8 | 13.85 +- 0.08 (1 seed, 13.5 s) | - |\n")
    peak = {"caption_frequency": 8.3, "curves": [
        {"label": "c3", "R": [0.03], "peak_frequency": [7.8], "peak_rms": [0.029],
         "peak_rms_stderr": [1e-4], "peak_n_seeds": [3], "peak_duration": [20.0],
         "peak_settled": [False], "caption_rms": [0.005], "caption_rms_stderr": [3e-5],
         "caption_n_seeds": [1], "caption_duration": [6.0], "caption_settled": [True]}]}
    assert figures.figure_table(peak).splitlines()[2] == (
        "| c3 | 30 | 7.8 | 29.00 +- 0.10 (3 seeds, 20.0 s, not steady) "
        "| 5.00 +- 0.03 (1 seed, 6.0 s) |")
    assert figures.figure_table({"R": [1.0]}) == ""         # Figs. 2-3: no curves, no table


def test_figure_comparison_gives_each_points_ratio_and_z_and_the_peaks():
    new = {"curves": [{"label": "a", "frequency": [7.8, 8.0], "rms_x": [0.030, 0.0138],
                       "rms_x_stderr": [2e-4, 5e-5]},
                      {"label": "only new", "frequency": [8.0], "rms_x": [0.01]}]}
    old = {"curves": [{"label": "a", "frequency": [7.8, 8.0], "rms_x": [0.018, 0.0128],
                       "rms_x_stderr": [3e-4, 1.5e-4]}]}
    lines = figures.figure_comparison(new, old).splitlines()
    assert lines[0] == "**a**: peak 30.00 +- 0.20 mm at 7.8 Hz (older: 18.00 +- 0.30 mm at 7.8 Hz)"
    z = (0.030 - 0.018) / (1e-4 * (2 ** 2 + 3 ** 2) ** 0.5)
    assert lines[4] == f"| 7.8 | 30.00 +- 0.20 | 18.00 +- 0.30 | 1.667 | {z:+.1f} |"
    assert lines[5] == "| 8 | 13.80 +- 0.05 | 12.80 +- 0.15 | 1.078 | +6.3 |"
    assert "only new: not in the older run" in lines
    peak_new = {"curves": [{"label": "c", "R": [0.03], "peak_frequency": [7.8],
                            "peak_rms": [0.030], "peak_rms_stderr": [2e-4]}]}
    peak_old = {"curves": [{"label": "c", "R": [0.03], "peak_frequency": [8.0],
                            "peak_rms": [0.020], "peak_rms_stderr": [1e-4]}]}
    assert figures.figure_comparison(peak_new, peak_old).splitlines()[4] == (
        "| 30 | 7.8 | 30.00 +- 0.20 | 8 | 20.00 +- 0.10 | 1.500 |")


def test_seed_scatter_pools_each_points_relative_sd_by_its_degrees_of_freedom_once():
    """Pooled by hand: points of 3 seeds at 1 % and 2 % and one of 5 seeds at 0.5 %:
    sqrt((2 * 1 + 2 * 4 + 4 * 0.25) / 8) = sqrt(11 / 8) %; the one-seed point and the
    point a second file shares (the same rms, sd and n) are left out. The interval:
    chi-square quantiles of 8 degrees of freedom from a table, 17.535 and 2.180."""
    resp = {"curves": [{"label": "a", "frequency": [7.8, 8.0, 8.2, 8.4],
                        "rms_x": [0.01, 0.02, 0.004, 0.003],
                        "rms_x_seed_sd": [1e-4, 4e-4, 2e-5, float("nan")],
                        "n_seeds": [3, 3, 5, 1]}]}
    peaks = {"curves": [{"label": "b", "R": [0.03, 0.032], "peak_rms": [0.02, 0.01],
                         "peak_rms_seed_sd": [4e-4, None], "peak_n_seeds": [3, 1]}]}
    out = figures.seed_scatter([("resp.json", resp), ("peaks.json", peaks)])
    assert [(p[0], p[2], p[3], p[4]) for p in out["points"]] == [
        ("resp.json", "f", 7.8, 3), ("resp.json", "f", 8.0, 3), ("resp.json", "f", 8.2, 5)]
    assert out["shared"] == 1 and out["dof"] == 8
    assert out["pooled"] == pytest.approx(0.01 * (11 / 8) ** 0.5, rel=1e-12)
    lo, hi = out["interval"]
    assert lo == pytest.approx(out["pooled"] * (8 / 17.535) ** 0.5, rel=1e-4)
    assert hi == pytest.approx(out["pooled"] * (8 / 2.180) ** 0.5, rel=1e-3)
    table = figures.seed_scatter_table(out).splitlines()
    assert table[2] == "| resp.json | a | 7.8 Hz | 3 | 1.00 % |"
    assert table[-1].startswith("pooled over 3 points (8 degrees of freedom; 1 repeated")
    none = figures.seed_scatter([("x.json", {"curves": [{"label": "c", "frequency": [8.0],
                                                          "rms_x": [0.01], "n_seeds": [1]}]})])
    assert none["dof"] == 0 and np.isnan(none["pooled"])


@pytest.mark.parametrize("n_seeds", [1, 3])
def test_fig6_legend_sits_above_the_curves(n_seeds):
    import matplotlib.pyplot as plt
    t = np.linspace(0.0, 6.0, 6001)
    x, u = 9e-3 * np.sin(2 * np.pi * 8.3 * t), 1e-3 * np.cos(2 * np.pi * 8.3 * t)
    data = {"t": t, "x": x, "u": u, "rms_x": 6.32e-3, "rms_x_stderr": 2.2e-5, "n_seeds": n_seeds,
            "seed": 0}
    fig = figures._plot_fig6(data)
    try:
        ax = fig.axes[0]
        fig.canvas.draw()
        legend = ax.get_legend().get_window_extent()
        top_of_curves = ax.transData.transform((0.0, 9.0))[1]      # 9 mm: the largest |x|
        assert legend.y0 > top_of_curves                            # no curve under the legend
        label = ax.get_legend().get_texts()[0].get_text()
        assert ("over 3 seeds 6.32 +- 0.02 mm" in label) == (n_seeds == 3)
        assert "6.32" in label
    finally:
        plt.close(fig)


def test_the_table_printer_answers_help_and_prints_a_figures_table():
    """`python -m refdem.figures.paper` (quoted in docs/validation.md): --help prints its
    usage and exits 0 (it read "--help" as a file name), a data file prints its table."""
    import subprocess
    import sys
    from pathlib import Path
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([sys.executable, "-m", "refdem.figures.paper", "--help"], cwd=root,
                         capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("usage: python -m refdem.figures.paper")
    out = subprocess.run([sys.executable, "-m", "refdem.figures.paper",
                          "docs/figures/fig14_steady.json"], cwd=root, capture_output=True, text=True)
    assert out.returncode == 0
    assert out.stdout == (root / "docs/figures/fig14_steady.md").read_text()
