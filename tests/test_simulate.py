"""The coupled damper simulator: conservation laws, ledger, batching, guards, results."""

import numpy as np
import pytest

from refdem.model.contact import restitution_from_alpha
from refdem.model.neighbors import VerletList, brute_force_pairs
from refdem.model.params import Numerics
from refdem.run.simulate import SimulationError, SimulationResult, simulate, simulate_batch

from .simhelpers import manual_run, small_config, soft_contacts


@pytest.fixture(autouse=True)
def packing_cache(tmp_path_factory, monkeypatch):
    """One packing cache for the whole session, away from the home directory."""
    monkeypatch.setenv("REFDEM_CACHE", str(tmp_path_factory.getbasetemp() / "packings"))


def random_gas(n, rng, R=0.03, H=0.03, r=0.003):
    """n non-overlapping grains in a cavity, with random velocities and spins."""
    pos = []
    while len(pos) < n:
        p = np.array([rng.uniform(-1, 1) * (R - r), rng.uniform(r, H - r), rng.uniform(-1, 1) * (R - r)])
        if np.hypot(p[0], p[2]) < R - r and all(np.linalg.norm(p - q) > 2 * r for q in pos):
            pos.append(p)
    return np.array(pos), rng.normal(0, 0.3, (n, 3)), rng.normal(0, 30.0, (n, 3))


def test_momentum_exchange_conserves_total_momentum():
    """k = c = 0 and no gravity: primary + N_U x grains x-momentum is conserved by every impact."""
    cfg = small_config(per_cavity=25, gravity=0.0).replace(
        **{"primary.stiffness": 0.0, "primary.damping": 0.0})
    rng = np.random.default_rng(1)
    pos, vel, omega = random_gas(25, rng)
    N_U, M, m = cfg.cavities.count, cfg.primary.mass, cfg.particle.mass

    def momentum(state, forces):
        return M * state.v[0] + N_U * m * state.vel[:, 0].sum(), forces.n_contacts
    p0 = N_U * m * vel[:, 0].sum() + M * 0.05
    state, forces, ledger, rec, _ = manual_run(cfg, pos, vel, omega, v=0.05, steps=4000, record=momentum)
    p = np.array([r[0] for r in rec])
    contacts = np.array([r[1] for r in rec])
    assert contacts.sum() > 100                     # impacts happened, walls included
    assert abs(state.v[0] - 0.05) > 1e-4            # the primary's velocity was changed by them
    np.testing.assert_allclose(p, p0, rtol=0, atol=1e-12 * (abs(p0) + M * 0.05))


def test_energy_never_increases_without_excitation_and_the_ledger_closes():
    """No support motion: the total energy E (primary + N_U x grains) only decreases."""
    from refdem.model.energy import total_energy
    from refdem.model.scene import scene_from_configs
    cfg = small_config(per_cavity=25, amplitude=0.0)
    scene = scene_from_configs([cfg], cfg.time_step())
    rng = np.random.default_rng(3)
    pos, vel, omega = random_gas(25, rng)
    _, _, ledger, E, _ = manual_run(cfg, pos, vel, omega, steps=8000,
                                    record=lambda state, forces: total_energy(state, scene, forces)[0])
    E = np.array(E)
    # Measured: E falls to 0.552 of its start; its largest step up is 6.6e-16 of the energy
    # lost (round-off: it never increases), bound 1e-12; the ledger's relative residual 7.2e-4,
    # bound 2e-3; each dissipation channel takes 11 % (pair damping) to 38 % (wall friction)
    # of the loss, bound 5 %, and the channels with the primary's dashpot account for the
    # loss to 1.0007, i.e. to the residual.
    assert E[-1] < 0.9 * E[0]                      # energy was really dissipated
    assert np.max(np.diff(E)) < 1e-12 * (E[0] - E[-1])
    assert abs(ledger.relative_residual[0]) < 2e-3
    assert ledger.totals["support_work"][0] == 0.0
    channels = ("damping_pp", "damping_pw", "friction_pp", "friction_pw")
    for k in channels:
        assert ledger.totals[k][0] > 0.05 * (E[0] - E[-1]), k
    booked = sum(ledger.totals[k][0] for k in channels) + ledger.totals["dashpot"][0]
    assert booked == pytest.approx(E[0] - E[-1], rel=2e-3)


