"""The layers of refdem (docs/architecture.md), checked on the source with ``ast``.

Dependencies run one way::

    refdem.model  <-  refdem.run  <-  refdem.backends, refdem.interop, refdem.figures
                  <-  refdem.studies  <-  refdem.cli

Ranks model = 0, run = 1, backends = interop = figures = 2, studies = 3,
cli = 4. Every ``import`` of every refdem/**/*.py (module-level and inside
functions, ``import x``, ``from x import y``, relative imports resolved,
``importlib.import_module("...")`` with a literal name) is checked:

(a) a module imports only modules of its own rank or lower, and the three
    rank-2 packages do not import each other; a refdem package outside the
    layers is an error too. The top level (refdem/__init__.py,
    refdem/__main__.py) is the public face and may import anything; as an
    import target ``refdem`` itself has the rank of what its __init__ imports
    or exports lazily (its ``_EXPORTS``).
(b) refdem/model imports only the standard library, NumPy, SciPy and
    refdem.model itself.
(c) no code outside refdem/model assigns an attribute of a model module or
    of an object imported from one (``forces.compute_forces = ...``,
    ``setattr(module, ...)`` with the module reached through an alias, a
    parameter, a loop over a list of modules, ``importlib`` or
    ``sys.modules``; ``del``, ``+=``, ``vars(m)[...]``, ``patch.object`` and
    string targets ``patch("refdem.model....")`` alike): the model is the
    oracle, and code that rewires it at run time makes its results depend on
    who ran before.

The checker works on source text and a module name, so the tests below also
show that it catches planted violations and passes good code.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIR = ROOT / "refdem"

#: Rank of each layer package (refdem.<name>).
RANK = {"model": 0, "run": 1, "backends": 2, "interop": 2, "figures": 2, "studies": 3, "cli": 4}
#: Rank-2 packages that must not import each other.
APART = {"backends", "interop", "figures"}
#: The public face: may import anything.
EXEMPT = {"refdem", "refdem.__main__"}
#: What refdem.model may import besides refdem.model itself.
MODEL_ALLOWED = set(sys.stdlib_module_names) | {"numpy", "scipy", "__future__"}

#: Violations present in the tree, as (file, what) (``Violation.key``). Each
#: entry must still be a real violation (test_known_violations_are_real), and
#: nothing outside it may violate (test_tree_has_no_new_violations). Empty it
#: as the modules are fixed; never add to it to make a new violation pass.
#: Emptied once the last ones were fixed; they were, at commit 34a9bef:
#:   ("refdem/studies/speed.py", "patches refdem.model.forces|refdem.model.integrate (setattr)"),
#:   ("refdem/studies/speed.py", "patches refdem.model.forces.np")  (the profile's timers),
#:   ("refdem/studies/shortcuts.py", "patches refdem.model.forces._wall_contacts").
KNOWN_VIOLATIONS: set[tuple[str, str]] = set()


@dataclass(frozen=True)
class Violation:
    path: str       # refdem/model/forces.py
    line: int
    kind: str       # upward | apart | no layer | model import | patches the model
    what: str       # "imports refdem.cli.main", "patches refdem.model.forces.np", ...

    @property
    def key(self):
        return (self.path, self.what)

    def __str__(self):
        return f"{self.path}:{self.line}: {self.kind}: {self.what}"


# ---------------------------------------------------------------------------
# The tree
# ---------------------------------------------------------------------------

def module_of(path: Path) -> tuple[str, bool]:
    """(dotted module name, is a package __init__) of a file under ROOT."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts = parts[:-1]
    return ".".join(parts), is_package


def tree_files() -> list[Path]:
    return sorted(PACKAGE_DIR.rglob("*.py"))


#: Every module and package of the tree (to tell ``from pkg import module`` from an attribute).
TREE_MODULES = frozenset(module_of(p)[0] for p in tree_files())


