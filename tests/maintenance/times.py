"""The times a user reads, measured: a maintainers' tool, run in a checkout.

README.md, ``refdem run --help`` and docs/performance.md quote how long the user-facing
commands take. Those numbers must be true on the machine they name, so they are measured
by this tool and written in one place, ``refdem/cli/times.json`` (package data): the
CLI's help texts read it (refdem.cli.times, which imports no benchmark), and
tests/test_times.py checks that README.md and docs/performance.md quote the same rounded
values (refdem.cli.times.human). Re-measure, from the checkout's root, with::

    python -m tests.maintenance.times --write   # 23 min at 9e3bcbe on a quiet 2-core machine (32 min at 4de8812)

(``refdem bench times --write`` before the tool moved out of the package: the same work.)
Each task runs as a fresh process (``python -m refdem ...``, what a user types, from the
checkout's root), its wall time measured from outside; the "cold" tasks run with an empty packing cache
($REFDEM_CACHE pointed at a new directory: settling included), the others with the cache
the cold task filled. The machine's load average before and after each task is recorded:
a number measured beside another computation is not the machine's time, and the report
says so (``loaded``: the 1-minute load average above half a core per CPU at the start).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from refdem.cli import times as quoting
from refdem.cli.times import earlier_on, human, slowest_earlier, times_measured_on_data
from refdem.run.files import atomic_write_text

#: The checkout: refdem/ the package, tests/maintenance/ this tool.
ROOT = Path(__file__).resolve().parents[2]
#: Where the measured times live (package data, read by the CLI's help texts).
TIMES_FILE = ROOT / "refdem" / "cli" / "times.json"

#: The tasks: key -> (what a user runs, argv after ``python -m`` (run from the checkout's
#: root), cache: "cold" (empty packing cache) or "warm", what the time includes). ``{out}``
#: is a fresh directory. Ordered so that each warm task finds the bed its cold task settled.
#: (tutorial_01 was ``refdem bench notebooks 01 --check`` before the notebook runner moved
#: to tests/maintenance: the same work under its new name.)
TASKS = {
    "table": ("refdem table", ["refdem", "table"], "warm",
              "the paper's Table 1 and derived constants"),
    "tutorial_01": ("python -m tests.maintenance.notebooks 01 --check",
                    ["tests.maintenance.notebooks", "01", "--check"], "warm",
                    "tutorials/01_contact_and_restitution.ipynb executed in a fresh kernel "
                    "(python -m tests.maintenance.notebooks 01 --check in a checkout; needs the "
                    "notebooks or test extra)"),
    "quick_cold": ("refdem run --quick", ["refdem", "run", "--quick", "--out", "{out}"], "cold",
                   "first time: settling 5 x 40 grains, then 0.3 s of shaking"),
    "quick": ("refdem run --quick", ["refdem", "run", "--quick", "--out", "{out}"], "warm",
              "with the packing cached"),
    "run_cold": ("refdem run", ["refdem", "run", "--out", "{out}"], "cold",
                 "first time: settling 5 x 192 grains, then 3 s of shaking (reference backend)"),
    "run": ("refdem run", ["refdem", "run", "--out", "{out}"], "warm", "with the packing cached"),
    "run_fast": ("refdem run --backend fast",
                 ["refdem", "run", "--backend", "fast", "--out", "{out}"],
                 "warm", "packing cached, Numba's kernels cached by an earlier run"),
}


#: How many earlier measurements times.json keeps (``"earlier"``, newest first).
EARLIER_KEPT = 4


def load_average() -> float | None:
    """The 1-minute load average (None where the OS has none)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def wait_for_quiet(limit: float, max_wait: float = 180.0, poll: float = 5.0) -> float:
    """Wait (at most ``max_wait`` s) until the 1-minute load average is at most ``limit``:
    the previous task's own load decays first (a task that held one core leaves a load
    average near 1 behind it). Returns the load average then (None where there is none)."""
    t0 = time.monotonic()
    load = load_average()
    while load is not None and load > limit and time.monotonic() - t0 < max_wait:
        time.sleep(poll)
        load = load_average()
    return load


