"""Sweep files: a base scenario and axes of variation, expanded into cases.

A sweep file (TOML)::

    name = "robustness"               # optional (default: the file's stem)
    base = "scenario.toml"            # relative to the sweep file; or "builtin:seed_unified";
                                      # or an inline [base] table (a whole scenario)
    seed = 1                          # the sweep's seed
    paired = false                    # true: Monte Carlo sample j draws the same values (and
                                      # truth seed) at every grid point (common random numbers)
    [set]                             # overrides applied to every case
    "learning.inverse" = "norm-optimal"
    [grid]                            # every combination
    "sources.0.lead" = [1, 5, "all"]
    "truth.noise_std" = [0.0, 0.001]
    [zip]                             # lists of one length, advanced together
    "sources.0.scale" = [[2, 1, 1], [1, 1, 1]]
    "sources.0.start" = [[0, 0, 0], [4, 0, 0]]
    [random]                          # Monte Carlo draws, crossed with grid and zip
    samples = 20
    "truth.vehicles.B.x.den.2" = { normal = [36.0, 3.6] }
    "truth.vehicles.B" = { wn_scale = { uniform = [0.8, 1.2] } }
    [run]                             # how to run (does not change the cases)
    chunk = 8                         # cases per task
    batch_fleets = true               # vectorise LTI cases that share their nominal models
    predict = false                   # also record pmol select's predicted error per case
    guard = "refuse"                  # a shift the flyability guard refuses fails its case;
                                      # "warn": flown anyway, with the warning (pmol run --force)

Values, distributions and transforms: :mod:`pmol.studies`.

Cases are numbered ``case = ((g * Z) + z) * S + j`` for grid point ``g``, zip
position ``z`` and Monte Carlo sample ``j`` (``S = samples``). Case ``i`` draws
from ``numpy.random.SeedSequence(seed, spawn_key=(i,))`` (with ``paired``:
``spawn_key=(j,)``); its ``[truth] seed`` is the first word of that sequence's
state, unless the sweep sets ``truth.seed`` itself: the same case gives the same
result on any machine, in any order. Every case is built and validated by the
scenario parser before anything runs; an error names the case and the key.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError, PmolError
from pmol.scenario import Scenario, builtin_text, parse_scenario
from pmol.studies._overrides import (
    apply_overrides,
    base_value,
    check_value,
    column_name,
    is_transform,
    resolve,
    split_key,
)
from pmol.validate import read_toml, tomllib

MAX_CASES = 1_000_000
_TOP = {"name", "base", "seed", "paired", "set", "grid", "zip", "random", "run"}
_RUN = {"chunk", "batch_fleets", "predict", "flush_rows", "flush_seconds", "window", "guard"}


@dataclass(frozen=True)
class Case:
    """One case of a sweep.

    Attributes
    ----------
    index
        The case number.
    sample
        Its Monte Carlo sample (0 without ``[random]``).
    overrides
        Concrete dotted-key overrides, in the order they are applied.
    params
        The value of every swept column (``KEY`` or ``KEY:TRANSFORM``).
    seed
        Its ``[truth] seed``.
    """

    index: int
    sample: int
    overrides: dict[str, Any]
    params: dict[str, Any]
    seed: int


@dataclass(frozen=True)
class RunOptions:
    """The ``[run]`` table."""

    chunk: int | None = None
    batch_fleets: bool = True
    predict: bool = False
    flush_rows: int = 64
    flush_seconds: float = 10.0
    window: int = 2
    guard: str = "refuse"


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file (see the module doc)."""

    name: str
    base: dict[str, Any]
    base_file: str | None
    seed: int
    paired: bool
    set: dict[str, Any]
    grid: dict[str, list]
    zip: dict[str, list]
    random: dict[str, Any]
    samples: int
    run: RunOptions = field(default_factory=RunOptions)
    source_file: str | None = None

    @property
    def grid_points(self) -> int:
        return math.prod(len(v) for v in self.grid.values())

    @property
    def zip_length(self) -> int:
        return len(next(iter(self.zip.values()))) if self.zip else 1

    @property
    def n_cases(self) -> int:
        """Number of cases."""
        return self.grid_points * self.zip_length * self.samples

    @property
    def seed_is_swept(self) -> bool:
        return "truth.seed" in {**self.set, **self.grid, **self.zip, **self.random}

    def digest(self) -> str:
        """Hash of everything that defines the cases (not the ``[run]`` options)."""
        blob = json.dumps(
            {
                "base": self.base,
                "seed": self.seed,
                "paired": self.paired,
                "set": self.set,
                "grid": self.grid,
                "zip": self.zip,
                "random": self.random,
                "samples": self.samples,
            },
            sort_keys=True,
            default=str,
        )
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def columns(self) -> list[str]:
        """The swept columns, in order (set, grid, zip, random)."""
        cols = []
        for table in (self.grid, self.zip):
            for key, values in table.items():
                name = column_name(key, values[0])
                if name not in cols:
                    cols.append(name)
        for key, value in self.random.items():
            cols.append(column_name(key, value))
        return cols

    def column_values(self) -> dict[str, list]:
        """Every value a column can take (for its type), draws as their kind."""
        out: dict[str, list] = {}
        for table in (self.grid, self.zip):
            for key, values in table.items():
                for v in values:
                    col = column_name(key, v)
                    out.setdefault(col, []).append(_param(v))
        for key, value in self.random.items():
            out[column_name(key, value)] = _draw_kinds(value, base_value(self.base, key))
        return out

    # -- cases ---------------------------------------------------------------------------
    def _indices(self, i: int) -> tuple[int, int, int]:
        if not 0 <= i < self.n_cases:
            raise InputError("case", f"a case number below {self.n_cases}", i)
        j = i % self.samples
        rest = i // self.samples
        return rest // self.zip_length, rest % self.zip_length, j

    def case(self, i: int) -> Case:
        """Case ``i``: its concrete overrides, swept values and seed."""
        g, z, j = self._indices(i)
        ss = np.random.SeedSequence(self.seed, spawn_key=(j if self.paired else i,))
        rng = np.random.default_rng(ss)
        overrides: dict[str, Any] = dict(copy.deepcopy(self.set))
        params: dict[str, Any] = {}
        combo = _grid_point(self.grid, g)
        for key, v in combo.items():
            overrides[key] = copy.deepcopy(v)
            params[column_name(key, v)] = _param(v)
        for key, values in self.zip.items():
            v = values[z]
            overrides[key] = copy.deepcopy(v)
            params[column_name(key, v)] = _param(v)
        for key, spec in self.random.items():
            base = (
                base_value(apply_overrides(self.base, overrides), key)
                if is_transform(spec)
                else None
            )
            v = resolve(spec, rng, base)
            overrides[key] = v
            params[column_name(key, spec)] = _param(v)
        seed = int(ss.generate_state(1)[0])
        if self.seed_is_swept:
            seed = int(overrides["truth.seed"]) if "truth.seed" in overrides else seed
        else:
            overrides["truth.seed"] = seed
        return Case(i, j, overrides, params, seed)

    def cases(self, indices: list[int] | None = None) -> Iterator[Case]:
        """The cases, in order (or those of ``indices``)."""
        for i in range(self.n_cases) if indices is None else indices:
            yield self.case(i)

    def scenario_data(self, case: Case) -> dict[str, Any]:
        """The case's scenario as nested dicts (the base with its overrides)."""
        return apply_overrides(self.base, case.overrides)

    def scenario(self, case: Case) -> Scenario:
        """The case's validated scenario."""
        return build_scenario(self.base, self.base_file, case)

    def validate(self) -> int:
        """Build and parse every case (distinct override sets once); returns how many parsed.

        Raises the first error as one line naming the case and the key.
        """
        seen: set[bytes] = set()
        for case in self.cases():
            text = json.dumps(
                {k: v for k, v in case.overrides.items() if k != "truth.seed"},
                sort_keys=True,
                default=str,
            )
            sig = hashlib.blake2b(text.encode(), digest_size=16).digest()  # 16 bytes a case
            if sig in seen:
                continue
            seen.add(sig)
            self.scenario(case)
        return len(seen)


