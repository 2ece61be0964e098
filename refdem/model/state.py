"""The state of one or many damper systems, as a struct of arrays.

Many independent systems (frequency points, seeds, the cavities of the full
model) are integrated in one set of arrays. Each particle carries a
``system`` index (which primary system it rides on) and a ``group`` index
(which cavity it is in; groups are numbered over all systems). The primary
systems' displacement and velocity are arrays over systems.

:class:`State` holds what the integrator advances; what does not change
during a run is the Scene (:mod:`refdem.model.scene`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

@dataclass(frozen=True)
class State:
    """Dynamic state. Shapes: N particles, S systems.

    t: time (s). pos, vel, omega: (N, 3) particle centre positions (m, in
    the inertial frame; each cavity's axis is at x = x[system], z = 0),
    velocities (m/s) and angular velocities (rad/s). x, v: (S,) primary
    displacement (m) and velocity (m/s). system, group: (N,) int indices
    (constant during a run).

    integrator_state: what an integrator carries from one step to the next
    beside pos, vel, omega, x and v: None for the one-step methods; the Gear
    predictor-corrector keeps its higher time derivatives here
    (refdem.model.integrate.GearHistory). Private to the integrator: recorders,
    snapshots, checkpoints and the ledger never read it, :meth:`replace`
    keeps it, and an integrator that finds None (the first step, or a State
    built afresh, e.g. from a snapshot) starts it again from the forces.
    """

    t: float
    pos: np.ndarray
    vel: np.ndarray
    omega: np.ndarray
    x: np.ndarray
    v: np.ndarray
    system: np.ndarray
    group: np.ndarray
    integrator_state: object = None

    def replace(self, **changes) -> "State":
        return replace(self, **changes)

    @property
    def n_particles(self) -> int:
        return len(self.pos)

    @property
    def n_systems(self) -> int:
        return len(self.x)

    def relative_positions(self) -> np.ndarray:
        """Particle positions relative to their cavity's moving axis, (N, 3)."""
        rel = self.pos.copy()
        rel[:, 0] -= self.x[self.system]
        return rel
