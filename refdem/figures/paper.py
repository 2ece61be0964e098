"""The paper's figures, each reproduced by one call: ``make_figure(name, out_dir)``.

Every figure is a :class:`Figure`: a description, the sweeps that produce
its data (run with refdem.run.sweep, so they are batched, checkpointed and
resumable, and can run on any executor), and a plot. Each has a default
resolution matching the paper's and a ``quick`` variant that runs in
minutes on a laptop (fewer points and shorter runs: quick results are for
checking the pipeline, not for quoting).

Interpretations, where the paper is not explicit, are written in each
figure's description and in docs/validation.md (e.g. "maximum rms" in
Figs. 14-15 is taken as the largest rms over the frequency grid, found by a
peak search, and the rms at the captions' 8.3 Hz is drawn beside it).

All figures written to one output directory share one store of points
(DIR/points): Figs. 14 and 15 have two curves in common, and any point is
computed once.

Seed ensembles: ``make_figure(..., seeds=N)`` runs every point of the
figure's sweeps at N packing seeds (refdem.run.sweep, "Which error a number
carries"): the drawn rms is the mean over the seeds and its error bar the
between-seed standard error, where one seed's is only that run's block
error. ``resonance_seeds=K`` (> N) spends more seeds where the response is
largest: after the sweeps with N seeds, the resonance points (each response
curve's frequency of largest rms and its two grid neighbours; each radius's
peak frequency of Figs. 14-15, as found with N seeds) run with K seeds, the
first N loaded from the store. The figure's data (NAME.json) carries
``rms_x_stderr`` (the reported uncertainty), ``rms_x_seed_sd`` and
``n_seeds`` for every point.
"""

from __future__ import annotations

import hashlib
import json
import logging
import re
import sys
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from refdem.run.analysis import sdof_rms
from refdem.model.contact import cylinder_stiffness_factor, zeta, zeta_flat
from refdem.model.errors import BedNotPrepared
from refdem.model.presets import TABLE1_K_PARTICLE_WALL, saeki2005
from refdem.run.backend import backend_label, resolve_backend
from refdem.run.files import atomic_write_text, check_output_dir, check_output_file
from refdem.run.results import provenance
from refdem.figures.plotting import save_figure
from refdem.model._validate import ParameterError
from refdem.run.sweep import check_seeds, point_id, sweep, sweep_points, write_table

log = logging.getLogger(__name__)

#: The units of the numbers in a figure's data (NAME.json, under "units"): SI, as
#: everywhere in refdem; the plots draw lengths in mm.
FIGURE_UNITS = {"length": "m (R, H, r, x, y, rms_x, rms_relative and their errors)",
                "frequency": "Hz", "time": "s", "power": "W", "energy": "J",
                "zeta": "m^(1/2)", "mass_ratio": "1", "n_seeds": "1"}

#: Frequencies of the paper's response curves (Hz): around the primary
#: system's 8.19 Hz, as in Figs. 7-9 and 12-13.
PAPER_FREQUENCIES = tuple(np.round(np.arange(7.0, 9.61, 0.2), 2))
QUICK_FREQUENCIES = (7.4, 8.0, 8.6, 9.2)
#: Cavity radii of Figs. 14-15 (m), 2 mm apart (a 4 mm grid put every
#: optimum at 0.034 m and could not show its shift with the unit number).
#: H = 0.03 m is kept, so the fullest filling (320 grains per cavity: 3
#: cavities at lambda = 0.098) does not fit under the lid at R = 0.026 m
#: (the settled bed reaches 0.0357 m) nor at 0.028 m (0.0324 m); a radius
#: whose bed does not fit, or does not come to rest, is left out of that
#: curve and reported.
PAPER_RADII = (0.026, 0.028, 0.030, 0.032, 0.034, 0.036, 0.038)
#: Quick radii: two of the paper's, whose beds all settle and fit, shared with
#: the full figure (0.029 m was left out while packing's limit was 2 s: its
#: 320-grain bed needed 2.25 s then, 1.96 s at the layout of December 2026).
QUICK_RADII = (0.030, 0.034)
#: Figs. 14-15 need the largest rms over the frequency grid for each radius:
#: the peak search (:func:`peak_search`) starts at these grid frequencies
#: (every measured peak of Figs. 8, 9, 12, 13 lies at 7.8 or 8.0 Hz) and
#: steps outwards along the grid while the largest rms sits at an end (so
#: the peak's two neighbours on the grid are always computed).
PEAK_START = (7.8, 8.0)
QUICK_PEAK_START = (8.0, 8.6)
#: The captions of Figs. 14-15 say "f = 8.3 Hz": the rms there is computed
#: too, for the other reading of the captions.
CAPTION_FREQUENCY = 8.3
#: Simulated times (s): default and quick.
#: At the paper's resolution every point runs until steady (numerics.duration = "auto",
#: refdem.run.simulate) for at most MAX_DURATION s; until December 2026 every point ran
#: DURATION = 3 s, which near resonance is not steady (docs/validation.md). The snapshot
#: figures (10, 11) run a fixed SNAPSHOT_DURATION (their snapshots are of the last period).
#: MAX_DURATION: the slowest point measured, 3 cavities, lambda 0.098, R = 0.03 m at 7.8 Hz,
#: creeps to a plateau of 30 mm rms that it reaches at 16-18 s (a 60 s run,
#: docs/validation.md); the test's MSER cut is searched within the first half of a run, so
#: the window can start on the plateau only from 35 s on. Its rms wanders there by +-1.5 %
#: with a correlation time of 40-70 periods, so even 60 s are refused (fewer than 6
#: independent periods); at 40 s it is reported not steady at 30.03 mm, 0.13 mm from the
#: 60 s run (at 20 s: 29.57 mm with a trend). A point steady earlier stops earlier.
DURATION = "auto"
MAX_DURATION = 40.0
SNAPSHOT_DURATION = 6.0
QUICK_DURATION = 0.6


@dataclass
class Figure:
    """One of the paper's figures: what it shows, how to compute it, how to draw it."""

    name: str
    title: str
    description: str
    compute: callable            # (out_dir, quick, sweep keywords, progress[, resonance_seeds])
                                 # -> data dict
    plot: callable               # (data, path=None, ax=None) -> the path written, or
                                 # without a path the Axes given (ax=) or a new Figure
    extra: dict = field(default_factory=dict)
    #: its data come from sweeps (the sweep keywords' ``seeds`` applies)
    ensembles: bool = False
    #: it has resonance points: compute also takes ``resonance_seeds=K``
    resonance: bool = False
    #: packing seeds per point at the paper's resolution when none are asked for (quick
    #: figures: 1). 3 for Fig. 9: at a = 0.5 mm the between-seed scatter of one run (1.3 %
    #: pooled over its 14 points, up to 2.8 % near the peak) is twice the 0.6 % that a
    #: one-seed error bar assumes (refdem.run.analysis.SEED_SCATTER, which the a = 1 mm
    #: figures confirm: docs/validation.md, "Fig. 9 at the ramp factor 4")
    default_seeds: int = 1


