"""The fast backend: the model compiled with Numba (``pip install 'refdem[fast]'``).

:class:`FastBackend` implements the backend protocol (refdem.backends.protocol)
with the kernels of :mod:`refdem.backends.fast.kernels`: the force function,
velocity Verlet's step with the reference's velocity predictor, and
``advance``: many steps in one compiled call, with the neighbour list's
check and rebuild (a compiled cell list) and the energy ledger's integrals,
returning to Python only where an observer of the step loop is due
(recording, guards, progress, checkpoints; refdem.run.chunked.advance).

Float64 throughout, the same equations in the same order of operations
per contact; the sums over contacts run in another order than the
reference's ``np.bincount``, so results agree to round-off (the
conformance kit's float64 column checks it, ``refdem conformance --backend
fast``). Batched systems, the reduced, full and prescribed models, the
velocity Verlet integrator only (``integrator``).

Numba compiles the kernels on first use and caches them on disk
(``cache=True``: in ``__pycache__`` beside this package, or Numba's
user-wide cache when that is not writable), so a second process loads them;
:func:`compile_report` says how long the first call took and whether the
cache served it. Numba keys that cache on kernels.py alone, not on the law it
compiles (refdem/backends/scalar_law.py): :func:`ensure_current_kernels`, run
once per process before the first use, checks the compiled law against the
Python one bit for bit and recompiles every kernel when they differ (a checkout
whose law changed, its kernels.py not).
"""

from __future__ import annotations

import math
import time

import numpy as np

try:
    import numba  # noqa: F401
except ImportError as exc:   # pragma: no cover - depends on the installation
    raise ImportError("the fast backend needs Numba: pip install 'refdem[fast]' "
                      "(or pip install numba)") from exc

from refdem.backends.fast import kernels
from refdem.model.forces import Forces
from refdem.run.chunked import Chunk

__all__ = ["FastBackend", "FAST", "compile_report", "ensure_current_kernels", "law_is_current",
           "pair_kernel_matches_law", "warm_up"]


class _Packed:
    """The scene's constants as the kernels' arrays, row by named row (kernels module docstring)."""

    def __init__(self, scene):
        k = kernels
        self.scene = scene
        kind = np.empty((k.N_KT, len(scene.type_k)))
        kind[k.KT_K], kind[k.KT_C], kind[k.KT_MU] = scene.type_k, scene.type_c, scene.type_mu
        kind[k.KT_M_T], kind[k.KT_R_J] = scene.type_m_t, scene.type_r_j
        self.kind_table = kind
        group = np.empty((k.N_GR, len(scene.cavity_radius)))
        group[k.GR_RADIUS], group[k.GR_LID] = scene.cavity_radius, scene.lid_height
        self.group_table = group
        system = np.empty((k.N_SY, len(scene.primary_mass)))
        system[k.SY_M], system[k.SY_C] = scene.primary_mass, scene.primary_damping
        system[k.SY_K], system[k.SY_AMP] = scene.primary_stiffness, scene.amplitude
        system[k.SY_W] = scene.drive_angular_frequency
        system[k.SY_SIN] = np.asarray(scene.sin_phase, float)
        system[k.SY_MULT] = np.asarray(scene.multiplier, float)
        self.system_table = system
        scalars = np.empty(k.N_SC)
        scalars[k.SC_R], scalars[k.SC_M], scalars[k.SC_I] = scene.r, scene.m, scene.inertia
        scalars[k.SC_G], scalars[k.SC_DT] = scene.gravity, scene.dt
        scalars[k.SC_SLIP] = -1.0 if scene.slip_speed is None else float(scene.slip_speed)
        scalars[k.SC_RAMP] = float(scene.slip_ramp_factor)
        self.scalars = scalars
        flags = np.empty(k.N_FL, np.int64)
        flags[k.FL_FRICTIONLESS] = scene.mu_pp == 0.0 and scene.mu_pw == 0.0
        flags[k.FL_NO_ATTRACTION] = bool(scene.no_attraction)
        flags[k.FL_PRESCRIBED] = bool(scene.prescribed)
        self.flags = flags
        self.n_groups = scene.n_groups


def _forces_object(force, torque, fs, max_overlap, n_contacts) -> Forces:
    """A Forces of the kernels' outputs; ``fs`` is a fresh array of each call, so its rows
    are taken as they are (views), not copied."""
    k = kernels
    return Forces(force=force, torque=torque, primary_force=fs[k.FS_PRIMARY],
                  power_damping_pp=fs[k.FS_DAMP_PP], power_damping_pw=fs[k.FS_DAMP_PW],
                  power_friction_pp=fs[k.FS_FRIC_PP], power_friction_pw=fs[k.FS_FRIC_PW],
                  contact_energy=fs[k.FS_ENERGY], max_overlap=float(max_overlap),
                  n_contacts=int(n_contacts))


