"""Runs that continue: a whole-state checkpoint (refdem.run.checkpoint) gives, continued, the
result an uninterrupted run gives, bit for bit; a checkpoint of another run is never used."""

import signal
import warnings

import numpy as np
import pytest

from refdem.run import checkpoint as ck
from refdem.run.simulate import simulate, simulate_batch
from tests.simhelpers import small_config

FIELDS = ("t", "x", "u", "primary_force", "energy", "energy_residual")


def _interrupt_after(n_calls):
    """A partial-results callback (simulate's ``checkpoint``) that sends this process a SIGINT
    on its n-th call, as a Ctrl-C would arrive mid-run."""
    calls = []

    def callback(partials):
        calls.append(partials[0].t[-1])
        if len(calls) == n_calls:
            signal.raise_signal(signal.SIGINT)
    return callback, calls


def assert_same(a, b):
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.ledger == b.ledger
    np.testing.assert_equal((a.rms_x, a.rms_x_stderr, a.steady_start, a.max_overlap, a.n_steps),
                            (b.rms_x, b.rms_x_stderr, b.steady_start, b.max_overlap, b.n_steps))
    assert len(a.snapshots) == len(b.snapshots)
    for sa, sb in zip(a.snapshots, b.snapshots):
        assert sa["t"] == sb["t"]
        for name in ("pos", "vel", "omega"):
            np.testing.assert_array_equal(sa[name], sb[name])


@pytest.mark.parametrize("model,integrator", [("reduced", "velocity_verlet"), ("full", "gear"),
                                              ("prescribed", "velocity_verlet")])
def test_an_interrupted_run_continues_bit_identically(tmp_path, model, integrator):
    cfg = small_config(duration=0.03, model=model).replace(**{"numerics.integrator": integrator})
    times = (0.0, 0.015, 0.03)
    whole = simulate(cfg, progress=False, snapshot_times=times)
    path = tmp_path / "run.state.npz"
    callback, calls = _interrupt_after(3)
    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, progress=False, snapshot_times=times, state_file=path, checkpoint=callback,
                 checkpoint_every=0.0)
    meta = ck.read_meta(path)
    assert 0 < meta["t"] < 0.03 and meta["steps"] % 200 == 0
    # continued twice more: interrupted again, then to the end
    callback, _ = _interrupt_after(2)
    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, progress=False, snapshot_times=times, state_file=path, checkpoint=callback,
                 checkpoint_every=0.0)
    assert ck.read_meta(path)["steps"] > meta["steps"]
    done = ck.read_meta(path)["steps"]
    seen = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")       # a matching checkpoint is used without a word
        continued = simulate(cfg, progress=False, snapshot_times=times, state_file=path,
                             checkpoint=lambda p: seen.append(p[0].t[-1]), checkpoint_every=0.0)
    # it did continue: its first guard call is the one after the checkpoint's step
    assert seen[0] == pytest.approx((done + 200) * continued.dt, rel=1e-9)
    assert not path.exists()                  # removed when the run completes
    assert_same(continued, whole)


def test_a_batch_continues_bit_identically(tmp_path):
    cfgs = [small_config(duration=0.02).replace(**{"excitation.frequency": f}) for f in (7.5, 9.0)]
    whole = simulate_batch(cfgs, progress=False)
    path = tmp_path / "batch.npz"
    callback, _ = _interrupt_after(2)
    with pytest.raises(KeyboardInterrupt):
        simulate_batch(cfgs, progress=False, state_file=path, checkpoint=callback,
                       checkpoint_every=0.0)
    for a, b in zip(simulate_batch(cfgs, progress=False, state_file=path), whole):
        assert_same(a, b)


def test_fast_backend_continues_bit_identically(tmp_path):
    pytest.importorskip("numba")
    cfg = small_config(duration=0.02)
    whole = simulate(cfg, progress=False, backend="fast")
    path = tmp_path / "fast.npz"
    callback, _ = _interrupt_after(2)
    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, progress=False, backend="fast", state_file=path, checkpoint=callback,
                 checkpoint_every=0.0)
    assert_same(simulate(cfg, progress=False, backend="fast", state_file=path), whole)
    # a checkpoint of the fast backend is not the reference's
    callback, _ = _interrupt_after(2)
    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, progress=False, backend="fast", state_file=path, checkpoint=callback,
                 checkpoint_every=0.0)
    with pytest.warns(RuntimeWarning, match="another run.*backend"):
        ref = simulate(cfg, progress=False, state_file=path)
    assert_same(ref, simulate(cfg, progress=False))