def _python_m(argv, out: str, cache_dir: Path, cache: str, timeout: float, extra=()):
    """``python -m ARGV EXTRA`` (``{out}`` in ARGV filled in) in a fresh process in the
    checkout's root, with the packing cache ``cache_dir/cache``; its CompletedProcess
    (stdout, stderr captured)."""
    env = dict(os.environ, REFDEM_CACHE=str(cache_dir / cache))
    args = [sys.executable, "-m", *(a.format(out=out) for a in argv), *extra]
    return subprocess.run(args, env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)


def _failed(what: str, proc) -> RuntimeError:
    return RuntimeError(f"{what} exited with status {proc.returncode}: "
                        f"{proc.stderr.strip()[-500:]}")


def run_task(key: str, cache_dir: Path, timeout: float) -> dict:
    """Run one task of :data:`TASKS` in a fresh process; its wall time (s), exit status and
    the load average before and after. A task that fails is a RuntimeError (a time of a
    command that did not work is not a time)."""
    command, argv, cache, what = TASKS[key]
    with tempfile.TemporaryDirectory(prefix=f"refdem-times-{key}-") as out:
        load0 = load_average()
        t0 = time.perf_counter()
        proc = _python_m(argv, out, cache_dir, cache, timeout)
        wall = time.perf_counter() - t0
        shaking, response = None, None
        run_file = Path(out) / "run.npz"
        if run_file.exists():   # a run: its shaking time, and what it gave (the docs quote it)
            from refdem.run.simulate import SimulationResult
            res = SimulationResult.load(run_file)
            shaking = float(res.wall_time)
            response = {"rms_x_mm": 1e3 * float(res.rms_x),
                        "rms_x_stderr_mm": 1e3 * float(res.rms_x_stderr),
                        "steady_start_s": float(res.steady_start), "settled": res.settled,
                        "steady_reason": res.steady_reason, "backend": res.backend}
    if proc.returncode != 0:
        raise _failed(f"{command} (task {key})", proc)
    return {"key": key, "command": command, "cache": cache, "what": what, "seconds": wall,
            "shaking_seconds": shaking, "response": response, "load_before": load0,
            "load_after": load_average(), "warnings": warning_lines(proc.stderr)}


def warning_lines(stderr: str) -> list[str]:
    """The lines of a command's stderr that warn ("refdem: warning: ...", a Python
    ``...Warning: ...``, a logged WARNING): a first run must print none (issue 15), so the
    study records them beside the time and tests/test_times.py checks the record."""
    return [line.strip() for line in stderr.splitlines() if "warning" in line.lower()]


#: How long the untimed warm-up of a warm task shakes (s): enough to settle and cache its
#: bed and, on the fast backend, to compile and cache the kernels.
WARM_UP_DURATION = 0.05


def warm_up(key: str, cache_dir: Path, timeout: float) -> None:
    """Before a warm task of ``refdem run`` is timed: the same command, untimed, shaking
    only :data:`WARM_UP_DURATION` s, so that its bed is in the packing cache (when its cold
    task was not measured first, the warm task would otherwise settle it, 30-90 s) and the
    fast backend's kernels are in Numba's cache (its quoted time is that of a later run,
    which loads them; the first use compiles for 10-30 s more). Other tasks need none."""
    command, argv, cache, _ = TASKS[key]
    if cache != "warm" or argv[:2] != ["refdem", "run"]:
        return
    with tempfile.TemporaryDirectory(prefix="refdem-times-warm-up-") as out:
        proc = _python_m(argv, out, cache_dir, cache, timeout,
                       extra=("--duration", str(WARM_UP_DURATION)))
    if proc.returncode != 0:
        raise _failed(f"the warm-up of {command} (task {key})", proc)


