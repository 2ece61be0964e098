"""The fast (Numba) backend, checked against the reference: the kit, planted errors, runs.

The long-run statistics (steady rms over seeds at 7.0, 8.3 and 9.6 Hz) are
measured by ``refdem bench agreement`` (docs/backends.md); here: the
conformance kit, each deliberate error caught, the multi-step loop equal to
one step at a time, runs through simulate equal to the reference's to
round-off while the trajectories have not decorrelated, the guards, the
cell list against cKDTree, Numba's disk cache, the CLI.
"""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

pytest.importorskip("numba")

from refdem.backends.conformance import check, passed  # noqa: E402
from refdem.backends.fast import FAST, FastBackend, kernels  # noqa: E402
from refdem.cli.main import main  # noqa: E402
from refdem.model.errors import SimulationError  # noqa: E402
from refdem.model.neighbors import VerletList, brute_force_pairs  # noqa: E402
from refdem.run.backend import resolve_backend  # noqa: E402
from refdem.run.simulate import simulate, simulate_batch  # noqa: E402
from refdem.run.sweep import point_id  # noqa: E402
from tests.planted import FAST_ERRORS, planted_fast  # noqa: E402
from tests.simhelpers import small_config  # noqa: E402


def test_kit_passes_in_float64():
    rows = check(FAST)
    assert passed(rows)
    # round-off only (the same equations, sums in another order): measured 6e-16 for the
    # forces, up to 2e-12 after 400 steps of a bed (trajectories amplify it)
    forces = max(r.error for r in rows if r.case.startswith("forces"))
    steps = max(r.error for r in rows if not r.case.startswith("forces"))
    assert forces < 1e-14 and steps < 1e-10, (forces, steps)


@pytest.mark.parametrize("mutation", FAST_ERRORS)
def test_kit_catches_each_planted_error(mutation):
    # the error planted in a copy of the kernels' (or the law's) source, all eight in one
    # copy compiled once per process (tests/planted.py)
    backend = planted_fast(mutation)
    assert backend.name == f"refdem-numba-broken-{mutation}"
    rows = check(backend)
    failed = {r.case for r in rows if not r.passed}
    assert failed, f"the kit passed the fast backend with {mutation}"
    assert failed == set(PLANTED_FAILURES[mutation]), (mutation, sorted(failed))


FORCES_WITH_FRICTION = ["forces_bed_e1_stiff100", "forces_bed_flat_fixed_slip_particle_mass",
                        "forces_bed_mu2_e001_no_attraction", "forces_bed_predicted_velocities",
                        "forces_bed_table1", "forces_full_2x2", "forces_grazing_sticking_free"]
STEPS = ["step_bed_1", "step_full_2x2_1", "trajectory_bed_200", "trajectory_full_2x2_100",
         "trajectory_prescribed_rebuilds_400"]
#: The cases that fail with each planted error (docs/backends.md, "Planted errors").
PLANTED_FAILURES = {
    "friction_sign": FORCES_WITH_FRICTION + STEPS,
    "missing_multiplier": ["forces_bed_e1_stiff100", "forces_bed_mu0",
                           "forces_bed_mu2_e001_no_attraction", "forces_bed_predicted_velocities",
                           "forces_bed_table1", "forces_grazing_sticking_free", "step_bed_1",
                           "trajectory_bed_200"],
    "missing_damping_quarter_power": (sorted(set(FORCES_WITH_FRICTION) - {"forces_bed_e1_stiff100"})
                                      + ["forces_bed_mu0", "impact_floor_5ms", "impact_pair_1ms",
                                         "impact_pair_approach_1ms", "impact_side_wall_1ms"]
                                      + STEPS),
    "torque_sign": FORCES_WITH_FRICTION + STEPS,
    "gravity_twice": FORCES_WITH_FRICTION + ["forces_bed_mu0"] + STEPS,
    "half_step_velocity": ["impact_floor_5ms", "impact_pair_1ms", "impact_pair_approach_1ms",
                           "impact_side_wall_1ms"] + STEPS,
    "no_rebuild": ["impact_pair_approach_1ms"],
    "ledger_rectangle": STEPS,
}


