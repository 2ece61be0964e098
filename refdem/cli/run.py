"""``refdem run``: the main job.

Simulates the paper's Fig. 6 case (refdem.model.presets.saeki2005: a = 0.001 m,
f = 8.3 Hz, 5 cavities, lambda = 0.098, R = H = 0.03 m, reduced model) or any
configuration given by ``--config``, ``--set`` and the shortcut options
(refdem.cli.config_args); prints the configuration, the steady-state rms of x
and x - u, the rms of the primary system alone for comparison
(:func:`refdem.run.analysis.linear_response`) and the energy balance; writes
``run.npz`` (:meth:`refdem.run.simulate.SimulationResult.save`) and ``run.png``
(:func:`refdem.figures.plotting.plot_time_history`) into ``--out``. During the
run its whole state is saved every ``--checkpoint-every`` seconds of wall
time and when it is interrupted (Ctrl-C, SIGTERM) to ``run.partial.npz``
(refdem.run.checkpoint; removed when the run completes): the same command
continues it, bit-identically. ``--out`` is checked and locked before
anything runs (refdem.run.files). Exit status: 0
done, 1 the simulation stopped (a guard of refdem.run.simulate, or settling
failed), 2 bad input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path

import numpy as np

from refdem import __version__
from refdem.cli.backend_args import add_backend_arg, backend_from_args
from refdem.cli.times import quoted_times, slower_on, times_measured_on
from refdem.cli.config_args import (QUICK, SHORTCUTS, ConfigError, add_config_args,
                                    add_dump_config_arg, bed_not_prepared, build_config,
                                    cache_warning, dest, directory_name, dump_config,
                                    time_step_warning)

HELP = "the main job: simulate the damper (Fig. 6 by default)"

DESCRIPTION = """\
Simulate the multi-unit particle damper of Saeki (2005) and report its response.

Without options this is the paper's Fig. 6 case: support amplitude a = 0.001 m,
f = 8.3 Hz, 5 cavities of R = H = 0.03 m, mass ratio lambda = 0.098 (192 acrylic
grains of d = 6 mm per cavity), Table 1 contact laws, reduced model (one cavity
simulated, its force on the primary times 5), 3 s of shaking. It takes {run_cold}
the first time (settling included), {run} with the packing cached, {run_fast} with
--backend fast; --quick is a smoke test of {quick_cold} ({quick} cached). Times
measured by tests/maintenance/times.py in a checkout ({where}; docs/performance.md).{slower}

