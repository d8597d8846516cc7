"""Every fault of the live link, on a virtual clock: limits hold at every sample, the shift
ramps, the nodes count what they dropped, and the learner never invents data.

The nodes are the real ones (:class:`pmol.live.LearnerNode`, :class:`pmol.live.VehicleNode`) on the
in-process :class:`~pmol.live.VirtualBus`; faults are injected on the link. Three
independent truths: the batch run (the learner's published shifts must equal its
learned shift), a replay of the governor on what the target received (its flown shift
must equal it), and the limits recomputed from the flown setpoint (zero tolerance).
"""

from __future__ import annotations

import numpy as np
import pytest

from pmol.limits import setpoint_quantities
from pmol.live import (
    Fault,
    FaultPlan,
    KeyRing,
    LearnerNode,
    Packet,
    Sender,
    decode,
    development_keys,
    encode,
    live_names,
    make_governor,
    parse_key,
    virtual_fleet,
)
from pmol.scenario import parse_scenario, run_scenario

pytest.importorskip("msgpack")

A = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
B = {"num": [36.0], "den": [1.0, 7.2, 36.0]}
LIMITS = {"max_shift": 1.0, "max_speed": 4.0, "max_accel": 60.0}
SCENARIO = {
    "name": "faults",
    "dt": 0.01,
    "reference": {
        "waypoints": [[4, 0, 0], [5, 0, 0], [5, 2, 0], [4, 2, 1]],
        "shape": "minjerk",
        "segment_time": 1.5,
        "final_hold": 1.0,
    },
    "vehicles": {"A": {"x": A, "y": A, "z": A}, "B": {"x": B, "y": B, "z": B}},
    "target": {"vehicle": "B"},
    "sources": [
        {"vehicle": "A", "scale": [2, 0.5, 0.5], "start": [0, 0, 0], "lead": 1, "weight": 1.0}
    ],
    "learning": {"law": "exact", "robust_filter": {"kind": "lowpass", "cutoff_hz": 5.0}},
    "limits": LIMITS,
}
EPOCH = 1.0
DT = 0.01


@pytest.fixture(scope="module")
def sc():
    return parse_scenario(SCENARIO)


@pytest.fixture(scope="module")
def batch_shift(sc):
    """What the learner must publish: the batch's learned shift, saturated at max_shift."""
    raw = run_scenario(sc).learned.raw
    return np.clip(raw, -LIMITS["max_shift"], LIMITS["max_shift"])


def fly(sc, faults=(), *, until=None, setup=None, keys=None):
    fleet = virtual_fleet(sc, faults=FaultPlan(faults), epoch=EPOCH, keys=keys)
    fleet.bus.keep_published = True
    if setup is not None:
        setup(fleet)
    fleet.run(until=until if until is not None else EPOCH + 10.0)
    return fleet


def published_shifts(fleet, vehicle="target"):
    """The shifts the learner(s) published for ``vehicle``, by sample (decoded)."""
    out = {}
    for p in fleet.bus.published:
        parsed = parse_key(p.key)
        if parsed and parsed[1] == vehicle and parsed[2] == "shift":
            m = decode("shift", p.payload, "pmol", vehicle)
            out.setdefault(m.i, []).append(np.array(m.shift))
    return out


def check_limits(node):
    """Zero tolerance: the flown setpoint within every limit at every sample."""
    h = node.history()
    q = setpoint_quantities(h["ref"], h["shift"], DT, node.start)
    for name, value in LIMITS.items():
        worst = float(np.max(np.abs(q[name])))
        assert worst <= value, f"{name}: {worst} > {value}"


def governor_replay(node):
    """The target's shift, recomputed: the governor fed what arrived in time, else the
    fallback (the last flown shift held ``hold`` s, then linearly to zero over ``decay`` s)."""
    gov = make_governor(
        DT,
        LIMITS["max_shift"],
        LIMITS["max_speed"],
        LIMITS["max_accel"],
        node.start,
        route=node.ref,  # as the node builds it: the route sets the braking authority
    )
    hold, decay = node.fallback.hold, node.fallback.decay
    out, held, missing = [], np.zeros(3), 0
    for i in range(node.i):
        if node._has[i]:
            missing = 0
            out.append(gov.step(node.ref[i], node._shifts[i]))
            held = out[-1]
            continue
        missing += 1
        t = missing * DT
        factor = 1.0 if t <= hold else max(0.0, 1.0 - (t - hold) / decay)
        out.append(gov.step(node.ref[i], held * factor))
    return np.array(out)


