"""Seed ensembles: sweep(..., seeds=N), refdem sweep --seeds, make_figure(seeds=, resonance_seeds=).

The runs are tiny (one cavity of 6 grains, soft contacts, 0.2 s or less), so their numbers are not
the paper's: the tests compare the ensemble columns with numpy of the runs' own results,
and count the runs computed (the points' files in the store, the calls of simulate_batch).
"""

import csv
import json
import math
import os
from types import SimpleNamespace

import numpy as np
import pytest

import refdem.run.sweep as sw
from refdem.run.analysis import SEED_SCATTER
from refdem.cli.main import main
from refdem.figures import paper as figures
from refdem.run.sweep import (ENSEMBLE_QUANTITIES, ensemble_summary, point_id, seed_points,
                              summarize, sweep, sweep_points)

from .simhelpers import small_config, soft_contacts

#: Above the primary system's 8.19 Hz, so that 0.2 s (a 0.1 s steady window) holds 3 and
#: 4 periods: each run has a block error (3 or 4 blocks) as well as a between-seed scatter.
FREQS = [30.0, 40.0]
#: The columns of a point's row before seed ensembles (refdem.run.sweep.summarize's).
OLD_COLUMNS = ["point", "excitation_frequency", "rms_x", "rms_x_stderr", "rms_relative",
               "rms_relative_stderr", "steady_start", "settled", "n_blocks", "mean_power",
               "energy_relative_residual", "duration", "stop_reason", "steady_reason"]
NEW_COLUMNS = ["n_seeds", "error_includes_seeds", "rms_x_seed_sd", "rms_x_seed_stderr",
               "rms_x_run_stderr", "rms_relative_seed_sd", "rms_relative_seed_stderr",
               "rms_relative_run_stderr"]


@pytest.fixture(autouse=True)
def packing_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))


@pytest.fixture(scope="module")
def base():
    return small_config(per_cavity=6, n_cavities=1, duration=0.2)


#: The real simulate_batch (the recorders below wrap it, never one another).
REAL_SIMULATE_BATCH = sw.simulate_batch


def _recording(ran):
    """simulate_batch, recording the (frequency, seed) of every configuration it integrates."""
    real = REAL_SIMULATE_BATCH

    def record(configs, **kw):
        ran.extend((c.excitation.frequency, c.numerics.seed) for c in configs)
        return real(configs, **kw)
    return record


def _refusing(configs, **kw):
    raise AssertionError(f"{len(configs)} points were computed again")


@pytest.fixture(scope="module")
def ensembles(base, tmp_path_factory):
    """A one-seed sweep, then a three-seed sweep of the same points sharing its store."""
    os.environ.setdefault("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))
    root = tmp_path_factory.mktemp("seeds")
    store = root / "store"
    ran_one, ran_three = [], []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sw, "simulate_batch", _recording(ran_one))
        one = sweep(base, FREQS, out=root / "one", points_dir=store, progress=False)
        mp.setattr(sw, "simulate_batch", _recording(ran_three))
        three = sweep(base, FREQS, out=root / "three", points_dir=store, progress=False, seeds=3)
    return SimpleNamespace(root=root, store=store, one=one, three=three, ran_one=ran_one,
                           ran_three=ran_three)