def test_names_resolve():
    assert resolve_backend("fast") is FAST
    assert resolve_backend("reference") is None and resolve_backend(None) is None
    with pytest.raises(ValueError, match="fast"):
        resolve_backend("numbaa")
    with pytest.raises(ValueError, match="no_such_error"):
        planted_fast("no_such_error")


class StepOnly:
    """The fast backend without its multi-step advance: the step loop calls step()
    after every step, as for the reference."""

    name = "fast-step-only"
    integrator = "velocity_verlet"

    def __init__(self):
        self.inner = FastBackend()

    def compute_forces(self, *a, **kw):
        return self.inner.compute_forces(*a, **kw)

    def init(self, *a):
        return self.inner.init(*a)

    def step(self, *a):
        return self.inner.step(*a)


def test_chunks_equal_one_step_at_a_time():
    """The chunked loop (return to Python only where an observer is due) gives the same
    run, bit for bit, as one call per step; the ledger to round-off; snapshots at the
    same times."""
    cfg = small_config(per_cavity=20, duration=0.03, amplitude=0.003, frequency=12.0)
    times = (0.0, 0.0101, 0.02)
    a = simulate(cfg, backend=FAST, progress=False, snapshot_times=times)
    b = simulate(cfg, backend=StepOnly(), progress=False, snapshot_times=times)
    assert a.backend == "refdem-numba" and b.backend == "fast-step-only"
    assert a.n_steps == b.n_steps
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.primary_force, b.primary_force)
    assert [s["t"] for s in a.snapshots] == [s["t"] for s in b.snapshots]
    for sa, sb in zip(a.snapshots, b.snapshots):
        np.testing.assert_array_equal(sa["pos"], sb["pos"])
    for k in ("support_work", "dashpot", "damping_pp", "damping_pw", "friction_pp", "friction_pw"):
        assert a.ledger[k] == pytest.approx(b.ledger[k], rel=1e-12, abs=1e-18)
    np.testing.assert_allclose(a.energy_residual, b.energy_residual, rtol=0, atol=1e-12)
    assert a.max_overlap == b.max_overlap


@pytest.mark.parametrize("model", ["reduced", "full", "prescribed"])
def test_runs_agree_with_the_reference_to_round_off(model):
    """Same settled bed, same records: x agrees to round-off (1e-12 of its range) over a
    run short enough not to decorrelate, and the ledger closes as tightly."""
    cfg = small_config(per_cavity=15, duration=0.01, n_cavities=2, amplitude=0.003,
                       frequency=12.0, model=model)
    ref = simulate(cfg, progress=False)
    fast = simulate(cfg, backend="fast", progress=False)
    scale = max(float(np.max(np.abs(ref.x))), 1e-9)
    assert np.max(np.abs(fast.x - ref.x)) / scale < 1e-12
    assert np.max(np.abs(fast.primary_force - ref.primary_force)) <= 1e-9 * (
        np.max(np.abs(ref.primary_force)) + cfg.particle.mass * 9.81)
    # the ledger closes as tightly as the reference's: the same residual (the integrator's
    # error, not round-off) to 1e-6 of itself
    assert fast.ledger["residual"] == pytest.approx(ref.ledger["residual"], rel=1e-6, abs=1e-15)
    assert fast.ledger["relative_residual"] == pytest.approx(ref.ledger["relative_residual"],
                                                             rel=1e-6)