def build_scenario(base: Mapping[str, Any], base_file: str | None, case: Case) -> Scenario:
    """Apply a case's overrides to ``base`` and parse it; errors name the case and key."""
    try:
        data = apply_overrides(base, case.overrides)
        return parse_scenario(data, source_file=base_file)
    except InputError as exc:
        where = _blame(exc.where, case.overrides)
        raise InputError(
            f"sweep case {case.index} ({where}): {exc.where}", exc.expected, exc.found
        ) from None
    except PmolError as exc:
        where = _blame(str(exc).split(":", 1)[0], case.overrides)
        raise type(exc)(f"sweep case {case.index} ({where}): {exc}") from None


def _norm(where: str) -> str:
    return re.sub(r"\[(\d*)\]", lambda m: f".{m.group(1)}" if m.group(1) else "", where)


def _blame(where: str, overrides: Mapping[str, Any]) -> str:
    """The overrides a parser error points at (``key = value``), else all of them."""
    w = _norm(where.strip())
    hits = [k for k in overrides if k != "truth.seed" and (k.startswith(w) or w.startswith(k))]
    if not hits:
        head = w.split(".")[0]
        hits = [k for k in overrides if k.split(".")[0] == head and k != "truth.seed"]
    hits = hits or [k for k in overrides if k != "truth.seed"]
    return ", ".join(f"{json.dumps(k)} = {_short(overrides[k])}" for k in hits) or "no overrides"


def _short(v: Any) -> str:
    s = json.dumps(v, default=str)
    return s if len(s) <= 60 else s[:57] + "..."


def _param(v: Any) -> Any:
    """The column value of an override: a literal, or a transform's argument."""
    if is_transform(v):
        (arg,) = v.values()
        return arg
    return v


def _draw_kinds(spec: Any, base: Any) -> list:
    """Representative values of a random column (for its type)."""
    rng = np.random.default_rng(0)
    return [_param(resolve(spec, rng, base)) for _ in range(4)]