def layer_of(module: str) -> str | None:
    """The layer package of a refdem module (None for the top level)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] != "__main__" else None


# ---------------------------------------------------------------------------
# Imports
# ---------------------------------------------------------------------------

def _resolve_relative(module: str, is_package: bool, level: int, name: str | None) -> str:
    package = module.split(".") if is_package else module.split(".")[:-1]
    if level > 1:
        package = package[:len(package) - (level - 1)]
    return ".".join(package + ([name] if name else []))


def imports_of(tree: ast.AST, module: str, is_package: bool, modules=TREE_MODULES):
    """(line, source text, imported module) of every import in ``tree``.

    ``from x import y`` imports x.y when that is a module of the tree, else x.
    ``importlib.import_module("name")`` and ``__import__("name")`` with a
    literal name count as imports of that name.
    """
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append((node.lineno, f"import {alias.name}", alias.name))
        elif isinstance(node, ast.ImportFrom):
            base = (_resolve_relative(module, is_package, node.level, node.module) if node.level
                    else node.module)
            for alias in node.names:
                full = f"{base}.{alias.name}"
                target = full if full in modules else base
                out.append((node.lineno, f"from {'.' * node.level}{node.module or ''} import "
                            f"{alias.name}", target))
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str) and not node.args[0].value.startswith(".")
              and ((isinstance(node.func, ast.Attribute) and node.func.attr == "import_module")
                   or (isinstance(node.func, ast.Name)
                       and node.func.id in ("import_module", "__import__")))):
            out.append((node.lineno, ast.unparse(node), node.args[0].value))
    return out


def rank_of_target(target: str, top_rank: int) -> int | None:
    """Rank of an imported refdem module; None outside the layers."""
    if target == "refdem":
        return top_rank
    if target == "refdem.__main__":
        return max(RANK.values())
    return RANK.get(target.split(".")[1])


def lazy_exports(tree) -> list[str]:
    """The modules of refdem/__init__.py's lazy exports: the string values of its
    ``_EXPORTS = {name: "refdem.module", ...}`` (imported on first use, PEP 562)."""
    return [v.value for node in ast.walk(tree) if isinstance(node, ast.Assign)
            and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets)
            and isinstance(node.value, ast.Dict)
            for v in node.value.values if isinstance(v, ast.Constant) and isinstance(v.value, str)]


def _top_level_rank() -> int:
    """The rank of ``import refdem``: the highest rank refdem/__init__.py imports, or
    exports lazily (a name looked up on ``refdem`` imports its module)."""
    tree = ast.parse((PACKAGE_DIR / "__init__.py").read_text())
    targets = [t for _, _, t in imports_of(tree, "refdem", True)] + lazy_exports(tree)
    ranks = [rank_of_target(t, 0) for t in targets if t.split(".")[0] == "refdem" and t != "refdem"]
    return max([r for r in ranks if r is not None], default=0)


TOP_LEVEL_RANK = _top_level_rank()


def import_violations(tree, module, is_package, path, modules=TREE_MODULES, top_rank=None):
    top_rank = TOP_LEVEL_RANK if top_rank is None else top_rank
    if module in EXEMPT:
        return []
    layer = layer_of(module)
    if layer not in RANK:
        return [Violation(path, 1, "no layer", f"module {module} is in no layer")]
    rank = RANK[layer]
    out = []
    for line, text, target in imports_of(tree, module, is_package, modules):
        root = target.split(".")[0]
        if root != "refdem":
            if layer == "model" and root not in MODEL_ALLOWED:
                out.append(Violation(path, line, "model import",
                                     f"imports {target} (the model imports only the standard "
                                     f"library, numpy, scipy and refdem.model): {text}"))
            continue
        target_rank = rank_of_target(target, top_rank)
        target_layer = layer_of(target)
        if target_rank is None:
            out.append(Violation(path, line, "no layer", f"imports {target} (in no layer): {text}"))
        elif target_rank > rank:
            out.append(Violation(path, line, "upward",
                                 f"imports {target} (rank {target_rank} from rank {rank}): {text}"))
        elif layer in APART and target_layer in APART and target_layer != layer:
            out.append(Violation(path, line, "apart",
                                 f"imports {target} (refdem.{layer} and refdem.{target_layer} "
                                 f"must not import each other): {text}"))
    return out


# ---------------------------------------------------------------------------
# Patching the model: which expressions may be a model module (or an object of one)
# ---------------------------------------------------------------------------

_SCOPES = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)
_ITER_WRAPPERS = {"reversed", "list", "sorted", "tuple", "set", "enumerate", "zip", "iter", "frozenset"}
_DICT_VIEWS = {"items", "values", "keys", "copy"}


def _is_model(ref: str) -> bool:
    return ref == "refdem.model" or ref.startswith("refdem.model.")


class _Scope:
    def __init__(self, node, parent):
        self.node, self.parent = node, parent
        self.names: set[str] = set()       # bound in this scope
        self.globals: set[str] = set()
        self.defs: dict[str, list] = {}    # function name -> FunctionDef nodes
        self.sources: list = []            # (name, kind, payload) evaluated to a fixpoint
        self.holder_sources: list = []     # (name node, kind, expr): containers filled with refs

    def lookup(self, name):
        """The scope in which ``name`` resolves (Python's rules, class bodies skipped)."""
        scope, first = self, True
        while scope is not None:
            if name in scope.globals:
                return self.module_scope()
            if name in scope.names and (first or not isinstance(scope.node, ast.ClassDef)):
                return scope
            scope, first = scope.parent, False
        return None

    def module_scope(self):
        scope = self
        while scope.parent is not None:
            scope = scope.parent
        return scope


class ModelRefs:
    """Which names and expressions of one module may evaluate to a refdem.model module or object.

    Flow-insensitive, scope-aware over-approximation: a name bound anywhere
    in its scope to a model module (import, assignment, ``importlib``,
    ``sys.modules``, a parameter some call of that function passes one to, a
    loop over a container some statement puts one into) may be one.
    """

    def __init__(self, tree, module, is_package, modules=TREE_MODULES):
        self.module, self.is_package, self.modules = module, is_package, modules
        self.scope_of: dict[int, _Scope] = {}
        self.values: dict[tuple[int, str], set[str]] = {}
        self.holders: dict[tuple[int, str], set[str]] = {}
        self.calls: list = []               # (Call node, scope)
        self.root = _Scope(tree, None)
        self._collect(tree, self.root)
        self._solve()

    # -- collection ---------------------------------------------------------
    def _bind(self, scope, name, kind=None, payload=None):
        target = scope.module_scope() if name in scope.globals else scope
        target.names.add(name)
        if kind is not None:
            target.sources.append((name, kind, payload, scope))

    def _bind_target(self, scope, target, value):
        """Bind the names of an assignment target; tuples against tuple values elementwise."""
        if isinstance(target, ast.Name):
            self._bind(scope, target.id, "expr", value)
        elif isinstance(target, (ast.Tuple, ast.List)):
            if isinstance(value, (ast.Tuple, ast.List)) and len(value.elts) == len(target.elts):
                for t, v in zip(target.elts, value.elts):
                    self._bind_target(scope, t, v)
            else:
                for t in target.elts:
                    self._bind_target(scope, t, None)
        elif isinstance(target, ast.Starred):
            self._bind_target(scope, target.value, None)
        if isinstance(target, ast.Name) and value is not None and isinstance(
                value, (ast.List, ast.Tuple, ast.Set, ast.Dict, ast.ListComp)):
            scope.holder_sources.append((target.id, "iter", value))

    def _bind_loop(self, scope, target, iterable):
        for node in ast.walk(target):
            if isinstance(node, ast.Name):
                self._bind(scope, node.id, "iter", iterable)

    def _collect(self, node, scope):
        self.scope_of[id(node)] = scope
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            self._bind(scope, node.name)
            if not isinstance(node, ast.ClassDef):
                scope.defs.setdefault(node.name, []).append(node)
            for d in node.decorator_list:
                self._collect(d, scope)
            if isinstance(node, ast.ClassDef):
                for b in node.bases + [k.value for k in node.keywords]:
                    self._collect(b, scope)
            else:
                for d in node.args.defaults + [d for d in node.args.kw_defaults if d is not None]:
                    self._collect(d, scope)
            inner = _Scope(node, scope)
            self.scope_of[id(node)] = inner
            if not isinstance(node, ast.ClassDef):
                a = node.args
                for arg in a.posonlyargs + a.args + a.kwonlyargs + [x for x in (a.vararg, a.kwarg) if x]:
                    inner.names.add(arg.arg)
            for stmt in node.body:
                self._collect(stmt, inner)
            return
        if isinstance(node, ast.Lambda):
            inner = _Scope(node, scope)
            for arg in node.args.args + node.args.kwonlyargs:
                inner.names.add(arg.arg)
            self._collect(node.body, inner)
            return
        if isinstance(node, (ast.Global, ast.Nonlocal)):
            if isinstance(node, ast.Global):
                scope.globals.update(node.names)
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.asname:
                    self._bind(scope, alias.asname, "ref", alias.name)
                else:
                    top = alias.name.split(".")[0]
                    self._bind(scope, top, "ref", top)
        elif isinstance(node, ast.ImportFrom):
            base = (_resolve_relative(self.module, self.is_package, node.level, node.module)
                    if node.level else node.module)
            for alias in node.names:
                if alias.name != "*":
                    self._bind(scope, alias.asname or alias.name, "ref", f"{base}.{alias.name}")
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                self._bind_target(scope, t, node.value)
                self._holder_store(scope, t, node.value)
        elif isinstance(node, (ast.AnnAssign, ast.AugAssign)):
            self._bind_target(scope, node.target, node.value)
            if isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
                scope.holder_sources.append((node.target.id, "iter", node.value))
            self._holder_store(scope, node.target, node.value)
        elif isinstance(node, ast.NamedExpr):
            self._bind_target(scope, node.target, node.value)
        elif isinstance(node, (ast.For, ast.AsyncFor, ast.comprehension)):
            self._bind_loop(scope, node.target, node.iter)
        elif isinstance(node, (ast.With, ast.AsyncWith)):
            for item in node.items:
                if item.optional_vars is not None:
                    self._bind_target(scope, item.optional_vars, None)
        elif isinstance(node, ast.ExceptHandler) and node.name:
            self._bind(scope, node.name)
        elif isinstance(node, ast.Call):
            self.calls.append((node, scope))
            f = node.func
            if (isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name)
                    and f.attr in ("append", "add", "insert", "extend", "appendleft", "update")):
                arg = node.args[-1] if node.args else None
                if arg is not None:
                    kind = "iter" if f.attr in ("extend", "update") else "elem"
                    scope.holder_sources.append((f.value.id, kind, arg))
        for child in ast.iter_child_nodes(node):
            self._collect(child, scope)

    def _holder_store(self, scope, target, value):
        if isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name) and value is not None:
            scope.holder_sources.append((target.value.id, "elem", value))

    # -- evaluation ---------------------------------------------------------
    def name_refs(self, name, scope) -> set[str]:
        where = scope.lookup(name)
        return set() if where is None else self.values.get((id(where), name), set())

    def refs(self, expr, scope) -> set[str]:
        """Dotted names (modules or objects) ``expr`` may evaluate to."""
        if expr is None:
            return set()
        if isinstance(expr, ast.Name):
            return self.name_refs(expr.id, scope)
        if isinstance(expr, ast.Attribute):
            return {f"{r}.{expr.attr}" for r in self.refs(expr.value, scope)}
        if isinstance(expr, ast.Subscript):
            if "sys.modules" in self.refs(expr.value, scope) and isinstance(expr.slice, ast.Constant):
                return {str(expr.slice.value)}
            return set()
        if isinstance(expr, ast.Call):
            func = self.refs(expr.func, scope)
            first = expr.args[0] if expr.args else None
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                if "importlib.import_module" in func:
                    return {first.value}
                if isinstance(expr.func, ast.Name) and expr.func.id == "__import__":
                    return {first.value.split(".")[0]}
            if (isinstance(expr.func, ast.Name) and expr.func.id == "getattr" and len(expr.args) >= 2
                    and isinstance(expr.args[1], ast.Constant)):
                return {f"{r}.{expr.args[1].value}" for r in self.refs(first, scope)}
            return set()
        if isinstance(expr, ast.IfExp):
            return self.refs(expr.body, scope) | self.refs(expr.orelse, scope)
        if isinstance(expr, ast.BoolOp):
            return set().union(*(self.refs(v, scope) for v in expr.values))
        if isinstance(expr, ast.NamedExpr):
            return self.refs(expr.value, scope)
        return set()

    def element_refs(self, expr, scope) -> set[str]:
        """What iterating ``expr`` (or unpacking its elements) may give, nested tuples flattened."""
        if isinstance(expr, (ast.Tuple, ast.List, ast.Set)):
            out = set()
            for e in expr.elts:
                out |= self.refs(e, scope) | self.element_refs(e, scope)
            return out
        if isinstance(expr, ast.Dict):
            out = set()
            for v in expr.values:
                out |= self.refs(v, scope) | self.element_refs(v, scope)
            return out
        if isinstance(expr, (ast.ListComp, ast.SetComp, ast.GeneratorExp)):
            return self.refs(expr.elt, scope) | self.element_refs(expr.elt, scope)
        if isinstance(expr, ast.Name):
            where = scope.lookup(expr.id)
            return set() if where is None else self.holders.get((id(where), expr.id), set())
        if isinstance(expr, ast.Call):
            f = expr.func
            if isinstance(f, ast.Name) and f.id in _ITER_WRAPPERS:
                return set().union(set(), *(self.element_refs(a, scope) for a in expr.args))
            if isinstance(f, ast.Attribute) and f.attr in _DICT_VIEWS:
                return self.element_refs(f.value, scope)
        if isinstance(expr, ast.Starred):
            return self.element_refs(expr.value, scope)
        return set()

    def _solve(self):
        scopes = {}
        for s in self.scope_of.values():
            scopes[id(s)] = s
        for _ in range(50):
            changed = False

            def add(table, key, new):
                nonlocal changed
                old = table.setdefault(key, set())
                if not new <= old:
                    old |= new
                    changed = True

            for s in scopes.values():
                for name, kind, payload, where in s.sources:
                    if kind == "ref":
                        new = {payload}
                    elif kind == "expr":
                        new = self.refs(payload, where)
                    else:   # loop target
                        new = self.element_refs(payload, where)
                    add(self.values, (id(s), name), new)
                for name, kind, expr in s.holder_sources:
                    where = s.lookup(name)
                    if where is None:
                        continue
                    new = (self.element_refs(expr, s) if kind == "iter"
                           else self.refs(expr, s) | self.element_refs(expr, s))
                    add(self.holders, (id(where), name), new)
            # parameters: what the calls of a function of this module pass
            for call, s in self.calls:
                if not isinstance(call.func, ast.Name):
                    continue
                where = s.lookup(call.func.id)
                if where is None:
                    continue
                for fn in where.defs.get(call.func.id, []):
                    inner = self.scope_of[id(fn)]
                    params = [a.arg for a in fn.args.posonlyargs + fn.args.args]
                    for i, arg in enumerate(call.args):
                        if i < len(params) and not isinstance(arg, ast.Starred):
                            add(self.values, (id(inner), params[i]), self.refs(arg, s))
                    names = {a.arg for a in fn.args.args + fn.args.kwonlyargs}
                    for kw in call.keywords:
                        if kw.arg in names:
                            add(self.values, (id(inner), kw.arg), self.refs(kw.value, s))
            if not changed:
                return
        raise AssertionError("ModelRefs did not converge")

    def model_refs(self, expr, scope) -> set[str]:
        return {r for r in self.refs(expr, scope) if _is_model(r)}


