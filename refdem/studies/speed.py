"""``refdem bench``: how fast the simulator steps (particle-steps per second).

Usage::

    refdem bench [--cases 192 320] [--batch 20] [--repeats 5] [--steps 500]
                 [--warmup 2000] [--quick] [--profile]
                 [--output FILE.json] [--markdown FILE.md]
    python -m refdem.studies.speed ...          (the same, without the refdem command)

Cases (``--cases``; a grain count per cavity, or ``q32``):

* ``192``: the paper's Fig. 6 damper, ``saeki2005()`` defaults: 5 cavities,
  lambda = 0.098, R = H = 0.03 m, reduced model, so 192 grains in the one
  simulated cavity;
* ``320``: ``saeki2005(n_cavities=3, per_cavity=320)`` (R = H = 0.03 m; the
  grains fit under the lid, DamperConfig checks it);
* any other integer N: ``saeki2005(per_cavity=N)``;
* ``q32``: a tiny case for ``--quick``: 32 grains in one cavity of
  R = 0.015 m with a 5x larger time step (``steps_per_contact=10``), so that
  even settling it from a cold cache takes seconds.

Each case runs as 1 system (f = 8.3 Hz) and as a batch of ``--batch``
systems (frequencies evenly spread over 7.0-9.5 Hz, as a frequency sweep
batches them), each batch in one set of arrays. Every system starts from the
settled packing of refdem.run.packing (settled once, a minute or two for 192
grains, then cached in $REFDEM_CACHE or ~/.cache/refdem), shakes for
``--warmup`` steps, and then ``--repeats`` blocks of ``--steps`` steps of
``INTEGRATORS['velocity_verlet'].step`` with a VerletList are timed with
time.perf_counter around refdem.run.chunked.advance, the step loop
(refdem.run.simulate's), with one observer that sums the contacts and keeps
the largest overlap instead of recorders and guards. The blocks of all runs
are interleaved (block 1 of every run, then block 2, ...), so that the
batched/unbatched ratios compare runs that saw the same load on a shared
machine.

Reported per run: median, min and max time per step; particle-steps per
second (particles x steps / median block time) and per core (the code is
single-threaded NumPy: process CPU time / wall time is measured and should be
about 1); contacts per step; Verlet-list rebuilds; and per case the batched /
unbatched throughput ratio (median of the per-block ratios).

``--profile`` then runs ``--repeats`` more blocks of every run under cProfile
(nothing in the model is replaced or wrapped) and groups the own time of
each function by phase (neighbour update and rebuilds, pair geometry, walls,
contact law, scatter sums, the rest of compute_forces, integrator
bookkeeping; :data:`PHASE_OF` maps the model's functions, by module and
name, to them), and prints cProfile's top functions. cProfile adds overhead
to every call (the profiled step is slower than the timed one) and counts C
work that is no call of its own (ufuncs, np.bincount behind NumPy's
dispatcher) in the caller: the phase shares are approximate.
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import time
from pathlib import Path

import numpy as np

from refdem.run.files import atomic_write_text
from refdem.studies import harness
from refdem.studies.harness import (THREAD_VARIABLES, Run, Stepper, add_backends_option,
                                    add_timing_options, batch_frequencies, case_config,
                                    checked_settings, format_rate, log_stderr, machine_info,
                                    machine_text, settle_reporter, source_info, source_text,
                                    summarise, time_interleaved, warm_up_backends)

#: The issue's aim for the batched cases (particle-steps per second per core).
TARGET_PER_CORE = 1.0e6

DEFAULTS = dict(cases=["192", "320"], batch=20, repeats=5, steps=500, warmup=2000, backends=None,
                sizes=None)
QUICK = dict(cases=["q32"], batch=4, repeats=2, steps=100, warmup=200, backends=None, sizes=None)


def build_run(case: str, systems: int, log=lambda msg: None, backend="reference") -> Run:
    """Settled state, scene and Verlet list of ``systems`` systems of a case, stepped by
    ``backend``."""
    from refdem.run.simulate import initial_state
    from refdem.model.scene import scene_from_configs
    configs = [case_config(case, float(f)) for f in batch_frequencies(systems)]
    scene = scene_from_configs(configs, configs[0].time_step())
    state = initial_state(configs, scene, progress=settle_reporter(log))   # settled in this scene
    return Run.of(case, configs, state, scene, backend)


def backend_ratios(runs: list[dict]) -> list[dict]:
    """Throughput of each backend over the reference's, per case and system count."""
    ref = {(r["case"], r["systems"]): r for r in runs if r["backend"] == "reference"}
    out = []
    for r in runs:
        base = ref.get((r["case"], r["systems"]))
        if r["backend"] != "reference" and base is not None:
            out.append({"case": r["case"], "systems": r["systems"], "backend": r["backend"],
                        "over_reference_wall": r["particle_steps_per_s"] / base["particle_steps_per_s"],
                        "over_reference_per_cpu_s": r["particle_steps_per_cpu_s"]
                        / base["particle_steps_per_cpu_s"]})
    return out