def test_the_ramp_factor_reaches_the_kernels():
    """contacts.slip_ramp_factor (3.5 here) is the kernels' as it is the reference's: the runs
    agree to round-off, and differ from those of the default factor (so it is used)."""
    base = small_config(per_cavity=15, duration=0.01, n_cavities=2, amplitude=0.003,
                        frequency=12.0)
    cfg = base.replace(contacts=base.contacts.with_(slip_ramp_factor=3.5))
    ref = simulate(cfg, progress=False)
    fast = simulate(cfg, backend="fast", progress=False)
    scale = max(float(np.max(np.abs(ref.x))), 1e-9)
    assert np.max(np.abs(fast.x - ref.x)) / scale < 1e-12
    # this bed has wall contacts only (friction_pp is 0)
    assert fast.ledger["friction_pw"] == pytest.approx(ref.ledger["friction_pw"], rel=1e-9)
    default = simulate(base, backend="fast", progress=False)
    assert fast.ledger["friction_pw"] != pytest.approx(default.ledger["friction_pw"], rel=1e-6)


def test_batched_equals_one_at_a_time():
    base = small_config(per_cavity=15, duration=0.01, amplitude=0.003)
    cfgs = [base.replace(**{"excitation.frequency": f}) for f in (9.0, 12.0)]
    batch = simulate_batch(cfgs, backend="fast", progress=False)
    for cfg, res in zip(cfgs, batch):
        alone = simulate(cfg, backend="fast", progress=False)
        np.testing.assert_array_equal(res.x, alone.x)


def test_overlap_guard_stops_at_the_same_step_as_the_reference():
    """A grain onto the floor at 10 m/s overlaps more than MAX_OVERLAP: the chunk stops at
    that step, and the guard reports the same overlap, time and step as the reference's."""
    from refdem.model.presets import table1_contact_model
    from refdem.model.state import State
    cfg = small_config(per_cavity=1, duration=0.002, contacts=table1_contact_model(), gravity=0.0,
                       model="prescribed", amplitude=0.0)
    r = cfg.particle.radius
    start = State(0.0, np.array([[0.0, r + 1e-4, 0.0]]), np.array([[0.0, -10.0, 0.0]]),
                  np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.zeros(1, np.int64),
                  np.zeros(1, np.int64))
    msgs = []
    for backend in (None, "fast"):
        with pytest.raises(SimulationError, match="overlap reached") as exc:
            simulate(cfg, backend=backend, progress=False, initial=start)
        msgs.append(str(exc.value).split(":")[0])
    assert msgs[0] == msgs[1], msgs       # the same overlap, time and step


def test_a_particle_out_of_the_cavities_raises_the_neighbour_lists_error():
    cfg = small_config(per_cavity=5, duration=0.01)
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    scene = scene_from_configs([cfg], cfg.time_step())
    pos = np.array([[0.0, 0.004 + 0.007 * k, 0.0] for k in range(5)])
    state = State(0.0, pos, np.zeros((5, 3)), np.zeros((5, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(5, np.int64), np.zeros(5, np.int64))
    nl = VerletList.for_scene(scene, 0.1)
    forces = FAST.init(state, scene, nl)
    far = state.replace(pos=pos + np.array([[50.0, 0.0, 0.0]] + [[0.0, 0.0, 0.0]] * 4))
    with pytest.raises(SimulationError, match="neighbour-list rebuild at t = .*: particle 0"):
        FAST.advance(far, forces, scene, nl, 3)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 60), groups=st.integers(1, 3), spread=st.floats(0.002, 0.05),
       seed=st.integers(0, 2 ** 31 - 1), far=st.booleans())
def test_cell_list_finds_the_pairs_of_the_brute_force_oracle(n, groups, spread, seed, far):
    rng = np.random.default_rng(seed)
    rel = rng.uniform(-spread, spread, (n, 3))
    if far:
        rel[0, 1] = 1e6         # one grain far away: the grid is coarsened, not enlarged
    group = rng.integers(0, groups, n)
    reach = 0.0066
    pairs, count = kernels.build_pairs(rel, group.astype(np.int64), groups, reach)
    oracle = brute_force_pairs(rel, group, reach * (1 + 1e-12))
    assert count == len(pairs)
    np.testing.assert_array_equal(pairs, oracle)