def test_a_checkpoint_of_another_configuration_is_never_used(tmp_path):
    cfg = small_config(duration=0.02)
    other = cfg.replace(**{"excitation.frequency": 9.0})
    path = tmp_path / "run.npz"
    callback, _ = _interrupt_after(2)
    with pytest.raises(KeyboardInterrupt):
        simulate(other, progress=False, state_file=path, checkpoint=callback, checkpoint_every=0.0)
    with pytest.warns(RuntimeWarning, match=r"excitation\.frequency = 9\.0 \(now 8\.3\)"):
        res = simulate(cfg, progress=False, state_file=path)
    assert_same(res, simulate(cfg, progress=False))
    assert not path.exists()


def test_a_corrupt_checkpoint_is_named_and_replaced(tmp_path):
    cfg = small_config(duration=0.02)
    path = tmp_path / "run.npz"
    path.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(ck.CheckpointFileError, match=str(path)):
        ck.read_meta(path)
    with pytest.warns(RuntimeWarning, match="cannot be read"):
        res = simulate(cfg, progress=False, state_file=path)
    assert_same(res, simulate(cfg, progress=False))


def test_a_guard_stop_names_the_failing_system_and_removes_the_checkpoint(tmp_path):
    from refdem.model.errors import SimulationError
    good = small_config(duration=0.04)
    bad = good.replace(**{"excitation.amplitude": 1.0})   # a 1 m stroke: the overlap guard trips
    path = tmp_path / "b.npz"
    with pytest.raises(SimulationError) as info:
        simulate_batch([good, bad, good], progress=False, state_file=path, checkpoint_every=0.0)
    assert info.value.systems == [1]
    assert not path.exists()
    assert len(info.value.partial) == 3 and not info.value.partial[0].complete


def test_interrupts_are_taken_at_the_end_of_a_step_and_handlers_restored():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    cfg = small_config(duration=0.04)
    callback, calls = _interrupt_after(1)
    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, progress=False, checkpoint=callback, checkpoint_every=0.0)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
    with pytest.raises(ValueError, match="checkpoint_every"):
        simulate(cfg, progress=False, checkpoint_every=float("nan"))


def test_a_signal_the_block_did_not_act_on_is_raised_again_not_dropped():
    """DeferredInterrupts defers a signal and never drops it: one that came after the run's
    last look goes, when the block ends normally, to the handler restored then; one the
    block acted on (it ended by KeyboardInterrupt) is not raised twice, and a block ending
    by another error keeps its error."""
    hits = []
    old = signal.signal(signal.SIGINT, lambda signum, frame: hits.append(signum))
    try:
        with ck.DeferredInterrupts() as interrupts:
            signal.raise_signal(signal.SIGINT)
            assert interrupts.requested == signal.SIGINT and hits == []   # deferred
        assert hits == [signal.SIGINT]               # raised again at the end
        hits.clear()
        with pytest.raises(KeyboardInterrupt):
            with ck.DeferredInterrupts():
                signal.raise_signal(signal.SIGINT)
                raise KeyboardInterrupt              # acted on
        assert hits == []
        with pytest.raises(ValueError, match="a guard"):   # another error is what is seen
            with ck.DeferredInterrupts():
                signal.raise_signal(signal.SIGINT)
                raise ValueError("a guard")
        assert hits == []
    finally:
        signal.signal(signal.SIGINT, old)
    # restored to the default action (a library's SIGTERM): KeyboardInterrupt, as inside
    # the block, not a kill that runs no cleanup
    old_term = signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        with pytest.raises(KeyboardInterrupt):
            with ck.DeferredInterrupts():
                signal.raise_signal(signal.SIGTERM)
    finally:
        signal.signal(signal.SIGTERM, old_term)


def test_a_signal_after_the_last_look_saves_the_final_state(tmp_path, monkeypatch):
    """A Ctrl-C in the last steps of a run, after its last look (every 200 steps), is
    acted on at the end: the final state is written, and continuing it gives the whole
    run's result."""
    import refdem.run.simulate as sim
    cfg = small_config(duration=0.03)
    whole = simulate(cfg, progress=False)
    real = sim.advance

    def advance_then_ctrl_c(stepping, n, observers):
        real(stepping, n, observers)
        if stepping.steps == whole.n_steps:          # after the last step's look
            signal.raise_signal(signal.SIGINT)
    monkeypatch.setattr(sim, "advance", advance_then_ctrl_c)
    path = tmp_path / "run.state.npz"
    with pytest.raises(KeyboardInterrupt):
        simulate(cfg, progress=False, state_file=path)
    monkeypatch.setattr(sim, "advance", real)
    assert ck.read_meta(path)["steps"] == whole.n_steps
    assert_same(simulate(cfg, progress=False, state_file=path), whole)
    assert not path.exists()
