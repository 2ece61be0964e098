"""`refdem bench` runs and writes well-formed results (no assertion on speed).

Speed is checked by reading the benchmark (docs/performance.md), never by a
test: the machines are shared and noisy. These tests run the tiny --quick
configuration (32 grains, settled in a few seconds into a temporary cache).
"""

import json
import math

import pytest

from refdem import bench


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("refdem-cache")


def _positive_finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_quick_json(cache, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REFDEM_CACHE", str(cache))
    out = tmp_path / "x.json"
    assert bench.main(["--quick", "--output", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["format"] == "refdem-bench-1"
    assert data["settings"]["repeats"] == 2 and data["settings"]["steps"] == 100
    for key in ("machine", "nproc", "cpu_model", "python", "numpy", "thread_variables"):
        assert key in data["machine"]
    assert "commit" in data["git"] and "dirty" in data["git"]
    runs = data["runs"]
    assert [(r["case"], r["systems"]) for r in runs] == [("q32", 1), ("q32", 4)]
    for r in runs:
        assert r["particles"] == 32 * r["systems"]
        assert len(r["block_times_s"]) == 2 and all(map(_positive_finite, r["block_times_s"]))
        t = r["time_per_step_s"]
        assert all(_positive_finite(t[k]) for k in ("median", "min", "max"))
        assert t["min"] <= t["median"] <= t["max"]
        for key in ("particle_steps_per_s", "particle_steps_per_s_per_core",
                    "particle_steps_per_cpu_s", "cpu_per_wall", "contacts_per_step",
                    "contacts_per_step_per_system", "dt_s", "simulated_time_s"):
            assert _positive_finite(r[key]), key
        assert r["particle_steps_per_s"] == pytest.approx(
            r["particles"] * r["steps_per_block"] / (t["median"] * r["steps_per_block"]))
        assert r["verlet_rebuilds_timed"] >= 0 and r["verlet_rebuilds_warmup"] >= 0
        assert r["frequencies_hz"] and len(r["frequencies_hz"]) == r["systems"]
    # the batch spreads its frequencies over 7.0-9.5 Hz
    assert runs[1]["frequencies_hz"][0] == pytest.approx(7.0)
    assert runs[1]["frequencies_hz"][-1] == pytest.approx(9.5)
    (rat,) = data["ratios"]
    assert rat["case"] == "q32" and rat["systems"] == 4
    assert _positive_finite(rat["throughput_ratio"])
    assert _positive_finite(rat["throughput_ratio_of_medians"])
    text = capsys.readouterr().out
    assert "particle-steps/s" in text and "batched/unbatched" in text


def test_quick_profile_and_markdown(cache, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REFDEM_CACHE", str(cache))
    out, md = tmp_path / "p.json", tmp_path / "p.md"
    assert bench.main(["--quick", "--batch", "2", "--repeats", "1", "--steps", "20",
                       "--warmup", "10", "--profile", "--output", str(out),
                       "--markdown", str(md)]) == 0
    data = json.loads(out.read_text())
    assert [r["systems"] for r in data["runs"]] == [1, 2]
    for prof in data["profile"]:
        phases = prof["phases_s_per_step"]
        for name in (bench.PHASE_STEP, bench.PHASE_FORCES, bench.PHASE_UPDATE):
            assert _positive_finite(phases[name]), name
        assert all(math.isfinite(v) and v >= 0 for v in phases.values())
        # exclusive phase times add up to (at most) the timed step
        assert sum(phases.values()) <= prof["time_per_step_s"] * 1.001
    assert data["cprofile"] and data["cprofile"][0]["top"]
    assert all(_positive_finite(row["calls_per_step"]) for row in data["cprofile"][0]["top"])
    table = md.read_text()
    assert "| case |" in table and "| phase |" in table
    # the profiled functions are put back
    from refdem import forces, integrate
    import numpy as np
    assert forces.np is np
    assert not hasattr(integrate.compute_forces, "__wrapped__")
    assert "cProfile" in capsys.readouterr().out


def test_bad_arguments(capsys):
    assert bench.main(["--cases", "nonsense"]) == 2
    assert "unknown case" in capsys.readouterr().err
    assert bench.main(["--repeats", "0"]) == 2
    with pytest.raises(SystemExit):
        bench.main(["--no-such-option"])
