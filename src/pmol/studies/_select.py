r"""Source selection: which vehicles should teach this one, before anyone flies.

For a target and its route, each candidate source (a nominal model, flying the
route scaled by ``Lambda_k`` from its start, ``lead`` samples ahead) is scored by
the error the target would be left with, predicted from the models alone:

``nominal``
    The target's RMS error when every vehicle flies exactly its nominal model
    without noise: the law as configured (exact or seed, the robust filter
    ``Q``, the bounded inverse with the preview the lead gives), flown by
    :func:`pmol.scenario.run_scenario`. What ``Q`` and a short preview
    cost, exactly.
``noise``
    The expected RMS error from the sources' measurement noise ``sigma_k``
    (``[truth] noise_std`` or ``source_noise_std``): white noise on ``h_k``
    reaches the target's position through the term's filters, exactly as they
    run (with the preview the lead gives: a short lead holds samples not yet flown
    and the inverse amplifies the noise far more than its stationary response
    says), then the target's nominal loop ``P``. The law is linear in ``h_k``, so
    the error's mean square is estimated from :data:`NOISE_DRAWS` seeded white-noise
    records run through it (saturation left out).
``uncertainty``
    With ``[learning] uncertainty`` (``P_true = (I + Delta W) P``, ``|Delta| <= 1``
    for the target and every source): a bound on the RMS error such model errors
    can add. The source's error moves by ``dh = -Delta_k W P_k Lambda_k r``, the shift
    by ``H_k dh``, and the target's error by ``-Delta W P (r + s) - (I + Delta W) P H_k dh``.
    Per frequency ``|de| <= |W| sigma(P) |R + S| + (1 + |W|) sum_k sigma(P H_k) |W|
    sigma(P_k) |Lambda_k R|``, and by Parseval the RMS bound is the 2-norm of that
    over the DFT bins divided by ``N`` (``R``, ``S`` the DFTs of the route and the
    nominal shift: the flight treated as periodic, a prediction rather than a proof).

The score is ``predicted = sqrt(nominal^2 + noise^2 + uncertainty^2)``; the
seed's convergence quantity (robust with an uncertainty) is reported beside it
(:func:`pmol.transfer.convergence_check`). Proposed weights are
inverse-square predictions, ``w_k ~ 1 / predicted_k^2``, over the best ``top``
candidates whose certificate holds; the fused prediction is that of the
scenario with those sources and weights.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.results import StaticResult
from pmol.scenario import IterationsSpec, Scenario, TruthSpec, parse_scenario, run_scenario
from pmol.signals import rms_error
from pmol.transfer import apply_term, convergence_check

#: white-noise records run through the law for the noise part of a prediction
NOISE_DRAWS = 16
_NOISE_SEED = 20190  # the prediction is deterministic


@dataclass(frozen=True)
class Prediction(StaticResult):
    """The predicted error of a scenario's transfer (m), and its parts
    (:class:`pmol.Result`: ``ok`` when the convergence condition holds)."""

    nominal_error_m: float
    noise_error_m: float
    uncertainty_error_m: float | None
    convergence_value: float
    convergence_holds: bool
    preview: list[dict] = field(default_factory=list)

    @property
    def predicted_error_m(self) -> float:
        """``sqrt(nominal^2 + noise^2 + uncertainty^2)`` (m)."""
        u = self.uncertainty_error_m or 0.0
        return float(np.sqrt(self.nominal_error_m**2 + self.noise_error_m**2 + u**2))

    @property
    def warnings(self) -> tuple[str, ...]:
        """The convergence condition, when it fails."""
        if self.convergence_holds:
            return ()
        return (f"the convergence condition fails (quantity {self.convergence_value:.4g} >= 1)",)

    @property
    def ok(self) -> bool:
        """Whether the convergence condition holds."""
        return bool(self.convergence_holds)

    @property
    def message(self) -> str:
        """One line: the predicted RMS error and its parts."""
        return (
            f"predicted RMS error {self.predicted_error_m:.4g} m (nominal "
            f"{self.nominal_error_m:.4g} m, noise {self.noise_error_m:.4g} m)"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary."""
        return {
            "predicted_error_m": self.predicted_error_m,
            "nominal_error_m": self.nominal_error_m,
            "noise_error_m": self.noise_error_m,
            "uncertainty_error_m": self.uncertainty_error_m,
            "convergence_value": self.convergence_value,
            "convergence_holds": self.convergence_holds,
            "preview": self.preview,
        }


