"""Execute every tutorial notebook (tutorials/*.ipynb) headless, fail on any cell error, and
check that the outputs committed with it are the ones it gives.

Each notebook ends with a cell of ``assert`` checks, so running it is a test of
both the tutorial and the refdem functions it uses.

The notebooks are committed with their outputs (plots visible when browsing the
repository), written by ``python -m tests.maintenance.notebooks`` (tests/maintenance/notebooks.py).
The kernel is pinned by the same code (``notebooks.kernel_environment``): the
Python running pytest, with the same ``refdem``, whether refdem is installed or
imported from the source tree; a probe cell appended in memory checks it. The
notebooks run with tutorials/ as working directory, 300 s per cell (the
environment variable REFDEM_NOTEBOOK_TIMEOUT, in seconds, overrides it).

* test_committed_outputs (no execution): every code cell was executed, in one
  run from the top, no cell has an error output, and nothing volatile
  (execution timestamps, the interpreter's version) was committed;
* test_notebook_runs: executes the notebook, then compares the fresh outputs
  with the committed ones (``notebooks.compare``): the same outputs in every
  code cell (a cell that prints or plots must have been committed with its
  output), stream and text/plain numbers within ``notebooks.RTOL`` (2 %: the
  reasons are at its definition), images only for presence. Wall times and the
  compile cache's state are masked by the cells' ``refdem.volatile`` metadata,
  absolute paths and hex digests everywhere. The comparison reuses the
  execution the test does anyway; it adds milliseconds.

nbclient, nbformat and ipykernel come with the ``test`` extra; they are
imported, not skipped, so a missing one fails.
"""

from __future__ import annotations

import copy
import os
import pathlib

import nbclient  # noqa: F401  (imported, not skipped: a missing one fails)
import nbformat
import pytest

from tests.maintenance import notebooks

TUTORIALS = pathlib.Path(__file__).resolve().parent.parent / "tutorials"
NOTEBOOKS = sorted(TUTORIALS.glob("*.ipynb"))
#: s per cell; REFDEM_NOTEBOOK_TIMEOUT raises it on a loaded machine (tutorial 4's first sweep
#: takes about a minute alone on 2 cores, 255-325 s at nice 19 beside a long figure computation)
CELL_TIMEOUT = float(os.environ.get("REFDEM_NOTEBOOK_TIMEOUT", notebooks.CELL_TIMEOUT))
REWRITE = "re-run `python -m tests.maintenance.notebooks NAME` and commit the notebook"


@pytest.fixture
def kernel_env(tmp_path, monkeypatch):
    """The kernel pinned to this interpreter and this refdem (notebooks.kernel_environment)."""
    env = notebooks.kernel_environment(tmp_path / "jupyter")
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    return env


def test_tutorials_exist():
    assert NOTEBOOKS, f"no notebooks found in {TUTORIALS}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_committed_outputs(path):
    nb = nbformat.read(path, as_version=4)
    problems = notebooks.committed_problems(nb)
    assert not problems, f"{path.name}: " + "; ".join(problems) + f"; {REWRITE}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, kernel_env):
    committed = nbformat.read(path, as_version=4)
    nb = copy.deepcopy(committed)
    failure = None
    try:
        probe = notebooks.execute(nb, TUTORIALS, CELL_TIMEOUT)
    except notebooks.NotebookFailed as err:
        failure = f"{path.name}: {err}"
    if failure is not None:  # outside the except block: no chained traceback
        pytest.fail(failure, pytrace=False)
    assert probe == notebooks.probe_expected(), probe

    differences = notebooks.compare(committed, nb)
    if differences:
        pytest.fail(f"{path.name}: the committed outputs are not what it gives ({REWRITE}):\n"
                    + "\n".join(differences), pytrace=False)


def test_the_kernel_starts_without_a_warning(kernel_env, capfd):
    """ipykernel >= 7.3 warns on stderr ("Kernel is running over TCP without encryption")
    at every start unless the kernel manager gives it CurveZMQ keys; the notebooks' runner
    asks for them where ipykernel and pyzmq can (notebooks.kernel_encryption): a student
    running `python -m tests.maintenance.notebooks` sees no warning about a setting that is not theirs."""
    nb = nbformat.v4.new_notebook()
    nb.cells.append(nbformat.v4.new_code_cell("print(6 * 7)"))
    capfd.readouterr()
    notebooks.execute(nb, TUTORIALS, CELL_TIMEOUT)   # the kernel's stderr is this process's fd 2
    err = capfd.readouterr().err
    assert [line for line in err.splitlines() if "warning" in line.lower()] == [], err
    assert nb.cells[0].outputs[0]["text"] == "42\n"
    # where ipykernel can encrypt, the client asks for it (else there is nothing to ask)
    if notebooks.kernel_encryption():
        assert notebooks.client_config().KernelManager.transport_encryption == "auto"