def _numerics(quick, snapshots=False):
    if quick:
        return {"duration": QUICK_DURATION}
    if snapshots:
        return {"duration": SNAPSHOT_DURATION}
    return {"duration": DURATION, "max_duration": MAX_DURATION}


def resonance_frequencies(rms_by_frequency):
    """The resonance points of a response curve {f (Hz): rms (m)}: the frequency of the
    largest rms (:func:`_argmax`: NaN never counts, the lowest on ties) and its
    neighbours on the curve's frequency grid (one at an end of the grid), ascending."""
    freqs = sorted(rms_by_frequency)
    k = freqs.index(_argmax(rms_by_frequency))
    return freqs[max(k - 1, 0):k + 2]


def _response_curves(out_dir, quick, sweep_kw, progress, curves, resonance_seeds=None):
    """Run one frequency sweep per curve spec (label, saeki2005 kwargs); rms versus f.

    With ``resonance_seeds`` K above the sweeps' ``seeds`` (sweep_kw, default 1), each
    curve's :func:`resonance_frequencies` then run again with K seeds (one
    refdem.run.sweep.sweep_points call per curve, in DIR/<curve>-resonance; the runs of
    the first sweep load from its store) and their rows replace the first ones."""
    freqs = QUICK_FREQUENCIES if quick else PAPER_FREQUENCIES
    seeds = sweep_kw.get("seeds", 1)
    data = {"curves": []}
    for label, kwargs in curves:
        cfg = saeki2005(**kwargs, **_numerics(quick))
        out = Path(out_dir) / _slug(label)
        res = sweep(cfg, frequencies=freqs, out=out, progress=progress, **sweep_kw)
        rows = list(res.rows)
        if resonance_seeds is not None and resonance_seeds > seeds:
            f_all = [row["excitation_frequency"] for row in rows]
            at = [f_all.index(f) for f in resonance_frequencies(
                {row["excitation_frequency"]: row["rms_x"] for row in rows})]
            if progress:
                log.info(f"{label}: the resonance points {[f_all[i] for i in at]} Hz with "
                         f"{resonance_seeds} seeds")
            more = sweep_points([(res.changes[i], res.configs[i]) for i in at],
                                out=Path(out_dir) / f"{_slug(label)}-resonance", progress=progress,
                                **{**sweep_kw, "seeds": resonance_seeds,
                                   "points_dir": sweep_kw.get("points_dir") or out / "points"})
            for i, row in zip(at, more.rows):
                rows[i] = row
        f_ref = np.linspace(min(freqs) - 0.3, max(freqs) + 0.3, 400)
        data["curves"].append({
            "label": label, "frequency": [row["excitation_frequency"] for row in rows],
            **{name: [row[name] for row in rows] for name in CURVE_COLUMNS},
            "mass_ratio": cfg.mass_ratio, "particles_per_cavity": cfg.particles_per_cavity,
            "reference_f": f_ref.tolist(),
            "primary_alone": np.asarray(sdof_rms(cfg, f_ref)).tolist(),
            "rigid_grains": np.asarray(sdof_rms(cfg, f_ref, rigid_grains=True)).tolist()})
    return data


#: Columns of a response curve's data, one value per frequency: the rms of x (m), its
#: reported uncertainty (m; with seeds >= 2 the between-seed standard error), the sample
#: sd between the seeds (m; NaN with one seed), the seeds run, whether the error
#: includes the seeds, whether the point is steady (the stationarity test passed, for
#: every seed), how long it ran (s; the mean over the seeds) and why it stopped.
CURVE_COLUMNS = ("rms_x", "rms_x_stderr", "rms_x_seed_sd", "n_seeds", "error_includes_seeds",
                 "settled", "duration", "stop_reason")


def _seeds_label(n_seeds):
    """', N seeds' (', N seeds, K at resonance') for a legend, '' with one seed everywhere."""
    lo, hi = min(n_seeds), max(n_seeds)
    if hi == 1:
        return ""
    return f", {lo} seeds" + (f", {hi} at resonance" if hi > lo else "")


def _subplots(nrows=1, ncols=1, ax=None, **kw):
    """A figure and its axes drawn with the Agg canvas (no pyplot, no global backend change);
    with ``ax`` (one matplotlib Axes, or a sequence of nrows x ncols of them: a figure of
    the caller's, a notebook's) those Axes and their figure instead."""
    if ax is not None:
        if nrows * ncols == 1:
            return ax.figure, ax
        axes = np.ravel(np.asarray(ax, dtype=object))
        if len(axes) != nrows * ncols:
            raise ValueError(f"ax = {ax!r} is not allowed: this figure draws {nrows * ncols} "
                             "panels, so it needs a sequence of that many Axes")
        return axes[0].figure, axes
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure
    fig = MplFigure(figsize=kw.pop("figsize", None))
    FigureCanvasAgg(fig)
    fig._refdem_own = True      # made here, not the caller's: laid out and titled by the plot
    axes = fig.subplots(nrows, ncols, **kw)
    return fig, axes


def _own(fig) -> bool:
    return getattr(fig, "_refdem_own", False)


def _save(fig, path, dpi=130, ax=None):
    """Write a figure the plot drew (its own, laid out first, or the one of the caller's
    ``ax``) to ``path`` if given; returns the path, else the caller's Axes, else the
    figure."""
    if _own(fig):
        fig.tight_layout()
    if path is not None:
        return save_figure(fig, path, dpi)
    return fig if _own(fig) else ax


def _suptitle(fig, title, ax=None):
    if _own(fig):           # a figure of the caller's keeps its own title
        fig.suptitle(title, fontsize=10)


def _slug(label):
    return "".join(c if c.isalnum() else "_" for c in label).strip("_")


def _plot_response(data, path=None, title="", ax=None):
    fig, ax = _subplots(figsize=(6.4, 4.4), ax=ax)
    for k, c in enumerate(data["curves"]):
        color = f"C{k}"
        ax.errorbar(c["frequency"], 1e3 * np.asarray(c["rms_x"]),
                    yerr=1e3 * np.nan_to_num(np.asarray(c["rms_x_stderr"], float)),
                    fmt="o-", color=color, ms=4, capsize=2,
                    label=f"refdem: {c['label']}{_seeds_label(c.get('n_seeds', [1]))}")
        # a point the stationarity test did not pass by the maximum duration: open marker
        unsteady = [i for i, ok in enumerate(c.get("settled", [])) if ok is False]
        if unsteady:
            ax.plot([c["frequency"][i] for i in unsteady], [1e3 * c["rms_x"][i] for i in unsteady],
                    "o", ms=8, mfc="white", mec=color, zorder=3,
                    label=f"not steady by the maximum duration ({c['label']})")
    c0 = data["curves"][0]
    ax.plot(c0["reference_f"], 1e3 * np.asarray(c0["primary_alone"]), "k--", lw=1,
            label="primary system alone")
    for k, c in enumerate(data["curves"]):
        ax.plot(c["reference_f"], 1e3 * np.asarray(c["rigid_grains"]), ":", color=f"C{k}", lw=1,
                label=f"grains as rigid mass ({c['label']})")
    ax.set_xlabel("frequency f (Hz)")
    ax.set_ylabel("rms of x (mm)")
    ax.set_title(title, fontsize=10)
    ax.set_ylim(0, 1.1e3 * max(max(np.nanmax(c["rms_x"]) for c in data["curves"]),
                               0.3 * max(np.max(c["primary_alone"]) for c in data["curves"])))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path, ax=ax)