_SETATTR_METHODS = {"setattr", "delattr", "__setattr__", "__delattr__", "object"}


def patch_violations(tree, module, is_package, path, modules=TREE_MODULES):
    """(c): attribute assignments to refdem.model modules (or their objects) outside refdem.model."""
    if layer_of(module) == "model":
        return []
    refs = ModelRefs(tree, module, is_package, modules)
    out = []

    def scope_at(node):
        return refs.scope_of.get(id(node), refs.root)

    def report(node, targets, how=""):
        what = "|".join(sorted(targets))
        out.append(Violation(path, node.lineno, "patches the model", f"patches {what}{how}"))

    def check_target(stmt, target, scope):
        if isinstance(target, (ast.Tuple, ast.List)):
            for t in target.elts:
                check_target(stmt, t, scope)
        elif isinstance(target, ast.Starred):
            check_target(stmt, target.value, scope)
        elif isinstance(target, ast.Attribute):
            hit = refs.model_refs(target.value, scope)
            if hit:
                report(stmt, {f"{r}.{target.attr}" for r in hit})
        elif isinstance(target, ast.Subscript):
            inner = target.value
            if isinstance(inner, ast.Attribute) and inner.attr == "__dict__":
                hit = refs.model_refs(inner.value, scope)
            elif (isinstance(inner, ast.Call) and isinstance(inner.func, ast.Name)
                  and inner.func.id == "vars" and inner.args):
                hit = refs.model_refs(inner.args[0], scope)
            else:
                hit = set()
            if hit:
                report(stmt, hit, " (its __dict__)")

    for node in ast.walk(tree):
        scope = scope_at(node)
        if isinstance(node, ast.Assign):
            for t in node.targets:
                check_target(node, t, scope)
        elif isinstance(node, (ast.AugAssign, ast.AnnAssign)):
            check_target(node, node.target, scope)
        elif isinstance(node, ast.Delete):
            for t in node.targets:
                check_target(node, t, scope)
        elif isinstance(node, ast.Call) and node.args:
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            first = node.args[0]
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                if name in ("patch", "setattr", "delattr") and _is_model(first.value):
                    report(node, {first.value}, f" ({name} by name)")
                continue
            if name in ("setattr", "delattr") or (isinstance(f, ast.Attribute) and name in _SETATTR_METHODS):
                hit = refs.model_refs(first, scope)
                if hit:
                    attr = node.args[1] if len(node.args) > 1 else None
                    if isinstance(attr, ast.Constant) and isinstance(attr.value, str):
                        report(node, {f"{r}.{attr.value}" for r in hit})
                    else:
                        report(node, hit, f" ({name})")
    return out