def measure(keys, timeout: float = 3600.0, progress=True) -> dict:
    """Run the tasks ``keys`` (in :data:`TASKS` order) and return the study's result."""
    from refdem.studies.harness import git_info, machine_info
    unknown = sorted(set(keys) - set(TASKS))
    if unknown:
        raise ValueError(f"tasks = {unknown}: not tasks of tests.maintenance.times (one of "
                         f"{list(TASKS)})")
    tasks = []
    git = git_info()   # the source measured: taken before, checked after
    with tempfile.TemporaryDirectory(prefix="refdem-times-cache-") as cache:
        cache_dir = Path(cache)
        # the cold tasks fill "cold"; the warm tasks read it: run the cold ones first
        (cache_dir / "warm").symlink_to(cache_dir / "cold", target_is_directory=True)
        (cache_dir / "cold").mkdir()
        for key in [k for k in TASKS if k in keys]:
            if progress:
                print(f"times: {TASKS[key][0]} ({key}) ...", file=sys.stderr, flush=True)
            warm_up(key, cache_dir, timeout)
            wait_for_quiet(0.5 * (os.cpu_count() or 1))
            tasks.append(run_task(key, cache_dir, timeout))
            if progress:
                print(f"times: {key}: {tasks[-1]['seconds']:.1f} s", file=sys.stderr, flush=True)
    nproc = os.cpu_count() or 1
    if git_info()["commit"] != git["commit"]:   # the checkout moved while measuring
        git = dict(git, dirty=True)
    stamp = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    machine = machine_info()
    for t in tasks:   # each task keeps its provenance (--write merges tasks of several runs)
        t.update(commit=git["commit"], dirty=git["dirty"], time=stamp,
                 loaded=t["load_before"] is not None and t["load_before"] > 0.5 * nproc,
                 nproc=machine["nproc"], cpu_model=machine["cpu_model"])
    return {"study": "times", "git": git, "machine": machine, "time": stamp,
            "loaded": any(t["loaded"] for t in tasks), "tasks": {t["key"]: t for t in tasks}}


def read_times(path: Path | None = None) -> dict:
    """The committed measurement (:data:`TIMES_FILE`, the checkout's); {} if there is none."""
    # TIMES_FILE looked up at the call (a test redirects it)
    return quoting.read_times(Path(path if path is not None else TIMES_FILE))


def report(result: dict) -> str:
    from refdem.studies.harness import machine_text, source_text
    lines = [f"tests.maintenance.times: {result['time']}", source_text(result["git"]),
             machine_text(result["machine"])]
    if result["loaded"]:
        lines.append("WARNING: the machine was loaded (1-minute load average above half its "
                     "CPUs before a task): these are not the machine's times")
    lines += ["", f"{'task':12s} {'command':28s} {'cache':5s} {'wall':>9s} {'quoted':>8s} "
              f"{'shaking':>9s} {'load':>10s}"]
    for t in result["tasks"].values():
        shake = f"{t['shaking_seconds']:8.1f}s" if t["shaking_seconds"] is not None else ""
        load = (f"{t['load_before']:.1f}-{t['load_after']:.1f}"
                if t["load_before"] is not None else "")
        lines.append(f"{t['key']:12s} {t['command']:28s} {t['cache']:5s} {t['seconds']:8.1f}s "
                     f"{human(t['seconds']):>8s} {shake:>9s} {load:>10s}")
    for t in result["tasks"].values():
        for line in t.get("warnings", []):
            lines.append(f"{t['key']}: printed: {line}")
    for t in result["tasks"].values():
        r = t.get("response")
        if r:
            lines.append(f"{t['key']}: rms x = {r['rms_x_mm']:.3f} +- {r['rms_x_stderr_mm']:.3f} mm "
                         f"(one run's error), window from {r['steady_start_s']:.3f} s, "
                         f"{r['steady_reason'] or 'no verdict'} ({r['backend']})")
    return "\n".join(lines)


