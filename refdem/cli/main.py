"""The ``refdem`` command (console script ``refdem``, entry point ``refdem.cli.main:main``).

``refdem run``
    The main job: simulates the paper's Fig. 6 case (refdem.model.presets.saeki2005:
    a = 0.001 m, f = 8.3 Hz, 5 cavities, lambda = 0.098, R = H = 0.03 m,
    reduced model) or any configuration given by ``--config``, ``--set`` and
    the shortcut options; prints the configuration, the steady-state rms of
    x and x - u, the rms of the primary system alone for comparison
    (:func:`refdem.run.analysis.linear_response`) and the energy balance; writes
    ``run.npz`` (:meth:`refdem.run.simulate.SimulationResult.save`) and
    ``run.png`` (:func:`refdem.figures.plotting.plot_time_history`) into ``--out``.
    During the run a partial result is saved every ``--checkpoint-every``
    seconds of wall time to ``run.partial.npz`` (removed when the run
    completes). Exit status: 0 done, 1 the simulation stopped (a guard of
    refdem.run.simulate, or settling failed), 2 bad input, 130 interrupted.
``refdem table``
    The contact table of the paper's Table 1 materials: for each kind of
    contact the Hertz constant, the damping coefficient, the restitution
    (closed form and simulated by :func:`refdem.binary_impact`), the contact
    time, the peak overlap and the time step of the default rule; then the
    side-wall stiffness versus cavity radius (the paper's Figs. 2-3).
``refdem bench``
    Forwards its arguments to ``refdem.studies.speed.main(argv)``.
``refdem export-lammps``
    Writes the LAMMPS input (in.refdem, data.refdem, mapping.md) of the
    configuration of ``refdem run``'s options in the prescribed model
    (refdem.interop.lammps.cmd_export).
``refdem conformance``
    Runs the golden cases of :mod:`refdem.backends.conformance` against a backend
    (``--backend module:attribute``) or regenerates them; forwards its
    arguments to ``refdem.backends.conformance.cli.main(argv)``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import fields, is_dataclass
from pathlib import Path

import numpy as np

from refdem import __version__
from refdem.model.errors import SimulationError
from refdem.model.contact import (contact_time, cylinder_stiffness_factor, damping_coefficient,
                      max_overlap_elastic, restitution_from_alpha, time_step, zeta, zeta_flat)
from refdem.model.contact.timestep import DEFAULT_IMPACT_SPEED, DEFAULT_STEPS_PER_CONTACT
from refdem.model.impact import binary_impact
from refdem.model.presets import table1_contact_model, table1_particle


def contact_table(speeds=(0.1, 1.0), radii=(0.02, 0.025, 0.03, 0.035, 0.038, 0.04),
                  no_attraction=False, damping_mass="reduced", simulate=True) -> str:
    """The Table 1 contact report as text (see the module docstring)."""
    particle = table1_particle()
    model = table1_contact_model(no_attraction=no_attraction, damping_mass=damping_mass)
    m = particle.mass
    r = particle.radius
    m_pp, m_pw = model.damping_masses(particle)
    lines = []
    out = lines.append
    out(f"refdem {__version__}: contact physics of the paper's Table 1 materials")
    out(f"particle: d = {particle.diameter:g} m, rho = {particle.material.density:g} kg/m^3, "
        f"m = {m:.5g} kg, I = {particle.moment_of_inertia:.5g} kg m^2")
    out(f"conventions: no_attraction = {no_attraction}, damping mass = {damping_mass!r} "
        f"(c_n = alpha sqrt(m K) delta^1/4)")
    out("")
    kinds = [
        ("particle-particle", model.particle_particle.stiffness, 0.5 * m, m_pp,
         model.particle_particle.alpha),
        ("particle-flat wall", model.particle_wall.stiffness, m, m_pw, model.particle_wall.alpha),
        ("particle-cylinder R=0.03", model.wall_stiffness(particle, 0.03), m, m_pw,
         model.particle_wall.alpha),
    ]
    head = (f"{'contact':<26}{'K (N/m^1.5)':>13}{'m_eff (kg)':>12}{'c_n':>11}{'alpha_eff':>10}"
            f"{'e exact':>9}{'e sim':>9}")
    for v in speeds:
        head += f"{'t_c@' + format(v, 'g'):>11}{'dmax@' + format(v, 'g'):>11}"
    out(head)
    for name, K, m_eff, m_damp, alpha in kinds:
        c_n = float(damping_coefficient(alpha, m_damp, K))
        # the law uses c_n = alpha sqrt(m_damp K); the restitution depends on
        # c_n/sqrt(m_eff K), the alpha of the reduced-mass convention
        alpha_eff = c_n / np.sqrt(m_eff * K)
        e = restitution_from_alpha(alpha_eff, no_attraction=no_attraction)
        row = f"{name:<26}{K:>13.4g}{m_eff:>12.4g}{c_n:>11.4g}{alpha_eff:>10.4f}{e:>9.5f}"
        if simulate:
            sim = binary_impact(K, m_eff, alpha_eff, speeds[0], no_attraction=no_attraction)
            row += f"{sim.restitution:>9.5f}"
        else:
            row += f"{'-':>9}"
        for v in speeds:
            row += f"{contact_time(m_eff, K, v):>11.4g}{max_overlap_elastic(m_eff, K, v):>11.4g}"
        out(row)
    dt = min(time_step(0.5 * m, model.particle_particle.stiffness),
             time_step(m, model.wall_stiffness(particle, min(radii))))
    out("")
    out(f"t_c: elastic Hertz contact time (s) at the impact speed given (m/s); dmax: its peak "
        f"overlap (m); e sim: binary_impact at {speeds[0]:g} m/s")
    out(f"time step rule: dt = t_c(v = {DEFAULT_IMPACT_SPEED:g} m/s)/{DEFAULT_STEPS_PER_CONTACT} "
        f"of the shortest contact = {dt:.4g} s")
    out("")
    out("side-wall stiffness versus cavity radius (paper Figs. 2-3), r = 0.003 m:")
    out(f"{'R (m)':>8}{'zeta (m^1/2)':>15}{'K_cyl (N/m^1.5)':>17}{'K_cyl/K_flat':>14}")
    for R in radii:
        out(f"{R:>8.4g}{zeta(r, R):>15.6g}{model.particle_wall.stiffness * cylinder_stiffness_factor(r, R):>17.6g}"
            f"{cylinder_stiffness_factor(r, R):>14.6f}")
    out(f"{'flat':>8}{zeta_flat(r):>15.6g}{model.particle_wall.stiffness:>17.6g}{1.0:>14.6f}")
    return "\n".join(lines)


def _add_table_args(p):
    p.add_argument("--speeds", type=float, nargs="+", default=[0.1, 1.0], metavar="V",
                   help="impact speeds in m/s for the contact time columns (default: 0.1 1.0)")
    p.add_argument("--radii", type=float, nargs="+",
                   default=[0.02, 0.025, 0.03, 0.035, 0.038, 0.04], metavar="R",
                   help="cavity radii in m for the side-wall stiffness table")
    p.add_argument("--no-attraction", action="store_true",
                   help="clamp the normal force at zero (changes the alpha -> e map)")
    p.add_argument("--damping-mass", choices=["reduced", "particle"], default="reduced",
                   help="mass in c_n = alpha sqrt(m K): reduced m_eff (default) or Tsuji's particle mass")
    p.add_argument("--no-simulate", action="store_true", help="skip the binary impact column")


# ---------------------------------------------------------------------------
# refdem run: configuration from the command line
# ---------------------------------------------------------------------------

#: What --quick changes (before any other option, which can override it).
QUICK = {"filling.per_cavity": 40, "numerics.duration": 0.3}

#: Shortcut options: (flag, dotted configuration field, argparse keywords).
SHORTCUTS = [
    ("--frequency", "excitation.frequency", dict(type=float, metavar="HZ",
                                                 help="excitation frequency f (Hz, > 0; default 8.3)")),
    ("--amplitude", "excitation.amplitude", dict(type=float, metavar="M",
                                                 help="support amplitude a (m, >= 0; default 0.001)")),
    ("--phase", "excitation.phase", dict(choices=["cos", "sin"],
                                         help="u = a cos(wt) (Eq. 2, default) or a sin(wt) (Section 5)")),
    ("--cavities", "cavities.count", dict(type=int, metavar="N",
                                          help="number of cavities N_U (>= 1; default 5)")),
    ("--radius", "cavities.radius", dict(type=float, metavar="M",
                                         help="cavity radius R (m; default 0.03)")),
    ("--height", "cavities.height", dict(type=float, metavar="M",
                                         help="cavity height H, floor to lid (m; default 0.03)")),
    ("--mass-ratio", "filling.mass_ratio", dict(type=float, metavar="LAMBDA",
                                                help="total grain mass / M (default 0.098); "
                                                     "replaces --per-cavity")),
    ("--per-cavity", "filling.per_cavity", dict(type=int, metavar="N",
                                                help="grains per cavity; replaces --mass-ratio")),
    ("--model", "numerics.model", dict(choices=["reduced", "full", "prescribed"],
                                       help="reduced: one cavity simulated, its force times N_U "
                                            "(Eq. 3, the paper's, default); full: every cavity "
                                            "with its own packing; prescribed: the cavity follows "
                                            "x = u exactly")),
    ("--duration", "numerics.duration", dict(type=float, metavar="S",
                                             help="simulated time after settling (s; default 3)")),
    ("--dt", "numerics.dt", dict(type=float, metavar="S",
                                 help="time step (s; default: the contact-time rule, about 2.2e-6 s)")),
    ("--seed", "numerics.seed", dict(type=int, help="random seed of the filling (default 0)")),
    ("--damping-mass", "contacts.damping_mass", dict(choices=["reduced", "particle"],
                                                     help="mass in c_n = alpha sqrt(m K): reduced "
                                                          "m_eff (default) or Tsuji's particle mass")),
    ("--no-attraction", "contacts.no_attraction", dict(action="store_const", const=True,
                                                       help="clamp the normal force of Eq. (4) at "
                                                            "zero (default: Eq. 4 literally)")),
]

_FILLING_SIBLING = {"filling.mass_ratio": "filling.per_cavity",
                    "filling.per_cavity": "filling.mass_ratio"}


class ConfigError(ValueError):
    """A bad configuration given on the command line (exit status 2)."""


def _field_types(obj) -> dict:
    return {f.name: f.type for f in fields(obj)}


def resolve_field(config, key: str):
    """Check that the dotted name ``key`` is a settable field of ``config``.

    Returns (parent object, field name, annotation string). Raises
    ConfigError naming the key and the allowed names.
    """
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"{key!r} is not a SECTION.FIELD name; sections: "
                          f"{', '.join(f.name for f in fields(config))}")
    obj, where = config, "DamperConfig"
    for depth, name in enumerate(parts):
        types = _field_types(obj)
        if name not in types:
            kind = "section" if depth == 0 else "field"
            raise ConfigError(f"{where} has no {kind} {name!r}; allowed: {', '.join(types)}")
        value = getattr(obj, name)
        last = depth == len(parts) - 1
        if last and is_dataclass(value):
            sub = ", ".join(f"{key}.{f.name}" for f in fields(value))
            raise ConfigError(f"{key} is a section, not a field; set one of its fields: {sub}")
        if not last:
            if not is_dataclass(value):
                raise ConfigError(f"{'.'.join(parts[:depth + 1])} is a field, not a section")
            where = type(value).__name__
            obj = value
    return obj, parts[-1], types[parts[-1]]


def parse_set(text: str, config):
    """``SECTION.FIELD=VALUE`` -> (dotted key, value).

    VALUE is parsed as JSON when possible (numbers, true/false, null for
    None), else kept as a string; a field annotated ``str`` always gets the
    string as written.
    """
    if "=" not in text:
        raise ConfigError(f"--set {text!r}: expected SECTION.FIELD=VALUE, e.g. "
                          "--set excitation.frequency=9.0")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        _, _, annotation = resolve_field(config, key)
    except ConfigError as exc:
        raise ConfigError(f"--set {text}: {exc}") from None
    if annotation == "str":
        return key, raw
    try:
        return key, json.loads(raw)
    except ValueError:
        return key, raw


def load_config_file(path):
    """A DamperConfig from a JSON file written by --dump-config (DamperConfig.to_dict),
    or from a run.npz written by refdem run."""
    from refdem.model.params import DamperConfig
    path = Path(path)
    try:
        if path.suffix == ".npz":
            from refdem.run.simulate import SimulationResult
            return SimulationResult.load(path).config
        data = json.loads(path.read_text())
        return DamperConfig.from_dict(data)
    except ValueError as exc:  # includes json.JSONDecodeError and the params checks
        raise ConfigError(f"--config {path}: {exc}") from None
    except (OSError, KeyError, TypeError) as exc:
        raise ConfigError(f"--config {path}: not a refdem configuration "
                          f"({type(exc).__name__}: {exc})") from None


def collect_overrides(args, base) -> dict:
    """Ordered {dotted key: (value, source option)}: --quick, then the shortcuts, then --set."""
    overrides: dict = {}

    def put(key, value, source):
        overrides.pop(_FILLING_SIBLING.get(key, ""), None)  # one of mass_ratio / per_cavity
        overrides.pop(key, None)
        overrides[key] = (value, source)

    if args.quick:
        for key, value in QUICK.items():
            put(key, value, "--quick")
    for flag, key, _ in SHORTCUTS:
        value = getattr(args, _dest(flag))
        if value is not None:
            put(key, value, f"{flag} {value}" if not isinstance(value, bool) else flag)
    for text in args.set or []:
        key, value = parse_set(text, base)
        put(key, value, f"--set {text}")
    return overrides


def _explain(message: str, overrides: dict, base) -> str:
    """Append the option(s) that set the field a params ValueError names."""
    m = re.match(r"(\w+)(?:\.(\w+) = |: )", message)
    if not m:
        return message
    cls, name = m.groups()  # name None: a check across the fields of the section cls
    sources = []
    for key, (_, source) in overrides.items():
        try:
            parent, field_name, _ = resolve_field(base, key)
        except ConfigError:
            continue
        if type(parent).__name__ == cls and name in (None, field_name) and source not in sources:
            sources.append(source)
    return f"{message} [from {', '.join(sources)}]" if sources else message


def build_config(args):
    """The DamperConfig of ``refdem run``: the preset (or --config), then --quick,
    the shortcuts and --set in that order, applied at once (validated together)."""
    from refdem.model.presets import saeki2005
    base = load_config_file(args.config) if args.config else saeki2005()
    overrides = collect_overrides(args, base)
    try:
        config = base.replace(**{k: v for k, (v, _) in overrides.items()}) if overrides else base
        # checks made only when the run starts: catch them before anything runs
        from refdem.run.simulate import steady_state_start
        steady_state_start(config)
        config.time_step()
    except ConfigError:
        raise
    except (ValueError, TypeError) as exc:
        raise ConfigError(_explain(str(exc), overrides, base)) from None
    return config


def _dest(flag: str) -> str:
    return flag.lstrip("-").replace("-", "_")


# ---------------------------------------------------------------------------
# refdem run: report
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
    steps = int(round(num.duration / dt))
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
        f"  time             dt = {dt:.4g} s ({dt_how}), duration = {num.duration:g} s "
        f"({steps} steps, {num.duration * ex.frequency:.4g} excitation periods), "
        f"steady window {_window_rule(config)}, seed = {num.seed}",
    ]
    return "\n".join(lines)


def _window_rule(config) -> str:
    from refdem.run.simulate import steady_state_start
    if config.numerics.transient is not None:
        return f"t >= {config.numerics.transient:.4g} s (numerics.transient)"
    return (f"by the envelope rule (refdem.run.analysis.envelope_steady_start; if the run never "
            f"settles by it, t >= {steady_state_start(config):.4g} s)")


def format_result(result) -> str:
    """The response and energy report printed after the run."""
    from refdem.run.analysis import linear_response
    cfg = result.config
    T = 1.0 / cfg.excitation.frequency
    t_end = float(result.t[-1])
    n_periods = (t_end - result.steady_start) / T
    grains = cfg.mass_ratio * cfg.primary.mass
    alone = linear_response(cfg)
    rigid = linear_response(cfg, grains)
    how = {True: "steady by the envelope rule", False: "NOT steady by the envelope rule: "
           "the transient may not be over, run longer (--duration)", None: "numerics.transient"}
    lines = [
        f"steady-state response (window t >= {result.steady_start:.4g} s to {t_end:.4g} s, "
        f"{n_periods:.3g} periods; {how[result.settled]}):",
        f"  rms x            {_mm(result.rms_x)} +- {_mm(result.rms_x_stderr)} (block standard error)",
        f"  rms x - u        {_mm(result.rms_relative)}",
        f"  mean power dissipated by the grains: {result.mean_power:.4g} W",
    ]
    if cfg.numerics.model == "prescribed":
        lines.append("  (prescribed model: the cavity follows u, so x = u)")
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
        f"run: {result.n_steps} steps of dt = {result.dt:.4g} s in {result.wall_time:.1f} s wall time",
    ]
    return "\n".join(lines)


def _remove(path: Path):
    try:
        path.unlink()
    except FileNotFoundError:
        pass


def cmd_run(args) -> int:
    """``refdem run``; see the module docstring."""
    try:
        config = build_config(args)
    except ConfigError as exc:
        print(f"refdem run: error: {exc}", file=sys.stderr)
        return 2
    if args.dump_config:
        text = json.dumps(config.to_dict(), indent=2) + "\n"
        if args.dump_config == "-":
            sys.stdout.write(text)
        else:
            path = Path(args.dump_config)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            print(f"wrote the configuration to {path}; run it with: refdem run --config {path}")
        return 0

    from refdem.run.simulate import SimulationError, simulate
    from refdem.figures.plotting import plot_time_history

    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"refdem run: error: --out {out}: {exc}", file=sys.stderr)
        return 2
    npz, png, partial = out / "run.npz", out / "run.png", out / "run.partial.npz"

    title = "the paper's Fig. 6 case" if not (args.config or args.set or args.quick or any(
        getattr(args, _dest(f)) is not None for f, _, _ in SHORTCUTS)) else "custom configuration"
    print(f"refdem {__version__} run: multi-unit particle damper after Saeki (2005), {title}")
    print(format_config(config))
    if args.quick and config.numerics.duration == QUICK["numerics.duration"]:
        print("note: --quick is a smoke test (few grains, a short run): the primary system is still "
              "in its transient, so the rms is not the steady state of the paper")
    print(flush=True)

    def checkpoint(partials):
        partials[0].save(partial)

    try:
        result = simulate(config, progress=not args.no_progress, cache=not args.no_cache,
                          checkpoint=checkpoint, checkpoint_every=args.checkpoint_every,
                          snapshot_times=(0.0, config.numerics.duration))
    except KeyboardInterrupt:
        kept = f"; partial result in {partial}" if partial.exists() else ""
        print(f"\nrefdem run: interrupted{kept}", file=sys.stderr)
        return 130
    except SimulationError as exc:
        if exc.partial:
            exc.partial[0].save(partial)   # everything recorded up to the stop
        kept = f" (what was recorded up to the stop is in {partial})" if partial.exists() else ""
        print(f"\nrefdem run: the simulation stopped{kept}: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"\nrefdem run: error: {exc}", file=sys.stderr)
        return 2

    result.save(npz)
    plot_time_history(result, png, periods=args.plot_periods)
    _remove(partial)
    print(format_result(result))
    print(f"wrote {npz} (SimulationResult.load) and {png}")
    return 0


# ---------------------------------------------------------------------------
# refdem bench
# ---------------------------------------------------------------------------

def cmd_bench(argv) -> int:
    """``refdem bench ARGS``: ``refdem.studies.speed.main(ARGS)``, imported only now."""
    import importlib
    name = "refdem.studies.speed"
    try:
        bench = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name != name:
            raise  # refdem.studies.speed exists but one of its own imports is missing
        print(f"refdem bench: error: the benchmark module {name} is not available in this "
              f"installation of refdem {__version__}", file=sys.stderr)
        return 1
    if not callable(getattr(bench, "main", None)):
        print(f"refdem bench: error: {name} has no main(argv) function", file=sys.stderr)
        return 1
    try:
        code = bench.main(list(argv))
    except SystemExit as exc:  # its argparse: --help or a usage error
        code = exc.code if isinstance(exc.code, int) or exc.code is None else 2
    return 0 if code is None else int(code)


# ---------------------------------------------------------------------------
# parser
# ---------------------------------------------------------------------------

RUN_DESCRIPTION = """\
Simulate the multi-unit particle damper of Saeki (2005) and report its response.