def _fs_of(forces, S):
    """The kernels' (N_FS, S) per-system array of a Forces."""
    fs = np.empty((kernels.N_FS, S))
    k = kernels
    fs[k.FS_PRIMARY] = forces.primary_force
    fs[k.FS_DAMP_PP] = forces.power_damping_pp
    fs[k.FS_DAMP_PW] = forces.power_damping_pw
    fs[k.FS_FRIC_PP] = forces.power_friction_pp
    fs[k.FS_FRIC_PW] = forces.power_friction_pw
    fs[k.FS_ENERGY] = forces.contact_energy
    return fs


def _f64(a, shape=None):
    out = np.array(a, dtype=np.float64, order="C", copy=True)
    return out if shape is None else out.reshape(shape)


_CURRENT = []        # [True] once ensure_current_kernels has passed in this process


def pair_kernel_matches_law(pos, vel, omega, stiffness, damping, friction, slip_speed=-1.0,
                            no_attraction=False, law=None, r=0.003, m=1.3e-4, dt=2e-6) -> bool:
    """True if :func:`refdem.backends.fast.kernels.forces` on one pair contact gives the
    numbers of the law ``law`` (default :func:`refdem.backends.scalar_law.contact`, the
    source it compiles) bit for bit: the force and torque on grain 0, the damping and
    friction powers and the elastic energy. pos, vel, omega (2, 3) of two grains of radius
    r (m) and mass m (kg) that overlap, far from any wall, no gravity; the pair's Hertz
    stiffness (N/m^1.5), damping (c_n) and friction coefficient; slip_speed (m/s; < 0:
    the implicit ramp, factor 4); frictionless when friction is 0."""
    from refdem.backends import scalar_law
    law = scalar_law.contact if law is None else law
    k = kernels
    m_t = 2 / 7 * m / 2
    kind = np.zeros((k.N_KT, 1))
    kind[k.KT_K, k.KIND_PAIR], kind[k.KT_C, k.KIND_PAIR] = stiffness, damping
    kind[k.KT_MU, k.KIND_PAIR], kind[k.KT_M_T, k.KIND_PAIR] = friction, m_t
    kind[k.KT_R_J, k.KIND_PAIR] = r
    group = np.full((k.N_GR, 1), 10.0)                     # no wall within reach
    system = np.zeros((k.N_SY, 1))
    system[k.SY_M], system[k.SY_MULT] = 1.0, 1.0
    scalars = np.zeros(k.N_SC)
    scalars[k.SC_R], scalars[k.SC_M], scalars[k.SC_I], scalars[k.SC_DT] = r, m, 0.4 * m * r * r, dt
    scalars[k.SC_SLIP], scalars[k.SC_RAMP] = slip_speed, 4.0
    flags = np.zeros(k.N_FL, np.int64)
    flags[k.FL_FRICTIONLESS] = friction == 0.0
    flags[k.FL_NO_ATTRACTION] = bool(no_attraction)
    pos, vel, omega = (np.ascontiguousarray(a, float) for a in (pos, vel, omega))
    force, torque, fs = np.empty((2, 3)), np.empty((2, 3)), np.empty((k.N_FS, 1))
    k.forces(pos, vel, omega, np.zeros(1), np.zeros(1), np.zeros(2, np.int64),
             np.zeros(2, np.int64), np.array([[0, 1]]), 1, kind, group, system, scalars,
             flags, force, torque, fs)
    d = [float(pos[1, a] - pos[0, a]) for a in range(3)]
    dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    inv = 1.0 / dist
    out = law((r + r) - dist, d[0] * inv, d[1] * inv, d[2] * inv,
              *(float(vel[0, a] - vel[1, a]) for a in range(3)),
              *(r * float(omega[0, a] + omega[1, a]) for a in range(3)),
              float(stiffness), float(damping), float(friction), m_t, dt, float(slip_speed), 4.0,
              friction == 0.0, bool(no_attraction))
    torque_law = [0.0] * 3 if friction == 0.0 else [r * t for t in out[3:6]]
    return (list(force[0]) == list(out[:3]) and list(torque[0]) == torque_law
            and (fs[k.FS_DAMP_PP, 0], fs[k.FS_FRIC_PP, 0], fs[k.FS_ENERGY, 0]) == tuple(out[6:]))