def markdown(result: dict) -> str:
    """docs/performance.md's table of the times a user reads (each row with its commit and
    the machine's load average before and after the task)."""
    m = result["machine"]
    lines = [f"Measured by `python -m tests.maintenance.times --write` on {m['nproc']} CPUs ({m['cpu_model']}), "
             f"Python {m['python']}; load: the 1-minute load average before and after the task "
             "(a loaded machine: above half its CPUs before).", "",
             "| command | packing cache | wall time | quoted | of which shaking | load | commit, date | what |",
             "|---|---|---|---|---|---|---|---|"]
    for t in result["tasks"].values():
        shake = f"{t['shaking_seconds']:.1f} s" if t["shaking_seconds"] is not None else ""
        load = (f"{t['load_before']:.1f} / {t['load_after']:.1f}"
                + (" (loaded)" if t.get("loaded") else "")) if t["load_before"] is not None else ""
        lines.append(f"| `{t['command']}` | {t['cache']} | {t['seconds']:.1f} s | "
                     f"{human(t['seconds'])} | {shake} | {load} | {t['commit']}"
                     f"{' (dirty)' if t.get('dirty') else ''}, {t['time'][:10]} | {t['what']} |")
    return "\n".join(lines) + "\n"


#: The generated blocks: README.md's short table and docs/performance.md's full one sit
#: between these markers; ``--write`` rewrites them, tests/test_times.py checks them.
BLOCK_BEGIN = "<!-- tests/maintenance/times.py: generated from refdem/cli/times.json -->"
BLOCK_END = "<!-- end of tests/maintenance/times.py -->"
#: README's rows: (what, in Markdown; the cold task; the warm task).
README_ROWS = (("`refdem table`", None, "table"),
               ("tutorial 01 (`python -m tests.maintenance.notebooks 01 --check`)", None,
                "tutorial_01"),
               ("`refdem run --quick`", "quick_cold", "quick"),
               ("`refdem run`", "run_cold", "run"),
               ("`refdem run --backend fast`", None, "run_fast"))


def readme_block(data: dict) -> str:
    """README.md's table of times (from the committed measurement ``data``)."""
    tasks = data.get("tasks", {})

    def cell(key):
        return human(tasks[key]["seconds"]) if key in tasks else ("" if key is None else
                                                                    "not measured")
    lines = ["| command | first time (grains settled) | packing cached |", "|---|---|---|"]
    lines += [f"| {label} | {cell(cold)} | {cell(warm)} |" for label, cold, warm in README_ROWS]
    if tasks:
        lines += ["", f"Measured by `python -m tests.maintenance.times --write` "
                      f"({times_measured_on_data(data)}; "
                      "docs/performance.md has the table with the load of the machine)."]
        if all("warnings" in t for t in tasks.values()):   # recorded since the study kept them
            warned = [f"`{t['command']}`" for t in tasks.values() if t["warnings"]]
            lines[-1] += (" None of them printed a warning." if not warned else
                          f" Printed a warning: {', '.join(dict.fromkeys(warned))}.")
        other = slowest_earlier(data)
        if other is not None:
            earlier, low, high = other
            run = earlier["tasks"].get("run_cold")
            lines[-1] += (f" The slowest earlier measurement on as many CPUs ({earlier_on(earlier)}) "
                          f"took {low:.1f}-{high:.1f} times as long"
                          + (f" (`refdem run` {human(run)} the first time)" if run else "")
                          + ": machines of one kind differ, and so does the code between "
                            "commits, so allow for that.")
    return "\n".join(lines) + "\n"


def merge(old: dict, result: dict) -> dict:
    """times.json after ``--write``: the new tasks over the old ones; the old tasks the new
    ones replace, grouped by the measurement (commit and time) they came from, are kept in
    ``"earlier"`` (seconds per task, the machine's CPU count and CPU model), newest first,
    at most :data:`EARLIER_KEPT`. A task re-timed the same day on the same kind of CPU
    is a retake, not history: it is not kept (re-timing one task must not push the
    measurements of other days out)."""
    old_tasks = old.get("tasks", {})
    old_machine = old.get("machine", {})
    tasks = {**old_tasks, **result["tasks"]}
    replaced = {}
    for key, new in result["tasks"].items():
        t = old_tasks.get(key)
        if t is None:
            continue
        # the task's own machine (recorded since 9e3bcbe), else the file's
        nproc = t.get("nproc", old_machine.get("nproc"))
        cpu = t.get("cpu_model", old_machine.get("cpu_model"))
        if (str(t.get("time", ""))[:10] == str(new.get("time", ""))[:10]
                and cpu == new.get("cpu_model", result.get("machine", {}).get("cpu_model"))):
            continue
        entry = replaced.setdefault((t.get("commit"), t.get("time")), {
            "commit": t.get("commit", "?"), "time": t.get("time", "?"), "loaded": False,
            "nproc": nproc, "cpu_model": cpu, "tasks": {}})
        entry["tasks"][key] = t["seconds"]
        entry["loaded"] = entry["loaded"] or bool(t.get("loaded"))
    earlier = sorted(replaced.values(), key=lambda e: e["time"], reverse=True)
    earlier = (earlier + list(old.get("earlier", [])))[:EARLIER_KEPT]
    return dict(result, tasks={k: tasks[k] for k in TASKS if k in tasks},
                loaded=any(t.get("loaded") for t in tasks.values()), earlier=earlier)


