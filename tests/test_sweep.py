"""Sweeps: batching, checkpoints and resume, executors (process pool, Dask LocalCluster)."""

import json
import re
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from refdem.run.analysis import envelope_steady_start, period_rms, sdof_amplitude, steady_rms
from refdem.run.simulate import simulate
from refdem.run.sweep import (AUTO_BATCHES_PER_WORKER, CheckpointError, expand, plan_batches,
                              plan_sweep_batches, point_id, sweep, sweep_points)

from .simhelpers import small_config

FREQS = [7.0, 8.5, 10.0]


@pytest.fixture(autouse=True)
def packing_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))


@pytest.fixture(scope="module")
def base():
    return small_config(per_cavity=10, duration=0.12)


@pytest.fixture(scope="module")
def serial(base, tmp_path_factory):
    import os
    os.environ.setdefault("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))
    return sweep(base, frequencies=FREQS, progress=False)


def test_expand_is_a_cartesian_product(base):
    pts = expand(base, frequencies=[8.0, 9.0], radius=[0.025, 0.03], seed=3)
    assert len(pts) == 4
    assert [p[0]["excitation.frequency"] for p in pts] == [8.0, 9.0, 8.0, 9.0]
    assert {p[1].cavities.radius for p in pts} == {0.025, 0.03}
    assert all(p[1].numerics.seed == 3 for p in pts)
    with pytest.raises(ValueError, match="Excitation.frequency = -1.0"):
        expand(base, frequencies=[8.0, -1.0])
    with pytest.raises(ValueError, match="swept twice"):
        expand(base, frequencies=[8.0], frequency=[9.0])


def test_batches_group_by_scene(base):
    cfgs = [p[1] for p in expand(base, frequencies=FREQS, radius=[0.025, 0.03])]
    batches = plan_batches(cfgs, max_batch=20)
    assert sorted(sum(batches, [])) == list(range(6))
    assert len(batches) == 1   # radius changes the wall stiffness but not the scene key's fields
    soft = [c.replace(**{"contacts.particle_particle.stiffness": 2e5}) for c in cfgs[:2]]
    assert len(plan_batches(cfgs + soft)) == 2
    assert all(len(b) <= 2 for b in plan_batches(cfgs, max_batch=2))
    assert len(plan_batches(cfgs, min_batches=3)) >= 3


def test_auto_sweeps_plan_several_batches_per_worker(base):
    """A run-until-steady sweep's points run for very different times (a batch lasts as
    long as its slowest system), so it is cut into AUTO_BATCHES_PER_WORKER batches per
    worker; a fixed-duration sweep into one per worker; in this process, one batch."""
    freqs = np.linspace(6.0, 10.0, 12)
    fixed = [p[1] for p in expand(base, frequencies=freqs)]
    auto = [c.replace(**{"numerics.duration": "auto"}) for c in fixed]
    assert AUTO_BATCHES_PER_WORKER >= 2
    assert len(plan_sweep_batches(fixed, workers=2)) == 2
    assert len(plan_sweep_batches(auto, workers=2)) == 2 * AUTO_BATCHES_PER_WORKER
    assert len(plan_sweep_batches(auto, workers=0)) == 1
    for batches in (plan_sweep_batches(auto, workers=2), plan_sweep_batches(fixed, workers=2)):
        assert sorted(sum(batches, [])) == list(range(12))


def test_sweep_equals_points_run_alone(base, serial):
    for k, f in enumerate(FREQS):
        alone = simulate(base.replace(**{"excitation.frequency": f}), progress=False)
        np.testing.assert_allclose(serial.results[k].x, alone.x, rtol=1e-12, atol=1e-15)
    assert np.all(np.isfinite(serial.column("rms_x")))


def test_interrupted_sweep_resumes_to_the_same_result(base, serial, tmp_path, monkeypatch):
    import refdem.run.sweep as sw
    calls = []
    real = sw.simulate_batch

    def dying(configs, **kw):
        calls.append(len(configs))
        if len(calls) == 2:
            raise KeyboardInterrupt("simulated crash")
        return real(configs, **kw)
    monkeypatch.setattr(sw, "simulate_batch", dying)
    with pytest.raises(KeyboardInterrupt):
        sweep(base, frequencies=FREQS, out=tmp_path, max_batch=1, progress=False)
    assert len(list((tmp_path / "points").glob("*.npz"))) == 1     # the first point survived
    monkeypatch.setattr(sw, "simulate_batch", real)
    resumed = sweep(base, frequencies=FREQS, out=tmp_path, max_batch=1, progress=False)
    assert len(calls) == 2    # only the missing points ran
    for a, b in zip(resumed.results, serial.results):
        np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(resumed.column("rms_x"), serial.column("rms_x"))
    assert (tmp_path / "sweep.csv").exists() and (tmp_path / "sweep.npz").exists()
    with np.load(tmp_path / "sweep.npz") as data:
        meta = json.loads(str(data["meta"]))
        assert len(meta["configs"]) == 3
        np.testing.assert_array_equal(data["rms_x"], serial.column("rms_x"))


def test_sweeps_sharing_a_point_store_reuse_each_others_points(base, serial, tmp_path,
                                                                monkeypatch):
    import refdem.run.sweep as sw
    store = tmp_path / "store"
    first = sweep(base, frequencies=FREQS[:2], out=tmp_path / "a", points_dir=store,
                  progress=False)
    assert len(list(store.glob("*.npz"))) == 2 and not (tmp_path / "a" / "points").exists()
    ran = []
    real = sw.simulate_batch
    monkeypatch.setattr(sw, "simulate_batch", lambda cfgs, **kw: ran.append(len(cfgs)) or
                        real(cfgs, **kw))
    second = sweep(base, frequencies=FREQS[1:], out=tmp_path / "b", points_dir=store,
                   progress=False)
    assert ran == [1]      # FREQS[1] came from the store: only FREQS[2] ran
    np.testing.assert_array_equal(second.results[0].x, first.results[1].x)
    np.testing.assert_array_equal(second.column("rms_x"), serial.column("rms_x")[1:])
    with pytest.raises(ValueError, match="points_dir .* needs out"):
        sweep(base, frequencies=FREQS[:1], points_dir=store, progress=False)


def test_a_list_of_points_from_different_bases_runs_as_one_sweep(base, serial, tmp_path):
    """sweep_points: points of two base configurations (not a cartesian product) in one call;
    each equals the cartesian sweep's point (same file name in a shared store, same numbers);
    the table's columns are the union of the points' changes."""
    store = tmp_path / "store"
    denser = base.replace(**{"filling.per_cavity": 12})
    points = [({"curve": "a", "excitation.frequency": FREQS[0]},
               base.replace(**{"excitation.frequency": FREQS[0]})),
              ({"curve": "b", "excitation.frequency": FREQS[1], "note": "denser"},
               denser.replace(**{"excitation.frequency": FREQS[1]}))]
    mixed = sweep_points(points, out=tmp_path / "mixed", points_dir=store, progress=False)
    np.testing.assert_array_equal(mixed.results[0].x, serial.results[0].x)
    alone = sweep(denser, frequencies=FREQS[1:2], out=tmp_path / "alone", points_dir=store,
                  progress=False)
    assert alone.rows[0]["rms_x"] == mixed.rows[1]["rms_x"]
    assert point_id(points[1][1]) == point_id(alone.configs[0])
    assert len(list(store.glob("*.npz"))) == 2          # the cartesian sweep loaded its point
    header = (tmp_path / "mixed" / "sweep.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["point", "curve", "excitation_frequency", "note"]
    # a column a point's changes lack holds that point's own value of the field (NaN for a label)
    partial = sweep_points([({"curve": "a"}, points[0][1]),
                            ({"excitation.frequency": FREQS[1], "numerics.seed": 7}, points[1][1])],
                           progress=False)
    assert partial.rows[0]["excitation_frequency"] == FREQS[0]
    assert partial.rows[0]["numerics_seed"] == base.numerics.seed
    assert partial.rows[1]["curve"] != partial.rows[1]["curve"]       # NaN
    with pytest.raises(ValueError, match="sweep point 0 .* must be a .changes dict, DamperConfig. pair"):
        sweep_points([base], progress=False)
    with pytest.raises(ValueError, match="no point"):
        sweep_points([], progress=False)


def test_corrupt_and_mismatched_checkpoints_are_reported(base, tmp_path):
    sweep(base, frequencies=FREQS[:1], out=tmp_path, progress=False)
    (path,) = (tmp_path / "points").glob("*.npz")
    good = path.read_bytes()
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(CheckpointError, match="cannot be read"):
        sweep(base, frequencies=FREQS[:1], out=tmp_path, progress=False)
    # a valid result of another configuration under this point's name
    other = sweep(base, frequencies=[12.0], progress=False).results[0]
    other.save(path)
    with pytest.raises(CheckpointError, match="different or incomplete run"):
        sweep(base, frequencies=FREQS[:1], out=tmp_path, progress=False)
    with pytest.raises(CheckpointError, match="holds a different sweep"):
        sweep(base, frequencies=[9.9], out=tmp_path, progress=False)


def test_process_pool_equals_serial(base, serial):
    with ProcessPoolExecutor(2) as ex:
        par = sweep(base, frequencies=FREQS, executor=ex, progress=False)
    np.testing.assert_array_equal(par.column("rms_x"), serial.column("rms_x"))


def test_process_pool_shows_the_progress_of_running_batches(base, serial, tmp_path, capfd):
    from refdem.run.progress import log_to_stderr, stop_logging_to_stderr
    handler = log_to_stderr()    # the sweep's lines are log records (logger refdem.run.sweep)
    try:
        with ProcessPoolExecutor(2) as ex:
            par = sweep(base, frequencies=FREQS, executor=ex, out=tmp_path, progress=True,
                        progress_every=0.02)
    finally:
        stop_logging_to_stderr(handler)
    np.testing.assert_array_equal(par.column("rms_x"), serial.column("rms_x"))
    err = capfd.readouterr().err
    running = [line for line in err.splitlines() if "running:" in line]
    assert running, err
    assert re.search(r"\d+ points? at \d+ %", running[-1]) and "left ~" in running[-1]
    assert f"{len(FREQS)}/{len(FREQS)} points done" in err
    assert not list(tmp_path.glob(".running-*"))   # removed when a batch ends


def test_a_batch_writes_its_progress_file_when_it_starts_shaking(base, tmp_path):
    """Not only after progress_every: the sweep shows a batch as running from its first
    steps (and tests that need both workers inside a batch wait for these files)."""
    from refdem.run.sweep_pool import _run_batch
    from refdem.run.observers import GUARD_EVERY
    pfile = tmp_path / ".running-0.json"
    res, = _run_batch([base], pfile, progress_every=3600.0)
    data = json.loads(pfile.read_text())
    assert data["duration"] == pytest.approx(res.config.numerics.max_time)
    # written once, at the first guard check: GUARD_EVERY steps into the shaking
    assert GUARD_EVERY * res.dt < res.t[-1] / 2
    assert data["t"] == pytest.approx(GUARD_EVERY * res.dt, rel=1e-9)


def test_progress_files_are_best_effort(tmp_path):
    from refdem.run.sweep_store import _read_progress, _write_progress
    assert _read_progress(tmp_path / "missing.json") == 0.0
    (tmp_path / "bad.json").write_text("{not json")
    assert _read_progress(tmp_path / "bad.json") == 0.0
    _write_progress(tmp_path / "p.json", [])          # nothing to report: no file, no error
    assert not (tmp_path / "p.json").exists()


def test_a_batchs_progress_is_that_of_its_running_systems(base, tmp_path):
    """In a run-until-steady batch the first system may have left at 6 s while the others
    run on: the progress is the latest time reached (it stayed at the first system's end)."""
    from types import SimpleNamespace
    from refdem.run.sweep_store import _read_progress, _write_progress
    cfg = base.replace(**{"numerics.duration": "auto", "numerics.max_duration": 40.0})
    left = SimpleNamespace(t=np.linspace(0, 6.0, 7), config=cfg)
    running = SimpleNamespace(t=np.linspace(0, 10.0, 11), config=cfg)
    _write_progress(tmp_path / "p.json", [left, running, running])
    assert _read_progress(tmp_path / "p.json") == pytest.approx(10.0 / 40.0)


def test_dask_local_cluster_equals_serial(base, serial):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        par = sweep(base, frequencies=FREQS, executor=client.get_executor(), progress=False)
    np.testing.assert_array_equal(par.column("rms_x"), serial.column("rms_x"))


def test_point_id_depends_on_everything(base):
    assert point_id(base) == point_id(base.replace())
    assert point_id(base) != point_id(base.replace(**{"numerics.seed": 1}))


def test_steady_state_rules_on_a_known_signal():
    period = 0.1
    t = np.arange(0, 5.0, 1e-3)
    amp = 1.0 + 4.0 * np.exp(-t / 0.3)            # decaying transient towards amplitude 1
    x = amp * np.cos(2 * np.pi * t / period)
    starts, rms = period_rms(t, x, period)
    assert len(rms) == 50
    start = envelope_steady_start(t, x, period, tolerance=0.01)
    assert 1.0 < start < 2.5                       # 4 exp(-t/0.3) < ~1 % after ~1.6 s
    s = steady_rms(t, x, period, start)
    assert s.rms == pytest.approx(1 / np.sqrt(2), rel=2e-3)
    assert s.stderr < 1e-3
    assert np.isnan(envelope_steady_start(t[:300], x[:300], period))


def test_period_rms_counts_whole_periods_only():
    """A record that starts or ends inside a period leaves that period out: here a
    signal whose rms is 1 in the first half of each period and 0 in the second, so
    a part of a period counted as a whole one would show as rms 1 or 0, not 1/sqrt 2."""
    period, dt = 0.1, 1e-3
    t = np.arange(0.05, 1.02, dt)          # starts half-way into period 0, ends in period 10
    x = np.where(np.mod(t, period) < period / 2, 1.0, 0.0)
    starts, rms = period_rms(t, x, period)
    np.testing.assert_allclose(starts, period * np.arange(1, 10), atol=1e-12)
    np.testing.assert_allclose(rms, np.sqrt(0.5), rtol=1e-12)
    # the same record from a whole period: period 0 counts
    t = np.arange(0.0, 1.0, dt)
    starts, rms = period_rms(t, np.where(np.mod(t, period) < period / 2, 1.0, 0.0), period)
    assert len(starts) == 10 and starts[0] == 0.0


def test_sdof_reference():
    # far below resonance the mass follows the support; at resonance |X| = a sqrt(k^2+(cw)^2)/(cw)
    assert sdof_amplitude(1.0, 0.1, 100.0, 0.001, 0.01) == pytest.approx(0.001, rel=1e-4)
    w = 10.0
    assert sdof_amplitude(1.0, 0.1, 100.0, 0.001, w / (2 * np.pi)) == pytest.approx(
        0.001 * np.hypot(100.0, 1.0) / 1.0, rel=1e-12)


def test_a_failed_batch_does_not_lose_the_others(base, tmp_path, monkeypatch):
    import refdem.run.sweep as sw
    from refdem.model.errors import SimulationError
    real = sw.simulate_batch

    def failing_at_8_5(configs, **kw):
        if any(c.excitation.frequency == 8.5 for c in configs):
            raise SimulationError("simulated guard stop")
        return real(configs, **kw)
    monkeypatch.setattr(sw, "simulate_batch", failing_at_8_5)
    with pytest.raises(SimulationError, match=r"1 of 3 points stopped; the other 2 points are "
                       r"saved in .*point 1 \(excitation.frequency=8.5\): simulated guard stop"):
        sweep(base, frequencies=FREQS, out=tmp_path, max_batch=1, progress=False)
    assert len(list((tmp_path / "points").glob("*.npz"))) == 2      # 7.0 and 10.0 Hz were saved


def test_bed_activity_of_a_resting_bed(base):
    from refdem.run.analysis import bed_activity
    res = simulate(base.replace(**{"excitation.amplitude": 0.0}), progress=False,
                   snapshot_times=[0.05, 0.1])
    act = bed_activity(res)
    assert act["grains"] == 10
    # the ten grains of this wide cavity settle as one layer: every centre within 1.05 r of
    # the floor in the settled bed itself (counted from the packing, not by bed_activity)
    from refdem.run.packing import settled_packing
    bed = settled_packing(base)
    assert np.count_nonzero(bed[:, 1] < 1.05 * base.particle.radius) == 10
    assert act["floor_fraction"] == 1.0 and act["floor_grains"] == 10.0
    # at rest: what moves is the vertical relaxation of grains that the settling released
    # below its stop speed packing.SETTLE_SPEED = 2e-3 m/s (no slip at the floor), so the
    # bound is a tenth of it; measured mean speeds 3.0e-5 (all) and 1.0e-4 m/s (the top 30 %)
    # with the friction ramp factor 4, 6e-6 m/s with 2 (another settled bed)
    from refdem.run.packing import SETTLE_SPEED
    assert act["speed"] < 0.1 * SETTLE_SPEED and act["speed_top"] < 0.1 * SETTLE_SPEED


def test_bed_activity_against_a_hand_computed_snapshot():
    from types import SimpleNamespace
    from refdem.run.analysis import bed_activity
    r = 1e-3
    t = np.linspace(0.0, 1.0, 101)
    # the cavity moves at 0.1 m/s; four grains, two within 1.05 r of the floor, the other two
    # moving relative to the cavity at 0.3 m/s (vertically) and 0.4 m/s (along z)
    snap = {"t": 0.5, "pos": np.array([[0, 1.0 * r, 0], [0, 1.04 * r, 0], [0, 1.2 * r, 0], [0, 3 * r, 0]]),
            "vel": np.array([[0.1, 0, 0], [0.1, 0, 0], [0.1, 0.3, 0], [0.1, 0, 0.4]])}
    result = SimpleNamespace(config=SimpleNamespace(particle=SimpleNamespace(radius=r)), t=t,
                             x=0.1 * t, snapshots=[snap, dict(snap, t=0.7)])
    act = bed_activity(result)
    assert act["grains"] == 4
    assert act["floor_fraction"] == 0.5 and act["floor_grains"] == 2.0
    assert act["speed"] == pytest.approx((0.3 + 0.4) / 4, rel=1e-12)
    # the top 30 % by height (above the 0.7 quantile, 1.38 r): the grain at 3 r; the bottom
    # 30 % (below the 0.3 quantile, 1.036 r): the grain at r
    assert act["speed_top"] == pytest.approx(0.4, rel=1e-12)
    assert act["speed_bottom"] == pytest.approx(0.0, abs=1e-15)
    with pytest.raises(ValueError, match="no snapshots"):
        bed_activity(SimpleNamespace(config=result.config, t=t, x=0.1 * t, snapshots=[]))


@pytest.mark.parametrize("kw, name", [(dict(progress_every=0.0), "progress_every"),
                                      (dict(max_batch=0), "max_batch"),
                                      (dict(n_blocks=1), "n_blocks")])
def test_sweep_refuses_bad_settings_before_running(base, kw, name):
    with pytest.raises(ValueError, match=f"sweep {name} = "):
        sweep(base, frequencies=FREQS, progress=False, **kw)


def test_the_time_left_is_quoted_in_units_a_reader_takes_in():
    from refdem.run.sweep import time_left
    assert [time_left(t) for t in (4.2, 99.4, 99.7, 100.0, 5969.0, 5990.0, 24699669.0)] == [
        "4 s", "99 s", "2 min", "2 min", "99 min", "1.7 h", "6861.0 h"]


def test_the_time_left_is_measured_from_the_first_progress_seen():
    from refdem.run.sweep import TimeLeft
    # one point: 28 s of settling (no progress), then 560 s of shaking
    left = TimeLeft(1)
    assert left(10.0, 0.0, 1.0) == "unknown"
    assert left(33.6, 0.01, 0.99) == "unknown"            # the first progress: the rate's start
    assert left(36.4, 0.015, 0.985) == "unknown"          # less than 2 % since then
    assert left(44.8, 0.031, 0.969) == "9 min"            # (44.8 - 33.6) / 0.021 * 0.969 = 517 s
    # whole points done and nothing running: their whole cost per point
    assert TimeLeft(4)(120.0, 1.0, 3.0) == "6 min"


def test_sweep_units_cover_every_configuration_column():
    """Each configuration field's column (its dotted name with "_") has the field's own unit,
    from the parameter classes' metadata: none is left to the "SI" fallback."""
    from refdem.model.params import config_units
    from refdem.run.sweep import FIELD_UNITS, SWEEP_UNITS, sweep_units
    fields = config_units()
    assert FIELD_UNITS == fields
    columns = {name.replace(".", "_"): unit for name, unit in fields.items()}
    units = sweep_units(columns)
    assert "SI" not in units.values()
    for column, unit in columns.items():
        assert units[column] == SWEEP_UNITS.get(column, unit), column
    assert units["excitation_frequency"] == "Hz"
    assert units["contacts_particle_wall_friction"] == "1"
    assert units["particle_material_density"] == "kg/m^3"
    assert sweep_units(["curve", "point"]) == {"curve": "text", "point": "1"}