def ratio(single: Run, batch: Run) -> dict:
    """Batched / unbatched throughput, per block (paired) and of the medians."""
    paired = [(batch.particles / wb) / (single.particles / ws)
              for wb, ws in zip(batch.block_wall, single.block_wall)]
    of_medians = ((batch.particles / np.median(batch.block_wall))
                  / (single.particles / np.median(single.block_wall)))
    return {"case": single.case, "systems": batch.systems, "backend": single.backend,
            "throughput_ratio": float(np.median(paired)),
            "throughput_ratio_of_medians": float(of_medians),
            "throughput_ratio_per_block": [float(p) for p in paired]}



# ---------------------------------------------------------------------------
# Profile
# ---------------------------------------------------------------------------

PHASE_PAIRS = "pair geometry"
PHASE_KINEMATICS = "contact kinematics (overlap rate, slip)"
PHASE_WALLS = "walls"
PHASE_LAW = "contact law"
PHASE_BINCOUNT = "scatter sums (sum_per_particle)"
PHASE_FORCES = ("forces: the rest of compute_forces (pair distances, gathers, concatenation, "
                "assembly, per-system bincounts, energies)")
PHASE_STEP = "integrator bookkeeping (Verlet kicks, State, relative positions)"
PHASE_UPDATE = "neighbour check (Verlet list update)"
PHASE_BUILD = "neighbour rebuild (cKDTree)"

#: Phase of the model's functions, by the module and name of their code. The
#: profile (:func:`profile_phases`) runs the steps under cProfile and gives each
#: function's own time to its phase here; a function not listed here (a NumPy or
#: SciPy function, a builtin, a helper of the model such as ``take`` or ``dot``)
#: gives its own time to the phase of its callers, split by the time spent under
#: each caller. A listed name that the model no longer defines is reported as
#: ``not_found``, so the table follows refactorings of the model.
PHASE_OF = {
    ("refdem.model.geometry", "pair_geometry"): PHASE_PAIRS,
    ("refdem.model.geometry", "pair_overlap"): PHASE_PAIRS,
    ("refdem.model.geometry", "contact_kinematics"): PHASE_KINEMATICS,
    ("refdem.model.geometry", "wall_contacts"): PHASE_WALLS,
    ("refdem.model.geometry", "side_wall"): PHASE_WALLS,
    ("refdem.model.geometry", "floor"): PHASE_WALLS,
    ("refdem.model.geometry", "lid"): PHASE_WALLS,
    ("refdem.model.geometry", "wall_relative_motion"): PHASE_WALLS,
    ("refdem.model.scene", "side_wall_kind"): PHASE_WALLS,
    ("refdem.model.contact.laws", "contact_forces"): PHASE_LAW,
    ("refdem.model.contact.laws", "normal_force"): PHASE_LAW,
    ("refdem.model.contact.laws", "friction_force"): PHASE_LAW,
    ("refdem.model.contact.laws", "contact_torque"): PHASE_LAW,
    ("refdem.model.contact.laws", "sum_per_particle"): PHASE_BINCOUNT,
    ("refdem.model.contact.laws", "elastic_energy"): PHASE_FORCES,
    ("refdem.model.geometry", "concatenate_geometry"): PHASE_FORCES,
    ("refdem.model.forces", "compute_forces"): PHASE_FORCES,
    ("refdem.model.neighbors", "VerletList.update"): PHASE_UPDATE,
    ("refdem.model.neighbors", "VerletList.build"): PHASE_BUILD,
}
#: Phase of every other function of a module (integrate: the step loop, the
#: integrators' kicks and accelerations).
MODULE_PHASE = {"refdem.model.integrate": PHASE_STEP}
#: Modules whose functions (and what they call) are left out of the phases: the
#: harness's own per-step tally (Stepper.advance's observer) runs inside the
#: profiled loop but is no part of the step.
EXCLUDED_MODULES = ("refdem.studies.harness", "refdem.studies.speed")


