"""A deliberately simple second implementation of the force function: plain Python loops.

Written from the paper's equations (4)-(8), (12), (13) and docs/theory.md,
not from refdem.model.forces: one contact at a time with Python floats and the
math module, no NumPy vectorisation. It is shipped for students (the laws
one contact at a time are easier to read than their vectorised form) and to
show that the conformance kit accepts a correct implementation written
another way. The laws of one contact (Eqs. 4, 5, 13 with the kinematics of
Eq. 6) are those of :func:`refdem.backends.scalar_law.contact`, the very
Python function that the fast backend compiles: the kit run on this backend
checks that law interpreted, ``refdem conformance --backend fast`` checks it
compiled. This module adds the geometry (Eqs. 6-8) and the sums (Eqs. 3, 12).
``refdem conformance --backend refdem.backends.loop:LoopBackend`` runs it
(slowly: Python loops). It has no deliberate-error switch: the tests plant
errors in a patched copy of its source (tests/planted.py) to show that the kit
rejects wrong backends.

It is a backend, so it takes what the protocol hands it: its constants
(Hertz and Tsuji coefficients, side-wall stiffness, tangential masses, slip
speed, N_U, gravity, dt) are read from refdem's Scene, and the kit steps it
with refdem's velocity Verlet. An error in building the Scene is invisible
to it. The independent reference of the golden data, which builds those
constants from the configuration and steps with its own loop, is
:mod:`refdem.backends.conformance.independent`.
"""

import math

import numpy as np

from refdem.backends import scalar_law
from refdem.model.forces import Forces


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a, b):
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(s, a):
    return (s * a[0], s * a[1], s * a[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class LoopBackend:
    """compute_forces with one Python loop over particle pairs and one over particles (walls)."""

    name = "python-loops"

    def _contact(self, overlap, normal, v_rel, spin, k, c, mu, m_t, scene):
        """The laws of one contact, Eqs. (4), (5), (13) (refdem.backends.scalar_law.contact):
        the force on i, n x f_t, the damping and friction powers and the elastic energy."""
        slip = -1.0 if scene.slip_speed is None else float(scene.slip_speed)
        frictionless = scene.mu_pp == 0.0 and scene.mu_pw == 0.0
        f0, f1, f2, t0, t1, t2, p_damp, p_fric, energy = scalar_law.contact(
            overlap, *normal, *v_rel, *spin, k, c, mu, m_t, scene.dt, slip,
            float(scene.slip_ramp_factor), frictionless, bool(scene.no_attraction))
        return (f0, f1, f2), (t0, t1, t2), p_damp, p_fric, energy

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None):
        vel = (state.vel if vel is None else vel).tolist()
        omega = (state.omega if omega is None else omega).tolist()
        v_prim = (state.v if v_primary is None else v_primary).tolist()
        pos = state.pos.tolist()
        x_axis = state.x.tolist()
        system = state.system.tolist()
        group = state.group.tolist()
        n, S = len(pos), len(x_axis)
        r = scene.r
        force = [[0.0, 0.0, 0.0] for _ in range(n)]
        torque = [[0.0, 0.0, 0.0] for _ in range(n)]
        primary = [0.0] * S
        p_damp_pp, p_damp_pw = [0.0] * S, [0.0] * S
        p_fric_pp, p_fric_pw = [0.0] * S, [0.0] * S
        energy = [0.0] * S
        max_ov, n_contacts = 0.0, 0

        def add(vec_list, i, v, sign=1.0):
            row = vec_list[i]
            row[0] += sign * v[0]
            row[1] += sign * v[1]
            row[2] += sign * v[2]

        # particle pairs (Eq. 6)
        for i, j in pairs.tolist():
            d = _sub(pos[j], pos[i])
            dist = math.sqrt(_dot(d, d))
            overlap = 2.0 * r - dist
            if overlap <= 0.0:
                continue
            normal = _scale(1.0 / dist, d) if dist > 0.0 else (0.0, 1.0, 0.0)
            v_rel = _sub(vel[i], vel[j])
            spin = _scale(r, _add(omega[i], omega[j]))
            f, nxf, pd, pf, e = self._contact(overlap, normal, v_rel, spin, scene.k_pp, scene.c_pp,
                                              scene.mu_pp, scene.m_t_pp, scene)
            add(force, i, f)
            add(force, j, f, -1.0)
            add(torque, i, _scale(r, nxf))
            add(torque, j, _scale(r, nxf))
            s = system[i]
            p_damp_pp[s] += pd
            p_fric_pp[s] += pf
            energy[s] += e
            max_ov = max(max_ov, overlap)
            n_contacts += 1
        # walls (Eqs. 7-8): side wall of the particle's cavity, floor y = 0, lid y = H
        for i in range(n):
            g, s = group[i], system[i]
            R, H = float(scene.cavity_radius[g]), float(scene.lid_height[g])
            dx, dz = pos[i][0] - x_axis[s], pos[i][2]
            rho = math.sqrt(dx * dx + dz * dz)
            walls = []
            if rho + r - R > 0.0:
                walls.append((rho + r - R, (dx / rho, 0.0, dz / rho) if rho > 0 else (1.0, 0.0, 0.0),
                              float(scene.k_side[g]), float(scene.c_side[g])))
            if r - pos[i][1] > 0.0:
                walls.append((r - pos[i][1], (0.0, -1.0, 0.0), scene.k_flat, scene.c_flat))
            if pos[i][1] + r - H > 0.0:
                walls.append((pos[i][1] + r - H, (0.0, 1.0, 0.0), scene.k_flat, scene.c_flat))
            for overlap, normal, k, c in walls:
                v_rel = (vel[i][0] - v_prim[s], vel[i][1], vel[i][2])
                spin = _scale(r, omega[i])
                f, nxf, pd, pf, e = self._contact(overlap, normal, v_rel, spin, k, c, scene.mu_pw,
                                                  scene.m_t_pw, scene)
                add(force, i, f)
                add(torque, i, _scale(r, nxf))
                primary[s] -= f[0] * float(scene.multiplier[s])
                p_damp_pw[s] += pd
                p_fric_pw[s] += pf
                energy[s] += e
                max_ov = max(max_ov, overlap)
                n_contacts += 1
        for i in range(n):
            force[i][1] -= scene.m * scene.gravity
        arr = np.asarray
        return Forces(force=arr(force, float).reshape(n, 3), torque=arr(torque, float).reshape(n, 3),
                      primary_force=arr(primary, float), power_damping_pp=arr(p_damp_pp, float),
                      power_damping_pw=arr(p_damp_pw, float), power_friction_pp=arr(p_fric_pp, float),
                      power_friction_pw=arr(p_fric_pw, float), contact_energy=arr(energy, float),
                      max_overlap=max_ov / r, n_contacts=n_contacts)
