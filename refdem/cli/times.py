"""The measured times the help texts quote (``refdem run --help``), read from package data.

``refdem/cli/times.json`` holds what the maintainers' tool tests/maintenance/times.py
measured (``python -m tests.maintenance.times --write`` in a checkout: each command in a
fresh process); README.md and docs/performance.md quote the same numbers, generated from
the file, and tests/test_times.py checks them. This module only reads the file (json and
importlib.resources): it imports no benchmark, so ``refdem run --help`` stays cheap.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

#: The tasks measured, in the order of tests/maintenance/times.py's TASKS (a test checks it):
#: each key of times.json's "tasks".
TASKS = ("table", "tutorial_01", "quick_cold", "quick", "run_cold", "run", "run_fast")
#: The tasks are compared with an earlier measurement only from this long (s): below it a
#: process's start-up and the machine's noise dominate the ratio.
COMPARED_FROM = 10.0
#: An earlier measurement is quoted as slower only when one of its tasks took at least this
#: many times as long (below it: the noise of one machine between runs).
SLOWER_FROM = 1.1


def human(seconds: float) -> str:
    """A measured time as the docs quote it: "N s" below 100 s (two significant figures),
    else "N min" (whole minutes below 20 min, else to 5 min)."""
    if not seconds >= 0:
        raise ValueError(f"seconds = {seconds!r}: a time must be >= 0")
    if seconds < 100:
        return f"{float(f'{seconds:.2g}'):g} s"
    minutes = seconds / 60
    return f"{round(minutes)} min" if minutes < 20 else f"{5 * round(minutes / 5)} min"


def read_times(path: Path | None = None) -> dict:
    """The committed measurement: ``path``, default refdem/cli/times.json (package data);
    {} if there is none."""
    try:
        if path is None:
            return json.loads(resources.files("refdem.cli").joinpath("times.json").read_text())
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


def _quote(data: dict, key: str, default: str) -> str:
    task = data.get("tasks", {}).get(key)
    return human(task["seconds"]) if task else default


def quoted(key: str, default: str = "(not measured)", path: Path | None = None) -> str:
    """The committed time of task ``key`` as the docs quote it (:func:`human`)."""
    return _quote(read_times(path), key, default)


def quoted_times(path: Path | None = None) -> dict:
    """{task key: its committed time as quoted} for every task of :data:`TASKS` (the help
    texts format themselves with it; the file is read once)."""
    data = read_times(path)
    return {key: _quote(data, key, "(not measured)") for key in TASKS}


def times_measured_on_data(data: dict) -> str:
    """Where and when the measurement ``data`` was taken: "commit C, N CPUs, DATE"."""
    commits = sorted({t["commit"] for t in data["tasks"].values()})
    return (f"commit {', '.join(commits)}, {data['machine']['nproc']} CPUs, "
            f"{data['time'][:10]}" + (", a loaded machine" if data.get("loaded") else ""))


def times_measured_on(path: Path | None = None) -> str:
    """Where and when the committed times were measured: "commit C, N CPUs, DATE"."""
    data = read_times(path)
    return times_measured_on_data(data) if data.get("tasks") else "not measured yet"


def _ratios(earlier: dict, tasks: dict) -> list[float]:
    return [earlier["tasks"][k] / tasks[k]["seconds"] for k in earlier["tasks"]
            if k in tasks and tasks[k]["seconds"] >= COMPARED_FROM]


def slowest_earlier(data: dict):
    """The earlier measurement (``data["earlier"]``) on as many CPUs whose tasks took longest
    against the current ones, as (earlier, least ratio, largest ratio) over the tasks of at
    least :data:`COMPARED_FROM` s; measurements on a loaded machine are not compared (their
    times are not a machine's). None if there is none, or if none took :data:`SLOWER_FROM`
    times as long on any task (the current measurement is then about the slowest seen, and
    the docs need no caveat)."""
    tasks = data.get("tasks", {})
    nproc = data.get("machine", {}).get("nproc")
    best = None
    for earlier in data.get("earlier", []):
        ratios = _ratios(earlier, tasks)
        if (earlier.get("nproc") == nproc and not earlier.get("loaded") and ratios
                and (best is None or max(ratios) > best[2])):
            best = (earlier, min(ratios), max(ratios))
    return best if best is not None and best[2] >= SLOWER_FROM else None


def earlier_on(earlier: dict) -> str:
    """An earlier measurement as the docs name it: "commit C, DATE" (", a loaded machine")."""
    return f"commit {earlier['commit']}, {earlier['time'][:10]}" + (
        ", a loaded machine" if earlier.get("loaded") else "")


def slower_on(path: Path | None = None) -> str:
    """What the help texts add to the committed times: how much longer the slowest earlier
    measurement on as many CPUs took (:func:`slowest_earlier`), or "" if there is none."""
    other = slowest_earlier(read_times(path))
    if other is None:
        return ""
    earlier, _, high = other
    return (f" An earlier measurement on as many CPUs took up to {high:.1f} times as long "
            f"({earlier_on(earlier)}).")
