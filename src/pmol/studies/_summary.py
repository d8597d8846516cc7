"""A sweep's summary: ``summary.md`` and figures, from its results dataset.

* the metric against each swept parameter: median and 10-90 % band per value (a
  Monte Carlo axis is cut into ten bins of equal counts), with the rank
  correlation (Spearman) of parameter and metric;
* distributions of the metric and of every Monte Carlo draw;
* the worst cases with their parameters; failures grouped by their error;
* with predictions (``[run] predict = true``), the rank correlation between
  the predicted and the flown error (:mod:`pmol.studies`).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.io import atomic_path, atomic_write_text
from pmol.results import StaticResult

METRICS = {
    "rms_ratio": "RMS error with / without learning",
    "rms_error_m": "RMS error with learning (m)",
    "max_error_m": "max error with learning (m)",
    "max_abs_shift_m": "max |shift| (m)",
    "convergence_value": "convergence quantity",
}


@dataclass
class SweepSummary(StaticResult):
    """The numbers of ``summary.md``; ``figures`` are file names in the output directory
    (:class:`pmol.Result`: ``ok`` when no case failed; ``cases_ok`` counts the others)."""

    name: str
    metric: str
    cases: int
    cases_ok: int
    failed: int
    quantiles: dict[str, float]
    per_parameter: dict[str, list[dict[str, Any]]]
    spearman: dict[str, tuple[float, float]]
    worst: list[dict[str, Any]]
    failures: list[tuple[str, int]]
    prediction: dict[str, Any] | None = None
    figures: list[str] = field(default_factory=list)
    guard_refuses: int = 0

    @property
    def warnings(self) -> tuple[str, ...]:
        """The failures, each with its count."""
        return tuple(f"{n} case(s) failed: {why}" for why, n in self.failures)

    @property
    def ok(self) -> bool:
        """True when every case ran."""
        return self.failed == 0

    @property
    def message(self) -> str:
        """One line: the cases and the metric's median."""
        med = self.quantiles.get("p50")
        at = "" if med is None else f", median {self.metric} {med:.4g}"
        return f"sweep {self.name!r}: {self.cases_ok} of {self.cases} case(s) ok{at}"

    def _columns(self) -> dict:
        return {"quantile": list(self.quantiles), self.metric: list(self.quantiles.values())}


def _numeric(s) -> bool:
    import pandas as pd

    return bool(pd.api.types.is_numeric_dtype(s)) and not pd.api.types.is_bool_dtype(s)


def _spearman(x, y) -> tuple[float, float]:
    from scipy import stats

    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
        return float("nan"), float("nan")
    r = stats.spearmanr(x[ok], y[ok])
    return float(r.statistic), float(r.pvalue)


def _bands(
    df, col: str, metric: str, random: bool, order: Sequence[Any] | None = None
) -> list[dict[str, Any]]:
    x = df[col]
    if random and _numeric(x) and x.nunique() > 10:
        edges = np.unique(np.quantile(x, np.linspace(0, 1, 11)))
        bins = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
        keys = [(0.5 * (edges[b] + edges[b + 1]), b) for b in range(len(edges) - 1)]
        groups = [(k, df[metric][bins == b]) for k, b in keys]
    else:
        groups = [(v, g[metric]) for v, g in df.groupby(col, sort=True)]
        if order is not None:  # the sweep file's order (e.g. leads 1, 5, 20, "all")
            rank = {v: i for i, v in enumerate(order)}
            groups.sort(key=lambda vg: rank.get(vg[0], len(rank)))
    out = []
    for v, m in groups:
        m = m.to_numpy(dtype=float)
        m = m[np.isfinite(m)]
        if m.size == 0:
            continue
        out.append(
            {
                "value": v.item() if hasattr(v, "item") else v,
                "n": int(m.size),
                "p10": float(np.quantile(m, 0.1)),
                "median": float(np.median(m)),
                "p90": float(np.quantile(m, 0.9)),
            }
        )
    return out


