"""``refdem bench chatter``: does friction chatter, and does the ledger book what the scheme dissipated?

The implicit Coulomb law (refdem.model.contact.laws.stable_slip_speed) ramps the
friction force below the slip speed s = b mu f_n dt / m_t, b =
ContactModel.slip_ramp_factor. Its stability analysis (docs/theory.md, Sec. 2)
is that of **one** contact: a slip of a grain held by that one contact decays
by the factors 0.64 and -0.39 per step for b = 2. A grain of a packed bed has
several sticking contacts at once, coupled through its velocity and spin, and
the per-step rate of the coupled contacts can reach the limit where the
alternating root is -1: the friction force then flips sign every step
(**chatter**), bounded only by the Coulomb limit mu f_n. Alternating forces do
almost no net work, but the ledger (refdem.model.energy) books the friction
power -f_t . v_t at the predicted velocities, which is >= 0 at every step: it
books as dissipated an energy the scheme did not dissipate, and the energy
residual E - E0 - W_in + D grows by it.

This study measures that. From a state (``rest``: the settled bed of the case,
the support still; ``shaken``: the state after ``--shake-time`` s of shaking at
``--frequency`` on ``--backend``, saved in ``--out`` and reused), for every ramp
factor of ``--factors`` it steps the reference (velocity Verlet,
refdem.model.integrate) ``--steps`` steps and reports, summed over the steps:

* the friction and the damping energy the ledger booked (trapezoidal rule of
  refdem.model.energy.powers);
* the work those forces did in the scheme itself (:func:`discrete_work`): for
  velocity Verlet, v_n+1 = v_n + (dt / 2m)(F_n + F_n+1) for every particle, spin
  and primary system, so the kinetic energy changes exactly by the sum over the
  force classes of (dt / 4)(G_n + G_n+1) . (v_n + v_n+1); the friction class G is
  F(mu) - F(mu = 0) at the same state and velocities (forces, torques and the
  grains' force on the primary), the damping class F(mu = 0) - F(mu = 0,
  alpha = 0);
* the ledger's residual, and the residual the ledger would have with the
  discrete work booked instead (what is left is the error of the conservative
  forces: elastic, gravity, the primary's spring);
* the coupling number of each state's sticking contacts (:func:`friction_coupling`,
  measured through compute_forces: the modes with X >= b chatter by the linear analysis
  of refdem.model.sticking);
* the chattering grains: over the last CHATTER_WINDOW steps, a grain whose
  friction force (the sum over its contacts) alternates, sum |G_n + G_n+1| <
  CHATTER_RATIO sum (|G_n| + |G_n+1|), among the grains with friction
  (mean |G| above 5 % of the largest grain's).

Command line: ``refdem bench chatter [--factors B ...] [--steps N] [--shake-time S]
[--frequency F] [--radius R] [--seed N] [--backend fast] [--out DIR] [--output FILE.json]
[--quick]``. The case: saeki2005 with 3 cavities, lambda = 0.098, H = 0.03 m and R =
``--radius`` (default 0.03 m: the case of ``refdem bench stepped``).
``--quick``: a small bed (16 grains per 12 mm cavity, soft contacts), seconds.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from refdem.studies import harness
from refdem.studies.harness import machine_info, merge_settings, source_info

DEFAULTS = dict(factors=[2.0, 3.0, 4.0, 8.0], steps=2000, shake_time=8.0, frequency=7.8,
                radius=0.03, backend="fast", seed=0, out="refdem-chatter", case="default",
                integrator="velocity_verlet")
QUICK = dict(factors=[2.0, 4.0], steps=400, shake_time=0.3, frequency=8.0, radius=0.012,
             backend="fast", seed=0, out="refdem-chatter-quick", case="quick",
             integrator="velocity_verlet")
#: The chatter test: the last CHATTER_WINDOW steps, alternation ratio below CHATTER_RATIO.
CHATTER_WINDOW = 40
CHATTER_RATIO = 0.2
#: Grains with friction: mean |G| above this fraction of the largest grain's.
ACTIVE_FRACTION = 0.05


def case_config(settings):
    """The study's DamperConfig (its contacts' ramp factor is the default's; the
    measurement sets each factor of --factors)."""
    kw = dict(frequency=float(settings["frequency"]), duration=float(settings["shake_time"]),
              seed=int(settings["seed"]), radius=float(settings["radius"]))
    if settings["case"] == "quick":   # the small soft bed, in a cavity of --radius
        return harness.damper_config("soft16", **kw)
    return harness.damper_config(n_cavities=3, mass_ratio=0.098, height=0.03, **kw)


def with_ramp(config, factor):
    """``config`` with contacts.slip_ramp_factor = factor."""
    return config.replace(contacts=config.contacts.with_(slip_ramp_factor=float(factor)))


def force_classes(config, dt):
    """A force function for the integrators that also keeps, per call, the friction and
    damping classes of the forces: ``(compute, last, scene)``, scene the one of
    ``config`` (the one to step with); after each call ``last`` holds
    {"friction": (F (N, 3), T (N, 3), P (S,)), "damping": (...)} (N, N m, N), each the
    difference of refdem.model.forces.compute_forces between scenes that differ only in
    mu (friction) or in alpha with mu = 0 (damping), at the same state and velocities."""
    from refdem.model.forces import compute_forces
    from refdem.model.scene import scene_from_configs
    c = config.contacts
    scenes = [scene_from_configs([cfg], dt) for cfg in (
        config, config.replace(contacts=c.scaled(friction=0.0)),
        config.replace(contacts=c.scaled(friction=0.0, alpha=0.0)))]
    last = {}

    def compute(state, scene, pairs, **velocities):
        full, no_friction, elastic = (compute_forces(state, s, pairs, **velocities) for s in scenes)
        for name, a, b in (("friction", full, no_friction), ("damping", no_friction, elastic)):
            last[name] = (a.force - b.force, a.torque - b.torque, a.primary_force - b.primary_force)
        return full
    return compute, last, scenes[0]


def discrete_work(g0, g1, s0, s1, multiplier, dt):
    """The work (J, float, summed over systems) that a force class G did over one
    velocity-Verlet step from state s0 to s1: (dt / 4) [sum_i mult (G_i,n + G_i,n+1) .
    (v_i,n + v_i,n+1) + the torques with the spins + (P_n + P_n+1)(V_n + V_n+1)], with
    g = (G (N, 3), torque (N, 3), P (S,): its part of the grains' force on the primary,
    already times the multiplier). Exact for velocity Verlet: the kinetic energy changes
    by the sum of this over all the forces."""
    F0, T0, P0 = g0
    F1, T1, P1 = g1
    mult = np.asarray(multiplier, float)[s0.system][:, None]
    grains = np.sum(mult * (F0 + F1) * (s0.vel + s1.vel)) + np.sum(mult * (T0 + T1) * (s0.omega + s1.omega))
    return float(0.25 * dt * (grains + np.sum((P0 + P1) * (s0.v + s1.v))))


def chattering(history):
    """(number of chattering grains, number of grains with friction) of a (K, N, 3) history
    of the grains' friction forces (module docstring)."""
    mag = np.linalg.norm(history, axis=2)
    pair = np.linalg.norm(history[1:] + history[:-1], axis=2).sum(axis=0)
    both = (mag[1:] + mag[:-1]).sum(axis=0)
    mean = mag.mean(axis=0)
    active = mean > ACTIVE_FRACTION * max(float(mean.max()), 1e-300)
    alternating = active & (pair < CHATTER_RATIO * both)
    return int(alternating.sum()), int(active.sum())


#: The velocity scale (m/s) of the probes of friction_coupling: far below every loaded
#: contact's ramp (slip speeds ~1e-4 m/s in the Table 1 beds), so the friction it sees is
#: the ramp's linear part, and far above the round-off of the forces (~1e-19 N).
PROBE_SPEED = 1e-12


def friction_coupling(config, state):
    """The coupling numbers X of a state's sticking friction, measured: the matrix of
    refdem.model.sticking (whose docstring has the analysis: a mode chatters under
    velocity Verlet when X >= the ramp factor), obtained here from the model's forces
    instead of from Eq. 6's kinematics, so that the two check each other
    (tests/test_sticking.py).

    Gamma (the sticking friction G = -Gamma u of the grains' velocities and spins u) is
    measured with the model's own forces, refdem.model.forces.compute_forces:
    each column is the friction force class (F(mu) - F(mu = 0), forces and torques) for
    one velocity component PROBE_SPEED of one touching grain, at the state's positions,
    everything else at rest (the primary system held still). Returns a dict: "X" (the
    sorted coupling numbers of the modes, (6 N_touching,)), "X_max", "top_mode_grains"
    (the participation number 1 / sum p_i^2 of the top mode, p_i its share on grain i),
    "max_contacts" (the most contacts of one grain, the bound), "asymmetry" (the
    relative Frobenius asymmetry of the measured matrix: Gamma is symmetric when the
    torques are the forces' virtual-work duals, Eq. 13 with Eq. 6), "n_touching".
    """
    from refdem.model.forces import compute_forces
    from refdem.model.geometry import wall_contacts
    from refdem.model.neighbors import VerletList
    from refdem.model.scene import scene_from_configs
    dt = config.time_step()
    full = scene_from_configs([config], dt)
    no_friction = scene_from_configs([config.replace(contacts=config.contacts.scaled(friction=0.0))], dt)
    m, r = config.particle.mass, config.particle.radius
    still = state.replace(vel=np.zeros_like(state.vel), omega=np.zeros_like(state.omega),
                          v=np.zeros_like(state.v))
    pairs = VerletList.for_scene(full, config.numerics.skin).update(still.relative_positions(),
                                                                    still.group)
    d = still.pos[pairs[:, 1]] - still.pos[pairs[:, 0]]
    touching = pairs[np.einsum("ij,ij->i", d, d) < (2.0 * r) ** 2]
    walls = wall_contacts(still, full).particle
    n = state.n_particles
    contacts = np.bincount(np.concatenate([touching.ravel(), walls]), minlength=n)
    grains = np.flatnonzero(contacts)
    scale = np.tile(np.r_[np.full(3, m ** -0.5), np.full(3, config.particle.moment_of_inertia ** -0.5)],
                    len(grains))
    dof = (6 * grains[:, None] + np.arange(6)).ravel()
    A = np.empty((len(dof), len(dof)))
    for col, (k, w) in enumerate(zip(dof, scale)):
        u = np.zeros(6 * n)
        u[k] = PROBE_SPEED * w
        vel, omega = u.reshape(n, 6)[:, :3], u.reshape(n, 6)[:, 3:]
        a, b = (compute_forces(still, sc, pairs, vel=vel, omega=omega) for sc in (full, no_friction))
        G = np.concatenate([a.force - b.force, a.torque - b.torque], axis=1).ravel()
        A[:, col] = -scale * G[dof] / PROBE_SPEED
    sym = 0.5 * (A + A.T)
    X, vectors = np.linalg.eigh(sym)
    X = X * dt * full.slip_ramp_factor
    share = (vectors[:, -1] ** 2).reshape(-1, 6).sum(axis=1)
    return {"X": X, "X_max": float(X[-1]), "top_mode_grains": float(1.0 / np.sum(share ** 2)),
            "max_contacts": int(contacts.max(initial=0)), "n_touching": int(len(grains)),
            "asymmetry": float(np.linalg.norm(A - A.T) / max(np.linalg.norm(A), 1e-300))}


def coupling_summary(coupling, factors, integrator="velocity_verlet") -> dict:
    """The JSON-able part of :func:`friction_coupling`: X_max, the top mode's grains, the
    bound, the asymmetry, and for each ramp factor b the number of modes with X >= h_c b,
    h_c the critical rate of ``integrator`` (refdem.model.sticking.critical_rate; 1 for
    velocity Verlet): those the linear analysis says chatter."""
    from refdem.model.sticking import critical_rate
    X, h_c = coupling["X"], critical_rate(integrator)
    return {"X_max": coupling["X_max"], "top_mode_grains": coupling["top_mode_grains"],
            "max_contacts": coupling["max_contacts"], "n_touching": coupling["n_touching"],
            "asymmetry": coupling["asymmetry"], "critical_rate": h_c,
            "modes_at_or_above": {f"{b:g}": int(np.sum(X >= h_c * b)) for b in factors}}


def measure(config, state, factor, n_steps, integrator="velocity_verlet"):
    """Step ``state`` (one system of ``config``) ``n_steps`` steps of the reference's
    ``integrator`` (refdem.model.integrate.INTEGRATORS; default velocity Verlet) with
    ramp factor ``factor``; returns the row of the report (module docstring): booked and
    discrete friction and damping (J), the ledger's residual and the residual with the
    discrete work booked (J), the energy exchanged (J,
    refdem.model.energy.residual_scale), the chattering grains. The discrete work is
    velocity Verlet's identity: under another integrator its three entries are NaN."""
    from refdem.model.energy import EnergyLedger, residual_scale
    from refdem.model.integrate import INTEGRATORS
    from refdem.model.neighbors import VerletList
    cfg = with_ramp(config, factor)
    dt = config.time_step()
    compute, last, scene = force_classes(cfg, dt)
    neighbors = VerletList.for_scene(scene, cfg.numerics.skin)
    method = INTEGRATORS[integrator]
    forces = method.init(state, scene, neighbors, compute)
    ledger = EnergyLedger()
    ledger.start(state, scene, forces)
    prev = dict(last)
    exact = integrator == "velocity_verlet"      # discrete_work is its identity
    work = {name: 0.0 if exact else float("nan") for name in ("friction", "damping")}
    history = []
    for k in range(n_steps):
        new, forces = method.step(state, forces, scene, neighbors, compute)
        ledger.advance(new, scene, forces, dt)
        if exact:
            for name in work:
                work[name] += discrete_work(prev[name], last[name], state, new,
                                            scene.multiplier, dt)
        prev = dict(last)
        if k >= n_steps - CHATTER_WINDOW - 1:
            history.append(last["friction"][0].copy())
        state = new
    T = ledger.totals
    booked_f = float(T["friction_pp"][0] + T["friction_pw"][0])
    booked_d = float(T["damping_pp"][0] + T["damping_pw"][0])
    residual = float(ledger.residual[0])
    n_chatter, n_active = chattering(np.array(history))
    return dict(factor=float(factor), steps=int(n_steps), dt=dt, integrator=integrator,
                friction_booked=booked_f, friction_discrete=-work["friction"],
                damping_booked=booked_d, damping_discrete=-work["damping"],
                residual=residual,
                residual_discrete=residual - booked_f - booked_d - work["friction"] - work["damping"],
                exchange=float(residual_scale(ledger)[0]),
                chattering_grains=n_chatter, grains_with_friction=n_active,
                n_grains=int(state.n_particles))


def states(settings, log):
    """{"rest": the settled bed, "shaken": the state after shake_time s} of the case; the
    shaken state is saved under settings["out"] and loaded when it is there and was made
    with the same configuration (else made again and overwritten)."""
    from refdem.model.scene import scene_from_configs
    from refdem.run.simulate import initial_state, simulate_batch
    from refdem.studies.stepped import continue_from, load_state, save_state
    cfg = case_config(settings)
    rest = initial_state([cfg], scene_from_configs([cfg], cfg.time_step()), progress=True)
    out = Path(settings["out"])
    path = out / (f"shaken_{settings['case']}_R{1e3 * settings['radius']:g}mm_f{settings['frequency']:g}Hz"
                  f"_t{settings['shake_time']:g}s_seed{settings['seed']}_{settings['backend']}.npz")
    shaken = None
    if path.exists():
        shaken, meta = load_state(path)
        if meta["config"] == cfg:
            log(f"shaken state loaded from {path}")
        else:   # made by another configuration (another refdem's defaults: the ramp factor)
            log(f"{path} was made with another configuration: shaking again")
            shaken = None
    if shaken is None:
        log(f"shaking {settings['shake_time']:g} s at {settings['frequency']:g} Hz "
            f"({settings['backend']} backend)")
        res = simulate_batch([cfg], backend=settings["backend"], progress=True,
                             label="shaking: ")[0]
        shaken = res.final_state
        out.mkdir(parents=True, exist_ok=True)
        save_state(path, shaken, cfg)
    # the same frequency on (continue_from keeps the phase; the ledger starts afresh)
    return cfg, {"rest": rest, "shaken": continue_from(shaken, cfg, cfg)}


def study(settings, log) -> dict:
    t_wall = time.perf_counter()
    cfg, start = states(settings, log)
    rows, coupling = [], {}
    for name, state in start.items():
        coupling[name] = coupling_summary(friction_coupling(cfg, state), settings["factors"],
                                          settings["integrator"])
        log(f"{name}: coupling number X_max = {coupling[name]['X_max']:.3f} (a grain's most "
            f"contacts {coupling[name]['max_contacts']})")
        for b in settings["factors"]:
            log(f"{name}: ramp factor {b:g}, {settings['steps']} steps")
            rows.append({"state": name, **measure(cfg, state, b, settings["steps"],
                                                  settings["integrator"])})
    return {"format": "refdem-bench-chatter-1", "command": "refdem bench chatter",
            "settings": settings, "machine": machine_info(), "git": source_info(),
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "wall_time_s": time.perf_counter() - t_wall, "rows": rows, "coupling": coupling}


def report(result) -> str:
    s = result["settings"]
    lines = [f"refdem bench chatter: {s['case']} case, R = {s['radius']:g} m, seed {s['seed']}, "
             f"{s['steps']} steps of {s.get('integrator', 'velocity_verlet')} from each state "
             f"(shaken: {s['shake_time']:g} s at {s['frequency']:g} Hz)",
             "state   b   friction booked / discrete (J)  ratio  damping booked / discrete (J)  "
             "residual (J)  with discrete (J)  residual/exchange  chattering grains"]
    for r in result["rows"]:
        ratio = r["friction_booked"] / r["friction_discrete"] if r["friction_discrete"] > 0 else float("nan")
        lines.append(f"{r['state']:7s} {r['factor']:3g}  {r['friction_booked']:10.4g} / "
                     f"{r['friction_discrete']:<10.4g}  {ratio:6.3g}  {r['damping_booked']:10.4g} / "
                     f"{r['damping_discrete']:<10.4g}  {r['residual']:11.3g}  {r['residual_discrete']:11.3g}"
                     f"  {r['residual'] / r['exchange']:10.3g}  {r['chattering_grains']} of "
                     f"{r['grains_with_friction']}")
    for name, c in result.get("coupling", {}).items():
        above = ", ".join(f"b = {b}: {k}" for b, k in c["modes_at_or_above"].items())
        h_c = c.get("critical_rate", 1.0)
        lines.append(f"{name}: coupling number X_max = {c['X_max']:.3f} (top mode on "
                     f"{c['top_mode_grains']:.1f} grains; bound: a grain's most contacts "
                     f"{c['max_contacts']}); modes with X >= {h_c:.3g} b (chatter by the linear "
                     f"analysis): {above}")
    return "\n".join(lines)


#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = __doc__.split("\n\n")[0].strip()


def add_arguments(p) -> None:
    """The options of ``refdem bench chatter``."""
    p.add_argument("--factors", type=float, nargs="+", metavar="B",
                   help="ramp factors (contacts.slip_ramp_factor, > 1; default "
                        f"{' '.join(f'{b:g}' for b in DEFAULTS['factors'])})")
    p.add_argument("--steps", type=int, metavar="N",
                   help=f"steps from each state (default {DEFAULTS['steps']})")
    p.add_argument("--shake-time", type=float, metavar="S",
                   help=f"seconds of shaking that make the shaken state (default {DEFAULTS['shake_time']:g})")
    p.add_argument("--frequency", type=float, metavar="F",
                   help=f"Hz of the shaking (default {DEFAULTS['frequency']:g})")
    p.add_argument("--radius", type=float, metavar="R",
                   help=f"cavity radius (m; default {DEFAULTS['radius']:g}: a smaller one makes a "
                        "deeper bed of the same grains)")
    p.add_argument("--backend", help="who makes the shaken state (default fast; reference)")
    p.add_argument("--seed", type=int, metavar="N", help="packing seed (default 0)")
    p.add_argument("--out", metavar="DIR", help=f"where the shaken state is kept (default {DEFAULTS['out']})")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")
    from refdem.model.integrate import INTEGRATORS
    p.add_argument("--integrator", choices=sorted(INTEGRATORS),
                   help="who steps the states (numerics.integrator; default velocity_verlet); "
                        "the discrete friction work is velocity Verlet's identity (NaN under "
                        "another), the residual and the chattering grains are every one's")
    p.add_argument("--quick", action="store_true", help="a small soft bed, seconds")


def settings_from(args) -> dict:
    s = merge_settings(args, DEFAULTS, QUICK)
    s["factors"] = [float(b) for b in s["factors"]]
    for b in s["factors"]:
        if not b > 1.0:
            raise ValueError(f"--factors: {b:g} is out of range: a ramp factor must be > 1")
    if s["steps"] < CHATTER_WINDOW + 2:
        raise ValueError(f"--steps = {s['steps']} is out of range: must be >= {CHATTER_WINDOW + 2}")
    if not s["radius"] > 0.0:
        raise ValueError(f"--radius = {s['radius']:g} is out of range: must be > 0 m")
    if not s["shake_time"] > 0.0:
        raise ValueError(f"--shake-time = {s['shake_time']:g} is out of range: must be > 0 s")
    return s


def run(args) -> dict:
    """The study of the parsed options (:func:`study`)."""
    return study(settings_from(args), harness.log_stderr)


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.chatter`` (``refdem bench chatter``):
    refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