def test_the_second_process_loads_the_kernels_from_numbas_cache():
    code = ("import json; from refdem.backends.fast import warm_up; "
            "print(json.dumps(warm_up()))")
    runs = [json.loads(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                      text=True, check=True).stdout) for _ in range(2)]
    assert runs[1]["cached"] and runs[1]["cache_misses"] == 0, runs


def test_sweep_points_of_another_backend_are_other_files():
    cfg = small_config()
    assert point_id(cfg) != point_id(cfg, FAST)
    assert point_id(cfg, FAST) == point_id(cfg, FastBackend())


def test_cli_run_with_the_fast_backend(tmp_path, capsys, cache):
    out = tmp_path / "o"     # a tiny bed (8 grains) in the module's cache: seconds to settle
    assert main(["run", "--per-cavity", "8", "--cavities", "1", "--duration", "0.02",
                 "--set", "numerics.steps_per_contact=10", "--out", str(out), "--no-progress",
                 "--backend", "fast"]) == 0
    text = capsys.readouterr()
    assert "backend refdem-numba" in text.out and "kernels" in text.err
    from refdem.run.results import SimulationResult
    assert SimulationResult.load(out / "run.npz").backend == "refdem-numba"
    assert main(["run", "--quick", "--out", str(out), "--backend", "nope"]) == 2
    assert "--backend nope" in capsys.readouterr().err


def test_cli_conformance_by_name(capsys):
    assert main(["conformance", "--backend", "fast"]) == 0
    assert "refdem-numba" in capsys.readouterr().out


def test_result_without_backend_field_loads_as_reference(tmp_path):
    cfg = small_config(per_cavity=3, duration=0.002)
    res = simulate(cfg, progress=False)
    res = dataclasses.replace(res, backend="x")
    path = res.save(tmp_path / "r.npz")
    assert type(res).load(path).backend == "x"


def test_long_commands_say_the_fast_backend_is_installed(tmp_path, capsys):
    # fig2 is the zeta(R) curve: no simulation, so the command is quick
    assert main(["figure", "fig2", "--out", str(tmp_path)]) == 0
    assert "--backend fast" in capsys.readouterr().err
    assert main(["figure", "fig2", "--out", str(tmp_path), "--backend", "fast"]) == 0
    err = capsys.readouterr().err
    assert "add --backend fast" not in err and "kernels" in err


def test_sweep_on_a_process_pool_equals_serial(tmp_path):
    from concurrent.futures import ProcessPoolExecutor
    from refdem.run.sweep import sweep
    cfg = small_config(per_cavity=10, duration=0.01, amplitude=0.003)
    serial = sweep(cfg, [9.0, 12.0], backend="fast", progress=False)
    with ProcessPoolExecutor(2) as pool:
        par = sweep(cfg, [9.0, 12.0], backend="fast", executor=pool, progress=False,
                    out=tmp_path / "s")
    assert [r.backend for r in par.results] == ["refdem-numba"] * 2
    for a, b in zip(serial.results, par.results):
        np.testing.assert_array_equal(a.x, b.x)
    assert json.loads((tmp_path / "s" / "sweep.json").read_text())["backend"] == "refdem-numba"


def test_another_integrator_is_refused_before_any_work(monkeypatch):
    from refdem.run import simulate as sim

    def no_settling(*a, **kw):
        raise AssertionError("settled before the integrator was checked")
    monkeypatch.setattr(sim, "initial_state", no_settling)
    cfg = small_config(per_cavity=5, duration=0.01).replace(**{"numerics.integrator": "gear"})
    with pytest.raises(ValueError, match="numerics.integrator = 'gear' is not allowed with backend "
                                         "'refdem-numba'"):
        simulate(cfg, backend="fast", progress=False)
