"""Memory a run will need, and the machine's: refuse before computing what cannot fit.

A long run's memory is its records: refdem.run.observers.Recorder keeps t and
six series per system, (6 S + 1) x R float64 with R = n_steps // record_every
+ 1 records (n_steps = round(duration / dt)), allocated at the start. At the
end refdem.run.simulate._results copies each system's records
(Recorder.system: t and the six series) while the Recorder's arrays are still
alive; its SimulationResult keeps six of them (t, x, u, the force, E and the
residual: 6 R per system), the seventh (the dissipated energy) and
refdem.run.analysis.steady_state's temporaries (period_rms's bin indices and
squares, window_rms's x - u, steady_state's selections) live only while
that system is analysed, about ANALYSIS_TEMPORARIES records in all. So a
batch of S systems peaks at about::

    8 bytes x R x (6 S + 1 + 6 S + ANALYSIS_TEMPORARIES)

plus the particles (PARTICLE_BYTES per grain: the State, the forces, the
integrator's temporaries, the neighbour list and the contact arrays of one
force evaluation; measured in tests/test_faults_cache.py) and the snapshots
(refdem.run.observers.Snapshots: positions, velocities and spins of every
grain, 9 float64, at every requested time within the run). A sweep keeps
every finished point's result (6 R float64 and its snapshots) besides the
batches running.

:func:`check_memory` refuses a need above MEMORY_FRACTION of the memory
available (:func:`available_memory`) with a ValueError naming the numbers and
the remedy, before any settling: ``--duration 1e9`` or a sweep of a million
points then stop at once with one line instead of a MemoryError after the
settling.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Float64 temporaries (in records of one system) at the end of a run: the dissipated
#: energy's copy and the analysis's arrays.
ANALYSIS_TEMPORARIES = 7
#: Bytes per grain of the state, forces and one step's temporaries: twice the 2 kB per
#: grain measured (tracemalloc) on an 80-grain batch, for the denser contact networks
#: of larger beds (a few dozen (n, 3) and (P, 3) float64 arrays).
PARTICLE_BYTES = 4096
#: Bytes per grain and snapshot: pos, vel and omega (3 x 3 float64).
SNAPSHOT_BYTES = 72
#: The share of the available memory a run may plan to use.
MEMORY_FRACTION = 0.8
GIB = 2.0 ** 30
_CGROUP = Path("/sys/fs/cgroup")


def available_memory() -> int | None:
    """Bytes of memory available to this process now, or None if unknown.

    MemAvailable of /proc/meminfo (Linux: free memory plus what the kernel can
    reclaim), else os.sysconf's available physical pages times the page size;
    the smaller of that and the room left under a cgroup v2 limit
    (memory.max - memory.current, a container's limit), when there is one.
    """
    avail = None
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (AttributeError, ValueError, OSError):
            avail = None
    try:
        limit = (_CGROUP / "memory.max").read_text().strip()
        if limit != "max":
            room = int(limit) - int((_CGROUP / "memory.current").read_text())
            avail = room if avail is None else min(avail, room)
    except (OSError, ValueError):
        pass
    return None if avail is None or avail < 0 else int(avail)


def _n_particles(config) -> int:
    """Grains of one system in the run (refdem.run.simulate.initial_state: every cavity
    in the full model, one in the reduced and prescribed models)."""
    groups = config.cavities.count if config.numerics.model == "full" else 1
    return groups * config.particles_per_cavity


def _records(config, dt) -> int:
    """Records of one system: n_steps // record_every + 1 (refdem.run.observers.Recorder)."""
    n_steps = int(round(config.numerics.max_time / dt))
    return n_steps // config.numerics.record_every + 1


def _snapshots(config, dt, snapshot_times) -> int:
    """Snapshots taken: the requested times within the run (t <= duration + dt/2)."""
    end = config.numerics.max_time + 0.5 * dt
    return sum(1 for t in snapshot_times if float(t) <= end)


def result_memory(config, snapshot_times=(), dt=None) -> int:
    """Bytes one finished SimulationResult keeps: t and five series (6 x records float64)
    and its snapshots (SNAPSHOT_BYTES per grain and snapshot). ``dt`` (s) defaults to
    config.time_step()."""
    dt = config.time_step() if dt is None else dt
    return int(8 * 6 * _records(config, dt)
               + SNAPSHOT_BYTES * _n_particles(config) * _snapshots(config, dt, snapshot_times))


def run_memory(configs, snapshot_times=()) -> int:
    """Peak bytes of refdem.run.simulate.simulate_batch(configs, snapshot_times=...):
    the Recorder's (6 S + 1) x R float64, the results' copies (6 R per system) and the
    analysis's temporaries, the particles (PARTICLE_BYTES per grain) and the snapshots
    (module docstring). The batch's dt is configs[0].time_step(), as simulate_batch's."""
    configs = list(configs)
    if not configs:
        return 0
    dt = configs[0].time_step()
    S = len(configs)
    R = _records(configs[0], dt)          # one duration and record_every per batch
    n = sum(_n_particles(c) for c in configs)
    records = 8 * R * (6 * S + 1 + ANALYSIS_TEMPORARIES)
    return int(records + sum(result_memory(c, snapshot_times, dt) for c in configs)
               + PARTICLE_BYTES * n)


def sweep_memory(batches, snapshot_times=(), concurrent=1) -> int:
    """Peak bytes of a sweep run in ``batches`` (lists of configurations, as
    simulate_batch gets them): every point's finished result (kept by the sweep), plus
    ``concurrent`` of the largest batches running at once (workers on this machine)."""
    batches = [list(b) for b in batches]
    if not batches:
        return 0
    kept = sum(result_memory(c, snapshot_times) for b in batches for c in b)
    running = sorted((run_memory(b, snapshot_times) for b in batches), reverse=True)
    return int(kept + sum(running[:max(1, int(concurrent))]))


def check_memory(nbytes, what="the run", available=None) -> int:
    """Refuse a need of ``nbytes`` above MEMORY_FRACTION of the available memory.

    ``what`` names the need in the message (e.g. "the run", "the sweep's 400 points");
    ``available`` (bytes) defaults to :func:`available_memory` (unknown: no check).
    Raises a ValueError with one line: the need and the available memory in GiB, and
    the remedy (a shorter numerics.duration, a larger numerics.record_every, fewer
    points or snapshots). Returns ``nbytes``.
    """
    available = available_memory() if available is None else available
    if available is None or nbytes <= MEMORY_FRACTION * available:
        return int(nbytes)
    raise ValueError(
        f"{what} needs about {nbytes / GIB:.3g} GiB of memory (records, particles, snapshots), "
        f"more than "
        f"{100 * MEMORY_FRACTION:g} % of the {available / GIB:.3g} GiB available on this machine: "
        "use a shorter numerics.duration or a larger numerics.record_every (records are kept "
        "every record_every steps), or fewer points or snapshots")
