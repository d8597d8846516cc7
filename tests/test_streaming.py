"""The sample-by-sample learner gives the batch learner's numbers."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.lti.zerophase import ZeroPhaseFIR
from pmol.models.vehicle import VehicleModel
from pmol.references.routes import Route
from pmol.transfer.laws import SourceTerm, design_term, learn_shift
from pmol.transfer.streaming import StreamingLearner, StreamingTerm

from conftest import COUPLED, COUPLED_B, SEED_A, SEED_B

DT = 0.02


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
        batch = learn_shift(law, tgt, srcs, q=q, max_shift=0.3)
        terms = [
            StreamingTerm(
                design_term(law, tgt, s.model, s.scale, weight=s.weight, q=q), s.available
            )
            for s in srcs
        ]
        live = StreamingLearner(terms, max_shift=0.3)
        got = []
        N = rd.shape[0]
        # the sources fly ahead of the target: source k's sample t arrives at wall time t - lead
        for wall in range(-max(s.available for s in srcs), N):
            for k, s in enumerate(srcs):
                t = wall + s.available
                if 0 <= t < N:
                    got.extend(live.push(k, s.h[t], s.s[t]))
            # the shift for the target's sample `wall` must be out by now
            if 0 <= wall < N - 1 and cutoff is None:
                assert len(got) >= wall + 1
        got.extend(live.finish())
        got = np.array(got)
        assert got.shape == (N, 3)
        np.testing.assert_allclose(got, batch.shift, rtol=0, atol=1e-10)
        assert live.saturated_samples == batch.saturated_samples


def test_streaming_needs_a_finite_lead():
    A = VehicleModel.from_table("A", SEED_A, DT)
    with pytest.raises(InputError, match="available"):
        StreamingTerm(design_term("exact", A, A, np.ones(3)), None)


def test_streaming_zero_lead_is_late_like_the_batch():
    A = VehicleModel.from_table("A", SEED_A, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    rd = Route([[0, 0, 0], [1, 0, 0], [1, 1, 1]], "minjerk", 0.8, 0.4).sample(DT).deviation()
    h = rd - A.discrete.run(rd)
    src = SourceTerm(A, np.ones(3), h, np.zeros_like(h), 1.0, 0, "A")
    batch = learn_shift("exact", B, [src])
    live = StreamingLearner([StreamingTerm(design_term("exact", B, A, np.ones(3)), 0)])
    got = []
    for t in range(len(rd)):
        got.extend(live.push(0, h[t], np.zeros(3)))
        assert len(got) == t + 1  # with lead 0 the shift for sample t is out at t
    got.extend(live.finish())
    np.testing.assert_allclose(np.array(got), batch.shift, atol=1e-10)
