"""Planning a sweep (refdem.run.sweep): its points, their names, their batches, their seeds.

:func:`expand` makes the cartesian product of the values swept (each a DamperConfig
field, dotted or by a short name of SHORTCUTS); :func:`seed_points` the runs of each
point at several packing seeds; :func:`point_id` names a point's stored result (a hash
of its configuration and of the simulator's code); :func:`plan_batches` groups the
points that share a scene (:func:`scene_key`) into batches of at most MAX_BATCH
systems, one set of arrays each (refdem.run.simulate.simulate_batch), and
:func:`plan_sweep_batches` spreads them over the workers. :func:`_check_points` makes
simulate_batch's checks of every point before anything runs.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import asdict, is_dataclass

from refdem.model.params import DamperConfig
from refdem.model.scene import BATCH_FIELDS
from refdem.run.backend import backend_code_hash, backend_label
from refdem.run.checkpoint import simulator_code_hash


#: Short names accepted by sweep() for the fields most often swept.
SHORTCUTS = {
    "frequency": "excitation.frequency", "frequencies": "excitation.frequency",
    "amplitude": "excitation.amplitude", "phase": "excitation.phase",
    "radius": "cavities.radius", "height": "cavities.height",
    "n_cavities": "cavities.count", "cavities": "cavities.count",
    "mass_ratio": "filling.mass_ratio", "per_cavity": "filling.per_cavity",
    "seed": "numerics.seed", "model": "numerics.model", "duration": "numerics.duration",
}


#: Default largest number of systems integrated in one batch.
MAX_BATCH = 20


#: Batches per worker planned for a sweep whose points run until steady
#: (numerics.duration "auto"): their run times differ by up to the ratio of the longest
#: allowed duration to the shortest steady one (a resonance point runs 30-40 s, a point
#: off resonance 4-6 s), and a batch lasts as long as its slowest system, so one batch
#: per worker leaves a core idle once the fast batch ends (Fig. 12 re-run: 109 CPU-min
#: in 100 min wall on 2 cores). Smaller batches cost nothing in the results (a point's
#: result does not depend on its batch, bit for bit) and little in speed.
AUTO_BATCHES_PER_WORKER = 3


def _field_name(name: str) -> str:
    return SHORTCUTS.get(name, name)


def _as_list(value):
    if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
        return [value]
    return list(value)


def expand(config: DamperConfig, frequencies=None, **overrides):
    """The sweep's points: a list of (changes dict, DamperConfig), cartesian product.

    The frequency varies fastest. Every configuration is validated here,
    before anything runs.
    """
    axes = [(_field_name(k), _as_list(v)) for k, v in overrides.items()]
    if frequencies is not None:
        axes.append(("excitation.frequency", [float(f) for f in _as_list(frequencies)]))
    names = [a[0] for a in axes]
    if len(set(names)) != len(names):
        raise ValueError(f"a field is swept twice: {names}")
    for name, values in axes:
        seen = []
        for v in values:
            if any(v == w and type(v) is type(w) for w in seen):
                raise ValueError(f"sweep {name}: the value {v!r} is given twice ({values!r}); "
                                 "give each value once (identical points would run twice)")
            seen.append(v)
    points = []
    for values in itertools.product(*(a[1] for a in axes)):
        changes = dict(zip(names, values))
        points.append((changes, config.replace(**changes) if changes else config))
    if not points:
        raise ValueError("the sweep has no point")
    return points


def scene_key(config: DamperConfig) -> str:
    """Points with equal keys can share one batch: the values of refdem.model.scene.BATCH_FIELDS
    (particle, contacts, model, gravity, time step, integrator, skin, record_every,
    duration), the same rule simulate_batch enforces."""
    def plain(v):
        return v.to_dict() if hasattr(v, "to_dict") else asdict(v) if is_dataclass(v) else v
    return json.dumps({name: plain(value(config)) for name, value in BATCH_FIELDS},
                      sort_keys=True, default=str)


def point_id(config: DamperConfig, backend=None) -> str:
    """Hash of the whole configuration and of the simulator's code: the name of the
    point's checkpoint file (a changed simulator never reuses old checkpoints)."""
    data = {"config": config.to_dict(), "code": simulator_code_hash()}
    if backend is not None:   # another backend's point is another file (the reference's ids unchanged)
        data.update(backend=backend_label(backend), backend_code=backend_code_hash(backend))
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:20]


def plan_batches(configs, max_batch=MAX_BATCH, min_batches=1):
    """Group point indices by scene, then split into batches of at most max_batch.

    With ``min_batches`` > 1 (parallel workers), large groups are split
    further so that at least that many batches exist when possible.
    """
    groups: dict[str, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(scene_key(c), []).append(i)
    batches = []
    n_points = len(configs)
    target = max(1, min(max_batch, math.ceil(n_points / max(min_batches, 1))))
    for idx in groups.values():
        for k in range(0, len(idx), target):
            batches.append(idx[k:k + target])
    return batches


def plan_sweep_batches(configs, max_batch=MAX_BATCH, workers=0):
    """The batches a sweep runs: :func:`plan_batches` with at least one batch per worker,
    or AUTO_BATCHES_PER_WORKER per worker when a point runs until steady; workers 0: the
    sweep runs in this process (as few batches as max_batch allows)."""
    if workers <= 0:
        return plan_batches(configs, max_batch, 1)
    per_worker = AUTO_BATCHES_PER_WORKER if any(c.numerics.auto for c in configs) else 1
    return plan_batches(configs, max_batch, workers * per_worker)


def seed_points(points, seeds):
    """The runs of ``points`` [(changes, DamperConfig)] with ``seeds`` seeds each: (runs,
    point_of). Point after point, run j is point point_of[j] at numerics.seed = its seed
    + j % seeds, with "numerics.seed" in its changes; with seeds = 1 the points
    themselves (their changes untouched)."""
    if seeds == 1:
        return list(points), list(range(len(points)))
    runs, point_of = [], []
    for k, (changes, config) in enumerate(points):
        for offset in range(seeds):
            seed = config.numerics.seed + offset
            runs.append(({**changes, "numerics.seed": seed},
                         config.replace(**{"numerics.seed": seed})))
            point_of.append(k)
    return runs, point_of


def _swept_seeds(points):
    """The numerics.seed values of the first group of points that differ in nothing else
    (sorted), or None when no two points do."""
    groups: dict[str, set] = {}
    for _, config in points:
        rest = json.dumps(config.replace(**{"numerics.seed": 0}).to_dict(), sort_keys=True,
                          default=str)
        groups.setdefault(rest, set()).add(config.numerics.seed)
    for values in groups.values():
        if len(values) > 1:
            return sorted(values)
    return None


def _check_points(configs, changes, todo, force_dt=False, name_of=lambda i: i):
    """The checks simulate_batch makes before settling, for every point to run, so that a
    bad point is refused before any runs: a ValueError naming the point (``name_of(i)``)
    and its changes."""
    from refdem.run.analysis import check_window
    from refdem.run.packing import SETTLE_MAX_TIME
    for i in todo:
        cfg = configs[i]
        try:
            cfg.check_step_count(SETTLE_MAX_TIME)
            cfg.check_time_step(force=force_dt)
            check_window(cfg)
        except ValueError as exc:
            what = ", ".join(f"{k}={v}" for k, v in changes[i].items())
            raise type(exc)(f"sweep point {name_of(i)} ({what}): {exc}") from None


def _describe(changes: dict) -> str:
    """A point's changes as ``name=value, ...`` (or "the base configuration")."""
    return ", ".join(f"{k}={v}" for k, v in changes.items()) or "the base configuration"