def _sigma_max(G: np.ndarray) -> np.ndarray:
    return np.linalg.svd(G, compute_uv=False)[:, 0]


def _noise_mean_square(sc: Scenario, res: Any, used: list) -> float:
    """Mean square (m^2) of the target's error from the sources' noise (module doc)."""
    sigmas = [sc.truth.noise_of(spec.index) for spec, _ in used]
    if not any(sigmas):
        return 0.0
    N = res.target.n_samples
    rng = np.random.default_rng(_NOISE_SEED)
    post = res.robust["target"].post if "target" in res.robust else None
    P = sc.vehicles[sc.target].discrete
    total = 0.0
    for _ in range(NOISE_DRAWS):
        s = np.zeros((N, 3))
        for filt, (spec, _), sigma in zip(res.learned.filters, used, sigmas, strict=True):
            if sigma:
                s += apply_term(filt, rng.normal(0.0, sigma, (N, 3)), np.zeros((N, 3)), spec.lead)
        s *= res.learned.axes
        if post is not None:
            s = post.apply(s)
        total += float(np.mean(np.sum(P.run(s) ** 2, axis=1)))
    return total / NOISE_DRAWS


def predict_scenario(sc: Scenario) -> Prediction:
    """Predict the target's error for ``sc`` from its nominal models (see the module doc)."""
    if sc.identify:
        raise InputError(
            "vehicles",
            "nominal models for every vehicle (identify them first)",
            sorted(sc.identify),
        )
    nominal = replace(
        sc,
        truth=TruthSpec(noise_std=0.0, seed=sc.truth.seed),
        iterations=IterationsSpec(),
    )
    res = run_scenario(nominal, guard="warn")  # a prediction: nothing is flown
    filters = res.learned.filters
    used = [
        (spec, sc.vehicles[spec.vehicle])
        for spec, w in zip(sc.sources, res.weights, strict=True)
        if w
    ]
    dt = sc.dt
    noise_var = _noise_mean_square(sc, res, used)
    unc = None
    if sc.learning.uncertainty is not None:
        from pmol.models import UncertaintyWeight

        W = UncertaintyWeight.parse(sc.learning.uncertainty)
        ref = sc.route.sample(dt)
        N = ref.samples
        fk = np.fft.rfftfreq(N, dt)
        R = np.fft.rfft(ref.deviation(), axis=0)  # (nf, 3)
        S = np.fft.rfft(ref.deviation() + res.target.shift, axis=0)
        w = W.magnitude(fk)
        Pt = sc.vehicles[sc.target].discrete.freqresp(fk)
        bound = w * _sigma_max(Pt) * np.linalg.norm(S, axis=1)
        for filt, (spec, model) in zip(filters, used, strict=True):
            H, _ = filt.frequency_maps(fk)
            PH = _sigma_max(Pt @ H)
            Pk = _sigma_max(model.discrete.freqresp(fk))
            bound = bound + (1 + w) * PH * w * Pk * np.linalg.norm(R * spec.scale, axis=1)
        # one-sided spectrum: the bins strictly between 0 and Nyquist count twice
        mult = np.full(fk.size, 2.0)
        mult[0] = 1.0
        if N % 2 == 0:
            mult[-1] = 1.0
        unc = float(np.sqrt(np.sum(mult * bound**2)) / N)
    conv = convergence_check(filters, [m for _, m in used], uncertainty=sc.learning.uncertainty)
    return Prediction(
        nominal_error_m=rms_error(res.target.error),
        noise_error_m=float(np.sqrt(noise_var)),
        uncertainty_error_m=unc,
        convergence_value=conv.value,
        convergence_holds=conv.holds,
        preview=res.learned.preview,
    )


