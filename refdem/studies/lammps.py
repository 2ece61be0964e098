"""``refdem bench lammps``: refdem against LAMMPS on the same scene, side by side in one run.

Usage::

    refdem bench lammps [--case 320] [--batch 20] [--repeats 5] [--steps 500]
                        [--warmup 2000] [--quick] [--lammps BINARY]
                        [--output FILE.json] [--workdir DIR]

Scene: the 320-grain bed of ``refdem bench`` (``saeki2005(n_cavities=3,
per_cavity=320)``: R = H = 0.03 m, Table 1 grains and contacts, a = 1 mm)
in the prescribed model (the cavity follows x = a cos(wt) exactly, the
like-for-like scene: LAMMPS has no coupled primary system), dt of refdem's
rule (2.19 us). ``--quick``: the tiny ``q32`` case of ``refdem bench``.

Runs, all from the same settled bed at t = 0 (refdem.interop.lammps.
prescribed_initial_state), in one process tree on the same machine:

* refdem, 1 system (f = 8.3 Hz) and a batch of ``--batch`` systems
  (7.0-9.5 Hz) in one set of arrays: the loop of refdem.studies.speed
  (INTEGRATORS['velocity_verlet'].step with a VerletList), timed with
  perf_counter / process_time;
* LAMMPS (``lmp``, GRANULAR), one serial process per run, one OpenMP
  thread, no suffix/accelerator: 1 system, and the same batch as one LAMMPS
  run holding ``--batch`` cavities side by side along z (each with its own
  moving regions and wall fixes), input written by refdem.interop.lammps. LAMMPS is
  driven through its standard input, so its blocks are interleaved with
  refdem's (block k of every run, then block k + 1): all four runs see the
  same load on a shared machine. Its time per block is LAMMPS's own
  ``Loop time``; its CPU share is LAMMPS's ``% CPU use``.

Each run: ``--warmup`` steps of shaking, then ``--repeats`` blocks of
``--steps`` steps. Reported per run: particle-steps/s (wall) and per core
(divided by CPU/wall when above 1), median/min/max time per step; and the
ratios refdem/LAMMPS of throughput per core at 1 system and at the batch,
and batched refdem over LAMMPS at 1 system (the aim: a batched refdem at
least as fast per core as LAMMPS). Also the mapping table, the binary-impact
check of the mapping (restitution, contact time, peak overlap of LAMMPS
against refdem.model.impact.binary_impact for pair, floor and side wall), and
a plausibility check at the end (kinetic energy and particle-pair contacts
of both codes after the same simulated time; the scenes are chaotic, so
only the order of magnitude has to agree).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULTS = dict(case="320", batch=20, repeats=5, steps=500, warmup=2000, backends=None)
QUICK = dict(case="q32", batch=4, repeats=2, steps=100, warmup=200, backends=None)
#: The issue's aim: batched refdem throughput per core >= LAMMPS's on one core.
AIM = "batched refdem particle-steps/s per core >= LAMMPS (1 system, 1 core)"
MARKER = "REFDEM_BLOCK_DONE"


def prescribed_configs(case: str, systems: int):
    """The DamperConfigs of a case of refdem.studies.harness (refdem bench's) in the prescribed
    model, one per frequency of a batch."""
    from refdem.studies.harness import batch_frequencies, damper_config
    return [damper_config(case, frequency=float(f)).replace(**{"numerics.model": "prescribed"})
            for f in batch_frequencies(systems)]


# ---------------------------------------------------------------------------
# refdem side (refdem.studies.harness.Run, set up from the prescribed initial state)
# ---------------------------------------------------------------------------

def build_refdem_run(case: str, configs, state, scene, backend="reference"):
    """A refdem.studies.harness.Run of these configs from ``state`` (as simulate_batch sets it
    up), stepped by ``backend``."""
    from refdem.studies.harness import Run
    return Run.of(case, configs, state, scene, backend)


def refdem_plausibility(run) -> dict:
    """Translational kinetic energy (J) and particle-pair contacts of a refdem run now."""
    s = run.state
    ke = 0.5 * run.scene.m * float(np.sum(s.vel * s.vel))
    pairs = run.neighbors.pairs
    rel = s.relative_positions()
    d = rel[pairs[:, 1]] - rel[pairs[:, 0]]
    n_pp = int(np.count_nonzero(np.einsum("ij,ij->i", d, d) < (2.0 * run.scene.r) ** 2))
    return {"t_s": s.t, "kinetic_energy_J": ke, "pair_contacts": n_pp}


# ---------------------------------------------------------------------------
# LAMMPS side: one interactive serial process per run
# ---------------------------------------------------------------------------

@dataclass
class LammpsRun:
    """A LAMMPS process fed through stdin; blocks timed by LAMMPS's Loop time."""

    label: str
    systems: int
    particles: int
    workdir: Path
    proc: subprocess.Popen
    output: list = field(default_factory=list)
    block_wall: list = field(default_factory=list)
    block_cpu_fraction: list = field(default_factory=list)
    warmup: dict | None = None
    final_thermo: dict | None = None

    @classmethod
    def start(cls, label, binary, workdir, script_lines, systems, particles):
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        # screen output goes to a pipe: line-buffer it (stdbuf) so the block markers arrive
        # at once; the log file keeps the whole run
        cmd = ["-log", "log.lammps", "-nocite"]
        stdbuf = shutil.which("stdbuf")
        argv = ([stdbuf, "-oL"] if stdbuf else []) + [binary] + cmd
        from refdem.interop.lammps import lammps_environment
        proc = subprocess.Popen(argv, cwd=workdir, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1,
                                env=lammps_environment())
        run = cls(label, systems, particles, workdir, proc)
        run.send(script_lines)
        return run

    def send(self, lines):
        self.proc.stdin.write("\n".join(lines) + "\n")
        self.proc.stdin.flush()

    def _until_marker(self, timeout=7200.0) -> str:
        t0 = time.perf_counter()
        chunk = []
        while True:
            line = self.proc.stdout.readline()
            if not line:
                text = "".join(self.output + chunk)
                raise RuntimeError(f"LAMMPS {self.label} ended unexpectedly:\n"
                                   + "\n".join(text.splitlines()[-15:]))
            chunk.append(line)
            if line.startswith("ERROR"):
                self.output += chunk
                raise RuntimeError(f"LAMMPS {self.label}: {line.strip()}")
            if line.startswith(MARKER):
                break
            if time.perf_counter() - t0 > timeout:
                raise RuntimeError(f"LAMMPS {self.label}: no answer within {timeout} s")
        self.output += chunk
        return "".join(chunk)

    def advance(self, steps: int, first: bool = False) -> dict:
        """Run ``steps`` steps; returns LAMMPS's loop time (s), CPU fraction and last thermo row."""
        from refdem.interop.lammps import loop_times
        cmd = f"run {steps}" if first else f"run {steps} pre no post yes"
        self.send([cmd, f"print {MARKER}"])
        text = self._until_marker()
        loops = loop_times(text)
        if not loops:
            raise RuntimeError(f"LAMMPS {self.label}: no Loop time in its output:\n{text[-2000:]}")
        thermo = _last_thermo(text)
        return {"seconds": loops[-1]["seconds"], "steps": loops[-1]["steps"],
                "cpu_fraction": (loops[-1]["cpu_percent"] or 100.0) / 100.0, "thermo": thermo}

    def timed(self, steps: int) -> None:
        """One timed block (refdem.studies.harness.time_interleaved): LAMMPS's loop time (s), CPU
        fraction and last thermo row appended to block_wall, block_cpu_fraction, final_thermo."""
        res = self.advance(steps)
        self.block_wall.append(res["seconds"])
        self.block_cpu_fraction.append(res["cpu_fraction"])
        self.final_thermo = res["thermo"]

    def close(self):
        try:
            self.proc.stdin.close()
            self.proc.wait(timeout=60)
        except (OSError, subprocess.TimeoutExpired):  # pragma: no cover
            self.proc.kill()


def _last_thermo(text: str) -> dict | None:
    """The last thermo row of 'Step Time Atoms KinEng c_n_contacts' in a chunk of output."""
    header = None
    last = None
    for line in text.splitlines():
        words = line.split()
        if words[:1] == ["Step"]:
            header = words
            continue
        if header and len(words) == len(header):
            try:
                last = dict(zip(header, (float(w) for w in words)))
            except ValueError:
                continue
    return last


def lammps_summary(run: LammpsRun, steps: int) -> dict:
    """Machine-readable results of a LAMMPS run, with the keys of refdem.studies.harness.summarise's."""
    from refdem.studies.harness import block_rates
    cpu_per_wall = float(np.median(np.array(run.block_cpu_fraction)))
    rates = block_rates(run.block_wall, steps, run.particles, cpu_per_wall)
    throughput = rates["particle_steps_per_s"]
    return {
        "code": "LAMMPS", "label": run.label, "systems": run.systems, "particles": run.particles,
        **rates,
        # LAMMPS reports a CPU share per run, not CPU seconds: the wall rate over that share
        "particle_steps_per_cpu_s": throughput / cpu_per_wall if cpu_per_wall > 0 else None,
        "warmup_seconds": run.warmup["seconds"] if run.warmup else None,
        "final_thermo": run.final_thermo,
    }


# ---------------------------------------------------------------------------
# The study
# ---------------------------------------------------------------------------

def impact_check(mp, workdir, binary, speeds=(0.1, 1.0)) -> list[dict]:
    """LAMMPS binary impacts of the exported contacts against refdem.model.impact.binary_impact."""
    from refdem.model.impact import binary_impact
    from refdem.interop.lammps import lammps_impact
    rows = []
    for kind, c in (("pair", mp.particle_particle), ("floor", mp.floor_lid), ("side", mp.side)):
        for v in speeds:
            got = lammps_impact(mp, kind, v, Path(workdir) / f"impact-{v:g}", binary=binary)
            ref = binary_impact(c.K, c.m_eff, c.alpha_lammps, v, no_attraction=mp.no_attraction)
            rows.append({"kind": kind, "speed_m_s": v,
                         "restitution_lammps": got.restitution, "restitution_refdem": ref.restitution,
                         "contact_time_lammps_s": got.contact_time,
                         "contact_time_refdem_s": ref.contact_time,
                         "max_overlap_lammps_m": got.max_overlap, "max_overlap_refdem_m": ref.max_overlap})
    return rows


def study(settings: dict, binary: str, workdir: Path, log) -> dict:
    from refdem.studies.harness import (machine_info, source_info, summarise, time_interleaved,
                                        warm_up_backends)
    from refdem.interop.lammps import (data_file, input_script, lammps_info, mapping, mapping_table,
                         prescribed_initial_state)
    source = source_info()
    load_start = os.getloadavg()
    info = lammps_info(binary)
    if not info["granular"]:
        raise RuntimeError(f"{binary} lacks the GRANULAR package (pair granular, wall/gran/region)")
    case = settings["case"]
    backends = settings.get("backends") or ["reference"]
    compile_info = warm_up_backends(backends, log)
    sizes = sorted({1, settings["batch"]})
    refdem_runs, lammps_runs = [], []
    mp = None
    for systems in sizes:
        configs = prescribed_configs(case, systems)
        log(f"preparing {case} grains x {systems} system(s) (settled packings are cached)")
        state, scene = prescribed_initial_state(configs)
        for backend in backends:      # every backend from the same settled bed
            refdem_runs.append(build_refdem_run(case, configs, state, scene, backend))
        mp = mapping(configs[0])
        wd = workdir / f"x{systems}"
        wd.mkdir(parents=True, exist_ok=True)
        amp = max(c.excitation.amplitude for c in configs)
        (wd / "data.refdem").write_text(data_file(state, mp, amp))
        script = input_script(configs, state, mp, "data.refdem", steps=0,
                              thermo_every=settings["steps"])
        (wd / "in.refdem").write_text(script)
        lammps_runs.append(LammpsRun.start(f"{case} x{systems}", binary, wd, script.splitlines(),
                                           systems, state.n_particles))
    log("binary impacts of the exported contact parameters in LAMMPS")
    impacts = impact_check(mp, workdir, binary)
    W, N = settings["warmup"], settings["steps"]
    for run in refdem_runs:
        t0 = time.perf_counter()
        run.warmup_rebuilds = run.advance(W)[3] if W else 0
        run.check()
        log(f"  refdem {run.label}: {run.particles} particles, warm-up {W} steps in "
            f"{time.perf_counter() - t0:.1f} s")
    for run in lammps_runs:
        run.warmup = run.advance(W, first=True) if W else run.advance(0, first=True)
        log(f"  LAMMPS {run.label}: warm-up {W} steps in {run.warmup['seconds']:.1f} s")
    # refdem x1 (each backend), LAMMPS x1, refdem xS, LAMMPS xS in every round
    nb = len(backends)
    order = [run for k, lam in enumerate(lammps_runs)
             for run in (*refdem_runs[k * nb:(k + 1) * nb], lam)]
    time_interleaved(order, settings["repeats"], N, log)
    for run in refdem_runs:
        run.check()
    for run in lammps_runs:
        run.close()
    ref = [summarise(r, N) for r in refdem_runs]
    for r in ref:
        r["code"] = "refdem" if r["backend"] == "reference" else f"refdem {r['backend']}"
        r["label"] = f"{r['case']} x{r['systems']}"
    lam = [lammps_summary(r, N) for r in lammps_runs]
    plaus = []
    first_backend = [r for r in refdem_runs if r.backend == backends[0]]
    for rr, lr, ls in zip(first_backend, lammps_runs, lam):
        th = ls["final_thermo"] or {}
        plaus.append({"systems": rr.systems, "refdem": refdem_plausibility(rr),
                      "lammps": {"t_s": th.get("Time"), "kinetic_energy_J": th.get("KinEng"),
                                 "pair_contacts": (th["c_n_contacts"] / 2.0
                                                   if "c_n_contacts" in th else None)}})
    ratios = ratios_of([r for r in ref if r["backend"] == "reference"], lam) \
        if "reference" in backends else None
    by_backend = {b: ratios_of([r for r in ref if r["backend"] == b], lam) for b in backends}
    aim_backend = backends[-1]
    return {
        "format": "refdem-bench-lammps-1", "command": "refdem bench lammps",
        "settings": settings, "machine": machine_info(), "lammps": info, "git": source,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "load_average_start": list(load_start), "load_average_end": list(os.getloadavg()),
        "mapping": mp.to_dict(), "mapping_table": mapping_table(mp),
        "impact_check": impacts, "runs": ref + lam, "ratios": ratios or by_backend[aim_backend],
        "ratios_by_backend": by_backend, "compile": compile_info, "plausibility": plaus,
        "aim": AIM, "aim_met": by_backend[aim_backend]["batched_refdem_over_lammps_1"] >= 1.0,
        "fast_aims": fast_aims(by_backend.get("fast")),
    }


#: The compiled backend's aims (per core): one system at least as fast per step as LAMMPS
#: serial, and a batch of 20 at least twice LAMMPS's particle-steps per second.
FAST_AIMS = ("one system: refdem fast / LAMMPS throughput >= 1",
             "batch: refdem fast batch / LAMMPS throughput (same batch) >= 2")


def fast_aims(r) -> dict | None:
    """The fast backend's two aims from its ratios (None without a fast run)."""
    if r is None:
        return None
    one = r["per_systems"].get("1")
    batch = max((v for k, v in r["per_systems"].items() if k != "1"),
                key=lambda v: v["refdem"], default=None)
    out = {"aims": list(FAST_AIMS)}
    if one:
        out["single_ratio"] = one["refdem_over_lammps"]
        out["single_met"] = one["refdem_over_lammps"] >= 1.0
    if batch:
        out["batch_ratio"] = batch["refdem_over_lammps"]
        out["batch_over_lammps_single"] = r["batched_refdem_over_lammps_1"]
        out["batch_met"] = batch["refdem_over_lammps"] >= 2.0
    return out


def ratios_of(ref: list[dict], lam: list[dict]) -> dict:
    """refdem/LAMMPS throughput per core (paired by system count) and the aim's ratio."""
    key = "particle_steps_per_s_per_core"
    cpu = "particle_steps_per_cpu_s"
    by_sys = {}
    for r, l in zip(ref, lam):
        by_sys[str(r["systems"])] = {"refdem": r[key], "lammps": l[key],
                                     "refdem_over_lammps": r[key] / l[key],
                                     "refdem_over_lammps_per_cpu_s": r[cpu] / l[cpu],
                                     "time_per_step_refdem_s": r["time_per_step_s"]["median"],
                                     "time_per_step_lammps_s": l["time_per_step_s"]["median"]}
    lam1 = next(l for l in lam if l["systems"] == 1)[key]
    best = max(ref, key=lambda r: r["systems"])
    lam1_cpu = next(l for l in lam if l["systems"] == 1)[cpu]
    lam_batch = max(lam, key=lambda l: l["systems"])
    return {"per_systems": by_sys, "batched_refdem_over_lammps_1": best[key] / lam1,
            "batched_refdem_over_lammps_1_per_cpu_s": best[cpu] / lam1_cpu,
            "batched_systems": best["systems"],
            # LAMMPS's batch in one run against 20 separate runs (its x1 rate): below 1 when
            # the per-cavity wall fixes, each looping over every atom, cost more than they share
            "lammps_batch_over_single": lam_batch[key] / lam1}


def results_table(runs: list[dict]) -> str:
    from refdem.studies.harness import format_rate as _rate
    head = ("| code | systems | particles | ms/step median | min | max | particle-steps/s "
            "| CPU/wall | per core | per CPU-s |")
    lines = [head, "|" + "---|" * 10]
    for r in runs:
        t = r["time_per_step_s"]
        lines.append(f"| {r['code']} | {r['systems']} | {r['particles']} | {1e3 * t['median']:.3f} "
                     f"| {1e3 * t['min']:.3f} | {1e3 * t['max']:.3f} "
                     f"| {_rate(r['particle_steps_per_s'])} | {r['cpu_per_wall']:.2f} "
                     f"| {_rate(r['particle_steps_per_s_per_core'])} "
                     f"| {_rate(r['particle_steps_per_cpu_s'])} |")
    return "\n".join(lines)


def impact_table(rows: list[dict]) -> str:
    lines = ["| contact | v (m/s) | e LAMMPS | e refdem | t_c LAMMPS/refdem - 1 "
             "| peak overlap LAMMPS/refdem - 1 |", "|" + "---|" * 6]
    for r in rows:
        lines.append(f"| {r['kind']} | {r['speed_m_s']:g} | {r['restitution_lammps']:.5f} "
                     f"| {r['restitution_refdem']:.5f} "
                     f"| {r['contact_time_lammps_s'] / r['contact_time_refdem_s'] - 1:+.1e} "
                     f"| {r['max_overlap_lammps_m'] / r['max_overlap_refdem_m'] - 1:+.1e} |")
    return "\n".join(lines)


def report(result: dict) -> str:
    from refdem.studies.harness import machine_text, source_text
    m, g, s, L = result["machine"], result["git"], result["settings"], result["lammps"]
    rat = result["ratios"]
    out = [f"refdem bench lammps: case {s['case']}, {s['repeats']} blocks of {s['steps']} steps "
           f"after {s['warmup']} warm-up steps, blocks of the four runs interleaved",
           machine_text(m) + f"; load average {result['load_average_start'][0]:.2f} at start, "
           f"{result['load_average_end'][0]:.2f} at end",
           f"LAMMPS: {L['version']} ({L['binary']}), serial, OMP_NUM_THREADS=1, no suffix",
           source_text(g),
           "", "mapping:", result["mapping_table"], "",
           "binary impacts (LAMMPS from the exported input vs refdem.model.impact.binary_impact):",
           impact_table(result["impact_check"]), "",
           results_table(result["runs"]), ""]
    for b, rb in result.get("ratios_by_backend", {"reference": rat}).items():
        for k, v in rb["per_systems"].items():
            out.append(f"{k} system(s): refdem {b}/LAMMPS throughput per core = "
                       f"{v['refdem_over_lammps']:.3f} (per CPU-second "
                       f"{v['refdem_over_lammps_per_cpu_s']:.3f}; per step "
                       f"{1e3 * v['time_per_step_refdem_s']:.3f} ms vs "
                       f"{1e3 * v['time_per_step_lammps_s']:.3f} ms)")
    fa = result.get("fast_aims")
    if fa:
        if "single_ratio" in fa:
            out.append(f"fast aim, one system as fast as LAMMPS: "
                       f"{'met' if fa['single_met'] else 'not met'} ({fa['single_ratio']:.2f})")
        if "batch_ratio" in fa:
            out.append(f"fast aim, a batch at twice LAMMPS's throughput on the same batch: "
                       f"{'met' if fa['batch_met'] else 'not met'} ({fa['batch_ratio']:.2f}; "
                       f"over LAMMPS x1: {fa['batch_over_lammps_single']:.2f})")
    for name, c in result.get("compile", {}).items():
        out.append(f"backend {name}: kernels {'loaded from the cache' if c['cached'] else 'compiled'} "
                   f"in {c['seconds']:.1f} s (not in the timings)")
    backends = result["settings"].get("backends") or ["reference"]
    ra = result.get("ratios_by_backend", {}).get(backends[-1], rat)
    out.append(f"aim ({result['aim']}), refdem {backends[-1]}: "
               f"{'met' if result['aim_met'] else 'not met'} "
               f"(refdem x{ra['batched_systems']} / LAMMPS x1 = "
               f"{ra['batched_refdem_over_lammps_1']:.3f}; per CPU-second "
               f"{ra['batched_refdem_over_lammps_1_per_cpu_s']:.3f})")
    out.append(f"LAMMPS x{rat['batched_systems']} in one run / LAMMPS x1 throughput = "
               f"{rat['lammps_batch_over_single']:.3f} (separate runs would keep the x1 rate)")
    for p in result["plausibility"]:
        r, l = p["refdem"], p["lammps"]
        out.append(f"plausibility x{p['systems']} at t = {r['t_s'] * 1e3:.2f} ms: kinetic energy "
                   f"refdem {r['kinetic_energy_J']:.4g} J, LAMMPS {l['kinetic_energy_J']:.4g} J; "
                   f"particle-pair contacts {r['pair_contacts']} vs {l['pair_contacts']:.0f}")
    return "\n".join(out)


def friction_reference_check(ms=22, log=print) -> list[dict]:
    """Kinetic energy of LAMMPS against refdem on the q32 scene, per friction reference.

    The q32 scene (32 grains, R = 15 mm, 10 steps per contact, prescribed,
    from the settled bed at rest) run ``ms`` ms by both codes, with the
    friction regularisation matched at the impact overlap
    (``friction_reference="impact"``), at one grain's weight (the default),
    and without friction (mu = 0). Returns, per variant, LAMMPS/refdem - 1 of
    the kinetic energy every millisecond; ``log`` prints one line each.
    The numbers of refdem/interop/lammps.py's docstring and docs/performance.md
    (needs LAMMPS with GRANULAR; about a minute).
    """
    from refdem.interop.lammps import (data_file, input_script, mapping, prescribed_initial_state,
                         run_lammps, thermo_rows)
    from refdem.model.presets import table1_contact_model
    from refdem.studies.harness import damper_config
    ms = int(ms)
    if ms < 3:
        raise ValueError(f"ms = {ms!r} is out of range: must be an integer >= 3")
    out = []
    for ref, mu in (("impact", None), ("weight", None), ("weight", 0.0)):
        cm = table1_contact_model()
        if mu is not None:
            pp, pw = cm.particle_particle, cm.particle_wall
            cm = cm.with_(particle_particle=pp.__class__(pp.stiffness, pp.alpha, mu),
                          particle_wall=pw.__class__(pw.stiffness, pw.alpha, mu))
        cfgs = [damper_config("q32", model="prescribed", contacts=cm)]
        state, scene = prescribed_initial_state(cfgs)
        mp = mapping(cfgs[0], friction_reference=ref)
        every = int(round(1e-3 / cfgs[0].time_step()))
        total = ms * every
        with tempfile.TemporaryDirectory(prefix="refdem-q32-") as d:
            text = run_lammps(input_script(cfgs, state, mp, steps=total, thermo_every=every), d,
                              files={"data.refdem": data_file(state, mp, cfgs[0].excitation.amplitude)})
        rows = thermo_rows(text)
        run = build_refdem_run("q32", cfgs, state, scene)
        rel = []
        for k in range(1, ms + 1):
            run.advance(every)
            ke = 0.5 * scene.m * float(np.sum(run.state.vel ** 2))
            rel.append(float(rows[k, 3] / ke - 1.0))
        rec = {"friction_reference": ref, "mu": cm.particle_particle.friction,
               "t_ms": list(range(1, ms + 1)), "kinetic_energy_lammps_over_refdem_minus_1": rel}
        out.append(rec)
        log(f"friction reference {ref}, mu = {rec['mu']:g}: LAMMPS/refdem - 1 of the kinetic "
            f"energy at 2 ms {rel[1]:+.4f}; largest |.| from 4 to {ms} ms {max(map(abs, rel[3:])):.4f}")
    return out


#: The parser's description (refdem.studies.harness.study_parser).
DESCRIPTION = ("refdem against LAMMPS (GRANULAR, Hertz + Tsuji) on the same prescribed-motion "
               "scene, side by side.")


def add_arguments(p) -> None:
    """The options of ``refdem bench lammps``."""
    from refdem.studies.harness import add_backends_option, add_timing_options
    p.add_argument("--case", help="a refdem bench case (default 320; --quick: q32)")
    add_timing_options(p, DEFAULTS, QUICK)
    add_backends_option(p)
    p.add_argument("--lammps", metavar="BINARY", help="LAMMPS executable (default: lmp on PATH "
                                                      "or $REFDEM_LAMMPS)")
    p.add_argument("--workdir", metavar="DIR",
                   help="keep the LAMMPS inputs and logs here (default: a temporary directory)")
    p.add_argument("--output", metavar="FILE.json", help="write every number as JSON")


def settings_from(args) -> dict:
    """Settings from the options, checked as ``refdem bench`` checks its own."""
    from refdem.studies.harness import checked_settings
    return checked_settings(args, DEFAULTS, QUICK)


def run(args) -> dict:
    """Settings, LAMMPS binary and working directory of the options; then :func:`study`."""
    from refdem.studies.harness import log_stderr
    from refdem.interop.lammps import find_lammps
    settings = settings_from(args)
    prescribed_configs(settings["case"], 1)
    binary = find_lammps(args.lammps)
    if binary is None:
        raise RuntimeError("no LAMMPS executable found (Debian: apt-get install lammps, which "
                           "gives lmp; or --lammps BINARY / $REFDEM_LAMMPS)")
    if args.workdir:
        workdir = Path(args.workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        return study(settings, binary, workdir, log_stderr)
    with tempfile.TemporaryDirectory(prefix="refdem-lammps-") as tmp:
        return study(settings, binary, Path(tmp), log_stderr)


def main(argv=None) -> int:
    """Entry point of ``python -m refdem.studies.lammps`` (``refdem bench lammps``):
    refdem.studies.harness.main; returns the exit status."""
    from refdem.studies import harness
    return harness.main(sys.modules[__name__], argv)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
