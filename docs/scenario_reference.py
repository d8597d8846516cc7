"""The scenario reference (Markdown), generated from pmol's own parser.

* Tables and keys: ``pmol.scenario.KEYS`` when the schema exports it;
  otherwise (and for tables it does not list) the key sets that the validation
  calls of ``pmol/scenario/*.py`` and ``pmol/models/vehicle.py`` check (read from
  their source with :mod:`ast`, so the page cannot drift from the parser).
* Allowed values: the registries the parser uses (``pmol.scenario`` when
  present, else the modules that implement the choices).
* Meaning and an example value: the annotated scenario format of ``docs/scenarios.md``.

Run as a script to print the page.
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "pmol"
_CHECKS = ("_only", "only_keys")


def _where(node: ast.AST) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value
    if isinstance(node, ast.JoinedStr):
        parts = []
        for v in node.values:
            parts.append(v.value if isinstance(v, ast.Constant) else "*")
        return "".join(parts)
    return None


def _literal_keys(node: ast.AST, module) -> tuple[str, ...] | None:
    if isinstance(node, (ast.Set, ast.Tuple, ast.List)):
        vals = [e.value for e in node.elts if isinstance(e, ast.Constant)]
        return tuple(v for v in vals if isinstance(v, str))
    if isinstance(node, ast.Name) and hasattr(module, node.id):
        val = getattr(module, node.id)
        if isinstance(val, (set, tuple, list, frozenset)):
            return tuple(str(v) for v in val)
    if isinstance(node, ast.BinOp):  # set(AXES) | {...}
        left, right = _literal_keys(node.left, module), _literal_keys(node.right, module)
        if left is not None and right is not None:
            return left + right
    if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "set" and node.args:
        return _literal_keys(node.args[0], module)
    return None


def _normalise(where: str) -> str:
    where = re.sub(r"\[\d*\]|\[\*\]", "", where)
    where = where.replace("vehicles.*", "vehicles.NAME")
    if where.startswith("*."):  # a vehicle's own sub-table, e.g. {where}.identification
        where = "vehicles.NAME" + where[1:]
    return where.replace("*", "NAME") or "scenario"


def keys_from_source() -> dict[str, tuple[str, ...]]:
    """Table -> keys, from the ``_only`` / ``only_keys`` calls of the parser's modules."""
    out: dict[str, tuple[str, ...]] = {}
    files = sorted((SRC / "scenario").glob("*.py")) + sorted((SRC / "models").glob("*.py"))
    for path in files:
        name = "pmol." + ".".join(path.relative_to(SRC).with_suffix("").parts)
        module = importlib.import_module(name)
        tree = ast.parse(path.read_text())
        assigned: dict[str, ast.AST] = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Assign) and len(node.targets) == 1:
                t = node.targets[0]
                if isinstance(t, ast.Name):
                    assigned[t.id] = node.value
        for node in ast.walk(tree):
            if not isinstance(node, ast.Call):
                continue
            fname = getattr(node.func, "id", getattr(node.func, "attr", None))
            if fname not in _CHECKS or len(node.args) < 3:
                continue
            first = node.args[0]
            if isinstance(first, ast.Name) and first.id in assigned:
                first = assigned[first.id]
            where = _where(first)
            arg = node.args[2]
            if isinstance(arg, ast.Name) and arg.id in assigned:
                arg = assigned[arg.id]
            keys = _literal_keys(arg, module)
            if where is not None and keys:
                out.setdefault(_normalise(where), tuple(sorted(set(keys))))
        if name == "pmol.models":  # its table's name is a parameter: each path
            out.setdefault("vehicles.NAME.PATH", ("den", "num"))
        if name == "pmol.models":
            src = path.read_text()
            m = re.search(r"allowed = set\(AXES\) \| \{([^}]*)\}", src)
            if m:
                extra = re.findall(r'"(\w+)"', m.group(1))
                out.setdefault("vehicles.NAME", tuple(["x", "y", "z", *extra]))
    return out


def schema_keys() -> dict[str, tuple[str, ...]]:
    """Every table of the format and its keys (the schema's own list first)."""
    schema = importlib.import_module("pmol.scenario")
    keys = {k: tuple(v) for k, v in (getattr(schema, "KEYS", None) or {}).items()}
    for k, v in keys_from_source().items():
        keys.setdefault(k, v)
    return keys


