"""refdem bench stepped: the continued state, a stepped chain, the study end to end and resumed."""

import json
import math
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from refdem.model.scene import scene_from_configs
from refdem.model.state import State
from refdem.run.simulate import simulate
from refdem.studies import harness, stepped

from .simhelpers import small_config


def _state(t, n=5, seed=1):
    rng = np.random.default_rng(seed)
    return State(t, rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), rng.normal(size=(n, 3)),
                 np.array([0.004]), np.array([-0.03]), np.zeros(n, np.int64),
                 np.zeros(n, np.int64), integrator_state="history")


def _u(config, t):
    """(u, du/dt / w) of the support of ``config`` at t, as the scene computes it."""
    scene = scene_from_configs([config], config.time_step())
    u, du = scene.support(t)
    return float(u[0]), float(du[0]) / (2 * math.pi * config.excitation.frequency)


@pytest.mark.parametrize("phase", ["cos", "sin"])
@pytest.mark.parametrize("t_old", [0.0, 0.05, 1.2345, 11.987654321])
def test_continue_from_keeps_the_support_phase_and_the_state(phase, t_old):
    old = small_config(frequency=7.6, phase=phase)
    new = old.replace(**{"excitation.frequency": 7.8})
    st = _state(t_old)
    cont = stepped.continue_from(st, new, previous=old)
    period = 1.0 / 7.8
    assert -period < cont.t <= 0.0
    a = old.excitation.amplitude
    u_old, s_old = _u(old, t_old)
    u_new, s_new = _u(new, cont.t)
    assert u_new == pytest.approx(u_old, abs=1e-12 * a)      # the support is continuous
    assert s_new == pytest.approx(s_old, abs=1e-12 * a)      # and so is its phase
    for k in ("pos", "vel", "omega", "x", "v", "system", "group"):
        assert np.array_equal(getattr(cont, k), getattr(st, k))
    for k in ("pos", "vel", "omega", "x", "v"):
        assert getattr(cont, k) is not getattr(st, k)           # copies: the old one stays
    assert cont.integrator_state is None


def test_continue_from_a_result_and_its_refusals():
    old = small_config(frequency=8.0)
    new = old.replace(**{"excitation.frequency": 7.8})
    st = _state(0.3)
    via_result = stepped.continue_from(SimpleNamespace(config=old, final_state=st), new)
    assert via_result.t == stepped.continue_from(st, new, previous=old).t
    with pytest.raises(ValueError, match="previous run's config"):
        stepped.continue_from(st, new)
    with pytest.raises(ValueError, match="amplitude and phase"):
        stepped.continue_from(st, new.replace(**{"excitation.amplitude": 0.002}), previous=old)
    with pytest.raises(ValueError, match="no final_state"):
        stepped.continue_from(SimpleNamespace(config=old, final_state=None), new)


def test_continue_from_puts_the_prescribed_cavity_on_the_new_trajectory():
    old = small_config(frequency=7.6, model="prescribed")
    new = old.replace(**{"excitation.frequency": 8.2})
    cont = stepped.continue_from(_state(0.77), new, previous=old)
    u, du = stepped.support(new, cont.t)
    assert cont.x[0] == u and cont.v[0] == du


def test_state_file_round_trip(tmp_path):
    cfg = small_config()
    st = _state(0.123)
    path = stepped.save_state(tmp_path / "s.npz", st, cfg, "refdem-numpy")
    back, meta = stepped.load_state(path)
    assert back.t == st.t and meta["config"] == cfg and meta["backend"] == "refdem-numpy"
    for k in ("pos", "vel", "omega", "x", "v", "system", "group"):
        assert np.array_equal(getattr(back, k), getattr(st, k))


