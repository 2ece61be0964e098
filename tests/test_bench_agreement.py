"""refdem bench agreement: its statistics on known numbers, its options, and (slow) a run."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from refdem.studies import agreement


def test_mean_and_error_of_the_seeds():
    mean, se, sd = agreement.mean_and_error([1.0, 2.0, 3.0, 4.0])
    assert mean == 2.5 and sd == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    assert se == pytest.approx(sd / 2.0)
    m1, se1, sd1 = agreement.mean_and_error([5.0])
    assert m1 == 5.0 and math.isnan(se1) and math.isnan(sd1)


def test_first_records_finds_the_decorrelation():
    t = np.arange(0, 0.01, 1e-4)
    x = np.sin(2 * np.pi * 100 * t)
    y = x.copy()
    y[t > 0.005] += 1e-3                       # apart from 5 ms on
    ref, other = SimpleNamespace(t=t, x=x), SimpleNamespace(t=t, x=y)
    early, apart = agreement.first_records(ref, other, window=1e-3)
    assert early == 0.0 and apart == pytest.approx(t[t > 0.005][0])
    early, apart = agreement.first_records(ref, SimpleNamespace(t=t, x=x.copy()))
    assert early == 0.0 and math.isnan(apart)


def test_one_seed_is_refused(capsys):
    assert agreement.main(["--seeds", "0"]) == 2
    assert "at least 2 seeds" in capsys.readouterr().err


@pytest.mark.slow
def test_quick_run_writes_the_comparison(tmp_path, capsys):
    out = tmp_path / "a.json"
    assert agreement.main(["--quick", "--out", str(tmp_path / "pts"), "--output", str(out),
                           "--workers", "1"]) == 0
    data = json.loads(out.read_text())
    (row,) = data["rows"]
    assert row["frequency_hz"] == 8.3 and len(row["reference"]["rms_x"]) == 2
    assert data["backend_name"] == "refdem-numba"
    assert "agreement within 2 combined standard errors" in capsys.readouterr().out
