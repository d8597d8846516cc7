"""The architecture, checked: every module imports only from its own layer's package or below.

Layers (low to high); packages on one line share a rank and may not import each other.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "pmol"

LAYERS: list[tuple[str, ...]] = [
    ("__init__", "errors"),
    ("signals", "validate", "progress", "results"),
    ("lti",),
    ("models", "references", "io"),
    ("inverse", "sim", "limits"),
    ("identification",),
    ("transfer", "ilc"),
    ("learn",),
    ("scenario",),
    ("reports", "live"),
    ("studies",),
    ("cli",),
    ("__main__",),
]
RANK = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _unit(module: str) -> str:
    """``pmol.transfer`` -> ``transfer``; ``pmol`` -> ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "pmol"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative imports are not used in pmol
                out.append((node.lineno, "<relative>"))
            elif node.module and node.module.split(".")[0] == "pmol":
                if node.module == "pmol":  # from pmol import x: x may be a subpackage
                    out += [(node.lineno, f"pmol.{a.name}") for a in node.names]
                else:
                    out.append((node.lineno, node.module))
    return out


def _modules() -> list[Path]:
    return sorted(SRC.rglob("*.py"))


def test_every_package_has_a_layer():
    units = {p.relative_to(SRC).parts[0].removesuffix(".py") for p in _modules()}
    assert units - set(RANK) == set(), "add the new package to LAYERS"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(SRC)))
def test_imports_go_only_downward(path: Path):
    here = _unit("pmol." + ".".join(path.relative_to(SRC).with_suffix("").parts))
    bad = []
    for line, target in _imports(path):
        if target == "<relative>":
            bad.append(f"line {line}: relative import")
            continue
        there = _unit(target)
        if there == "__version__":
            there = "__init__"
        if there not in RANK:
            bad.append(f"line {line}: {target} is not a pmol package")
        elif there != here and RANK[there] >= RANK[here]:
            bad.append(
                f"line {line}: {here} (layer {RANK[here]}) imports {target} (layer {RANK[there]})"
            )
    assert not bad, "\n".join(bad)


def test_the_checker_sees_an_upward_import(tmp_path):
    """The check above can fail: an upward import in a module is reported."""
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from pmol.scenario import run_scenario\n")
    assert _imports(f) == [(2, "pmol.scenario")]
    assert RANK[_unit("pmol.scenario")] > RANK["lti"]


def test_import_pmol_imports_nothing_optional():
    code = (
        "import sys, pmol\n"
        "heavy = {'matplotlib', 'pandas', 'pyarrow', 'pyulog', 'rotorpy', 'clarabel', 'osqp',"
        " 'zenoh', 'pymavlink', 'dask', 'distributed', 'control', 'scipy'}\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
