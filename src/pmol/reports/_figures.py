"""Figures of a run: 3-D routes, errors and shifts over time, frequency responses, convergence.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot's
global state (safe in scripts, tests and servers); :func:`save_figures` writes
them as PNG, SVG or PDF. The figures themselves live in
:mod:`pmol.reports`, :mod:`pmol.reports` and
:mod:`pmol.reports`.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from matplotlib.figure import Figure

from pmol.errors import InputError
from pmol.reports._fig_freq import bode_figure, convergence_figure
from pmol.reports._fig_routes import routes_figure
from pmol.reports._fig_time import timeseries_figure, trials_figure

#: Figure file formats: PNG (raster, embedded in reports), SVG and PDF (vector, for papers).
FORMATS = ("png", "svg", "pdf")


def run_bode_figure(result) -> Figure:
    """:func:`bode_figure` of a run: its vehicles, the target's filters, identified data."""
    sc = result.scenario
    roles = {spec.vehicle: "source" for spec in sc.sources}
    roles[sc.target] = "target"
    used = {spec.vehicle for spec in sc.sources} | {sc.target}
    models = [m for name, m in sc.vehicles.items() if name in used]
    models.sort(key=lambda m: roles.get(m.name) != "target")
    return bode_figure(
        models,
        result.learned.filters,
        roles=roles,
        identified=result.identified,
        preview=result.learned.preview,
        post=getattr((getattr(result, "robust", None) or {}).get("target"), "post", None),
    )


def run_figures(result) -> dict[str, Figure]:
    """All figures of a run, keyed by file stem."""
    figs = {
        "routes": routes_figure(result),
        "timeseries": timeseries_figure(result),
        "bode": run_bode_figure(result),
        "convergence": convergence_figure(result.convergence),
    }
    if getattr(result, "trials", None) is not None:
        figs["trials"] = trials_figure(result)
        if getattr(result.trials, "constraints", None) is not None:
            from pmol.reports._fig_trials import trial_constraints_figure

            figs["trial_constraints"] = trial_constraints_figure(result.trials)
    return figs


def _check_format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise InputError("--format", f"one of {list(FORMATS)}", fmt)
    return fmt


def save_figure(fig: Figure, path: str | Path, dpi: int = 130) -> list[Path]:
    """Write ``fig`` to ``path`` (format from the suffix); a PDF also gets a PNG beside it.

    The PNG is what the HTML report embeds (a browser cannot show a PDF inline).
    """
    path = Path(path)
    fmt = _check_format(path.suffix.lstrip(".").lower())
    fig.savefig(path, dpi=dpi, format=fmt, metadata=_metadata(fmt))
    out = [path]
    if fmt == "pdf":
        png = path.with_suffix(".png")
        fig.savefig(png, dpi=dpi, format="png")
        out.append(png)
    return out


def _metadata(fmt: str) -> dict | None:
    # reproducible vector files: no creation date in them
    if fmt == "svg":
        return {"Date": None}
    if fmt == "pdf":
        return {"CreationDate": None}
    return None


def save_figures(
    figures: Mapping[str, Figure], directory: str | Path, dpi: int = 130, fmt: str = "png"
) -> list[Path]:
    """Write each figure as ``directory/<name>.<fmt>``; returns the paths written."""
    _check_format(fmt)
    out = []
    for name, fig in figures.items():
        out += save_figure(fig, Path(directory) / f"{name}.{fmt}", dpi=dpi)
    return out
