"""Writing a run's files: ``metrics.json``, ``series.csv``, the figures and ``report.html``.

Everything is written into a staging directory first and moved into place only
when every file is complete (:func:`pmol.io.staged_directory`): an error
half-way never leaves an output directory that looks complete.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pmol.io import staged_directory


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    return obj


def json_dumps(obj: Any) -> str:
    """JSON with numpy types converted and non-finite numbers as ``null``."""
    return json.dumps(_clean(obj), indent=2, allow_nan=False) + "\n"


def write_series_csv(columns: dict[str, np.ndarray], path: Path) -> None:
    """Write named columns as CSV (17 significant digits, no index)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")


def flight_records(result) -> dict[str, object]:
    """Every flight of a run as a :class:`pmol.io.Flight` (measured positions)."""
    from pmol.io import Flight

    sc = result.scenario
    out = {}
    for fl in [*result.sources, result.target, result.target_nolearn]:
        out[fl.label] = Flight.from_arrays(
            route=fl.route,
            pos=fl.measured,
            shift=fl.shift,
            dt=fl.dt,
            vehicle=fl.vehicle,
            scale=fl.scale,
            start=fl.start,
            origin=fl.origin,
            meta={"scenario": sc.name, "flight": fl.label},
        )
    return out


def write_run(
    result,
    out: str | Path,
    *,
    figures: bool = True,
    extra: dict | None = None,
    records: bool = False,
    fmt: str = "png",
    report: bool = True,
    overwrite: bool = False,
) -> Path:
    """Write ``metrics.json``, ``series.csv``, figures and ``report.html`` of ``result``.

    ``extra`` maps file names to text written beside them; ``records`` also
    writes every flight as a flight record, ``records/<flight>.csv``; ``fmt``
    is the figures' format (``"png"``, ``"svg"`` or ``"pdf"``; a PDF figure gets
    a PNG beside it for the report); ``report`` writes ``report.html``
    (:func:`pmol.reports.write_report`, built from the files alone).
    ``out`` is replaced whole; one that pmol did not write is refused unless
    ``overwrite``.
    """
    out = Path(out)
    with staged_directory(out, overwrite=overwrite) as stage:
        write_series_csv(result.series(), stage / "series.csv")
        if records:
            from pmol.io import write_record

            (stage / "records").mkdir()
            for name, rec in flight_records(result).items():
                write_record(rec, stage / "records" / f"{name}.csv")
        if figures:
            from pmol.reports._figures import run_figures, save_figures

            save_figures(run_figures(result), stage, fmt=fmt)
        for name, text in (extra or {}).items():
            (stage / name).write_text(text)
        for name, model in getattr(result, "identified", {}).items():
            (stage / f"identified_{name}.toml").write_text(model.to_toml(name))
        # metrics last: its presence marks a complete directory even inside the stage
        (stage / "metrics.json").write_text(json_dumps(result.metrics()))
        if report:
            from pmol.reports._pages import write_report

            write_report(stage)
    return out
