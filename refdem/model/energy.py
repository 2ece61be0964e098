"""Energy ledger of the coupled system.

Per system s, with the grains' quantities multiplied by the scene's
multiplier (N_U in the reduced model, since each of the N_U cavities holds
the same grains)::

    E      = 1/2 M v^2 + 1/2 k (x - u)^2                      primary + spring
           + mult * sum_i [1/2 m v_i^2 + 1/2 I w_i^2 + m g y_i]  grains
           + mult * sum_contacts (2/5) K delta^(5/2)          elastic contact energy
    W_in   = int -du/dt [k (x - u) + c (v - du/dt)] dt        work of the support
             (prescribed model: int -F_grains_on_walls . v dt, the drive's work)
    D      = int c (v - du/dt)^2 dt                           primary dashpot
           + mult * int (P_damping + P_friction) dt           grains, split pp / pw

and the balance E(t) - E(0) = W_in - D. The residual E - E0 - W_in + D is
the integration error; it is reported and tested. Powers are integrated
with the trapezoidal rule over the steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LEDGER_TERMS = ("support_work", "dashpot", "damping_pp", "damping_pw", "friction_pp", "friction_pw")


def grain_energy(state, scene, forces):
    """Kinetic, rotational, gravitational and contact energy of the simulated grains (S,), J."""
    S = state.n_systems
    v2 = np.einsum("ij,ij->i", state.vel, state.vel)
    w2 = np.einsum("ij,ij->i", state.omega, state.omega)
    e = 0.5 * scene.m * v2 + 0.5 * scene.inertia * w2 + scene.m * scene.gravity * state.pos[:, 1]
    return np.bincount(state.system, weights=e, minlength=S) + forces.contact_energy


def primary_energy(state, scene):
    """1/2 M v^2 + 1/2 k (x - u)^2 (S,), J."""
    u, _ = scene.support(state.t)
    return 0.5 * scene.primary_mass * state.v ** 2 + 0.5 * scene.primary_stiffness * (state.x - u) ** 2


def powers(state, scene, forces):
    """Instantaneous powers (W, (S,) each) of the ledger terms, in LEDGER_TERMS order."""
    u, du = scene.support(state.t)
    mult = scene.multiplier
    if scene.prescribed:
        # the drive moves the walls at v against the grains' force on them
        support = -forces.primary_force * state.v
        dashpot = np.zeros_like(state.v)
    else:
        support = -du * (scene.primary_stiffness * (state.x - u) + scene.primary_damping * (state.v - du))
        dashpot = scene.primary_damping * (state.v - du) ** 2
    return (support, dashpot, mult * forces.power_damping_pp, mult * forces.power_damping_pw,
            mult * forces.power_friction_pp, mult * forces.power_friction_pw)


def total_energy(state, scene, forces):
    """E of the module docstring, (S,)."""
    if scene.prescribed:
        return scene.multiplier * grain_energy(state, scene, forces)
    return primary_energy(state, scene) + scene.multiplier * grain_energy(state, scene, forces)


def residual_scale(ledger, floor=None):
    """The energy exchanged, the scale of the ledger's residual (S,), J.

    The largest of |W_in|, D and |E - E0| of each system, and of ``floor``
    (J, (S,) or scalar; default 1e-300, so that the ratio is defined); the
    run's guard (refdem.run.observers.check_state) passes a floor so that
    the tiny exchanges of a bed at rest do not count as a broken balance.
    """
    floor = np.full_like(ledger.energy, 1e-300) if floor is None else floor
    return np.maximum.reduce([np.abs(ledger.totals["support_work"]), ledger.dissipated,
                              np.abs(ledger.energy - ledger.energy0),
                              np.broadcast_to(floor, ledger.energy.shape)])


@dataclass
class EnergyLedger:
    """Running energy balance of each system (arrays of shape (S,), J).

    Call :meth:`start` once, then :meth:`advance` after every step.
    ``residual`` = E - E0 - W_in + D; ``relative_residual`` divides it by the
    largest of |E0|-free scales: W_in and D accumulated and the energy swing.
    """

    energy0: np.ndarray | None = None
    totals: dict = field(default_factory=dict)
    _last_powers: tuple | None = None
    _now: tuple | None = None
    _energy: np.ndarray | None = None

    def start(self, state, scene, forces):
        self.energy0 = total_energy(state, scene, forces)
        self._energy = self.energy0.copy()
        self._now = None
        self.totals = {k: np.zeros(state.n_systems) for k in LEDGER_TERMS}
        self._last_powers = powers(state, scene, forces)

    def advance(self, state, scene, forces, dt):
        """Integrate the powers over the step just taken (trapezoidal rule)."""
        p = powers(state, scene, forces)
        for k, a, b in zip(LEDGER_TERMS, self._last_powers, p):
            self.totals[k] += 0.5 * dt * (a + b)
        self._last_powers = p
        self._now = (state, scene, forces)   # E is evaluated only when asked for

    def absorb(self, work, last_powers, state, scene, forces):
        """Take the integrals of many steps at once (a compiled backend's loop,
        refdem.run.chunked.Chunk): ``work`` (6, S) the trapezoidal integrals of
        :func:`powers` over the steps, in LEDGER_TERMS order (J), ``last_powers``
        (6, S) the powers at the last step (W), which the next step's trapezoid
        starts from; state, scene, forces those of the last step."""
        for k, w in zip(LEDGER_TERMS, work):
            self.totals[k] += w
        self._last_powers = tuple(np.array(p, dtype=float) for p in last_powers)
        self._now = (state, scene, forces)

    @property
    def energy(self) -> np.ndarray:
        """Total energy E at the last step (S,)."""
        if self._now is not None:
            self._energy = total_energy(*self._now)
            self._now = None
        return self._energy

    @property
    def dissipated(self) -> np.ndarray:
        return sum(self.totals[k] for k in LEDGER_TERMS[1:])

    @property
    def residual(self) -> np.ndarray:
        return self.energy - self.energy0 - self.totals["support_work"] + self.dissipated

    @property
    def relative_residual(self) -> np.ndarray:
        """residual / :func:`residual_scale` (with no floor)."""
        return self.residual / residual_scale(self)

    def summary(self) -> dict:
        """Plain dict of the ledger per system (lists), for printing and saving."""
        out = {k: v.tolist() for k, v in self.totals.items()}
        out.update(energy_initial=self.energy0.tolist(), energy_final=self.energy.tolist(),
                   dissipated=self.dissipated.tolist(), residual=self.residual.tolist(),
                   relative_residual=self.relative_residual.tolist())
        return out
