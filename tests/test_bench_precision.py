"""``refdem bench precision --quick``: the JSON it writes, its resume, and that velocity
Verlet's errors fall with the time step."""

import json

import numpy as np
import pytest

from refdem.studies import harness
from refdem.studies import precision as bp
from refdem.model.integrate import INTEGRATORS


def test_quick_study_structure_convergence_and_resume(tmp_path, capsys, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("REFDEM_CACHE", str(cache))     # settled beds: not in ~/.cache/refdem
    out = tmp_path / "precision.json"
    # at the default ramp factor Gear's friction chatters in the study's beds, and simulate
    # says so for each Gear run (docs/theory.md, "The other integrators"); no other warns
    with pytest.warns(RuntimeWarning) as record:
        assert bp.main(["--quick", "--output", str(out), "--plots", str(tmp_path)]) == 0
    ours = [w for w in record if issubclass(w.category, RuntimeWarning)]
    assert ours and all("under gear" in str(w.message) for w in ours)
    data = json.loads(out.read_text())
    s = data["settings"]
    assert data["format"] == "refdem-bench-precision-1" and s == json.loads(json.dumps(bp.QUICK))
    assert {"machine", "git", "cells", "summary", "started", "finished"} <= set(data)
    cells = data["cells"]
    assert set(bp.INTEGRATOR_NAMES) == set(INTEGRATORS)
    for scale in s["scales"]:
        timing = cells[bp.key("timing", scale)]["integrators"]
        assert set(timing) == set(INTEGRATORS)
        for name, rec in timing.items():
            # counted in a step, against what the integrator declares (RK4 4, the others 1)
            assert rec["force_evaluations_per_step"] == INTEGRATORS[name].evaluations, name
        assert timing["rk4"]["force_evaluations_per_step"] == 4
        assert timing["velocity_verlet"]["force_evaluations_per_step"] == 1
        ref = cells[bp.key("reference", scale)]
        assert len(ref["rms_x"]) == len(s["seeds"]) and ref["seed_std"] >= 0
        for name in bp.INTEGRATOR_NAMES:
            for spc in s["steps_per_contact"]:
                for kind in ("impact", "energy"):
                    rec = cells[bp.key(kind, scale, name, spc)]
                    assert rec["status"] in ("ok", "unstable")
                    if rec["status"] == "unstable":
                        assert rec["message"]          # refdem's own words
            for spc in s["rms_steps_per_contact"][name]:
                rec = cells[bp.key("rms", scale, name, spc)]
                assert rec["status"] == "ok" or rec["message"]
        # velocity Verlet: every error falls as the step shrinks
        vv = [r for r in data["summary"][bp.scale_label(scale)]["rows"]
              if r["integrator"] == "velocity_verlet"]
        assert [r["steps_per_contact"] for r in vv] == s["steps_per_contact"]
        impact = np.array([r["impact_error"] for r in vv])
        energy = np.array([r["energy_residual"] for r in vv])
        assert np.all(np.diff(impact) < 0) and impact[-1] < impact[0] / 10, impact
        assert np.all(np.diff(energy) < 0) and energy[-1] < energy[0] / 2, energy
        assert all(r["wall_per_step_s"] > 0 for r in vv)
        rms = [r for r in vv if r.get("rms_status") == "ok"]
        assert rms and all(0 <= r["rms_error"] < 0.2 for r in rms)
    for name in ("precision_work.png", "precision_dt.png"):
        assert (tmp_path / name).stat().st_size > 10_000
    report = capsys.readouterr().out
    assert "| velocity_verlet | 5 |" in report
    # a second run with the same settings resumes: nothing is recomputed
    before = out.read_text()
    assert bp.main(["--quick", "--output", str(out)]) == 0
    again = json.loads(out.read_text())
    assert again["cells"] == json.loads(before)["cells"]
    assert any(cache.iterdir())                         # the beds went to the tmp cache


@pytest.mark.parametrize("phases", [0, -3, 2.5])
def test_impact_restitution_refuses_bad_phases(phases):
    cfg = bp.damper_config(bp.QUICK, bp.QUICK["scales"][0])
    with pytest.raises(ValueError, match=rf"^phases = {phases!r} is "):
        bp.impact_restitution(cfg, phases)


def test_the_slip_ramp_factor_option_reaches_every_cell_and_is_checked():
    """--slip-ramp-factor B (the factor Gear needs: docs/performance.md) sets the contacts
    of every configuration of the study; the model's default without it; B <= 1 refused."""
    parser = harness.study_parser(bp)
    s = bp.settings_from(parser.parse_args(["--quick", "--slip-ramp-factor", "12"]))
    for integrator in INTEGRATORS:
        assert bp.damper_config(s, 0.01, integrator, 10).contacts.slip_ramp_factor == 12.0
    plain = bp.settings_from(parser.parse_args(["--quick"]))
    assert "slip_ramp_factor" not in plain and plain == bp.QUICK
    assert bp.damper_config(plain, 0.01).contacts.slip_ramp_factor == 4.0
    with pytest.raises(ValueError, match="--slip-ramp-factor = 0.5 is out of range"):
        bp.settings_from(parser.parse_args(["--slip-ramp-factor", "0.5"]))