# ---------------------------------------------------------------------------
# The checker
# ---------------------------------------------------------------------------

def check_source(source: str, module: str, *, is_package: bool = False, path: str | None = None,
                 modules=TREE_MODULES, top_rank: int | None = None) -> list[Violation]:
    """Every layer violation of one module's source (rules (a), (b), (c) above)."""
    if path is None:
        path = module.replace(".", "/") + ("/__init__.py" if is_package else ".py")
    tree = ast.parse(source, filename=path)
    return (import_violations(tree, module, is_package, path, modules, top_rank)
            + patch_violations(tree, module, is_package, path, modules))


def check_tree() -> list[Violation]:
    out = []
    for file in tree_files():
        module, is_package = module_of(file)
        out += check_source(file.read_text(encoding="utf-8"), module, is_package=is_package,
                            path=file.relative_to(ROOT).as_posix())
    return out


def _report(violations) -> str:
    return "\n".join(str(v) for v in sorted(violations, key=lambda v: (v.path, v.line, v.what)))


# ---------------------------------------------------------------------------
# The checker catches what it should ...
# ---------------------------------------------------------------------------

def kinds(source, module, **kw):
    return [v.kind for v in check_source(source, module, **kw)]


@pytest.mark.parametrize("source, module, line, target", [
    ("from refdem.cli.main import main\n", "refdem.model.forces", 1, "refdem.cli.main"),
    ("import numpy as np\n\n\ndef f():\n    from refdem.run import simulate\n", "refdem.model.geometry",
     5, "refdem.run.simulate"),
    ("import refdem.studies.speed\n", "refdem.run.sweep", 1, "refdem.studies.speed"),
    ("from refdem.backends.protocol import REFERENCE\n", "refdem.run.simulate", 1,
     "refdem.backends.protocol"),
    ("from ...run import simulate\n", "refdem.model.contact.laws", 1, "refdem.run.simulate"),
    ("from ..run.simulate import simulate\n", "refdem.model.forces", 1, "refdem.run.simulate"),
    ("from .. import cli\n", "refdem.studies.speed", 1, "refdem.cli"),
    ("from refdem.cli import main\n", "refdem.studies.speed", 1, "refdem.cli.main"),
    ("from refdem import __version__\n", "refdem.model.energy", 1, "refdem"),
    ("import importlib\nm = importlib.import_module('refdem.figures.paper')\n", "refdem.run.sweep", 2,
     "refdem.figures.paper"),
])
def test_upward_import_is_caught(source, module, line, target):
    found = check_source(source, module)
    assert [v.kind for v in found] == ["upward"], _report(found)
    assert found[0].line == line
    assert found[0].what.startswith(f"imports {target} ")
    assert str(found[0]).startswith(f"{module.replace('.', '/')}.py:{line}: upward: imports {target}")


