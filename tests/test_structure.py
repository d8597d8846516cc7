"""The house, checked: modules cut by concept behind curated public namespaces.

* no import cycles among modules (inside a package too);
* no private name (``_x``) imported from another module;
* no re-export shims: a module other than a package ``__init__`` re-exports nothing it imports;
* implementation modules are private (``_name.py``); each package's ``__init__`` has a
  catalogue docstring and an explicit ``__all__``, every name of which it defines or imports;
* other packages, tests, benchmarks and docs import public names only (no ``._private``
  module in an import);
* no module over 1,000 lines, no function over 12 parameters, at most 3 over 100 code lines.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "pmol"

MAX_LINES = 1000
MAX_PARAMETERS = 12
LONG_LINES = 100
MAX_LONG = 3


def _name(path: Path) -> str:
    name = "pmol." + ".".join(path.relative_to(SRC).with_suffix("").parts)
    return name.removesuffix(".__init__")


MODULES = {_name(p): p for p in sorted(SRC.rglob("*.py"))}
TREES = {m: ast.parse(p.read_text(), filename=str(p)) for m, p in MODULES.items()}
PACKAGES = {m for m, p in MODULES.items() if p.name == "__init__.py"}


def _unit(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _pmol_imports(tree: ast.AST):
    """(line, module, name or None) for every pmol import in ``tree``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("pmol"):
            for a in node.names:
                yield node.lineno, node.module, a.name
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "pmol":
                    yield node.lineno, a.name, None


def _edges() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {m: set() for m in MODULES}
    for m, tree in TREES.items():
        for _, target, name in _pmol_imports(tree):
            if name is not None and f"{target}.{name}" in MODULES:
                edges[m].add(f"{target}.{name}")
            elif target in MODULES:
                edges[m].add(target)
    return edges


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))

    def strong(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in edges:
        if v not in index:
            strong(v)
    return out


def _top_level(tree: ast.Module) -> tuple[set[str], set[str]]:
    """Names a module defines and names it imports, at top level."""
    defined: set[str] = set()
    imported: set[str] = set()
    for n in tree.body:
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            defined.add(n.name)
        elif isinstance(n, (ast.Assign, ast.AnnAssign)):
            targets = n.targets if isinstance(n, ast.Assign) else [n.target]
            defined |= {x.id for t in targets for x in ast.walk(t) if isinstance(x, ast.Name)}
        elif isinstance(n, (ast.Import, ast.ImportFrom)):
            imported |= {a.asname or a.name.split(".")[0] for a in n.names}
    return defined, imported - defined


def _all(tree: ast.Module) -> list[str] | None:
    for n in tree.body:
        if isinstance(n, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets
        ):
            return [e.value for e in n.value.elts if isinstance(e, ast.Constant)]
    return None


def _functions():
    for m, tree in TREES.items():
        lines = MODULES[m].read_text().splitlines()
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            a = node.args
            n = len(a.posonlyargs) + len(a.args) + len(a.kwonlyargs)
            n += (a.vararg is not None) + (a.kwarg is not None)
            if a.args and a.args[0].arg in ("self", "cls"):
                n -= 1
            body = node.body
            first = body[0]
            if isinstance(first, ast.Expr) and isinstance(
                getattr(first, "value", None), ast.Constant
            ):
                if isinstance(first.value.value, str):
                    body = body[1:]
            code = 0
            if body:
                src = lines[body[0].lineno - 1 : node.end_lineno]
                code = sum(1 for s in src if s.strip() and not s.strip().startswith("#"))
            yield m, node.name, n, code


def _client_files() -> list[Path]:
    files = [
        p for d in ("tests", "benchmarks", "docs", "examples") for p in (ROOT / d).rglob("*.py")
    ]
    return sorted(p for p in files if ".venv" not in p.parts)


def test_no_import_cycles():
    assert _cycles(_edges()) == []


def test_the_cycle_finder_sees_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_private_name_imported_across_modules():
    bad = [
        f"{m} line {line}: {name} from {target}"
        for m, tree in TREES.items()
        for line, target, name in _pmol_imports(tree)
        if name is not None and name.startswith("_") and not name.startswith("__")
    ]
    assert bad == []


def test_no_reexport_shims():
    """A name is imported from the module that defines it, or from a package namespace."""
    tops = {m: _top_level(t) for m, t in TREES.items()}
    bad = []
    for who, tree in list(TREES.items()) + [
        (str(p), ast.parse(p.read_text())) for p in _client_files()
    ]:
        for line, target, name in _pmol_imports(tree):
            if name is None or target in PACKAGES or target not in MODULES:
                continue
            defined, imported = tops[target]
            if name in imported and f"{target}.{name}" not in MODULES:
                bad.append(f"{who} line {line}: {name} from {target}, which only imports it")
    for m, tree in TREES.items():
        if m in PACKAGES:
            continue
        names = _all(tree) or []
        reexported = sorted(set(names) & tops[m][1])
        if reexported:
            bad.append(f"{m}.__all__ re-exports {reexported}")
    assert bad == []


def test_implementation_modules_are_private():
    bad = []
    for m, p in MODULES.items():
        if m in PACKAGES or m.count(".") < 2:
            continue
        if not p.name.startswith("_"):
            bad.append(m)
    assert bad == []


@pytest.mark.parametrize("package", sorted(PACKAGES))
def test_package_namespace_is_curated(package):
    """A catalogue docstring and an explicit ``__all__`` of names the ``__init__`` has."""
    tree = TREES[package]
    assert ast.get_docstring(tree), f"{package}: no catalogue docstring"
    names = _all(tree)
    assert names, f"{package}: no __all__"
    assert len(names) == len(set(names)), f"{package}: a name twice in __all__"
    if package == "pmol":  # the lazy map: names resolved on first use
        return
    defined, imported = _top_level(tree)
    assert sorted(set(names) - defined - imported) == []


def test_other_packages_import_public_names_only():
    bad = []
    for m, tree in TREES.items():
        for line, target, _ in _pmol_imports(tree):
            private = any(part.startswith("_") for part in target.split(".")[1:])
            if private and _unit(target) != _unit(m):
                bad.append(f"{m} line {line}: {target}")
    assert bad == []


def test_tests_benchmarks_docs_import_no_private_module():
    bad = []
    for p in _client_files():
        for line, target, _ in _pmol_imports(ast.parse(p.read_text())):
            if any(part.startswith("_") for part in target.split(".")[1:]):
                bad.append(f"{p.relative_to(ROOT)} line {line}: {target}")
    assert bad == []


def test_no_module_over_1000_lines():
    sizes = {m: len(p.read_text().splitlines()) for m, p in MODULES.items()}
    assert {m: n for m, n in sizes.items() if n > MAX_LINES} == {}


def test_no_function_over_12_parameters():
    bad = [(m, f, n) for m, f, n, _ in _functions() if n > MAX_PARAMETERS]
    assert bad == []


def test_at_most_3_functions_over_100_code_lines():
    long = sorted((code, m, f) for m, f, _, code in _functions() if code > LONG_LINES)
    assert len(long) <= MAX_LONG, long
