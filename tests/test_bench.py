"""`refdem bench` runs and writes well-formed results (no assertion on speed).

Speed is checked by reading the benchmark (docs/performance.md), never by a
test: the machines are shared and noisy. These tests run the tiny --quick
configuration (32 grains, settled in a few seconds into a temporary cache).
"""

import json
import math

import pytest

from refdem.studies import harness
from refdem.studies import speed as bench


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("refdem-cache")


def _positive_finite(x):
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


def test_quick_json(cache, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REFDEM_CACHE", str(cache))
    out = tmp_path / "x.json"
    assert bench.main(["--quick", "--output", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["format"] == "refdem-bench-1"
    assert data["settings"]["repeats"] == 2 and data["settings"]["steps"] == 100
    for key in ("machine", "nproc", "cpu_model", "python", "numpy", "thread_variables"):
        assert key in data["machine"]
    assert "commit" in data["git"] and "dirty" in data["git"]
    runs = data["runs"]
    # the reference and (installed with the test extra) the fast backend, from the same bed
    assert [(r["case"], r["systems"], r["backend"]) for r in runs] == [
        ("q32", 1, "reference"), ("q32", 1, "fast"), ("q32", 4, "reference"), ("q32", 4, "fast")]
    assert data["settings"]["backends"] == ["reference", "fast"]
    for a, b in ((runs[0], runs[1]), (runs[2], runs[3])):   # the same bed, the same contacts
        assert a["contacts_per_step"] == pytest.approx(b["contacts_per_step"], rel=0.05)
    for r in runs:
        assert r["particles"] == 32 * r["systems"]
        assert len(r["block_times_s"]) == 2 and all(map(_positive_finite, r["block_times_s"]))
        t = r["time_per_step_s"]
        assert all(_positive_finite(t[k]) for k in ("median", "min", "max"))
        assert t["min"] <= t["median"] <= t["max"]
        for key in ("particle_steps_per_s", "particle_steps_per_s_per_core",
                    "particle_steps_per_cpu_s", "cpu_per_wall", "contacts_per_step",
                    "contacts_per_step_per_system", "dt_s", "simulated_time_s"):
            assert _positive_finite(r[key]), key
        assert r["particle_steps_per_s"] == pytest.approx(
            r["particles"] * r["steps_per_block"] / (t["median"] * r["steps_per_block"]))
        assert r["verlet_rebuilds_timed"] >= 0 and r["verlet_rebuilds_warmup"] >= 0
        assert r["frequencies_hz"] and len(r["frequencies_hz"]) == r["systems"]
    # the batch spreads its frequencies over 7.0-9.5 Hz
    assert runs[2]["frequencies_hz"][0] == pytest.approx(7.0)
    assert runs[2]["frequencies_hz"][-1] == pytest.approx(9.5)
    assert [(r["case"], r["systems"], r["backend"]) for r in data["ratios"]] == [
        ("q32", 4, "reference"), ("q32", 4, "fast")]
    for rat in data["ratios"]:
        assert _positive_finite(rat["throughput_ratio"])
        assert _positive_finite(rat["throughput_ratio_of_medians"])
    assert [(b["systems"], b["backend"]) for b in data["backend_ratios"]] == [(1, "fast"), (4, "fast")]
    assert all(_positive_finite(b["over_reference_wall"]) for b in data["backend_ratios"])
    assert set(data["compile"]) == {"fast"} and data["compile"]["fast"]["seconds"] >= 0
    text = capsys.readouterr().out
    assert "particle-steps/s" in text and "batched/unbatched" in text


def test_quick_profile_and_markdown(cache, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("REFDEM_CACHE", str(cache))
    out, md = tmp_path / "p.json", tmp_path / "p.md"
    assert bench.main(["--quick", "--batch", "2", "--repeats", "3", "--steps", "20",
                       "--warmup", "10", "--profile", "--output", str(out),
                       "--markdown", str(md), "--backend", "reference"]) == 0
    data = json.loads(out.read_text())
    assert [r["systems"] for r in data["runs"]] == [1, 2]
    for prof in data["profile"]:
        phases = prof["phases_s_per_step"]
        for name in (bench.PHASE_STEP, bench.PHASE_FORCES, bench.PHASE_UPDATE, bench.PHASE_WALLS,
                     bench.PHASE_LAW, bench.PHASE_PAIRS, bench.PHASE_BINCOUNT):
            assert _positive_finite(phases[name]), name
        assert prof["not_found"] == []      # PHASE_OF names only functions the model defines
        assert all(math.isfinite(v) and v >= 0 for v in phases.values())
        # exclusive phase times add up to (at most) the profiled step, that of the median block
        assert sum(phases.values()) <= prof["time_per_step_s"] * 1.001
        assert prof["time_per_step_s"] * 20 == pytest.approx(sorted(prof["block_times_s"])[1])
    assert data["cprofile"] and data["cprofile"][0]["top"]
    assert all(_positive_finite(row["calls_per_step"]) for row in data["cprofile"][0]["top"])
    table = md.read_text()
    assert "| case |" in table and "| phase |" in table
    # nothing was patched: the model's module attributes are its own
    from refdem.model import forces
    from refdem.model import integrate
    import numpy as np
    assert forces.np is np
    assert not hasattr(integrate.compute_forces, "__wrapped__")
    assert "cProfile" in capsys.readouterr().out


def test_phase_times_attribute_own_times_by_module_and_name(tmp_path):
    """cProfile's own times go to the phase of the function's code (module, name), a helper's
    to its callers' phases in proportion to the time under each, the harness's nowhere."""
    from pathlib import Path

    def code(module):
        return str(tmp_path / f"{module}.py")
    modules = {Path(code(m)).resolve(): m for m in
               ("refdem.model.forces", "refdem.model.geometry", "refdem.model.integrate",
                "refdem.model.neighbors", "refdem.studies.harness")}
    adv = (code("refdem.model.integrate"), 1, "advance")
    cf = (code("refdem.model.forces"), 2, "compute_forces")
    wc = (code("refdem.model.geometry"), 3, "wall_contacts")
    take = (code("refdem.model.forces"), 4, "take")                  # the model's helper
    np_take = ("/numpy/_core/fromnumeric.py", 5, "take")             # NumPy's, under it
    builtin = ("~", 0, "<method 'take' of 'numpy.ndarray' objects>")
    update = (code("refdem.model.neighbors"), 6, "update")           # co_name of VerletList.update
    tally = (code("refdem.studies.harness"), 7, "count")            # the harness's observer
    # func: (primitive calls, calls, own s, cumulative s, {caller: (calls, prim., own s, cum. s)})
    stats = {
        adv: (1, 1, 1.0, 20.0, {}),
        cf: (1, 1, 2.0, 10.0, {adv: (1, 1, 2.0, 10.0)}),
        wc: (1, 1, 3.0, 4.0, {cf: (1, 1, 3.0, 4.0)}),
        take: (4, 4, 0.4, 1.6, {cf: (1, 1, 0.1, 0.4), wc: (3, 3, 0.3, 1.2)}),
        np_take: (4, 4, 0.8, 1.2, {take: (4, 4, 0.8, 1.2)}),
        builtin: (4, 4, 0.4, 0.4, {np_take: (4, 4, 0.4, 0.4)}),
        update: (1, 1, 0.5, 0.5, {adv: (1, 1, 0.5, 0.5)}),
        tally: (1, 1, 5.0, 6.0, {adv: (1, 1, 5.0, 6.0)}),
        ("~", 0, "<built-in method time.perf_counter>"): (1, 1, 1.0, 1.0, {tally: (1, 1, 1.0, 1.0)}),
    }
    got = bench.phase_times(stats, modules)
    # take's callers: compute_forces 0.4 s, wall_contacts 1.2 s under it: 1/4 and 3/4
    assert got == pytest.approx({bench.PHASE_STEP: 1.0, bench.PHASE_UPDATE: 0.5,
                                 bench.PHASE_FORCES: 2.0 + 0.1 + 0.25 * 1.2,
                                 bench.PHASE_WALLS: 3.0 + 0.3 + 0.75 * 1.2})
    assert sum(got.values()) <= sum(v[2] for v in stats.values())
    # the table names what the model defines
    assert bench.phases_not_found() == []


def test_bad_arguments(capsys):
    assert bench.main(["--cases", "nonsense"]) == 2
    assert "unknown case" in capsys.readouterr().err
    assert bench.main(["--repeats", "0"]) == 2
    with pytest.raises(SystemExit):
        bench.main(["--no-such-option"])


def test_shared_study_helpers(tmp_path, capsys):
    """The plumbing every study shares: settings merge, interleaved blocks, rates, main tail."""
    import argparse

    # options given (not None) override the defaults or the quick ones; keys without an option stay
    args = argparse.Namespace(quick=True, steps=7, batch=None)
    s = harness.merge_settings(args, {"batch": 20, "steps": 500, "other": 1},
                             {"batch": 4, "steps": 100, "other": 2})
    assert s == {"batch": 4, "steps": 7, "other": 2}

    # block 1 of every run, then block 2, ...; after_round after each round
    order = []

    class Fake:
        def __init__(self, name):
            self.name = name

        def timed(self, steps):
            order.append((self.name, steps))
    messages = []
    harness.time_interleaved([Fake("a"), Fake("b")], 2, 5, messages.append,
                           after_round=lambda: order.append("|"))
    assert order == [("a", 5), ("b", 5), "|", ("a", 5), ("b", 5), "|"]
    assert messages == ["timing block 1/2 (5 steps of every run)",
                        "timing block 2/2 (5 steps of every run)"]

    rates = harness.block_rates([0.2, 0.1, 0.4], 10, 50, 0.5)
    assert rates["time_per_step_s"] == pytest.approx({"median": 0.02, "min": 0.01, "max": 0.04})
    assert rates["particle_steps_per_s"] == pytest.approx(50 * 10 / 0.2)
    assert rates["particle_steps_per_s_per_core"] == rates["particle_steps_per_s"]  # < 1 core: as 1
    assert harness.block_rates([1.0], 1, 1, 2.0)["particle_steps_per_s_per_core"] == 0.5

    # the tail of main(): exit 2 on ValueError, 1 on RuntimeError, else report and JSON
    parser = argparse.ArgumentParser(prog="refdem bench demo")
    parser.add_argument("--output")

    def fail(exc):
        def run(args):
            raise exc
        return run
    assert harness.study_main(parser, [], fail(ValueError("--x = 0 is out of range")), str) == 2
    assert capsys.readouterr().err == "refdem bench demo: error: --x = 0 is out of range\n"
    assert harness.study_main(parser, [], fail(RuntimeError("blew up")), str) == 1
    assert "refdem bench demo: error: blew up" in capsys.readouterr().err
    out = tmp_path / "sub" / "r.json"
    seen = []
    assert harness.study_main(parser, ["--output", str(out)], lambda args: {"a": 1},
                              lambda r: f"report {r['a']}", after=lambda a, r: seen.append(r)) == 0
    assert capsys.readouterr().out == "report 1\n"
    assert json.loads(out.read_text()) == {"a": 1} and seen == [{"a": 1}]
    out.unlink()
    assert harness.study_main(parser, ["--output", str(out)], lambda args: {"a": 1}, str,
                              write_output=False) == 0
    assert not out.exists()


# --- the registry, the harness and the one main ----------------------------------------

def _study_modules():
    from pathlib import Path
    import refdem.studies
    return sorted(Path(refdem.studies.__file__).parent.glob("*.py"))


def test_no_study_imports_another_modules_private_names():
    """No module of refdem/studies imports an underscore name from another one (the harness
    holds what they share, under public names), and none but speed's own entry point
    imports from speed.py (its benchmark is no harness)."""
    import ast
    problems = []
    for path in _study_modules():
        here = f"refdem.studies.{path.stem}"
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ImportFrom) or node.module is None:
                continue
            module = node.module
            names = [a.name for a in node.names]
            if module == "refdem.studies":          # from refdem.studies import speed, ...
                if "speed" in names and here != "refdem.studies.speed":
                    problems.append(f"{path.name}:{node.lineno} imports refdem.studies.speed")
                continue
            if not module.startswith("refdem.studies.") or module == here:
                continue
            private = [n for n in names if n.startswith("_")]
            if private:
                problems.append(f"{path.name}:{node.lineno} imports {private} from {module}")
            if module == "refdem.studies.speed":
                problems.append(f"{path.name}:{node.lineno} imports {names} from speed.py")
    assert not problems, "\n".join(problems)


def test_the_registry_imports_no_study_and_names_every_study_module():
    """The registry lists its modules as text (``refdem --help`` imports none of them); every
    module of refdem/studies but the package's own (harness, registry, __init__) is a
    registered study, and each gives what the harness's main runs."""
    import subprocess
    import sys

    from refdem.studies import registry
    code = ("import sys, refdem.studies.registry\n"
            "print(sorted(m for m in sys.modules if m.startswith('refdem.studies.')))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "['refdem.studies.registry']"
    modules = {f"refdem.studies.{p.stem}" for p in _study_modules()} - {
        "refdem.studies.__init__", "refdem.studies.harness", "refdem.studies.registry"}
    assert {s.module for s in registry.STUDIES} == modules
    assert len(set(registry.names())) == len(registry.STUDIES) and registry.DEFAULT == "speed"
    for study in registry.STUDIES:
        module = study.load()
        for name in ("DESCRIPTION", "add_arguments", "run", "report", "main"):
            assert hasattr(module, name), f"{study.module} has no {name}"
        assert harness.study_parser(module).prog == f"refdem bench {study.name}"
    with pytest.raises(KeyError, match="no study 'nope'"):
        registry.by_name("nope")


def test_the_architecture_lists_every_registered_study():
    """docs/architecture.md's section on refdem/studies names every study of the registry."""
    from pathlib import Path

    from refdem.studies import registry
    text = (Path(__file__).resolve().parents[1] / "docs" / "architecture.md").read_text(
        encoding="utf-8")
    section = text.split("### refdem/studies", 1)[1].split("\n### ", 1)[0]
    missing = [s.name for s in registry.STUDIES if f"`{s.name}`" not in section]
    assert not missing, f"docs/architecture.md's refdem/studies section does not list {missing}"


def test_the_scene_builder_names_its_cases_and_refuses_others():
    cfg = harness.damper_config("q32", frequency=7.0)
    assert cfg.particles_per_cavity == 32 and cfg.cavities.count == 1
    assert cfg.excitation.frequency == 7.0 and cfg.numerics.steps_per_contact == 10.0
    assert harness.damper_config("192").particles_per_cavity == 192
    assert harness.damper_config("48").particles_per_cavity == 48
    soft = harness.damper_config("soft16", radius=0.02)
    assert soft.cavities.radius == 0.02 and soft.particles_per_cavity == 16
    assert soft.contacts == harness.damper_config(contact_scale=0.1).contacts
    with pytest.raises(ValueError, match="unknown case 'big'"):
        harness.damper_config("big")


def test_refdem_bench_imports_only_the_studies_it_runs():
    """The registry lists every study from its summary; ``refdem bench STUDY`` imports that
    study (and speed, whose options are refdem bench's own), not the seven others."""
    import subprocess
    import sys
    code = ("import sys, contextlib, io\n"
            "from refdem.cli.bench import cmd_bench\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            "    cmd_bench(sys.argv[1:])\n"
            "assert sys.argv[1] != '--help' or 'stationarity' in out.getvalue()\n"
            "print(' '.join(sorted(m for m in sys.modules if m.startswith('refdem.studies.'))))\n")
    for argv, studies in ((["--help"], ["speed"]), (["chatter", "--help"], ["chatter", "speed"])):
        done = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                              check=True)
        loaded = done.stdout.split()
        assert sorted(m.rsplit(".", 1)[1] for m in loaded
                      if m.rsplit(".", 1)[1] not in ("harness", "registry")) == studies, loaded