def replace_block(text: str, block: str, name: str = "the file") -> str:
    """``text`` with what stands between BLOCK_BEGIN and BLOCK_END replaced by ``block``."""
    try:
        head, rest = text.split(BLOCK_BEGIN + "\n", 1)
        _, tail = rest.split(BLOCK_END, 1)
    except ValueError:
        raise ValueError(f"{name} has no block {BLOCK_BEGIN!r} ... {BLOCK_END!r}") from None
    return head + BLOCK_BEGIN + "\n" + block + BLOCK_END + tail


def current_block(text: str, name: str = "the file") -> str:
    """What stands between BLOCK_BEGIN and BLOCK_END in ``text``."""
    try:
        return text.split(BLOCK_BEGIN + "\n", 1)[1].split(BLOCK_END, 1)[0]
    except IndexError:
        raise ValueError(f"{name} has no block {BLOCK_BEGIN!r} ... {BLOCK_END!r}") from None


def checkout_docs(root=None) -> dict:
    """{path: block generator} of the files that quote the times, in the checkout ``root``
    (default: the one this tool is in, :data:`ROOT`)."""
    root = Path(root) if root is not None else ROOT
    return {root / "README.md": readme_block, root / "docs" / "performance.md": markdown}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tests.maintenance.times",
        description="Measure the times README.md, refdem run --help and docs/performance.md "
                    "quote (each command in a fresh process; cold: an empty packing cache). "
                    "--write stores them in refdem/cli/times.json, which the help texts read "
                    "and tests/test_times.py checks the docs against. Run it in a checkout.")
    p.add_argument("tasks", nargs="*", metavar="TASK",
                   help=f"only these tasks (default all: {', '.join(TASKS)})")
    p.add_argument("--write", action="store_true",
                   help="write the result to refdem/cli/times.json (refused on a loaded machine "
                        "unless --allow-loaded)")
    p.add_argument("--allow-loaded", action="store_true",
                   help="with --write: store times measured on a loaded machine (marked loaded)")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds per task (default 3600)")
    p.add_argument("--output", metavar="FILE.json", help="write the result as JSON")
    p.add_argument("--markdown", metavar="FILE.md", help="write the table as Markdown")
    return p


def main(argv=None) -> int:
    """``python -m tests.maintenance.times [TASK ...] [--write] ...``; the exit status."""
    from refdem.studies.harness import study_main
    parser = build_parser()

    def run(args):
        if not args.timeout > 0:
            raise ValueError(f"--timeout = {args.timeout}: must be > 0 s")
        result = measure(args.tasks or list(TASKS), timeout=args.timeout)
        if args.write:
            if result["loaded"] and not args.allow_loaded:
                raise RuntimeError("the machine was loaded while measuring (see the load "
                                   "averages): not written; measure on a quiet machine or "
                                   "pass --allow-loaded")
            merged = merge(read_times(), result)
            atomic_write_text(TIMES_FILE, json.dumps(merged, indent=1) + "\n")
            for path, block in checkout_docs().items():
                if path.exists():
                    atomic_write_text(path, replace_block(path.read_text(), block(merged),
                                                          path.name))
        return result

    def after(args, result):
        if args.markdown:
            atomic_write_text(Path(args.markdown), markdown(result))

    return study_main(parser, argv, run, report, after=after)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
