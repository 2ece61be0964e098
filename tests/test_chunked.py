"""The run's step loop (refdem.run.chunked): a ChunkedStepping's chunks give the steps, states
and observer calls of the model's one-step loop (refdem.model.integrate.advance)."""

import math

import numpy as np

from refdem.model import integrate
from refdem.model.energy import LEDGER_TERMS
from refdem.model.integrate import Stepping
from refdem.model.neighbors import VerletList
from refdem.model.scene import scene_from_configs
from refdem.model.state import State
from refdem.run.chunked import Chunk, ChunkedStepping, Observer, advance

from .simhelpers import small_config


def falling_grains():
    cfg = small_config(per_cavity=4, n_cavities=1)
    scene = scene_from_configs([cfg], cfg.time_step())
    r = scene.r
    pos = np.array([[0.0, 1.5 * r, 0.0], [2.5 * r, 1.2 * r, 0.0], [0.0, 3.6 * r, 0.3 * r],
                    [-2.5 * r, 0.99 * r, 0.0]])
    n = len(pos)
    state = State(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(n, np.int64), np.zeros(n, np.int64))
    return state, scene


def python_multistep(calls):
    """A multistep of the model's velocity-Verlet step, one step at a time (as a compiled
    backend's loop would take them), recording the (n_steps, stop_overlap) it was asked for."""
    step = integrate.INTEGRATORS["velocity_verlet"].step

    def multistep(state, forces, scene, neighbors, n_steps, stop_overlap):
        calls.append((n_steps, stop_overlap))
        peak, contacts = 0.0, 0
        for k in range(n_steps):
            state, forces = step(state, forces, scene, neighbors)
            peak, contacts = max(peak, forces.max_overlap), contacts + forces.n_contacts
            if forces.max_overlap > stop_overlap:
                break
        zeros = np.zeros((len(LEDGER_TERMS), len(state.x)))
        return Chunk(state, forces, k + 1, zeros, zeros, peak, contacts)
    return multistep


def start(chunked, calls=None):
    state, scene = falling_grains()
    plain = Stepping.start(state, scene, VerletList.for_scene(scene, 0.1))
    if not chunked:
        return plain
    return ChunkedStepping(plain.state, plain.forces, plain.scene, plain.neighbors, plain.step,
                           multistep=python_multistep(calls))


def test_chunks_reach_the_states_and_observer_calls_of_the_plain_loop():
    seen = {False: [], True: []}
    ends = {}
    calls = []
    for chunked in (False, True):
        stepping = start(chunked, calls)
        watch = [Observer(7, lambda s, k=chunked: seen[k].append(("every 7", s.steps, s.state.t))),
                 Observer(1, lambda s, k=chunked: seen[k].append(("due", s.steps, s.state.t))
                          if s.steps in (5, 11) else None,
                          due=lambda s: next((d for d in (5, 11) if d > s.steps), None)),
                 integrate.Observer(10, lambda s, k=chunked: seen[k].append(("model's", s.steps)))]
        assert advance(stepping, 30, watch) is False
        ends[chunked] = stepping
    assert seen[True] == seen[False] and len(seen[True]) == 4 + 2 + 3
    np.testing.assert_array_equal(ends[True].state.pos, ends[False].state.pos)
    np.testing.assert_array_equal(ends[True].state.vel, ends[False].state.vel)
    assert ends[True].steps == ends[False].steps == 30
    # chunks end where an observer is due: 5, 7, 10, 11, 14, 20, 21, 28, 30
    assert [n for n, _ in calls] == [5, 2, 3, 1, 3, 6, 1, 7, 2]
    assert all(limit == math.inf for _, limit in calls)


def test_absorbing_observers_get_every_chunk_and_the_overlap_limit_ends_one():
    calls, chunks = [], []
    stepping = start(True, calls)
    limit = 1e-9
    stop = Observer(1, lambda s: None, absorb=lambda s, c: chunks.append(c.steps), stop_overlap=limit)
    assert advance(stepping, 12, (stop, Observer(4, lambda s: None))) is False
    assert sum(chunks) == 12 == stepping.steps
    assert all(lim == limit for _, lim in calls)
    # the grain below r touches the floor from the first step: every chunk stops after one
    assert chunks == [1] * 12
    stopper = Observer(1, lambda s: None, absorb=lambda s, c: s.steps >= 3)
    assert advance(start(True, []), 12, (stopper,)) is True


def test_a_plain_stepping_runs_the_model_s_loop():
    a, b = start(False), start(False)
    seen = []
    assert advance(a, 9, (Observer(3, lambda s: seen.append(s.steps), absorb=lambda s, c: 1 / 0),)) is False
    integrate.advance(b, 9)
    assert seen == [3, 6, 9]
    np.testing.assert_array_equal(a.state.pos, b.state.pos)
