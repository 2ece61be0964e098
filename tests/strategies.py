"""Hypothesis strategies that draw physical states of the damper's contacts.

Every strategy draws named floats with a physical meaning (an overlap as a fraction of the
radius, a slip speed as a multiple of the friction ramp's speed, a restitution coefficient),
never an RNG seed, so that hypothesis reaches the edges of each law and a failing example
shrinks to a readable one: the counterexample is printed as, e.g.,
``Contact(r=0.003, m=0.0001346, K=1e7, alpha=0.077, overlap=3e-15 (1e-12 r), rate=-0.5, ...)``.

Ranges, each from the model's physics (paper Table 1, docs/theory.md):

- radius r: 0.5 mm to 10 mm (the paper's grains: 3 mm); density 500 to 8000 kg/m^3
  (Table 1: 1190, steel 7800), so m = (4/3) pi r^3 rho;
- Hertz constant K: 1e6 to 1e10 N/m^1.5 (Table 1: 1.0e7 pair, 1.3e7 wall; a 3 mm steel pair
  is about 6e9);
- overlap delta: from grazing, 1e-12 r, to large, 5 % r (the overlap guard's limit), drawn
  log-uniformly so that every decade is reached;
- normal speed d(delta)/dt: 0, or 1e-6 to 3 m/s either way (approaching or separating;
  the paper's impacts are below 1 m/s);
- tangential (slip) speed |v_t|: 0, or a multiple 1e-6 to 1e3 of the friction ramp's slip
  speed, with the ramp's own edge drawn exactly and within 1e-9 of it on both sides
  (the default fixed slip speed of these tests is 1e-3 m/s; ContactModel.slip_speed);
- damping: the Tsuji alpha 0 or 1e-4 to 20, i.e. across critical damping alpha = sqrt(5)
  into the overdamped branch of the clamped (no-attraction) map, or a restitution e;
- friction coefficient mu: 0, Table 1's 0.52, or 0.01 to 2;
- sticking: a tangential load below the Coulomb limit, phi mu f_n with phi = 0 or
  1e-6 <= phi < 1 (up to within 1e-6 of the limit).

No magnitude is drawn arbitrarily close to 0 (only 0 itself): a subnormal mu, alpha or phi
makes mu f_n or the load underflow and lose every digit, a rounding artefact (hypothesis
found it: |f_t| = mu f_n (1 + 8e-10) with mu = 1e-310), not a state of the model.

The model has no tangential spring (Eq. 5 is Coulomb sliding, regularised by a ramp: the
friction is a function of the slip speed only), so there is no accumulated tangential
displacement to draw: a sticking contact is a slip inside the ramp under a load below the
Coulomb limit (:func:`sticking_states`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from hypothesis import settings
from hypothesis import strategies as st

#: The fixed slip speed of the friction ramp the law tests use (m/s).
RAMP = 1e-3
SQRT5 = math.sqrt(5.0)
#: The overlap guard's limit: the largest overlap drawn, as a fraction of r.
LARGE_OVERLAP = 0.05
GRAZING_OVERLAP = 1e-12


def examples(fraction):
    """max_examples for an expensive test: ``fraction`` of the loaded profile's, at least 3."""
    return settings(max_examples=max(3, int(round(fraction * settings.default.max_examples))))


def log_uniform(lo, hi):
    """A float in [lo, hi] (both > 0) whose log10 is drawn: every decade equally, both ends drawn."""
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: min(max(10.0 ** e, lo), hi))


def signed(magnitude, zero=True):
    """A float of the given magnitude strategy with either sign, or exactly 0."""
    s = st.tuples(st.sampled_from((1.0, -1.0)), magnitude).map(lambda p: p[0] * p[1])
    return st.one_of(st.just(0.0), s) if zero else s


radii = log_uniform(5e-4, 1e-2)                 #: m
densities = st.floats(500.0, 8000.0)            #: kg/m^3
stiffnesses = log_uniform(1e6, 1e10)            #: N/m^1.5
overlap_fractions = log_uniform(GRAZING_OVERLAP, LARGE_OVERLAP)   #: delta/r
normal_speeds = signed(log_uniform(1e-6, 3.0))  #: m/s, > 0 approaching
#: Table 1's 0.52, frictionless 0, or 0.01 to 2 (no vanishing mu: mu f_n would underflow,
#: a rounding artefact hypothesis found with mu = 1e-310, not physics)
friction_coefficients = st.one_of(st.just(0.52), st.just(0.0), st.floats(0.01, 2.0))
#: |v_t| / slip speed: zero, far below, within 1e-9 below/at/above the ramp's edge, far above
slip_ratios = st.one_of(st.just(0.0), st.just(1.0), st.floats(1.0 - 1e-9, 1.0 + 1e-9),
                        log_uniform(1e-6, 1e3))