def _profile_modules() -> dict:
    """{resolved source path: module name} of the modules the phase tables name."""
    import importlib
    names = {m for m, _ in PHASE_OF} | set(MODULE_PHASE) | set(EXCLUDED_MODULES)
    return {Path(importlib.import_module(m).__file__).resolve(): m for m in names}


def phases_not_found() -> list[str]:
    """The entries of :data:`PHASE_OF` the model does not define (renamed or removed)."""
    import importlib
    missing = []
    for module, name in PHASE_OF:
        obj = importlib.import_module(module)
        for part in name.split("."):
            obj = getattr(obj, part, None)
        if not callable(obj):
            missing.append(f"{module}.{name}")
    return missing


_EXCLUDED = object()


def phase_times(stats: dict, modules: dict | None = None) -> dict:
    """Own time (s) per phase from cProfile's statistics (``pstats.Stats(...).stats``).

    A function whose code is in a module of :data:`PHASE_OF` under a listed name
    (``name`` or ``Class.name``) counts its own time in that phase, one of a
    :data:`MODULE_PHASE` module in that module's phase; any other function's own
    time goes to the phases of its callers, each caller's share in proportion to
    the cumulative time spent under it (cProfile keeps one level of callers, so
    for a helper called from several phases through another helper the split is
    an estimate). Functions of :data:`EXCLUDED_MODULES`, what only they call, and
    functions reached from no phase are left out.
    """
    modules = _profile_modules() if modules is None else modules
    resolved = {}

    def direct(func):
        filename, _, name = func
        if filename == "~" or filename.startswith("<"):
            return None
        if filename not in resolved:
            resolved[filename] = modules.get(Path(filename).resolve())
        module = resolved[filename]
        if module is None:
            return None
        if module in EXCLUDED_MODULES:
            return _EXCLUDED
        short = name.rsplit(".", 1)[-1]
        for key in ((module, name), (module, short)):
            if key in PHASE_OF:
                return PHASE_OF[key]
        for (mod, listed), phase in PHASE_OF.items():
            if mod == module and listed.rsplit(".", 1)[-1] == short:
                return phase   # co_name (Python 3.11) holds only the method's name
        return MODULE_PHASE.get(module)

    shares: dict = {}

    def share(func, active):
        """{phase: fraction} of a function's time: its own phase, or its callers'."""
        if func in shares:
            return shares[func]
        phase = direct(func)
        if phase is _EXCLUDED:
            out = {}
        elif phase is not None:
            out = {phase: 1.0}
        elif func in active or func not in stats:
            return {}                      # recursion: left to the outer call
        else:
            callers = stats[func][4]
            total = sum(edge[3] for edge in callers.values())
            out = {}
            active.add(func)
            for caller, edge in callers.items():
                w = edge[3] / total if total > 0 else 1.0 / len(callers)
                for ph, f in share(caller, active).items():
                    out[ph] = out.get(ph, 0.0) + w * f
            active.discard(func)
        shares[func] = out
        return out

    phases: dict = {}
    for func, (_cc, _nc, tt, _ct, callers) in stats.items():
        phase = direct(func)
        if phase is _EXCLUDED:
            continue
        if phase is not None:
            phases[phase] = phases.get(phase, 0.0) + tt
            continue
        for caller, edge in callers.items():   # edge: (calls, primitive calls, own s, cum. s)
            for ph, f in share(caller, set()).items():
                phases[ph] = phases.get(ph, 0.0) + edge[2] * f
    return phases


def _profiled_blocks(run: Stepper, steps: int, repeats: int):
    """``repeats`` blocks of ``steps`` steps of ``run``, each under its own cProfile:
    [(wall s of the block, its pstats.Stats)]. Nothing is replaced or wrapped."""
    blocks = []
    for _ in range(repeats):
        prof = cProfile.Profile()
        wall = prof.runcall(run.advance, steps)[0]
        blocks.append((wall, pstats.Stats(prof)))
    return blocks