def _zeta_data(out_dir, quick, sweep_kw, progress):
    r = 0.003
    R = np.geomspace(0.0035, 0.06, 300)
    return {"R": R.tolist(), "zeta": zeta(r, R).tolist(), "zeta_flat": float(zeta_flat(r)),
            "k_cylinder": (TABLE1_K_PARTICLE_WALL * cylinder_stiffness_factor(r, R)).tolist(),
            "k_flat": TABLE1_K_PARTICLE_WALL}


def _plot_fig2(data, path=None, ax=None):
    fig, ax = _subplots(figsize=(5.5, 4), ax=ax)
    ax.plot(1e3 * np.asarray(data["R"]), data["zeta"], label="exact Hertz, Eq. (11)")
    ax.axhline(data["zeta_flat"], color="k", ls="--", lw=1, label="flat wall, sqrt(r/8)")
    ax.set_xlabel("cavity radius R (mm)")
    ax.set_ylabel("zeta (m^1/2)")
    ax.set_title("Fig. 2: zeta versus cavity radius (r = 3 mm)", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path, ax=ax)


def _plot_fig3(data, path=None, ax=None):
    fig, ax = _subplots(figsize=(5.5, 4), ax=ax)
    ax.plot(1e3 * np.asarray(data["R"]), np.asarray(data["k_cylinder"]) / 1e7,
            label="sphere in cylinder, Eq. (11)")
    ax.axhline(data["k_flat"] / 1e7, color="k", ls="--", lw=1, label="flat wall, Eq. (10)")
    ax.set_xlabel("cavity radius R (mm)")
    ax.set_ylabel("k_n (1e7 N/m^1.5)")
    ax.set_title("Fig. 3: wall stiffness versus cavity radius (K_pw = 1.3e7, r = 3 mm)",
                 fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, path, ax=ax)


def _time_history(out_dir, quick, sweep_kw, progress):
    cfg = saeki2005(**_numerics(quick))
    res = sweep(cfg, frequencies=[8.3], out=Path(out_dir) / "run", progress=progress, **sweep_kw)
    r = res.results[0]     # the run at the configuration's own seed (its first with seeds)
    row = res.rows[0]
    return {"t": r.t.tolist(), "x": r.x.tolist(), "u": r.u.tolist(), "rms_x": row["rms_x"],
            "steady_start": row["steady_start"], "primary_alone_rms": float(sdof_rms(cfg)),
            "rms_x_stderr": row["rms_x_stderr"], "rms_x_seed_sd": row["rms_x_seed_sd"],
            "n_seeds": row["n_seeds"], "seed": r.config.numerics.seed}


def _plot_fig6(data, path=None, ax=None):
    t = np.asarray(data["t"])
    x = np.asarray(data["x"])
    u = np.asarray(data["u"])
    sel = t >= t[-1] - 4 / 8.3
    fig, ax = _subplots(figsize=(6.4, 3.6), ax=ax)
    n_seeds = data.get("n_seeds", 1)
    ax.plot(t[sel], 1e3 * x[sel], label=f"x (rms {1e3 * data['rms_x']:.2f} mm)" if n_seeds == 1
            else f"x, seed {data['seed']} (rms over {n_seeds} seeds {1e3 * data['rms_x']:.2f} "
                 f"+- {1e3 * data['rms_x_stderr']:.2f} mm)")
    ax.plot(t[sel], 1e3 * u[sel], "k:", lw=1, label="support u")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("displacement (mm)")
    ax.set_title("Fig. 6: a = 1 mm, f = 8.3 Hz, 5 cavities, lambda = 0.098", fontsize=10)
    top = 1e3 * max(np.abs(x[sel]).max(), np.abs(u[sel]).max())
    ax.set_ylim(-1.15 * top, 1.6 * top)             # room for the legend above the peaks
    ax.legend(fontsize=8, ncol=2, loc="upper center")
    ax.grid(alpha=0.3)
    return _save(fig, path, ax=ax)


def _snapshots(mass_ratio):
    def compute(out_dir, quick, sweep_kw, progress):
        from refdem.run.simulate import simulate
        cfg = saeki2005(mass_ratio=mass_ratio, **_numerics(quick, snapshots=True))
        period = 1.0 / cfg.excitation.frequency
        t_end = cfg.numerics.duration
        times = [t_end - period + k * period / 4 for k in range(4)]
        res = simulate(cfg, snapshot_times=times, progress=progress,
                       backend=sweep_kw.get("backend"))
        res.save(Path(out_dir) / "run.npz")
        return {"R": cfg.cavities.radius, "H": cfg.cavities.height, "r": cfg.particle.radius,
                "snapshots": [{"t": s["t"], "x": s["pos"][:, 0].tolist(), "y": s["pos"][:, 1].tolist()}
                              for s in res.snapshots], "mass_ratio": cfg.mass_ratio}
    return compute


def _plot_snapshots(title):
    def plot(data, path=None, ax=None):
        from matplotlib.patches import Circle
        snaps = data["snapshots"]
        fig, axes = _subplots(1, len(snaps), figsize=(3 * len(snaps), 2.6), sharey=True, ax=ax)
        R, H, r = data["R"], data["H"], data["r"]
        for panel, s in zip(np.atleast_1d(axes), snaps):
            panel.plot([-R, -R, R, R], [H, 0, 0, H], "k-", lw=1)
            panel.plot([-R, R], [H, H], "k--", lw=0.5)
            for x, y in zip(s["x"], s["y"]):
                panel.add_patch(Circle((x, y), r, fc="C0", ec="k", lw=0.3, alpha=0.8))
            panel.set_xlim(-1.1 * R, 1.1 * R)
            panel.set_ylim(-0.05 * H, 1.05 * H)
            panel.set_aspect("equal")
            panel.set_title(f"t = {s['t']:.3f} s", fontsize=9)
            panel.set_xlabel("x (m)")
        np.atleast_1d(axes)[0].set_ylabel("y (m)")
        _suptitle(fig, title, ax)
        return _save(fig, path, ax=ax)
    return plot


