"""The documentation works anywhere: names it mentions exist, no machine paths, its scripts are in the repository.

(a) Every dotted name ``refdem.xxx.yyy`` in README.md and docs/*.md resolves:
    the longest importable module prefix is imported and the rest is looked up
    with getattr (a dataclass field or an annotated class attribute counts, as
    ``Scene.multiplier``). The old names of README's "What moved" list, written
    to the left of an arrow (``refdem.ledger`` -> ``refdem.model.energy``), are
    history and are not collected; a command such as ``refdem bench`` has no
    dot and is not matched.
(b) README.md, every text file under docs/ and tutorials/* contain no machine
    paths: no developer checkout (/work/), no scratch folder for the docs'
    scripts (/tmp/simdoc, /tmp/theory), no ../shared, no ``cd /...``, no
    ``PYTHONPATH=.`` (after the README's install the package is importable).
(c) Every ``docs/scripts/...py`` path a document mentions (as ``docs/scripts/..``
    from the repository root, or relative to the document, as a link from
    docs/*.md is) exists, and every script in docs/scripts/ is mentioned by
    some document. The scripts also parse.

Only text is read and modules imported: no simulation, well under 5 s.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
SCRIPTS = DOCS / "scripts"

#: A dotted refdem name, not part of a path, a URL or a longer word.
DOTTED_NAME = re.compile(r"(?<![\w./-])refdem(?:\.[A-Za-z_]\w*)+")
#: A list of backticked names that ends in an arrow: the old names of "What moved".
MOVED_FROM = re.compile(r"(?:`[^`\n]+`,\s*)*`[^`\n]+`\s*->")
#: Machine paths that must not appear in the documentation.
MACHINE_PATH = re.compile(r"/work/|/tmp/simdoc|/tmp/theory|\.\./shared|(?<!\w)cd /|PYTHONPATH=\.(?![\w.])")
#: A path to a script of docs/scripts, from the repository root or relative to the document.
SCRIPT_PATH = re.compile(r"(?<![\w./-])(?:\.\.?/)*(?:docs/)?scripts/[\w./-]*?\w\.py(?!\w)")


def _name_docs() -> list[Path]:
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def _all_docs() -> list[Path]:
    """README.md, every text file under docs/ and every tutorial."""
    files = [ROOT / "README.md"]
    files += sorted(p for p in DOCS.rglob("*") if p.is_file() and "__pycache__" not in p.parts)
    files += sorted(p for p in (ROOT / "tutorials").iterdir() if p.is_file())
    return [p for p in files if b"\0" not in p.read_bytes()[:8192]]   # text files only


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


def mentioned_names() -> dict[str, list[str]]:
    """Every dotted refdem name of README.md and docs/*.md -> the documents that mention it."""
    found: dict[str, list[str]] = {}
    for doc in _name_docs():
        text = MOVED_FROM.sub(" ", doc.read_text(encoding="utf-8"))
        for m in DOTTED_NAME.finditer(text):
            found.setdefault(m.group(0), [])
            if _rel(doc) not in found[m.group(0)]:
                found[m.group(0)].append(_rel(doc))
    return found


def _has_attribute(obj, name: str) -> bool:
    if hasattr(obj, name):
        return True
    if isinstance(obj, type):
        if dataclasses.is_dataclass(obj) and name in {f.name for f in dataclasses.fields(obj)}:
            return True
        return any(name in getattr(k, "__annotations__", {}) for k in obj.__mro__)
    return False


def resolve(name: str):
    """Import the longest module prefix of ``name``, then getattr the rest; raise if anything is missing."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        module_name = ".".join(parts[:k])
        try:
            obj = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name is not None and module_name.startswith(error.name):   # this prefix is no module
                continue
            raise                                                                 # a module failed to import
        for depth, attribute in enumerate(parts[k:], start=k):
            if not _has_attribute(obj, attribute):
                raise AttributeError(f"{'.'.join(parts[:depth])} has no attribute {attribute!r}")
            obj = getattr(obj, attribute, None)
        return obj
    raise ModuleNotFoundError(name)


def test_the_name_collector_sees_what_it_should():
    names = mentioned_names()
    assert len(names) > 50
    assert "refdem.model.params.DamperConfig" in names
    assert "refdem.binary_impact" in names                # README, "import refdem gives ..."
    assert "refdem.ledger" not in names                   # an old name, left of "->" in "What moved"
    assert DOTTED_NAME.findall("`refdem bench` and refdem/model/impact.py, not refdem.run.x") == ["refdem.run.x"]
    assert MOVED_FROM.sub(" ", "`refdem.bench`, `.bench_precision`,\n`.x` -> `refdem.studies.speed`") \
        == "  `refdem.studies.speed`"


def test_resolve_finds_and_refuses():
    assert resolve("refdem.run.simulate.SimulationResult.load") is not None
    resolve("refdem.model.scene.Scene.multiplier")           # a dataclass field without a default
    with pytest.raises(AttributeError):
        resolve("refdem.model.scene.Scene.no_such_field")
    with pytest.raises(AttributeError):
        resolve("refdem.ledger")


def test_every_dotted_name_in_the_docs_exists():
    missing = []
    for name, docs in sorted(mentioned_names().items()):
        try:
            resolve(name)
        except (ImportError, AttributeError) as error:
            missing.append(f"{name} ({', '.join(docs)}): {error}")
    assert not missing, "names in the docs that do not exist:\n" + "\n".join(missing)


def test_no_machine_paths_in_the_docs():
    found = []
    for doc in _all_docs():
        for number, line in enumerate(doc.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
            for m in MACHINE_PATH.finditer(line):
                found.append(f"{_rel(doc)}:{number}: {m.group(0)!r} in {line.strip()[:120]!r}")
    assert not found, "machine paths in the docs:\n" + "\n".join(found)


def test_the_machine_path_pattern():
    for bad in ("cd /work/main && x", "python3 /tmp/theory/a.py", "/tmp/simdoc/b.py",
                "text in `../shared/paper/`", "PYTHONPATH=. python3 -m refdem"):
        assert MACHINE_PATH.search(bad), bad
    for good in ("python docs/scripts/theory/a.py", "PYTHONPATH=.venv/x", "$REFDEM_CACHE or ~/.cache/refdem"):
        assert not MACHINE_PATH.search(good), good


def mentioned_scripts() -> dict[Path, list[str]]:
    """Every docs/scripts path of the documents -> the documents that mention it."""
    found: dict[Path, list[str]] = {}
    for doc in _all_docs():
        if doc.suffix == ".py":
            continue                      # a script's own usage line is no mention by a document
        for m in SCRIPT_PATH.finditer(doc.read_text(encoding="utf-8", errors="replace")):
            text = m.group(0)
            path = (ROOT / text) if text.startswith("docs/") else (doc.parent / text)
            found.setdefault(path.resolve(), []).append(_rel(doc))
    return found


def test_the_script_path_pattern():
    text = ("`python docs/scripts/theory/a.py` [b](scripts/simulator/b.py) ../docs/scripts/c/d.py "
            "tests/scripts/e.py x.scripts/f.py")
    assert SCRIPT_PATH.findall(text) == ["docs/scripts/theory/a.py", "scripts/simulator/b.py",
                                         "../docs/scripts/c/d.py"]


def test_every_script_the_docs_mention_exists():
    mentioned = mentioned_scripts()
    assert len(mentioned) >= 10
    missing = [f"{path} ({', '.join(sorted(set(docs)))})" for path, docs in mentioned.items()
               if not path.is_file() or SCRIPTS.resolve() not in path.parents]
    assert not missing, "scripts mentioned by the docs that are not in docs/scripts/:\n" + "\n".join(missing)


def test_every_script_is_mentioned_by_a_doc_and_parses():
    scripts = sorted(p for p in SCRIPTS.rglob("*.py") if "__pycache__" not in p.parts)
    assert scripts
    mentioned = mentioned_scripts()
    unmentioned = [_rel(p) for p in scripts if p.resolve() not in mentioned]
    assert not unmentioned, "scripts in docs/scripts/ that no document mentions:\n" + "\n".join(unmentioned)
    for script in scripts:
        ast.parse(script.read_text(encoding="utf-8"), filename=str(script))