@pytest.mark.parametrize("no_attraction", [False, True])
def test_particle_dropped_on_the_floor_rebounds_with_the_map_restitution(no_attraction):
    """A grain (no gravity, no friction) hitting the floor at 0.5 m/s: e of the alpha -> e map."""
    contacts = soft_contacts(scale=1.0, no_attraction=no_attraction)
    contacts = contacts.with_(particle_wall=contacts.particle_wall.__class__(
        contacts.particle_wall.stiffness, 0.2, 0.0))
    cfg = small_config(per_cavity=1, contacts=contacts, gravity=0.0, model="prescribed", amplitude=0.0)
    pos = np.array([[0.0, 0.0035, 0.0]])
    vel = np.array([[0.0, -0.5, 0.0]])
    state, *_ = manual_run(cfg, pos, vel, steps=int(4e-3 / cfg.time_step()))
    assert state.vel[0, 1] > 0
    e = state.vel[0, 1] / 0.5
    # m_eff = m for a wall, so the Tsuji alpha is the restitution's alpha directly
    assert e == pytest.approx(restitution_from_alpha(0.2, no_attraction), rel=2e-3)
    np.testing.assert_allclose(state.vel[0, [0, 2]], 0.0, atol=1e-15)


def hex_cluster():
    """Ten grains in a tight cluster: seven in a hexagon on the floor, in a cavity just wide
    enough to hold them (every outer grain touches the side wall), and three resting in the
    hollows above: about 21 contacts, several per grain, loaded tangentially when shaken."""
    r = 0.003
    base = [[0.0, r, 0.0]] + [[2 * r * np.cos(k * np.pi / 3), r, 2 * r * np.sin(k * np.pi / 3)]
                              for k in range(6)]
    h = np.sqrt((2 * r) ** 2 - (2 * r / np.sqrt(3.0)) ** 2)
    top = [[(base[0][0] + base[1 + k][0] + base[1 + (k + 1) % 6][0]) / 3, r + h,
            (base[0][2] + base[1 + k][2] + base[1 + (k + 1) % 6][2]) / 3] for k in (0, 2, 4)]
    return np.array(base + top), 3 * r + 1e-5


def test_ledger_residual_is_second_order_with_and_without_friction():
    """docs/theory.md Sec. 6 and docs/simulator.md Sec. 9-10: the energy ledger's residual is
    second order in dt, with friction as without, at the default ramp factor 4; with the
    factor 2 that refdem used before 2026-12-24 grains of the cluster chatter (their friction
    flips sign every step, docs/theory.md "Friction chatter"), the ledger books friction the
    scheme did not dissipate, and the residual was about first order and thousands of times
    larger. A ten-grain cluster (hex_cluster) shaken from rest (prescribed, a = 2 mm, 10 Hz,
    0.01 s), soft contacts, from the same state at dt and dt/2; observed order
    log2(residual(dt)/residual(dt/2)).
    Measured here: 2.017 with mu = 0; with mu = 0.52, 2.080 at factor 4 (2.063 from dt/2 to
    dt/4) and 1.410 at factor 2 (1.368); residual with friction / without 0.78 at factor 4,
    3.7e3 at factor 2. Bands 1.8-2.2 and 0.8-1.6, which part second from first order."""
    pos, R = hex_cluster()
    a = 0.002
    residual = {}
    for mu, factor in ((0.0, 4.0), (0.52, 4.0), (0.52, 2.0)):
        cfg = small_config(per_cavity=len(pos), n_cavities=1, radius=R, amplitude=a,
                           frequency=10.0, model="prescribed",
                           contacts=soft_contacts(friction=mu, slip_ramp_factor=factor))
        residual[mu, factor] = []
        for k in (1, 2):
            dt = cfg.time_step() / k
            _, _, ledger, n_contacts, _ = manual_run(cfg, pos + [a, 0.0, 0.0], x=a, dt=dt,
                                                     steps=int(round(0.01 / dt)),
                                                     record=lambda s, f: f.n_contacts)
            assert np.mean(n_contacts) > 20                        # the cluster holds together
            residual[mu, factor].append(abs(ledger.residual[0]))
    order = {key: np.log2(r[0] / r[1]) for key, r in residual.items()}
    assert 1.8 < order[0.0, 4.0] < 2.2, order
    assert 1.8 < order[0.52, 4.0] < 2.2, order
    assert residual[0.52, 4.0][0] < 10 * residual[0.0, 4.0][0]
    assert 0.8 < order[0.52, 2.0] < 1.6, order
    assert residual[0.52, 2.0][0] > 100 * residual[0.0, 4.0][0]