def profile_phases(run: Stepper, steps: int, repeats: int = 1, blocks=None) -> dict:
    """Per-phase time per step (s) of a run under cProfile (:func:`phase_times`): of the
    block of median wall time (the lower of the two middle ones for an even count) among
    ``repeats`` blocks of ``steps`` steps (a shared machine is noisy), so that the
    phases add up to at most that block's step.

    cProfile adds its own overhead to every Python and builtin call (tens of per
    cent of a step made of a few hundred NumPy calls), and C work not seen as a
    call (ufuncs, np.bincount's C code behind NumPy's dispatcher) counts in its
    caller's own time: the phase shares are approximate, the step time
    ``time_per_step_s`` is that of the profiled steps (inflated by cProfile).
    ``blocks``: the output of :func:`_profiled_blocks` to read instead of profiling.
    """
    blocks = _profiled_blocks(run, steps, repeats) if blocks is None else blocks
    wall, stats = sorted(blocks, key=lambda b: b[0])[(len(blocks) - 1) // 2]
    phases = {k: v / steps for k, v in phase_times(stats.stats).items()}
    phases = dict(sorted(phases.items(), key=lambda kv: -kv[1]))
    return {"label": run.label, "particles": run.particles, "steps": steps, "blocks": len(blocks),
            "method": "cProfile own times per function, grouped by phase (approximate shares), "
                      "of the block of median wall time",
            "time_per_step_s": wall / steps, "block_times_s": [w for w, _ in blocks],
            "phases_s_per_step": phases, "not_found": phases_not_found()}


def profile_cprofile(run: Stepper, steps: int, top: int = 15, blocks=None) -> dict:
    """cProfile of ``steps`` steps (or of the profiled ``blocks``, summed): the ``top``
    functions by own time."""
    blocks = _profiled_blocks(run, steps, 1) if blocks is None else blocks
    summed: dict = {}
    for _, st in blocks:
        for func, (_cc, nc, tt, ct, _callers) in st.stats.items():
            prev = summed.get(func, (0, 0.0, 0.0))
            summed[func] = (prev[0] + nc, prev[1] + tt, prev[2] + ct)
    n = steps * len(blocks)
    rows = []
    for (filename, line, func), (nc, tt, ct) in summed.items():
        where = func if filename == "~" else f"{Path(filename).name}:{line}({func})"
        rows.append({"function": where, "calls_per_step": nc / n,
                     "own_s_per_step": tt / n, "cumulative_s_per_step": ct / n})
    rows.sort(key=lambda row: -row["own_s_per_step"])
    total = sum(row["own_s_per_step"] for row in rows)
    return {"label": run.label, "steps": n, "profiled_s_per_step": total, "top": rows[:top]}


def results_table(runs: list[dict], ratios: list[dict]) -> str:
    """The results as a Markdown table (time per step in ms)."""
    by_case = {(r["case"], r["systems"], r.get("backend", "reference")): r for r in ratios}
    head = ("| case | backend | systems | particles | contacts/step | ms/step median | min | max "
            "| particle-steps/s | per core | CPU/wall | per CPU-s | rebuilds | batched/unbatched |")
    lines = [head, "|" + "---|" * 14]
    for r in runs:
        t = r["time_per_step_s"]
        b = r.get("backend", "reference")
        rat = by_case.get((r["case"], r["systems"], b))
        lines.append(
            f"| {r['case']} | {b} | {r['systems']} | {r['particles']} | {r['contacts_per_step']:.0f} "
            f"| {1e3 * t['median']:.3f} | {1e3 * t['min']:.3f} | {1e3 * t['max']:.3f} "
            f"| {format_rate(r['particle_steps_per_s'])} | {format_rate(r['particle_steps_per_s_per_core'])} "
            f"| {r['cpu_per_wall']:.2f} | {format_rate(r['particle_steps_per_cpu_s'])} "
            f"| {r['verlet_rebuilds_timed']} "
            f"| {('%.2f' % rat['throughput_ratio']) if rat else '1 (ref.)'} |")
    return "\n".join(lines)


def phases_table(profiles: list[dict]) -> str:
    """Per-phase microseconds per step (and % of the profiled step) for each profiled run."""
    names = []
    for p in profiles:
        for k in p["phases_s_per_step"]:
            if k not in names:
                names.append(k)
    head = "| phase | " + " | ".join(f"{p['label']} (us/step, %)" for p in profiles) + " |"
    lines = [head, "|" + "---|" * (len(profiles) + 1)]
    for k in names:
        cells = []
        for p in profiles:
            v = p["phases_s_per_step"].get(k, 0.0)
            cells.append(f"{1e6 * v:.1f} ({100 * v / p['time_per_step_s']:.0f} %)")
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines.append("| whole step (median block, under cProfile) | "
                 + " | ".join(f"{1e6 * p['time_per_step_s']:.1f}" for p in profiles) + " |")
    return "\n".join(lines)


def cprofile_text(cp: dict) -> str:
    lines = [f"cProfile, {cp['label']}: top functions by own time "
             f"(profiled step {1e6 * cp['profiled_s_per_step']:.0f} us, inflated by cProfile)",
             f"{'own us/step':>12} {'cum us/step':>12} {'calls/step':>11}  function"]
    for row in cp["top"]:
        lines.append(f"{1e6 * row['own_s_per_step']:>12.1f} {1e6 * row['cumulative_s_per_step']:>12.1f} "
                     f"{row['calls_per_step']:>11.1f}  {row['function']}")
    return "\n".join(lines)



#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = ("Measure the speed of the damper simulator's time step (particle-steps per "
               "second) from settled beds shaken for --warmup steps, as 1 system and as a batch.")