def next_frequencies(sampled, grid):
    """One step of the peak search: the grid frequencies to sample next.

    sampled: {frequency: rms} known so far (frequencies of grid); grid: the
    frequencies allowed. If the largest rms sits at the low (high) end of
    the sampled range and the grid goes on below (above), the next grid
    frequency beyond that end; nothing when the maximum is inside the
    sampled range or at the end of the grid. For a response with a single
    maximum over the grid this ends at the maximum of the whole grid.
    """
    grid = sorted(float(f) for f in grid)
    freqs = sorted(float(f) for f in sampled)
    if not freqs or any(f not in grid for f in freqs):
        raise ValueError(f"sampled frequencies {freqs} must be a non-empty subset of the grid {grid}")
    best = _argmax(sampled)
    k = grid.index(best)
    out = []
    if best == freqs[0] and k > 0:
        out.append(grid[k - 1])
    if best == freqs[-1] and k < len(grid) - 1:
        out.append(grid[k + 1])
    return [f for f in out if f not in freqs]


def _argmax(sampled):
    """The frequency of the largest rms (the lowest frequency on ties; NaN, a point
    without a steady state, never counts as the largest)."""
    finite = [f for f in sorted(sampled) if np.isfinite(sampled[f])]
    if not finite:
        raise ValueError(f"no finite rms among the sampled frequencies {sorted(sampled)}")
    return max(finite, key=lambda f: (sampled[f], -f))


def peak_search(rms_at, grid, start):
    """Largest rms of a single-peaked response over a frequency grid, with few points.

    rms_at(frequencies) -> rms per frequency (one call per round); start:
    the first round (a subset of grid); then :func:`next_frequencies` until
    it returns nothing. Returns (peak frequency, peak rms, {f: rms} sampled).
    """
    sampled = {}
    todo = sorted(float(f) for f in start)
    while todo:
        sampled.update(zip(todo, (float(v) for v in rms_at(todo))))
        todo = next_frequencies(sampled, grid)
    best = _argmax(sampled)
    return best, sampled[best], sampled


def _does_not_fit(cfg, progress, store=None):
    """Why the bed of cfg cannot be prepared, or None if it can.

    Settles the first cavity's bed (refdem.run.packing.settled_packing, cached,
    so the run that follows reuses it) at the run's time step. Two verdicts
    leave a radius out of a figure, packing's BedNotPrepared with its reason:
    the settled grains do not fit under the lid, or the bed does not come to
    rest within packing's SETTLE_MAX_TIME (grains still rolling over the
    surface of a tall bed). Packing caches only beds that
    settle and fit; with ``store`` (a directory, the figures' store of
    points) a verdict is kept there as unfit-<point id>.txt, named by the
    hash of the configuration and of the simulator's code like the points,
    so a later run does not settle that bed again.
    """
    from refdem.run.packing import settled_packing
    verdict = Path(store) / f"unfit-{point_id(cfg)}.txt" if store is not None else None
    if verdict is not None and verdict.exists():
        return verdict.read_text()
    try:   # progress: packing's settling bar and its lines (logger refdem.run.packing)
        settled_packing(cfg, cavity_index=0, dt=cfg.time_step(), progress=True if progress else None)
    except BedNotPrepared as exc:
        if verdict is not None:
            verdict.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(verdict, str(exc))
        return str(exc)
    return None


def _bed_verdicts(beds, executor, progress, store):
    """{key: why the bed of beds[key] cannot be prepared, or None} (:func:`_does_not_fit`).

    With an executor the beds are settled in parallel on its workers (each
    settled bed lands in packing's cache on disk, where the sweeps that
    follow find it), and each verdict is reported as it arrives; without
    one, in this process, with packing's progress lines.
    """
    if executor is None:
        verdicts = {key: _does_not_fit(cfg, progress, store=store) for key, cfg in beds.items()}
    else:
        if progress:
            log.info(f"preparing {len(beds)} beds (settled in parallel; cached beds load at once)")
        futures = {executor.submit(_does_not_fit, cfg, False, store): key
                   for key, cfg in beds.items()}
        verdicts = {}
        for k, fut in enumerate(as_completed(futures), 1):
            verdicts[futures[fut]] = fut.result()
            if progress:
                log.info(f"bed {k}/{len(beds)} checked: {futures[fut][0]}, R = {futures[fut][1]:g} m")
    for (label, R), why in verdicts.items():
        if why and progress:
            log.info(f"{label}: R = {R:g} m left out: {why}")
    return verdicts