def law_is_current() -> bool:
    """True if the compiled force kernel computes what refdem/backends/scalar_law.py
    computes, bit for bit, on three pair contacts (sliding with friction, the implicit
    ramp, the clamp of no attraction: :func:`pair_kernel_matches_law`). False means the
    kernels came from a cache of an older law."""
    pos = np.array([[0.0, 0.5, 0.0], [0.0015, 0.5 + 0.0052, 0.0009]])
    vel = np.array([[0.03, -0.2, 0.01], [-0.02, 0.05, 0.04]])
    omega = np.array([[12.0, -3.0, 7.0], [-5.0, 9.0, 2.0]])
    return all(pair_kernel_matches_law(pos, vel, omega, 1e7, 2.0, 0.52, slip, no_attraction)
               for slip, no_attraction in ((1e-3, False), (-1.0, False), (-1.0, True)))


def ensure_current_kernels() -> bool:
    """Check once per process that the compiled kernels run today's law; if not, recompile
    every kernel and check again. Returns True if it had to recompile; raises RuntimeError
    if the kernels still differ from the law.

    Every kernel is loaded first (:func:`_exercise_kernels`: a step of a tiny scene), so
    that the stale ones are all among those Numba's ``recompile`` reaches (it recompiles
    the signatures a dispatcher has, and replaces their cache entries): ``run_steps``
    carries its own copy of the law (it calls ``forces``, which inlines ``contact``), and
    one left out would load the old law on its first call. The check itself is
    :func:`law_is_current` on the force kernel."""
    if _CURRENT:
        return False
    _CURRENT.append(True)          # the tiny scene below goes through _pack: no recursion
    try:
        _exercise_kernels()
        if law_is_current():
            return False
        import logging
        logging.getLogger(__name__).info(
            "fast backend: the cached kernels were compiled from an older contact law "
            "(refdem/backends/scalar_law.py): recompiling them")
        for dispatcher in _dispatchers():
            if dispatcher.overloads:
                dispatcher.recompile()
        if not law_is_current():
            raise RuntimeError("the fast backend's compiled kernels do not compute the contact "
                               "law of refdem/backends/scalar_law.py even after recompiling them; "
                               f"delete {kernels.forces.stats.cache_path} and try again")
        return True
    except BaseException:
        _CURRENT.clear()
        raise


def _exercise_kernels():
    """Call every kernel once (compiled, or loaded from Numba's cache) on a tiny scene:
    two grains, one on the floor, init and two steps of advance."""
    from refdem.model.neighbors import VerletList
    from refdem.model.presets import saeki2005
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    cfg = saeki2005()
    scene = scene_from_configs([cfg], cfg.time_step())
    r = scene.r
    pos = np.array([[0.0, 0.9 * r, 0.0], [0.0, 2.8 * r, 0.0]])
    state = State(0.0, pos, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(2, np.int64), np.zeros(2, np.int64))
    backend = FastBackend()
    nl = VerletList.for_scene(scene, 0.1)
    forces = backend.init(state, scene, nl)
    backend.advance(state, forces, scene, nl, 2)