def choices() -> dict[str, tuple[str, ...]]:
    """``table.key`` -> allowed values, from the registries the parser uses."""
    try:
        c = importlib.import_module("pmol.scenario")
        get = {
            "learning.law": c.TRANSFER_LAWS,
            "learning.inverse": c.INVERSES,
            "learning.robust_filter.kind": c.ROBUST_FILTERS,
            "iterations.law": c.ILC_LAWS,
            "iterations.start": c.ITERATION_STARTS,
            "reference.shape": c.SHAPES,
            "learning.uncertainty.kind": c.UNCERTAINTY_KINDS,
        }
    except ImportError:
        schema = importlib.import_module("pmol.scenario")
        get = {
            "learning.law": importlib.import_module("pmol.transfer").LAWS,
            "learning.inverse": schema.INVERSES,
            "learning.robust_filter.kind": ("none", "lowpass"),
            "iterations.law": schema.ILC_LAWS,
            "iterations.start": ("transfer", "zero"),
            "reference.shape": tuple(importlib.import_module("pmol.references").SHAPES),
            "learning.uncertainty.kind": ("multiplicative",),
        }
    return {k: tuple(v) for k, v in get.items()}


def readme_descriptions(readme: Path) -> dict[str, tuple[str, str]]:
    """``table.key`` -> (example value, meaning) from the annotated format (the section
    ``## Scenario format`` of ``readme``: ``docs/scenarios.md``)."""
    text = readme.read_text()
    sec = text.split("## Scenario format", 1)[-1].split("\n## ", 1)[0]
    out: dict[str, tuple[str, str]] = {}
    for block in re.findall(r"```toml\n(.*?)```", sec, re.S):
        table = "scenario"
        for raw in block.splitlines():
            line = raw.strip()
            head = re.match(r"^#?\s*\[\[?([\w.]+)\]\]?", line)
            if head and "=" not in line.split("#")[0 if not line.startswith("#") else 1]:
                table = re.sub(r"^vehicles\.\w+", "vehicles.NAME", head.group(1))
                table = re.sub(r"^truth\.vehicles\.\w+", "truth.vehicles.NAME", table)
                comment = raw.split("#", 2)[-1].strip() if raw.count("#") >= 1 else ""
                if comment and not line.startswith("#"):
                    out.setdefault(f"{table}.", ("", comment))
                continue
            body = line[1:].strip() if line.startswith("#") else line
            m = re.match(r"^([\w.]+)\s*=\s*(.*?)\s*(?:#\s*(.*))?$", body)
            if not m:
                continue
            key, value, comment = m.group(1), m.group(2), (m.group(3) or "")
            key = key.split(".")[0] if "." in key and table != "vehicles.NAME" else key
            out.setdefault(f"{table}.{key}", (value, comment))
    return out


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def scenario_reference(readme: Path) -> str:
    """The whole page."""
    keys = schema_keys()
    desc = readme_descriptions(readme)
    # a vehicle's paths (x, y, z; coupling.zy, ...) are inline tables in the annotated format
    desc.setdefault(
        "vehicles.NAME.PATH.num",
        ("[16.0]", "numerator of the continuous transfer function, highest power first"),
    )
    desc.setdefault(
        "vehicles.NAME.PATH.den",
        ("[1.0, 2.96, 16.0]", "denominator, highest power first (DC gain num/den in [0.5, 2])"),
    )
    allowed = choices()
    lines = [
        "# Scenario reference",
        "",
        "Generated from pmol's parser when the docs are built: the tables and keys it",
        "accepts, the allowed values of every choice, and (from the docs' annotated",
        "example) what each key means. Any other key is an error that names it. Units:",
        "s, m, m/s, m/s^2, Hz.",
        "",
    ]
    order = ["scenario", "reference", "vehicles.NAME", "target", "sources", "learning"]
    names = order + sorted(k for k in keys if k not in order)
    for t in names:
        if t not in keys:
            continue
        title = "top level" if t == "scenario" else f"[{'[' if t == 'sources' else ''}{t}]"
        title += "]" if t == "sources" else ""
        lines += [f"## {title}", ""]
        head = desc.get(f"{t}.", ("", ""))[1]
        if head:
            lines += [_cell(head), ""]
        lines += ["| key | example | meaning | allowed values |", "|---|---|---|---|"]
        for k in keys[t]:
            value, comment = desc.get(f"{t}.{k}", ("", ""))
            choice = ", ".join(f"`{c}`" for c in allowed.get(f"{t}.{k}", ()))
            example = f"`{_cell(value)}`" if value else ""
            lines.append(f"| `{k}` | {example} | {_cell(comment)} | {choice} |")
        lines.append("")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(scenario_reference(Path(__file__).resolve().parent / "scenarios.md"))