def _peak_vs_radius(curves):
    """Per curve and cavity radius: the largest rms over the paper's frequency grid (found by
    :func:`peak_search` from PEAK_START) and the rms at the captions' f = 8.3 Hz.

    The search runs in rounds over all curves and radii together: a round's points (every
    (curve, R, f) that :func:`next_frequencies` asks for) are one refdem.run.sweep.sweep_points
    call, so they are batched and spread over the workers together, and a round with one
    point per curve does not leave a core idle while another curve waits. Every point run
    is listed in ``sampled.csv`` (curve, R, f, rms, its standard error, the round).

    With ``resonance_seeds`` K above the sweeps' ``seeds`` (sweep_kw, default 1), once the
    search is over, every radius's peak frequency (as found with ``seeds``) runs again with
    K seeds, all in one sweep_points call (DIR/resonance-...; the runs done load from the
    store); its row replaces the first one (the peak frequency is not searched again).
    """
    def compute(out_dir, quick, sweep_kw, progress, resonance_seeds=None):
        seeds = sweep_kw.get("seeds", 1)
        rerun = resonance_seeds is not None and resonance_seeds > seeds
        if rerun:   # one store for every round: the resonance points reuse their runs
            sweep_kw = {**sweep_kw,
                        "points_dir": sweep_kw.get("points_dir") or Path(out_dir) / "points"}
        all_radii = QUICK_RADII if quick else PAPER_RADII
        grid = QUICK_FREQUENCIES if quick else PAPER_FREQUENCIES
        start = QUICK_PEAK_START if quick else PEAK_START
        base = {label: saeki2005(**kwargs, **_numerics(quick)) for label, kwargs in curves}
        verdicts = _bed_verdicts({(label, R): cfg.replace(**{"cavities.radius": R})
                                  for label, cfg in base.items() for R in all_radii},
                                 sweep_kw.get("executor"), progress, sweep_kw.get("points_dir"))
        left_out = {label: {R: verdicts[label, R] for R in all_radii if verdicts[label, R]}
                    for label in base}
        radii = {label: [R for R in all_radii if R not in left_out[label]] for label in base}
        found = {(label, R): {} for label in base for R in radii[label]}  # -> {f: row}
        todo = {key: sorted(set(start) | {CAPTION_FREQUENCY}) for key in found}
        for rnd in range(len(grid) + 1):
            points = [({"curve": label, "cavities.radius": R, "excitation.frequency": float(f)},
                       base[label].replace(**{"cavities.radius": R, "excitation.frequency": float(f)}))
                      for (label, R), fs in todo.items() for f in fs]
            if not points:
                break
            if progress:
                log.info(f"peak search, round {rnd}: {len(points)} points")
            # named by the points' ids (configuration + simulator code): a changed simulator
            # gets a new directory instead of a "different sweep" error in the old one
            tag = hashlib.sha256(" ".join(point_id(p[1], sweep_kw.get("backend"))
                                          for p in points).encode()).hexdigest()[:8]
            res = sweep_points(points, progress=progress,
                               out=Path(out_dir) / f"round{rnd}-{len(points)}points-{tag}", **sweep_kw)
            for (changes, cfg), row in zip(points, res.rows):
                found[changes["curve"], cfg.cavities.radius][cfg.excitation.frequency] = {
                    **row, "round": rnd}
            todo = {key: next_frequencies({f: r["rms_x"] for f, r in rows.items() if f in grid},
                                          grid) for key, rows in found.items()}
        peaks = {key: _argmax({f: r["rms_x"] for f, r in rows.items() if f in grid})
                 for key, rows in found.items()}
        if rerun and peaks:
            points = [({"curve": label, "cavities.radius": R, "excitation.frequency": f},
                       base[label].replace(**{"cavities.radius": R, "excitation.frequency": f}))
                      for (label, R), f in peaks.items()]
            if progress:
                log.info(f"peak search: the {len(points)} peaks with {resonance_seeds} seeds")
            tag = hashlib.sha256(" ".join(point_id(p[1], sweep_kw.get("backend"))
                                          for p in points).encode()).hexdigest()[:8]
            res = sweep_points(points, progress=progress,
                               out=Path(out_dir) / f"resonance-{len(points)}points-{tag}",
                               **{**sweep_kw, "seeds": resonance_seeds})
            for (changes, cfg), row in zip(points, res.rows):
                rows = found[changes["curve"], cfg.cavities.radius]
                f = cfg.excitation.frequency
                rows[f] = {**row, "round": rows[f]["round"]}
        _write_sampled(Path(out_dir) / "sampled.csv", found)
        data = {"curves": [], "caption_frequency": CAPTION_FREQUENCY, "grid": list(grid)}
        for label in base:
            curve = {"label": label, "R": list(radii[label]), "peak_rms": [],
                     "peak_rms_stderr": [], "peak_rms_seed_sd": [], "peak_n_seeds": [],
                     "peak_frequency": [], "caption_rms": [], "caption_rms_stderr": [],
                     "caption_rms_seed_sd": [], "caption_n_seeds": [], "peak_settled": [],
                     "caption_settled": [], "peak_duration": [], "caption_duration": [],
                     "sampled": [],
                     "left_out": {f"{R:g}": why for R, why in left_out[label].items()}}
            for R in radii[label]:
                rows = found[label, R]
                f_peak = peaks[label, R]
                curve["peak_frequency"].append(f_peak)
                for what, f in (("peak", f_peak), ("caption", CAPTION_FREQUENCY)):
                    curve[f"{what}_rms"].append(rows[f]["rms_x"])
                    curve[f"{what}_rms_stderr"].append(rows[f]["rms_x_stderr"])
                    curve[f"{what}_rms_seed_sd"].append(rows[f]["rms_x_seed_sd"])
                    curve[f"{what}_n_seeds"].append(rows[f]["n_seeds"])
                    curve[f"{what}_settled"].append(rows[f].get("settled"))
                    curve[f"{what}_duration"].append(rows[f].get("duration"))
                curve["sampled"].append({"frequency": sorted(rows),
                                         "rms_x": [rows[f]["rms_x"] for f in sorted(rows)]})
            data["curves"].append(curve)
        return data
    return compute


#: Columns of a peak figure's sampled.csv.
SAMPLED_COLUMNS = ("curve", "R", "frequency", "rms_x", "rms_x_stderr", "settled",
                   "energy_relative_residual", "round", "rms_x_seed_sd", "n_seeds")