class FastBackend:
    """The Numba backend: compute_forces, init/step and advance (module docstring)."""

    name = "refdem-numba"
    precision = "float64"
    integrator = "velocity_verlet"

    def __init__(self):
        self._packed = None

    def _pack(self, scene) -> _Packed:
        ensure_current_kernels()
        if self._packed is None or self._packed.scene is not scene:
            self._packed = _Packed(scene)
        return self._packed

    # -- the protocol ------------------------------------------------------------

    def compute_forces(self, state, scene, pairs, vel=None, omega=None, v_primary=None) -> Forces:
        pk = self._pack(scene)
        n, S = state.n_particles, state.n_systems
        pairs = np.ascontiguousarray(np.asarray(pairs, np.int64).reshape(-1, 2))
        force, torque, fs = np.empty((n, 3)), np.empty((n, 3)), np.empty((kernels.N_FS, S))
        max_ov, count = kernels.forces(
            _f64(state.pos, (n, 3)), _f64(state.vel if vel is None else vel, (n, 3)),
            _f64(state.omega if omega is None else omega, (n, 3)), _f64(state.x, (S,)),
            _f64(state.v if v_primary is None else v_primary, (S,)),
            np.ascontiguousarray(state.system, np.int64), np.ascontiguousarray(state.group, np.int64),
            pairs, len(pairs), pk.kind_table, pk.group_table, pk.system_table, pk.scalars, pk.flags,
            force, torque, fs)
        return _forces_object(force, torque, fs, max_ov, count)

    def init(self, state, scene, neighbors) -> Forces:
        pairs = neighbors.update(state.relative_positions(), state.group)
        return self.compute_forces(state, scene, pairs)

    def step(self, state, forces, scene, neighbors):
        chunk = self.advance(state, forces, scene, neighbors, 1)
        return chunk.state, chunk.forces

    def advance(self, state, forces, scene, neighbors, n_steps, stop_overlap=math.inf) -> Chunk:
        """Up to ``n_steps`` velocity-Verlet steps in one compiled call (refdem.run.chunked.Chunk).

        Returns early after the first step whose largest overlap exceeds
        ``stop_overlap`` (fraction of r). ``neighbors`` (a VerletList) is
        updated as the reference's would be: the same rebuild rule, the same pairs.
        """
        pk = self._pack(scene)
        n, S = state.n_particles, state.n_systems
        pos, vel, omega = _f64(state.pos), _f64(state.vel), _f64(state.omega)
        x, v = _f64(state.x), _f64(state.v)
        system = np.ascontiguousarray(state.system, np.int64)
        group = np.ascontiguousarray(state.group, np.int64)
        force, torque, fs = _f64(forces.force), _f64(forces.torque), _fs_of(forces, S)
        ref = neighbors.reference_positions
        if ref is None or len(ref) != n:
            ref = np.full((n, 3), np.inf)        # forces a build at the first step
        else:
            ref = _f64(ref)
        pairs = np.ascontiguousarray(neighbors.pairs, np.int64).reshape(-1, 2)
        work, last_powers = np.zeros((kernels.N_PW, S)), np.empty((kernels.N_PW, S))
        steps, t, pairs, n_pairs, builds, peak, max_ov, count, contact_steps, status = kernels.run_steps(
            int(n_steps), float(state.t), pos, vel, omega, x, v, system, group, force, torque, fs,
            pairs, len(pairs), ref, neighbors.cutoff + neighbors.skin, 0.5 * neighbors.skin,
            0.5 * neighbors.group_spacing, pk.n_groups, pk.kind_table, pk.group_table,
            pk.system_table, pk.scalars, pk.flags, work, last_powers, float(stop_overlap))
        if status == kernels.STATUS_BAD_POSITION:   # raises the list's SimulationError
            neighbors.check_positions(state.replace(pos=pos, x=x).relative_positions(), t=t,
                                      dt=scene.dt)
            raise AssertionError("the compiled position check and VerletList disagree")
        neighbors.adopt(pairs[:n_pairs], ref, builds)
        new_state = state.replace(t=t, pos=pos, vel=vel, omega=omega, x=x, v=v)
        new_forces = _forces_object(force, torque, fs, max_ov, count)
        if steps == 0:
            new_forces = forces
        return Chunk(new_state, new_forces, int(steps), work, last_powers, float(peak),
                     int(contact_steps))

    def __repr__(self):
        return "FastBackend()"


FAST = FastBackend()

_COMPILE = {}


def warm_up() -> dict:
    """Compile (or load from Numba's cache) every kernel on a tiny scene; returns
    :func:`compile_report`. Called by the CLI before a run so that the time is reported."""
    if _COMPILE:
        return compile_report()
    t0 = time.perf_counter()
    ensure_current_kernels()
    _exercise_kernels()
    _COMPILE["seconds"] = time.perf_counter() - t0
    hits = sum(len(getattr(f, "stats").cache_hits) for f in _dispatchers())
    misses = sum(len(getattr(f, "stats").cache_misses) for f in _dispatchers())
    _COMPILE["cache_hits"], _COMPILE["cache_misses"] = hits, misses
    return compile_report()


def _dispatchers():
    return [getattr(kernels, name) for name in ("contact", "forces", "_wall_sum", "support",
                                                  "primary_acc", "powers", "positions_ok",
                                                  "build_pairs", "relative_positions", "run_steps")]


def compile_report() -> dict:
    """{'seconds': time of the first call, 'cached': True if Numba's disk cache served
    every kernel} (empty before :func:`warm_up`)."""
    if not _COMPILE:
        return {}
    return {"seconds": _COMPILE["seconds"], "cached": _COMPILE["cache_misses"] == 0,
            "cache_hits": _COMPILE["cache_hits"], "cache_misses": _COMPILE["cache_misses"]}