def summarize(
    df,
    *,
    name: str,
    params: Sequence[str],
    random: Sequence[str],
    metric: str = "rms_ratio",
    orders: Mapping[str, Sequence[Any]] | None = None,
) -> SweepSummary:
    """The summary of a results frame (see the module doc).

    ``orders`` gives the order of a column's values in the tables (else sorted).
    """
    ok = df[df["status"] == "ok"]
    bad = df[df["status"] != "ok"]
    m = ok[metric].to_numpy(dtype=float) if len(ok) else np.zeros(0)
    m = m[np.isfinite(m)]
    qs = {}
    if m.size:
        qs = {f"p{int(100 * p)}": float(np.quantile(m, p)) for p in (0.1, 0.5, 0.9)}
        qs["max"] = float(m.max())
    per, rho = {}, {}
    for col in params:
        order = (orders or {}).get(col)
        per[col] = _bands(ok, col, metric, col in random, order) if len(ok) else []
        if len(ok) and _numeric(ok[col]):
            rho[col] = _spearman(ok[col].to_numpy(float), ok[metric].to_numpy(float))
    worst = []
    if len(ok):
        top = ok.sort_values(metric, ascending=False).head(5)
        for _, r in top.iterrows():
            worst.append(
                {"case": int(r["case"]), metric: float(r[metric])} | {p: r[p] for p in params}
            )
    failures = []
    if len(bad):
        counts = bad["error"].fillna("").str.slice(0, 160).value_counts()
        failures = [(str(k), int(v)) for k, v in counts.head(5).items()]
    pred = None
    if "predicted_error_m" in ok and ok["predicted_error_m"].notna().sum() >= 3:
        x = ok["predicted_error_m"].to_numpy(float)
        y = ok["rms_error_m"].to_numpy(float)
        r, p = _spearman(x, y)
        pred = {"spearman": r, "pvalue": p, "n": int(np.isfinite(x).sum())}
        cand = next((c for c in params if c.endswith(".vehicle")), None)
        if cand is not None:
            g = ok.groupby(cand).agg(
                predicted=("predicted_error_m", "median"), flown=("rms_error_m", "median")
            )
            g = g.sort_values("predicted")
            pred["by"] = cand
            pred["ranking"] = [
                {"candidate": str(k), "predicted_m": float(v.predicted), "flown_m": float(v.flown)}
                for k, v in g.iterrows()
            ]
            pred["spearman_candidates"] = _spearman(
                g["predicted"].to_numpy(float), g["flown"].to_numpy(float)
            )[0]
    refuses = 0
    if "guard_ok" in ok and len(ok):
        refuses = int((ok["guard_ok"] == False).sum())  # noqa: E712 (a nullable column)
    return SweepSummary(
        name,
        metric,
        len(df),
        len(ok),
        len(bad),
        qs,
        per,
        rho,
        worst,
        failures,
        pred,
        guard_refuses=refuses,
    )


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (np.floating, np.integer)):
        return _fmt(v.item())
    return str(v)


def markdown(s: SweepSummary, extra: Sequence[str] = ()) -> str:
    """The text of ``summary.md``."""
    label = METRICS.get(s.metric, s.metric)
    lines = [f"# Sweep {s.name!r}", ""]
    lines.append(f"{s.cases} cases: {s.cases_ok} ok, {s.failed} failed.")
    if s.guard_refuses:
        lines.append(
            f"{s.guard_refuses} of the cases flown have a shift the flyability guard refuses "
            '(flown because [run] guard = "warn").'
        )
    lines += list(extra)
    if s.quantiles:
        q = s.quantiles
        lines += [
            "",
            f"**{label}** over the cases that ran: 10 % {q['p10']:.4g}, median {q['p50']:.4g}, "
            f"90 % {q['p90']:.4g}, max {q['max']:.4g}.",
        ]
    for col, rows in s.per_parameter.items():
        lines += ["", f"## {col}", ""]
        if col in s.spearman:
            r, p = s.spearman[col]
            lines.append(f"Spearman rank correlation with {s.metric}: {r:.3f} (p = {p:.2g}).")
            lines.append("")
        lines += [f"| {col} | cases | 10 % | median | 90 % |", "|---|---|---|---|---|"]
        for r in rows:
            lines.append(
                f"| {_fmt(r['value'])} | {r['n']} | {r['p10']:.4g} | {r['median']:.4g} | "
                f"{r['p90']:.4g} |"
            )
    if s.prediction is not None:
        p = s.prediction
        lines += [
            "",
            "## Predicted against flown",
            "",
            f"Spearman rank correlation of the predicted error (`pmol select`, nominal models, "
            f"before flying) with the flown RMS error: {p['spearman']:.3f} "
            f"(p = {p['pvalue']:.2g}, {p['n']} cases).",
        ]
        if "ranking" in p:
            lines += [
                "",
                f"By {p['by']} (medians; rank correlation {p['spearman_candidates']:.3f}):",
                "",
                "| candidate | predicted (m) | flown (m) |",
                "|---|---|---|",
            ]
            lines += [
                f"| {r['candidate']} | {r['predicted_m']:.4g} | {r['flown_m']:.4g} |"
                for r in p["ranking"]
            ]
    if s.worst:
        cols = [k for k in s.worst[0] if k != "case"]
        lines += ["", "## Worst cases", "", "| case | " + " | ".join(cols) + " |"]
        lines.append("|---" * (len(cols) + 1) + "|")
        for w in s.worst:
            lines.append(f"| {w['case']} | " + " | ".join(_fmt(w[c]) for c in cols) + " |")
    if s.failures:
        lines += ["", "## Failures", ""]
        lines += [f"- {n} x `{e}`" for e, n in s.failures]
    if s.figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{f}]({f})" for f in s.figures]
    return "\n".join(lines) + "\n"


