"""Exceptions of refdem."""


class SimulationError(RuntimeError):
    """A run stopped by a guard; the message says what happened, when, and how to fix it.

    ``partial`` holds the results recorded up to the stop (a list of
    SimulationResult, one per system, marked incomplete) when the run loop
    had started. ``t`` (s) and ``step``: when the guard stopped the run, if known
    (None otherwise; refdem.model.neighbors.NeighborListError fills them).
    ``systems``: the indices (in the batch given to refdem.run.simulate.simulate_batch)
    of the systems that tripped the guard, or None when unknown.
    """

    partial = None
    t = None
    step = None
    systems = None


class BedNotPrepared(ValueError):
    """The grains of a cavity cannot be prepared for a run (refdem.run.packing).

    ``reason`` is :attr:`DOES_NOT_FIT` (the settled bed reaches above the
    lid) or :attr:`DID_NOT_SETTLE` (the grains did not come to rest within
    the settling time limit); the message says by how much. A ValueError:
    the configuration, not the integration, is what cannot be run.
    """

    systems = None   # the batch indices of the configurations concerned (simulate_batch sets it)

    DOES_NOT_FIT = "does not fit"
    DID_NOT_SETTLE = "did not settle"

    systems = None   # the batch indices of the configurations concerned (set by simulate_batch)

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason
