"""The integrators of refdem.model.integrate: order of convergence on problems with known answers,
energy on an elastic frictionless bed, force evaluations per step, tiny damper runs, batching."""

import math

import numpy as np
import pytest

from refdem.model import params
from refdem.run.analysis import sdof_transfer
from refdem.model.contact.timestep import contact_time
from refdem.model.forces import compute_forces
from refdem.model.integrate import INTEGRATORS, GearHistory, gear_history_start
from refdem.model.energy import total_energy
from refdem.model.neighbors import VerletList
from refdem.model.presets import saeki2005, table1_contact_model
from refdem.run.simulate import simulate, simulate_batch
from refdem.model.scene import scene_from_configs
from refdem.model.state import State

from .simhelpers import small_config

NAMES = list(INTEGRATORS)


def elastic_contacts(scale=1.0):
    """Table 1 Hertz constants times ``scale``, alpha = 0, mu = 0."""
    return table1_contact_model().scaled(scale, alpha=0.0, friction=0.0)


def run(config, name, pos, vel, dt, t_end, history=None, compute=None):
    """Integrate one system with integrator ``name`` from t = 0 to about t_end; returns (state, scene)."""
    scene = scene_from_configs([config], dt)
    n = len(pos)
    state = State(0.0, np.array(pos, float), np.array(vel, float), np.zeros((n, 3)), np.zeros(1),
                  np.zeros(1), np.zeros(n, np.int64), np.zeros(n, np.int64))
    integ = INTEGRATORS[name]
    kw = {} if compute is None else {"compute": compute}
    nl = VerletList(2 * scene.r, 0.2 * scene.r, 1.0)
    forces = integ.init(state, scene, nl, **kw)
    if history is not None:
        state = state.replace(integrator_state=history(state, scene, forces))
    for _ in range(int(round(t_end / dt))):
        state, forces = integ.step(state, forces, scene, nl, **kw)
    return state, scene, forces


def test_registry_matches_params():
    assert set(params.INTEGRATORS) == set(INTEGRATORS)
    assert INTEGRATORS["rk4"].evaluations == 4 and INTEGRATORS["velocity_verlet"].evaluations == 1
    for name in NAMES:
        params.Numerics(integrator=name)   # validated
    with pytest.raises(ValueError, match="integrator"):
        params.Numerics(integrator="leapfrog")


@pytest.mark.parametrize("name,evaluations", [("velocity_verlet", 1), ("symplectic_euler", 1),
                                              ("gear", 1), ("rk4", 4)])
def test_force_evaluations_per_step(name, evaluations):
    calls = []

    def counting(*args, **kw):
        calls.append(1)
        return compute_forces(*args, **kw)
    cfg = small_config(per_cavity=2)
    run(cfg, name, [[0, 0.004, 0], [0.0061, 0.004, 0]], np.zeros((2, 3)), 1e-5, 1e-4, compute=counting)
    assert len(calls) == 1 + 10 * evaluations     # init + 10 steps


# ---------------------------------------------------------------------------
# Order of convergence
# ---------------------------------------------------------------------------

def exact_primary(config, t):
    """x(t) of the primary system alone from rest at x = 0: M x'' + c(x' - u') + k(x - u) = 0,
    u = a cos(wt): the steady response of refdem.run.analysis.sdof_transfer plus the free decay
    that meets x(0) = x'(0) = 0."""
    M, c, k = config.primary.mass, config.primary.damping, config.primary.stiffness
    a, w = config.excitation.amplitude, config.excitation.angular_frequency
    h = sdof_transfer(M, c, k, config.excitation.frequency)[0]
    x0, v0 = a * h.real, -w * a * h.imag
    wn, zeta = math.sqrt(k / M), c / (2 * math.sqrt(k * M))
    wd = wn * math.sqrt(1 - zeta ** 2)
    A = -x0
    B = (-v0 + zeta * wn * A) / wd
    return (a * h * np.exp(1j * w * t)).real + np.exp(-zeta * wn * t) * (A * np.cos(wd * t) + B * np.sin(wd * t))


def primary_errors(name, dts, history=None):
    # one grain floating at rest in the middle of the cavity, no gravity: the primary system alone
    cfg = saeki2005(per_cavity=1, frequency=5.0, gravity=0.0)
    errs = []
    for dt in dts:
        state, _, _ = run(cfg, name, [[0.0, 0.01, 0.0]], [[0.0, 0.0, 0.0]], dt, 0.3, history=history)
        errs.append(abs(state.x[0] - exact_primary(cfg, state.t)))
    return np.array(errs)


@pytest.mark.parametrize("name,order,tol", [("velocity_verlet", 2, 0.1), ("symplectic_euler", 1, 0.15),
                                            ("rk4", 4, 0.3)])
def test_order_primary_system_alone(name, order, tol):
    errs = primary_errors(name, [2e-3, 1e-3])
    measured = math.log2(errs[0] / errs[1])
    assert abs(measured - order) < tol, (errs, measured)


def exact_start(state, scene, forces):
    """Gear history with the exact 3rd and 4th derivatives of x at the start (x = v = 0, u = a)."""
    h = gear_history_start(state, scene, forces)
    M, c, k = scene.primary_mass, scene.primary_damping, scene.primary_stiffness
    a, w = scene.amplitude, scene.drive_angular_frequency
    acc = k * a / M                                   # x'' = (k u - c(0 - 0))/M at t = 0
    jerk = -c * (acc + a * w * w) / M                 # d/dt: -c (x'' - u'') - k (x' - u') with u' = 0
    snap = (-c * jerk - k * (acc + a * w * w)) / M    # u''' = 0, u'' = -a w^2
    return h._replace(primary_acc=acc, primary_jerk=jerk, primary_snap=snap)


def test_gear_order_four_with_exact_start_and_start_up_error_of_classic_start():
    exact = primary_errors("gear", [1e-3, 5e-4], history=exact_start)
    assert abs(math.log2(exact[0] / exact[1]) - 4) < 0.4, exact
    # the classic start (zero 3rd and 4th derivatives, Allen & Tildesley) costs order:
    classic = primary_errors("gear", [1e-3, 5e-4])
    assert classic[1] > 3 * exact[1]
    assert math.log2(classic[0] / classic[1]) > 1.8


def elastic_impact(name, steps_per_contact, scale=1.0):
    """Particle on the floor from first touch at t = 0 at 1 m/s, alpha = 0: (restitution error,
    position error 0.5 t_c after the exact end of contact)."""
    cfg = saeki2005(per_cavity=1, amplitude=0.0, gravity=0.0, model="prescribed",
                    contacts=elastic_contacts(scale))
    r, m = cfg.particle.radius, cfg.particle.mass
    t_c = contact_time(m, cfg.contacts.particle_wall.stiffness, 1.0)
    dt = t_c / steps_per_contact
    state, _, _ = run(cfg, name, [[0.0, r, 0.0]], [[0.0, -1.0, 0.0]], dt, 1.5 * t_c)
    return abs(state.vel[0, 1] - 1.0), abs(state.pos[0, 1] - (r + (state.t - t_c)))


@pytest.mark.parametrize("name,e_order,y_order", [("velocity_verlet", 3.3, 1.9),
                                                  ("symplectic_euler", 3.3, 1.9),
                                                  ("gear", 4.3, 2.3), ("rk4", 4.5, 2.3)])
def test_order_undamped_hertz_impact(name, e_order, y_order):
    """Restitution 1 and contact time of an elastic Hertz impact: measured orders (the force's
    non-smooth start and end limit the position error of the higher-order methods to ~2.5)."""
    (e1, y1), (e2, y2) = elastic_impact(name, 40), elastic_impact(name, 80)
    assert math.log2(e1 / e2) > e_order, (e1, e2)
    assert math.log2(y1 / y2) > y_order, (y1, y2)
    assert e2 < 1e-5 and y2 < 2e-5 * 0.003   # at 80 steps per contact: e to 1e-5, y to 2e-5 r


# ---------------------------------------------------------------------------
# Energy, tiny dampers, batching
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
def test_energy_not_created_elastic_frictionless(name):
    """8 grains bouncing in a tall cavity at rest (alpha = 0, mu = 0, gravity on), 50 steps per
    contact, 0.05 s: the total energy of the final state (exact forces there) has not grown."""
    cfg = saeki2005(per_cavity=8, radius=0.012, height=0.1, amplitude=0.0, model="prescribed",
                    contacts=elastic_contacts(0.01), steps_per_contact=40)
    rng = np.random.default_rng(1)
    pos = np.array([[rng.uniform(-0.006, 0.006), 0.004 + 0.007 * k, rng.uniform(-0.006, 0.006)]
                    for k in range(8)])
    vel = rng.normal(0.0, 0.3, (8, 3))
    dt = cfg.time_step()
    state, scene, _ = run(cfg, name, pos, vel, dt, 0.05)
    scene0 = scene_from_configs([cfg], dt)
    st0 = State(0.0, pos, vel, np.zeros((8, 3)), np.zeros(1), np.zeros(1), np.zeros(8, np.int64),
                np.zeros(8, np.int64))
    nl = VerletList(2 * scene.r, 0.2 * scene.r, 1.0)
    e0 = total_energy(st0, scene0, compute_forces(st0, scene0, nl.build(st0.relative_positions(), st0.group)))[0]
    e1 = total_energy(state, scene, compute_forces(state, scene,
                                                   nl.build(state.relative_positions(), state.group)))[0]
    assert (e1 - e0) / e0 < 1e-3, (e0, e1)
    assert abs(e1 - e0) / e0 < 3e-3, (e0, e1)


@pytest.mark.parametrize("name", NAMES)
def test_tiny_damper_runs(name):
    cfg = small_config(per_cavity=12, duration=0.02).replace(**{"numerics.integrator": name})
    res = simulate(cfg, progress=False)
    assert res.complete and res.n_steps == round(0.02 / res.dt)
    assert np.all(np.isfinite(res.x)) and np.isfinite(res.rms_x)
    assert abs(res.ledger["relative_residual"]) < 0.05