def test_a_stepped_chain_runs_and_its_records_start_within_a_period_before_zero(cache):
    quick = dict(stepped.QUICK)            # the quick study's tiny bed (shared with small_study)
    first = stepped.case_config(quick, 7.6).replace(**{"numerics.duration": 0.05})
    res = simulate(first, progress=False)
    assert res.final_state is not None and res.final_state.t == pytest.approx(0.05, abs=res.dt)
    # the next one runs over two periods: the analysis counts whole periods from t = 0
    nxt = first.replace(**{"excitation.frequency": 7.8, "numerics.duration": 0.3})
    initial = stepped.continue_from(res, nxt)
    res2 = simulate(nxt, initial=initial, progress=False)
    period = 1.0 / 7.8
    assert res2.t[0] == initial.t and -period < res2.t[0] <= 0.0
    # the support is continuous across the switch and the run lasts its duration from t0
    u_end, _ = stepped.support(first, res.final_state.t)
    assert res2.u[0] == pytest.approx(u_end, abs=1e-12)
    assert res2.x[0] == res.final_state.x[0]
    assert res2.t[-1] - res2.t[0] == pytest.approx(0.3, abs=nxt.numerics.record_every * res2.dt)
    assert np.isfinite(res2.rms_x) and res2.steady_start >= 0.0     # from the first whole period
    rec = stepped.run_record(res2, "7.6 Hz")
    assert rec["time_run_s"] == pytest.approx(res2.t[-1] - res2.t[0])
    assert rec["transient_s"] == pytest.approx(res2.steady_start - res2.t[0])


#: A small quick study for the default suite: 2 frequencies, 0.2 s runs (reference).
SMALL = ["--quick", "--backend", "reference", "--frequencies", "7.8", "8.0",
         "--max-duration", "0.2"]
COLUMNS = ("| f (Hz) | start | from | transient (s) | time run (s) | stop | rms x (mm) "
           "| saved run (s) | saved transient (s) | z vs rest |")


@pytest.fixture(scope="module")
def small_study(tmp_path_factory, cache_dir):
    """The small quick study, run once for the module: (out dir, JSON result, report)."""
    mp = pytest.MonkeyPatch()
    mp.setenv("REFDEM_CACHE", str(cache_dir))
    root = tmp_path_factory.mktemp("stepped")
    out = root / "runs"
    try:
        settings = stepped.settings_from(harness.study_parser(stepped).parse_args(
            SMALL + ["--out", str(out)]))
        result = stepped.study(settings, lambda msg: None, progress=False)
    finally:
        mp.undo()
    return out, result, stepped.report(result)


def test_the_quick_study_runs_end_to_end(small_study):
    out, result, text = small_study
    assert COLUMNS in text and "| z up - down |" in text
    assert "hysteresis:" in text and "simulated time of the whole sweep" in text
    rows = result["rows"]
    assert [r["frequency_hz"] for r in rows] == [7.8, 8.0]
    assert rows[0]["up"]["from"] == "rest" and rows[1]["up"]["from"] == "7.8 Hz"
    assert rows[1]["down"]["from"] == "rest" and rows[0]["down"]["from"] == "8 Hz"
    assert rows[1]["up"]["start_time_s"] <= 0.0 and rows[0]["rest"]["start_time_s"] == 0.0
    assert result["runs_made"] == {"rest": 2, "up": 1, "down": 1}
    for r in rows:
        for s in stepped.STARTS:
            assert r[s]["time_run_s"] == pytest.approx(0.2, abs=1e-3)
            assert r[s]["stop_reason"] == "max_duration"      # 0.2 s is never steady
    for start, f in (("rest", 7.8), ("rest", 8.0), ("up", 8.0), ("down", 7.8)):
        res_path, st_path = stepped.Store(out, "").paths(start, f)
        assert res_path.exists() and st_path.exists()
    assert not stepped.Store(out, "").paths("up", 7.8)[0].exists()   # the rest run is its first
    json.dumps(result)                                        # the --output file's content


def _numbers(result):
    return [(r["frequency_hz"], s, r[s]["rms_x"], r[s]["rms_x_stderr"], r[s]["transient_s"],
             r[s]["time_run_s"], r[s]["start_time_s"]) for r in result["rows"] for s in stepped.STARTS]


def test_a_resumed_chain_gives_the_numbers_of_an_uninterrupted_one(small_study, tmp_path,
                                                                    cache_dir, monkeypatch):
    out, result, _ = small_study
    monkeypatch.setenv("REFDEM_CACHE", str(cache_dir))
    again = tmp_path / "runs"
    shutil.copytree(out, again)
    for p in stepped.Store(again, "").paths("up", 8.0):    # interrupted before its last link:
        p.unlink()                                          # it continues from a saved state
    settings = stepped.settings_from(harness.study_parser(stepped).parse_args(
        SMALL + ["--out", str(again)]))
    resumed = stepped.study(settings, lambda msg: None, progress=False)
    assert resumed["runs_made"] == {"rest": 0, "up": 1, "down": 0}
    np.testing.assert_equal(_numbers(resumed), _numbers(result))    # exactly (nan == nan)
    # a rerun of a complete study runs nothing
    assert stepped.study(settings, lambda msg: None, progress=False)["runs_made"] == \
        {"rest": 0, "up": 0, "down": 0}


