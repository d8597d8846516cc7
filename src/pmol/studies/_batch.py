"""Batched fleets: many linear cases flown and learned at once, over a fleet axis.

Cases of a sweep that share their nominal models, route, sources and learning
settings (they differ only in ``[truth]``: the vehicles really flown, the noise,
the seed) have identical learning filters. :func:`run_fleet` designs those
filters and the convergence check once (most of a run's time) and runs every
recursion (the truth simulations, each with its own state-space matrices, and
the learning filters) with a leading fleet axis ``(cases, samples, channels)``.
Each case's :class:`~pmol.scenario.RunResult` equals
:func:`~pmol.scenario.run_scenario` on it (to rounding: the tests hold it
to 1e-12 m); its noise comes from its own ``[truth] seed``, drawn in the same
order as a single run draws it.

:func:`fleet_run` is the fleet version of :meth:`pmol.lti.DiscreteSS.run`
(the same chunked recursion: inside a chunk of 64 samples one matrix product,
the state carried from chunk to chunk), for systems stacked along the fleet
axis (state dimensions padded with exact zeros) or shared by the whole fleet.

A case qualifies (:func:`batchable`) when every vehicle flies a linear model
and it has no identification, ILC trials, speed or acceleration limits (the
QP), relays, ``"auto"`` weights or ``robust_filter = "auto"`` (both are chosen
from each case's own data); the inverse runs over the fleet axis when it is
causal, and case by case (sharing its design) otherwise. The flyability guard
judges each case's shift as a single run does.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.io import Flight
from pmol.lti import DiscreteSS, apply_with_preview
from pmol.models import VehicleModel
from pmol.scenario import GUARD_MODES, RunResult, Scenario, guard_learned
from pmol.sim import flight_on, measure
from pmol.transfer import (
    LawFilters,
    convergence_check,
    design_term,
    explicit_filter,
    finish_shift,
    hold_last,
    learned_axes,
    ramp_in,
    term_warnings,
)

_CHUNK = 64


def _stack(systems: Sequence[DiscreteSS]) -> tuple[NDArray, ...]:
    """``(A, B, C, D)`` with a leading fleet axis, state dimensions zero-padded to the largest."""
    n = max(s.n_states for s in systems)
    p, q = systems[0].n_outputs, systems[0].n_inputs
    K = len(systems)
    A = np.zeros((K, n, n))
    B = np.zeros((K, n, q))
    C = np.zeros((K, p, n))
    D = np.zeros((K, p, q))
    for k, s in enumerate(systems):
        m = s.n_states
        A[k, :m, :m], B[k, :m], C[k, :, :m], D[k] = s.A, s.B, s.C, s.D
    return A, B, C, D


def fleet_run(systems: DiscreteSS | Sequence[DiscreteSS], u: NDArray) -> NDArray[np.float64]:
    """Responses ``(cases, N, p)`` of systems from rest to inputs ``u`` ``(cases, N, q)``.

    ``systems`` is one system shared by the fleet or one per case (same inputs
    and outputs, any state dimension).
    """
    u = np.asarray(u, dtype=float)
    shared = isinstance(systems, DiscreteSS)
    A, B, C, D = _stack([systems] if shared else list(systems))
    K, N, q = u.shape
    if not shared and A.shape[0] != K:
        raise ValueError(f"{A.shape[0]} systems for {K} cases")
    n, p = A.shape[1], C.shape[1]
    if N == 0:
        return np.zeros((K, 0, p))
    if n == 0:
        return u @ D.transpose(0, 2, 1)
    m = min(_CHUNK, N)
    H = np.empty((A.shape[0], m, p, q))  # Markov parameters D, CB, CAB, ...
    H[:, 0] = D
    X = B
    for k in range(1, m):
        H[:, k] = C @ X
        X = A @ X
    i, j = np.tril_indices(m)
    blocks = np.zeros((A.shape[0], m, m, p, q))
    blocks[:, i, j] = H[:, i - j]
    toep = blocks.transpose(0, 1, 3, 2, 4).reshape(A.shape[0], m * p, m * q)
    obs = np.empty((A.shape[0], m, p, n))
    Ak = np.broadcast_to(np.eye(n), A.shape).copy()
    for k in range(m):
        obs[:, k] = C @ Ak
        Ak = A @ Ak
    Am = Ak
    obs = obs.reshape(A.shape[0], m * p, n)
    ctrb = np.empty((A.shape[0], n, m, q))
    X = np.broadcast_to(np.eye(n), A.shape).copy()
    for k in range(m - 1, -1, -1):
        ctrb[:, :, k] = X @ B
        X = A @ X
    ctrb = ctrb.reshape(A.shape[0], n, m * q)
    full = N // m
    y = np.empty((K, N, p))
    x = np.zeros((K, n, 1))
    if full:
        U = u[:, : full * m].reshape(K, full, m * q)
        Y = U @ toep.transpose(0, 2, 1)
        Ux = U @ ctrb.transpose(0, 2, 1)  # (K, full, n)
        xs = np.empty((K, full, n))
        for c in range(full):
            xs[:, c] = x[:, :, 0]
            x = Am @ x + Ux[:, c, :, None]
        Y += xs @ obs.transpose(0, 2, 1)
        y[:, : full * m] = Y.reshape(K, full * m, p)
    rest = N - full * m
    if rest:
        ur = u[:, full * m :].reshape(K, rest * q, 1)
        yr = toep[:, : rest * p, : rest * q] @ ur + obs[:, : rest * p] @ x
        y[:, full * m :] = yr.reshape(K, rest, p)
    return y


# -- which cases, in which groups --------------------------------------------------------------
def batchable(sc: Scenario) -> bool:
    """Whether a case can run in a fleet (see the module doc)."""
    if sc.identify or sc.iterations.trials or sc.limits.constrains_setpoint:
        return False
    if any(s.weight is None or s.learns_from for s in sc.sources):
        return False
    if sc.learning.robust_filter == "auto":  # chosen from each case's own data
        return False
    return all(isinstance(sc.truth_of(v), VehicleModel) for v in sc.vehicles)


def group_key(data: Mapping[str, Any]) -> str:
    """Cases with equal keys share their learning filters: everything but ``[truth]``."""
    return json.dumps({k: v for k, v in data.items() if k != "truth"}, sort_keys=True, default=str)


# -- the learning recursion over the fleet ----------------------------------------------------
def _channels(x: NDArray) -> NDArray:
    """``(K, N, 3)`` -> ``(N, 3 K)``: the fleet as channels (for channel-wise filters)."""
    K, N, c = x.shape
    return x.transpose(1, 0, 2).reshape(N, K * c)


def _fleet(x: NDArray, K: int) -> NDArray:
    N = x.shape[0]
    return x.reshape(N, K, -1).transpose(1, 0, 2)


def _inverse(filt: LawFilters, x: NDArray, available: int | None) -> NDArray:
    inv = filt.inverse
    op = getattr(inv, "operator", None)
    if inv.method == "causal" and op is not None and op.anti is None:
        if available is None or available >= 0:
            return fleet_run(op.causal, x)
    return np.stack([inv.apply(xc, available) for xc in x])


def _apply_term(filt: LawFilters, h: NDArray, available: int | None) -> NDArray:
    """:func:`pmol.transfer.apply_term` over the fleet, for sources without own shift."""
    K, N, _ = h.shape
    if available is not None and available < 1:
        late = 1 - available
        core = _apply_term(filt, h, 1)
        out = np.zeros_like(core)
        if late < N:
            out[:, late:] = core[:, : N - late]
        return out
    b = filt.budget(available)
    pre = fleet_run(filt.pre_h, h)
    x = np.concatenate([pre[:, 1:], pre[:, -1:]], axis=1)
    xq = _fleet(apply_with_preview(_channels(x), filt.q, b["q_h"]), K)
    xq = ramp_in(xq, filt.q.half)  # the inverse starts from rest (as apply_term)
    out = _inverse(filt, xq, b["inverse"])
    if filt.mid is not None:
        out = fleet_run(filt.post, _inverse(filt, fleet_run(filt.mid, out), b["inverse_outer"]))
    return filt.weight * hold_last(out)


def _fly(systems: list[DiscreteSS], setpoint: NDArray, start: NDArray) -> NDArray:
    """:func:`pmol.sim.fly_linear` over the fleet; equal systems share their run."""
    keys = [b"".join(m.tobytes() for m in (s.A, s.B, s.C, s.D)) for s in systems]
    first: dict[bytes, int] = {}
    for k, key in enumerate(keys):
        first.setdefault(key, k)
    uniq = list(first.values())
    where = np.array([uniq.index(first[key]) for key in keys])
    u = setpoint - start
    if np.all(u == u[:1]):  # one input: each distinct system flies it once
        y = fleet_run([systems[k] for k in uniq], np.repeat(u[:1], len(uniq), axis=0))[where]
    elif len(uniq) == 1:
        y = fleet_run(systems[0], u)
    else:
        y = fleet_run(systems, u)
    return start + y


def _truth_systems(cases: Sequence[Scenario], vehicle: str) -> list[DiscreteSS]:
    return [sc.truth_of(vehicle).discrete for sc in cases]


def _linear_truth(sc: Scenario, vehicle: str) -> VehicleModel | None:
    truth = sc.truth_of(vehicle)
    return truth if isinstance(truth, VehicleModel) else None


def run_fleet(cases: Sequence[Scenario], *, guard: str = "refuse") -> list[RunResult | Exception]:
    """Run cases that share everything but ``[truth]`` (:func:`group_key`) as one fleet.

    Returns each case's result, or the error that stopped it (a shift the
    flyability guard refuses, with ``guard = "refuse"``), in order.
    """
    if guard not in GUARD_MODES:
        raise InputError("guard", f"one of {list(GUARD_MODES)}", guard)
    sc = cases[0]
    K = len(cases)
    rngs = [np.random.default_rng(c.truth.seed) for c in cases]
    ref = sc.route.sample(sc.dt)
    N = ref.samples
    choice = explicit_filter(sc.learning.robust_filter, sc.learning.cutoff_hz, sc.dt)
    post = None if choice.post is None else choice.post.system
    flights: list[list[Flight]] = [[] for _ in range(K)]
    for spec in sc.sources:
        src_ref = ref.transformed(spec.scale, spec.start)
        sp = np.broadcast_to(src_ref.positions, (K, N, 3))
        pos = _fly(_truth_systems(cases, spec.vehicle), sp, src_ref.start)
        for k, c in enumerate(cases):
            meas = measure(pos[k], c.truth.noise_of(spec.index), rngs[k])
            flights[k].append(
                flight_on(
                    src_ref,
                    pos[k],
                    np.zeros((N, 3)),
                    vehicle=spec.vehicle,
                    measured=meas,
                    model=_linear_truth(c, spec.vehicle),
                    label=f"source{spec.index}",
                )  # fmt: skip
            )
    weights = [spec.weight for spec in sc.sources]
    target = sc.vehicles[sc.target]
    src_models = [sc.vehicles[s.vehicle] for s, w in zip(sc.sources, weights, strict=True) if w]
    mask, design_warnings = learned_axes(target, src_models, "target")
    total = np.zeros((K, N, 3))
    used: list[LawFilters] = []
    preview: list[dict] = []
    for spec, w in zip(sc.sources, weights, strict=True):
        if w == 0:
            continue
        filt = design_term(
            sc.learning.law,
            target,
            sc.vehicles[spec.vehicle],
            spec.scale,
            weight=w,
            q=choice.q,
            inverse=sc.learning.inverse,
            available=spec.lead,
            inverse_weights=sc.learning.inverse_weights,
        )
        name = f"source{spec.index}"
        avail = spec.lead
        preview.append(
            {
                "source": name,
                "preview_needed": filt.preview_needed,
                "preview_available": "all" if avail is None else avail,
                "inverse": filt.inverse.method,
            }
        )
        design_warnings += term_warnings(filt, avail, f"target <- {name}")
        h = np.stack([flights[k][spec.index].measured_error for k in range(K)])
        if not mask.all():
            h = h * mask
        total += _apply_term(filt, h, avail)
        used.append(filt)
    total *= mask
    if post is not None:
        total = fleet_run(post, total)
    learned = []
    max_shift = sc.limits.max_shift
    for k in range(K):
        warnings = list(design_warnings)
        learned.append(finish_shift(total[k], max_shift, "target", used, preview, warnings, mask))
    verdicts: list[Any] = []
    for lk in learned:  # the flyability guard, case by case (the runner's guard_learned)
        try:
            verdicts.append(guard_learned(sc, sc.target, ref, lk, "target", guard))
        except Exception as exc:  # that case stops here, as a single run would
            verdicts.append(exc)
    shifts = np.stack([lk.shift for lk in learned])
    truth = _truth_systems(cases, sc.target)
    pos_t = _fly(truth, ref.positions + shifts, ref.start)
    pos_n = _fly(truth, np.broadcast_to(ref.positions, (K, N, 3)), ref.start)
    conv = convergence_check(
        used, src_models, uncertainty=sc.learning.uncertainty, post=choice.post
    )
    conv_warning = []
    if not conv.holds:
        kind = "robust convergence condition" if conv.uncertainty else "convergence condition"
        conv_warning.append(
            f"target: the {kind} fails (quantity {conv.value:.4g} >= {conv.bound:g}, peak at "
            f"{conv.peak_hz:.3g} Hz): the learned shift may not reduce the error where the "
            "models are wrong"
        )
    out: list[RunResult | Exception] = []
    for k, c in enumerate(cases):
        if isinstance(verdicts[k], Exception):
            out.append(verdicts[k])
            continue
        meas_t = measure(pos_t[k], c.truth.noise_std, rngs[k])
        meas_n = measure(pos_n[k], c.truth.noise_std, rngs[k])
        truth = _linear_truth(c, c.target)
        fl_t = flight_on(ref, pos_t[k], learned[k].shift, vehicle=c.target, measured=meas_t,
                         model=truth, label="target")  # fmt: skip
        fl_n = flight_on(ref, pos_n[k], np.zeros((N, 3)), vehicle=c.target, measured=meas_n,
                         model=truth, label="target_nolearn")  # fmt: skip
        out.append(
            RunResult(
                scenario=c,
                target=fl_t,
                target_nolearn=fl_n,
                sources=flights[k],
                learned=learned[k],
                relay={},
                convergence=conv,
                warnings=list(learned[k].warnings) + conv_warning,
                weights=list(weights),
                robust={"target": choice},
                guard={"target": verdicts[k]},
            )
        )
    return out