def _style(ax) -> None:
    ax.grid(True, color="0.9", lw=0.6)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)


def parameters_figure(s: SweepSummary):
    """The metric against each swept parameter: median and 10-90 % band."""
    from matplotlib.figure import Figure

    cols = [c for c, rows in s.per_parameter.items() if rows]
    n = max(len(cols), 1)
    ncol = min(n, 3)
    nrow = -(-n // ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.3 * nrow), constrained_layout=True)
    for i, col in enumerate(cols):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        rows = s.per_parameter[col]
        vals = [r["value"] for r in rows]
        numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
        x = np.asarray(vals, float) if numeric else np.arange(len(vals))
        med = [r["median"] for r in rows]
        ax.fill_between(
            x,
            [r["p10"] for r in rows],
            [r["p90"] for r in rows],
            color="#1f5fbf",
            alpha=0.2,
            lw=0,
            label="10-90 %",
        )
        ax.plot(x, med, "o-", color="#1f5fbf", ms=4, label="median")
        if not numeric:
            ax.set_xticks(x, [str(v)[:14] for v in vals], rotation=20, fontsize=8)
        ax.set_xlabel(col, fontsize=9)
        ax.set_ylabel(METRICS.get(s.metric, s.metric), fontsize=9)
        if (
            min(med) > 0
            and max(r["p90"] for r in rows) / max(min(r["p10"] for r in rows), 1e-300) > 30
        ):
            ax.set_yscale("log")
        _style(ax)
        if i == 0:
            ax.legend(fontsize=8, frameon=False)
    fig.suptitle(f"sweep {s.name!r}: {s.cases_ok} cases", fontsize=10)
    return fig


def distributions_figure(df, s: SweepSummary, random: Sequence[str]):
    """Histograms of the metric and of every Monte Carlo draw."""
    from matplotlib.figure import Figure

    ok = df[df["status"] == "ok"]
    cols = [s.metric] + [c for c in random if _numeric(ok[c])]
    ncol = min(len(cols), 3)
    nrow = -(-len(cols) // ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.0 * nrow), constrained_layout=True)
    for i, c in enumerate(cols):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        v = ok[c].to_numpy(float)
        v = v[np.isfinite(v)]
        log = c == s.metric and v.size and v.min() > 0 and v.max() / v.min() > 100
        bins = np.geomspace(v.min(), v.max(), 30) if log else 30
        ax.hist(v, bins=bins, color="#2e933c" if c != s.metric else "#1f5fbf", alpha=0.8)
        if log:
            ax.set_xscale("log")
        ax.set_xlabel(METRICS.get(c, c), fontsize=9)
        ax.set_ylabel("cases", fontsize=9)
        _style(ax)
    return fig


def interaction_figure(df, s: SweepSummary, grid: Sequence[str], orders: Mapping[str, Sequence]):
    """The metric against the first swept parameter, one line per value of the second,
    one panel per value of the third (medians and 10-90 % bands)."""
    from matplotlib.figure import Figure

    ok = df[df["status"] == "ok"]
    x, hue = grid[0], grid[1]
    panel = grid[2] if len(grid) > 2 else None

    def values(col):
        got = list(dict.fromkeys(ok[col]))
        order = list(orders.get(col, []))
        return sorted(got, key=lambda v: order.index(v) if v in order else len(order) + 0)

    panels = values(panel) if panel else [None]
    ncol = min(len(panels), 3)
    nrow = -(-len(panels) // ncol)
    fig = Figure(figsize=(4.4 * ncol, 3.4 * nrow), constrained_layout=True)
    xs = values(x)
    colors = ["#1f5fbf", "#2e933c", "#d1495b", "#8c5fbf", "#e08a00", "#00a0a0"]
    for i, pv in enumerate(panels):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        sub = ok if panel is None else ok[ok[panel] == pv]
        for j, hv in enumerate(values(hue)):
            g = sub[sub[hue] == hv]
            med, lo, hi, refused = [], [], [], []
            for xv in xs:
                sel = g[x] == xv
                m = g.loc[sel, s.metric].to_numpy(float)
                m = m[np.isfinite(m)]
                med.append(np.median(m) if m.size else np.nan)
                lo.append(np.quantile(m, 0.1) if m.size else np.nan)
                hi.append(np.quantile(m, 0.9) if m.size else np.nan)
                ok_guard = g.loc[sel, "guard_ok"] if "guard_ok" in g else None
                refused.append(ok_guard is not None and (ok_guard == False).mean() > 0.5)  # noqa: E712
            c = colors[j % len(colors)]
            pos = np.arange(len(xs))
            ax.fill_between(pos, lo, hi, color=c, alpha=0.12, lw=0)
            ax.plot(pos, med, "-", color=c, lw=1.2, label=f"{hue} = {_fmt(hv)}")
            r = np.asarray(refused, dtype=bool)
            ax.plot(pos[~r], np.asarray(med)[~r], "o", color=c, ms=4)
            if r.any():
                ax.plot(pos[r], np.asarray(med)[r], "x", color=c, ms=7, mew=1.6)
        ax.set_xticks(np.arange(len(xs)), [_fmt(v) for v in xs], fontsize=8)
        ax.set_xlabel(x, fontsize=9)
        ax.set_ylabel(METRICS.get(s.metric, s.metric), fontsize=9)
        if panel is not None:
            ax.set_title(f"{panel} = {_fmt(pv)}", fontsize=9)
        _style(ax)
        if i == 0:
            ax.legend(fontsize=7, frameon=False)
    title = f"sweep {s.name!r}: medians and 10-90 % bands"
    if "guard_ok" in ok and (ok["guard_ok"] == False).any():  # noqa: E712
        title += "; x: the flyability guard refuses most of these shifts"
    fig.suptitle(title, fontsize=10)
    return fig


def prediction_figure(df, s: SweepSummary):
    """Predicted against flown error, one colour per candidate."""
    from matplotlib.figure import Figure

    ok = df[(df["status"] == "ok") & df["predicted_error_m"].notna()]
    fig = Figure(figsize=(5.2, 4.4), constrained_layout=True)
    ax = fig.add_subplot(1, 1, 1)
    by = s.prediction.get("by")
    groups = ok.groupby(by) if by else [("cases", ok)]
    for k, g in groups:
        ax.scatter(g["predicted_error_m"], g["rms_error_m"], s=12, alpha=0.7, label=str(k))
    ax.set_xscale("log")
    ax.set_yscale("log")
    lo = np.nanmin(ok[["predicted_error_m", "rms_error_m"]].to_numpy(float))
    hi = np.nanmax(ok[["predicted_error_m", "rms_error_m"]].to_numpy(float))
    ax.plot([lo, hi], [lo, hi], color="0.6", lw=0.8, ls="--")
    ax.set_xlabel("predicted RMS error before flying (m)")
    ax.set_ylabel("flown RMS error (m)")
    ax.set_title(f"Spearman {s.prediction['spearman']:.2f}", fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    _style(ax)
    return fig


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")


def write_summary(
    df,
    out: str | Path,
    *,
    name: str,
    params: Sequence[str],
    random: Sequence[str],
    metric: str = "rms_ratio",
    orders: Mapping[str, Sequence[Any]] | None = None,
    figures: bool = True,
    extra: Sequence[str] = (),
) -> SweepSummary:
    """Write ``summary.md``, ``summary.json`` and the figures into ``out``."""
    out = Path(out)
    s = summarize(df, name=name, params=params, random=random, metric=metric, orders=orders)
    if figures and s.cases_ok:
        _save(parameters_figure(s), out / "parameters.png")
        _save(distributions_figure(df, s, random), out / "distributions.png")
        s.figures += ["parameters.png", "distributions.png"]
        grid = [c for c in params if c not in random]
        if len(grid) >= 2:
            _save(interaction_figure(df, s, grid, orders or {}), out / "interaction.png")
            s.figures.append("interaction.png")
        if s.prediction is not None:
            _save(prediction_figure(df, s), out / "prediction.png")
            s.figures.append("prediction.png")
    atomic_write_text(out / "summary.md", markdown(s, extra))
    blob = {k: v for k, v in s.__dict__.items()}
    atomic_write_text(out / "summary.json", json.dumps(blob, indent=2, default=_json) + "\n")
    return s


def _json(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer, np.bool_)):
        return v.item()
    return str(v)
