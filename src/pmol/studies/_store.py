"""The results of a sweep: a Parquet dataset that grows as cases finish.

``DIR/results/`` holds one Parquet file per flushed batch of rows
(``part-<time>-<first case>.parquet``), each written under a hidden temporary
name and renamed into place (:func:`pmol.io.atomic_path`): a sweep killed
at any moment leaves only complete files, which
``pandas.read_parquet(DIR / "results")`` reads as one table. ``DIR/sweep.json``
records which sweep the directory belongs to (the digest of its cases); a rerun
reads the ``case`` column of the dataset and runs only the cases not in it.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from pmol.errors import InputError, OptionalDependencyError
from pmol.io import atomic_path, atomic_write_text

# (name, type) of the columns every row has, besides the case's swept parameters
METRIC_COLUMNS: list[tuple[str, str]] = [
    ("status", "str"),
    ("error", "str"),
    ("rms_error_m", "float"),
    ("rms_error_transfer_m", "float"),
    ("rms_error_without_learning_m", "float"),
    ("rms_ratio", "float"),
    ("rms_error_from_t1_m", "float"),
    ("max_error_m", "float"),
    ("max_abs_shift_m", "float"),
    ("saturated_samples", "int"),
    ("convergence_value", "float"),
    ("convergence_holds", "bool"),
    ("trials", "int"),
    ("trials_final_rms_m", "float"),
    ("inverse", "str"),
    ("guard_ok", "bool"),
    ("chatter_rms_m", "float"),
    ("n_warnings", "int"),
    ("warnings", "str"),
    ("predicted_error_m", "float"),
    ("run_time_s", "float"),
    ("worker", "str"),
    ("batched", "bool"),
]


def _pa():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover
        raise OptionalDependencyError("pyarrow", "sweep", "a sweep's results dataset") from None
    return pa, pq


def column_type(values: Sequence[Any]) -> str:
    """``"int"``, ``"float"``, ``"bool"`` or ``"str"`` (JSON text) for a column's values."""
    if values and all(isinstance(v, bool) for v in values):
        return "bool"
    if values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if values and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    return "str"


def convert_value(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "str":
        return value if isinstance(value, str) else json.dumps(value, default=str)
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    return bool(value)


class ResultStore:
    """The dataset of one sweep in ``out``.

    Parameters
    ----------
    out
        The sweep's output directory.
    digest
        The sweep's digest (:meth:`pmol.studies.SweepSpec.digest`).
    columns
        ``(name, kind)`` of every column, in order (kinds as :func:`column_type`).
    """

    def __init__(self, out: str | Path, digest: str, columns: Sequence[tuple[str, str]]) -> None:
        self.out = Path(out)
        self.results = self.out / "results"
        self.digest = digest
        self.columns = list(columns)
        pa, _ = _pa()
        types = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}
        self.schema = pa.schema([(n, types[k]) for n, k in self.columns])

    def open(self, meta: Mapping[str, Any], texts: Mapping[str, str] | None = None) -> None:
        """Create ``out`` or check that it holds this sweep; write ``sweep.json`` and ``texts``."""
        info = self.out / "sweep.json"
        if info.is_file():
            old = json.loads(info.read_text())
            if old.get("digest") != self.digest:
                raise InputError(
                    "--out",
                    f"a new directory or one holding this sweep (digest {self.digest})",
                    f"{self.out} holds sweep {old.get('name')!r} (digest {old.get('digest')})",
                )
        elif self.results.is_dir() and any(self.results.glob("*.parquet")):
            raise InputError(
                "--out", "a directory of one sweep (sweep.json is missing)", str(self.out)
            )
        self.results.mkdir(parents=True, exist_ok=True)
        for stale in self.results.glob(".*.tmp"):  # a write interrupted by a kill
            stale.unlink()
        atomic_write_text(info, json.dumps({**meta, "digest": self.digest}, indent=2) + "\n")
        for name, text in (texts or {}).items():
            atomic_write_text(self.out / name, text)

    def parts(self) -> list[Path]:
        """The complete part files, in name order."""
        return sorted(self.results.glob("part-*.parquet"))

    def finished(self) -> set[int]:
        """Cases already in the dataset (ok or failed)."""
        _, pq = _pa()
        done: set[int] = set()
        for p in self.parts():
            done.update(int(c) for c in pq.read_table(p, columns=["case"]).column(0).to_pylist())
        return done

    def append(self, rows: Sequence[Mapping[str, Any]]) -> Path | None:
        """Write ``rows`` as one new part file (atomically); returns its path."""
        if not rows:
            return None
        pa, pq = _pa()
        data = {n: [convert_value(r.get(n), k) for r in rows] for n, k in self.columns}
        table = pa.table(data, schema=self.schema)
        first = min(int(r["case"]) for r in rows)
        path = self.results / f"part-{time.time_ns():020d}-{first:09d}.parquet"
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                pq.write_table(table, fh)
                fh.flush()
                os.fsync(fh.fileno())
        return path

    def read(self):
        """The whole dataset as a :class:`pandas.DataFrame`, sorted by case."""
        try:
            import pandas as pd
        except ImportError:  # pragma: no cover
            raise OptionalDependencyError("pandas", "sweep", "reading a sweep's results") from None
        if not self.parts():
            return pd.DataFrame({n: [] for n, _ in self.columns})
        df = pd.read_parquet(self.results)
        return df.sort_values("case").reset_index(drop=True)


def finite_or_none(v: Any) -> Any:
    """``None`` for NaN/inf floats (Parquet nulls), else ``v``."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v