Without options this is the paper's Fig. 6 case: support amplitude a = 0.001 m,
f = 8.3 Hz, 5 cavities of R = H = 0.03 m, mass ratio lambda = 0.098 (192 acrylic
grains of d = 6 mm per cavity), Table 1 contact laws, reduced model (one cavity
simulated, its force on the primary times 5), 3 s of shaking. It takes about
20-25 minutes on 2 cores (--quick: about a minute).

The grains are first settled under gravity (settled packings are cached in
$REFDEM_CACHE or ~/.cache/refdem), then the support is shaken. A progress bar
goes to stderr. The run prints the configuration, the steady-state rms of the
primary displacement x and of x - u (window: the second half of the run unless
numerics.transient is set), the rms of the primary system alone for comparison
(linear steady state without grains, and with the grains as a rigid added
mass), and the energy balance (work of the support, dissipation by the dashpot
and by normal damping and friction between particles (pp) and at the walls
(pw), the change of energy and the residual).

Files written into --out DIR:
  run.npz          the whole result (time histories x, u, grain force, the
                   particles at the start and the end, energy ledger,
                   configuration); load with refdem.run.simulate.SimulationResult.load
  run.png          x(t) over the last periods (like the paper's Fig. 6) with
                   u(t) and the primary alone, and the whole run with its transient
  run.partial.npz  a partial result saved during the run (every
                   --checkpoint-every seconds), removed when the run completes

Configuration: start from the preset (or --config), then --quick, the
shortcut options and --set, in that order; later ones win. Any field can be
set with --set SECTION.FIELD=VALUE (sections: primary, excitation, cavities,
particle, contacts, filling, numerics; see --dump-config - for all fields).
A bad value is refused before anything runs (exit status 2)."""

RUN_EPILOG = """\
examples:
  refdem run --quick
      a smoke test in about a minute (40 grains per cavity, 0.3 s)
  refdem run --frequency 9.0 --set contacts.particle_wall.alpha=0.1 --out f9
      the Fig. 6 case at 9 Hz with more particle-wall damping, files in f9/
  refdem run --model full --cavities 4 --dump-config four.json
  refdem run --config four.json --seed 2 --no-progress
      save a configuration (all cavities simulated), then run it with another seed

exit status: 0 done, 1 the simulation stopped (its message says why and which
time step fixes it), 2 bad input, 130 interrupted."""


def _add_run_args(p):
    cfg = p.add_argument_group("configuration")
    cfg.add_argument("--config", metavar="FILE",
                     help="start from this configuration (JSON written by --dump-config, or a "
                          "run.npz) instead of the Fig. 6 preset")
    cfg.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                     help="set any configuration field (repeatable); VALUE is JSON when it parses "
                          "(9.0, 3, true, null), else a string; e.g. --set excitation.frequency=9.0 "
                          "--set contacts.particle_wall.alpha=0.1 --set particle.material.density=2500")
    cfg.add_argument("--quick", action="store_true",
                     help="a short smoke test: 40 grains per cavity (lambda about 0.02) and 0.3 s "
                          "of shaking (about a minute with settling on 2 cores); other options "
                          "override it")
    filling = cfg.add_mutually_exclusive_group()
    for flag, key, kw in SHORTCUTS:
        target = filling if key.startswith("filling.") else cfg
        kw = dict(kw)
        kw["help"] = f"{kw['help']} [{key}]"
        target.add_argument(flag, dest=_dest(flag), default=None, **kw)
    cfg.add_argument("--dump-config", metavar="FILE",
                     help="write the resulting configuration as JSON to FILE ('-': stdout) and "
                          "exit without running")
    run = p.add_argument_group("output")
    run.add_argument("--out", metavar="DIR", default="refdem-output",
                     help="output directory (default: refdem-output)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    run.add_argument("--no-cache", action="store_true",
                     help="settle the grains again instead of reusing a cached packing")
    run.add_argument("--checkpoint-every", type=float, default=60.0, metavar="S",
                     help="save run.partial.npz every S seconds of wall time (default 60)")
    run.add_argument("--plot-periods", type=float, default=5.0, metavar="N",
                     help="excitation periods in the top panel of run.png (default 5)")


# ---------------------------------------------------------------------------
# refdem sweep and refdem figure
# ---------------------------------------------------------------------------

SWEEP_DESCRIPTION = """\
Run a sweep: the configuration of `refdem run` (same options) at every
combination of the swept values. Points sharing a scene are integrated
together as batched systems. Each finished point is written at once to
DIR/points/; started again with the same command, the sweep skips what is
done. Writes DIR/sweep.csv, DIR/sweep.npz (with the configurations as JSON)
and DIR/sweep.png (rms of x versus frequency, with the primary system alone)."""

SWEEP_EPILOG = """\
examples:
  refdem sweep --quick --frequencies 7.5 8 8.5 9 --out sw
  refdem sweep --frequency-range 7 9.6 0.2 --vary cavities.radius=0.026,0.034 --workers 2
  refdem sweep --frequencies 8 8.3 --vary seed=0,1,2 --scheduler tcp://10.0.0.5:8786"""


def _parse_vary(text, base):
    if "=" not in text:
        raise ConfigError(f"--vary {text!r}: expected FIELD=V1,V2,...")
    key, values = text.split("=", 1)
    from refdem.run.sweep import SHORTCUTS as SWEEP_SHORTCUTS
    key = SWEEP_SHORTCUTS.get(key.strip(), key.strip())
    parsed = []
    for v in values.split(","):
        k, value = parse_set(f"{key}={v.strip()}", base)
        parsed.append(value)
    return k, parsed


def make_executor(args):
    """A concurrent.futures executor from --workers / --scheduler, or None (serial)."""
    if getattr(args, "scheduler", None):
        try:
            from dask.distributed import Client
        except ImportError:
            raise ConfigError("--scheduler needs Dask: pip install 'refdem[cluster]'") from None
        return Client(args.scheduler).get_executor()
    if getattr(args, "workers", 1) and args.workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        return ProcessPoolExecutor(args.workers)
    return None


def _add_parallel_args(p):
    g = p.add_argument_group("parallel")
    g.add_argument("--workers", type=int, default=1, metavar="N",
                   help="run batches in N local processes (default 1: in this process)")
    g.add_argument("--scheduler", metavar="ADDRESS",
                   help="run batches on a Dask distributed cluster (needs refdem[cluster])")
    g.add_argument("--max-batch", type=int, default=20, metavar="N",
                   help="largest number of systems integrated together (default 20)")


def cmd_sweep(args) -> int:
    from refdem.run.sweep import CheckpointError, sweep
    try:
        config = build_config(args)
        if args.frequency_range:
            lo, hi, step = args.frequency_range
            if not (step > 0 and hi >= lo > 0):
                raise ConfigError(f"--frequency-range {lo} {hi} {step}: need 0 < LO <= HI and STEP > 0")
            freqs = list(np.round(np.arange(lo, hi + 0.5 * step, step), 10))
        else:
            freqs = args.frequencies
        axes = dict(_parse_vary(v, config) for v in (args.vary or []))
        from refdem.run.sweep import expand
        expand(config, freqs, **axes)        # validate every point before anything runs
        executor = make_executor(args)
    except (ConfigError, ValueError) as exc:
        print(f"refdem sweep: error: {exc}", file=sys.stderr)
        return 2
    try:
        result = sweep(config, freqs, out=args.out, executor=executor, max_batch=args.max_batch,
                       progress=not args.no_progress, **axes)
    except CheckpointError as exc:
        print(f"refdem sweep: checkpoint problem: {exc}", file=sys.stderr)
        return 1
    except SimulationError as exc:
        print(f"refdem sweep: a simulation stopped: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\nrefdem sweep: interrupted; finished points are in {args.out}/points, run the "
              "same command again to resume", file=sys.stderr)
        return 130
    finally:
        if executor is not None and hasattr(executor, "shutdown"):
            executor.shutdown()
    from refdem.figures.plotting import plot_sweep
    png = plot_sweep(result, Path(args.out) / "sweep.png")
    cols = [c for c in result.rows[0] if c not in ("point",)]
    print("  ".join(f"{c:>14}" for c in cols[:6]))
    for row in result.rows:
        print("  ".join(f"{row[c]:>14.5g}" if isinstance(row[c], float) else f"{str(row[c]):>14}"
                        for c in cols[:6]))
    print(f"wrote {args.out}/sweep.csv, sweep.npz, {png.name} and points/")
    return 0


def cmd_figure(args) -> int:
    from refdem.figures.paper import FIGURES, make_figure
    if args.list or not args.name:
        for name, fig in FIGURES.items():
            print(f"{name:7} {fig.title}: {fig.description}")
        return 0
    try:
        executor = make_executor(args)
        png, _ = make_figure(args.name, args.out, quick=args.quick, executor=executor,
                             progress=not args.no_progress, max_batch=args.max_batch)
    except (ConfigError, ValueError) as exc:
        print(f"refdem figure: error: {exc}", file=sys.stderr)
        return 2
    except SimulationError as exc:
        print(f"refdem figure: a simulation stopped: {exc}", file=sys.stderr)
        return 1
    print(f"wrote {png} and its data ({png.with_suffix('.json').name}, sweep directories)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="refdem",
        description="refdem: reference DEM model of a multi-unit particle damper (Saeki 2005).")
    parser.add_argument("--version", action="version", version=f"refdem {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("run", help="the main job: simulate the damper (the paper's Fig. 6 case)",
                       description=RUN_DESCRIPTION, epilog=RUN_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_args(p)
    help_text = "restitution, contact time and stiffness of the Table 1 materials"
    p = sub.add_parser("table", help=help_text, description=help_text)
    _add_table_args(p)
    sub.add_parser("bench", help="benchmarks (refdem bench --help for its options)",
                   add_help=False)
    p = sub.add_parser("sweep", help="frequency and parameter sweeps (batched, resumable, parallel)",
                       description=SWEEP_DESCRIPTION, epilog=SWEEP_EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_args(p)
    p.set_defaults(out="refdem-sweep")
    g = p.add_argument_group("sweep")
    fg = g.add_mutually_exclusive_group()
    fg.add_argument("--frequencies", type=float, nargs="+", metavar="F",
                    help="excitation frequencies (Hz)")
    fg.add_argument("--frequency-range", type=float, nargs=3, metavar=("LO", "HI", "STEP"),
                    help="frequencies LO, LO+STEP, ..., HI (Hz)")
    g.add_argument("--vary", action="append", metavar="FIELD=V1,V2,...",
                   help="also sweep a configuration field (repeatable), e.g. "
                        "--vary cavities.radius=0.026,0.034 or --vary seed=0,1")
    _add_parallel_args(p)
    p = sub.add_parser("figure", help="reproduce one of the paper's figures (refdem figure --list)",
                       description="Compute (or resume) and draw one of the paper's figures: "
                                   "a PNG and its data in --out. --quick runs in minutes.")
    p.add_argument("name", nargs="?", help="fig2, fig3, fig6, ..., fig15 (see --list)")
    p.add_argument("--list", action="store_true", help="list the figures")
    p.add_argument("--quick", action="store_true",
                   help="fewer points and 0.6 s runs: checks the pipeline, not for quoting")
    p.add_argument("--out", default="refdem-figures", metavar="DIR",
                   help="output directory (default refdem-figures)")
    p.add_argument("--no-progress", action="store_true")
    _add_parallel_args(p)
    from refdem.interop.lammps import EXPORT_DESCRIPTION, add_export_args
    p = sub.add_parser("export-lammps", help="write the LAMMPS input of a scene (prescribed motion)",
                       description=EXPORT_DESCRIPTION)
    _add_run_args(p)
    p.set_defaults(out="refdem-lammps")
    add_export_args(p)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``refdem`` console script; returns the exit status."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] == "bench":
        return cmd_bench(argv[1:])
    if argv and argv[0] == "conformance":
        from refdem.backends.conformance.cli import main as conformance_main
        try:
            return conformance_main(argv[1:])
        except SystemExit as exc:  # its argparse: --help or a usage error
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version or a usage error (status 2)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command == "run":
        return cmd_run(args)
    if args.command == "sweep":
        return cmd_sweep(args)
    if args.command == "figure":
        return cmd_figure(args)
    if args.command == "export-lammps":
        from refdem.interop.lammps import cmd_export
        return cmd_export(args, build_config)
    try:
        if args.command == "table":
            print(contact_table(speeds=tuple(args.speeds), radii=tuple(args.radii),
                                no_attraction=args.no_attraction, damping_mass=args.damping_mass,
                                simulate=not args.no_simulate))
    except ValueError as exc:
        print(f"refdem: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