def test_ensemble_columns_are_numpy_of_the_runs(ensembles):
    """Each point's row against numpy of its three runs' own results (SimulationResult)."""
    three = ensembles.three
    assert len(three.rows) == len(FREQS) and len(three.seed_rows) == 3 * len(FREQS)
    assert three.seed_column("rms_x").shape == (len(FREQS), 3)
    for k, (f, row) in enumerate(zip(FREQS, three.rows)):
        runs = three.seed_results[3 * k:3 * k + 3]
        assert [r.config.numerics.seed for r in runs] == [0, 1, 2]
        assert {r.config.excitation.frequency for r in runs} == {f}
        assert three.results[k] is runs[0] and three.configs[k].numerics.seed == 0
        assert row["point"] == k and row["excitation_frequency"] == f
        assert row["n_seeds"] == 3 and row["error_includes_seeds"] is True
        for q in ENSEMBLE_QUANTITIES:
            rms = np.array([getattr(r, q) for r in runs])
            err = np.array([getattr(r, q + "_stderr") for r in runs])
            assert np.all(np.isfinite(err)) and np.all(err > 0)    # each run has a block error
            sd = np.std(rms, ddof=1)
            assert sd > 0                                        # the beds differ
            assert row[q] == pytest.approx(np.mean(rms), rel=1e-14)
            assert row[q + "_seed_sd"] == pytest.approx(sd, rel=1e-12)
            assert row[q + "_seed_stderr"] == pytest.approx(sd / np.sqrt(3), rel=1e-12)
            run_part = np.sqrt(np.sum(err ** 2)) / 3          # sqrt(mean err^2) / sqrt(3)
            assert row[q + "_run_stderr"] == pytest.approx(run_part, rel=1e-12)
            floor = SEED_SCATTER * abs(np.mean(rms)) / np.sqrt(3)    # the pooled seed part
            assert row[q + "_stderr"] == pytest.approx(max(sd / np.sqrt(3), run_part, floor),
                                                       rel=1e-12)
        assert row["settled"] == all(r.settled for r in runs)
        assert row["steady_start"] == pytest.approx(np.mean([r.steady_start for r in runs]))
        assert row["mean_power"] == pytest.approx(np.mean([r.mean_power for r in runs]))
        assert row["energy_relative_residual"] == pytest.approx(
            np.mean([r.ledger["relative_residual"] for r in runs]))
        assert row["n_blocks"] == min(r.n_blocks for r in runs)
        # each run's own row: its seed and its own numbers
        for j, (run, seed_row) in enumerate(zip(runs, three.seed_rows[3 * k:3 * k + 3])):
            assert seed_row["point"] == k and seed_row["numerics_seed"] == j
            assert seed_row["rms_x"] == run.rms_x and seed_row["rms_x_stderr"] == run.rms_x_stderr
    # the tables on disk: one row per point, one per run
    out = ensembles.root / "three"
    table = list(csv.DictReader(open(out / "sweep.csv")))
    runs_table = list(csv.DictReader(open(out / "sweep_seeds.csv")))
    assert [float(r["rms_x"]) for r in table] == pytest.approx(three.column("rms_x"), rel=1e-15)
    per_point = np.array([float(r["rms_x"]) for r in runs_table]).reshape(len(FREQS), 3)
    np.testing.assert_allclose(per_point.mean(axis=1), three.column("rms_x"), rtol=1e-14)
    assert [int(r["numerics_seed"]) for r in runs_table] == [0, 1, 2] * len(FREQS)
    with np.load(out / "sweep.npz") as data:
        assert json.loads(str(data["meta"]))["seeds"] == 3
        np.testing.assert_array_equal(data["n_seeds"], [3, 3])


def test_ensemble_summary_reports_the_larger_error_part():
    """The rule on numbers: the between-seed error when it is the larger, the within-run
    part when the runs' own noise is larger, NaN run errors not hiding the seed part."""
    def run(rms, err):
        return {"rms_x": rms, "rms_x_stderr": err, "rms_relative": 2 * rms,
                "rms_relative_stderr": 2 * err, "settled": True, "n_blocks": 5}
    scattered = ensemble_summary([run(1.0, 0.01), run(1.2, 0.01)])
    assert scattered["rms_x_seed_sd"] == pytest.approx(np.std([1.0, 1.2], ddof=1))
    assert scattered["rms_x_stderr"] == pytest.approx(0.1)            # sd / sqrt(2) = 0.1
    assert scattered["rms_x_run_stderr"] == pytest.approx(0.01 / np.sqrt(2))
    noisy = ensemble_summary([run(1.0, 0.3), run(1.01, 0.4)])
    assert noisy["rms_x_stderr"] == pytest.approx(np.sqrt((0.09 + 0.16) / 2) / np.sqrt(2))
    assert noisy["rms_relative_stderr"] == pytest.approx(2 * noisy["rms_x_stderr"])
    blind = ensemble_summary([run(1.0, float("nan")), run(1.2, 0.01)])
    assert math.isnan(blind["rms_x_run_stderr"])
    assert blind["rms_x_stderr"] == pytest.approx(0.1)
    assert math.isnan(ensemble_summary([run(float("nan"), 0.1), run(1.0, 0.1)])["rms_x_stderr"])
    mixed = ensemble_summary([run(1.0, 0.1), {**run(1.0, 0.1), "settled": False, "n_blocks": 3}])
    assert mixed["settled"] is False and mixed["n_blocks"] == 3
    with pytest.raises(ValueError, match="at least one"):
        ensemble_summary([])