# ---------------------------------------------------------------------------
# The comparison itself, on small made-up notebooks (no kernel)
# ---------------------------------------------------------------------------

def _nb(*cells):
    """A notebook of code cells, each given as (source, outputs[, metadata])."""
    nb = nbformat.v4.new_notebook()
    for k, (source, outputs, *meta) in enumerate(cells):
        cell = nbformat.v4.new_code_cell(source, execution_count=k + 1, outputs=outputs,
                                         metadata=meta[0] if meta else {})
        nb.cells.append(cell)
    return nb


def _stream(text, name="stdout"):
    return nbformat.v4.new_output("stream", name=name, text=text)


def _plot():
    return nbformat.v4.new_output("display_data", data={"text/plain": "<Figure size 576x324 with 1 Axes>",
                                                        "image/png": "iVBORw0KGgo="})


def test_compare_numbers_at_the_tolerance():
    rtol = notebooks.RTOL
    base = _nb(("print(x)", [_stream("rms x = 1.2345 mm, 192 grains\n")]))
    close = _nb(("print(x)", [_stream(f"rms x = {1.2345 * (1 + rtol / 2):.4f} mm, 192 grains\n")]))
    far = _nb(("print(x)", [_stream(f"rms x = {1.2345 * (1 + 2 * rtol):.4f} mm, 192 grains\n")]))
    count = _nb(("print(x)", [_stream("rms x = 1.2345 mm, 193 grains\n")]))
    words = _nb(("print(x)", [_stream("rms x = 1.2345 mm, 192 beads\n")]))
    assert notebooks.compare(base, close) == []
    for other in (far, count, words):
        [problem] = notebooks.compare(base, other)
        assert "line 1" in problem and "committed" in problem
    # a value on a rounding boundary prints either way: one unit of the last digit is allowed
    assert notebooks.numbers_agree("0.0005", "0.0006") and not notebooks.numbers_agree("0.0005", "0.0008")
    assert notebooks.numbers_agree("1.2e-05", "1.3e-05") and notebooks.numbers_agree("nan", "nan")
    assert not notebooks.numbers_agree("nan", "1.0") and not notebooks.numbers_agree("2", "3")
    # round-off (a correct backend's error against the reference) depends on the machine
    assert notebooks.numbers_agree("2.02e-12", "4.5e-16") and not notebooks.numbers_agree("2.0e-6", "4.5e-16")


def test_compare_outputs_and_images():
    base = _nb(("plot()", [_plot(), _stream("done\n")]))
    other_png = copy.deepcopy(base)
    other_png.cells[0].outputs[0].data["image/png"] = "iVBORw0KGgoAAAA="   # other bytes: fine
    assert notebooks.compare(base, other_png) == []
    no_plot = _nb(("plot()", [_stream("done\n")]))
    assert "outputs" in notebooks.compare(base, no_plot)[0]
    never_run = _nb(("plot()", []))
    assert "committed without outputs" in notebooks.compare(never_run, base)[0]
    raised = _nb(("plot()", [nbformat.v4.new_output("error", ename="ValueError", evalue="bad",
                                                     traceback=[])]))
    assert notebooks.compare(base, raised)
    split = _nb(("plot()", [_plot(), _stream("do"), _stream("ne\n")]))   # streams split by timing
    assert notebooks.compare(base, split) == []


def test_compare_masks_what_is_volatile():
    volatile = {"refdem": {"volatile": [r"in [0-9.]+ s"]}}
    a = _nb(("run()", [_stream("5 points in 30.1 s; cache /root/.cache/refdem; id 3fa9b2c1d07e4a5b6c7d\n")],
             volatile))
    b = _nb(("run()", [_stream("5 points in 3.2 s; cache /home/ci/.cache/refdem; id 0123456789abcdef0123\n")],
             volatile))
    assert notebooks.compare(a, b) == []
    b.cells[0].metadata = {}
    assert notebooks.compare(b, a)      # without the cell's mask the wall time is compared


def test_committed_problems():
    good = _nb(("print(1)", [_stream("1\n")]), ("x = 1", []))
    assert notebooks.committed_problems(good) == []
    out_of_order = copy.deepcopy(good)
    out_of_order.cells[1].execution_count = 7
    assert "execution counts" in notebooks.committed_problems(out_of_order)[0]
    stale_error = copy.deepcopy(good)
    stale_error.cells[0].outputs = [nbformat.v4.new_output("error", ename="KeyError", evalue="'x'",
                                                          traceback=[])]
    assert "error output" in notebooks.committed_problems(stale_error)[0]
    timed = copy.deepcopy(good)
    timed.cells[0].metadata["execution"] = {"iopub.execute_input": "2026-12-18T00:00:00Z"}
    assert "volatile metadata" in notebooks.committed_problems(timed)[0]
