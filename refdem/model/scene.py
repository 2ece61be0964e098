"""The scene of a run: everything that does not change while it runs, as arrays.

Many independent systems (frequency points, seeds, the cavities of the full
model) run in one set of arrays (refdem.model.state.State): each particle
has a ``system`` and a ``group`` (its cavity; groups are numbered over all
systems). :class:`Scene` holds the parameters per system and per cavity and
the contact constants per contact kind (:class:`ContactKind`), computed once
from the configurations by :func:`scene_from_configs`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from refdem.model.contact.laws import ROLLING_SPHERE_MASS_FACTOR, damping_coefficient


class ContactKind(IntEnum):
    """The kinds of contact, and the index of each in the Scene's per-kind tables.

    PAIR: particle-particle (Eqs. 6, 9); FLAT_WALL: the floor or the lid of a
    cavity (Eqs. 7, 10); SIDE_WALL: the cylinder side (Eqs. 8, 11), whose
    stiffness depends on the cavity radius, so the side wall of group g
    (cavity g of the batch) has the table index SIDE_WALL + g
    (:func:`side_wall_kind`).
    """

    PAIR = 0
    FLAT_WALL = 1
    SIDE_WALL = 2


def side_wall_kind(group):
    """Table index of the side wall of cavity ``group`` (int or int array): SIDE_WALL + group."""
    return ContactKind.SIDE_WALL + np.asarray(group, np.int64)


@dataclass(frozen=True)
class Scene:
    """Constant data of a run. Shapes: S systems, G groups (cavities).

    Particles (all alike): radius r (m), mass m (kg), inertia I (kg m^2).
    Cavities: cavity_radius, lid_height (G,) in m; group_system (G,) the
    system of each cavity.
    Contacts: k_pp, c_pp, mu_pp, m_t_pp particle-particle; k_side, c_side (G,)
    the side wall of each cavity; k_flat, c_flat floor and lid; mu_pw,
    m_t_pw particle-wall. k in N/m^1.5, c = alpha sqrt(m K) in
    N s m^(-5/4), m_t the tangential effective mass (kg) of the implicit
    Coulomb slip speed. no_attraction, slip_speed (m/s or None) and
    slip_ramp_factor as in ContactModel.
    The same constants per contact kind, (2 + G,) each, indexed by
    :class:`ContactKind` (the side wall of cavity g at SIDE_WALL + g), which
    compute_forces gathers per contact: type_k, type_c, type_mu, type_m_t and
    type_r_j (the lever arm of the partner's torque), the tables of
    :func:`contact_tables`. scene_from_configs computes them; a Scene whose
    tables do not match its constants is refused (ValueError), and
    :meth:`replace` computes them again.
    Primary systems (S,): primary_mass, primary_damping, primary_stiffness;
    amplitude (m), drive_angular_frequency (the paper's omega of Eq. 2, rad/s;
    the grains' spin is State.omega), sin_phase (bool) of the support motion
    (or of the cavity itself when ``prescribed``); multiplier: factor on
    the grains' force on the primary (N_U in the reduced model, Eq. 3;
    1 in the full model, Eq. 2), also applied to the grains' energies in
    the ledger.
    dt (s), gravity (m/s^2, along -y).
    """

    r: float
    m: float
    inertia: float
    cavity_radius: np.ndarray
    lid_height: np.ndarray
    group_system: np.ndarray
    k_pp: float
    c_pp: float
    mu_pp: float
    m_t_pp: float
    k_side: np.ndarray
    c_side: np.ndarray
    k_flat: float
    c_flat: float
    mu_pw: float
    m_t_pw: float
    no_attraction: bool
    slip_speed: float | None
    slip_ramp_factor: float
    primary_mass: np.ndarray
    primary_damping: np.ndarray
    primary_stiffness: np.ndarray
    amplitude: np.ndarray
    drive_angular_frequency: np.ndarray
    sin_phase: np.ndarray
    multiplier: np.ndarray
    prescribed: bool
    dt: float
    gravity: float
    # The constants of the laws per contact kind, indexed by ContactKind (the side wall of
    # group g: SIDE_WALL + g), (2 + G,) each: contact_tables of the constants above.
    type_k: np.ndarray      #: Hertz constant (N/m^1.5): k_pp, k_flat, k_side
    type_c: np.ndarray      #: damping coefficient (N s m^-5/4): c_pp, c_flat, c_side
    type_mu: np.ndarray     #: friction coefficient: mu_pp, then mu_pw for every wall
    type_m_t: np.ndarray    #: tangential effective mass (kg): m_t_pp, then m_t_pw
    type_r_j: np.ndarray    #: lever arm of the partner's torque (m): r for a particle, 0 for a wall
    steps_per_contact: float = 50.0   # the time-step rule's (Numerics.steps_per_contact), for messages
    #: the last support(t) evaluated, [t, u, du] (a memo; not part of the scene's value)
    _support_memo: list = field(default_factory=list, init=False, repr=False, compare=False)

    def __post_init__(self):
        """ValueError unless the per-kind tables are those of the constants (contact_tables)."""
        for name, table in contact_tables(**self._table_sources()).items():
            if not np.array_equal(getattr(self, name), table):
                raise ValueError(f"Scene.{name} = {np.asarray(getattr(self, name)).tolist()} is not "
                                 f"allowed: it must be {table.tolist()}, the table of the scene's "
                                 "contact constants (contact_tables); change a Scene with Scene.replace")

    def _table_sources(self, **changes) -> dict:
        return {name: changes.get(name, getattr(self, name)) for name in TABLE_SOURCES}

    def replace(self, **changes) -> "Scene":
        """A copy with fields changed and the per-kind tables computed again from its constants
        (dataclasses.replace would keep the old tables: the copy refuses them, ValueError)."""
        return dataclasses.replace(self, **{**contact_tables(**self._table_sources(**changes)),
                                            **changes})

    @property
    def n_systems(self) -> int:
        return len(self.primary_mass)

    @property
    def n_groups(self) -> int:
        return len(self.cavity_radius)

    def support(self, t):
        """Support (or prescribed cavity) motion at time t: (u, du/dt), each (S,).

        The last result is memoised (``_support_memo``): the integrator, the
        ledger and the recorders all ask for the same t within a step.
        """
        memo = self._support_memo
        if memo and memo[0] == t:
            return memo[1], memo[2]
        phase = self.drive_angular_frequency * t
        cos, sin = np.cos(phase), np.sin(phase)
        u = self.amplitude * np.where(self.sin_phase, sin, cos)
        du = self.amplitude * self.drive_angular_frequency * np.where(self.sin_phase, cos, -sin)
        memo[:] = (t, u, du)
        return u, du

    def support_acceleration(self, t):
        """d^2u/dt^2 = -w^2 u (S,)."""
        u, _ = self.support(t)
        return -self.drive_angular_frequency ** 2 * u


#: The Scene's constants its per-kind tables are made of (contact_tables).
TABLE_SOURCES = ("r", "k_pp", "c_pp", "mu_pp", "m_t_pp", "k_flat", "c_flat", "mu_pw", "m_t_pw",
                 "k_side", "c_side")


def contact_tables(*, r, k_pp, c_pp, mu_pp, m_t_pp, k_flat, c_flat, mu_pw, m_t_pw, k_side, c_side):
    """The constants of the laws per contact kind, indexed by :class:`ContactKind`.

    Particle-particle constants k_pp (N/m^1.5), c_pp (N s m^-5/4), mu_pp,
    m_t_pp (kg); the flat walls' k_flat, c_flat; the side walls' k_side,
    c_side (G,), one per cavity; every wall's mu_pw, m_t_pw; r (m). Returns
    {"type_k", "type_c", "type_mu", "type_m_t", "type_r_j"}, each (2 + G,):
    PAIR, FLAT_WALL, then SIDE_WALL + g for cavity g; type_r_j is the lever
    arm of the partner's torque (Eq. 13), r for a particle and 0 for a wall.
    """
    G = len(k_side)
    return {
        "type_k": np.concatenate([[k_pp, k_flat], k_side]),
        "type_c": np.concatenate([[c_pp, c_flat], c_side]),
        "type_mu": np.array([mu_pp] + [mu_pw] * (G + 1)),
        "type_m_t": np.array([m_t_pp] + [m_t_pw] * (G + 1)),
        "type_r_j": np.array([r] + [0.0] * (G + 1)),
    }


#: What the configurations of one batch (one set of arrays) must share, as
#: (name, value of a DamperConfig). The first four make the Scene's shared
#: constants (SCENE_FIELDS); the others the run loop's. The one definition
#: serves scene_from_configs, refdem.run.simulate.simulate_batch and the sweep's
#: batching (refdem.run.sweep.scene_key).
BATCH_FIELDS = (
    ("particle", lambda c: c.particle),
    ("contacts", lambda c: c.contacts),
    ("numerics.model", lambda c: c.numerics.model),
    ("numerics.gravity", lambda c: c.numerics.gravity),
    ("time step", lambda c: c.time_step()),
    ("numerics.integrator", lambda c: c.numerics.integrator),
    ("numerics.skin", lambda c: c.numerics.skin),
    ("numerics.record_every", lambda c: c.numerics.record_every),
    ("numerics.duration", lambda c: c.numerics.duration),
    ("numerics.max_duration", lambda c: c.numerics.max_time),
)
SCENE_FIELDS = BATCH_FIELDS[:4]


def check_same_batch(configs, fields=BATCH_FIELDS):
    """Raise ValueError naming the first of ``fields`` on which the configurations differ."""
    first = configs[0]
    for name, value in fields:
        ref = value(first)
        for c in configs[1:]:
            if value(c) != ref:
                raise ValueError(f"configs of one batch must share {name}; got {value(c)!r} "
                                 f"and {ref!r}")


def scene_from_configs(configs, dt: float) -> Scene:
    """Build the Scene of a batch of DamperConfigs that share particle, contacts and model.

    One group per system in the reduced and prescribed models; N_U groups
    per system in the full model. The configurations must agree on
    :data:`SCENE_FIELDS` (ValueError naming the field otherwise).
    """
    first = configs[0]
    check_same_batch(configs, SCENE_FIELDS)
    p = first.particle
    cm = first.contacts
    model = first.numerics.model
    m = p.mass
    m_pp, m_pw = cm.damping_masses(p)
    groups_per_system = [c.cavities.count if model == "full" else 1 for c in configs]
    group_system = np.repeat(np.arange(len(configs)), groups_per_system)
    cavity_radius = np.repeat([c.cavities.radius for c in configs], groups_per_system).astype(float)
    lid_height = np.repeat([c.cavities.height for c in configs], groups_per_system).astype(float)
    k_side = np.array([cm.wall_stiffness(p, R) for R in cavity_radius])
    k_flat = cm.particle_wall.stiffness
    arr = lambda f: np.array([f(c) for c in configs], dtype=float)  # noqa: E731
    contact = dict(
        r=p.radius,
        k_pp=cm.particle_particle.stiffness,
        c_pp=float(damping_coefficient(cm.particle_particle.alpha, m_pp, cm.particle_particle.stiffness)),
        mu_pp=cm.particle_particle.friction,
        m_t_pp=ROLLING_SPHERE_MASS_FACTOR * 0.5 * m,
        k_side=k_side,
        c_side=damping_coefficient(cm.particle_wall.alpha, m_pw, k_side),
        k_flat=k_flat,
        c_flat=float(damping_coefficient(cm.particle_wall.alpha, m_pw, k_flat)),
        mu_pw=cm.particle_wall.friction,
        m_t_pw=ROLLING_SPHERE_MASS_FACTOR * m)
    return Scene(
        **contact, **contact_tables(**contact), m=m, inertia=p.moment_of_inertia,
        cavity_radius=cavity_radius, lid_height=lid_height, group_system=group_system,
        no_attraction=cm.no_attraction, slip_speed=cm.slip_speed,
        slip_ramp_factor=cm.slip_ramp_factor,
        primary_mass=arr(lambda c: c.primary.mass),
        primary_damping=arr(lambda c: c.primary.damping),
        primary_stiffness=arr(lambda c: c.primary.stiffness),
        amplitude=arr(lambda c: c.excitation.amplitude),
        drive_angular_frequency=arr(lambda c: c.excitation.angular_frequency),
        sin_phase=np.array([c.excitation.phase == "sin" for c in configs]),
        multiplier=arr(lambda c: c.cavities.count if model == "reduced" else 1),
        prescribed=(model == "prescribed"),
        dt=float(dt), gravity=first.numerics.gravity,
        steps_per_contact=first.numerics.steps_per_contact,
    )