def add_arguments(p) -> None:
    """The options of ``refdem bench`` (``refdem bench speed``)."""
    p.add_argument("--cases", nargs="+", metavar="CASE",
                   help="grain counts per cavity (192: Fig. 6 damper, 320: 3 cavities of 320; other "
                        "N: saeki2005(per_cavity=N)) or q32 (tiny); default 192 320 (--quick: q32)")
    add_timing_options(p, DEFAULTS, QUICK)
    add_backends_option(p)
    p.add_argument("--sizes", type=int, nargs="+", metavar="S",
                   help="also time these numbers of systems (the time per step against the particle "
                        "count: e.g. --cases 320 --sizes 2 5 10 20 gives 320 to 6400 particles)")
    p.add_argument("--profile", action="store_true",
                   help="also profile the step per phase, and print cProfile's top functions")
    p.add_argument("--output", metavar="FILE.json", help="write the results as JSON")
    p.add_argument("--markdown", metavar="FILE.md", help="write the results tables as Markdown")


def run(args) -> dict:
    """The benchmark of the parsed options (:func:`bench`)."""
    return bench(checked_settings(args, DEFAULTS, QUICK), profile=args.profile)


def bench(settings: dict, profile: bool = False, log=None) -> dict:
    """Run the benchmark; returns the results as a JSON-serialisable dict."""
    log = log or log_stderr
    for case in settings["cases"]:
        try:
            case_config(case)  # bad names and impossible fillings fail before any settling
        except ValueError as exc:
            raise ValueError(f"--cases: {exc}") from None
    source = source_info()
    runs: list[Run] = []
    backends = settings.get("backends", ["reference"])
    compile_info = warm_up_backends(backends, log)
    for case in settings["cases"]:
        for systems in sorted(set(settings.get("sizes") or ()) | {1, settings["batch"]}):
            log(f"preparing {case} grains x {systems} system(s)")
            first = build_run(case, systems, log, backends[0])
            configs = [case_config(case, float(f)) for f in first.frequencies]
            start = first.state            # every backend starts from the same settled bed
            for backend in backends:
                run = first if backend == backends[0] else Run.of(
                    case, configs, start, first.scene, backend)
                t0 = time.perf_counter()
                run.warmup_rebuilds = run.advance(settings["warmup"])[3]
                run.check()
                log(f"  {run.label}: {run.particles} particles, warm-up {settings['warmup']} steps "
                    f"({settings['warmup'] * run.scene.dt * 1e3:.2f} ms shaking) in "
                    f"{time.perf_counter() - t0:.1f} s")
                runs.append(run)
    steps = settings["steps"]
    time_interleaved(runs, settings["repeats"], steps, log)
    for run in runs:
        run.check()
    ratios = []
    for case in settings["cases"]:
        for backend in backends:
            pair = sorted((r for r in runs if r.case == case and r.backend == backend),
                          key=lambda r: r.systems)
            for batched in pair[1:]:           # every batch size against 1 system
                ratios.append(ratio(pair[0], batched))
    result = {
        "format": "refdem-bench-1",
        "command": "refdem bench",
        "settings": settings,
        "machine": machine_info(),
        "git": source,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "target_particle_steps_per_s_per_core": TARGET_PER_CORE,
        "runs": [summarise(r, steps) for r in runs],
        "ratios": ratios,
        "backend_ratios": backend_ratios([summarise(r, steps) for r in runs]),
        "compile": compile_info,
    }
    if profile:
        log("profiling (cProfile)")
        result["profile"], result["cprofile"] = [], []
        for run in (r for r in runs if r.backend == "reference"):   # compiled code has no phases
            blocks = _profiled_blocks(run, steps, settings["repeats"])
            result["profile"].append(profile_phases(run, steps, blocks=blocks))
            if run.case == settings["cases"][0]:
                result["cprofile"].append(profile_cprofile(run, steps, blocks=blocks))
        for run in runs:
            run.check()
    return result


