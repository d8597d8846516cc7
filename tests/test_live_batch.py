"""Live = batch: the live nodes (learner, relay, target, sources) give the batch run's
shifts and flights to 1e-9 on the demo and on a non-minimum-phase scenario with four
sources (one a relay learning from two others), on a virtual clock."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.live import virtual_fleet
from pmol.scenario import load_builtin, parse_scenario, run_scenario

pytest.importorskip("msgpack")


def lag(wn: float, zeta: float, p: float) -> dict:
    """A 2nd-order loop with an attitude lag ``p`` (rad/s): non-minimum phase sampled."""
    e = {"num": [wn * wn * p], "den": np.convolve([1, 2 * zeta * wn, wn * wn], [1, p]).tolist()}
    return {"x": e, "y": e, "z": e}


NMP4 = {
    "name": "nmp4",
    "dt": 0.01,
    "reference": {
        "waypoints": [[0, 0, 1], [1, 0, 1], [1, 1, 1.5], [0, 1, 1]],
        "shape": "minjerk",
        "segment_time": 1.5,
        "final_hold": 1.0,
    },
    "vehicles": {
        "T": lag(6.0, 0.6, 20.0),
        "A": lag(4.0, 0.37, 20.0),
        "B": lag(5.0, 0.5, 25.0),
        "C": lag(7.0, 0.7, 15.0),
        "D": lag(4.5, 0.45, 30.0),
    },
    "target": {"vehicle": "T"},
    "sources": [
        {
            "name": "alpha",
            "vehicle": "A",
            "scale": [2, 0.5, 0.5],
            "start": [5, 0, 0],
            "lead": 20,
            "weight": 0.3,
        },
        {
            "name": "bravo",
            "vehicle": "B",
            "scale": [1, -1, 2],
            "start": [0, 5, 0],
            "lead": 15,
            "weight": 0.2,
        },
        {
            "name": "charlie",
            "vehicle": "C",
            "scale": [0.5, 2, 1],
            "start": [-5, 0, 0],
            "lead": 25,
            "weight": 0.3,
        },
        {
            "name": "delta",
            "vehicle": "D",
            "scale": [1, 1, 1],
            "start": [0, -5, 0],
            "lead": 10,
            "weight": 0.2,
            "learns_from": [0, 2],
        },
    ],
    "learning": {"law": "exact", "robust_filter": {"kind": "none"}},
    "limits": {"max_shift": 2.0},
}


def _check(fleet, batch, relays=()):
    tgt = fleet.target
    assert tgt._has.all()  # every shift in time for its sample
    np.testing.assert_allclose(tgt._shifts, batch.target.shift, rtol=0, atol=1e-9)
    h = tgt.history()
    np.testing.assert_allclose(h["shift"], batch.target.shift, rtol=0, atol=1e-9)
    np.testing.assert_allclose(h["pos"], batch.target.pos, rtol=0, atol=1e-9)
    for k in range(len(batch.sources)):
        node = fleet.vehicles[batch.scenario.sources[k].name]
        np.testing.assert_allclose(node.history()["pos"], batch.sources[k].pos, rtol=0, atol=1e-9)
    for k in relays:
        node = fleet.vehicles[batch.scenario.sources[k].name]
        assert node._has.all()
        np.testing.assert_allclose(
            node.history()["shift"], batch.sources[k].shift, rtol=0, atol=1e-9
        )
    assert fleet.learner.drops.total == 0 and tgt.drops.total == 0


def test_live_equals_batch_on_the_demo():
    sc = load_builtin("seed_unified")
    batch = run_scenario(sc)
    # limits above what the learned shift needs: the governor passes it through
    fleet = virtual_fleet(sc, max_speed=10.0, max_accel=500.0).run()
    _check(fleet, batch)


def test_live_equals_batch_non_minimum_phase_four_sources_with_a_relay():
    sc = parse_scenario(NMP4)
    batch = run_scenario(sc, guard="warn")
    assert batch.metrics()["inverse"] == ["norm-optimal"]  # what auto picks for these loops
    fleet = virtual_fleet(sc, max_speed=50.0, max_accel=5e4)
    sizes = []
    fleet.bus.call_at(
        3.0, lambda bus: sizes.append(fleet.learner._learners[-1].streaming.buffer_sizes())
    )
    fleet.bus.call_at(
        6.0, lambda bus: sizes.append(fleet.learner._learners[-1].streaming.buffer_sizes())
    )
    fleet.run()
    _check(fleet, batch, relays=[3])
    assert sizes[0] == sizes[1]  # the learner's buffers do not grow with the flight