def lone_grains_on_the_floor(y0, T, r, m, K, alpha, no_attraction, g):
    """Independent oracle (scipy solve_ivp, DOP853 at rtol 1e-11): grains each resting alone
    on the floor, started at rest at heights y0 (m): m y'' = -m g + K d^(3/2) + c d^(1/4) d'
    with d = r - y > 0, c = alpha sqrt(m K) (a wall contact's m_eff is m), the total clamped
    at 0 when ``no_attraction``. Returns (y, dy/dt) at T."""
    from scipy.integrate import solve_ivp
    c, n = alpha * np.sqrt(m * K), len(y0)

    def rhs(t, s):
        y, v = s[:n], s[n:]
        d = np.maximum(r - y, 0.0)
        f = np.where(r - y > 0.0, K * d ** 1.5 - c * d ** 0.25 * v, 0.0)
        if no_attraction:
            f = np.maximum(f, 0.0)
        return np.concatenate([v, f / m - g])
    sol = solve_ivp(rhs, [0.0, T], np.concatenate([y0, np.zeros(n)]), method="DOP853", rtol=1e-11,
                    atol=np.concatenate([np.full(n, 1e-16), np.full(n, 1e-13)]))
    return sol.y[:n, -1], sol.y[n:, -1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_resting_bed_stays_at_rest(seed):
    """Settled 40-grain beds (three seeds, each settled once per session into the packing
    cache), no excitation, 0.05 s. Each of these beds is one sparse layer: no two grains
    touch and none touches the side wall (asserted: measured largest radius 0.9958-0.9997 of
    R - r over seeds 0-5), so each grain rests alone on the level floor, and:

    - nothing pushes a grain sideways: x, z, the horizontal velocities and the spins stay
      exactly as they were (no drift, no chatter of friction: measured exactly 0);
    - vertically each grain relaxes from its settled height (the settling stops at 2 mm/s,
      so a grain is stored mid-bounce, up to 3.4 um from the static overlap (m g/K)^(2/3))
      as the damped Hertz oscillation of lone_grains_on_the_floor, integrated independently:
      heights and speeds agree to 5e-4 of the bed's largest initial offset a0 and of
      omega_0 a0 (omega_0 = sqrt(1.5 K delta_s^(1/2)/m)); measured 1.2e-4 and 1.1e-4 over
      seeds 0-5, velocity Verlet's phase error at about 250 steps per period.

    The former bound (every grain within 1 um and slower than 1e-4 m/s) held for seed 0
    only: seeds 2, 3 and 5 relax by 1.8, 2.0 and 3.2 um, their speeds reach 1.6 mm/s
    mid-run, and the few um are the settled beds' distance from the static overlap, not a
    drift."""
    from refdem.model.neighbors import brute_force_pairs
    cfg = small_config(per_cavity=40, amplitude=0.0, duration=0.05).replace(**{"numerics.seed": seed})
    res = simulate(cfg, progress=False, snapshot_times=[0.0, 0.05])
    first, last = res.snapshots
    r, m, g = cfg.particle.radius, cfg.particle.mass, cfg.numerics.gravity
    wall = cfg.contacts.particle_wall
    p0 = first["pos"]
    assert len(brute_force_pairs(p0, np.zeros(len(p0), np.int64), 2 * r)) == 0    # no pair touches
    assert np.all(np.hypot(p0[:, 0], p0[:, 2]) < cfg.cavities.radius - r)       # nor the side wall
    assert np.all(p0[:, 1] < r)                                                  # all on the floor
    np.testing.assert_array_equal(last["pos"][:, [0, 2]], p0[:, [0, 2]])
    np.testing.assert_array_equal(last["vel"][:, [0, 2]], 0.0)
    np.testing.assert_array_equal(last["omega"], 0.0)
    y, v = lone_grains_on_the_floor(p0[:, 1], last["t"] - first["t"], r, m, wall.stiffness,
                                    wall.alpha, cfg.contacts.no_attraction, g)
    delta_s = (m * g / wall.stiffness) ** (2 / 3)
    a0 = np.max(np.abs(p0[:, 1] - (r - delta_s)))
    omega_0 = np.sqrt(1.5 * wall.stiffness * np.sqrt(delta_s) / m)
    assert a0 > 5e-7                                    # the beds do relax (measured 0.75-3.4 um)
    np.testing.assert_allclose(last["pos"][:, 1], y, rtol=0, atol=5e-4 * a0)
    np.testing.assert_allclose(last["vel"][:, 1], v, rtol=0, atol=5e-4 * omega_0 * a0)
    assert abs(res.x).max() == 0.0 and res.ledger["support_work"] == 0.0


def test_batched_equals_one_at_a_time():
    base = small_config(per_cavity=30, duration=0.06)
    cfgs = [base.replace(**{"excitation.frequency": f}) for f in (7.5, 8.3, 9.1)]
    cfgs[2] = cfgs[2].replace(**{"numerics.seed": 4})
    together = simulate_batch(cfgs, progress=False)
    for cfg, res in zip(cfgs, together):
        alone = simulate(cfg, progress=False)
        np.testing.assert_allclose(res.x, alone.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(res.primary_force, alone.primary_force, rtol=1e-10, atol=1e-12)
        assert res.ledger["dissipated"] == pytest.approx(alone.ledger["dissipated"], rel=1e-10)
    assert not np.allclose(together[0].x, together[1].x)


def test_neighbour_list_finds_exactly_the_brute_force_contacts():
    """During a shaking run, the touching pairs among the candidates are the brute-force ones."""
    cfg = small_config(per_cavity=40, amplitude=0.004, frequency=15.0)
    rng = np.random.default_rng(5)
    pos, vel, omega = random_gas(40, rng)
    checks, n_contacts = [], []
    r = 0.003
    # the run's own list (skin 0.2 r, rebuilt when needed) is checked every 50 steps
    state, forces, ledger, _, scene = manual_run(cfg, pos, vel, omega, steps=1)
    from refdem.model.integrate import INTEGRATORS
    integ = INTEGRATORS["velocity_verlet"]
    nl = VerletList(2 * r, 0.2 * r, 1.0)
    forces = integ.init(state, scene, nl)
    for step in range(3000):
        state, forces = integ.step(state, forces, scene, nl)
        if step % 50 == 0:
            cand = nl.pairs
            d = state.pos[cand[:, 1]] - state.pos[cand[:, 0]]
            touching = cand[np.einsum("ij,ij->i", d, d) < (2 * r) ** 2]
            brute = brute_force_pairs(state.pos, state.group, 2 * r)
            checks.append(np.array_equal(touching, brute))
            n_contacts.append(len(brute))
    assert all(checks)
    assert sum(n_contacts) > 20 and nl.builds > 1      # contacts happened, the list was rebuilt


def grains_x_force_on_the_walls(result, cfg):
    """The x-force of a run's grains on their cavity walls at its final state, from Newton's
    third law and not from refdem's wall bookkeeping: pair forces cancel in pairs and
    gravity is along -y, so the walls' x-force on the grains is the sum of the grains'
    x-forces, and the grains push the walls with its opposite. Returns (that force, refdem's
    primary_force at the same state)."""
    from refdem.model.forces import compute_forces
    from refdem.model.scene import scene_from_configs
    state = result.final_state
    scene = scene_from_configs([cfg], result.dt)
    pairs = VerletList.for_scene(scene, 0.1).build(state.relative_positions(), state.group)
    f = compute_forces(state, scene, pairs)
    return -f.force[:, 0].sum(), f.primary_force[0]


def test_full_model_has_one_packing_per_cavity_and_reduced_multiplies():
    """Eq. (3): the reduced model's force on the primary is N_U = Cavities.count times the one
    simulated cavity's; Eq. (2): the full model's is the sum over its N_U cavities (multiplier
    1). Checked against the grains' own x-forces (grains_x_force_on_the_walls) at the end of a
    shaken run, with N_U taken from the configuration (3), and along the whole run through
    the impulse: the trapezoid of primary_force over every step is minus N_U (reduced) or 1
    (full) times the simulated grains' x-momentum gained (walls are the only x-forces;
    velocity Verlet's kick is that trapezoid). Measured (reduced, full): 0 and 6.7e-16 at the
    end state, 1.5e-14 and 1.1e-14 for the impulse; tolerances 1e-12. A multiplier of N_U + 1
    would be off by 33 % (reduced) and 100 % (full). The guards against a vacuous check:
    the walls' x-force at the end is 0.059 and 0.18 m g, the x-momenta gained 2.0e-5 and
    6.0e-5 kg m/s."""
    cfg = small_config(per_cavity=15, duration=0.02, n_cavities=3, record_every=1)
    N_U = cfg.cavities.count
    m = cfg.particle.mass
    full_cfg = cfg.replace(**{"numerics.model": "full"})
    full = simulate(full_cfg, progress=False, snapshot_times=[0.0])
    pos = full.snapshots[0]["pos"]
    assert pos.shape == (45, 3)
    assert not np.allclose(pos[:15], pos[15:30])     # each cavity its own packing
    red = simulate(cfg, progress=False, snapshot_times=[0.0])
    assert red.snapshots[0]["pos"].shape == (15, 3)
    for res, config, multiplier in ((red, cfg, N_U), (full, full_cfg, 1)):
        on_walls, primary_force = grains_x_force_on_the_walls(res, config)
        assert abs(on_walls) > 0.01 * m * 9.81               # the walls are pushed along x
        assert primary_force == pytest.approx(multiplier * on_walls, rel=1e-12)
        t, F = res.t, res.primary_force
        impulse = np.sum(0.5 * (F[1:] + F[:-1]) * np.diff(t))
        gained = m * (res.final_state.vel[:, 0].sum() - res.snapshots[0]["vel"][:, 0].sum())
        assert abs(gained) > 5e-6
        assert impulse == pytest.approx(-multiplier * gained, rel=1e-12)


def test_full_model_with_identical_cavities_equals_reduced_model():
    """Eq. (2) with N_U copies of one bed is Eq. (3): the paper's reduction is exact then."""
    from refdem.model.integrate import INTEGRATORS
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    cfg = small_config(per_cavity=20, amplitude=0.003, frequency=12.0, n_cavities=3)
    rng = np.random.default_rng(7)
    pos, vel, omega = random_gas(20, rng)
    red_state, *_ = manual_run(cfg, pos, vel, omega, steps=3000)
    full_cfg = cfg.replace(**{"numerics.model": "full"})
    dt = cfg.time_step()
    scene = scene_from_configs([full_cfg], dt)
    n = 20
    state = State(0.0, np.tile(pos, (3, 1)), np.tile(vel, (3, 1)), np.tile(omega, (3, 1)),
                  np.zeros(1), np.zeros(1), np.zeros(3 * n, np.int64), np.repeat(np.arange(3), n))
    integ = INTEGRATORS["velocity_verlet"]
    nl = VerletList(2 * scene.r, 0.2 * scene.r, 1.0)
    forces = integ.init(state, scene, nl)
    for _ in range(3000):
        state, forces = integ.step(state, forces, scene, nl)
    assert abs(red_state.x[0]) > 1e-4
    assert state.x[0] == pytest.approx(red_state.x[0], rel=1e-9)
    np.testing.assert_allclose(state.pos[:n], red_state.pos, rtol=0, atol=1e-12)


def test_prescribed_motion_reports_force_and_dissipated_power():
    """The force on the walls and the mean dissipated power against independent balances
    (every step recorded): the impulse of primary_force (trapezoid of the record) is minus the
    grains' x-momentum gained from rest (walls are the only x-forces; velocity Verlet's kick
    is that trapezoid, so it holds to round-off: measured 8.9e-13); mean_power equals the
    drive's work -int F du/dt dt (du/dt exact) minus the gain of the bed's energy over the same
    window, per unit time (measured 1.2e-4: the ledger's residual over the window)."""
    from refdem.model.scene import scene_from_configs
    cfg = small_config(per_cavity=30, amplitude=0.003, frequency=12.0, duration=0.1,
                       model="prescribed", record_every=1)
    res = simulate(cfg, progress=False, snapshot_times=[0.0])
    w = 2 * np.pi * 12.0
    t, F = res.t, res.primary_force
    np.testing.assert_allclose(res.x, 0.003 * np.cos(w * t), atol=1e-12)
    assert abs(res.ledger["relative_residual"]) < 1e-2
    mult = scene_from_configs([cfg], res.dt).multiplier[0]
    m = cfg.particle.mass
    p0 = mult * m * res.snapshots[0]["vel"][:, 0].sum()
    p1 = mult * m * res.final_state.vel[:, 0].sum()
    assert p0 == 0.0                                      # the bed starts at rest (cos phase)
    impulse = np.sum(0.5 * (F[1:] + F[:-1]) * np.diff(t))
    assert abs(p1) > 1e-4                                 # the walls did move the bed
    assert impulse == pytest.approx(-(p1 - p0), rel=1e-9)
    # mean power over the result's window (whole periods from steady_start, as steady_state)
    T = 1.0 / 12.0
    n_per = int(np.floor((t[-1] + res.dt - res.steady_start) / T + 1e-9))
    end = res.steady_start + n_per * T if n_per >= 1 else t[-1]
    i0, i1 = np.argmin(np.abs(t - res.steady_start)), np.argmin(np.abs(t - end))
    assert t[i1] - t[i0] > 0.4 * t[-1]
    p_in = -F * (-0.003 * w * np.sin(w * t))
    work = np.sum(0.5 * (p_in[i0 + 1:i1 + 1] + p_in[i0:i1]) * np.diff(t[i0:i1 + 1]))
    gained = res.energy[i1] - res.energy[i0]
    assert res.mean_power == pytest.approx((work - gained) / (t[i1] - t[i0]), rel=1e-3)


def linear_transient(M, c, k, a, w, t):
    """Closed form x(t) of M x'' + c (x' - u') + k (x - u) = 0, u = a cos(wt), from rest at
    x = 0: the steady response a Re(H e^(iwt)), H = (k + icw)/(k - M w^2 + icw), plus the free
    decay that meets x(0) = x'(0) = 0 (written here, not taken from refdem)."""
    H = (k + 1j * c * w) / (k - M * w * w + 1j * c * w)
    x0, v0 = a * H.real, -a * w * H.imag
    wn, zeta = np.sqrt(k / M), c / (2.0 * np.sqrt(k * M))
    wd = wn * np.sqrt(1.0 - zeta ** 2)
    A = -x0
    B = (-v0 + zeta * wn * A) / wd
    return (a * H * np.exp(1j * w * t)).real + np.exp(-zeta * wn * t) * (A * np.cos(wd * t)
                                                                        + B * np.sin(wd * t))


def test_shaken_ledger_closes_and_rms_is_plausible():
    cfg = small_config(per_cavity=30, duration=0.3)
    res = simulate(cfg, progress=False)
    # the ledger closes: measured relative residual 1.0e-8 and the largest residual of the
    # series 9.3e-8 of the support's work (bounds 1e-6); the grains dissipate 6.8 % of that
    # work (bound 2 %)
    assert abs(res.ledger["relative_residual"]) < 1e-6
    assert res.ledger["dissipated"] > 0.02 * res.ledger["support_work"]
    # the energy series and its residual
    assert res.energy.shape == res.t.shape
    assert np.max(np.abs(res.energy_residual)) < 1e-6 * res.ledger["support_work"]
    # rms of x against the closed-form transient of the linear primary system, alone and with
    # the 90 grains (lambda = 0.009) as a rigid added mass, over the same whole periods of the
    # window (here one, from steady_start). Measured: rms_x = 3.2262 mm, alone 3.2320 mm,
    # rigid 3.2192 mm: rms_x lies between them (1.8e-3 below alone, 2.2e-3 above rigid); an
    # undamped primary alone would give 3.3477 mm (+3.6 %), twice its dashpot 3.1227 (-3.4 %).
    # rms_relative 3.3728 mm against alone 3.3746 (-5.6e-4; undamped +3.7 %). The record
    # itself follows the primary alone to 0.97 % of its peak.
    M, c, k = cfg.primary.mass, cfg.primary.damping, cfg.primary.stiffness
    a, w = cfg.excitation.amplitude, 2 * np.pi * cfg.excitation.frequency
    T = 1.0 / cfg.excitation.frequency
    n_periods = int(np.floor((res.t[-1] - res.steady_start) / T + 1e-9))
    assert n_periods >= 1
    t = np.linspace(res.steady_start, res.steady_start + n_periods * T, 100001)

    def rms(mass, relative=False):
        x = linear_transient(mass, c, k, a, w, t) - (a * np.cos(w * t) if relative else 0.0)
        return np.sqrt(np.mean(x ** 2))
    alone, rigid = rms(M), rms(M + cfg.total_particles * cfg.particle.mass)
    assert rigid * (1 - 2e-3) < res.rms_x < alone * (1 + 2e-3), (res.rms_x, rigid, alone)
    assert res.rms_relative == pytest.approx(rms(M, relative=True), rel=3e-3)
    x_alone = linear_transient(M, c, k, a, w, res.t)
    assert np.max(np.abs(res.x - x_alone)) < 0.02 * np.max(np.abs(x_alone))
    # The largest overlap lies between a grain's static overlap on the floor, (m g/K_pw)^(2/3),
    # and the elastic peak of a wall impact (m_eff = m) at twice the primary's largest speed
    # (a grain at rest hit by a wall moving at V rebounds at 2V relative to it at most):
    # measured 0.0160 r between 0.0016 r and 0.0717 r. The impact speed reported for it is
    # the energy balance (1/2)(m/2) v^2 = (2/5) K delta^(5/2) on the stiffest contact, with
    # the side wall's K from Eq. (11) by the independent elliptic solution of test_hertz.py
    # (not refdem's inverse of its own formula): measured 0.15882 m/s, no difference at all;
    # tolerance 1e-11 (v goes as sqrt(K), and the elliptic solution gives Eq. (11)'s K to
    # 1.5e-12)
    from .test_hertz import reference_cylinder_stiffness
    m, r, R = cfg.particle.mass, cfg.particle.radius, cfg.cavities.radius
    k_pw = cfg.contacts.particle_wall.stiffness
    v_max = np.max(np.abs(np.diff(res.x) / np.diff(res.t)))
    static = (m * cfg.numerics.gravity / k_pw) ** (2 / 3) / r
    k_side = reference_cylinder_stiffness(r, R, 3.0 * k_pw / (4.0 * np.sqrt(r)))   # E* of Eq. (10)
    wall_peak = (1.25 * m * (2 * v_max) ** 2 / k_side) ** 0.4 / r
    assert static < res.max_overlap < wall_peak, (static, res.max_overlap, wall_peak)
    K = max(cfg.contacts.particle_particle.stiffness, k_pw, k_side)
    v = np.sqrt(4.0 * K * (res.max_overlap * r) ** 2.5 / (5.0 * 0.5 * m))
    assert res.impact_speed_estimate == pytest.approx(v, rel=1e-11)


def test_phase_option_shifts_the_support():
    cfg = small_config(per_cavity=5, duration=0.01, phase="sin")
    res = simulate(cfg, progress=False)
    np.testing.assert_allclose(res.u, 0.001 * np.sin(2 * np.pi * 8.3 * res.t), atol=1e-15)


def test_results_round_trip(tmp_path):
    cfg = small_config(per_cavity=10, duration=0.02)
    res = simulate(cfg, progress=False, snapshot_times=[0.01])
    path = res.save(tmp_path / "out.npz")
    back = SimulationResult.load(path)
    assert back.config == cfg
    np.testing.assert_array_equal(back.x, res.x)
    np.testing.assert_array_equal(back.snapshots[0]["pos"], res.snapshots[0]["pos"])
    assert back.ledger == res.ledger and back.rms_x == res.rms_x
    assert back.impact_speed_estimate == res.impact_speed_estimate


def test_overlap_guard_names_time_and_fix():
    """A 3 m/s impact on soft contacts overlaps > 5 % of r. With a step too coarse to resolve
    the impact that reaches 5 % (10 steps per contact) it is stopped with the dt that would
    resolve it; at the default rule the overlap is called physical (tests/test_hard_cases.py)."""
    from refdem.run.simulate import check_overlap
    cfg = small_config(per_cavity=1, gravity=0.0, model="prescribed", amplitude=0.0,
                       steps_per_contact=10.0)
    pos = np.array([[0.0, 0.0035, 0.0]])
    steps = []

    def guard(state, forces):
        steps.append(0)
        check_overlap(state, scene_box[0], forces, len(steps))
    from refdem.model.scene import scene_from_configs
    scene_box = [scene_from_configs([cfg], cfg.time_step())]
    with pytest.raises(SimulationError, match=r"overlap reached .* % of the particle radius .* "
                                              r"at t = .* s \(step \d+\).* use dt <= "):
        manual_run(cfg, pos, [[0.0, -3.0, 0.0]], steps=2000, record=guard)


def test_run_loop_stops_on_unresolved_impacts():
    cfg = small_config(per_cavity=20, amplitude=0.02, frequency=20.0, duration=0.2)
    cfg = cfg.replace(**{"numerics.dt": 8 * cfg.time_step()})
    with pytest.raises(SimulationError, match="dt"):
        simulate(cfg, progress=False)


@pytest.mark.parametrize("changes, match", [
    ({"cavities.radius": 0.003}, r"Cavities.radius = 0.003 is out of range: must be > the particle radius"),
    ({"cavities.height": 0.005}, r"Cavities.height = 0.005 is out of range"),
    ({"filling.per_cavity": 5000}, r"do not fit under the lid"),
    ({"primary.mass": -1.0}, r"PrimarySystem.mass = -1.0 is out of range: must be > 0"),
    ({"excitation.frequency": 0.0}, r"Excitation.frequency = 0.0"),
    ({"excitation.phase": "tan"}, r"Excitation.phase = 'tan' is not allowed"),
    ({"numerics.model": "half"}, r"Numerics.model = 'half' is not allowed"),
    ({"numerics.dt": -1e-6}, r"Numerics.dt = -1e-06 is out of range"),
    ({"cavities.count": 0}, r"Cavities.count = 0 is out of range"),
    ({"cavities.count": 2.5}, r"Cavities.count = 2.5 is not allowed: must be an integer"),
    ({"nosuch.field": 1}, r"no section 'nosuch'"),
    ({"numerics.nosuch": 1}, r"Numerics has no field 'nosuch'"),
])
def test_bad_configurations_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        small_config().replace(**changes)


def test_filling_needs_exactly_one_count():
    from refdem.model.params import Filling
    with pytest.raises(ValueError, match="exactly one of mass_ratio and per_cavity"):
        Filling(mass_ratio=0.1, per_cavity=10)
    with pytest.raises(ValueError, match="exactly one"):
        Filling()


def test_mass_ratio_rounding_rule():
    from refdem.model.presets import saeki2005
    cfg = saeki2005(n_cavities=5, mass_ratio=0.098)
    assert cfg.particles_per_cavity == 192 and cfg.total_particles == 960
    assert cfg.mass_ratio == pytest.approx(0.09795, abs=1e-5)
    assert saeki2005(n_cavities=3, mass_ratio=0.058).particles_per_cavity == 189


def test_batch_must_share_the_scene():
    a = small_config()
    b = a.replace(**{"contacts.particle_wall.friction": 0.1})
    with pytest.raises(ValueError, match="must share contacts"):
        simulate_batch([a, b], progress=False)


def test_numerics_defaults_are_valid():
    n = Numerics()
    assert n.model == "reduced" and n.integrator == "velocity_verlet"


def test_on_axis_and_coincident_particles_give_finite_forces():
    from refdem.model.forces import compute_forces
    from refdem.model.neighbors import VerletList
    from refdem.model.scene import scene_from_configs
    from refdem.model.state import State
    cfg = small_config(per_cavity=3)
    scene = scene_from_configs([cfg], cfg.time_step())
    pos = np.array([[0.0, 0.01, 0.0], [0.0, 0.01, 0.0], [0.0, 0.02, 0.0]])  # on the axis, two coincide
    state = State(0.0, pos, np.ones((3, 3)), np.ones((3, 3)), np.zeros(1), np.zeros(1),
                  np.zeros(3, np.int64), np.zeros(3, np.int64))
    pairs = VerletList(2 * scene.r, 0.2 * scene.r, 1.0).build(pos, state.group)
    f = compute_forces(state, scene, pairs)
    for arr in (f.force, f.torque, f.primary_force, f.power_damping_pp, f.power_friction_pp):
        assert np.all(np.isfinite(arr))
    # the coincident pair pushes apart along the fallback normal, equal and opposite
    np.testing.assert_allclose(f.force[0] + f.force[1], 2 * np.array([0, -scene.m * scene.gravity, 0]),
                               atol=1e-12)


def test_settled_bed_does_not_depend_on_the_integrator():
    # the packing cache key does not name the integrator, so settling must not use it
    from refdem.run.packing import settled_packing
    cfg = small_config(per_cavity=6)
    a = settled_packing(cfg, cache=False)
    b = settled_packing(cfg.replace(**{"numerics.integrator": "symplectic_euler"}), cache=False)
    np.testing.assert_array_equal(a, b)


def test_initial_state_is_taken_as_given_and_checked():
    from refdem.model.scene import scene_from_configs
    from refdem.run.simulate import initial_state
    cfg = small_config(per_cavity=6, duration=0.004, model="prescribed")
    dt = cfg.time_step()
    fresh = simulate(cfg, progress=False)
    # the bed moved onto the trajectory by simulate is a valid initial state: same run
    bed = initial_state([cfg], scene_from_configs([cfg], dt))
    u0 = cfg.excitation.amplitude      # cos phase: u(0) = a, du/dt(0) = 0
    on_track = bed.replace(x=np.array([u0]), pos=bed.pos + np.array([u0, 0.0, 0.0]))
    again = simulate(cfg, progress=False, initial=on_track)
    # x = u(t) in this model; the grains' force on the cavity tells the beds apart
    assert np.any(fresh.primary_force != 0.0)
    np.testing.assert_array_equal(again.primary_force, fresh.primary_force)
    # a bed not on the trajectory is refused, not shifted a second time
    with pytest.raises(ValueError, match="on their trajectory"):
        simulate(cfg, progress=False, initial=bed)
    with pytest.raises(ValueError, match="group indices"):
        simulate(cfg, progress=False, initial=on_track.replace(group=on_track.group + 1))


def test_overlap_guard_advice_uses_the_runs_steps_per_contact():
    # following the advice (impact_speed >= v with the run's own steps per contact) must give
    # a dt below the one the message asks for
    import re
    from refdem.run.simulate import check_overlap
    from refdem.model.scene import scene_from_configs
    cfg = small_config(per_cavity=1, gravity=0.0, model="prescribed", amplitude=0.0,
                       steps_per_contact=8.0)
    scene = scene_from_configs([cfg], cfg.time_step())
    steps = []

    def guard(state, forces):
        steps.append(0)
        check_overlap(state, scene, forces, len(steps))
    with pytest.raises(SimulationError) as info:
        manual_run(cfg, np.array([[0.0, 0.0035, 0.0]]), [[0.0, -3.0, 0.0]], steps=2000,
                   record=guard)
    msg = str(info.value)
    m = re.search(r"use dt <= ([0-9.e+-]+) s \(numerics.impact_speed >= ([0-9.e+-]+) with 8 steps", msg)
    assert m, msg
    dt_fix, v = float(m.group(1)), float(m.group(2))
    followed = cfg.replace(**{"numerics.impact_speed": v})
    assert followed.time_step() <= dt_fix * 1.01