def test_runs_of_other_settings_are_refused(small_study, tmp_path, cache_dir, monkeypatch):
    out, _, _ = small_study
    monkeypatch.setenv("REFDEM_CACHE", str(cache_dir))
    again = tmp_path / "runs"
    shutil.copytree(out, again)
    settings = stepped.settings_from(harness.study_parser(stepped).parse_args(
        SMALL + ["--out", str(again), "--rms-target", "0.02"]))
    with pytest.raises(ValueError, match="other settings"):
        stepped.study(settings, lambda msg: None, progress=False)


def test_bad_frequencies_are_refused(capsys):
    assert stepped.main(["--frequencies", "8.0"]) == 2
    assert "at least 2 frequencies" in capsys.readouterr().err
    assert stepped.main(["--frequencies", "8.0", "7.8"]) == 2
    assert "increasing" in capsys.readouterr().err


def test_the_study_is_registered():
    from refdem.studies import registry
    assert registry.by_name("stepped").module == "refdem.studies.stepped"


@pytest.mark.slow
def test_the_quick_cli_writes_its_json(tmp_path, capsys, cache):
    out = tmp_path / "s.json"
    assert stepped.main(["--quick", "--backend", "reference", "--out", str(tmp_path / "runs"),
                         "--output", str(out)]) == 0
    data = json.loads(out.read_text())
    assert [r["frequency_hz"] for r in data["rows"]] == [7.6, 7.8, 8.0]
    assert COLUMNS in capsys.readouterr().out


def test_the_hysteresis_z_with_the_seed_scatter_is_smaller_by_the_measured_scatter():
    """z_seed_score adds SEED_SCATTER x rms to each run's own error (checked by hand):
    two runs 2 % apart with 0.3 % own errors are 4.7 own errors apart, 2.1 with the seed
    scatter of 0.6 % each."""
    from refdem.run.analysis import SEED_SCATTER
    up = {"rms_x": 0.0102, "rms_x_stderr": 0.003 * 0.0102}
    down = {"rms_x": 0.0100, "rms_x_stderr": 0.003 * 0.0100}
    own = math.hypot(up["rms_x_stderr"], down["rms_x_stderr"])
    assert stepped.z_score(up, down) == pytest.approx(0.0002 / own, rel=1e-12)
    with_seeds = math.sqrt(own ** 2 + (SEED_SCATTER * 0.0102) ** 2 + (SEED_SCATTER * 0.0100) ** 2)
    assert stepped.z_seed_score(up, down) == pytest.approx(0.0002 / with_seeds, rel=1e-12)
    assert 4.5 < stepped.z_score(up, down) < 5.0 and 2.0 < stepped.z_seed_score(up, down) < 2.3
    assert math.isnan(stepped.z_seed_score({"rms_x": 0.0, "rms_x_stderr": 0.0},
                                           {"rms_x": 0.0, "rms_x_stderr": 0.0}))


def test_a_continued_run_shows_its_progress_from_its_own_start(monkeypatch, capsys):
    import re
    from refdem.run import progress as progress_module
    monkeypatch.setattr(progress_module, "_tqdm", lambda: None)       # the text bar
    monkeypatch.setattr(progress_module, "REDRAW_EVERY", 0.0)
    old = small_config(frequency=7.6, duration=0.02)
    first = simulate(old, progress=False)
    new = old.replace(**{"excitation.frequency": 7.8})
    start = stepped.continue_from(first, new)
    assert start.t < 0.0                                  # the support's phase kept: t0 in (-P, 0]
    simulate(new, progress=True, initial=start)
    err = capsys.readouterr().err
    shown = [float(m) for m in re.findall(r"t = (-?[0-9.]+)/", err)]
    assert shown and min(shown) >= 0.0                    # never a negative time (tqdm warned)
    assert shown[-1] == pytest.approx(0.02, abs=2 * new.time_step())