def check_learner_equals_batch(fleet, batch_shift, *, complete=True):
    got = published_shifts(fleet)
    if complete:
        assert sorted(got) == list(range(batch_shift.shape[0]))
    for i, shifts in got.items():
        for s in shifts:  # every copy published, also by a restarted learner
            np.testing.assert_allclose(s, batch_shift[i], rtol=0, atol=1e-9)
    return got


def check_target(fleet):
    tgt = fleet.target
    assert tgt.i == tgt.length
    check_limits(tgt)
    np.testing.assert_allclose(tgt.history()["shift"], governor_replay(tgt), rtol=0, atol=1e-12)
    return tgt


def without(tgt):
    """Samples the target flew without a shift."""
    return np.flatnonzero(~tgt._has[: tgt.i])


def test_no_fault_flight_equals_the_batch_learner(sc, batch_shift):
    fleet = fly(sc)
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    assert tgt.counts["flown_without_shift"] == 0
    assert fleet.learner.drops.total == 0 and tgt.drops.total == 0
    # where the governor does not bind the target flies the learned shift itself
    free = np.abs(tgt.history()["shift"] - batch_shift).max(axis=1) < 1e-9
    assert free.mean() > 0.8


def test_lost_samples_are_asked_again_and_nothing_is_invented(sc, batch_shift):
    fleet = fly(sc, [Fault("drop", vehicle="source0", indices=range(200, 204))])
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    st = fleet.learner.status()["sources"]["source0"]
    assert st["requests"] >= 1 and st["resent_received"] == 4
    # the shifts that waited for the resent samples came late: flown without, then dropped
    missed = without(tgt)
    assert missed.size > 0 and missed.min() >= 198 and missed.max() < 230
    assert tgt.drops["late"] == missed.size


def test_late_samples_wait_in_the_window_and_the_shift_holds_then_decays(sc, batch_shift):
    fleet = fly(sc, [Fault("delay", vehicle="source0", indices=range(250, 260), seconds=0.15)])
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    missed = without(tgt)
    assert 10 <= missed.size <= 30
    h = tgt.history()["shift"]
    # while it waits, the target holds its last flown shift (the governor brakes the
    # shift's motion onto it: the replay above checks it exactly), then decays it to zero
    first, gap = missed[0], missed[-1]
    assert np.linalg.norm(h[gap]) < np.linalg.norm(h[first - 1])
    assert tgt.counts["held"] >= 1 and tgt.counts["decayed"] >= 1
    # asked for again after 2 samples, sent again; the late originals come as duplicates
    assert fleet.learner.status()["sources"]["source0"]["resent_received"] == 10
    assert fleet.learner.drops.by_reason == {"duplicate": 10}


def test_duplicates_are_dropped_as_replays(sc, batch_shift):
    fleet = fly(sc, [Fault("duplicate", vehicle="source0", indices=range(100, 150), copies=2)])
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    assert fleet.learner.drops["replay"] == 100
    assert tgt.counts["flown_without_shift"] == 0


def test_reordered_samples_are_put_back_in_order(sc, batch_shift):
    # samples 300 and 400 overtaken by the next one: held in the window, released in order
    fleet = fly(sc, [Fault("delay", vehicle="source0", indices=[300, 400], seconds=0.015)])
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    assert fleet.learner.drops.total == 0
    assert fleet.learner.status()["sources"]["source0"]["resent_received"] == 0
    assert set(without(tgt)) <= {299, 300, 399, 400}  # shifts 1.5 samples late


def test_silent_source_ramps_the_shift_to_zero_then_back(sc, batch_shift):
    fleet = fly(sc, [Fault("silence", vehicle="source0", message=None, times=(3.0, 4.0))])
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    missed = without(tgt)
    # the target's samples 199 .. 299 waited for the silent source's 200 .. 300
    assert missed.min() >= 195 and missed.size >= 90
    h = tgt.history()["shift"]
    late = slice(270, 295)  # the last quarter second of the silence
    assert np.abs(h[late]).max() < 1e-3  # ramped to zero well within the 1 s
    assert np.abs(batch_shift[late]).max() > 0.04  # while the learned shift is not zero
    st = fleet.learner.status()
    assert st["sources"]["source0"]["resent_received"] >= 90  # caught up from the resends
    # after the silence the shift comes back to the learned one (the governor ramps it)
    back = np.abs(h[400:] - batch_shift[400:]).max(axis=1) < 1e-9
    assert back.mean() > 0.8


