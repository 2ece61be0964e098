"""Small scenes for the simulator tests: soft contacts (K / 100) keep dt large and runs short."""

import numpy as np

from refdem.model.integrate import Observer, Stepping, advance
from refdem.model.energy import EnergyLedger
from refdem.model.neighbors import VerletList
from refdem.model.presets import saeki2005, table1_contact_model
from refdem.model.scene import scene_from_configs
from refdem.model.state import State


def soft_contacts(scale=0.01, **changes):
    return table1_contact_model().scaled(scale, **changes)


def small_config(per_cavity=12, duration=0.05, contacts=None, **kw):
    kw.setdefault("n_cavities", 3)
    return saeki2005(per_cavity=per_cavity, duration=duration,
                     contacts=contacts if contacts is not None else soft_contacts(), **kw)


def manual_run(config, pos, vel=None, omega=None, x=0.0, v=0.0, steps=1000, dt=None,
               record=None, prescribed_shift=False):
    """Integrate one system from a given particle state; returns (state, forces, ledger, records).

    ``record(state, forces)`` is called after every step and its returns collected.
    """
    dt = config.time_step() if dt is None else dt
    scene = scene_from_configs([config], dt)
    n = len(pos)
    vel = np.zeros((n, 3)) if vel is None else np.asarray(vel, float)
    omega = np.zeros((n, 3)) if omega is None else np.asarray(omega, float)
    state = State(0.0, np.asarray(pos, float), vel, omega, np.array([x], float), np.array([v], float),
                  np.zeros(n, np.int64), np.zeros(n, np.int64))
    nl = VerletList(2 * scene.r, 0.2 * scene.r, 1.0)
    stepping = Stepping.start(state, scene, nl, "velocity_verlet")
    ledger = EnergyLedger()
    ledger.start(state, scene, stepping.forces)
    out = []

    def observe(s):
        ledger.advance(s.state, scene, s.forces, dt)
        if record is not None:
            out.append(record(s.state, s.forces))

    advance(stepping, steps, (Observer(1, observe),))
    return stepping.state, stepping.forces, ledger, out, scene
