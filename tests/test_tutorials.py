"""Execute every tutorial notebook (tutorials/*.ipynb) headless and fail on any cell error.

Each notebook ends with a cell of ``assert`` checks, so running it is a test of
both the tutorial and the refdem functions it uses.

The kernel is always the Python running pytest, with the same ``refdem``:

* a kernel spec named "python3" whose argv is ``sys.executable`` is written to
  a temporary directory put first on JUPYTER_PATH, so neither a user-wide
  (~/.local/share/jupyter) nor a system-wide python3 spec of another
  interpreter can be picked instead (jupyter_core only puts the venv's own
  share/jupyter first when it detects a venv);
* the directory that holds the ``refdem`` imported here is put first on the
  kernel's PYTHONPATH, so the notebook runs the code under test whether
  refdem is installed in the environment or imported from the source tree.

A probe cell appended in memory checks that the kernel really was this
interpreter with this refdem. nbclient, nbformat and ipykernel come with the
``test`` extra; they are imported, not skipped, so a missing one fails.
The notebooks run with tutorials/ as working directory, 300 s per cell.
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import sys

import nbclient
import nbformat
import pytest

import refdem

TUTORIALS = pathlib.Path(__file__).resolve().parent.parent / "tutorials"
NOTEBOOKS = sorted(TUTORIALS.glob("*.ipynb"))
CELL_TIMEOUT = 300  # s
ANSI_ESCAPE = re.compile(r"\x1b\[[0-9;]*m")


@pytest.fixture
def kernel_env(tmp_path, monkeypatch):
    """A "python3" kernel spec for sys.executable first on JUPYTER_PATH, refdem on PYTHONPATH."""
    spec_dir = tmp_path / "jupyter" / "kernels" / "python3"
    spec_dir.mkdir(parents=True)
    spec = {
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": f"Python 3 ({sys.executable})",
        "language": "python",
        "metadata": {"debugger": False},
    }
    (spec_dir / "kernel.json").write_text(json.dumps(spec, indent=1))
    jupyter_path = [str(tmp_path / "jupyter")]
    if os.environ.get("JUPYTER_PATH"):
        jupyter_path.append(os.environ["JUPYTER_PATH"])
    monkeypatch.setenv("JUPYTER_PATH", os.pathsep.join(jupyter_path))

    refdem_root = str(pathlib.Path(refdem.__file__).resolve().parent.parent)
    python_path = [refdem_root]
    if os.environ.get("PYTHONPATH"):
        python_path.append(os.environ["PYTHONPATH"])
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(python_path))
    # headless: matplotlib's inline backend only, never a GUI
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    return spec


def test_tutorials_exist():
    assert NOTEBOOKS, f"no notebooks found in {TUTORIALS}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, cell in enumerate(nb.cells)
             if cell.cell_type == "code" and (cell.get("outputs") or cell.get("execution_count"))]
    assert not dirty, f"{path.name}: clear the outputs of cells {dirty} before committing"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, kernel_env):
    nb = nbformat.read(path, as_version=4)
    # a last cell (in memory only) reports which interpreter and refdem the kernel used
    nb.cells.append(nbformat.v4.new_code_cell(
        "import os, sys, refdem\nprint(sys.executable)\nprint(os.path.realpath(refdem.__file__))"))
    client = nbclient.NotebookClient(
        nb,
        kernel_name="python3",
        timeout=CELL_TIMEOUT,
        resources={"metadata": {"path": str(TUTORIALS)}},
    )
    failure = None
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as err:
        failure = f"{path.name}: a cell raised\n{err}"
    except nbclient.exceptions.CellTimeoutError as err:
        failure = f"{path.name}: a cell ran longer than {CELL_TIMEOUT} s\n{err}"
    if failure is not None:  # outside the except block: no chained traceback, no colour codes
        pytest.fail(ANSI_ESCAPE.sub("", failure), pytrace=False)

    probe = "".join(out.get("text", "") for out in nb.cells[-1].outputs).splitlines()
    assert probe == [sys.executable, os.path.realpath(refdem.__file__)], probe