def _resign(keys, name, fn):
    """A sender's bug: the payload changed by ``fn``, signed with its own key."""

    def transform(p: Packet) -> Packet:
        m = decode("sample", p.payload, "pmol", name)
        payload = encode(fn(m), "pmol")
        return p._replace(payload=payload, attachment=keys.tag(name, payload))

    return transform


def test_nan_and_absurd_values_are_dropped_and_asked_again(sc, batch_shift):
    keys = development_keys("pmol", live_names(sc))

    def nan(m):
        return m.__class__(**{**m.__dict__, "pos": (np.nan, 0.0, 0.0)})

    def far(m):
        return m.__class__(**{**m.__dict__, "pos": (m.pos[0] + 1e3, m.pos[1], m.pos[2])})

    faults = [
        Fault(
            "transform",
            vehicle="source0",
            indices=range(120, 123),
            transform=_resign(keys, "source0", nan),
        ),
        Fault(
            "transform",
            vehicle="source0",
            indices=range(320, 322),
            transform=_resign(keys, "source0", far),
        ),
    ]
    fleet = fly(sc, faults, keys=keys)
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    # the refused samples came again 2 samples later: those shifts were late, the
    # target moved toward zero for them (the governor replay above) and came back
    missed = without(tgt)
    assert 0 < missed.size <= 12 and set(missed) <= set(range(118, 126)) | set(range(318, 326))
    d = fleet.learner.drops
    assert d["nonfinite"] == 3 and d["absurd"] == 2
    assert fleet.learner.status()["sources"]["source0"]["resent_received"] == 5


def test_learner_restart_ramps_the_shift_and_catches_up(sc, batch_shift):
    def setup(fleet):
        fleet.bus.call_at(3.0, lambda bus: fleet.kill_learner())
        fleet.bus.call_at(3.5, lambda bus: fleet.new_learner())

    fleet = fly(sc, setup=setup)
    # the new learner ran through the sources' flights from sample 0 again
    check_learner_equals_batch(fleet, batch_shift)
    tgt = check_target(fleet)
    missed = without(tgt)
    assert 40 <= missed.size <= 80 and missed.min() >= 195  # the outage, plus catching up
    h = tgt.history()["shift"]
    back = np.abs(h[400:] - batch_shift[400:]).max(axis=1) < 1e-9
    assert back.mean() > 0.8
    assert tgt.drops["late"] > 150  # the stale shifts of the catch-up, dropped
    assert fleet.learner.status()["sources"]["source0"]["resent_received"] >= 250


def test_rogue_publisher_and_replayed_messages_are_ignored(sc, batch_shift):
    good = fly(sc)
    rogue_keys = KeyRing({n: b"r" * 32 for n in live_names(sc)})
    rogue = Sender("pmol", "learner", rogue_keys)
    rogue_src = Sender("pmol", "source0", rogue_keys)
    captured = []

    def setup(fleet):
        def attack(bus):
            for i in range(150, 400):
                bus.inject(
                    rogue.shift("target", i, 0.0, [0.9, 0.9, 0.9], fleet.target.ref[i] + 0.9)
                )
                bus.inject(
                    rogue_src.sample(
                        i + 1,
                        0.0,
                        fleet.learner._sources["source0"].route.at(i + 1),
                        [0, 0, 0],
                        [0, 0, 0],
                    )
                )

        def replay(bus):
            for p in bus.published:
                if p.kind == "shift" and 380 <= p.i < 420:
                    captured.append(p)
                    bus.inject(p)  # the learner's own signed shift, again

        fleet.bus.call_at(EPOCH + 1.0, attack)
        fleet.bus.call_at(EPOCH + 4.3, replay)

    bad = fly(sc, setup=setup)
    assert len(captured) == 40
    check_learner_equals_batch(bad, batch_shift)
    check_target(bad)
    np.testing.assert_array_equal(bad.target.history()["pos"], good.target.history()["pos"])
    assert bad.target.drops["bad_tag"] == 250
    assert bad.learner.drops["bad_tag"] == 250
    assert bad.target.drops["replay"] == 40


def test_a_wrong_key_learner_cannot_move_the_target(sc):
    keys = development_keys("pmol", live_names(sc))
    wrong = KeyRing({**{n: keys._keys[n] for n in keys.names}, "learner": b"w" * 32})

    def setup(fleet):
        fleet.kill_learner()
        fleet.learner = fleet.bus.add(LearnerNode(sc, wrong))

    fleet = fly(sc, setup=setup, keys=keys)
    tgt = check_target(fleet)
    assert np.all(tgt.history()["shift"] == 0.0)
    assert tgt.drops["bad_tag"] == tgt.length
