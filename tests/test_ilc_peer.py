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


# -- pmol's laws on the peer's cases ------------------------------------------------------

#: pmol's law, parameters and entry for each peer case; "equal" cases are the same
#: algorithm (to 1e-6), the others a pmol law that must equal or beat the peer's number
PMOL_CASES = {
    "gradient": ("input", dict(law="gradient", beta=500.0, trials=10), "equal"),
    "model_free": ("input", dict(law="model-free", alpha=1.0, beta=500.0, trials=10), "equal"),
    "norm_optimal_input": (
        "input",
        dict(law="norm-optimal", rho=1e-5, lam=1e-4, trials=5),
        "equal",
    ),
    # the peer's Q (forward-backward first-order lag, tau 0.05 s) has no pmol twin; pmol's
    # inverse without Q, and with a 2 Hz zero-phase Q
    "heuristic_ref": ("setpoint", dict(law="inverse", gamma=0.5, trials=5), "beat"),
    # Gu has a zero at z = 1 (the PID's integrator): the finite-trial inverse
    "heuristic_input": ("input", dict(law="inverse", gamma=0.5, trials=5), "beat"),
}


def run_pmol(case: str, **extra):
    from pmol.ilc import run_trials

    entry, kw, _ = PMOL_CASES[case]
    kw = {**kw, **extra}
    r = peer.reference3()
    if entry == "input":
        truth = (peer.vehicle("Gr", True), peer.vehicle("Gu", True))
        return run_trials(truth, peer.vehicle("Gu"), r, entry="input", **kw)
    return run_trials(peer.vehicle("Gr", True), peer.vehicle("Gr"), r, **kw)


@pytest.mark.parametrize("case", list(PMOL_CASES))
def test_pmol_on_the_peer_cases(case):
    res = run_pmol(case)
    got = peer.error_norm(res.errors[-1])
    if PMOL_CASES[case][2] == "equal":
        assert abs(got - peer.PEER[case]) < 1e-6
    else:
        assert got <= peer.PEER[case]
    # every trial lowers the error, as the peer's tests assert for its laws
    norms = [peer.error_norm(e) for e in res.errors]
    assert all(b < a for a, b in zip(norms, norms[1:], strict=False))


def test_pmol_model_free_flies_two_probes_per_trial():
    res = run_pmol("model_free")
    assert res.probe_flights == 20


def test_pmol_heuristic_ref_with_a_zero_phase_q_beats_the_peer():
    res = run_pmol("heuristic_ref", q=2.0)
    assert peer.error_norm(res.errors[-1]) <= peer.PEER["heuristic_ref"]


def test_pmol_gradient_equals_the_dense_peer_every_trial():
    res = run_pmol("gradient")
    dense = peer.gradient_dense(500.0)
    got = [peer.error_norm(e) for e in res.errors]
    assert max(abs(a - b) for a, b in zip(got, dense, strict=True)) < 1e-9
