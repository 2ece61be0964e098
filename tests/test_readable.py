"""The run layer stays readable: no function of refdem/run/ is longer than MAX_LINES.

A run is a sequence of named steps (plan, start, execute, store, summarise:
refdem.run.simulate.simulate_batch, refdem.run.sweep._run_points), each a
function or a method that fits on a screen; a function that grows past the
limit is split into named steps, not exempted (issue 29).

A function's length is the lines of its ``def`` node, from the ``def`` line
(decorators not counted) to its last line, docstring, comments and blank lines
inside it included (ast: end_lineno - lineno + 1). A nested function counts
inside its parent and on its own; a method counts on its own (a class is not a
function).
"""

from __future__ import annotations

import ast
from pathlib import Path

#: The longest a function of refdem/run/ may be, in lines (docstring included).
MAX_LINES = 80

RUN = Path(__file__).resolve().parents[1] / "refdem" / "run"


def function_lengths(root: Path = RUN):
    """[(lines, "path:line name")] of every function and method under ``root``."""
    out = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                out.append((node.end_lineno - node.lineno + 1,
                            f"{root.name}/{path.relative_to(root)}:{node.lineno} {node.name}"))
    return out


def test_no_function_of_the_run_layer_is_longer_than_max_lines():
    lengths = function_lengths()
    assert len(lengths) > 100          # the scan saw the run layer's functions
    long = sorted((n, where) for n, where in lengths if n > MAX_LINES)
    assert not long, (f"functions of refdem/run/ longer than {MAX_LINES} lines (split them "
                      "into named steps): " + "; ".join(f"{w} ({n} lines)" for n, w in long))


def test_the_length_counts_the_whole_def(tmp_path):
    """The rule of the module docstring on a known file: a decorated function of a def line,
    a docstring, a blank line and a return is 4 lines; a method counts on its own, a
    nested function in its parent too."""
    (tmp_path / "m.py").write_text('@staticmethod\ndef f():\n    """Doc."""\n\n    return 1\n\n\n'
                                   'class C:\n    def g(self):\n        def h():\n'
                                   '            return 2\n        return h()\n')
    where = tmp_path.name
    assert sorted(function_lengths(tmp_path)) == [
        (2, f"{where}/m.py:10 h"), (4, f"{where}/m.py:2 f"), (4, f"{where}/m.py:9 g")]
