"""Run the tutorials (tutorials/*.ipynb) and commit them with outputs: a maintainers' tool.

A student browsing the repository should see the plots without installing
anything, so the notebooks are committed with their outputs. This module is the
one way those outputs are made and checked:

* ``python -m tests.maintenance.notebooks``, in a checkout (``refdem bench notebooks``
  before it moved out of the package), executes
  every tutorial with nbclient, tutorials/ as working directory, and writes it
  back in place with its outputs; ``NAME ...`` runs only those (``01``,
  ``01_contact_and_restitution`` or the file name);
* ``--check`` executes them the same way and compares the fresh outputs with the
  committed ones (:func:`compare`) without writing anything: exit status 1 if a
  cell raised or an output differs.

The kernel (:func:`kernel_environment`, shared with tests/test_tutorials.py) is
always the Python running this module, with the same ``refdem``:

* a kernel spec named "python3" whose argv is ``sys.executable`` is written to a
  temporary directory put first on JUPYTER_PATH, so neither a user-wide
  (~/.local/share/jupyter) nor a system-wide python3 spec of another interpreter
  can be picked instead (jupyter_core only puts the venv's own share/jupyter first
  when it detects a venv);
* the directory that holds the ``refdem`` imported here is put first on the
  kernel's PYTHONPATH, so the notebook runs this code whether refdem is installed
  or imported from the source tree;
* MPLBACKEND is matplotlib's inline backend (Agg rendering, never a GUI) and
  PYTHONHASHSEED is 0 (the order of sets of strings does not change between runs);
* the command (not the test) also gives the kernel an empty packing cache
  (REFDEM_CACHE in the same temporary directory; ``--warm-cache``: the usual one),
  so that the committed outputs show what a fresh clone does: tutorial 3's first
  call settles the bed, tutorial 4's first sweep includes the settling.

A probe cell appended in memory (removed before writing) checks that the kernel
really was this interpreter with this refdem.

**What is written** (:func:`clean`): the outputs and execution counts, and nothing
volatile: nbclient's per-cell execution timestamps are not recorded, the
notebook's metadata (kernelspec, language_info with the interpreter's version)
is kept as committed, consecutive stream outputs of a cell are merged (how the
kernel split them into messages depends on timing). Plots are PNG at the
notebooks' own ``figure.dpi`` (90). The simulations are deterministic (seeded
packings; no random numbers without a seed), so a second run without code
changes rewrites the same file except for the wall times some cells print
(they are part of the lesson: a cached bed against a settled one, a resumed
sweep, the fast backend's speed; their cells mask them, below), the scratch
paths of tutorials 4 and 5 and the sizes of tutorial 4's compressed files
(measured: tutorial 1 came out byte for byte the same, the plots of all of
them too).

**What is compared** (:func:`compare`): per code cell, the sequence of outputs
(streams, results, displays, errors) and their text: stream text and
``text/plain`` with every number compared at a relative tolerance
:data:`RTOL` (plus one unit of its last printed digit: a value on a rounding
boundary prints either way; two numbers below :data:`ROUNDOFF` in magnitude,
round-off, agree), integers exactly, the rest of the text exactly; images only
for presence (``image/png`` in the same outputs), not bytes.
Before comparing, :func:`mask` replaces what is volatile by design:
absolute paths (``<path>``), hex digests of 12 characters or more such as
refdem's point ids, which change with the code hash (``<hash>``), and in a cell
whose metadata has ``"refdem": {"volatile": [REGEX, ...]}`` the text matching
those regexes (``<volatile>``; the tutorials use it for the wall times, the
compile cache's state, the sizes of compressed files and, in the conformance
kit's tables of a correct backend, which quantity has the largest round-off
error).

nbclient, nbformat and ipykernel come with the ``test`` and ``notebooks`` extras;
they are imported only when a notebook is run.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import os
import pathlib
import re
import sys
import tempfile
import time

import refdem
from refdem.run.files import atomic_write_text

#: The tutorials beside the source tree of this refdem (a source checkout or an editable install).
TUTORIALS = pathlib.Path(__file__).resolve().parents[2] / "tutorials"
CELL_TIMEOUT = 300  # s per cell
KERNEL_NAME = "python3"

#: Relative tolerance of the numbers in the outputs, chosen from what was measured:
#:
#: * two executions on one machine (packing cache warm, then cold) print the same
#:   numbers digit for digit, apart from the masked wall times (and draw the same PNG
#:   bytes): the simulations are deterministic (seeded packings, fixed step counts,
#:   sums in a fixed order);
#: * another machine (NumPy build, BLAS, libm) can change the last bits of a force
#:   sum, and the grains' motion is chaotic, so that grows over a run. Measured with
#:   the fast backend, a correct float64 code that sums the contacts in another order,
#:   on the simulations of tutorials 3 and 4: their printed results moved by at most
#:   0.09 % (tutorial 3's dissipated powers and ledger terms; tutorial 4's rms, errors,
#:   powers and windows not at all in the printed digits), an energy-ledger residual
#:   (a small difference of large terms) by 0.6 %.
#:
#: 2 % is three times the largest of those, and far below what a changed model does to
#: these numbers (a wrong mass ratio, damping, time step or N_U factor moves them by
#: tens of per cent); the notebooks' own asserts check the physics. Not covered by a
#: tolerance: integers (grain and step counts, blocks) are compared exactly, and the
#: start of a steady window (MSER) moves by whole periods if it moves at all.
RTOL = 0.02

#: Numbers below this in magnitude are round-off (the conformance kit's errors of a correct
#: float64 backend, 1e-16..1e-11; differences of two ways to compute one formula): their
#: value depends on the machine's order of operations, not on the physics, so any two of
#: them agree. The kit's own float64 tolerances are 1e-10..1e-9.
ROUNDOFF = 1e-9

ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
#: An absolute POSIX path (a scratch directory, the packing cache, the interpreter).
_PATH = re.compile(r"(?<![\w.)\]}/])/(?:[\w.+~-]+/)+[\w.+~-]*")
#: A hex digest (point ids, code hashes): 12 or more hex digits with a letter and a digit.
_HASH = re.compile(r"\b(?=[0-9a-f]*[a-f])(?=[0-9a-f]*[0-9])[0-9a-f]{12,}\b")
#: A number as printed: sign, digits, decimals, exponent; nan and inf.
_NUMBER = re.compile(r"(?<![\w.])[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|\b(?:nan|inf)\b")


class NotebookFailed(RuntimeError):
    """A cell raised or ran longer than the timeout; the message has no colour codes."""


# ---------------------------------------------------------------------------
# The kernel: this interpreter, this refdem
# ---------------------------------------------------------------------------

def kernel_encryption() -> dict:
    """The kernel spec's ``supported_encryption``, as ipykernel's own spec declares it.

    ipykernel 7.3 and later print "Kernel is running over TCP without encryption" at every
    start unless the kernel manager gives the kernel CurveZMQ keys; jupyter_client does
    when the spec declares support and its ``transport_encryption`` is "auto"
    (:func:`client_config`). The declaration is copied from ipykernel (an older one that
    cannot encrypt declares nothing, and then nothing is asked of it), and only where
    pyzmq has CurveZMQ."""
    try:
        import zmq
        from ipykernel.kernelspec import get_kernel_dict
    except ImportError:
        return {}
    supported = get_kernel_dict().get("metadata", {}).get("supported_encryption")
    return {"supported_encryption": supported} if supported and zmq.has("curve") else {}


def client_config():
    """The traitlets configuration of the notebook client's kernel manager: transport
    encryption "auto" where jupyter_client has the option (:func:`kernel_encryption`)."""
    from jupyter_client.manager import KernelManager
    from traitlets.config import Config
    config = Config()
    if hasattr(KernelManager, "transport_encryption") and kernel_encryption():
        config.KernelManager.transport_encryption = "auto"
    return config


def kernel_environment(jupyter_dir) -> dict[str, str]:
    """Write a "python3" kernel spec for ``sys.executable`` under ``jupyter_dir``/kernels;
    returns the environment variables that pin the kernel (JUPYTER_PATH with
    ``jupyter_dir`` first, PYTHONPATH with this refdem's directory first, MPLBACKEND,
    PYTHONHASHSEED), to be set in the process that starts the kernel."""
    jupyter_dir = pathlib.Path(jupyter_dir)
    spec_dir = jupyter_dir / "kernels" / KERNEL_NAME
    spec_dir.mkdir(parents=True, exist_ok=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": f"Python 3 ({sys.executable})",
        "language": "python",
        "metadata": {"debugger": False, **kernel_encryption()},
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec, indent=1))
    refdem_root = str(pathlib.Path(refdem.__file__).resolve().parent.parent)

    def first(value, variable):
        return os.pathsep.join([value] + ([os.environ[variable]] if os.environ.get(variable) else []))

    return {
        "JUPYTER_PATH": first(str(jupyter_dir), "JUPYTER_PATH"),
        "PYTHONPATH": first(refdem_root, "PYTHONPATH"),
        # headless: matplotlib's inline backend only (Agg), never a GUI
        "MPLBACKEND": "module://matplotlib_inline.backend_inline",
        "PYTHONHASHSEED": "0",
    }


@contextlib.contextmanager
def pinned_kernel(fresh_cache: bool = True):
    """os.environ set to :func:`kernel_environment` of a temporary directory, restored after;
    with ``fresh_cache`` also REFDEM_CACHE, an empty packing cache in that directory (the
    tutorials then settle their beds as on a fresh clone, and say so)."""
    with tempfile.TemporaryDirectory(prefix="refdem-kernel-") as tmp:
        env = kernel_environment(pathlib.Path(tmp) / "jupyter")
        if fresh_cache:
            env["REFDEM_CACHE"] = str(pathlib.Path(tmp) / "packing-cache")
        saved = {k: os.environ.get(k) for k in env}
        os.environ.update(env)
        try:
            yield env
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def probe_expected() -> list[str]:
    """What the probe cell prints when the kernel is this interpreter with this refdem."""
    return [sys.executable, os.path.realpath(refdem.__file__)]


def execute(nb, directory=TUTORIALS, timeout=CELL_TIMEOUT) -> list[str]:
    """Execute ``nb`` (a nbformat NotebookNode, changed in place) with the kernel named
    "python3" (pin it with :func:`kernel_environment` or :func:`pinned_kernel`) and
    ``directory`` as working directory; returns the probe cell's lines (compare with
    :func:`probe_expected`). The probe cell is removed again. Raises
    :class:`NotebookFailed` if a cell raises or runs longer than ``timeout`` seconds."""
    import nbclient
    import nbformat

    nb.cells.append(nbformat.v4.new_code_cell(
        "import os, sys, refdem\nprint(sys.executable)\nprint(os.path.realpath(refdem.__file__))"))
    client = nbclient.NotebookClient(nb, kernel_name=KERNEL_NAME, timeout=timeout,
                                     record_timing=False, config=client_config(),
                                     resources={"metadata": {"path": str(directory)}})
    failure = None
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as err:
        failure = f"a cell raised\n{err}"
    except nbclient.exceptions.CellTimeoutError as err:
        failure = f"a cell ran longer than {timeout} s\n{err}"
    probe = nb.cells.pop()
    if failure is not None:  # outside the except block: no chained traceback
        raise NotebookFailed(ANSI_ESCAPE.sub("", failure))
    return "".join(out.get("text", "") for out in probe.outputs).splitlines()


# ---------------------------------------------------------------------------
# What is written
# ---------------------------------------------------------------------------

def merge_streams(outputs) -> list:
    """Consecutive stream outputs of the same name merged into one."""
    merged = []
    for out in outputs:
        if (out.get("output_type") == "stream" and merged
                and merged[-1].get("output_type") == "stream" and merged[-1]["name"] == out["name"]):
            merged[-1]["text"] += out["text"]
        else:
            merged.append(out)
    return merged


def clean(nb, metadata=None):
    """``nb`` with nothing volatile (in place; returns it): the notebook's metadata replaced
    by ``metadata`` (the committed one; default: kept, minus language_info's version),
    no per-cell execution timing, consecutive streams merged."""
    if metadata is not None:
        nb.metadata = copy.deepcopy(metadata)
    else:
        nb.metadata.get("language_info", {}).pop("version", None)
    for cell in nb.cells:
        cell.metadata.pop("execution", None)
        if cell.cell_type == "code":
            cell.outputs = merge_streams(cell.outputs)
    return nb


def is_clean(nb) -> bool:
    """True if :func:`clean` changes nothing (the notebook was written by this module)."""
    import nbformat
    before = nbformat.writes(nb)
    return nbformat.writes(clean(copy.deepcopy(nb))) == before


# ---------------------------------------------------------------------------
# What is compared
# ---------------------------------------------------------------------------

def mask(text: str, volatile=()) -> str:
    """``text`` with colour codes removed and what is volatile by design replaced:
    matches of the regexes ``volatile`` (<volatile>), absolute paths (<path>), hex
    digests (<hash>)."""
    text = ANSI_ESCAPE.sub("", text)
    for pattern in volatile:
        text = re.sub(pattern, "<volatile>", text)
    return _HASH.sub("<hash>", _PATH.sub("<path>", text))


def _last_digit(token: str) -> float:
    """One unit of the last printed digit of a float token ('0.1205' -> 1e-4, '1.2e-05' -> 1e-6)."""
    mantissa, _, exponent = token.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    return 10.0 ** (int(exponent or 0) - decimals)


def _is_integer(token: str) -> bool:
    return token.lstrip("+-").isdigit()


def numbers_agree(a: str, b: str, rtol: float = RTOL) -> bool:
    """Two printed numbers: integers equal; floats within ``rtol`` of the larger plus one
    unit of the coarser last printed digit, or both below :data:`ROUNDOFF` in magnitude;
    nan equals nan."""
    if _is_integer(a) and _is_integer(b):
        return int(a) == int(b)
    x, y = float(a), float(b)
    if x != x or y != y:  # nan
        return x != x and y != y
    if x == y or max(abs(x), abs(y)) < ROUNDOFF:
        return True
    slack = max(_last_digit(a), _last_digit(b))
    return abs(x - y) <= rtol * max(abs(x), abs(y)) + slack * (1 + 1e-9)


def compare_text(committed: str, fresh: str, rtol: float = RTOL) -> str | None:
    """None if the two (masked) texts agree: the same words, numbers within ``rtol``;
    otherwise the first line that differs, as committed and as executed."""
    if committed == fresh:
        return None
    lines_c, lines_f = committed.splitlines(), fresh.splitlines()
    for k in range(max(len(lines_c), len(lines_f))):
        c = lines_c[k] if k < len(lines_c) else "<no line>"
        f = lines_f[k] if k < len(lines_f) else "<no line>"
        if c == f:
            continue
        words_c, words_f = _NUMBER.split(c), _NUMBER.split(f)
        nums_c, nums_f = _NUMBER.findall(c), _NUMBER.findall(f)
        if (words_c != words_f or len(nums_c) != len(nums_f)
                or not all(numbers_agree(p, q, rtol) for p, q in zip(nums_c, nums_f))):
            return f"line {k + 1}:\n  committed: {c}\n  executed:  {f}"
    return None


def _summary(out, volatile) -> tuple[str, str, str]:
    """(kind, text, images) of one output: kind the output type (and stream name), text
    the masked stream text or text/plain, images 'image/png' if it has one."""
    kind = out.get("output_type", "")
    if kind == "stream":
        return f"stream:{out.get('name')}", mask(out.get("text", ""), volatile), ""
    if kind == "error":
        return "error", f"{out.get('ename')}: {mask(out.get('evalue', ''), volatile)}", ""
    data = out.get("data", {})
    text = data.get("text/plain", "")
    text = "".join(text) if isinstance(text, list) else text
    return kind, mask(text, volatile), "image/png" if "image/png" in data else ""


def compare(committed, fresh, rtol: float = RTOL) -> list[str]:
    """How the outputs of ``fresh`` (the notebook just executed) differ from those of
    ``committed`` (the file as committed): one message per code cell that differs, [] if
    they agree (module docstring, "What is compared")."""
    problems = []
    cells_c = [c for c in committed.cells if c.cell_type == "code"]
    cells_f = [c for c in fresh.cells if c.cell_type == "code"]
    if [c.source for c in cells_c] != [c.source for c in cells_f]:
        return ["the code cells differ: compare the same notebook"]
    for k, (c, f) in enumerate(zip(cells_c, cells_f)):
        volatile = c.metadata.get("refdem", {}).get("volatile", [])
        name = f"code cell {k + 1} (id {c.get('id')}, '{c.source.splitlines()[0][:40] if c.source else ''}')"
        out_c = [_summary(o, volatile) for o in merge_streams(copy.deepcopy(c.outputs))]
        out_f = [_summary(o, volatile) for o in merge_streams(copy.deepcopy(f.outputs))]
        if not out_c and out_f:
            problems.append(f"{name}: committed without outputs")
            continue
        if [(kd, im) for kd, _, im in out_c] != [(kd, im) for kd, _, im in out_f]:
            problems.append(f"{name}: outputs {[kd + (' ' + im if im else '') for kd, _, im in out_c]} "
                            f"committed, {[kd + (' ' + im if im else '') for kd, _, im in out_f]} executed")
            continue
        for (kind, text_c, _), (_, text_f, _) in zip(out_c, out_f):
            diff = compare_text(text_c, text_f, rtol)
            if diff is not None:
                problems.append(f"{name}, {kind} output, {diff}")
                break
    return problems


def committed_problems(nb) -> list[str]:
    """What is wrong with a committed notebook, without running it: code cells never
    executed or out of order (execution counts must be 1, 2, ... from the top: one run
    from a fresh kernel), error outputs, volatile metadata (:func:`is_clean`)."""
    problems = []
    code = [c for c in nb.cells if c.cell_type == "code"]
    counts = [c.get("execution_count") for c in code]
    if counts != list(range(1, len(code) + 1)):
        problems.append(f"execution counts {counts}: not one run from the top "
                        "(run `python -m tests.maintenance.notebooks`)")
    for k, cell in enumerate(code):
        errors = [o for o in cell.outputs if o.get("output_type") == "error"]
        if errors:
            problems.append(f"code cell {k + 1} (id {cell.get('id')}) has an error output: "
                            f"{errors[0].get('ename')}: {ANSI_ESCAPE.sub('', errors[0].get('evalue', ''))}")
    if not is_clean(nb):
        problems.append("volatile metadata (execution timings, the interpreter's version) or split "
                        "streams: written by another tool than tests.maintenance.notebooks")
    return problems


# ---------------------------------------------------------------------------
# The command
# ---------------------------------------------------------------------------

def notebook_paths(directory, names=()) -> list[pathlib.Path]:
    """The notebooks of ``directory`` (sorted), or those named: a file name, a stem or its
    number prefix ('01')."""
    paths = sorted(pathlib.Path(directory).glob("*.ipynb"))
    if not paths:
        raise ValueError(f"no notebooks in {directory}")
    if not names:
        return paths
    chosen = []
    for name in names:
        hits = [p for p in paths if name in (p.name, p.stem) or p.stem.split("_")[0] == name]
        if len(hits) != 1:
            raise ValueError(f"{name!r} names {len(hits)} of the notebooks "
                             f"{', '.join(p.name for p in paths)}")
        chosen += hits
    return chosen


def run_notebook(path, check: bool = False, timeout=CELL_TIMEOUT, out=None) -> dict:
    """Execute one notebook (kernel pinned by the caller); write it back with its outputs,
    or with ``check`` compare them with the committed ones; with ``out`` (a directory)
    write the executed notebook there instead (with or without ``check``). Returns a
    summary dict."""
    import nbformat

    path = pathlib.Path(path)
    committed = nbformat.read(path, as_version=4)
    nb = copy.deepcopy(committed)
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    row = {"notebook": path.name, "error": None, "problems": []}
    t0 = time.perf_counter()
    try:
        probe = execute(nb, path.parent, timeout)
    except NotebookFailed as exc:
        row.update(seconds=time.perf_counter() - t0, error=str(exc))
        return row
    row["seconds"] = time.perf_counter() - t0
    if probe != probe_expected():
        row["error"] = f"the kernel was not this interpreter with this refdem: {probe}"
        return row
    clean(nb, metadata=committed.metadata)
    code = [c for c in nb.cells if c.cell_type == "code"]
    row["cells"] = len(code)
    row["images"] = sum("image/png" in o.get("data", {}) for c in code for o in c.outputs)
    text = nbformat.writes(nb)
    if not text.endswith("\n"):
        text += "\n"
    row["bytes"] = len(text.encode())
    if check:
        row["problems"] = committed_problems(committed) + compare(committed, nb)
    if out is not None or not check:
        nbformat.validate(nb)
        atomic_write_text(pathlib.Path(out or path.parent) / path.name, text)
    return row


def run(args, log=None) -> list[dict]:
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    paths = notebook_paths(args.dir, args.names)
    if args.out is not None:
        from refdem.run.files import check_output_dir
        check_output_dir(args.out, "--out")
    rows = []
    with pinned_kernel(fresh_cache=not args.warm_cache):
        for path in paths:
            log(f"{'checking' if args.check else 'executing'} {path.name} ...")
            rows.append(run_notebook(path, check=args.check, timeout=args.timeout, out=args.out))
            r = rows[-1]
            log(f"  {r['seconds']:.0f} s" + (f": FAILED\n{r['error']}" if r["error"] else ""))
    return rows


def report(rows, check: bool) -> str:
    out = [f"{'notebook':40s} {'time (s)':>9s} {'cells':>6s} {'plots':>6s} {'size (kB)':>10s}  "
           + ("check" if check else "written")]
    for r in rows:
        verdict = ("FAILED (a cell raised)" if r["error"] else
                   ("differs" if r["problems"] else "agrees") if check else "written")
        out.append(f"{r['notebook']:40s} {r['seconds']:9.0f} {r.get('cells', 0):6d} "
                   f"{r.get('images', 0):6d} {r.get('bytes', 0) / 1e3:10.0f}  {verdict}")
        out += [f"  {p}" for p in r["problems"]]
        if r["error"]:
            out.append("  " + r["error"].replace("\n", "\n  "))
    return "\n".join(out)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m tests.maintenance.notebooks",
        description="Execute the tutorials (tutorials/*.ipynb) with nbclient, tutorials/ as working "
                    "directory, the kernel pinned to this interpreter and this refdem, and write "
                    "each back with its outputs (plots as PNG), without volatile metadata. "
                    "--check: execute and compare with the committed outputs instead (numbers at "
                    f"a relative tolerance of {RTOL:g}, plots for presence); exit status 1 if a "
                    "cell raised or an output differs.")
    p.add_argument("names", nargs="*", metavar="NOTEBOOK",
                   help="only these (file name, stem or number: 01); default all")
    p.add_argument("--check", action="store_true",
                   help="compare with the committed outputs; write nothing (unless --out)")
    p.add_argument("--dir", type=pathlib.Path, default=TUTORIALS,
                   help=f"the notebooks' directory (default {TUTORIALS})")
    p.add_argument("--timeout", type=float, default=CELL_TIMEOUT,
                   help=f"seconds per cell (default {CELL_TIMEOUT})")
    p.add_argument("--warm-cache", action="store_true",
                   help="use the packing cache ($REFDEM_CACHE or ~/.cache/refdem) instead of an "
                        "empty one: faster, but tutorials 3 and 4 then time a cached bed, not "
                        "the settling they describe")
    p.add_argument("--out", type=pathlib.Path, metavar="DIR",
                   help="write the executed notebooks to DIR instead of in place")
    p.add_argument("--output", metavar="FILE.json", help="write the summary as JSON")
    return p


def main(argv=None) -> int:
    """``python -m tests.maintenance.notebooks [NOTEBOOK ...] [--check] ...``; the exit status."""
    p = parser()
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        rows = run(args)
    except ValueError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    except ImportError as exc:
        print(f"{p.prog}: error: {exc} (pip install 'refdem[notebooks]')", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\n{p.prog}: interrupted", file=sys.stderr)
        return 130
    print(report(rows, args.check))
    if args.output:
        atomic_write_text(args.output, json.dumps(rows, indent=2) + "\n")
    return 1 if any(r["error"] or r["problems"] for r in rows) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