@pytest.mark.parametrize("source, module", [
    ("from refdem.figures import plotting\n", "refdem.backends.protocol"),
    ("import refdem.interop.lammps\n", "refdem.figures.paper"),
    ("def f():\n    from refdem.backends.conformance import kit\n", "refdem.interop.lammps"),
])
def test_rank2_packages_apart(source, module):
    assert kinds(source, module) == ["apart"]


@pytest.mark.parametrize("source, module", [
    ("from refdem.bench import speed\n", "refdem.run.sweep"),        # the old layout
    ("import refdem.simulate\n", "refdem.figures.paper"),
])
def test_import_outside_the_layers_is_caught(source, module):
    assert kinds(source, module) == ["no layer"]


def test_module_outside_the_layers_is_caught():
    assert kinds("import numpy\n", "refdem.bench") == ["no layer"]


@pytest.mark.parametrize("source", [
    "import matplotlib.pyplot as plt\n",
    "def draw():\n    import matplotlib\n",
    "import numpy as np\nimport pandas\n",
    "from dask import delayed\n",
])
def test_model_foreign_import_is_caught(source):
    found = check_source(source, "refdem.model.energy")
    assert [v.kind for v in found] == ["model import"], _report(found)


PATCHES = [
    # (source in refdem.studies.speed, what is patched)
    ("from refdem.model import forces\nforces.compute_forces = None\n",
     "refdem.model.forces.compute_forces"),
    ("import refdem.model.forces as fm\nfm.x = 1\n", "refdem.model.forces.x"),
    ("import refdem.model.forces\nrefdem.model.forces.np = None\n", "refdem.model.forces.np"),
    ("import refdem\nrefdem.model.integrate.compute_forces = None\n",
     "refdem.model.integrate.compute_forces"),
    ("from refdem.model import integrate as integrate_module\n"
     "setattr(integrate_module, 'x', 1)\n", "refdem.model.integrate.x"),
    ("from refdem.model import forces\ndel forces.take\n", "refdem.model.forces.take"),
    ("from refdem.model import forces\nforces.counter += 1\n", "refdem.model.forces.counter"),
    ("from refdem.model import forces\nf = forces\nf.x = 1\n", "refdem.model.forces.x"),
    ("from refdem import model\nmodel.forces.x = 1\n", "refdem.model.forces.x"),
    ("from refdem.model import contact\ncontact.laws.normal_force = None\n",
     "refdem.model.contact.laws.normal_force"),
    ("from ..model import geometry\ngeometry.floor = None\n", "refdem.model.geometry.floor"),
    ("import importlib\nm = importlib.import_module('refdem.model.forces')\nm.x = 1\n",
     "refdem.model.forces.x"),
    ("import sys\nsys.modules['refdem.model.forces'].x = 1\n", "refdem.model.forces.x"),
    ("import sys\nvars(sys.modules['refdem.model.forces'])['x'] = 1\n", "refdem.model.forces"),
    ("from refdem.model.neighbors import VerletList\nVerletList.update = None\n",
     "refdem.model.neighbors.VerletList.update"),
    ("def f(monkeypatch):\n    monkeypatch.setattr('refdem.model.forces.compute_forces', None)\n",
     "refdem.model.forces.compute_forces"),
    ("from unittest import mock\nfrom refdem.model import forces\n"
     "with mock.patch.object(forces, 'take', None):\n    pass\n", "refdem.model.forces.take"),
    ("from unittest.mock import patch\nwith patch('refdem.model.integrate.compute_forces'):\n    pass\n",
     "refdem.model.integrate.compute_forces"),
]