def report(result: dict) -> str:
    """Human-readable text of a result dict."""
    m, g, s = result["machine"], result["git"], result["settings"]
    out = [f"refdem bench: {s['repeats']} blocks of {s['steps']} steps per run after "
           f"{s['warmup']} warm-up steps; median (min, max) per step",
           machine_text(m) + f", SciPy {m['scipy']}",
           "threads: single-threaded NumPy (elementwise ufuncs, bincount, cKDTree; no BLAS); "
           "CPU/wall below measures it; "
           + (", ".join(f"{k}={v}" for k, v in m["thread_variables"].items() if v is not None)
              or "no thread variable (" + ", ".join(THREAD_VARIABLES) + ") set"),
           source_text(g)
           + (f" (modified: {', '.join(g['modified_refdem_files'])})"
              if g["modified_refdem_files"] else ""),
           "", results_table(result["runs"], result["ratios"]), ""]
    for b in result.get("backend_ratios", []):
        out.append(f"{b['backend']} / reference, {b['case']} x{b['systems']}: "
                   f"{b['over_reference_wall']:.1f} x the throughput (wall), "
                   f"{b['over_reference_per_cpu_s']:.1f} x per CPU-second")
    for name, c in result.get("compile", {}).items():
        out.append(f"backend {name}: kernels {'loaded from the cache' if c['cached'] else 'compiled'} "
                   f"in {c['seconds']:.1f} s (not in the timings)")
    best = max((r for r in result["runs"] if r["systems"] > 1),
               key=lambda r: r["particle_steps_per_s_per_core"], default=None)
    if best is not None:
        rate = best["particle_steps_per_s_per_core"]
        verdict = "reached" if rate >= TARGET_PER_CORE else "not reached"
        out.append(f"aim of {TARGET_PER_CORE:.0e} particle-steps/s per core on a batched case: "
                   f"{verdict} (best {rate / 1e6:.3f} M wall-clock per core, "
                   f"{best['particle_steps_per_cpu_s'] / 1e6:.3f} M per CPU-second, "
                   f"{best['case']} x{best['systems']})")
    if "profile" in result:
        out += ["", "per-phase profile (cProfile's own time of each function, grouped by phase; "
                "cProfile's overhead inflates the step and the shares are approximate; the block "
                f"of median time of {s['repeats']} blocks of {s['steps']} steps):",
                phases_table(result["profile"])]
        missing = sorted({n for p in result["profile"] for n in p["not_found"]})
        if missing:
            out.append(f"not found (skipped): {', '.join(missing)}")
        for cp in result["cprofile"]:
            out += ["", cprofile_text(cp)]
    return "\n".join(out)


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.speed`` (``refdem bench speed``):
    refdem.studies.harness.main."""
    return harness.main(sys.modules[__name__], argv)


def after(args, result) -> None:
    """``--markdown FILE``: the results tables (and the per-phase profile) as Markdown."""
    if not args.markdown:
        return
    path = Path(args.markdown)
    path.parent.mkdir(parents=True, exist_ok=True)
    md = [f"Measured by `refdem bench` at commit {result['git']['commit']}"
          + (" (tree with uncommitted changes)" if result["git"]["dirty"] else "")
          + f", {result['time']}.", "", results_table(result["runs"], result["ratios"])]
    if "profile" in result:
        md += ["", phases_table(result["profile"])]
    atomic_write_text(path, "\n".join(md) + "\n")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
