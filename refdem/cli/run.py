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
import json
import sys
from pathlib import Path

import numpy as np

from refdem import __version__
from refdem.cli.backend_args import add_backend_arg, backend_from_args
from refdem.run.files import atomic_write_text
from refdem.cli.config_args import (QUICK, SHORTCUTS, ConfigError, add_config_args, bed_not_prepared,
                                    build_config, cache_warning, dest, directory_name,
                                    time_step_warning)

HELP = "the main job: simulate the damper (the paper's Fig. 6 case)"

DESCRIPTION = """\
Simulate the multi-unit particle damper of Saeki (2005) and report its response.

Without options this is the paper's Fig. 6 case: support amplitude a = 0.001 m,
f = 8.3 Hz, 5 cavities of R = H = 0.03 m, mass ratio lambda = 0.098 (192 acrylic
grains of d = 6 mm per cavity), Table 1 contact laws, reduced model (one cavity
simulated, its force on the primary times 5), 3 s of shaking. It takes minutes
(README.md gives the times measured on a 2-core machine); --quick is a smoke
test of a minute or two.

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
docs/validation.md): the transient is cut at the MSER point (where dropping
more periods no longer narrows the error of the mean), searched over the first
half of the run; the window is steady when it holds enough whole periods, its
per-period mean square has no significant trend and its two halves agree
(|z| < 2, errors with the period-to-period autocorrelation). A window that
fails is reported as NOT steady, with the reason: run longer, or use
--duration auto, which extends the run in chunks until the test passes and the
rms's relative error is at most --rms-target (or --max-duration is reached).
--set numerics.transient=T fixes the window to t >= T. The prescribed model
(x = u imposed) drops the first half.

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

QUICK_HELP = ("a short smoke test: 40 grains per cavity (lambda about 0.02) and 0.3 s of "
              "shaking (a minute or two with settling on 2 cores); the primary system is still "
              "in its transient, so the rms is not the paper's; other options override it")

DEFAULT_OUT = "refdem-output"


def add_parser(sub) -> argparse.ArgumentParser:
    """Add ``run`` to the subparsers ``sub``."""
    p = sub.add_parser("run", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    cfg = add_config_args(p, QUICK_HELP)
    cfg.add_argument(
        "--dump-config", metavar="FILE",
        help="write the resulting configuration as JSON to FILE ('-': stdout) and exit without "
             "running")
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
        f"mu = {pp.friction:g}; particle-wall K = {pw.stiffness:g} N/m^1.5, alpha = {pw.alpha:g}, "
        f"mu = {pw.friction:g}",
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
    from refdem.run.analysis import default_steady_start
    if config.numerics.transient is not None:
        return f"t >= {config.numerics.transient:.4g} s (numerics.transient)"
    if config.numerics.model == "prescribed":
        return f"t >= {default_steady_start(config):.4g} s (prescribed model: x = u is imposed)"
    return ("chosen by the stationarity test (refdem.run.analysis.stationarity: MSER "
            "truncation within the first half, no trend, halves agreeing)")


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
        how = (f"NOT steady by the stationarity test ({result.steady_reason}): the transient may "
               "not be over, run longer (--duration, or --duration auto)" + stop)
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
    v_est, v_rule = result.impact_speed_estimate, cfg.numerics.impact_speed
    lines.append(f"  largest overlap {100 * result.max_overlap:.3g} % of r, as from an impact at "
                 f"{v_est:.3g} m/s (the time-step rule assumed {v_rule:g} m/s"
                 + ("; WARNING: faster impacts than the rule assumed: raise numerics.impact_speed"
                    if v_est > v_rule else "") + ")")
    lines += [
        "primary system alone (linear steady state of M x'' + c(x' - u') + k(x - u) = 0):",
        f"  without grains                       rms x = {_mm(alone['rms_x'])}, "
        f"rms x - u = {_mm(alone['rms_relative'])}",
        f"  grains as rigid added mass (+{grains:.4g} kg)  rms x = {_mm(rigid['rms_x'])}, "
        f"rms x - u = {_mm(rigid['rms_relative'])}",
    ]
    if np.isfinite(result.rms_x) and alone["rms_x"] > 0:
        lines.append(f"  rms x with the damper / without grains = {result.rms_x / alone['rms_x']:.3g}, "
                     f"/ rigid added mass = {result.rms_x / rigid['rms_x']:.3g}")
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
        return f"note: {exc}: removed, starting afresh"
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
                        (0.0, config.numerics.duration))
    if not ck.matches(meta, ident):
        partial.unlink(missing_ok=True)
        return (f"note: the interrupted run in {partial} cannot be continued "
                f"({'; '.join(ck.differences(meta, ident))}): removed, starting afresh")
    return None   # this run's: simulate continues it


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
        if not args.dump_config.strip():
            print("refdem run: error: --dump-config '': give a file name, or - for stdout",
                  file=sys.stderr)
            return 2
        text = json.dumps(config.to_file_dict(), indent=2) + "\n"
        if args.dump_config == "-":
            sys.stdout.write(text)
        else:
            path = Path(args.dump_config)
            try:
                check_output_file(path, "--dump-config")
                atomic_write_text(path, text)
            except (OutputError, OSError) as exc:
                print(f"refdem run: error: {exc}", file=sys.stderr)
                return 2
            print(f"wrote the configuration to {path}; run it with: refdem run --config {path}")
        return 0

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
    if note:
        print(note, file=sys.stderr)
    elif note is None:
        print(f"note: {partial} holds an interrupted run of this configuration: it continues "
              "from there (add --restart to start afresh)", file=sys.stderr)
    print(flush=True)

    try:
        result = simulate(config, progress=not args.no_progress, cache=not args.no_cache,
                          checkpoint_every=args.checkpoint_every, state_file=partial,
                          snapshot_times=(0.0, config.numerics.duration), backend=backend,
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