def _grid_point(grid: Mapping[str, list], g: int) -> dict[str, Any]:
    out = {}
    sizes = [len(v) for v in grid.values()]
    idx = []
    for n in reversed(sizes):
        idx.append(g % n)
        g //= n
    for (key, values), k in zip(grid.items(), reversed(idx), strict=True):
        out[key] = values[k]
    return out


def _axis_table(where: str, table: Any, *, zipped: bool) -> dict[str, list]:
    if not isinstance(table, Mapping):
        raise InputError(where, 'a table of "dotted.key" = [values]', table)
    out = {}
    for key, values in table.items():
        split_key(key)
        w = f'{where}."{key}"'
        if not isinstance(values, list) or not values:
            raise InputError(w, "a non-empty list of values", values)
        for v in values:
            check_value(w, v, random=False)
        out[str(key)] = values
    if zipped and out:
        lengths = {k: len(v) for k, v in out.items()}
        if len(set(lengths.values())) > 1:
            raise InputError(where, "lists of one length (they advance together)", lengths)
    return out


def _base(data: Mapping[str, Any], here: Path | None) -> tuple[dict[str, Any], str | None]:
    base = data.get("base")
    if base is None:
        raise InputError("base", 'a scenario file, "builtin:NAME" or a [base] table (missing)')
    if isinstance(base, Mapping):
        return copy.deepcopy(dict(base)), None
    if not isinstance(base, str):
        raise InputError("base", 'a scenario file, "builtin:NAME" or a [base] table', base)
    if base.startswith("builtin:"):
        name = base.split(":", 1)[1]
        return tomllib.loads(builtin_text(name)), f"<builtin:{name}>"
    path = Path(base)
    if not path.is_absolute() and here is not None:
        path = here / path
    if not path.is_file():
        raise InputError("base", "an existing scenario file", str(path))
    return read_toml(path), str(path)


def parse_sweep(data: Mapping[str, Any], source_file: str | None = None) -> SweepSpec:
    """Validate a sweep given as nested dicts (the parsed TOML); the cases are checked too."""
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise InputError("sweep", f"only the keys {sorted(_TOP)}", unknown)
    here = Path(source_file).parent if source_file else None
    base, base_file = _base(data, here)
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError("seed", "a whole number >= 0", seed)
    paired = data.get("paired", False)
    if not isinstance(paired, bool):
        raise InputError("paired", "true or false", paired)
    fixed = data.get("set", {})
    if not isinstance(fixed, Mapping):
        raise InputError("set", 'a table of "dotted.key" = value', fixed)
    for key, v in fixed.items():
        split_key(key)
        check_value(f'set."{key}"', v, random=False)
    grid = _axis_table("grid", data.get("grid", {}), zipped=False)
    zipped = _axis_table("zip", data.get("zip", {}), zipped=True)
    rnd = dict(data.get("random", {}))
    samples = rnd.pop("samples", 1 if not rnd else None)
    if samples is None:
        raise InputError("random.samples", "the number of Monte Carlo samples (missing)")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise InputError("random.samples", "a whole number >= 1", samples)
    for key, v in rnd.items():
        split_key(key)
        check_value(f'random."{key}"', v, random=True)
    keys = list(fixed) + list(grid) + list(zipped) + list(rnd)
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise InputError("sweep", "each key in one of set, grid, zip and random", dup)
    run = _run_options(data.get("run", {}))
    name = data.get("name", Path(source_file).stem if source_file else "sweep")
    spec = SweepSpec(
        name=str(name),
        base=base,
        base_file=base_file,
        seed=seed,
        paired=paired,
        set=dict(fixed),
        grid=grid,
        zip=zipped,
        random=rnd,
        samples=samples,
        run=run,
        source_file=source_file,
    )
    if spec.n_cases > MAX_CASES:
        raise InputError("sweep", f"at most {MAX_CASES} cases", spec.n_cases)
    return spec


def _run_options(table: Any) -> RunOptions:
    if not isinstance(table, Mapping):
        raise InputError("run", "a table", table)
    unknown = sorted(set(table) - _RUN)
    if unknown:
        raise InputError("run", f"only the keys {sorted(_RUN)}", unknown)
    out = {}
    for key in ("chunk", "flush_rows", "window"):
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"run.{key}", "a whole number >= 1", v)
            out[key] = v
    for key in ("batch_fleets", "predict"):
        if key in table:
            if not isinstance(table[key], bool):
                raise InputError(f"run.{key}", "true or false", table[key])
            out[key] = table[key]
    if "guard" in table:
        if table["guard"] not in ("refuse", "warn"):
            raise InputError("run.guard", "one of ['refuse', 'warn']", table["guard"])
        out["guard"] = table["guard"]
    if "flush_seconds" in table:
        v = table["flush_seconds"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            raise InputError("run.flush_seconds", "a positive number of seconds", v)
        out["flush_seconds"] = float(v)
    return RunOptions(**out)


def load_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep file (its base is resolved relative to it)."""
    return parse_sweep(read_toml(path), source_file=str(path))


def product_size(spec: SweepSpec) -> tuple[int, int, int]:
    """``(grid points, zip length, samples)``."""
    return spec.grid_points, spec.zip_length, spec.samples
