"""The learning laws against lifted computations and against zero-error truth."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError, LearningError
from pmol.lti import ZeroPhaseFIR
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.transfer import SourceTerm, apply_term, combine_terms, design_term

from conftest import COUPLED, COUPLED_B, SEED_A, SEED_B
from lifted import exact_law, seed_law

DT = 0.02
BOX = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, 1]]


def _route(shape="minjerk", seg=0.8, hold=0.6):
    return Route(BOX, shape, seg, hold).sample(DT).deviation()


def _models(*tabs, dt=DT):
    return [VehicleModel.from_table(n, t, dt) for n, t in tabs]


def _source_flight(model, rd, lam, s=None):
    """Fly the source on ``Lambda r_d`` with shift ``s``; returns (h, s)."""
    s = np.zeros_like(rd) if s is None else s
    rk = rd * lam
    y = model.discrete.run(rk + s)
    return rk - y, s


@pytest.mark.parametrize("law", ["exact", "seed"])
@pytest.mark.parametrize(
    "pair", [("A", "B"), ("B", "A"), ("C", "D"), ("D", "C"), ("A", "A")], ids=str
)
def test_law_recursion_matches_lifted_formula(law, pair, tables):
    src_tab, tgt_tab = tables[pair[0]], tables[pair[1]]
    src, tgt = _models((pair[0], src_tab), (pair[1], tgt_tab))
    rd = _route(seg=0.5, hold=0.3)  # 111 samples: lifted matrices of 333 x 333
    lam = np.array([2.0, 0.5, -1.5])
    rng = np.random.default_rng(5)
    h, _ = _source_flight(src, rd, lam)
    h = h + 1e-3 * rng.normal(size=h.shape)  # measured error: not exactly consistent
    s = 0.05 * rng.normal(size=h.shape)  # the source's own shift
    filt = design_term(law, tgt, src, lam)
    got = apply_term(filt, h, s, available=None)
    ref = (exact_law if law == "exact" else seed_law)(tgt_tab, src_tab, DT, lam, h, s)
    scale = np.abs(ref).max()
    # every sample but the last, which moves no output inside the record: it is held
    np.testing.assert_allclose(got[:-1], ref[:-1], rtol=0, atol=1e-8 * scale)
    np.testing.assert_array_equal(got[-1], got[-2])


@pytest.mark.parametrize(
    "case",
    ["identical", "pure-scaling", "other-dynamics", "step-route", "coupled", "coupled-scaled"],
)
def test_exact_law_gives_zero_error_from_t1(case, tables):
    names = {
        "identical": ("A", "A"),
        "pure-scaling": ("A", "A"),
        "other-dynamics": ("A", "B"),
        "step-route": ("A", "B"),
        "coupled": ("C", "D"),
        "coupled-scaled": ("D", "C"),
    }[case]
    src, tgt = _models((names[0], tables[names[0]]), (names[1], tables[names[1]]))
    lam = (
        np.ones(3)
        if case in ("identical", "other-dynamics", "coupled")
        else np.array([2.0, 0.5, 0.5])
    )
    rd = _route("step" if case == "step-route" else "minjerk")
    h, s = _source_flight(src, rd, lam)
    res = combine_terms("exact", tgt, [SourceTerm(src, lam, h, s, 1.0, 1, "k")])
    err = rd - tgt.discrete.run(rd + res.shift)
    base = rd - tgt.discrete.run(rd)
    assert np.abs(base[1:]).max() > 0.05  # there is something to learn
    # zero error from the first sample a shift can reach (t_1) on; rounding only
    assert np.abs(err[1:]).max() < 1e-9 * max(1.0, np.abs(res.shift).max())
    if case == "step-route":
        # the step's error at t_0 cannot be changed by any shift
        np.testing.assert_allclose(err[0], rd[0])
        assert np.abs(res.shift).max() > 100  # the exact inverse of a step is huge: say so


def test_seed_law_is_exact_for_identical_vehicles_and_approximate_otherwise():
    A, B = _models(("A", SEED_A), ("B", SEED_B))
    rd = _route()
    lam = np.array([2.0, 0.5, 0.5])
    h, s = _source_flight(A, rd, lam)
    same = combine_terms("seed", A, [SourceTerm(A, lam, h, s, 1.0, 1, "k")]).shift
    assert np.abs(rd - A.discrete.run(rd + same))[1:].max() < 1e-9
    other = combine_terms("seed", B, [SourceTerm(A, lam, h, s, 1.0, 1, "k")]).shift
    e = rd - B.discrete.run(rd + other)
    e0 = rd - B.discrete.run(rd)
    ratio = np.sqrt((e**2).sum() / (e0**2).sum())
    # the high-gain approximation T ~ G^-1 does not hold at these bandwidths
    assert 0.1 < ratio < 0.8


def test_sign_of_L_printed_sign_doubles_the_error():
    (A,) = _models(("A", SEED_A))
    rd = _route()
    h, s = _source_flight(A, rd, np.ones(3))
    filt = design_term("seed", A, A, np.ones(3))
    # our L = +alpha P^-1 = -alpha F^-1: zero error after one application
    good = apply_term(filt, h, s, None)
    assert np.abs(rd - A.discrete.run(rd + good))[1:].max() < 1e-9
    # the sign printed in the seed's eq. (6), L = +alpha F^-1 = -alpha P^-1: the law is
    # linear, so flipping L is feeding it -h
    bad = apply_term(filt, -h, s, None)
    e = rd - A.discrete.run(rd + bad)
    np.testing.assert_allclose(e[1:], 2 * h[1:], atol=1e-9)


def test_relay_uses_the_alpha_s_term():
    """Source 1 learns from source 0 and teaches the target: s_k enters the law."""
    A, B = _models(("A", SEED_A), ("B", SEED_B))
    C = VehicleModel.from_table("C", COUPLED, DT)
    rd = _route()
    lam0, lam1 = np.array([2.0, 0.5, 0.5]), np.array([1.0, 1.5, 1.0])
    h0, s0 = _source_flight(A, rd, lam0)
    # source 1 (vehicle C) learns from source 0 with the relative scale lam0 / lam1
    s1 = combine_terms("exact", C, [SourceTerm(A, lam0 / lam1, h0, s0, 1.0, 2, "0")]).shift
    assert np.abs(s1).max() > 0.05
    h1, _ = _source_flight(C, rd, lam1, s1)
    # source 1 tracks its own route: its error is (numerically) zero from t_1 on
    assert np.abs(h1[1:]).max() < 1e-9
    for law in ("exact", "seed"):
        tgt = combine_terms(law, B, [SourceTerm(C, lam1, h1, s1, 1.0, 1, "1")]).shift
        # with h1 ~ 0 everything the target learns comes through alpha s_k
        without_s = combine_terms(law, B, [SourceTerm(C, lam1, h1, 0 * s1, 1.0, 1, "1")]).shift
        assert np.abs(without_s).max() < 1e-6
        if law == "exact":
            assert np.abs(rd - B.discrete.run(rd + tgt))[1:].max() < 1e-9
        else:
            ratio = np.linalg.norm(rd - B.discrete.run(rd + tgt)) / np.linalg.norm(
                rd - B.discrete.run(rd)
            )
            assert ratio < 1.0


def test_two_sources_with_half_weights():
    A, B = _models(("A", SEED_A), ("B", SEED_B))
    D = VehicleModel.from_table("D", COUPLED_B, DT)
    rd = _route()
    lamA, lamD = np.array([2.0, 0.5, 0.5]), np.array([0.5, 1.0, 2.0])
    hA, sA = _source_flight(A, rd, lamA)
    hD, sD = _source_flight(D, rd, lamD)
    terms = [SourceTerm(A, lamA, hA, sA, 0.5, 1, "A"), SourceTerm(D, lamD, hD, sD, 0.5, 3, "D")]
    both = combine_terms("exact", B, terms).shift
    assert np.abs(rd - B.discrete.run(rd + both))[1:].max() < 1e-9
    # each term is an estimate of the same shift: the sum of halves equals either alone
    alone = combine_terms("exact", B, [SourceTerm(A, lamA, hA, sA, 1.0, 1, "A")]).shift
    np.testing.assert_allclose(both, alone, atol=1e-9)
    # weights that do not sum to one give a shift that is off by their sum
    doubled = combine_terms(
        "exact",
        B,
        [SourceTerm(A, lamA, hA, sA, 1.0, 1, "A"), SourceTerm(D, lamD, hD, sD, 1.0, 3, "D")],
    ).shift
    np.testing.assert_allclose(doubled, 2 * alone, atol=1e-9)


@pytest.mark.parametrize("law", ["exact", "seed"])
@pytest.mark.parametrize("lead,cutoff", [(1, None), (3, None), (2, 4.0), (30, 4.0)])
def test_preview_rule_shift_ignores_samples_beyond_lead(law, lead, cutoff):
    A, B = _models(("A", SEED_A), ("B", SEED_B))
    rd = _route()
    lam = np.array([2.0, 0.5, 0.5])
    h, s = _source_flight(A, rd, lam)
    s = s + 0.01 * np.sin(np.arange(len(s)))[:, None]
    q = ZeroPhaseFIR.lowpass(cutoff, DT) if cutoff else ZeroPhaseFIR(np.ones(1))
    filt = design_term(law, B, A, lam, q=q)
    base = apply_term(filt, h, s, lead)
    assert np.all(np.isfinite(base))
    rng = np.random.default_rng(7)
    for t in (0, 17, 60, len(rd) - lead - 2):
        h2, s2 = h.copy(), s.copy()
        h2[t + lead + 1 :] += rng.normal(size=h2[t + lead + 1 :].shape)
        s2[t + lead + 1 :] += rng.normal(size=s2[t + lead + 1 :].shape)
        moved = apply_term(filt, h2, s2, lead)
        np.testing.assert_array_equal(moved[: t + 1], base[: t + 1])
        # and the last sample it may use does reach it (the rule is not too strict)
        h3 = h.copy()
        h3[t + min(lead, filt.preview_needed)] += 1.0
        assert np.any(apply_term(filt, h3, s, lead)[t] != base[t])


def test_zero_lead_is_refused_gracefully_with_a_bounded_late_shift():
    A, B = _models(("A", SEED_A), ("B", SEED_B))
    rd = _route()
    h, s = _source_flight(A, rd, np.ones(3))
    res = combine_terms("exact", B, [SourceTerm(A, np.ones(3), h, s, 1.0, 0, "A")])
    assert any("1 sample(s) late" in w for w in res.warnings)
    assert np.all(np.isfinite(res.shift))
    e = rd - B.discrete.run(rd + res.shift)
    e0 = rd - B.discrete.run(rd)
    assert np.linalg.norm(e) < np.linalg.norm(e0)  # still helps, one sample late


def _lagged(wn=4.0, zeta=0.37, lag=20.0):
    e = {"num": [wn**2 * lag], "den": list(np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, lag]))}
    return {"x": e, "y": e, "z": e}


def test_non_minimum_phase_target_causal_refused_auto_bounded_and_accurate():
    dt = 0.01
    nmp = VehicleModel.from_table("N", _lagged(6.0, 0.6, 20.0), dt)
    A = VehicleModel.from_table("A", _lagged(4.0, 0.37, 25.0), dt)
    assert np.max(np.abs(nmp.transmission_zeros())) > 3  # the sampling zero near -3.5
    with pytest.raises(LearningError, match="non-minimum phase"):
        design_term("exact", nmp, A, np.ones(3), inverse="causal")
    rd = Route(BOX, "minjerk", 1.5, 1.5).sample(dt).deviation()
    lam = np.array([2.0, 0.5, 0.5])
    h, s = _source_flight(A, rd, lam)
    e0 = np.linalg.norm((rd - nmp.discrete.run(rd))[1:])
    cases = {
        "stable": ((None, 1e-3), (40, 1e-3)),
        "norm-optimal": ((None, 1e-3), (40, 1e-3), (1, 0.05), (0, 0.1)),
        "auto": ((None, 1e-3), (40, 1e-3), (1, 0.05), (0, 0.1)),
    }
    for method, leads in cases.items():
        for lead, bound in leads:
            res = combine_terms(
                "exact", nmp, [SourceTerm(A, lam, h, s, 1.0, lead, "A")], inverse=method
            )
            assert np.all(np.isfinite(res.shift))
            e = np.linalg.norm((rd - nmp.discrete.run(rd + res.shift))[1:])
            # ample preview: below 0.1 % of the no-learning error (issue 3); one sample: bounded
            assert e < bound * e0, (method, lead, e / e0)
    # the stable inverse truncated at one sample of preview stays bounded but is worse than
    # not learning at all (measured 78 x the no-learning error): why auto does not pick it
    res = combine_terms("exact", nmp, [SourceTerm(A, lam, h, s, 1.0, 1, "A")], inverse="stable")
    e = np.linalg.norm((rd - nmp.discrete.run(rd + res.shift))[1:])
    assert np.all(np.isfinite(res.shift)) and np.abs(res.shift).max() < 100.0
    assert e > 10 * e0


def test_saturation_and_bad_arguments():
    A, B = _models(("A", SEED_A), ("B", SEED_B))
    rd = _route("step")
    h, s = _source_flight(A, rd, np.ones(3))
    res = combine_terms("exact", B, [SourceTerm(A, np.ones(3), h, s, 1.0, 1, "A")], max_shift=0.5)
    assert np.abs(res.shift).max() <= 0.5
    assert res.saturated_samples > 0 and np.abs(res.raw).max() > 0.5
    assert any("saturated" in w for w in res.warnings)
    with pytest.raises(InputError, match="learning.law"):
        design_term("magic", B, A, np.ones(3))
    with pytest.raises(InputError, match="non-zero"):
        design_term("exact", B, A, [1.0, 0.0, 1.0])