@pytest.mark.parametrize("source, patched", PATCHES)
def test_patching_the_model_is_caught(source, patched):
    found = check_source(source, "refdem.studies.speed")
    assert [v.kind for v in found] == ["patches the model"], _report(found)
    assert found[0].what.startswith(f"patches {patched}")


def test_patching_through_a_parameter_and_a_list_of_modules_is_caught():
    # the shape of a profile's timers: a helper sets the attribute of the module it is
    # given, and the undo loop sets it back from a list of (module, name, value)
    source = (
        "def timers():\n"
        "    from refdem.model import forces as forces_module\n"
        "    from refdem.model import integrate as integrate_module\n"
        "    undo = []\n"
        "\n"
        "    def patch(module, name):\n"
        "        undo.append((module, name, getattr(module, name)))\n"
        "        setattr(module, name, wrap(getattr(module, name)))\n"
        "\n"
        "    patch(integrate_module, 'compute_forces')\n"
        "    for name in ('take', 'dot'):\n"
        "        patch(forces_module, name)\n"
        "    try:\n"
        "        yield\n"
        "    finally:\n"
        "        for module, name, value in reversed(undo):\n"
        "            setattr(module, name, value)\n"
    )
    found = check_source(source, "refdem.studies.speed")
    assert [(v.line, v.what) for v in found] == [
        (8, "patches refdem.model.forces|refdem.model.integrate (setattr)"),
        (17, "patches refdem.model.forces|refdem.model.integrate (setattr)"),
    ], _report(found)
    for loop in ("for mod in (forces_module, integrate_module):\n        setattr(mod, 'x', 1)\n",
                 "mods = {'f': forces_module}\n    for mod in mods.values():\n        mod.x = 1\n"):
        src = ("def f():\n    from refdem.model import forces as forces_module\n"
               "    from refdem.model import integrate as integrate_module\n    " + loop)
        assert kinds(src, "refdem.figures.paper") == ["patches the model"], loop


