r"""Trial-to-trial iterative learning control (ILC) on one vehicle.

Fly the route, measure the error, update the setpoint shift, fly again::

    h_j = r - y_j,   y_j = fly(r + s_j)          (deviations from the start point)
    s_{j+1} = Q (s_j + L h_j^adv)                (the law, :class:`IlcLaw`)

:func:`run_trials` runs the loop against a truth ``fly`` (a linear model or a
nonlinear simulator) with measurement noise; the first trial may start from a
shift transferred from other vehicles (``s0``) or from zero.
:func:`ilc_convergence` gives the asymptotic, monotonic and robust monotonic
conditions of a law on lifted operators and in frequency. The laws are in
:mod:`pmol.ilc`, the conditions in :mod:`pmol.ilc`.

Example
-------
>>> law = IlcLaw.design("norm-optimal", model, lam=1e-4)          # doctest: +SKIP
>>> res = run_trials(truth, model, route, trials=5, law=law,         # doctest: +SKIP
...                  noise_std=0.002, rng=np.random.default_rng(0))
>>> res.to_frame()                                                 # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, OptionalDependencyError
from pmol.ilc._constrained import (
    ConstraintLog,
    TrialBounds,
    constrained_step,
    first_within,
    flown_activity,
)
from pmol.ilc._convergence import IlcConvergence, ilc_convergence
from pmol.ilc._laws import IlcGains, IlcLaw
from pmol.ilc._noise import QChoice, TrialsFile, choose_q, lowpass
from pmol.io import Flight
from pmol.lti import DiscreteSS
from pmol.models import UncertaintyWeight, VehicleModel
from pmol.references import SampledRoute
from pmol.results import safe_figure
from pmol.signals import rms_error
from pmol.sim import flight_on, measure
from pmol.validate import options_of

#: ``fly(setpoint_dev (N, 3)) -> pos_dev (N, 3)``, both in m, deviations from the start point
FlyFunction = Callable[[NDArray[np.float64]], ArrayLike]


@dataclass
class TrialsResult:
    """The trials of :func:`run_trials`.

    Attributes
    ----------
    law
        The law used.
    dt
        Sample period (s).
    route : ndarray, shape (N, 3)
        The route (deviation from the start point, m).
    shifts : ndarray, shape (trials, N, 3)
        The shift flown in each trial (m).
    errors : ndarray, shape (trials, N, 3)
        True error ``r - y`` of each trial (m).
    measured_errors : ndarray, shape (trials, N, 3)
        The error as measured (with noise), which the law learns from (m).
    next_shift : ndarray, shape (N, 3), or None
        The shift learned from the last trial, for the next flight (m); ``None``
        when ``run_trials(final_update=False)``.
    rms, rms_from_t1 : ndarray, shape (trials,)
        RMS of the true 3-D error norm, over all samples and from ``t_1`` on (m).
    no_learning_rms, no_learning_rms_from_t1
        The same for a flight with zero shift (trial 0 when ``s0`` is zero, or
        the extra baseline flight), else ``None``.
    noise_std
        Measurement noise (m, per axis).
    convergence
        The conditions checked before flying (``None`` if not checked).
    warnings
        What the run found (failed conditions, saturation).
    bounds
        The bounds every update met (``None``: unconstrained, or clipped at ``max_shift``).
    constraints
        Per-trial activity of each bound (:class:`~pmol.ilc.ConstraintLog`:
        active samples, peak, violation on the flown trial, QP status), with ``bounds``.
    probe_flights
        Extra flights the law made (``"model-free"``: 2 per trial), not counted as trials.
    vehicle
        The name of the vehicle flown (its nominal model's), for :attr:`flights`.
    q_choices
        The Q-filter chosen from the data before each update (:class:`~pmol.ilc.QChoice`),
        with ``q_from_data``.
    trials_file
        The trials file every trial was appended to as it ended (None: none).

    ``ok`` when the error (from ``t_1``) of the last trial is no larger than the first's
    and every bound held on the flown trials (:class:`pmol.Result`).
    """

    law: IlcLaw
    dt: float
    route: NDArray[np.float64]
    shifts: NDArray[np.float64]
    errors: NDArray[np.float64]
    measured_errors: NDArray[np.float64]
    next_shift: NDArray[np.float64] | None
    rms: NDArray[np.float64]
    rms_from_t1: NDArray[np.float64]
    no_learning_rms: float | None
    no_learning_rms_from_t1: float | None
    noise_std: float
    convergence: IlcConvergence | None
    warnings: tuple[str, ...] = ()
    bounds: TrialBounds | None = None
    constraints: ConstraintLog | None = None
    probe_flights: int = 0
    vehicle: str = "vehicle"
    q_choices: tuple[QChoice, ...] = ()
    trials_file: str | None = None

    def __post_init__(self) -> None:
        self.warnings = tuple(self.warnings)

    @property
    def trials(self) -> int:
        """Number of trials flown."""
        return int(self.rms.size)

    @property
    def flights(self) -> tuple[Flight, ...]:
        """Every trial as a :class:`pmol.Flight` (deviations from the start point: the
        route starts at 0; ``measured`` is what the law learned from)."""
        route = SampledRoute(self.route, self.dt, np.zeros(3))
        return tuple(
            flight_on(
                route,
                self.route - e,
                s,
                vehicle=self.vehicle,
                measured=self.route - m,
                label=f"trial {j}",
            )  # fmt: skip
            for j, (e, m, s) in enumerate(
                zip(self.errors, self.measured_errors, self.shifts, strict=True)
            )
        )

    @property
    def ok(self) -> bool:
        """True when the last trial's error (from ``t_1``) is no larger than the first's
        and no bound was violated on a flown trial."""
        held = self.constraints is None or self.constraints.worst_violation() <= 0
        return bool(self.rms_from_t1[-1] <= self.rms_from_t1[0]) and held

    @property
    def message(self) -> str:
        """One line: the trials, the law and the error from the first trial to the last."""
        a, b = float(self.rms_from_t1[0]), float(self.rms_from_t1[-1])
        text = (
            f"{self.trials} trial(s) of {self.law.kind} ILC: RMS error from t_1 "
            f"{a:.4g} -> {b:.4g} m"
        )
        if self.constraints is not None and self.constraints.worst_violation() > 0:
            text += f"; a bound was violated by {self.constraints.worst_violation():.3g}"
        elif b > a:
            text += ": the error grew"
        return text

    def relative(self) -> NDArray[np.float64]:
        """``rms_from_t1`` over the no-learning one (needs a no-learning flight)."""
        if self.no_learning_rms_from_t1 is None:
            raise InputError(
                "baseline", "a no-learning flight (s0 = None, or baseline = True)", None
            )
        return self.rms_from_t1 / self.no_learning_rms_from_t1

    def trials_to(self, fraction: float) -> int | None:
        """First trial ``j`` whose error (from ``t_1``) is at most ``fraction`` of no learning.

        ``j`` is also the number of learning updates (previous flights) it took;
        ``None`` if no trial got there.
        """
        hit = np.flatnonzero(self.relative() <= fraction)
        return int(hit[0]) if hit.size else None

    def to_frame(self) -> Any:
        """One row per trial (needs pandas: ``pip install "pmol[frame]"``)."""
        try:
            import pandas as pd
        except ImportError:
            raise OptionalDependencyError("pandas", "frame", "TrialsResult.to_frame") from None
        data = {
            "trial": np.arange(self.trials),
            "rms_m": self.rms,
            "rms_from_t1_m": self.rms_from_t1,
            "measured_rms_m": [
                np.sqrt(np.mean(np.sum(m**2, axis=1))) for m in self.measured_errors
            ],
            "shift_rms_m": [np.sqrt(np.mean(np.sum(s**2, axis=1))) for s in self.shifts],
            "shift_max_m": np.abs(self.shifts).max(axis=(1, 2)),
        }
        if self.no_learning_rms_from_t1 is not None:
            data["relative_from_t1"] = self.relative()
        if self.constraints is not None:
            rows = self.constraints.rows
            per = [[r for r in rows if r.trial == j] for j in range(self.trials)]
            data["active_samples"] = [sum(r.active for r in p) for p in per]
            data["active_bounds"] = [
                ", ".join(sorted({r.bound for r in p if r.active > 0})) for p in per
            ]
            worst = [max(p, key=lambda r: r.relative) if p else None for p in per]
            data["max_violation"] = [np.nan if w is None else w.violation for w in worst]
            data["worst_bound"] = ["" if w is None else f"{w.bound}[{w.channel}]" for w in worst]
            data["qp_status"] = [p[0].status if p else "none" for p in per]
            data["qp_iterations"] = [p[0].iterations if p else 0 for p in per]
        return pd.DataFrame(data)

    def activity_frame(self) -> Any:
        """One row per trial, bound and channel (needs pandas; needs ``bounds``)."""
        if self.constraints is None:
            raise InputError("bounds", "a constrained run (run_trials(..., bounds=...))", None)
        return self.constraints.to_frame()

    def plot(self, ax: Any = None) -> Any:
        """Error per trial on a log scale; returns the matplotlib ``Figure`` (one that
        cannot be drawn shows why: :func:`pmol.results.safe_figure`)."""
        return safe_figure(lambda: self._figure(ax), "the figure of the ILC trials")

    def _figure(self, ax: Any) -> Any:
        from matplotlib.figure import Figure

        if ax is None:
            fig = Figure(figsize=(6.0, 3.6), layout="constrained")
            ax = fig.add_subplot()
        else:
            fig = ax.figure
        j = np.arange(self.trials)
        ax.semilogy(j, self.rms_from_t1, "o-", label="true error from $t_1$")
        ax.semilogy(j, self.rms, ".--", alpha=0.6, label="true error, all samples")
        if self.no_learning_rms_from_t1 is not None:
            ax.axhline(self.no_learning_rms_from_t1, color="k", lw=0.8, label="no learning")
        if self.noise_std > 0:
            ax.axhline(np.sqrt(3) * self.noise_std, color="0.5", ls=":", label="noise (3-D RMS)")
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # trials are whole numbers
        ax.set_xlabel("trial (0: the first flight)")
        ax.set_ylabel("RMS tracking error (m)")
        ax.set_title(f"Tracking error over the trials ({self.law.kind} ILC)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
        return fig


def _as_route(route: Any, dt: float) -> NDArray[np.float64]:
    if isinstance(route, SampledRoute):
        if not np.isclose(route.dt, dt, rtol=1e-9):
            raise InputError("route.dt", f"the model's sample period {dt} s", route.dt)
        return route.deviation()
    r = np.asarray(route, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 2:
        raise InputError(
            "route", "a SampledRoute or an array (N, 3) of deviations, N >= 2", r.shape
        )
    if not np.all(np.isfinite(r)):
        raise InputError("route", "finite positions", "non-finite entries")
    return r


def _as_fly(fly: Any) -> FlyFunction:
    if isinstance(fly, VehicleModel):
        return fly.discrete.run
    if isinstance(fly, DiscreteSS):
        return fly.run
    if not callable(fly):
        raise InputError("fly", "a callable fly(setpoint_dev) -> pos_dev, or a VehicleModel", fly)
    return fly


#: where the learned signal enters: added to the position setpoint, or to the plant input
ENTRIES = ("setpoint", "input")


def _as_entry_flight(fly: Any, entry: str) -> Callable[[NDArray, NDArray], ArrayLike]:
    """``flight(r, s) -> pos``: ``fly(r + s)`` at the setpoint, ``fly(r, s)`` at the input."""
    if entry not in ENTRIES:
        raise InputError("entry", f"one of {list(ENTRIES)}", entry)
    if entry == "setpoint":
        f = _as_fly(fly)
        return lambda r, s: f(r + s)
    if isinstance(fly, tuple) and len(fly) == 2:  # (Gr, Gu) of the truth
        gr, gu = (_as_fly(g) for g in fly)
        return lambda r, s: np.asarray(gr(r)) + np.asarray(gu(s))
    if not callable(fly):
        raise InputError("fly", "fly(setpoint_dev, input) -> pos_dev, or a pair (Gr, Gu)", fly)
    return fly


@dataclass(frozen=True)
class TrialOptions:
    """What :func:`run_trials` takes besides the flight, the model and the route.

    The fields are the keywords of :func:`run_trials` (see there); the checks that need
    neither the model nor the route run here, at construction.
    """

    trials: int
    law: str | IlcLaw
    s0: ArrayLike | None = None
    gains: IlcGains | None = None
    entry: str = "setpoint"
    noise_std: float = 0.0
    rng: np.random.Generator | None = None
    uncertainty: Mapping[str, Any] | UncertaintyWeight | None = None
    check: str = "warn"
    check_samples: int = 300
    max_shift: float | None = None
    baseline: bool = False
    bounds: TrialBounds | None = None
    step: float = 1.0
    qp_solver: str | None = None
    before_flight: Callable[[str, NDArray[np.float64]], NDArray[np.float64] | None] | None = None
    final_update: bool = True
    q_from_data: bool = True
    trials_file: str | os.PathLike | None = None

    def __post_init__(self) -> None:
        trials = self.trials
        if not (isinstance(trials, (int, np.integer)) and trials >= 1):
            raise InputError("trials", "a positive number of flights", trials)
        if self.check not in ("warn", "raise", "off"):
            raise InputError("check", "one of ['warn', 'raise', 'off']", self.check)
        noise = self.noise_std
        if not (isinstance(noise, (int, float)) and np.isfinite(noise) and noise >= 0):
            raise InputError("noise_std", "a standard deviation >= 0 in m", noise)
        if noise > 0 and not isinstance(self.rng, np.random.Generator):
            raise InputError("rng", "a numpy.random.Generator when noise_std > 0", self.rng)
        m = self.max_shift
        if m is not None and not (np.isfinite(m) and m > 0):
            raise InputError("max_shift", "a positive bound in m, or None", m)
        if self.bounds is not None and not isinstance(self.bounds, TrialBounds):
            raise InputError("bounds", "a TrialBounds, or None", type(self.bounds).__name__)


def run_trials(
    fly: FlyFunction | VehicleModel,
    model: VehicleModel,
    route: ArrayLike | SampledRoute,
    options: TrialOptions | None = None,
    **fields: Any,
) -> TrialsResult:
    """Fly ``trials`` trials, learning the shift from trial to trial.

    Parameters
    ----------
    fly
        The truth: ``fly(setpoint_dev (N, 3)) -> pos_dev (N, 3)`` (m, deviations
        from the start point), e.g. a nonlinear simulator; a :class:`VehicleModel`
        flies its linear closed loop. With ``entry="input"``:
        ``fly(setpoint_dev, input (N, 3)) -> pos_dev``, or a pair ``(Gr, Gu)``
        of the true loops (:class:`VehicleModel` or :class:`DiscreteSS`).
    model
        The nominal model the law is designed on: from the setpoint (``Gr``), or
        from the plant input (``Gu``) with ``entry="input"``.
    route
        The route: a :class:`~pmol.references.SampledRoute` or its deviation
        ``(N, 3)`` (m).
    options, **fields
        A :class:`TrialOptions`, or its fields as keywords: those below; the law's gains
        (``q``, ``kp``, ... ``beta``) are an :class:`IlcGains` (``gains``) or keywords.

    Other Parameters
    ----------------
    trials : optional
        Number of flights (the first flies ``s0``).
    law : optional
        A law name (see :data:`KINDS`), designed with ``q`` and the gains, or an
        :class:`IlcLaw`.
    s0 : optional
        Shift of the first trial ``(N, 3)`` (m), e.g. transferred from other
        vehicles; ``None`` starts from zero (trial 0 is then the no-learning flight).
    q, kp, kd, gamma, lam, mu, rho, alpha, beta : optional
        Robust filter and gains of the law (see :meth:`IlcLaw.design`).
    entry : optional
        Where the shift enters: ``"setpoint"`` (added to the position setpoint)
        or ``"input"`` (added to the plant input, the controller kept).
    noise_std : optional
        Measurement noise, white, per axis (m).
    rng : optional
        Random generator for the noise (needed when ``noise_std > 0``).
    uncertainty : optional
        Model uncertainty weight for the robust condition
        (``{"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}``).
    check : optional
        ``"warn"`` (failed conditions go to ``warnings``), ``"raise"`` (refuse to
        fly: :class:`LearningError`) or ``"off"``.
    check_samples : optional
        Trial length of the lifted check (dense matrices; see :func:`ilc_convergence`).
    max_shift : optional
        Saturation of the shift (m, per axis); ``None`` for none.
    baseline : optional
        With ``s0`` given, also fly once with zero shift (not counted as a trial)
        to measure the no-learning error.
    bounds : optional
        Constrained ILC (:mod:`pmol.ilc`): every update is a QP meeting the
        setpoint limits on ``route + s`` and the output bounds on the prediction; with
        ``max_shift`` also given it joins the bounds. A first shift that breaks a
        setpoint limit is projected onto the bounds before trial 0 (with a warning).
    step : optional
        With ``bounds``: the fraction of the error each norm-optimal update aims to
        remove (``0 < step <= 1``).
    qp_solver : optional
        With ``bounds``: the QP solver (default ``"auto"``, see :data:`pmol.limits.SOLVERS`).
    before_flight : optional
        ``before_flight(what, shift)`` before each flight (``what``: ``"trial j"``,
        or ``"trial j probe"`` for a model-free law's probe flights) flies ``shift``
        (e.g. the physics guard of the scenario runner): it may raise to stop, or return
        the shift a trial flies instead (its repair, or the last safe shift; a probe's
        return is ignored).
    q_from_data : optional
        Without a ``q`` of the law's own (and with noise in the data): each update learns
        from the measured error low-passed at the top of the band where it repeats,
        chosen from the trials flown (noise from trial-to-trial differences,
        :func:`~pmol.ilc.choose_q`), so that it never chatters.
    trials_file : optional
        A JSON-lines file (:class:`~pmol.ilc.TrialsFile`) every trial is appended to as
        soon as it ends (shift, positions, true and measured error), so that nothing
        flown is lost on any failure.
    final_update : optional
        Whether to learn from the last trial too (``next_shift``, the shift for the
        next flight); ``False`` saves that update (for the LTV law a linearisation,
        for the model-free law two probe flights) and ``next_shift`` is ``None``.

    Returns
    -------
    TrialsResult

    Raises
    ------
    LearningError
        ``check="raise"`` and a condition fails; a non-finite shift or flight.
    """
    names = {f.name for f in dataclasses.fields(IlcGains)}
    given = {k: fields.pop(k) for k in list(fields) if k in names}
    o = options_of(TrialOptions, options, fields, "run_trials")
    g = options_of(IlcGains, o.gains, given, "run_trials")
    q, kp, kd, gamma, lam, mu, rho, alpha, beta = (
        g.q, g.kp, g.kd, g.gamma, g.lam, g.mu, g.rho, g.alpha, g.beta
    )  # fmt: skip
    trials, law, s0, entry, noise_std = o.trials, o.law, o.s0, o.entry, o.noise_std
    rng, uncertainty, check, check_samples = o.rng, o.uncertainty, o.check, o.check_samples
    max_shift, baseline, bounds, step = o.max_shift, o.baseline, o.bounds, o.step
    qp_solver, before_flight, final_update = o.qp_solver, o.before_flight, o.final_update
    r = _as_route(route, model.dt)
    N = r.shape[0]
    if isinstance(law, IlcLaw):
        given = {"q": q, "kp": kp, "kd": kd, "gamma": gamma, "lam": lam, "mu": mu}
        given |= {"rho": rho, "alpha": alpha, "beta": beta}
        extra = sorted(k for k, v in given.items() if v is not None)
        if extra:
            raise InputError("run_trials", "no q or gains with a designed IlcLaw", extra)
        if law.model is not model:
            raise InputError("law", f"a law designed on model {model.name!r}", law.model.name)
        ilc = law
    else:
        gains = {"kp": kp, "kd": kd, "gamma": gamma, "lam": lam, "mu": mu, "rho": rho}
        gains |= {"alpha": alpha, "beta": beta}
        ilc = IlcLaw.design(law, model, q=q, **gains)
    notes: list[str] = []
    if bounds is not None:
        if max_shift is not None:
            if bounds.max_shift is not None and bounds.max_shift != max_shift:
                raise InputError(
                    "max_shift", f"the bounds' max_shift {bounds.max_shift}", max_shift
                )
            bounds = replace(bounds, max_shift=max_shift)
        max_shift = None  # the QP bounds it
        if entry == "input" and (bounds.max_speed is not None or bounds.max_accel is not None):
            raise InputError(
                "bounds",
                "no max_speed or max_accel with entry='input' (the shift is a plant input; "
                "the commanded setpoint stays the route)",
                {"max_speed": bounds.max_speed, "max_accel": bounds.max_accel},
            )
        if ilc.kind == "norm-optimal" and ilc.gains.get("mu", 0.0):
            notes.append("bounds: the norm-optimal update with mu > 0 is projected onto them")
    flight = _as_entry_flight(fly, entry)
    if s0 is None:
        s = np.zeros((N, 3))
    else:
        s = np.asarray(s0, dtype=float)
        if s.shape != (N, 3) or not np.all(np.isfinite(s)):
            raise InputError("s0", f"a finite array of shape ({N}, 3)", s.shape)
        s = s.copy()
    warnings: list[str] = notes
    conv = None
    if check != "off" and not ilc.time_invariant:
        notes.append(f"{ilc.kind}: no convergence check (the law is re-designed every trial)")
    elif check != "off":
        conv = ilc_convergence(model, ilc, N, uncertainty=uncertainty, max_lifted=check_samples)
        failed = conv.failures()
        if failed and check == "raise":
            raise LearningError(f"{ilc.describe()}: " + "; ".join(failed))
        warnings.extend(failed)

    def fly_once(shift: NDArray[np.float64], what: str) -> NDArray[np.float64]:
        y = np.asarray(flight(r, shift), dtype=float)
        if y.shape != (N, 3):
            raise InputError(f"fly ({what})", f"positions of shape ({N}, 3)", y.shape)
        if not np.all(np.isfinite(y)):
            raise LearningError(f"{what}: the flight returned non-finite positions")
        return y

    base_rms = base_rms1 = None
    if baseline and s0 is not None:
        h0 = r - fly_once(np.zeros_like(r), "no-learning flight")
        base_rms, base_rms1 = rms_error(h0), rms_error(h0, 1)
    shifts = np.empty((trials, N, 3))
    errors = np.empty((trials, N, 3))
    measured = np.empty((trials, N, 3))
    saturated = 0
    log = None if bounds is None else ConstraintLog()
    sol = None
    if bounds is not None:
        if entry == "setpoint":
            s, sol = first_within(model, r, s, bounds, qp_solver, warnings, given=s0 is not None)
        elif bounds.max_shift is not None and np.max(np.abs(s)) > bounds.max_shift:
            s = np.clip(s, -bounds.max_shift, bounds.max_shift)
            warnings.append(f"bounds: the first input was clipped at max_shift {bounds.max_shift}")
    ilc.start_run()
    tfile = None if o.trials_file is None else TrialsFile(o.trials_file, model.dt)
    # (not for constrained updates: their QP reads the flown positions off the error, near
    # the bounds, where a low pass would smear them)
    auto_q = o.q_from_data and q is None and getattr(ilc.q, "half", 1) == 0 and bounds is None
    q_choices: list[QChoice] = []
    for j in range(trials):
        if before_flight is not None:
            instead = before_flight(f"trial {j}", s)
            if instead is not None:  # the guard's repair, or the last safe shift
                s = np.asarray(instead, dtype=float).reshape(N, 3).copy()
        shifts[j] = s
        y = fly_once(s, f"trial {j}")
        errors[j] = r - y
        measured[j] = r - measure(y, noise_std, rng)
        if tfile is not None:
            tfile.write(j, s, y, errors[j], measured[j])
        h = measured[j]
        if auto_q:
            qc = choose_q(measured[: j + 1], shifts[: j + 1], model, model.dt)
            q_choices.append(qc)
            h = lowpass(h, model.dt, qc.cutoff_hz)
        if j == trials - 1 and not final_update:
            if log is not None:
                log.rows += flown_activity(j, bounds, r, r, s, y, model.dt, solution=sol)
                log.solutions.append(sol)
            s = None
            break

        def probe(shift: NDArray[np.float64], j: int = j) -> NDArray[np.float64]:
            if before_flight is not None:  # a probe is a flight too
                before_flight(f"trial {j} probe", shift)
            return measure(fly_once(shift, f"trial {j} probe"), noise_std, rng)

        rollout = probe if ilc.rollouts else None
        if log is not None:
            log.rows += flown_activity(j, bounds, r, r, s, y, model.dt, solution=sol)
            log.solutions.append(sol)
            s_next, sol = constrained_step(ilc, r, s, h, bounds, step, qp_solver, rollout)
        else:
            s_next = ilc.update(s, h, rollout)
        if not np.all(np.isfinite(s_next)):  # not applied: the last input flies again
            warnings.append(f"trial {j}: the update became non-finite (divergence): not "
                            "applied, the last shift flies again")  # fmt: skip
            s_next = s.copy()
        s = s_next
        if max_shift is not None:
            hit = np.abs(s) > max_shift
            saturated += int(np.any(hit, axis=1).sum())
            s = np.clip(s, -max_shift, max_shift)
    if saturated:
        warnings.append(
            f"the shift was saturated at {max_shift} m on {saturated} samples over all trials"
        )
    rms = np.array([rms_error(e) for e in errors])
    rms1 = np.array([rms_error(e, 1) for e in errors])
    if s0 is None:
        base_rms, base_rms1 = float(rms[0]), float(rms1[0])
    return TrialsResult(
        law=ilc,
        dt=model.dt,
        route=r,
        shifts=shifts,
        errors=errors,
        measured_errors=measured,
        next_shift=s,
        rms=rms,
        rms_from_t1=rms1,
        no_learning_rms=base_rms,
        no_learning_rms_from_t1=base_rms1,
        noise_std=float(noise_std),
        convergence=conv,
        warnings=warnings,
        bounds=bounds,
        constraints=log,
        probe_flights=ilc.rollouts * (trials if final_update else trials - 1),
        vehicle=getattr(model, "name", "vehicle"),
        q_choices=tuple(q_choices),
        trials_file=None if tfile is None else str(tfile.path),
    )