#: Tsuji alpha: 0 (elastic), underdamped, critical sqrt(5), overdamped up to 20
alphas = st.one_of(st.just(0.0), st.just(SQRT5), st.floats(1e-4, SQRT5), st.floats(SQRT5, 20.0))
restitutions = st.one_of(st.just(1.0), log_uniform(1e-6, 1.0), st.floats(0.5, 1.0))


def unit_vectors():
    """A unit vector from two angles (uniform on the sphere: cos theta and phi)."""
    return st.tuples(st.floats(-1.0, 1.0), st.floats(0.0, 2.0 * math.pi)).map(
        lambda a: np.array([math.sqrt(max(0.0, 1.0 - a[0] ** 2)) * math.cos(a[1]), a[0],
                            math.sqrt(max(0.0, 1.0 - a[0] ** 2)) * math.sin(a[1])]))


def tangent(normal, angle):
    """The unit vector at ``angle`` (rad) in the plane normal to ``normal``."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(normal[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = np.cross(normal, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    return math.cos(angle) * e1 + math.sin(angle) * e2


class Contact(NamedTuple):
    """One particle-particle contact of two equal grains, as its physical scalars.

    The pair's geometry (positions, velocities, spins) is built from them by
    :meth:`pair_arrays`, with the contact-point velocity v_c = rate n + v_t exactly as drawn
    (up to rounding) and the spins arbitrary.
    """

    r: float            #: grain radius (m)
    m: float            #: grain mass (kg)
    K: float            #: Hertz constant (N/m^1.5)
    alpha: float        #: Tsuji damping constant
    mu: float           #: friction coefficient
    overlap: float      #: delta (m), > 0
    rate: float         #: d(delta)/dt (m/s), > 0 approaching
    slip: float         #: |v_t| / RAMP
    normal: tuple       #: unit vector from i to j
    slip_angle: float   #: direction of v_t in the tangent plane (rad)
    centre: tuple       #: position of grain i (m), inside a cavity
    vel_i: tuple        #: velocity of grain i (m/s)
    omega_i: tuple      #: spin of grain i (rad/s)
    omega_j: tuple      #: spin of grain j (rad/s)

    def __repr__(self):
        return (f"Contact(r={self.r:.6g}, m={self.m:.6g}, K={self.K:.6g}, alpha={self.alpha:.6g}, "
                f"mu={self.mu:.6g}, overlap={self.overlap:.6g} ({self.overlap / self.r:.3g} r), "
                f"rate={self.rate:.6g}, |v_t|={self.slip:.10g} x {RAMP}, "
                f"normal={np.round(self.normal, 6).tolist()}, slip_angle={self.slip_angle:.6g}, "
                f"centre={list(self.centre)}, vel_i={list(self.vel_i)}, "
                f"omega_i={list(self.omega_i)}, omega_j={list(self.omega_j)})")

    @property
    def m_eff(self):
        return 0.5 * self.m

    @property
    def c_n(self):
        """Tsuji damping coefficient alpha sqrt(m_eff K) (reduced mass m/2, docs/theory.md)."""
        return self.alpha * math.sqrt(self.m_eff * self.K)

    @property
    def tangential_velocity(self):
        return self.slip * RAMP * tangent(np.asarray(self.normal), self.slip_angle)

    def pair_arrays(self):
        """(pos_i, pos_j, vel_i, vel_j, omega_i, omega_j), each (3,), realising the contact."""
        n = np.asarray(self.normal)
        pos_i = np.asarray(self.centre, float)
        pos_j = pos_i + (2.0 * self.r - self.overlap) * n
        w_i, w_j = np.asarray(self.omega_i, float), np.asarray(self.omega_j, float)
        v_c = self.rate * n + self.tangential_velocity
        vel_i = np.asarray(self.vel_i, float)
        # v_c = v_i - v_j + (r w_i + r w_j) x n  (refdem.model.geometry.pair_geometry)
        vel_j = vel_i + np.cross(self.r * (w_i + w_j), n) - v_c
        return pos_i, pos_j, vel_i, vel_j, w_i, w_j


def vec3(bound):
    return st.tuples(*(st.floats(-bound, bound),) * 3)


@st.composite
def contacts(draw, alpha=alphas, mu=friction_coefficients, overlap=overlap_fractions,
             rate=normal_speeds, slip=slip_ratios):
    """A :class:`Contact` of two equal grains of physical size, mass and stiffness."""
    r = draw(radii)
    m = 4.0 / 3.0 * math.pi * r ** 3 * draw(densities)
    return Contact(r=r, m=m, K=draw(stiffnesses), alpha=draw(alpha), mu=draw(mu),
                   overlap=draw(overlap) * r, rate=draw(rate), slip=draw(slip),
                   normal=tuple(draw(unit_vectors())), slip_angle=draw(st.floats(0.0, 2 * math.pi)),
                   centre=draw(vec3(0.05)), vel_i=draw(vec3(1.0)),
                   omega_i=draw(vec3(300.0)), omega_j=draw(vec3(300.0)))


class Batch(NamedTuple):
    """Several contacts with common material constants, as the (n, 3) arrays of the laws."""

    contacts: list
    pos_i: np.ndarray
    pos_j: np.ndarray
    vel_i: np.ndarray
    vel_j: np.ndarray
    omega_i: np.ndarray
    omega_j: np.ndarray

    @property
    def args(self):
        return self.pos_i, self.pos_j, self.vel_i, self.vel_j, self.omega_i, self.omega_j


def batches(max_size=4, **kw):
    """1 to ``max_size`` contacts with the first one's r, m, K, alpha and mu (one scene's)."""
    def build(cs):
        first = cs[0]
        cs = [c._replace(r=first.r, m=first.m, K=first.K, alpha=first.alpha, mu=first.mu,
                         overlap=c.overlap / c.r * first.r) for c in cs]
        arrays = [np.array(a) for a in zip(*(c.pair_arrays() for c in cs))]
        return Batch(cs, *arrays)
    return st.lists(contacts(**kw), min_size=1, max_size=max_size).map(build)


class Sticking(NamedTuple):
    """A contact under a tangential load below the Coulomb limit, phi mu f_n (0 <= phi < 1)."""

    f_n: float      #: normal force (N)
    mu: float       #: friction coefficient
    phi: float      #: tangential load / (mu f_n)
    m_t: float      #: tangential effective mass (kg)
    dt: float       #: time step (s)


@st.composite
def sticking_states(draw):
    """A grain of physical size pressed by f_n from its weight (grazing) up to a 5 % overlap,
    loaded tangentially at phi < 1 of Coulomb, stepped at a physical time step."""
    r = draw(radii)
    m = 4.0 / 3.0 * math.pi * r ** 3 * draw(densities)
    K = draw(stiffnesses)
    f_n = K * (draw(log_uniform(1e-9, LARGE_OVERLAP)) * r) ** 1.5
    mu = draw(st.one_of(st.just(0.52), st.floats(0.01, 2.0)))
    phi = draw(st.one_of(st.just(0.0), st.floats(1e-6, 1.0, exclude_max=True),
                         st.floats(1.0 - 1e-6, 1.0, exclude_max=True)))
    m_t = 2.0 / 7.0 * draw(st.sampled_from((0.5 * m, m)))   # pair (m/2) or wall (m) contact
    dt = draw(log_uniform(1e-8, 1e-5))
    return Sticking(f_n, mu, phi, m_t, dt)


class Bed(NamedTuple):
    """Grain centres of one or more cavities, for the neighbour search."""

    r: float
    skin: float
    pos: np.ndarray       #: (n, 3), m
    group: np.ndarray     #: (n,) cavity index

    def __repr__(self):
        return (f"Bed(r={self.r!r}, skin={self.skin!r}, group={self.group.tolist()},\n"
                f"    pos={self.pos.tolist()})")


@st.composite
def beds(draw, max_grains=120, max_groups=4):
    """Grains in cavities of radius R = 10 r and height 10 r: random centres (a gas, coincident
    centres allowed), and pairs placed at the edges of the search: touching at up to 5 % r,
    grazing (delta = 1e-12 r), just apart, and at the list's cutoff 2 r + skin within 1e-9 of
    it on both sides."""
    r = draw(st.sampled_from((0.003, 0.001, 0.005)))
    skin = draw(st.sampled_from((0.1, 0.2, 0.5))) * 2 * r
    groups = draw(st.integers(1, max_groups))
    n = draw(st.integers(0, max_grains))
    R, H = 10 * r, 10 * r
    coords = st.tuples(st.floats(-R, R), st.floats(0.0, H), st.floats(-R, R))
    pos = [np.array(draw(coords)) for _ in range(n)]
    group = [draw(st.integers(0, groups - 1)) for _ in range(n)]
    cutoff = 2 * r + skin
    distances = st.one_of(
        st.just(2 * r * (1 - 1e-12)), st.just(2 * r * (1 + 1e-12)),
        log_uniform(1e-12, LARGE_OVERLAP).map(lambda f: 2 * r - f * r),
        st.floats(2 * r, cutoff), st.floats(cutoff * (1 - 1e-9), cutoff * (1 + 1e-9)))
    for _ in range(draw(st.integers(0, 12)) if n else 0):
        i = draw(st.integers(0, len(pos) - 1))
        d = draw(distances)
        pos.append(pos[i] + d * draw(unit_vectors()))
        group.append(group[i])
    pos = np.array(pos, float).reshape(-1, 3)
    return Bed(r, skin, pos, np.array(group, np.int64))