# ---------------------------------------------------------------------------
# ... and passes good code
# ---------------------------------------------------------------------------

GOOD = [
    # (source, module)
    ("from __future__ import annotations\nimport math, json, os\nimport numpy as np\n"
     "from scipy.special import elliprd\nfrom refdem.model.contact import laws\n"
     "from . import geometry\nfrom .contact.hertz import zeta\n", "refdem.model.forces"),
    ("def f():\n    from refdem.model.contact.timestep import time_step\n", "refdem.model.params"),
    ("from refdem.model.state import scene_from_configs\nfrom refdem.run import analysis\n",
     "refdem.run.simulate"),
    ("from refdem.run.analysis import steady_rms\nfrom refdem.model import presets\n"
     "import matplotlib\n", "refdem.figures.paper"),
    ("from refdem.figures import paper\nfrom refdem.backends import protocol\n"
     "from refdem.interop import lammps\nfrom refdem import __version__\n", "refdem.studies.lammps"),
    ("from refdem.backends.conformance import kit\nfrom refdem.backends import protocol\n",
     "refdem.backends.conformance.cli"),
    ("from refdem.studies import speed\nfrom refdem.cli import main\n", "refdem.cli.main"),
    ("from refdem.cli.main import main\nfrom refdem.figures import paper\n", "refdem.__main__"),
    ("from refdem.run.sweep import sweep\nfrom refdem.figures import paper\n", "refdem"),
    # using the model is not patching it
    ("from refdem.model import forces\nimport numpy as np\n"
     "result = forces.compute_forces(state, scene, pairs)\nnp.x = 1\n"
     "nl.update = wrap(nl.update)\nrun.step = wrap(run.step)\n"
     "forces_list = [forces]\nvalue = forces_list[0].compute_forces\n", "refdem.studies.speed"),
    # a name bound to the model in one function is not the same name in another
    ("def a():\n    from refdem.model import state\n    return state.State\n"
     "def b(state):\n    state.x = 1\n"
     "def c():\n    forces = compute()\n    forces.n = 1\n", "refdem.run.simulate"),
    # a class attribute named like a module, an instance of a model class
    ("from refdem.model.neighbors import VerletList\nclass Run:\n    forces = None\n"
     "    def go(self):\n        self.forces = 1\n        nl = VerletList(1, 1, 1)\n        nl.update = 2\n",
     "refdem.studies.speed"),
    # inside the model, the model's own modules may be composed freely
    ("from refdem.model import forces\nforces.x = 1\n", "refdem.model.integrate"),
]