The grains are first settled under gravity (settled packings are cached in
$REFDEM_CACHE or ~/.cache/refdem), then the support is shaken. A progress bar
goes to stderr. The run prints the configuration, the steady-state rms of the
primary displacement x (with one run's standard error) and of x - u, the rms
of the primary system alone for comparison (linear steady state without
grains, and with the grains as a rigid added mass), and the energy balance
(work of the support, dissipation by the dashpot and by normal damping and
friction between particles (pp) and at the walls (pw), the change of energy
and the residual).

Steady window: chosen by the stationarity test (refdem.run.analysis.stationarity;
docs/validation.md, "When is a run steady?") on the mean square of x over each
whole excitation period. The transient is cut at the MSER point (the cut that
minimises the squared standard error of the mean of what is kept), searched
over the first half of the run (a cut at the end of that search: the
transient is not over). The window, from there to the last whole period, is
steady when it holds at least 12 whole periods (and 6 independent ones, with
the period-to-period autocorrelation), lasts at least one free decay time 2M/c
of the primary system (3.01 s for the paper's), has no significant trend and
its two halves agree (|z| < 2 for both), so the default 3 s run (2.89 s of
whole periods at 8.3 Hz) cannot pass. A window that fails is reported as NOT
steady, with the reason: run longer, or use --duration auto,
which extends the run in 0.5 s chunks until the test passes and the rms's
relative error is at most --rms-target (default 1 %), at most --max-duration
(default 20 s). --set numerics.transient=T starts the window at T (rounded up
to a whole period) instead of the MSER cut; the test still judges it. The
prescribed model (x = u imposed: nothing to judge) drops the first half of
the run, rounded up to whole periods.

Files written into --out DIR:
  run.npz          the whole result (time histories x, u, grain force, the
                   particles at the start and the end, energy ledger,
                   configuration); load with refdem.run.simulate.SimulationResult.load
  run.png          x(t) over the last periods (like the paper's Fig. 6) with
                   u(t) and the primary alone, and the whole run with its transient
  run.partial.npz  the run's whole state, saved every --checkpoint-every
                   seconds and when the run is interrupted (Ctrl-C, SIGTERM);
                   the same command continues from it, with the result an
                   uninterrupted run gives (a partial run of another
                   configuration is refused: --restart discards it); removed
                   when the run completes
  run.stopped.npz  what was recorded up to a guard's stop (SimulationResult.load)
  .refdem.lock     held while the run writes into DIR: a second refdem run
                   with the same --out is refused

Configuration: start from the preset (or --config), then --quick, the
shortcut options and --set, in that order; later ones win. Any field can be
set with --set SECTION.FIELD=VALUE (sections: primary, excitation, cavities,
particle, contacts, filling, numerics; see --dump-config - for all fields).
A bad value is refused before anything runs (exit status 2), with a one-line
message naming the field, the value, the allowed range and the option that
set it."""

EPILOG = """\
examples:
  refdem run --quick
      a smoke test (40 grains per cavity, 0.3 s)
  refdem run --frequency 9.0 --set contacts.particle_wall.alpha=0.1 --out f9
      the Fig. 6 case at 9 Hz with more particle-wall damping, files in f9/
  refdem run --model full --cavities 4 --dump-config four.json
  refdem run --config four.json --seed 2 --no-progress
      save a configuration (all cavities simulated), then run it with another seed

exit status: 0 done, 1 the simulation stopped (a guard of the run or the
settling of the grains; its message says why and what to change), 2 bad
input, 130 interrupted."""
DESCRIPTION = DESCRIPTION.format(**quoted_times(), where=times_measured_on(),
                                 slower=slower_on())
# the paragraph with the measured times (the one naming tests/maintenance/times.py), filled again:
# their lengths vary with the measurement; a date is never split at its hyphens
DESCRIPTION = "\n\n".join(
    textwrap.fill(" ".join(par.split()), width=79, break_on_hyphens=False,
                  break_long_words=False) if "tests/maintenance/times.py" in par else par
    for par in DESCRIPTION.split("\n\n"))

QUICK_HELP = ("a short smoke test: 40 grains per cavity (lambda about 0.02) and 0.3 s of "
              "shaking ({quick_cold} with settling, {quick} cached; tests/maintenance/times.py in a checkout); the "
              "primary system is still in its transient, so the rms is not the paper's; other "
              "options override it").format(**quoted_times())

DEFAULT_OUT = "refdem-output"


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``run`` to the subparsers ``sub``."""
    p = sub.add_parser("run", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    add_dump_config_arg(add_config_args(p, QUICK_HELP))
    out = p.add_argument_group("output")
    out.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, type=directory_name,
                     help=f"output directory (default: {DEFAULT_OUT})")
    out.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    out.add_argument("--no-cache", action="store_true",
                     help="settle the grains again instead of reusing a cached packing")
    out.add_argument("--checkpoint-every", type=float, default=60.0, metavar="S",
                     help="save the run's whole state to run.partial.npz every S seconds of wall "
                          "time (default 60); an interrupted run continues from it")
    out.add_argument("--restart", action="store_true",
                     help="discard an interrupted run's run.partial.npz in --out and start afresh")
    out.add_argument("--plot-periods", type=float, default=5.0, metavar="N",
                     help="excitation periods in the top panel of run.png (default 5)")
    add_backend_arg(p)
    return p


# ---------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------

def _mm(x: float) -> str:
    return f"{1e3 * x:.4g} mm" if np.isfinite(x) else "n/a"


def format_config(config) -> str:
    """The configuration summary printed before the run."""
    p, ex, cav, part, con, num = (config.primary, config.excitation, config.cavities,
                                  config.particle, config.contacts, config.numerics)
    n = config.particles_per_cavity
    dt = config.time_step()
    dt_how = "given" if num.dt is not None else (
        f"rule t_c(v = {num.impact_speed:g} m/s)/{num.steps_per_contact:g}")
    requested = (f"requested {config.filling.mass_ratio:g}" if config.filling.mass_ratio is not None
                 else f"from {n} grains per cavity")
    model_txt = {"reduced": f"reduced (one cavity simulated, its force times N_U = {cav.count}, Eq. 3)",
                 "full": f"full (all {cav.count} cavities simulated, each with its own packing)",
                 "prescribed": "prescribed (the cavity follows x = u exactly)"}[num.model]
    steps = int(round(num.max_time / dt))
    pp, pw = con.particle_particle, con.particle_wall
    lines = [
        "configuration:",
        f"  primary system   M = {p.mass:g} kg, c = {p.damping:g} N s/m, k = {p.stiffness:g} N/m "
        f"(f_n = {p.natural_frequency:.4g} Hz, damping ratio {p.damping_ratio:.3g})",
        f"  excitation       u = a {ex.phase}(wt), a = {ex.amplitude:g} m, f = {ex.frequency:g} Hz",
        f"  cavities         {cav.count} x (R = {cav.radius:g} m, H = {cav.height:g} m)",
        f"  grains           d = {part.diameter:g} m, rho = {part.material.density:g} kg/m^3, "
        f"m = {part.mass:.4g} kg",
        f"  filling          {n} particles per cavity ({config.total_particles} in all, "
        f"{config.total_particles * part.mass:.4g} kg); realised mass ratio lambda = "
        f"{config.mass_ratio:.4f} ({requested})",
        f"  contacts         particle-particle K = {pp.stiffness:g} N/m^1.5, alpha = {pp.alpha:g}, "
        f"friction = {pp.friction:g}; particle-wall K = {pw.stiffness:g} N/m^1.5, "
        f"alpha = {pw.alpha:g}, friction = {pw.friction:g}",
        f"                   no_attraction = {con.no_attraction}, damping mass = {con.damping_mass}, "
        f"cylinder stiffness = {con.cylinder_stiffness}",
        f"  model            {model_txt}",
        f"  time             dt = {dt:.4g} s ({dt_how}), "
        + (f"duration = auto: until steady (rms error <= {100 * num.rms_target:g} %), at most "
           f"{num.max_time:g} s " if num.auto else f"duration = {num.duration:g} s ")
        + f"({'at most ' if num.auto else ''}{steps} steps, {num.max_time * ex.frequency:.4g} "
        "excitation periods), "
        f"steady window {_window_rule(config)}, seed = {num.seed}",
    ]
    return "\n".join(lines)


def _window_rule(config) -> str:
    """How the steady window is chosen (refdem.run.analysis.steady_window), in words."""
    from refdem.run.analysis import (MIN_WINDOW_DECAY_TIMES, MIN_WINDOW_PERIODS,
                                     decay_time, default_steady_start)
    transient = config.numerics.transient
    if config.numerics.model == "prescribed":
        why = "numerics.transient" if transient is not None else "prescribed model: x = u is imposed"
        return f"t >= {default_steady_start(config):.4g} s ({why})"
    decay = ("one decay time" if MIN_WINDOW_DECAY_TIMES == 1
             else f"{MIN_WINDOW_DECAY_TIMES:g} decay times")
    rules = (f"at least {MIN_WINDOW_PERIODS} periods and {decay} 2M/c = "
             f"{MIN_WINDOW_DECAY_TIMES * decay_time(config):.3g} s, no trend, halves agreeing")
    if transient is not None:
        return (f"t >= {transient:.4g} s (numerics.transient), judged by the stationarity test "
                f"({rules})")
    return ("chosen by the stationarity test (refdem.run.analysis.stationarity: MSER "
            f"truncation within the first half, {rules})")


def too_short_to_be_steady(config) -> str | None:
    """Why a fixed-duration coupled run cannot pass the stationarity test, or None: its
    whole periods (from numerics.transient, if given) last less than the shortest steady
    window, MIN_WINDOW_DECAY_TIMES decay times 2M/c (refdem.run.analysis.steady_window)."""
    import math
    from refdem.run.analysis import MIN_WINDOW_DECAY_TIMES, decay_time
    num = config.numerics
    if num.auto or num.model == "prescribed":
        return None
    period = 1.0 / config.excitation.frequency
    whole = math.floor((num.duration - (num.transient or 0.0)) / period + 1e-9) * period
    least = MIN_WINDOW_DECAY_TIMES * decay_time(config)
    if whole >= least * (1.0 - 1e-9):
        return None
    return (f"a {num.duration:g} s run has {whole:.3g} s of whole periods"
            + (" after numerics.transient" if num.transient is not None else "")
            + f", less than the shortest steady window ({least:.3g} s, 2M/c of the primary "
            "system): it will be reported NOT steady; --duration auto runs until steady")


def format_result(result) -> str:
    """The response and energy report printed after the run."""
    from refdem.run.analysis import linear_response, window_note
    cfg = result.config
    T = 1.0 / cfg.excitation.frequency
    t_end = float(result.t[-1])
    n_periods = (t_end - result.steady_start) / T
    grains = cfg.mass_ratio * cfg.primary.mass
    alone = linear_response(cfg)
    rigid = linear_response(cfg, grains)
    stop = {"steady": "; ran until steady", "max_duration":
            f"; NOT steady by --max-duration {cfg.numerics.max_time:g} s"}.get(result.stop_reason, "")
    if result.settled is True:
        how = "steady by the stationarity test" + stop
    elif result.settled is False:
        longer = "--max-duration" if cfg.numerics.auto else "--duration, or --duration auto"
        how = (f"NOT steady by the stationarity test ({result.steady_reason}): the transient may "
               f"not be over, run longer ({longer})" + stop)
    elif cfg.numerics.transient is not None:
        how = "numerics.transient"
    else:
        how = "prescribed model: x = u is imposed, from half the run"
    lines = [
        f"steady-state response (window t >= {result.steady_start:.4g} s to {t_end:.4g} s, "
        f"{n_periods:.3g} periods; {how}):",
        f"  rms x            {_mm(result.rms_x)} +- {_mm(result.rms_x_stderr)} (one run's standard error, autocorrelation included; the scatter between packing seeds is not in it: refdem sweep --seeds N)",
        f"  rms x - u        {_mm(result.rms_relative)}",
        f"  mean power dissipated by the grains: {result.mean_power:.4g} W",
    ]
    if cfg.numerics.model == "prescribed":
        lines.append("  (prescribed model: the cavity follows u, so x = u)")
    note = window_note(result)
    if note:
        lines.append(f"  note: {note}")
    from refdem.run.observers import MIN_STEPS_PER_CONTACT, steps_per_contact_at
    v_est, v_rule = result.impact_speed_estimate, cfg.numerics.impact_speed
    steps = steps_per_contact_at(cfg, v_est, result.dt)
    lines.append(f"  largest overlap {100 * result.max_overlap:.3g} % of r, as from an impact at "
                 f"{v_est:.3g} m/s (the time-step rule assumed {v_rule:g} m/s; that impact is "
                 f"resolved by {steps:.3g} steps of dt"
                 + (f"; WARNING: fewer than {MIN_STEPS_PER_CONTACT} steps per contact: "
                    + _finer_step_advice(cfg, v_est, steps, result.dt)
                    if steps < MIN_STEPS_PER_CONTACT else "")
                 + ")")
    lines += [
        "primary system alone (linear steady state of M x'' + c(x' - u') + k(x - u) = 0):",
        f"  without grains                       rms x = {_mm(alone['rms_x'])}, "
        f"rms x - u = {_mm(alone['rms_relative'])}",
        f"  grains as rigid added mass (+{grains:.4g} kg)  rms x = {_mm(rigid['rms_x'])}, "
        f"rms x - u = {_mm(rigid['rms_relative'])}",
    ]
    if cfg.numerics.model != "prescribed" and np.isfinite(result.rms_x) and alone["rms_x"] > 0:
        caveat = ("" if result.settled is not False else
                  " (the run is NOT steady: its rms is a transient's, the other two are steady "
                  "states; run longer or use --duration auto)")
        lines.append(f"  rms x with the damper / without grains = {result.rms_x / alone['rms_x']:.3g}, "
                     f"/ rigid added mass = {result.rms_x / rigid['rms_x']:.3g}{caveat}")
    led = result.ledger
    mult = cfg.cavities.count if cfg.numerics.model == "reduced" else 1
    grain_note = f", grain terms times N_U = {mult}" if mult > 1 else ""
    diss = led["dissipated"]

    def share(v):
        return f"  ({100 * v / diss:5.1f} % of D)" if diss > 0 else ""

    lines += [
        f"energy balance over the run (J{grain_note}):",
        f"  work of the support        W_in = {led['support_work']:.6g}",
        f"  primary dashpot                 {led['dashpot']:.6g}{share(led['dashpot'])}",
        f"  normal damping pp / pw          {led['damping_pp']:.6g} / {led['damping_pw']:.6g}"
        f"{share(led['damping_pp'] + led['damping_pw'])}",
        f"  friction pp / pw                {led['friction_pp']:.6g} / {led['friction_pw']:.6g}"
        f"{share(led['friction_pp'] + led['friction_pw'])}",
        f"  dissipated in all          D    = {diss:.6g}",
        f"  final - initial energy     E-E0 = {led['energy_final'] - led['energy_initial']:.6g}",
        f"  residual E - E0 - W_in + D      = {led['residual']:.3g} "
        f"(relative {led['relative_residual']:.3g})",
        f"run: {result.n_steps} steps of dt = {result.dt:.4g} s in {result.wall_time:.1f} s wall time "
        f"(backend {result.backend})",
    ]
    return "\n".join(lines)


def _check_options(args):
    """ConfigError for an output option out of range (before anything runs)."""
    import math
    if not (math.isfinite(args.checkpoint_every) and args.checkpoint_every >= 0):
        raise ConfigError(f"--checkpoint-every {args.checkpoint_every:g} is not allowed: must be a "
                          "finite number of seconds >= 0")
    if not (math.isfinite(args.plot_periods) and args.plot_periods > 0):
        raise ConfigError(f"--plot-periods {args.plot_periods:g} is not allowed: must be a finite "
                          "number of periods > 0")


def snapshot_times(config) -> tuple:
    """When run.npz keeps the particles: at the start of the shaking and at its end (s).
    A run until steady (--duration auto) ends when it is steady, at a time not known
    before: its end is added from the final state (:func:`add_final_snapshot`)."""
    return (0.0,) if config.numerics.auto else (0.0, float(config.numerics.duration))


def add_final_snapshot(result) -> None:
    """Append the particles of ``result.final_state`` (the end of the run) to its snapshots
    unless the last snapshot is already at that time, as refdem.run.observers.Snapshots
    records them (positions relative to the cavity axis, velocities, spins)."""
    state = result.final_state
    if state is None or (result.snapshots
                         and result.snapshots[-1]["t"] >= state.t - 0.5 * result.dt):
        return
    result.snapshots.append({"t": float(state.t), "pos": state.relative_positions(),
                             "vel": state.vel.copy(), "omega": state.omega.copy()})


def _partial_note(partial: Path, config, restart: bool, backend) -> str | None:
    """What to do with an interrupted run's run.partial.npz found in --out: None when it is
    this run's (the run continues from it); a note when it is unreadable, of another
    version of the simulator or backend, or discarded by --restart (it is removed: a new
    run starts); ConfigError when it holds another configuration (refused: it would be
    lost)."""
    from refdem.run import checkpoint as ck
    from refdem.run.backend import backend_code_hash, backend_label, resolve_backend
    if not partial.exists():
        return ""
    try:
        meta = ck.read_meta(partial)
    except ck.CheckpointFileError as exc:
        partial.unlink(missing_ok=True)
        why = str(exc).removesuffix("; delete it to start the run afresh")
        return f"note: {why}: removed it, starting afresh"
    if restart:
        partial.unlink(missing_ok=True)
        return f"note: --restart: the interrupted run in {partial} was discarded"
    if meta.get("configs") != [config.to_dict()]:
        diff = [d for d in ck.differences(meta, {**meta, "configs": [config.to_dict()]})][:4]
        raise ConfigError(
            f"{partial} holds an interrupted run of another configuration ({'; '.join(diff)}); "
            "run that configuration again to continue it, use another --out, or add --restart "
            "to discard it")
    b = resolve_backend(backend)
    ident = ck.identity([config], backend_label(b), backend_code_hash(b),
                        snapshot_times(config))
    if not ck.matches(meta, ident):
        partial.unlink(missing_ok=True)
        return (f"note: the interrupted run in {partial} cannot be continued "
                f"({'; '.join(ck.differences(meta, ident))}): removed, starting afresh")
    return None   # this run's: simulate continues it


def _finer_step_advice(cfg, v_est, steps, dt) -> str:
    """How to resolve an impact at ``v_est`` (m/s) by MIN_STEPS_PER_CONTACT steps: with
    numerics.dt given, a smaller dt (the steps per contact scale as 1/dt; impact_speed
    does nothing then); else a faster impact speed for the time-step rule."""
    from refdem.run.observers import MIN_STEPS_PER_CONTACT
    if cfg.numerics.dt is not None:
        return f"lower numerics.dt to {dt * steps / MIN_STEPS_PER_CONTACT:.3g} s (--dt)"
    return f"raise numerics.impact_speed to {v_est:.3g}"


def cmd_run(args) -> int:
    """``refdem run``; see the module docstring."""
    from refdem.run.files import (DirectoryInUse, DirectoryLock, OutputError, check_output_dir,
                                  check_output_file)
    try:
        config = build_config(args)
        _check_options(args)
    except ConfigError as exc:
        print(f"refdem run: error: {exc}", file=sys.stderr)
        return 2
    time_step_warning("refdem run", config)
    if args.dump_config is not None:
        return dump_config("refdem run", config, args.dump_config,
                           "run it with: refdem run --config {path}")

    try:
        backend = backend_from_args(args, "refdem run")
    except ConfigError as exc:
        print(f"refdem run: error: {exc}", file=sys.stderr)
        return 2

    out = Path(args.out)
    npz, png = out / "run.npz", out / "run.png"
    partial, stopped = out / "run.partial.npz", out / "run.stopped.npz"
    lock = DirectoryLock(out, "refdem run " + " ".join(sys.argv[2:]))
    try:   # every file the run will write, checked before it starts
        check_output_dir(out)
        for path in (npz, png, partial, stopped):
            check_output_file(path)
        lock.acquire()
    except (OutputError, DirectoryInUse) as exc:
        print(f"refdem run: error: {exc}", file=sys.stderr)
        return 2
    try:
        return _run_locked(args, config, backend, lock, npz, png, partial, stopped)
    finally:
        lock.release()


def _run_locked(args, config, backend, lock, npz, png, partial, stopped) -> int:
    """cmd_run once the output directory is checked and locked (SIGTERM is a
    KeyboardInterrupt here: refdem.cli.main)."""
    from refdem.figures.plotting import plot_time_history
    from refdem.model.errors import BedNotPrepared, SimulationError
    from refdem.run.simulate import simulate
    if lock.stale is not None:
        print(f"note: took over the stale lock of {lock.stale.get('command')} (pid "
              f"{lock.stale.get('pid')}, no longer running) in {lock.directory}", file=sys.stderr)
    cache_warning("refdem run", not args.no_cache)
    try:
        note = _partial_note(partial, config, args.restart, backend)
    except ConfigError as exc:
        print(f"refdem run: error: {exc}", file=sys.stderr)
        return 2
    title = "the paper's Fig. 6 case" if not (args.config or args.set or args.quick or any(
        getattr(args, dest(f)) is not None for f, _, _ in SHORTCUTS)) else "custom configuration"
    print(f"refdem {__version__} run: multi-unit particle damper after Saeki (2005), {title}")
    print(format_config(config))
    if args.quick and config.numerics.duration == QUICK["numerics.duration"]:
        print("note: --quick is a smoke test (few grains, a short run): the primary system is still "
              "in its transient, so the rms is not the steady state of the paper")
    else:
        short = too_short_to_be_steady(config)
        if short:
            print(f"note: {short}")
    if note:
        print(note, file=sys.stderr)
    elif note is None:
        print(f"note: {partial} holds an interrupted run of this configuration: it continues "
              "from there (add --restart to start afresh)", file=sys.stderr)
    print(flush=True)

    try:
        result = simulate(config, progress=not args.no_progress, cache=not args.no_cache,
                          checkpoint_every=args.checkpoint_every, state_file=partial,
                          snapshot_times=snapshot_times(config), backend=backend,
                          force_dt=args.force_dt)
    except KeyboardInterrupt:
        kept = (f"; the run's state is saved in {partial}: run the same command to continue it"
                if partial.exists() else " (before the shaking started: nothing to continue)")
        print(f"\nrefdem run: interrupted{kept}", file=sys.stderr)
        return 130
    except BedNotPrepared as exc:
        return bed_not_prepared("\nrefdem run", exc)
    except SimulationError as exc:
        if exc.partial:
            exc.partial[0].save(stopped)   # everything recorded up to the stop
        kept = f" (what was recorded up to the stop is in {stopped})" if stopped.exists() else ""
        print(f"\nrefdem run: the simulation stopped{kept}: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"\nrefdem run: error: {exc}", file=sys.stderr)
        return 2

    add_final_snapshot(result)
    try:
        result.save(npz)
        plot_time_history(result, png, periods=args.plot_periods)
    except OSError as exc:
        print(f"refdem run: error: could not write the result into {npz.parent} "
              f"({exc.strerror or exc})", file=sys.stderr)
        return 1
    stopped.unlink(missing_ok=True)   # an earlier run's stop, superseded
    print(format_result(result))
    print(f"wrote {npz} (SimulationResult.load) and {png}")
    return 0
