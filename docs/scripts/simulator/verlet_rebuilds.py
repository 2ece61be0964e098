"""Verlet-list rebuilds in one shaker period (60 grains, K/100, prescribed a = 3 mm, 8.3 Hz):
displacements measured relative to the cavity axis (the code) vs in the lab frame (a shadow count).

docs/simulator.md Sec. 5. Run from the repository root:

    python docs/scripts/simulator/verlet_rebuilds.py
    A=0.001 python docs/scripts/simulator/verlet_rebuilds.py   # a = 1 mm
"""
import os, tempfile, time
os.environ.setdefault("REFDEM_CACHE", tempfile.mkdtemp())
import numpy as np
from refdem.model.presets import saeki2005, table1_contact_model
from refdem.model.params import ContactParams
from refdem.model.integrate import INTEGRATORS
from refdem.model.neighbors import VerletList
from refdem.run.packing import settled_packing
from refdem.model.scene import scene_from_configs
from refdem.model.state import State

soft = table1_contact_model().with_(particle_particle=ContactParams(1e5, 0.077, 0.52),
                                    particle_wall=ContactParams(1.3e5, 0.077, 0.52))
cfg = saeki2005(per_cavity=60, contacts=soft, amplitude=float(os.environ.get("A", "0.003")), model="prescribed")
dt = cfg.time_step()
pos = settled_packing(cfg)
scene = scene_from_configs([cfg], dt)
u0, du0 = scene.support(0.0)
n = len(pos)
pos = pos + np.array([u0[0], 0.0, 0.0])
state = State(0.0, pos, np.zeros((n, 3)), np.zeros((n, 3)), u0, du0, np.zeros(n, np.int64), np.zeros(n, np.int64))
r = scene.r
nl = VerletList(2 * r, cfg.numerics.skin * 2 * r, 1.0)
integ = INTEGRATORS["velocity_verlet"]
forces = integ.init(state, scene, nl)
lab_ref, lab_builds = state.pos.copy(), 1
steps = int(round(2 / 8.3 / dt))
t0 = time.perf_counter()
for _ in range(steps):
    state, forces = integ.step(state, forces, scene, nl)
    d = state.pos - lab_ref
    if np.max(np.einsum("ij,ij->i", d, d)) > (0.5 * nl.skin) ** 2:
        lab_ref, lab_builds = state.pos.copy(), lab_builds + 1
wall = time.perf_counter() - t0
print(f"{steps} steps (2 periods), skin = {nl.skin * 1e3:.2f} mm: rebuilds relative to the axis "
      f"{nl.builds}, in the lab frame {lab_builds}; {len(nl.pairs)} candidate pairs at the end; "
      f"{wall / steps * 1e6:.0f} us/step")