@pytest.mark.parametrize("source, module", GOOD)
def test_good_code_passes(source, module):
    found = check_source(source, module, is_package=module == "refdem")
    assert found == [], _report(found)


# ---------------------------------------------------------------------------
# The tree
# ---------------------------------------------------------------------------

def test_tree_is_read():
    """The scan reads every module and sees their imports (a checker that reads nothing passes all)."""
    files = tree_files()
    modules = {module_of(f)[0] for f in files}
    assert {"refdem.model.forces", "refdem.model.contact.laws", "refdem.run.simulate",
            "refdem.cli.main", "refdem.studies.speed"} <= modules
    forces = PACKAGE_DIR / "model" / "forces.py"
    targets = {t for _, _, t in imports_of(ast.parse(forces.read_text()), "refdem.model.forces", False)}
    assert "numpy" in targets and "refdem.model.geometry" in targets
    assert TOP_LEVEL_RANK >= RANK["run"]   # refdem/__init__.py exports refdem.run's simulate
    assert "refdem.run.simulate" in lazy_exports(ast.parse((PACKAGE_DIR / "__init__.py").read_text()))


def test_tree_has_no_new_violations():
    new = [v for v in check_tree() if v.key not in KNOWN_VIOLATIONS]
    assert not new, "layer violations (docs/architecture.md):\n" + _report(new)


def test_known_violations_are_real():
    """Every entry of KNOWN_VIOLATIONS is still found: remove the ones that are fixed."""
    found = {v.key for v in check_tree()}
    stale = KNOWN_VIOLATIONS - found
    assert not stale, f"fixed, remove from KNOWN_VIOLATIONS: {sorted(stale)}"