@pytest.mark.parametrize("name", NAMES)
def test_batched_equals_alone(name):
    base = small_config(per_cavity=10, duration=0.01).replace(**{"numerics.integrator": name})
    cfgs = [base, base.replace(**{"excitation.frequency": 9.0, "numerics.seed": 1})]
    together = simulate_batch(cfgs, progress=False)
    for cfg, res in zip(cfgs, together):
        alone = simulate(cfg, progress=False)
        np.testing.assert_allclose(res.x, alone.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(res.energy, alone.energy, rtol=1e-12)


def test_gear_history_is_carried_in_the_state_and_restarts_when_missing():
    cfg = small_config(per_cavity=2)
    pos = [[0.0, 0.004, 0.0], [0.0061, 0.004, 0.0]]
    state, scene, forces = run(cfg, "gear", pos, np.zeros((2, 3)), 1e-5, 2e-4)
    h = state.integrator_state
    assert isinstance(h, GearHistory)
    assert h.acc.shape == (2, 3) and h.primary_acc.shape == (1,)
    assert state.replace(t=1.0).integrator_state is h      # State.replace keeps it
    # a State without history (e.g. rebuilt from a snapshot) restarts from the forces
    nl = VerletList(2 * scene.r, 0.2 * scene.r, 1.0)
    fresh = state.replace(integrator_state=None)
    a, _ = INTEGRATORS["gear"].step(fresh, INTEGRATORS["gear"].init(fresh, scene, nl), scene, nl)
    b, _ = INTEGRATORS["gear"].step(state, forces, scene, nl)
    assert isinstance(a.integrator_state, GearHistory)
    assert not np.array_equal(a.x, b.x)                   # the history is used


def test_prescribed_model_follows_support_exactly():
    cfg = small_config(per_cavity=2, model="prescribed")
    for name in NAMES:
        scene = scene_from_configs([cfg], 1e-5)
        u0, du0 = scene.support(0.0)
        state = State(0.0, np.array([[0.0, 0.004, 0.0], [0.0061, 0.004, 0.0]]), np.zeros((2, 3)),
                      np.zeros((2, 3)), u0.copy(), du0.copy(), np.zeros(2, np.int64), np.zeros(2, np.int64))
        integ = INTEGRATORS[name]
        nl = VerletList(2 * scene.r, 0.2 * scene.r, 1.0)
        forces = integ.init(state, scene, nl)
        for _ in range(7):
            state, forces = integ.step(state, forces, scene, nl)
        u, du = scene.support(state.t)
        np.testing.assert_allclose(state.x, u, rtol=0, atol=1e-15)
        np.testing.assert_allclose(state.v, du, rtol=0, atol=1e-15)


def test_velocity_verlet_is_second_order_with_a_heavily_damped_primary():
    """The primary system alone (one grain floating, no gravity) with its dashpot raised to
    a damping ratio of 0.3: against the exact solution (exact_primary), velocity Verlet is
    second order only if the dashpot c (x' - u') is evaluated at the predicted velocity
    (the half-step velocity alone makes the step first order: python -m tests.maintenance.mutants,
    mutant predictor-primary).
    With the paper's light damping (0.65 %) the first-order term is too small for
    test_order_primary_system_alone to see it."""
    base = saeki2005(per_cavity=1, frequency=5.0, gravity=0.0)
    p = base.primary
    cfg = base.replace(**{"primary.damping": 0.3 * 2.0 * math.sqrt(p.stiffness * p.mass)})
    errs = []
    for dt in (2e-3, 1e-3):
        state, _, _ = run(cfg, "velocity_verlet", [[0.0, 0.01, 0.0]], [[0.0, 0.0, 0.0]], dt, 0.3)
        errs.append(abs(state.x[0] - exact_primary(cfg, state.t)))
    assert abs(math.log2(errs[0] / errs[1]) - 2.0) < 0.15, errs


def test_velocity_verlet_is_second_order_for_a_damped_grain_resting_on_the_floor():
    """A grain (Table 1, alpha = 1, mu = 0, gravity) released at 1.5 times its static floor
    overlap (m g = K delta0^(3/2)) rocks on the floor, never leaving it (the potential
    (2/5) K delta^(5/2) - m g delta is below its value at delta = 0 there), so the Hertz
    force and the Tsuji damping stay smooth. Against an independent solve_ivp of
    m y'' = K d^(3/2) + alpha sqrt(m K) d^(1/4) (-y') - m g, d = r - y, velocity Verlet
    is second order only with the damping at the predicted velocity (first order at the
    half-step velocity: python -m tests.maintenance.mutants, mutant predictor-grains); the restitution of
    an impact cannot tell (its error falls as about dt^(5/4) either way, and at 50 steps
    per contact the two errors are of the same size, 1e-3 to 1e-2 of e)."""
    from scipy.integrate import solve_ivp

    from refdem.model.integrate import Observer, Stepping, advance
    contacts = table1_contact_model().scaled(alpha=1.0, friction=0.0)
    cfg = saeki2005(per_cavity=1, contacts=contacts, model="prescribed", amplitude=0.0)
    m, r, g = cfg.particle.mass, cfg.particle.radius, cfg.numerics.gravity
    K = contacts.particle_wall.stiffness
    c = 1.0 * math.sqrt(m * K)
    d0 = (m * g / K) ** (2.0 / 3.0)
    period = 2.0 * math.pi / math.sqrt(1.5 * K * math.sqrt(d0) / m)
    t_end = 0.75 * period

    def rhs(t, y):
        d = max(r - y[0], 0.0)
        return [y[1], (K * d ** 1.5 - c * d ** 0.25 * y[1]) / m - g]
    ref = solve_ivp(rhs, [0.0, t_end], [r - 1.5 * d0, 0.0], method="DOP853", rtol=1e-12,
                    atol=[1e-6 * d0 * 1e-6, 1e-12], dense_output=True)
    errs = []
    for n in (40, 80):
        dt = period / n
        scene = scene_from_configs([cfg], dt)
        state = State(0.0, np.array([[0.0, r - 1.5 * d0, 0.0]]), np.zeros((1, 3)),
                      np.zeros((1, 3)), np.zeros(1), np.zeros(1), np.zeros(1, np.int64),
                      np.zeros(1, np.int64))
        stepping = Stepping.start(state, scene, VerletList(2 * r, 0.2 * r, 1.0))
        ys = []
        advance(stepping, int(round(t_end / dt)),
                (Observer(1, lambda s: ys.append((s.state.t, s.state.pos[0, 1]))),))
        t, y = np.array(ys).T
        assert np.all(r - y > 0.0)                              # never left the floor
        errs.append(np.max(np.abs(y - ref.sol(t)[0])))
    assert abs(math.log2(errs[0] / errs[1]) - 2.0) < 0.3, errs
    assert errs[1] < 1e-2 * d0
