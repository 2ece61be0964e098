"""Exceptions of refdem."""


class SimulationError(RuntimeError):
    """A run stopped by a guard; the message says what happened, when, and how to fix it.

    ``partial`` holds the results recorded up to the stop (a list of
    SimulationResult, one per system, marked incomplete) when the run loop
    had started.
    """

    partial = None