def test_one_seed_gives_the_old_table(ensembles, base):
    """seeds=1: the columns and numbers of before (a point's changes, then summarize of its
    run), the new columns after them, and the points' files named as before."""
    one = ensembles.one
    assert one.seeds == 1 and one.seed_results == one.results
    for k, (f, row) in enumerate(zip(FREQS, one.rows)):
        assert list(row) == OLD_COLUMNS + NEW_COLUMNS
        old = {"point": k, "excitation_frequency": f, **summarize(one.results[k])}
        errors = ("rms_x_stderr", "rms_relative_stderr")
        assert {c: row[c] for c in OLD_COLUMNS if c not in errors} == \
            {c: v for c, v in old.items() if c not in errors}
        for q in ("rms_x", "rms_relative"):   # the run's error with the pooled seed scatter
            assert row[q + "_stderr"] == pytest.approx(
                math.hypot(old[q + "_stderr"], SEED_SCATTER * old[q]), rel=1e-12)
        assert row["n_seeds"] == 1 and row["error_includes_seeds"] is False
        assert math.isnan(row["rms_x_seed_sd"]) and math.isnan(row["rms_x_seed_stderr"])
        assert row["rms_x_run_stderr"] == one.results[k].rms_x_stderr < row["rms_x_stderr"]
        assert row["rms_relative_run_stderr"] < row["rms_relative_stderr"]
        # the three-seed sweep loaded this very run as its seed 0
        assert {c: ensembles.three.seed_rows[3 * k][c] for c in OLD_COLUMNS[1:]
                if c not in errors} == {c: row[c] for c in OLD_COLUMNS[1:] if c not in errors}
    out = ensembles.root / "one"
    header = (out / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header == OLD_COLUMNS + NEW_COLUMNS
    assert not (out / "sweep_seeds.csv").exists()
    manifest = json.loads((out / "sweep.json").read_text())
    assert "seeds" not in manifest
    assert manifest["points"] == [point_id(base.replace(**{"excitation.frequency": f}))
                                  for f in FREQS]
    assert sorted(ensembles.ran_one) == [(f, 0) for f in FREQS]


def test_seed_runs_are_stored_and_a_rerun_loads_them(ensembles, base, monkeypatch, tmp_path):
    """The three-seed sweep computed only the seeds the one-seed sweep lacked; each run is a
    file of the store named by its whole configuration; run again, nothing is computed."""
    assert sorted(ensembles.ran_three) == sorted((f, s) for f in FREQS for s in (1, 2))
    expected = {f"{point_id(base.replace(**{'excitation.frequency': f, 'numerics.seed': s}))}.npz"
                for f in FREQS for s in range(3)}
    assert {p.name for p in ensembles.store.glob("*.npz")} == expected
    manifest = json.loads((ensembles.root / "three" / "sweep.json").read_text())
    assert manifest["seeds"] == 3 and len(manifest["points"]) == 6
    monkeypatch.setattr(sw, "simulate_batch", _refusing)
    for out in (ensembles.root / "three", tmp_path / "fresh"):
        again = sweep(base, FREQS, out=out, points_dir=ensembles.store, progress=False, seeds=3)
        np.testing.assert_array_equal(again.column("rms_x"), ensembles.three.column("rms_x"))
        np.testing.assert_array_equal(again.column("rms_x_stderr"),
                                      ensembles.three.column("rms_x_stderr"))
    assert len(list(ensembles.store.glob("*.npz"))) == 6


@pytest.mark.parametrize("bad", [0, -1, 1.5, True, "2"])
def test_bad_seeds_are_refused_before_anything_runs(base, bad, monkeypatch):
    monkeypatch.setattr(sw, "simulate_batch", _refusing)
    message = rf"sweep seeds = {bad!r} is (out of range|not allowed): must be an integer >= 1"
    with pytest.raises(ValueError, match=message):
        sweep(base, FREQS, progress=False, seeds=bad)
    with pytest.raises(ValueError, match=message):
        sweep_points([({}, base)], progress=False, seeds=bad)


def test_seeds_with_a_swept_seed_are_refused(base, monkeypatch):
    """seeds >= 2 and a swept numerics.seed would overlap (seed 0 + 1 is seed 1): refused;
    one base seed for every point is not swept, and runs at that seed + 0, 1."""
    monkeypatch.setattr(sw, "simulate_batch", _refusing)
    with pytest.raises(ValueError, match=r"sweep seeds = 2 is not allowed with numerics.seed "
                                         r"swept .*numerics.seed = \[0, 1\]"):
        sweep(base, FREQS, seed=[0, 1], seeds=2, progress=False)
    twins = [({"label": "a"}, base), ({"label": "b"}, base.replace(**{"numerics.seed": 5}))]
    with pytest.raises(ValueError, match=r"numerics.seed = \[0, 5\]"):
        sweep_points(twins, seeds=3, progress=False)

    class Ran(Exception):
        pass
    ran = []

    def stop(configs, **kw):
        ran.extend(c.numerics.seed for c in configs)
        raise Ran
    monkeypatch.setattr(sw, "simulate_batch", stop)
    with pytest.raises(Ran):
        sweep(base, FREQS[:1], seed=4, seeds=2, progress=False)
    assert ran == [4, 5]
    runs, point_of = seed_points([({"f": 1}, base), ({"f": 2}, base)], 2)
    assert point_of == [0, 0, 1, 1]
    assert [ch for ch, _ in runs] == [{"f": 1, "numerics.seed": 0}, {"f": 1, "numerics.seed": 1},
                                      {"f": 2, "numerics.seed": 0}, {"f": 2, "numerics.seed": 1}]


# ---- the command line -------------------------------------------------------------------

TINY = ["--per-cavity", "6", "--duration", "0.03", "--cavities", "1", "--no-progress",
        "--set", "contacts.particle_particle.stiffness=1e5",
        "--set", "contacts.particle_wall.stiffness=1.3e5"]


@pytest.mark.parametrize("bad", ["0", "-1", "1.5", "two"])
def test_cli_sweep_refuses_bad_seeds_in_one_line(bad, tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", *TINY, "--frequencies", "8", "--seeds", bad, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seeds" in err[0] and bad in err[0], err
    assert not out.exists()


def test_cli_sweep_refuses_seeds_with_a_swept_seed(tmp_path, capsys):
    out = tmp_path / "sw"
    assert main(["sweep", *TINY, "--frequencies", "8", "--vary", "seed=0,1", "--seeds", "2",
                 "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seeds 2 and --vary seed=0,1 both vary numerics.seed" in err[0]
    assert not out.exists()


def test_cli_sweep_with_seeds(tmp_path, capsys):
    out = tmp_path / "sw"
    args = ["sweep", *TINY, "--frequencies", "8", "9", "--seeds", "2", "--out", str(out),
            "--workers", "1"]
    assert main(args) == 0
    assert "between-seed standard error of the mean over 2 seeds" in capsys.readouterr().out
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    runs = list(csv.DictReader(open(out / "sweep_seeds.csv")))
    assert len(rows) == 2 and len(runs) == 4
    assert [r["numerics_seed"] for r in runs] == ["0", "1", "0", "1"]
    for k, row in enumerate(rows):
        rms = np.array([float(r["rms_x"]) for r in runs[2 * k:2 * k + 2]])
        assert row["n_seeds"] == "2" and row["error_includes_seeds"] == "True"
        assert float(row["rms_x"]) == pytest.approx(rms.mean(), rel=1e-12)
        assert float(row["rms_x_seed_sd"]) == pytest.approx(np.std(rms, ddof=1), rel=1e-9)
    assert len(list((out / "points").glob("*.npz"))) == 4
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.npz")}
    assert main(args) == 0                        # resumes: nothing to run
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.npz")} == stamps


def test_sweep_help_says_which_error_a_number_carries(capsys):
    for command in ("sweep", "figure"):
        assert main([command, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        assert "Which error a number carries" in text and "--seeds N" in text
        assert "between-seed standard error" in text and "block standard error" in text


# ---- figures ----------------------------------------------------------------------------

#: A response "figure" of one tiny curve (the quick grid, 7.4-9.2 Hz, 0.15 s runs: the rms of
#: a transient, without block errors, enough to rank the frequencies).
TINY_CURVE = [("tiny", dict(per_cavity=6, n_cavities=1, contacts=soft_contacts()))]


@pytest.fixture
def tiny_fig8(monkeypatch):
    monkeypatch.setattr(figures, "QUICK_DURATION", 0.15)
    monkeypatch.setitem(figures.FIGURES, "fig8", figures._response_figure(
        "fig8", "tiny", TINY_CURVE, "rms of x versus f."))


def test_resonance_seeds_rerun_only_the_resonance_points(tiny_fig8, tmp_path, monkeypatch):
    """fig8 (one tiny curve) with seeds=1, resonance_seeds=3: the four frequencies at seed 0,
    then only the largest rms and its grid neighbours at seeds 1 and 2; seeds=2 afterwards
    computes seed 1 of the other frequencies alone; run again, nothing."""
    freqs = list(figures.QUICK_FREQUENCIES)
    ran = []
    monkeypatch.setattr(sw, "simulate_batch", _recording(ran))
    png, data = figures.make_figure("fig8", tmp_path, quick=True, progress=False,
                                    resonance_seeds=3)
    assert png.parent.name == "fig8-quick-resonance3"
    assert sorted(ran[:4]) == [(f, 0) for f in freqs]
    curve = data["curves"][0]
    assert curve["frequency"] == freqs
    one_seed = figures.sweep(figures.saeki2005(**TINY_CURVE[0][1], duration=0.15), freqs,
                             out=tmp_path / "check", points_dir=tmp_path / "points",
                             progress=False)          # loads the four seed-0 runs
    rms0 = one_seed.column("rms_x")
    k = int(np.nanargmax(rms0))
    resonance = freqs[max(k - 1, 0):k + 2]
    assert figures.resonance_frequencies(dict(zip(freqs, rms0))) == resonance
    assert sorted(ran[4:]) == sorted((f, s) for f in resonance for s in (1, 2))
    assert len(ran) == 4 + 2 * len(resonance) < 4 * 3
    assert len(list((tmp_path / "points").glob("*.npz"))) == len(ran)
    assert curve["n_seeds"] == [3 if f in resonance else 1 for f in freqs]
    assert curve["error_includes_seeds"] == [f in resonance for f in freqs]
    rerun = sweep_points([({"excitation.frequency": f},
                           one_seed.configs[freqs.index(f)]) for f in resonance],
                         seeds=3, out=tmp_path / "check3", points_dir=tmp_path / "points",
                         progress=False)
    for f, row in zip(resonance, rerun.rows):
        i = freqs.index(f)
        assert curve["rms_x"][i] == row["rms_x"] and curve["rms_x_stderr"][i] == row["rms_x_stderr"]
        assert curve["rms_x_seed_sd"][i] == row["rms_x_seed_sd"]
    for i, f in enumerate(freqs):
        if f not in resonance:
            assert curve["rms_x"][i] == rms0[i] and math.isnan(curve["rms_x_seed_sd"][i])
            # how long each point ran and why it stopped are in the figure's data
            assert curve["duration"][i] == one_seed.rows[i]["duration"] > 0
            assert curve["stop_reason"][i] == one_seed.rows[i]["stop_reason"] == "duration"
            assert curve["settled"][i] is one_seed.rows[i]["settled"]
    saved = json.loads((png.parent / "fig8.json").read_text())
    assert saved["curves"][0]["n_seeds"] == curve["n_seeds"]
    assert (png.parent / "fig8.md").read_text() == figures.figure_table(saved)
    assert "(3 seeds, 0.1 s" in (png.parent / "fig8.md").read_text()
    ran.clear()
    _, two = figures.make_figure("fig8", tmp_path, quick=True, progress=False, seeds=2)
    assert sorted(ran) == sorted((f, 1) for f in freqs if f not in resonance)
    assert two["curves"][0]["n_seeds"] == [2] * 4
    ran.clear()
    figures.make_figure("fig8", tmp_path, quick=True, progress=False, resonance_seeds=3)
    assert ran == []


def _fake_sweep_points(calls):
    """sweep_points without simulation: rms a parabola peaked at 8.0 Hz, the seeds recorded."""
    from refdem.run.sweep import SweepResult

    def fake(points, out, progress, seeds=1, **kw):
        calls.append((out.name, seeds, [p[0] for p in points]))
        rows = [{"rms_x": 1.0 - (c.excitation.frequency - 8.0) ** 2, "rms_x_stderr": 0.01 * seeds,
                 "rms_x_seed_sd": 0.03 if seeds > 1 else float("nan"), "n_seeds": seeds,
                 "settled": True, "energy_relative_residual": 1e-4} for _, c in points]
        return SweepResult(changes=[p[0] for p in points], configs=[p[1] for p in points],
                           results=[None] * len(points), rows=rows)
    return fake


def test_peak_search_reruns_each_radius_peak_with_the_resonance_seeds(tmp_path, monkeypatch):
    """fig15's peak search with seeds=2: every round with 2 seeds, then one call with 4
    seeds of each (curve, radius)'s peak frequency alone; its rows replace the peaks'."""
    calls = []
    monkeypatch.setattr(figures, "sweep_points", _fake_sweep_points(calls))
    monkeypatch.setattr(figures, "_does_not_fit", lambda cfg, progress, store=None: None)
    data = figures.FIGURES["fig15"].compute(tmp_path, True, {"seeds": 2}, False,
                                            resonance_seeds=4)
    *rounds, last = calls
    assert rounds and all(seeds == 2 for _, seeds, _ in rounds)
    assert last[0].startswith("resonance-") and last[1] == 4
    assert sorted((ch["curve"], ch["cavities.radius"], ch["excitation.frequency"])
                  for ch in last[2]) == sorted((c["label"], R, 8.0) for c in data["curves"]
                                               for R in c["R"])
    for c in data["curves"]:
        assert c["peak_frequency"] == [8.0] * len(c["R"])
        assert c["peak_n_seeds"] == [4] * len(c["R"]) and c["caption_n_seeds"] == [2] * len(c["R"])
        assert c["peak_rms_stderr"] == [0.04] * len(c["R"])
        assert c["caption_rms_stderr"] == [0.02] * len(c["R"])
    sampled = list(csv.DictReader(open(tmp_path / "sampled.csv")))
    assert {(r["frequency"], r["n_seeds"]) for r in sampled if r["frequency"] == "8.0"} == {
        ("8.0", "4")}
    assert all(r["n_seeds"] == "2" for r in sampled if r["frequency"] != "8.0")
    calls.clear()
    figures.FIGURES["fig15"].compute(tmp_path / "same", True, {"seeds": 2}, False,
                                     resonance_seeds=2)
    assert all(seeds == 2 for _, seeds, _ in calls)         # K = seeds: no rerun


@pytest.mark.parametrize("name, kw, message", [
    ("fig10", dict(seeds=2), "make_figure seeds = 2 is not allowed for fig10: must be 1"),
    ("fig2", dict(seeds=3), "make_figure seeds = 3 is not allowed for fig2"),
    ("fig6", dict(seeds=2, resonance_seeds=3),
     "make_figure resonance_seeds = 3 is not allowed for fig6"),
    ("fig8", dict(seeds=3, resonance_seeds=2),
     r"make_figure resonance_seeds = 2 is out of range: must be an integer >= make_figure seeds"),
    ("fig8", dict(seeds=0), "make_figure seeds = 0 is out of range: must be an integer >= 1"),
    ("fig8", dict(seeds=True), "make_figure seeds = True is not allowed"),
])
def test_make_figure_refuses_seeds_it_cannot_use(name, kw, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        figures.make_figure(name, tmp_path, progress=False, **kw)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("args, text", [(["fig8", "--seeds", "0"], "--seeds = 0 is out of range"),
                                        (["fig10", "--seeds", "2"], "--seeds = 2 is not allowed"),
                                        (["fig8", "--seeds", "2", "--resonance-seeds", "1"],
                                         "--resonance-seeds = 1 is out of range"),
                                        (["fig8", "--seeds", "x"], "--seeds")])
def test_cli_figure_refuses_bad_seeds_in_one_line(args, text, tmp_path, capsys):
    assert main(["figure", *args, "--quick", "--out", str(tmp_path / "f"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and text in err[0], err
    assert not (tmp_path / "f").exists()


def test_a_run_that_stops_is_named_by_its_point_and_seed(ensembles, base, monkeypatch, tmp_path):
    """seeds=4 on (a copy of) the store of the three-seed sweep: only seed 3 of each point
    runs; the one of 40 Hz stops (a guard), the other is computed and saved, and SweepFailed
    names point 1 at numerics.seed = 3."""
    import shutil
    from refdem.model.errors import SimulationError
    from refdem.run.sweep import SweepFailed
    ran = []
    record = _recording(ran)

    def guard_at_40_hz(configs, **kw):
        if any(c.excitation.frequency == 40.0 for c in configs):
            raise SimulationError("simulated guard stop")
        return record(configs, **kw)
    monkeypatch.setattr(sw, "simulate_batch", guard_at_40_hz)
    store = shutil.copytree(ensembles.store, tmp_path / "store")
    with pytest.raises(SweepFailed, match=r"1 of 8 points \(runs of 2 points, one per seed\) "
                       r"stopped; the other 7 points are saved in .*point 1 \(excitation."
                       r"frequency=40.0, numerics.seed=3\): simulated guard stop") as info:
        sweep(base, FREQS, out=tmp_path / "four", points_dir=store, progress=False, seeds=4,
              max_batch=1)
    assert ran == [(30.0, 3)]
    ((index, changes, exc),) = info.value.failures
    assert index == 1 and changes == {"excitation.frequency": 40.0, "numerics.seed": 3}
    assert info.value.saved == 7
    assert len(list(store.glob("*.npz"))) == 7


def test_fig9_runs_three_seeds_per_point_by_default_and_the_others_one(tmp_path):
    """Fig. 9's between-seed scatter at a = 0.5 mm (1.3 % pooled, docs/validation.md) is twice
    the 0.6 % a one-seed error bar assumes, so at the paper's resolution it runs 3 seeds per
    point unless told otherwise; quick figures and the other figures run 1; an explicit
    count wins."""
    assert figures.figure_seeds("fig9") == (3, 3)
    assert figures.figure_seeds("fig9", quick=True) == (1, 1)
    assert figures.figure_seeds("fig9", 1) == (1, 1)
    assert figures.figure_seeds("fig9", None, 5) == (3, 5)
    for name in ("fig2", "fig6", "fig8", "fig10", "fig14"):
        assert figures.figure_seeds(name) == (1, 1), name
    assert figures.check_figure_outputs("fig9", tmp_path).name == "fig9-seeds3"
    assert figures.check_figure_outputs("fig9", tmp_path, quick=True).name == "fig9-quick"
    assert figures.check_figure_outputs("fig8", tmp_path).name == "fig8"
