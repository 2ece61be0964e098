"""The NumPy reference backend: the model's own force function and integrators.

:class:`ReferenceBackend` implements the protocol of
:mod:`refdem.backends.protocol` with :func:`refdem.model.forces.compute_forces`
and the (init, step) pairs of :data:`refdem.model.integrate.INTEGRATORS`: it
adds nothing to the model, it only names it as a backend. :data:`REFERENCE`
(velocity Verlet) is what the conformance kit's golden data come from.
"""

from __future__ import annotations

from refdem.model.forces import Forces, compute_forces
from refdem.model.integrate import INTEGRATORS


class ReferenceBackend:
    """The NumPy reference: :func:`refdem.model.forces.compute_forces` and velocity Verlet.

    ``integrator`` picks another of :data:`refdem.model.integrate.INTEGRATORS` for ``step``.
    """

    def __init__(self, integrator: str = "velocity_verlet"):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator = {integrator!r} is not allowed: must be one of "
                             f"{sorted(INTEGRATORS)}")
        self.integrator = integrator
        self.name = "refdem-numpy" + ("" if integrator == "velocity_verlet" else f"-{integrator}")

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces:
        return compute_forces(state, scene, pairs, vel=vel, omega=omega, v_primary=v_primary)

    def init(self, state, scene, neighbors):
        return INTEGRATORS[self.integrator].init(state, scene, neighbors)

    def step(self, state, forces, scene, neighbors):
        return INTEGRATORS[self.integrator].step(state, forces, scene, neighbors)

    def __repr__(self):
        return f"ReferenceBackend({self.integrator!r})"


REFERENCE = ReferenceBackend()
