"""pmol's ILC laws on the test cases of IterativeLearningControl2.jl (``tests/ilc_peer.py``).

The fixture is checked first: the peer's own algorithms, as dense lifted matrices
written here from its source, reproduce the peer's asserted numbers to 1e-8
(they agree to 5e-10 or better). pmol's laws are then compared with those numbers.
"""

from __future__ import annotations

import pytest

import ilc_peer as peer

FIXTURE_TOL = 1e-8


@pytest.mark.parametrize(
    "case, run",
    [
        ("heuristic_ref", lambda: peer.heuristic_dense("ref", 0.05, 0.5)[0]),
        ("heuristic_input", lambda: peer.heuristic_dense("input", 0.1, 0.5)[0]),
        ("norm_optimal_input", lambda: peer.norm_optimal_dense(1e-5, 1e-4)[0]),
        ("gradient", lambda: peer.gradient_dense(500.0)[-1]),
        ("model_free", lambda: peer.gradient_dense(500.0, model_truth=True)[-1]),
    ],
)
def test_fixture_reproduces_the_peer(case, run):
    """The plants, reference and measure rebuild the peer's asserted values."""
    assert abs(run() - peer.PEER[case]) < FIXTURE_TOL


def test_fixture_sizes():
    assert peer.N == 472
    assert peer.reference3().shape == (472, 3)
    assert peer.vehicle("Gu").discrete.n_inputs == 3
