"""Steady state and rms of the primary system's response.

The paper reports "the rms value of the primary system amplitude" after the
transient has decayed. refdem decides when the transient is over from the
run itself and attaches a statistical uncertainty to the rms:

* :func:`period_rms` - the rms of x over each whole excitation period;
* :func:`envelope_steady_start` - the envelope rule: the transient is over at
  the first period from which the per-period rms stays within ``tolerance``
  (relative) of the mean of the periods that follow, for the rest of the
  run; the first ``min_periods`` periods are always discarded;
* :func:`steady_rms` - the rms over the steady window, and its standard
  error from ``n_blocks`` consecutive blocks of whole periods (the
  block-to-block scatter over sqrt(n_blocks)); a granular bed's response
  fluctuates from period to period, so this is the honest error bar of a
  single run.

Linear reference curves: :func:`sdof_rms` is the steady rms of the primary
system alone (or with the grains as a rigid added mass).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from refdem.model._validate import check_int, check_range


def period_rms(t, x, period, t0=0.0):
    """Rms of x over each whole period [t0 + k P, t0 + (k+1) P), k >= 0, within the record.

    A period is whole when the samples reach back to its start and on to its end, each
    within one sampling interval: a record that starts (or ends) inside a period leaves
    that period out instead of counting its part as a period. t (T,) times (s,
    increasing, uniformly sampled), x (T,) values. Returns (starts (K,), rms (K,)).
    """
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    period = check_range("period", period, 0.0, lo_open=True, unit="s")
    k = np.floor((t - t0) / period + 1e-9).astype(np.int64)
    valid = k >= 0
    # a period is whole when the samples reach its end, less one sampling interval
    step = t[1] - t[0] if len(t) > 1 else 0.0
    n_full = int(np.floor((t[-1] + step - t0) / period + 1e-9)) if len(t) else 0
    first = int(np.ceil((t[0] - step - t0) / period - 1e-9)) if len(t) else 0
    valid &= (k < n_full) & (k >= first)
    if n_full <= 0 or not np.any(valid):
        return np.zeros(0), np.zeros(0)
    sums = np.bincount(k[valid], weights=x[valid] ** 2, minlength=n_full)
    counts = np.bincount(k[valid], minlength=n_full)
    ok = counts > 0
    rms = np.sqrt(sums[ok] / counts[ok])
    return t0 + period * np.flatnonzero(ok), rms


def envelope_steady_start(t, x, period, tolerance=0.05, min_periods=2):
    """Start (s) of the steady state by the envelope rule (module docstring).

    Returns the start time, or NaN if the run never settles by the rule
    (the last three periods always count as settled when they agree).
    """
    tolerance = check_range("tolerance", tolerance, 0.0, lo_open=True)
    min_periods = check_int("min_periods", min_periods, 0)
    starts, rms = period_rms(t, x, period)
    K = len(rms)
    if K < min_periods + 3:
        return float("nan")
    for k in range(min_periods, K - 2):
        tail = rms[k:]
        if np.all(np.abs(tail / tail.mean() - 1.0) <= tolerance):
            return float(starts[k])
    return float("nan")


class SteadyRms(NamedTuple):
    """rms over the steady window (m), its standard error (m), the window start (s), blocks used."""

    rms: float
    stderr: float
    start: float
    n_blocks: int


def steady_rms(t, x, period, start, n_blocks=5):
    """Rms of x over whole periods from ``start``, and its block standard error.

    The window [start, end) is cut into ``n_blocks`` blocks of whole periods
    (fewer if there are fewer periods); stderr = std(block rms, ddof=1) /
    sqrt(blocks), NaN with a single block. A window shorter than one period
    gives the plain rms of its samples, with no error estimate.
    """
    n_blocks = check_int("n_blocks", n_blocks, 1)
    starts, rms = period_rms(t, x, period, t0=start)
    K = len(rms)
    if K == 0:
        sel = np.asarray(t) >= start
        value = float(np.sqrt(np.mean(np.asarray(x)[sel] ** 2))) if np.any(sel) else float("nan")
        return SteadyRms(value, float("nan"), float(start), 0)
    ms = rms ** 2
    total = float(np.sqrt(ms.mean()))
    b = min(n_blocks, K)
    blocks = np.array_split(ms, b)
    block_rms = np.array([np.sqrt(blk.mean()) for blk in blocks])
    stderr = float(block_rms.std(ddof=1) / np.sqrt(b)) if b > 1 else float("nan")
    return SteadyRms(total, stderr, float(start), b)


#: Blocks of whole periods of a run's block standard error (refdem.run.simulate's).
N_BLOCKS = 5


def default_steady_start(config) -> float:
    """Start (s) of the steady window when the envelope rule does not apply.

    numerics.transient if given; otherwise the first half of the run,
    rounded up to a whole number of excitation periods, or just the first
    half if that would leave less than one period to average over. Used
    when the envelope rule (:func:`envelope_steady_start`) finds no steady
    state, and in the prescribed model, where x is imposed.
    """
    if config.numerics.transient is not None:
        if config.numerics.transient >= config.numerics.max_time:
            raise ValueError(f"Numerics.transient = {config.numerics.transient!r} is out of range: "
                             f"must be < duration = {config.numerics.max_time!r} (s)")
    return _default_start(config.numerics.max_time, config.numerics.transient,
                          1.0 / config.excitation.frequency)


def _default_start(duration, transient, period) -> float:
    """:func:`default_steady_start` of a duration (s), transient (s or None) and period (s)."""
    if transient is not None:
        return transient
    half = 0.5 * duration
    start = math.ceil(half / period) * period
    return start if duration - start >= period else half


#: Records the steady window must span, in record intervals (record_every x dt), for a run
#: to be accepted (:func:`check_window`): two intervals hold at least two records.
MIN_WINDOW_RECORDS = 2


def min_duration(config, dt=None) -> float:
    """The shortest numerics.duration (s) :func:`check_window` accepts for ``config``
    (its transient, frequency and record_every; ``dt`` (s) defaults to config.time_step()):
    the steady window, from :func:`default_steady_start`, must span MIN_WINDOW_RECORDS
    record intervals."""
    dt = config.time_step() if dt is None else dt
    need = MIN_WINDOW_RECORDS * config.numerics.record_every * dt
    transient, period = config.numerics.transient, 1.0 / config.excitation.frequency
    if transient is not None:
        return transient + need
    if 2.0 * need <= 2.0 * period:        # the window is the second half of the run
        return 2.0 * need
    # records sparser than half a period (record_every x dt > P / 2): the whole-period
    # rounding decides; the first duration, in half-windows, whose window is long enough
    k = 1
    while (k * need / MIN_WINDOW_RECORDS - _default_start(k * need / MIN_WINDOW_RECORDS, None,
                                                          period) < need):
        k += 1
    return k * need / MIN_WINDOW_RECORDS


def check_window(config, dt=None) -> float:
    """Refuse a run too short to give any rms; returns the window's start (s).

    A run whose steady window (from :func:`default_steady_start`: numerics.transient, or
    the second half of the run) spans fewer than MIN_WINDOW_RECORDS record intervals
    (numerics.record_every x dt, ``dt`` (s) default config.time_step()) holds fewer than
    two records there: it can only give NaN (a run of zero steps, ``--duration 1e-9``).
    That is refused with a :class:`refdem.model._validate.ParameterError` naming
    numerics.duration, its value and the smallest allowed (:func:`min_duration`).

    Shorter than one excitation period is *not* refused: smoke tests (``--quick``, the
    test suite's 0.02 s runs at 8.3 Hz) legitimately run less than a period; their rms
    is the plain rms of the window's samples with no error estimate, and
    :func:`window_note` says so. An excitation period shorter than
    MIN_RECORDS_PER_PERIOD record intervals (aliased records) is refused too, naming
    excitation.frequency. Call before any settling (the CLI's build_config,
    simulate_batch).
    """
    dt = config.time_step() if dt is None else dt
    start = default_steady_start(config)
    need = MIN_WINDOW_RECORDS * config.numerics.record_every * dt
    if config.numerics.auto and config.numerics.model == "prescribed":
        from refdem.model._validate import ParameterError
        raise ParameterError("Numerics.duration = 'auto' is not allowed in the prescribed model "
                             "(x is imposed: there is no response to become steady); give a "
                             "number of seconds", field="Numerics.duration", value="auto",
                             allowed="> 0 (s)", related=("Numerics.model",))
    if config.numerics.max_time - start < need * (1.0 - 1e-9):
        from refdem.model._validate import ParameterError
        lo = min_duration(config, dt)
        allowed = f">= {lo:.3g} (s)"
        raise ParameterError(
            f"Numerics.duration = {config.numerics.duration!r} is out of range: must be "
            f"{allowed}, so that the steady window (t >= {start:.4g} s) spans "
            f"{MIN_WINDOW_RECORDS} record intervals (numerics.record_every = "
            f"{config.numerics.record_every} steps of dt = {dt:.4g} s each): a shorter run has "
            "no rms",
            field="Numerics.duration", value=config.numerics.duration, allowed=allowed,
            related=("Numerics.transient", "Numerics.record_every", "Numerics.dt"))
    period = 1.0 / config.excitation.frequency
    interval = config.numerics.record_every * dt
    if period < MIN_RECORDS_PER_PERIOD * interval:
        from refdem.model._validate import ParameterError
        f_max = 1.0 / (MIN_RECORDS_PER_PERIOD * interval)
        allowed = f"<= {f_max:.4g} (Hz)"
        raise ParameterError(
            f"Excitation.frequency = {config.excitation.frequency!r} is out of range: must be "
            f"{allowed}, so that an excitation period ({period:.3g} s) holds at least "
            f"{MIN_RECORDS_PER_PERIOD} records (numerics.record_every = "
            f"{config.numerics.record_every} steps of dt = {dt:.4g} s): a faster excitation is "
            "sampled too coarsely (aliased) for an rms; lower numerics.record_every or dt",
            field="Excitation.frequency", value=config.excitation.frequency, allowed=allowed,
            related=("Numerics.record_every", "Numerics.dt"))
    return start


#: The fewest records per excitation period check_window accepts (the rms of x over whole
#: periods from fewer samples is aliased: at 8.3 Hz the paper's case has about 5500).
MIN_RECORDS_PER_PERIOD = 8


def window_note(result) -> str | None:
    """Why a finished result's rms is NaN or has no error bar, or None if it has both.

    ``result``: a SimulationResult (config, t, steady_start, rms_x, n_blocks). The
    three cases, with the duration that would remove each: no rms (fewer than two
    records in the window); a window shorter than one excitation period (the plain rms
    of its samples, no error estimate); a window of one block of whole periods (no
    block standard error, fewer than two whole periods). Printed by the CLI under
    the rms.
    """
    cfg = result.config
    period = 1.0 / cfg.excitation.frequency
    t = np.asarray(result.t, float)
    start = float(result.steady_start)
    t_end = float(t[-1]) if len(t) else 0.0
    transient = cfg.numerics.transient
    # the field that makes a run longer: a run-until-steady run stops at max_duration
    field = "numerics.max_duration" if cfg.numerics.auto else "numerics.duration"
    if not np.isfinite(result.rms_x):
        held = int(np.count_nonzero(t >= start - 1e-12))
        return (f"no rms: the steady window t >= {start:.4g} s holds {held} record(s) of the "
                f"run (to t = {t_end:.4g} s); run longer ({field})")
    # whole periods in the window: at least one with duration >= 2 P (no transient), or
    # transient + P; two blocks with 4 P, or transient + 2 P
    one = 2.0 * period if transient is None else transient + period
    two = 4.0 * period if transient is None else transient + 2.0 * period
    if result.n_blocks == 0:
        return (f"the steady window ({t_end - start:.3g} s from t = {start:.4g} s) is shorter "
                f"than one excitation period ({period:.3g} s): the rms is the plain rms of its "
                f"samples, not over whole periods, and has no error estimate; run at least "
                f"{one:.3g} s ({field}) for whole periods")
    if result.n_blocks == 1:
        return (f"the steady window holds one whole excitation period ({period:.3g} s): no "
                f"block standard error; run at least {two:.3g} s ({field}) for one")
    return None


class SteadyState(NamedTuple):
    """The analysis of a finished run (:func:`steady_state`); lengths in m, power in W.

    start (s): the start of the steady window; settled: the stationarity test's
    verdict on it (:func:`stationarity`: True steady, False not), None when the model
    is prescribed (x is imposed); rms_x, rms_relative: rms of x and of x - u over whole
    periods of the window; rms_x_stderr, rms_relative_stderr: their standard errors
    (the per-period fluctuation with its autocorrelation, :func:`window_statistics`;
    the block error of :func:`steady_rms` for a window of fewer than four periods);
    n_blocks: blocks of whole periods of the window (N_BLOCKS at most, 0 for a window
    shorter than a period); mean_power: the mean power dissipated by the grains over
    the same whole periods; steady_reason: the test's reason ("steady", or why not).
    """

    start: float
    settled: bool | None
    rms_x: float
    rms_x_stderr: float
    rms_relative: float
    rms_relative_stderr: float
    n_blocks: int
    mean_power: float
    steady_reason: str = ""


def steady_window(config, t, x) -> Stationarity:
    """The stationarity test (:func:`stationarity`) of one system's records, with the
    window the configuration asks for: from numerics.transient when it is given, else
    from the test's own truncation (MSER), at least MIN_WINDOW_DECAY_TIMES decay times
    2M/c long (:func:`decay_time`); in the prescribed model (x imposed) from
    :func:`default_steady_start` (which needs a fixed duration: the prescribed model
    cannot run until steady)."""
    period = 1.0 / config.excitation.frequency
    if config.numerics.model == "prescribed":
        return stationarity(t, x, period, start=default_steady_start(config))
    least = MIN_WINDOW_DECAY_TIMES * decay_time(config)
    if config.numerics.transient is not None:
        return stationarity(t, x, period, start=config.numerics.transient, min_window=least)
    return stationarity(t, x, period, min_window=least)


def decay_time(config) -> float:
    """The primary system's free decay time 2M/c (s): its amplitude's e-folding time
    without grains (3.01 s for the paper's preset, M = 1.319 kg, c = 0.877 N s/m)."""
    return 2.0 * config.primary.mass / config.primary.damping


def auto_verdict(config, t, x) -> tuple[bool, Stationarity]:
    """(done, test) for a run-until-steady system after a chunk: done when the test
    (:func:`steady_window`) accepts the window and the rms's relative standard error is
    at most numerics.rms_target."""
    st = steady_window(config, t, x)
    done = bool(st.steady and np.isfinite(st.stderr) and st.rms > 0
                and st.stderr <= config.numerics.rms_target * st.rms)
    return done, st


def steady_state(config, t, x, u, dissipated, dt, record_every=1,
                 n_blocks=N_BLOCKS) -> SteadyState:
    """Steady window, rms with its errors and mean power of one system's finished run.

    The one analysis of a run (simulate and the sweep's table use it).
    config: the run's DamperConfig; t (T,) record times (s); x, u (T,) the
    primary and support displacement (m); dissipated (T,) the energy the
    grains have dissipated since the start (J); dt: the time step (s),
    record_every: steps between records. The window and the verdict are those of
    :func:`steady_window` (the stationarity test; numerics.transient fixes the start).
    """
    period = 1.0 / config.excitation.frequency
    st = steady_window(config, t, x)
    if np.isfinite(st.start):
        start = st.start
    else:                       # shorter than a period: the plain rms of a window
        start = default_steady_start(config) if not config.numerics.auto else 0.5 * t[-1]
        if config.numerics.transient is not None:
            start = config.numerics.transient
    settled = None if config.numerics.model == "prescribed" else bool(st.steady)
    nan = float("nan")
    if np.count_nonzero(t >= start - 0.5 * dt) <= 1:
        return SteadyState(start, settled, nan, nan, nan, nan, 0, nan, st.reason)
    rms = window_rms(t, x, u, period, start, n_blocks)
    err_x, err_rel = rms.rms_x_stderr, rms.rms_relative_stderr
    if st.n_periods >= 4 and np.isfinite(st.stderr):
        err_x = st.stderr
        err_rel = stationarity(t, x - u, period, start=start).stderr
    # mean power over the same whole periods as the rms (or the whole window)
    mean_power = nan
    n_per = math.floor((t[-1] + record_every * dt - start) / period + 1e-9)
    end = start + n_per * period if n_per >= 1 else t[-1]
    i0 = int(np.argmin(np.abs(t - start)))
    i1 = int(np.argmin(np.abs(t - end)))
    if i1 > i0:
        mean_power = float((dissipated[i1] - dissipated[i0]) / (t[i1] - t[i0]))
    return SteadyState(start, settled, rms.rms_x, err_x, rms.rms_relative, err_rel,
                       rms.n_blocks, mean_power, st.reason)


class WindowRms(NamedTuple):
    """Rms of x and of x - u over a steady window (m), their block standard errors (m)
    and the number of blocks (:func:`window_rms`)."""

    rms_x: float
    rms_x_stderr: float
    rms_relative: float
    rms_relative_stderr: float
    n_blocks: int


def window_rms(t, x, u, period, start, n_blocks=N_BLOCKS) -> WindowRms:
    """:func:`steady_rms` of x and of x - u over the window from ``start`` (s)."""
    sx = steady_rms(t, x, period, start, n_blocks)
    sr = steady_rms(t, x - u, period, start, n_blocks)
    return WindowRms(sx.rms, sx.stderr, sr.rms, sr.stderr, sx.n_blocks)


def sdof_transfer(mass, damping, stiffness, frequency):
    """Complex steady-state ratios X/a and (X - U)/a of the linear primary system.

    M x'' + c (x' - u') + k (x - u) = 0 with u = a e^(i w t), w = 2 pi f::

        X / a = (k + i c w) / (k - M w^2 + i c w),   (X - U) / a = M w^2 / (k - M w^2 + i c w)

    mass (kg), damping (N s/m), stiffness (N/m), frequency (Hz, array ok).
    """
    w = 2.0 * np.pi * np.asarray(frequency, float)
    den = (stiffness - mass * w * w) + 1j * damping * w
    return (stiffness + 1j * damping * w) / den, (mass * w * w) / den


def sdof_amplitude(mass, damping, stiffness, amplitude, frequency):
    """Steady amplitude |X| (m) of the linear primary system (see :func:`sdof_transfer`)."""
    return amplitude * np.abs(sdof_transfer(mass, damping, stiffness, frequency)[0])


def linear_response(config, added_mass: float = 0.0, frequency=None):
    """Steady state of the linear primary system under the support motion.

    config: a DamperConfig (M, c, k; a, f). added_mass (kg, >= 0): 0 for the
    primary system without grains; the grains' mass for grains moving
    rigidly with it. frequency (Hz, array ok) defaults to the config's.
    The response is x = |X| cos(wt + phi) (sin for the "sin" phase).

    Returns a dict: amplitude |X| (m), phase phi = arg X/a (rad), rms_x =
    |X|/sqrt(2) (m), amplitude_relative |X - U| (m) and rms_relative (m);
    floats, or arrays over ``frequency``.
    """
    if not added_mass >= 0.0:
        raise ValueError(f"added_mass = {added_mass!r} is out of range: must be >= 0 (kg)")
    f = config.excitation.frequency if frequency is None else frequency
    h, h_rel = sdof_transfer(config.primary.mass + added_mass, config.primary.damping,
                             config.primary.stiffness, f)
    a = config.excitation.amplitude
    out = {"amplitude": a * np.abs(h), "phase": np.angle(h), "amplitude_relative": a * np.abs(h_rel)}
    out["rms_x"] = out["amplitude"] / np.sqrt(2.0)
    out["rms_relative"] = out["amplitude_relative"] / np.sqrt(2.0)
    if np.ndim(f) == 0:
        out = {k: float(v) for k, v in out.items()}
    return out


def sdof_rms(config, frequency=None, rigid_grains=False):
    """Steady rms of x (m) of the primary system alone, or with the grains as rigid added mass.

    ``config`` a DamperConfig; ``frequency`` (Hz) defaults to the config's.
    """
    added = config.total_particles * config.particle.mass if rigid_grains else 0.0
    return linear_response(config, added, frequency)["rms_x"]


def bed_activity(result, floor_tolerance=0.05, layer=0.3):
    """How the grains move in a result's snapshots (the paper's Figs. 10-11 statements).

    For each snapshot: the fraction of grains on the floor (centre below
    (1 + floor_tolerance) r), and the mean speed of the grains relative to
    the cavity (the cavity's velocity from the recorded x(t)) for all grains,
    the top ``layer`` fraction by height and the bottom one. Returns the
    means over the snapshots (fractions, m/s) and the number of grains.
    """
    r = result.config.particle.radius
    V = np.gradient(result.x, result.t)
    floor, top, bottom, every = [], [], [], []
    for s in result.snapshots:
        y = s["pos"][:, 1]
        vrel = np.array(s["vel"], dtype=float, copy=True)
        vrel[:, 0] -= np.interp(s["t"], result.t, V)
        speed = np.linalg.norm(vrel, axis=1)
        floor.append(np.mean(y < (1.0 + floor_tolerance) * r))
        every.append(speed.mean())
        top.append(speed[y >= np.quantile(y, 1.0 - layer)].mean())
        bottom.append(speed[y <= np.quantile(y, layer)].mean())
    if not floor:
        raise ValueError("result has no snapshots: run with snapshot_times")
    n = len(result.snapshots[0]["pos"])
    return {"grains": n, "floor_fraction": float(np.mean(floor)),
            "floor_grains": float(np.mean(floor) * n), "speed": float(np.mean(every)),
            "speed_top": float(np.mean(top)), "speed_bottom": float(np.mean(bottom))}


# --- the stationarity test (docs/validation.md, "When is a run steady?") -----------------

#: The relative between-seed standard deviation of one run's steady rms: pooled over the
#: eight cases x two seeds of 16 s runs of ``refdem bench stationarity`` (the long runs'
#: 8-16 s windows; 0.60 % measured at commit 7d475ea on the fast backend). A single run's
#: own error cannot show it (another packing, the bed's slow creep); refdem.run.sweep adds
#: it to a one-seed point's reported error (docs/validation.md).
SEED_SCATTER = 0.006

#: |z| above which the stationarity test calls a trend, or a difference of the window's
#: halves, significant (two-sided, about 5 % each for a stationary window).
STATIONARITY_Z = 2.0
#: The fewest whole periods a window must hold, and the fewest effectively independent ones
#: (periods / tau), for the test to judge it: below that the error of the error is too large.
MIN_WINDOW_PERIODS = 12
MIN_EFFECTIVE_PERIODS = 6.0
#: The shortest steady window of a coupled run, in free decay times 2M/c of the primary
#: system (:func:`steady_window`): a slow change of the bed reaches the amplitude over
#: that time, and the long runs of refdem bench stationarity show windows shorter than
#: it accepted with rms 2-3 % above the long run's at several times their error
#: (docs/validation.md, "When is a run steady?"). 2M/c = 3 s for the paper's system.
MIN_WINDOW_DECAY_TIMES = 1.0
#: The truncation (transient) search only looks at the first half of the run (MSER's rule,
#: White 1997): a truncation point there is trusted, one that wants more is a transient
#: that has not yet ended.
MSER_MAX_FRACTION = 0.5


def autocorrelation_time(y) -> float:
    """Integrated autocorrelation time tau = 1 + 2 sum_l rho(l) of a series (in samples).

    y (n,). rho(l) is the sample autocorrelation; the sum runs over Geyer's initial
    positive sequence (pairs rho(2m) + rho(2m + 1) while they are positive, Geyer 1992,
    Statist. Sci. 7, 473), so noise in the tail of rho does not enter. Clamped to
    [1, n / 4]: a window must hold several correlation times to be judged at all.
    The variance of the mean of n correlated samples is var(y) tau / n.
    """
    y = np.asarray(y, float)
    n = len(y)
    if n < 4:
        return 1.0
    d = y - y.mean()
    c0 = float(d @ d) / n
    if c0 <= 0.0:
        return 1.0
    rho = np.array([float(d[:n - l] @ d[l:]) / (n * c0) for l in range(n // 2)])
    tau, m = -1.0, 0       # Gamma_0 = rho(0) + rho(1); tau = -1 + 2 sum Gamma_m
    while 2 * m + 1 < len(rho):
        pair = rho[2 * m] + rho[2 * m + 1]
        if pair <= 0.0:
            break
        tau += 2.0 * pair
        m += 1
    return float(min(max(tau, 1.0), n / 4.0))


def mser_truncation(y, max_fraction=MSER_MAX_FRACTION, min_left=MIN_WINDOW_PERIODS) -> int:
    """MSER truncation point (White 1997, Simulation 69, 323): the d that minimises
    var(y[d:]) / (n - d)^2, the squared standard error of the mean of what is kept,
    searched over d <= max_fraction n (and leaving at least ``min_left`` samples).
    A transient that biases the mean is cut off because keeping it widens the spread
    more than the extra samples narrow the error."""
    y = np.asarray(y, float)
    n = len(y)
    d_max = min(int(max_fraction * n), n - min_left)
    if d_max <= 0:
        return 0
    # var(y[d:]) for every d from suffix sums
    s1 = np.cumsum(y[::-1])[::-1]
    s2 = np.cumsum((y * y)[::-1])[::-1]
    d = np.arange(d_max + 1)
    k = n - d
    var = s2[d] / k - (s1[d] / k) ** 2
    return int(np.argmin(var / k))


class Stationarity(NamedTuple):
    """The stationarity test's verdict on one window (:func:`stationarity`).

    start, end (s): the window, whole periods; n_periods; rms (m) over it and its
    standard error stderr (m), from the per-period mean squares with their
    autocorrelation time tau (periods) taken into account; trend_z: the fitted linear
    trend of the per-period mean square across the window over its standard error;
    halves_z: the second half's mean square minus the first's over its standard error;
    steady: |trend_z| and |halves_z| below STATIONARITY_Z, the window long enough and
    the transient cut inside the first half of the run; reason: why not (or "steady").
    """

    start: float
    end: float
    n_periods: int
    rms: float
    stderr: float
    tau: float
    trend_z: float
    halves_z: float
    steady: bool
    reason: str


def period_mean_squares(t, x, period):
    """(starts (K,), mean square of x over each whole period (K,)) from t = 0."""
    starts, rms = period_rms(t, x, period)
    return starts, rms * rms


def window_statistics(ms) -> tuple:
    """(mean, its standard error, tau, trend_z, halves_z) of per-period mean squares ms (n,)
    (see :class:`Stationarity`): variances of the mean, the slope and the halves'
    difference are the white-noise ones times tau."""
    ms = np.asarray(ms, float)
    n = len(ms)
    mean = float(ms.mean())
    if n < 4:
        return mean, float("nan"), 1.0, float("nan"), float("nan")
    tau = autocorrelation_time(ms)
    k = np.arange(n) - 0.5 * (n - 1)
    slope = float(k @ (ms - mean) / (k @ k))
    resid = ms - mean - slope * k
    var = float(resid @ resid) / (n - 2)
    stderr = math.sqrt(var * tau / n)
    slope_err = math.sqrt(var * tau / float(k @ k))
    h = n // 2
    first, second = ms[:h], ms[n - h:]
    diff_err = math.sqrt(var * tau * 2.0 / h)
    trend_z = slope / slope_err if slope_err > 0 else 0.0
    halves_z = (second.mean() - first.mean()) / diff_err if diff_err > 0 else 0.0
    return mean, stderr, tau, float(trend_z), float(halves_z)


def stationarity(t, x, period, start=None, z=STATIONARITY_Z, min_window=0.0) -> Stationarity:
    """Is the response x(t) steady, and over which window? The test of the steady state.

    t (T,) record times from the start of shaking (s), x (T,) (m), period (s). The
    per-period mean squares m_k of x (whole periods from t = 0) are the data. The
    window starts at ``start`` (s, rounded up to a whole period) or, if None, at the
    MSER truncation point (:func:`mser_truncation`, searched over the first half of the
    run; a run too short for the search, fewer than 2 MIN_WINDOW_PERIODS periods, is
    judged on its second half) and runs to the last whole period. It is steady when

    * it holds MIN_WINDOW_PERIODS periods and MIN_EFFECTIVE_PERIODS independent ones
      (periods / tau, :func:`autocorrelation_time`);
    * the fitted linear trend of m_k across it is within ``z`` of its standard error,
      and so is the difference of the mean squares of its two halves (both errors
      from the residual scatter times tau: the bed's fluctuation is correlated from
      period to period);
    * (MSER start only) the truncation is not at the end of the search: a transient
      that wants more than half the run has not ended;
    * it lasts at least ``min_window`` (s; :func:`steady_window` asks for
      MIN_WINDOW_DECAY_TIMES free decay times of the primary system).

    The rms is sqrt(mean m_k), its error the error of the mean / (2 rms).
    """
    starts, ms = period_mean_squares(t, x, period)
    K = len(ms)
    nan = float("nan")
    if K == 0:
        return Stationarity(nan, nan, 0, nan, nan, nan, nan, nan, False,
                            "shorter than one excitation period")
    if start is None:
        d_max = min(int(MSER_MAX_FRACTION * K), K - MIN_WINDOW_PERIODS)
        if d_max > 0:
            d = mser_truncation(ms)
            at_limit = d >= d_max
        else:           # too short to search: the second half, as a fixed rule would take
            d, at_limit = int(MSER_MAX_FRACTION * K), False
    else:
        d = int(np.searchsorted(starts, start - 1e-9 * period))
        at_limit = False
    w = ms[d:]
    n = len(w)
    end = float(starts[-1] + period)
    if n == 0:
        return Stationarity(float(start), end, 0, nan, nan, nan, nan, nan, False,
                            "no whole period in the window")
    mean, err, tau, trend_z, halves_z = window_statistics(w)
    rms = math.sqrt(mean)
    stderr = err / (2.0 * rms) if rms > 0 else nan
    reasons = []
    if n < MIN_WINDOW_PERIODS:
        reasons.append(f"{n} period{'' if n == 1 else 's'} in the window (< {MIN_WINDOW_PERIODS})")
    elif n / tau < MIN_EFFECTIVE_PERIODS:
        reasons.append(f"{n / tau:.1f} independent periods in the window "
                       f"(< {MIN_EFFECTIVE_PERIODS:g}; tau = {tau:.1f} periods)")
    if np.isfinite(trend_z) and abs(trend_z) >= z:
        reasons.append(f"a trend of {trend_z:+.1f} standard errors")
    if np.isfinite(halves_z) and abs(halves_z) >= z:
        reasons.append(f"halves differ by {halves_z:+.1f} standard errors")
    if at_limit:
        reasons.append("the transient lasts half the run or more")
    if n * period < min_window * (1.0 - 1e-9):
        reasons.append(f"a window of {n * period:.3g} s, shorter than {min_window:.3g} s")
    steady = not reasons
    return Stationarity(float(starts[d]), end, n, rms, stderr, tau, trend_z, halves_z, steady,
                        "steady" if steady else "; ".join(reasons))
