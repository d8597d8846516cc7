"""Learning from the learner's own flight (the same model): exact, even where T_k^-1 is unstable."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import LearningError
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.transfer import SourceTerm, combine_terms, design_term

from conftest import SEED_A, SEED_B

DT = 0.01
# a stable closed loop whose open loop G = P (1 - P)^-1 = 4 (s + 1) / (s (s - 1)) is unstable
UNSTABLE_OPEN = {a: {"num": [4.0, 4.0], "den": [1.0, 3.0, 4.0]} for a in "xyz"}


def _flight(model: VehicleModel, scale=(1.0, 1.0, 1.0)):
    r = Route([[0, 0, 0], [1, 0.5, 0.2], [0, 1, 0.4]], "minjerk", 1.5, 1.0).sample(DT)
    dev = r.deviation() * np.asarray(scale)
    h = dev - model.discrete.run(dev)
    return r.deviation(), h


@pytest.mark.parametrize("table", [SEED_B, UNSTABLE_OPEN])
def test_self_transfer_is_exact_with_the_learners_own_model(table):
    m = VehicleModel.from_table("V", table, DT)
    ref, h = _flight(m, scale=(2.0, 2.0, 2.0))
    term = SourceTerm(m, np.array([2.0, 2.0, 2.0]), h, np.zeros_like(h), 1.0, None, "self")
    s = combine_terms("exact", m, [term]).shift
    err = ref - m.discrete.run(ref + s)
    assert np.abs(err[1:]).max() < 1e-9


def test_the_shortcut_equals_the_general_chain_where_both_exist():
    a = VehicleModel.from_table("A", SEED_A, DT)
    short = design_term("exact", a, a, np.ones(3))
    assert any("learner's" in n for n in short.notes)
    # the same loop in other state coordinates takes the general path T~ Lambda^-1 T~_k^-1
    A, B, C, D = a.continuous
    T = np.eye(A.shape[0]) + 0.3 * np.random.default_rng(0).standard_normal(A.shape)
    Ti = np.linalg.inv(T)
    c = VehicleModel("C", None, DT, continuous=(T @ A @ Ti, T @ B, C @ Ti, D))
    general = design_term("exact", a, c, np.ones(3))
    assert not any("learner's" in n for n in general.notes)
    f = np.linspace(0.01, 45, 60)
    (Hs, Ss), (Hg, Sg) = short.frequency_maps(f), general.frequency_maps(f)
    np.testing.assert_allclose(Hs, Hg, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(Ss, Sg, rtol=1e-6, atol=1e-8)


def test_a_source_with_an_unstable_open_loop_cannot_teach_another_vehicle_and_says_why():
    src = VehicleModel.from_table("R", UNSTABLE_OPEN, DT)
    b = VehicleModel.from_table("B", SEED_B, DT)
    with pytest.raises(LearningError, match="open loop of source 'R' is unstable.*own flights"):
        design_term("exact", b, src, np.ones(3))