@dataclass
class Candidate:
    """One candidate source and its prediction."""

    vehicle: str
    source: dict[str, Any]
    prediction: Prediction | None
    error: str | None = None
    weight: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        out = {"vehicle": self.vehicle, "source": self.source, "weight": self.weight}
        out.update(self.prediction.to_dict() if self.prediction else {"error": self.error})
        return out


@dataclass
class Selection(StaticResult):
    """Candidates ranked by predicted error (best first) and the proposed weights
    (:class:`pmol.Result`: ``ok`` when some candidate has a prediction)."""

    target: str
    candidates: list[Candidate]
    fused: Prediction | None
    scenario: dict[str, Any] | None

    @property
    def ranking(self) -> list[str]:
        """The candidates' vehicles, best first."""
        return [c.vehicle for c in self.candidates]

    @property
    def warnings(self) -> tuple[str, ...]:
        """Candidates that could not be predicted, and why."""
        return tuple(f"{c.vehicle}: {c.error}" for c in self.candidates if c.prediction is None)

    @property
    def ok(self) -> bool:
        """True when some candidate has a prediction."""
        return any(c.prediction is not None for c in self.candidates)

    @property
    def message(self) -> str:
        """One line: the ranking and the weights proposed."""
        if not self.ok:
            return f"target {self.target!r}: no candidate could be predicted"
        w = ", ".join(f"{v} {x:.3g}" for v, x in self.weights().items())
        return f"target {self.target!r}: sources ranked {', '.join(self.ranking)}; weights {w}"

    def _columns(self) -> dict:
        rows = [c.to_dict() for c in self.candidates]
        keys = ("vehicle", "weight", "predicted_error_m", "error")
        return {k: [r.get(k) for r in rows] for k in keys}

    def weights(self) -> dict[str, float]:
        return {c.vehicle: c.weight for c in self.candidates if c.weight > 0}

    def to_dict(self) -> dict[str, Any]:
        return {
            "target": self.target,
            "candidates": [c.to_dict() for c in self.candidates],
            "weights": self.weights(),
            "fused": None if self.fused is None else self.fused.to_dict(),
        }

    def table(self) -> str:
        """A table for the terminal."""
        rows = [
            (
                "rank",
                "source",
                "predicted (m)",
                "nominal (m)",
                "noise (m)",
                "uncertainty (m)",
                "convergence",
                "weight",
            )
        ]
        for i, c in enumerate(self.candidates, 1):
            p = c.prediction
            if p is None:
                why = (c.error or "").split(":", 1)[-1].strip()
                why = why if len(why) <= 48 else why[:45] + "..."
                rows.append((str(i), c.vehicle, "-", "-", "-", "-", f"not usable: {why}", "0"))
                continue
            u = "-" if p.uncertainty_error_m is None else f"{p.uncertainty_error_m:.3g}"
            conv = f"{p.convergence_value:.3g} ({'holds' if p.convergence_holds else 'fails'})"
            rows.append(
                (
                    str(i),
                    c.vehicle,
                    f"{p.predicted_error_m:.3g}",
                    f"{p.nominal_error_m:.3g}",
                    f"{p.noise_error_m:.3g}",
                    u,
                    conv,
                    f"{c.weight:.3f}",
                )
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        if self.fused is not None:
            lines += [
                "",
                f"with the proposed weights: predicted {self.fused.predicted_error_m:.3g} m "
                f"(nominal {self.fused.nominal_error_m:.3g}, noise {self.fused.noise_error_m:.3g})",
            ]
        return "\n".join(lines)


def _template(data: Mapping[str, Any], vehicle: str) -> dict[str, Any]:
    for s in data.get("sources", []):
        if isinstance(s, Mapping) and s.get("vehicle") == vehicle:
            t = {k: copy.deepcopy(v) for k, v in s.items() if k not in ("weight", "learns_from")}
            return t
    first = dict(data["sources"][0]) if data.get("sources") else {}
    t = {k: copy.deepcopy(v) for k, v in first.items() if k in ("scale", "start", "lead")}
    t["vehicle"] = vehicle
    return t


def _one_source(data: Mapping[str, Any], sources: Sequence[tuple[dict, float]]) -> dict[str, Any]:
    out = copy.deepcopy(dict(data))
    out["sources"] = [{**s, "weight": w} for s, w in sources]
    truth = dict(out.get("truth", {}))
    if "source_noise_std" in truth:  # one entry per source of the original list
        old = {
            s.get("vehicle"): n
            for s, n in zip(data["sources"], truth["source_noise_std"], strict=True)
        }
        noise = truth.get("noise_std", 0.0)
        truth["source_noise_std"] = [old.get(s["vehicle"], noise) for s, _ in sources]
        out["truth"] = truth
    return out


def select_sources(
    data: Mapping[str, Any],
    candidates: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    top: int = 3,
    source_file: str | None = None,
) -> Selection:
    """Rank candidate sources for the scenario's target (see the module doc).

    Parameters
    ----------
    data
        The scenario (parsed TOML). Its first ``[[sources]]`` entry is the template
        of how a candidate flies (scale, start, lead) unless a source already
        names the candidate.
    candidates
        Extra ``[vehicles.NAME]`` tables to consider; without any, every vehicle
        of the scenario but the target is a candidate.
    top
        How many of the best candidates share the proposed weights.
    """
    if isinstance(top, bool) or not isinstance(top, int) or top < 1:
        raise InputError("--top", "a number of sources >= 1", top)
    base = copy.deepcopy(dict(data))
    vehicles = dict(base.get("vehicles", {}))
    for name, table in (candidates or {}).items():
        if name in vehicles:
            raise InputError(
                "--candidates", f"vehicle names not in the scenario {sorted(vehicles)}", name
            )
        vehicles[name] = copy.deepcopy(dict(table))
    base["vehicles"] = vehicles
    sc = parse_scenario(base, source_file=source_file)  # the scenario itself must be valid
    names = list(candidates) if candidates else [v for v in sc.vehicles if v != sc.target]
    if not names:
        raise InputError("--candidates", "at least one vehicle other than the target", names)
    out: list[Candidate] = []
    for name in names:
        src = _template(base, name)
        try:
            pred = predict_scenario(parse_scenario(_one_source(base, [(src, 1.0)]), source_file))
            out.append(Candidate(name, src, pred))
        except Exception as exc:  # a candidate the law cannot use (e.g. unstable open loop)
            out.append(Candidate(name, src, None, f"{type(exc).__name__}: {exc}"))
    ok = [c for c in out if c.prediction is not None]
    ok.sort(key=lambda c: (not c.prediction.convergence_holds, c.prediction.predicted_error_m))
    out = ok + [c for c in out if c.prediction is None]
    chosen = [c for c in ok if c.prediction.convergence_holds][:top] or ok[:1]
    fused = scenario = None
    if chosen:
        inv = np.array([1.0 / max(c.prediction.predicted_error_m, 1e-15) ** 2 for c in chosen])
        w = inv / inv.sum()
        for c, wk in zip(chosen, w, strict=True):
            c.weight = float(wk)
        # the weights are exact binary fractions of nothing: make them sum to 1 exactly
        ws = [c.weight for c in chosen]
        ws[-1] = 1.0 - sum(ws[:-1])
        scenario = _one_source(base, [(c.source, wk) for c, wk in zip(chosen, ws, strict=True)])
        fused = predict_scenario(parse_scenario(scenario, source_file))
    return Selection(sc.target, out, fused, scenario)
