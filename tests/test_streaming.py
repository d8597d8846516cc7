"""The sample-by-sample learner gives the batch learner's numbers, in fixed memory.

Truth: :func:`pmol.transfer.combine_terms` on the same data (itself checked
against lifted matrices in ``test_laws.py``), for every inverse at leads 0, 1, 5
and "all", on the demo scenario and on a non-minimum-phase scenario with two
sources (3rd-order loops with an attitude lag: a ZOH zero near -3.5).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.lti import IDENTITY, ZeroPhaseFIR
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.scenario import load_builtin, parse_scenario, run_scenario
from pmol.transfer import (
    LiveSource,
    SourceTerm,
    StreamingLearner,
    StreamingTerm,
    combine_terms,
    design_term,
)
from pmol.validate import tomllib

from conftest import COUPLED, COUPLED_B, SEED_A, SEED_B

DT = 0.02


def _lag(wn: float, zeta: float, lag: float) -> str:
    num = [float(wn**2 * lag)]
    den = [float(v) for v in np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, lag])]
    return f"{{ num = {num}, den = {den} }}"


NMP_SCENARIO = f"""
name = "nmp-two-sources"
dt = 0.01
[reference]
waypoints = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, 1]]
shape = "minjerk"
segment_time = 1.2
final_hold = 1.0
[vehicles.T]
x = {_lag(6.0, 0.6, 20.0)}
y = {_lag(6.0, 0.6, 20.0)}
z = {_lag(5.0, 0.5, 20.0)}
[vehicles.A]
x = {_lag(4.0, 0.37, 25.0)}
y = {_lag(4.0, 0.37, 25.0)}
z = {_lag(4.0, 0.37, 25.0)}
[vehicles.B]
x = {_lag(5.0, 0.45, 15.0)}
y = {_lag(5.0, 0.45, 15.0)}
z = {_lag(5.0, 0.45, 15.0)}
[target]
vehicle = "T"
[[sources]]
vehicle = "A"
scale = [2.0, 0.5, 0.5]
lead = 1
weight = 0.6
[[sources]]
vehicle = "B"
scale = [1.0, 1.5, -1.0]
lead = 4
weight = 0.4
[learning]
law = "exact"
[truth]
noise_std = 0.001
seed = 3
"""


@pytest.fixture(scope="module")
def flown():
    """Both scenarios flown once: (scenario, the sources' measured errors and shifts)."""
    out = {}
    for key, sc in (
        ("demo", load_builtin("seed_unified")),
        ("nmp", parse_scenario(tomllib.loads(NMP_SCENARIO), source_file="<nmp>")),
    ):
        res = run_scenario(sc)
        out[key] = (sc, [(f.measured_error, f.shift) for f in res.sources])
    return out


def _stream(live: StreamingLearner, data, leads, N):
    """Push the sources in wall-clock order: source k's sample t arrives at wall time t - L_k.

    Checks on the way that the shift for the learner's sample ``wall`` is out once every
    source has delivered its sample ``wall + L_k`` (finite leads).
    """
    got = []
    finite = [max(L, 0) for L in leads if L is not None]
    ahead = max(finite) if finite else 0
    for wall in range(-ahead, N):
        for k, ((h, s), L) in enumerate(zip(data, leads, strict=True)):
            t = wall + (ahead if L is None else max(L, 0))
            if 0 <= t < N:
                got.extend(live.push(k, h[t], s[t]))
        if None not in leads and wall >= 0 and wall + ahead <= N - 1:
            assert len(got) >= wall + 1, (wall, len(got))
    got.extend(live.finish())
    return np.array(got)


def _case(flown, key, law, inverse, lead):
    sc, data = flown[key]
    q = ZeroPhaseFIR.lowpass(5.0, sc.dt) if key == "nmp" else IDENTITY
    leads = [lead] + [None if lead == "all" else lead + 3 for _ in data[1:]]
    leads = [None if L == "all" else L for L in leads]
    target = sc.vehicles[sc.target]
    srcs = [
        SourceTerm(sc.vehicles[sp.vehicle], sp.scale, h, s, sp.weight, L, f"source{sp.index}")
        for sp, (h, s), L in zip(sc.sources, data, leads, strict=True)
    ]
    kw = dict(q=q, max_shift=sc.limits.max_shift, inverse=inverse)
    batch = combine_terms(law, target, srcs, **kw)
    live = StreamingLearner.design(
        law,
        target,
        [LiveSource(s.model, s.scale, s.weight, s.available, s.name) for s in srcs],
        **kw,
    )
    return batch, live, data, leads, [f.inverse.method for f in batch.filters]


CASES = [("demo", inverse) for inverse in ("causal", "zpetc", "stable", "norm-optimal", "auto")] + [
    ("nmp", inverse) for inverse in ("zpetc", "stable", "norm-optimal", "auto")
]


@pytest.mark.parametrize("lead", [0, 1, 5, "all"])
@pytest.mark.parametrize("law", ["exact", "seed"])
@pytest.mark.parametrize("key,inverse", CASES, ids=[f"{k}-{i}" for k, i in CASES])
def test_streaming_equals_batch_for_every_inverse_and_lead(flown, key, inverse, law, lead):
    batch, live, data, leads, methods = _case(flown, key, law, inverse, lead)
    if inverse != "auto":
        assert set(methods) == {inverse}
    elif key == "nmp":
        assert set(methods) == {"norm-optimal"}  # what auto picks for a real loop
    N = batch.shift.shape[0]
    got = _stream(live, data, leads, N)
    assert got.shape == (N, 3)
    scale = max(1.0, float(np.abs(batch.shift).max()))
    np.testing.assert_allclose(got, batch.shift, rtol=0, atol=1e-10 * scale)
    assert live.saturated_samples == batch.saturated_samples
    assert tuple(live.warnings) == batch.warnings
    if lead == "all":  # the recorded terms keep their record and emit at finish
        assert any(k.endswith("record") for k in live.buffer_sizes())


@pytest.mark.parametrize("law", ["exact", "seed"])
@pytest.mark.parametrize("cutoff", [None, 3.0])
def test_streaming_equals_batch_for_two_live_sources(law, cutoff):
    A = VehicleModel.from_table("A", SEED_A, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    C = VehicleModel.from_table("C", COUPLED, DT)
    D = VehicleModel.from_table("D", COUPLED_B, DT)
    rd = Route([[0, 0, 0], [1, 0, 0], [1, 1, 1]], "minjerk", 0.8, 0.4).sample(DT).deviation()
    rng = np.random.default_rng(11)
    srcs = []
    for model, lam, lead in ((A, np.array([2.0, 0.5, 0.5]), 1), (C, np.array([1.0, -1.0, 2]), 4)):
        h = rd * lam - model.discrete.run(rd * lam) + 1e-3 * rng.normal(size=rd.shape)
        s = 0.02 * rng.normal(size=rd.shape)
        srcs.append(SourceTerm(model, lam, h, s, 0.5, lead, model.name))
    q = ZeroPhaseFIR.lowpass(cutoff, DT) if cutoff else ZeroPhaseFIR(np.ones(1))
    for tgt in (B, D):
        batch = combine_terms(law, tgt, srcs, q=q, max_shift=0.3)
        terms = [
            StreamingTerm(
                design_term(law, tgt, s.model, s.scale, weight=s.weight, q=q), s.available
            )
            for s in srcs
        ]
        live = StreamingLearner(terms, max_shift=0.3)
        got = _stream(live, [(s.h, s.s) for s in srcs], [s.available for s in srcs], len(rd))
        np.testing.assert_allclose(got, batch.shift, rtol=0, atol=1e-10)
        assert live.saturated_samples == batch.saturated_samples


def test_streaming_with_a_missing_axis_and_a_causal_post_filter_equals_batch():
    from pmol.transfer import CausalLowpass

    table = {"x": SEED_A["x"], "y": SEED_A["y"], "identification": {"not_identified": ["z"]}}
    A = VehicleModel.from_table("A", table, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    rd = Route([[0, 0, 0], [1, 0, 0], [1, 1, 1]], "minjerk", 0.8, 0.4).sample(DT).deviation()
    rng = np.random.default_rng(2)
    h = rd - B.discrete.run(rd) + 1e-3 * rng.normal(size=rd.shape)
    s = 0.01 * rng.normal(size=rd.shape)
    post = CausalLowpass(4.0, DT).system
    q = ZeroPhaseFIR.lowpass(6.0, DT)
    for lead in (0, 3):
        src = SourceTerm(A, np.ones(3), h, s, 1.0, lead, "A")
        batch = combine_terms("exact", B, [src], q=q, post=post, max_shift=0.2)
        assert not batch.axes[2] and np.all(batch.shift[:, 2] == 0)
        live = StreamingLearner.design(
            "exact", B, [LiveSource(A, np.ones(3), 1.0, lead, "A")], q=q, post=post, max_shift=0.2
        )
        got = _stream(live, [(h, s)], [lead], len(rd))
        np.testing.assert_allclose(got, batch.shift, rtol=0, atol=1e-10)
        assert tuple(live.warnings) == batch.warnings


def test_streaming_leads_are_checked_and_all_means_recorded():
    A = VehicleModel.from_table("A", SEED_A, DT)
    filt = design_term("exact", A, A, np.ones(3))
    for bad in (1.5, "some", True):
        with pytest.raises(InputError, match="available"):
            StreamingTerm(filt, bad)
    assert StreamingTerm(filt, "all").available is None
    term = StreamingTerm(filt, 2)
    with pytest.raises(InputError, match="push"):
        term.push([1.0, 2.0], [0.0, 0.0, 0.0])
    term.finish()
    with pytest.raises(InputError, match="finish"):
        term.push(np.zeros(3), np.zeros(3))


def test_streaming_zero_lead_is_late_like_the_batch():
    A = VehicleModel.from_table("A", SEED_A, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    rd = Route([[0, 0, 0], [1, 0, 0], [1, 1, 1]], "minjerk", 0.8, 0.4).sample(DT).deviation()
    h = rd - A.discrete.run(rd)
    src = SourceTerm(A, np.ones(3), h, np.zeros_like(h), 1.0, 0, "A")
    batch = combine_terms("exact", B, [src])
    live = StreamingLearner([StreamingTerm(design_term("exact", B, A, np.ones(3)), 0)])
    got = []
    for t in range(len(rd)):
        got.extend(live.push(0, h[t], np.zeros(3)))
        assert len(got) == t + 1  # with lead 0 the shift for sample t is out at t
    got.extend(live.finish())
    np.testing.assert_allclose(np.array(got), batch.shift, atol=1e-10)


def _nmp(name: str, wn: float, zeta: float, lag: float, dt: float = 0.01) -> VehicleModel:
    e = {"num": [wn**2 * lag], "den": list(np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, lag]))}
    return VehicleModel.from_table(name, {"x": e, "y": e, "z": e}, dt)


@pytest.mark.parametrize("inverse", ["zpetc", "stable", "norm-optimal"])
@pytest.mark.parametrize("law", ["exact", "seed"])
def test_streaming_buffers_do_not_grow(inverse, law):
    """Every buffer's length is the same after 1 000 and after 10 000 samples, and small."""
    T, A = _nmp("T", 6.0, 0.6, 20.0), _nmp("A", 4.0, 0.37, 25.0)
    q = ZeroPhaseFIR.lowpass(5.0, 0.01)
    live = StreamingLearner.design(
        law, T, [LiveSource(A, np.ones(3), 1.0, 7)], q=q, inverse=inverse, max_shift=5.0
    )
    rng = np.random.default_rng(0)
    h = 1e-3 * rng.normal(size=(1000, 3))
    z = np.zeros(3)
    sizes = []
    emitted = 0
    for t in range(10_000):
        emitted += len(live.push(0, h[t % 1000], z))
        if t + 1 in (1000, 10_000):
            sizes.append(live.buffer_sizes())
    assert sizes[0] == sizes[1]
    assert max(sizes[1].values()) <= 2 * q.half + 8  # rings sized by the filters' previews
    assert emitted == 10_000 - 7  # the lead: sample t is out once sample t + 7 is in


@pytest.mark.slow
def test_a_million_samples_in_constant_memory():
    """10^6 samples through the norm-optimal receding law (NMP loop, Q, lead 5).

    The buffers' lengths are checked every 10^5 samples; the Python heap is
    traced (tracemalloc) over 5 000 samples near the start and near the end: a
    buffer that grows by even one byte per sample would show 5 kB there.
    """
    T, A = _nmp("T", 6.0, 0.6, 20.0), _nmp("A", 4.0, 0.37, 25.0)
    live = StreamingLearner.design(
        "exact",
        T,
        [LiveSource(A, np.ones(3), 1.0, 5)],
        q=ZeroPhaseFIR.lowpass(5.0, 0.01),
        inverse="norm-optimal",
        max_shift=5.0,
    )
    k = np.arange(10_000)[:, None]  # a periodic error, repeated: smooth across the wrap
    h = 0.02 * np.sin(2 * np.pi * k * np.array([1, 3, 7]) / 10_000)
    z = np.zeros(3)
    n = 1_000_000
    windows = {10_000: None, n - 5_000: None}
    sizes = set()
    emitted = 0
    t = 0
    while t < n:
        if t in windows:
            tracemalloc.start()
            start = tracemalloc.get_traced_memory()[0]
            for _ in range(5_000):
                emitted += len(live.push(0, h[t % 10_000], z))
                t += 1
            current, peak = tracemalloc.get_traced_memory()
            tracemalloc.stop()
            windows[t - 5_000] = (current - start, peak - start)
            continue
        emitted += len(live.push(0, h[t % 10_000], z))
        t += 1
        if t % 100_000 == 0:
            sizes.add(tuple(sorted(live.buffer_sizes().items())))
    assert len(sizes) == 1  # the same buffer lengths at every checkpoint
    assert max(v for _, v in next(iter(sizes))) <= 60
    assert emitted == n - 5
    for growth, peak in windows.values():
        assert growth < 2_000 and peak < 20_000, windows
    assert live.saturated_samples == 0
    assert not any("non-finite" in w for w in live.warnings)
