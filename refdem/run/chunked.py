"""The step loop of a run: the model's own loop, or chunks of a compiled backend's steps.

:func:`refdem.model.integrate.advance` is the step loop a student reads: one
step, then the observers whose turn it is. A compiled backend
(refdem.backends.fast) runs many steps in one call of its own loop
(``advance`` of refdem.backends.protocol), returning to Python only where
an observer needs to look. This module is that second way: the run layer's
:func:`advance` runs a :class:`ChunkedStepping` (what
refdem.run.backend.stepping_for builds for such a backend) in
:class:`Chunk`\\ s between observer calls, and any other Stepping with the
model's loop. Every run (simulate, packing, the conformance kit, the
studies) calls it, so the same observers serve both.

An observer here is an :class:`Observer`: the model's (``every``,
``observe``) and what a chunked loop needs to know of it (``due``,
``absorb``, ``stop_overlap``). The model's loop reads ``every`` and
``observe`` only, so the same observer runs in either loop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from refdem.model import integrate
from refdem.model.integrate import Stepping


class Observer(NamedTuple):
    """An observer of the step loop: ``observe(stepping) -> bool | None`` after every
    ``every``-th step (counted from the loop's start: Stepping.steps); True stops the
    loop after this step (refdem.model.integrate.Observer, whose fields these are). Recorders,
    guards, checkpoints, progress bars and end conditions (refdem.run.observers) are observers;
    an exception raised by one stops the loop and propagates.

    For a :class:`ChunkedStepping` three optional fields say what the observer needs:
    ``due(stepping) -> int | None`` the step count at which it must be called
    next when that is not a multiple of ``every`` (None: never again);
    ``absorb(stepping, chunk) -> bool | None`` called after every chunk with its
    :class:`Chunk` *instead of* ``observe`` after each step (the energy ledger
    integrates the chunk's powers); ``stop_overlap``: the chunk must end no later than
    the first step whose largest overlap exceeds this fraction of the radius (the
    overlap guard's limit), so that the observer sees that step. The model's loop
    ignores them (it calls ``observe`` after every ``every``-th step).
    """

    every: int
    observe: callable
    due: callable = None
    absorb: callable = None
    stop_overlap: float = None


class Chunk(NamedTuple):
    """What a multistep call (``ChunkedStepping.multistep``) returns after ``steps`` steps.

    state, forces: those after the last step (forces as the step function
    returns them). work: (6, S) the trapezoidal integrals of the ledger's
    powers (refdem.model.energy.powers, LEDGER_TERMS order) over the steps, J;
    last_powers: (6, S) those powers at the last step, W; peak_overlap: the
    largest ``forces.max_overlap`` of the steps; contact_steps: the sum of
    ``forces.n_contacts`` over the steps (the benchmarks' contact count).
    """

    state: object
    forces: object
    steps: int
    work: np.ndarray
    last_powers: np.ndarray
    peak_overlap: float
    contact_steps: int = 0


@dataclass
class ChunkedStepping(Stepping):
    """A Stepping (refdem.model.integrate.Stepping) whose steps can also be taken many per call.

    ``multistep(state, forces, scene, neighbors, n_steps, stop_overlap) -> Chunk``:
    up to ``n_steps`` steps of the same method as ``step`` in one call (a compiled
    backend's own loop, refdem.backends.protocol ``advance``); :func:`advance` then
    returns to Python only where an observer is due.
    """

    multistep: callable = None


def advance(stepping: Stepping, n_steps: int, observers=()) -> bool:
    """The step loop of a run: up to ``n_steps`` steps of ``stepping``, calling the observers.

    After each step, every :class:`Observer` whose ``every`` divides
    ``stepping.steps`` is called, in order. Returns True if an observer stopped
    the loop, False after ``n_steps`` steps. A plain Stepping runs the model's
    loop (refdem.model.integrate.advance). A :class:`ChunkedStepping` takes the
    steps between two observer calls in one multistep call: each observer is
    called at the same step counts (or at its ``due`` step), and an observer with
    ``absorb`` gets every chunk instead of every step.
    """
    if isinstance(stepping, ChunkedStepping) and stepping.multistep is not None:
        return _advance_chunked(stepping, n_steps, [_as_observer(o) for o in observers])
    return integrate.advance(stepping, n_steps, observers)


def _as_observer(o) -> Observer:
    """The observer as an :class:`Observer` (a model's Observer has no chunk fields)."""
    return o if isinstance(o, Observer) else Observer(o.every, o.observe)


def _next_call(observer, stepping):
    """The step count at which a non-absorbing observer is due next (inf: never)."""
    if observer.due is not None:
        due = observer.due(stepping)
        return math.inf if due is None else max(int(due), stepping.steps + 1)
    every = observer.every
    return (stepping.steps // every + 1) * every


def _advance_chunked(stepping, n_steps, observers):
    """:func:`advance` for a stepping with a multistep: chunks between observer calls."""
    end = stepping.steps + n_steps
    limits = [o.stop_overlap for o in observers if o.stop_overlap is not None]
    stop_overlap = min(limits, default=math.inf)
    while stepping.steps < end:
        due = [None if o.absorb is not None else _next_call(o, stepping) for o in observers]
        target = min([end] + [d for d in due if d is not None])
        chunk = stepping.multistep(stepping.state, stepping.forces, stepping.scene,
                                   stepping.neighbors, int(target - stepping.steps), stop_overlap)
        stepping.state, stepping.forces = chunk.state, chunk.forces
        stepping.steps += chunk.steps
        for o, d in zip(observers, due):
            if o.absorb is not None:
                if o.absorb(stepping, chunk):
                    return True
            elif stepping.steps == d and o.observe(stepping):
                return True
    return False