def _write_sampled(path, found):
    """Every point of a peak search, one row each: found {(curve, R): {f: sweep row}}."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_table(path, [{**rows[f], "curve": label, "R": R, "frequency": f}
                       for (label, R), rows in found.items() for f in sorted(rows)],
                names=SAMPLED_COLUMNS)


def _plot_peak(title):
    def plot(data, path=None, ax=None):
        fig, axes = _subplots(1, 2, figsize=(10, 4.2), sharey=True, ax=ax)
        for k, c in enumerate(data["curves"]):
            R = 1e3 * np.asarray(c["R"])
            axes[0].errorbar(R, 1e3 * np.asarray(c["peak_rms"]),
                             yerr=1e3 * np.nan_to_num(np.asarray(c["peak_rms_stderr"], float)),
                             fmt="o-", color=f"C{k}", capsize=2, label=c["label"])
            axes[1].errorbar(R, 1e3 * np.asarray(c["caption_rms"]),
                             yerr=1e3 * np.nan_to_num(np.asarray(c["caption_rms_stderr"], float)),
                             fmt="s--", color=f"C{k}", capsize=2, label=c["label"])
        axes[0].set_title("largest rms over the frequency grid", fontsize=9)
        axes[1].set_title(f"rms at f = {data['caption_frequency']:g} Hz (the captions' f)",
                          fontsize=9)
        axes[0].set_ylabel("rms of x (mm)")
        for panel in axes:
            panel.set_xlabel("cavity radius R (mm)")
            panel.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        _suptitle(fig, title, ax)
        return _save(fig, path, ax=ax)
    return plot


def _response_figure(name, title, curves, description, default_seeds=1):
    return Figure(name, title, description,
                  compute=lambda out, quick, kw, prog, resonance_seeds=None: _response_curves(
                      out, quick, kw, prog, curves, resonance_seeds),
                  plot=lambda data, path=None, ax=None: _plot_response(data, path, title, ax=ax),
                  ensembles=True, resonance=True, default_seeds=default_seeds)


FIGURES = {
    "fig2": Figure("fig2", "zeta versus R", "zeta(r, R) of Eq. (11), exact Hertz, r = 3 mm.",
                   _zeta_data, _plot_fig2),
    "fig3": Figure("fig3", "stiffness versus R", "Side-wall and flat-wall Hertz constants, "
                   "K_pw = 1.3e7 N/m^1.5 (Table 1) for the flat wall.", _zeta_data, _plot_fig3),
    "fig6": Figure("fig6", "time history", "x(t) in the steady state, a = 1 mm, f = 8.3 Hz, "
                   "5 cavities, lambda = 0.098 (reduced model).", _time_history, _plot_fig6,
                   ensembles=True),
    "fig7": _response_figure("fig7", "Fig. 7: a = 1 mm, 4 cavities, lambda = 0.098",
                             [("4 cavities, lambda 0.098", dict(n_cavities=4, mass_ratio=0.098))],
                             "rms of x versus f."),
    "fig8": _response_figure("fig8", "Fig. 8: a = 1 mm, 5 cavities",
                             [("lambda 0.058", dict(mass_ratio=0.058)),
                              ("lambda 0.098", dict(mass_ratio=0.098))], "rms of x versus f."),
    "fig9": _response_figure("fig9", "Fig. 9: a = 0.5 mm, 5 cavities, lambda = 0.098",
                             [("a 0.5 mm", dict(amplitude=0.0005))],
                             "rms of x versus f; 3 seeds per point by default (its seed "
                             "scatter is twice the one-seed error bar's 0.6 %).",
                             default_seeds=3),
    "fig10": Figure("fig10", "snapshots, lambda = 0.058", "Grains in one cavity over the last "
                    "period, side view (x-y), 5 cavities, R = 0.03 m.", _snapshots(0.058),
                    _plot_snapshots("Fig. 10: lambda = 0.058, R = 0.03 m")),
    "fig11": Figure("fig11", "snapshots, lambda = 0.098", "As fig10 with lambda = 0.098.",
                    _snapshots(0.098), _plot_snapshots("Fig. 11: lambda = 0.098, R = 0.03 m")),
    "fig12": _response_figure("fig12", "Fig. 12: a = 1 mm, 3 cavities, R = 0.03 m",
                              [("lambda 0.058", dict(n_cavities=3, mass_ratio=0.058)),
                               ("lambda 0.098", dict(n_cavities=3, mass_ratio=0.098))],
                              "rms of x versus f."),
    "fig13": _response_figure("fig13", "Fig. 13: a = 1 mm, 3 cavities, R = 0.038 m",
                              [("lambda 0.058", dict(n_cavities=3, mass_ratio=0.058, radius=0.038)),
                               ("lambda 0.098", dict(n_cavities=3, mass_ratio=0.098, radius=0.038))],
                              "rms of x versus f."),
    "fig14": Figure("fig14", "peak rms versus R", "Largest rms over the frequency grid (peak "
                    "search) and rms at 8.3 Hz versus R, 3 and 5 cavities, both mass ratios.",
                    _peak_vs_radius([(f"{n} cavities, lambda {lam}", dict(n_cavities=n, mass_ratio=lam))
                                     for n in (3, 5) for lam in (0.058, 0.098)]),
                    _plot_peak("Fig. 14: a = 1 mm"), ensembles=True, resonance=True),
    "fig15": Figure("fig15", "peak rms versus R per cavity count", "Largest rms over the frequency "
                    "grid (peak search) and rms at 8.3 Hz versus R for 3, 4 and 5 cavities (the "
                    "paper's unit numbers), lambda = 0.098.",
                    _peak_vs_radius([(f"{n} cavities", dict(n_cavities=n, mass_ratio=0.098))
                                     for n in (3, 4, 5)]),
                    _plot_peak("Fig. 15: a = 1 mm, lambda = 0.098"), ensembles=True,
                    resonance=True),
}


def figure_seeds(name, seeds=None, resonance_seeds=None,
                 names=("make_figure seeds", "make_figure resonance_seeds"),
                 quick=False) -> tuple:
    """(seeds, resonance seeds) of figure ``name`` for :func:`make_figure`, checked.

    seeds: an int >= 1 (refdem.run.sweep.check_seeds; None: the figure's
    ``default_seeds``, 1 for a quick figure); resonance_seeds: an int >= seeds (None:
    seeds). A figure whose data come from no sweep (fig2, fig3: no simulation;
    fig10, fig11: one bed's snapshots) takes only seeds = 1, and one without
    resonance points (fig6) only resonance_seeds = seeds: a ParameterError (ValueError)
    otherwise, naming the argument (as ``names`` says: refdem figure names its
    options), its value and what is allowed.
    """
    seeds_name, resonance_name = names
    fig = FIGURES.get(name)
    if seeds is None:
        seeds = fig.default_seeds if fig is not None and not quick else 1
    seeds = check_seeds(seeds, seeds_name)
    resonance = seeds if resonance_seeds is None else check_seeds(resonance_seeds,
                                                                  resonance_name)

    def refuse(field, value, message, allowed):
        raise ParameterError(f"{field} = {value} {message}", field=field, value=value,
                             allowed=allowed)
    if resonance < seeds:
        allowed = f"an integer >= {seeds_name} ({seeds})"
        refuse(resonance_name, resonance, f"is out of range: must be {allowed}", allowed)
    if fig is not None and not fig.ensembles and seeds > 1:
        refuse(seeds_name, seeds, f"is not allowed for {name}: must be 1 (its data come from "
               "no sweep)", "1")
    if fig is not None and not fig.resonance and resonance > seeds:
        refuse(resonance_name, resonance, f"is not allowed for {name}: must be {seeds_name} "
               f"({seeds}): it has no resonance points", f"{seeds}")
    return seeds, resonance


def check_figure_outputs(name, out_dir, quick=False, backend=None, seeds=None,
                         resonance_seeds=None) -> Path:
    """The directory a figure is written to (out_dir/NAME[-quick][-BACKEND][-seedsN]
    [-resonanceK]: -seedsN with seeds N >= 2, -resonanceK with resonance_seeds K > N),
    made and checked with the files NAME.png and NAME.json in it (refdem.run.files: an
    OutputError, a ValueError, if one cannot be written)."""
    # another backend's figure in its own directory (its points, in the shared store, are
    # named by the backend too: refdem.run.sweep.point_id)
    tag = "" if backend is None else "-" + re.sub(r"[^A-Za-z0-9_.-]", "_", backend_label(backend))
    # ... and so is a figure of seed ensembles (whose sweeps list other points)
    seeds, resonance = figure_seeds(name, seeds, resonance_seeds, quick=quick)
    tag += (f"-seeds{seeds}" if seeds > 1 else "") + (
        f"-resonance{resonance}" if resonance > seeds else "")
    out = Path(out_dir) / (name + ("-quick" if quick else "") + tag)
    check_output_dir(out, "--out")
    for suffix in (".json", ".png"):
        check_output_file(out / f"{name}{suffix}", "--out")
    return out


def make_figure(name, out_dir, quick=False, executor=None, progress=True, max_batch=None,
                backend=None, seeds=None, resonance_seeds=None):
    """Compute (or resume) and draw one figure; writes NAME.png and NAME.json in out_dir.

    executor, max_batch, backend (refdem.run.backend.resolve_backend) and seeds (runs
    per point at packing seeds + 0, ..., seeds-1: the rms drawn is their mean, its error
    bar the between-seed standard error; refdem.run.sweep) are passed to every
    refdem.run.sweep.sweep the figure runs (default: the figure's ``default_seeds``, 3
    for Fig. 9 and 1 for the others; 1 when quick). resonance_seeds (default: seeds): the
    resonance points of the response curves and of the peak search run with that many
    seeds in all, once the sweeps with ``seeds`` are done (the module docstring). The
    checks of :func:`figure_seeds`; the output directory of
    :func:`check_figure_outputs`.
    """
    if name not in FIGURES:
        raise ValueError(f"figure = {name!r} is not allowed: must be one of {sorted(FIGURES)}")
    fig = FIGURES[name]
    seeds, resonance = figure_seeds(name, seeds, resonance_seeds, quick=quick)
    backend = resolve_backend(backend)
    out = check_figure_outputs(name, out_dir, quick, backend, seeds, resonance)  # before any point
    if progress:
        ensemble = (f", {seeds} seeds" if seeds > 1 else "") + (
            f", {resonance} at resonance" if resonance > seeds else "")
        log.info(f"{name}: {fig.title} ({'quick' if quick else 'paper resolution'}{ensemble}) -> "
                 f"{out}")
    # one store of points for every figure under out_dir: a point (named by the hash of its
    # configuration and of the simulator's code) computed for one figure serves all others
    sweep_kw = {"executor": executor, "points_dir": Path(out_dir) / "points", "backend": backend,
                "seeds": seeds}
    if max_batch is not None:
        sweep_kw["max_batch"] = max_batch
    extra = {"resonance_seeds": resonance} if fig.resonance else {}
    data = fig.compute(out, quick, sweep_kw, progress, **extra)
    # the file also says what computed it and in which units (the data returned does not)
    made_by = {**provenance(), "backend": backend_label(backend)}
    atomic_write_text(out / f"{name}.json", json.dumps(
        {**data, "provenance": made_by, "units": FIGURE_UNITS}, default=float))
    table = figure_table(data)
    if table:
        atomic_write_text(out / f"{name}.md", table)
    fig.plot(data, out / f"{name}.png")
    return out / f"{name}.png", data


def _cell(rms, err, n_seeds, duration, settled):
    """'13.85 +- 0.08 (3 seeds, 13.5 s)' (mm; ', not steady' when the test failed)."""
    if rms is None or not np.isfinite(rms):
        return "-"
    text = f"{1e3 * rms:.2f} +- {1e3 * err:.2f}" if err is not None and np.isfinite(err) \
        else f"{1e3 * rms:.2f}"
    notes = [f"{n_seeds} seed{'s' if n_seeds != 1 else ''}"] if n_seeds is not None else []
    if duration is not None and np.isfinite(duration):
        notes.append(f"{duration:.1f} s")
    if settled is False:
        notes.append("not steady")
    return text + (f" ({', '.join(notes)})" if notes else "")


def figure_table(data) -> str:
    """A figure's data (NAME.json) as Markdown: a response figure's rms of x per
    frequency and curve, a peak figure's peak frequency, peak rms and rms at the captions'
    frequency per radius and curve; each rms (mm) +- its reported error with its seeds, how
    long it ran and whether it is steady. '' for a figure without curves (Figs. 2-3, 6,
    10-11). Written as NAME.md beside NAME.json; ``python -m refdem.figures.paper NAME.json``
    prints it again."""
    curves = data.get("curves") or []
    if not curves:
        return ""
    def col(c, key, i, default=None):
        values = c.get(key)
        return values[i] if values is not None and i < len(values) else default
    if "frequency" in curves[0]:
        freqs = sorted({f for c in curves for f in c["frequency"]})
        lines = ["| f (Hz) | " + " | ".join(f"rms x, {c['label']} (mm)" for c in curves) + " |",
                 "|---|" + "---|" * len(curves)]
        for f in freqs:
            cells = []
            for c in curves:
                if f not in c["frequency"]:
                    cells.append("-")
                    continue
                i = c["frequency"].index(f)
                cells.append(_cell(c["rms_x"][i], col(c, "rms_x_stderr", i), col(c, "n_seeds", i),
                                   col(c, "duration", i), col(c, "settled", i)))
            lines.append(f"| {f:g} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"
    cap = data.get("caption_frequency")
    lines = [f"| curve | R (mm) | peak f (Hz) | peak rms x (mm) | rms x at {cap:g} Hz (mm) |",
             "|---|---|---|---|---|"]
    for c in curves:
        for i, R in enumerate(c["R"]):
            peak = _cell(c["peak_rms"][i], col(c, "peak_rms_stderr", i), col(c, "peak_n_seeds", i),
                         col(c, "peak_duration", i), col(c, "peak_settled", i))
            at = _cell(c["caption_rms"][i], col(c, "caption_rms_stderr", i),
                       col(c, "caption_n_seeds", i), col(c, "caption_duration", i),
                       col(c, "caption_settled", i))
            lines.append(f"| {c['label']} | {1e3 * R:g} | {c['peak_frequency'][i]:g} | {peak} | {at} |")
    return "\n".join(lines) + "\n"


def _pm(rms, err):
    """'13.85 +- 0.08' (mm) from values in m; '-' for a missing value."""
    if rms is None or not np.isfinite(rms):
        return "-"
    return f"{1e3 * rms:.2f}" + (f" +- {1e3 * err:.2f}" if err is not None and np.isfinite(err) else "")


def figure_comparison(new, old) -> str:
    """Two runs of one figure (NAME.json data, e.g. run until steady against the 3 s runs)
    compared in Markdown: per curve, a response figure's peak (frequency, rms +- error)
    in each and every frequency's ratio new/old with the difference in combined errors
    (z = (new - old) / sqrt(err_new^2 + err_old^2)); a peak figure's peak frequency and
    rms per radius in each. Curves are matched by label. ``python -m refdem.figures.paper
    NEW.json --against OLD.json`` prints it."""
    old_curves = {c["label"]: c for c in old.get("curves") or []}
    lines = []
    for c in new.get("curves") or []:
        o = old_curves.get(c["label"])
        if o is None:
            lines.append(f"{c['label']}: not in the older run")
            continue
        err_new = c.get("rms_x_stderr") or c.get("peak_rms_stderr") or []
        if "frequency" in c:
            def peak(cv):
                i = int(np.nanargmax(cv["rms_x"]))
                errs = cv.get("rms_x_stderr") or [None] * len(cv["rms_x"])
                return cv["frequency"][i], _pm(cv["rms_x"][i], errs[i])
            (fn, pn), (fo, po) = peak(c), peak(o)
            lines += [f"**{c['label']}**: peak {pn} mm at {fn:g} Hz (older: {po} mm at {fo:g} Hz)",
                      "", "| f (Hz) | rms x (mm) | older (mm) | new / older | z |",
                      "|---|---|---|---|---|"]
            errs_o = o.get("rms_x_stderr") or [None] * len(o["rms_x"])
            for i, f in enumerate(c["frequency"]):
                if f not in o["frequency"]:
                    continue
                j = o["frequency"].index(f)
                rn, ro = c["rms_x"][i], o["rms_x"][j]
                en = err_new[i] if i < len(err_new) else None
                z = ((rn - ro) / np.hypot(en, errs_o[j])
                     if en is not None and errs_o[j] is not None else float("nan"))
                lines.append(f"| {f:g} | {_pm(rn, en)} | {_pm(ro, errs_o[j])} | "
                             f"{rn / ro:.3f} | {z:+.1f} |")
        else:
            lines += [f"**{c['label']}**", "", "| R (mm) | peak f (Hz) | peak rms x (mm) | "
                      "older peak f (Hz) | older peak rms x (mm) | new / older |",
                      "|---|---|---|---|---|---|"]
            errs_o = o.get("peak_rms_stderr") or [None] * len(o["R"])
            for i, R in enumerate(c["R"]):
                if R not in o["R"]:
                    continue
                j = o["R"].index(R)
                en = err_new[i] if i < len(err_new) else None
                lines.append(f"| {1e3 * R:g} | {c['peak_frequency'][i]:g} | "
                             f"{_pm(c['peak_rms'][i], en)} | {o['peak_frequency'][j]:g} | "
                             f"{_pm(o['peak_rms'][j], errs_o[j])} | "
                             f"{c['peak_rms'][i] / o['peak_rms'][j]:.3f} |")
        lines.append("")
    return "\n".join(lines)


def seed_scatter(named_data) -> dict:
    """The between-seed scatter of the figures' multi-seed points, pooled.

    ``named_data``: (name, NAME.json data) pairs. Every point run at n >= 2 seeds (a
    response curve's ``rms_x_seed_sd``; a peak figure's ``peak_rms_seed_sd``) gives its
    relative sample sd s = sd / rms with n - 1 degrees of freedom; the pooled relative
    scatter of one run is sqrt(sum (n - 1) s^2 / sum (n - 1)) (each point's own mean
    removed), with its 95 % interval from the chi-square distribution of nu = sum (n - 1)
    degrees of freedom (the seeds independent, the scatter Gaussian and the same
    everywhere: pooling resonance and off-resonance points, the interval is too narrow
    where the scatter varies). A point two figures or curves share (the same rms, sd and
    n: Figs. 14 and 15 have two curves in common, and a radius's peak may be a point of
    Fig. 12 or 13) counts once; two runs of one point with different seed counts (3
    seeds in one file, 5 in another, the first 3 the same) are not recognised: give
    files that do not overlap so. Response curves' points and peak figures' peaks are
    pooled; a peak figure's caption-frequency points are not.

    What it measures: each run's rms differs from another bed's by the between-bed
    scatter and by the run's own noise over its window, and the sd between seeds holds
    both. A one-seed point's error bar (refdem.run.sweep) is hypot(its run error,
    refdem.run.analysis.SEED_SCATTER x rms), never below SEED_SCATTER (0.6 %, from 16 s
    runs): a pooled value at or below it says such error bars are not too small; one far
    above both it and the runs' own errors says they are.

    Returns {"points": [(name, curve label, "f" or "R", f (Hz) or R (m), n, s)], "shared":
    the points left out as another file's, "pooled": s_pooled, "dof": nu, "interval": (low,
    high)}; pooled NaN when no point has two seeds. s and the pooled values relative (1)."""
    points, seen, shared = [], set(), 0
    for name, data in named_data:
        for c in data.get("curves") or []:
            if "frequency" in c:
                kind, xs, rms = "f", c["frequency"], c["rms_x"]
                sd, ns = c.get("rms_x_seed_sd"), c.get("n_seeds")
            else:
                kind, xs, rms = "R", c["R"], c["peak_rms"]
                sd, ns = c.get("peak_rms_seed_sd"), c.get("peak_n_seeds")
            if sd is None or ns is None:
                continue
            for x, q, d, n in zip(xs, rms, sd, ns):
                if (n is None or n < 2 or d is None or q is None or not np.isfinite(d)
                        or not np.isfinite(q) or q == 0):
                    continue
                key = (q, d, n)     # the same runs: a figure's peak may be another's point
                if key in seen:
                    shared += 1
                    continue
                seen.add(key)
                points.append((name, c["label"], kind, x, int(n), float(d) / abs(q)))
    dof = sum(p[4] - 1 for p in points)
    if dof == 0:
        return {"points": points, "shared": shared, "pooled": float("nan"), "dof": 0,
                "interval": (float("nan"), float("nan"))}
    from scipy.stats import chi2          # lazily: import refdem stays light
    pooled = float(np.sqrt(sum((p[4] - 1) * p[5] ** 2 for p in points) / dof))
    interval = (pooled * float(np.sqrt(dof / chi2.ppf(0.975, dof))),
                pooled * float(np.sqrt(dof / chi2.ppf(0.025, dof))))
    return {"points": points, "shared": shared, "pooled": pooled, "dof": dof,
            "interval": interval}


def seed_scatter_table(summary) -> str:
    """:func:`seed_scatter`'s result in Markdown: one row per multi-seed point (relative sd
    in %), then the pooled scatter with its 95 % interval."""
    lines = ["| file | curve | point | seeds | seed sd / rms |", "|---|---|---|---|---|"]
    for name, label, kind, x, n, s in summary["points"]:
        where = f"{x:g} Hz" if kind == "f" else f"R = {1e3 * x:g} mm (peak)"
        lines.append(f"| {name} | {label} | {where} | {n} | {100 * s:.2f} % |")
    lo, hi = summary["interval"]
    lines += ["", f"pooled over {len(summary['points'])} points ({summary['dof']} degrees of "
              f"freedom; {summary['shared']} repeated points, shared by two curves or "
              f"files, counted once): "
              f"{100 * summary['pooled']:.2f} % (95 %: {100 * lo:.2f}-{100 * hi:.2f} %)"]
    return "\n".join(lines) + "\n"


_USAGE = ("usage: python -m refdem.figures.paper NAME.json [--against OLDER.json]\n"
          "       python -m refdem.figures.paper --seed-scatter NAME.json [NAME.json ...]")

if __name__ == "__main__":    # python -m refdem.figures.paper NAME.json [--against OLD.json]
    args = sys.argv[1:]
    if args in (["-h"], ["--help"]):
        print(_USAGE + "\nprints a figure's data file as a Markdown table, its ratios to an "
              "older one, or the pooled between-seed scatter of the files' multi-seed points")
    elif args[:1] == ["--seed-scatter"] and len(args) >= 2:
        print(seed_scatter_table(seed_scatter(
            (Path(a).name, json.loads(Path(a).read_text())) for a in args[1:])), end="")
    elif len(args) == 1 and not args[0].startswith("-"):
        print(figure_table(json.loads(Path(args[0]).read_text())), end="")
    elif len(args) == 3 and args[1] == "--against":
        print(figure_comparison(json.loads(Path(args[0]).read_text()),
                                json.loads(Path(args[2]).read_text())), end="")
    else:
        sys.exit(_USAGE)
