"""Result objects of a scenario run: flights with named channels, metrics, series."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pmol.io import Flight
from pmol.results import frame
from pmol.signals import max_error, rms_error
from pmol.transfer import ConvergenceReport, LearnedShift
from pmol.validate import AXES

if TYPE_CHECKING:  # for the annotations only: nothing is imported at run time
    from pmol.identification import IdentifiedModel
    from pmol.ilc import TrialsResult
    from pmol.limits import ConstrainedShift
    from pmol.scenario._spec import Scenario
    from pmol.transfer import FusionReport


def _columns(fl: Flight, prefix: str, *, shift: bool = True) -> dict[str, NDArray]:
    """A flight's columns ``{prefix}_ref_x`` ... of the series table (``ref``: its route)."""
    out = {}
    groups = [("ref", fl.route), ("pos", fl.pos)]
    if shift:
        groups.append(("shift", fl.shift))
    for key, arr in groups:
        for i, ax in enumerate(AXES):
            out[f"{prefix}_{key}_{ax}"] = arr[:, i]
    return out


@dataclass
class RunResult:
    """Everything a scenario run produced.

    Use :meth:`metrics` for the numbers, :meth:`series` / :meth:`to_frame` for
    the time series and :mod:`pmol.reports` for figures, files and the HTML
    report (:func:`pmol.reports.write_run`).

    Attributes
    ----------
    scenario
        The scenario as flown (identified vehicles filled in).
    target, target_nolearn
        The target's flight with its shift (the last ILC trial when trials ran)
        and without.
    sources
        The sources' flights, in order.
    learned
        The target's learned shift and the filters used.
    relay
        Source index -> the shift it learned from earlier sources.
    convergence
        The seed's convergence quantity on the filters used.
    warnings
        Everything the run had to do or found, in plain words.
    weights
        The weights used (``"auto"`` ones resolved).
    fusion
        How ``"auto"`` weights were chosen, if any.
    identified
        Vehicle -> its identification, for vehicles identified during the run.
    trials
        The ILC trials, if ``[iterations]`` asked for them.
    constrained
        The limits QP's result, with speed or acceleration limits.
    robust
        The robust filter used and why (``robust_filter = "auto"`` chooses it).
    guard
        The flyability guard's verdict on the target's shift.
    """

    scenario: Scenario
    target: Flight
    target_nolearn: Flight
    sources: list[Flight]
    learned: LearnedShift
    relay: dict[int, LearnedShift]
    convergence: ConvergenceReport
    warnings: tuple[str, ...] = ()
    weights: list[float] = field(default_factory=list)
    fusion: FusionReport | None = None
    identified: dict[str, IdentifiedModel] = field(default_factory=dict)
    trials: TrialsResult | None = None
    constrained: ConstrainedShift | None = None
    robust: dict[str, Any] = field(default_factory=dict)
    guard: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.warnings = tuple(self.warnings)

    @property
    def dt(self) -> float:
        """The scenario's sample period (s)."""
        return self.scenario.dt

    @property
    def ok(self) -> bool:
        """True when learning lowered the target's RMS error and every learned shift passed
        the flyability guard (a shift flown with ``guard="warn"`` past it is not ok)."""
        return bool(self.improvement < 1.0) and all(g.ok for g in self.guard.values())

    @property
    def message(self) -> str:
        """One line: the target's RMS error with and without learning."""
        e1, e0 = rms_error(self.target.error), rms_error(self.target_nolearn.error)
        text = (
            f"scenario {self.scenario.name!r}: target RMS error {e1:.4g} m with learning, "
            f"{e0:.4g} m without ({100 * self.improvement:.3g} %)"
        )
        refused = [name for name, g in self.guard.items() if not g.ok]
        if refused:
            text += f"; flown past the flyability guard: {', '.join(refused)}"
        return text

    def plot(self):
        """The target's flight with learning against without (:meth:`pmol.Flight.plot`);
        :mod:`pmol.reports` draws the run's report figures."""
        return self.target.plot(compare=self.target_nolearn, title=self.message)

    @property
    def improvement(self) -> float:
        """RMS error with learning over RMS error without (lower is better)."""
        base = rms_error(self.target_nolearn.error)
        return rms_error(self.target.error) / base if base > 0 else float("nan")

    def metrics(self) -> dict[str, Any]:
        """The content of ``metrics.json``."""
        sc = self.scenario
        filters = self.learned.filters
        return {
            "scenario": sc.name,
            "dt": sc.dt,
            "samples": int(self.target.n_samples),
            "law": sc.learning.law,
            "robust_filter": (
                self.robust["target"].to_dict()
                if "target" in self.robust
                else {"kind": sc.learning.robust_filter, "cutoff_hz": sc.learning.cutoff_hz}
            ),
            "guard": {name: a.to_dict() for name, a in self.guard.items()},
            "target": {
                "vehicle": self.target.vehicle,
                "rms_error_m": rms_error(self.target.error),
                "max_error_m": max_error(self.target.error),
                "rms_error_without_learning_m": rms_error(self.target_nolearn.error),
                "rms_error_from_t1_m": rms_error(self.target.error, 1),
                "max_error_without_learning_m": max_error(self.target_nolearn.error),
                "rms_ratio": self.improvement,
                "max_abs_shift_m": float(np.max(np.abs(self.target.shift))),
                "saturated_samples": self.learned.saturated_samples,
                "preview": self.learned.preview,
            },
            "sources": [
                {
                    "index": spec.index,
                    "vehicle": spec.vehicle,
                    "scale": spec.scale.tolist(),
                    "start": spec.start.tolist(),
                    "lead": "all" if spec.lead is None else spec.lead,
                    "weight": self.weights[spec.index] if self.weights else spec.weight,
                    "weight_auto": spec.weight is None,
                    "learns_from": list(spec.learns_from),
                    **self._preview_of(f"source{spec.index}"),
                    "rms_error_m": rms_error(fl.error),
                    "max_error_m": max_error(fl.error),
                    "max_abs_shift_m": float(np.max(np.abs(fl.shift))),
                }
                for spec, fl in zip(sc.sources, self.sources, strict=True)
            ],
            "convergence": self.convergence.to_dict(),
            "trials": self._trials(),
            "limits": self._limits(),
            "fusion": None if self.fusion is None else self.fusion.to_dict(),
            "identified": {
                name: {
                    "fit_percent": m.fit,
                    "poles": {k: [[p.real, p.imag] for p in v] for k, v in m.poles.items()},
                    "trusted_band_hz": m.band_hz,
                    "warnings": list(getattr(m, "warnings", [])),
                    "model_file": f"identified_{name}.toml",
                }
                for name, m in self.identified.items()
            },
            "inverse": sorted({f.inverse.method for f in filters}),
            "filters": [f.describe() for f in filters],
            "warnings": list(self.warnings),
        }

    def _limits(self) -> dict[str, Any] | None:
        lim = self.scenario.limits
        if lim.max_shift is None and not lim.constrains_setpoint and not lim.bounds_outputs:
            return None
        vec = lambda v: None if v is None else [float(x) for x in v]  # noqa: E731
        out: dict[str, Any] = {
            "max_shift_m": lim.max_shift,
            "max_speed_m_s": lim.max_speed,
            "max_accel_m_s2": lim.max_accel,
            "geofence_min_m": vec(lim.geofence_min),
            "geofence_max_m": vec(lim.geofence_max),
            "max_overshoot_m": vec(lim.max_overshoot),
            "method": "qp" if self.constrained is not None else "saturation",
            "saturated_samples": self.learned.saturated_samples,
        }
        c = self.constrained
        if c is not None:
            out["activity"] = [dict(a.__dict__) for a in c.activity]
            # the output bounds on the transfer's predicted flight (nominal model, absolute m)
            out["output_activity"] = [
                {**a.__dict__, "excess_after_m": a.excess_after} for a in c.outputs
            ]
            out["solver"] = dict(c.solver.__dict__)
            out["cost_unconstrained_m2"] = c.cost_unconstrained
            out["cost_constrained_m2"] = c.cost_constrained
        return out

    def _trials(self) -> dict[str, Any] | None:
        tr = self.trials
        if tr is None:
            return None
        conv = tr.convergence.to_dict() if tr.convergence is not None else None
        return {
            "law": self.scenario.iterations.law,
            "start": self.scenario.iterations.start,
            "rms_error_m": [float(v) for v in tr.rms],
            "rms_ratio": [float(v) / rms_error(self.target_nolearn.error) for v in tr.rms],
            "convergence": conv,
            "constraints": None if tr.constraints is None else tr.constraints.summary(tr.trials),
        }

    def _preview_of(self, name: str) -> dict[str, Any]:
        for p in self.learned.preview:
            if p["source"] == name:
                return {
                    "preview_needed": p["preview_needed"],
                    "preview_available": p["preview_available"],
                }
        return {"preview_needed": None, "preview_available": None}

    def series(self) -> dict[str, NDArray]:
        """The columns of ``series.csv``, in order (absolute coordinates, m).

        With ILC trials the ``target_*`` columns are the last trial and
        ``target_trial{j}_pos_*`` / ``target_trial{j}_shift_*`` hold every trial
        (trial 0: the transfer flight, or the zero shift with ``start = "zero"``).
        """
        cols: dict[str, NDArray] = {"t": self.target.t}
        cols.update(_columns(self.target, "target", shift=False))
        for i, ax in enumerate(AXES):
            cols[f"target_pos_nolearn_{ax}"] = self.target_nolearn.pos[:, i]
        for i, ax in enumerate(AXES):
            cols[f"target_shift_{ax}"] = self.target.shift[:, i]
        for k, fl in enumerate(self.sources):
            cols.update(_columns(fl, f"source{k}"))
        if self.trials is not None:
            for j in range(len(self.trials.rms)):
                pos = self.target.route - self.trials.errors[j]
                for i, ax in enumerate(AXES):
                    cols[f"target_trial{j}_pos_{ax}"] = pos[:, i]
                for i, ax in enumerate(AXES):
                    cols[f"target_trial{j}_shift_{ax}"] = self.trials.shifts[j][:, i]
        return cols

    def to_frame(self):
        """The series as a :class:`pandas.DataFrame` (needs pandas)."""
        return frame(self.series(), what="RunResult.to_frame")

    def summary(self) -> str:
        """A short table for the terminal."""
        m = self.metrics()
        rows = [("flight", "vehicle", "RMS error (m)", "max error (m)", "max |shift| (m)")]
        for s in m["sources"]:
            rows.append(
                (
                    f"source{s['index']}",
                    s["vehicle"],
                    f"{s['rms_error_m']:.4f}",
                    f"{s['max_error_m']:.4f}",
                    f"{s['max_abs_shift_m']:.4f}",
                )
            )
        rows.append(
            (
                "target, no learning",
                self.target.vehicle,
                f"{m['target']['rms_error_without_learning_m']:.4f}",
                f"{m['target']['max_error_without_learning_m']:.4f}",
                "0",
            )
        )
        label = f"target, {m['law']} law"
        if m["trials"] is not None:
            label += f" + {len(m['trials']['rms_error_m']) - 1} ILC trial(s)"
        rows.append(
            (
                label,
                self.target.vehicle,
                f"{m['target']['rms_error_m']:.4f}",
                f"{m['target']['max_error_m']:.4f}",
                f"{m['target']['max_abs_shift_m']:.4f}",
            )
        )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        c = m["convergence"]
        lines.append("")
        lines.append(f"RMS error with learning / without: {100 * m['target']['rms_ratio']:.2f} %")
        lines.append(
            f"convergence quantity: {c['value']:.4g} "
            f"({'< 1, holds' if c['holds'] else '>= 1, fails'};"
            f" peak at {c['peak_hz']:.3g} Hz)"
        )
        if m["trials"] is not None:
            t = m["trials"]
            steps = ", ".join(f"{100 * r:.2f} %" for r in t["rms_ratio"])
            lines.append(f"ILC trials ({t['law']}, from {t['start']}), RMS / no learning: {steps}")
            if t.get("constraints"):
                met = ", ".join("met" if c["met"] else f"{c['max_violation']:.3g} over"
                                for c in t["constraints"])  # fmt: skip
                lines.append(f"ILC trial bounds (flown, per trial): {met}")
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)
