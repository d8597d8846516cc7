"""The learner node's short path, checked against the long one, and its load rules.

Every shortcut has a reference to equal: the HMAC from pad states against ``hmac``, the
one-function sample decoder against :func:`pmol.live.decode`, the stage histogram
against numpy's percentiles, the batched and fused streaming step against one chain of
filters per source and against the batch law. Then what the node does under load
(shedding counted and said), across nodes (partitions equal one node), with a guard,
a prior shift and a missing shift (hold, decay), and with sources that stop, come back
and restart.
"""

from __future__ import annotations

import hashlib
import hmac
import math

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.live import (
    BoundGuard,
    LearnerNode,
    LearnerOptions,
    Sender,
    ShedPolicy,
    ShiftFallback,
    Signer,
    StageTimes,
    WireError,
    decode,
    decode_sample,
    development_keys,
    encode,
    encode_shift,
    learner_names,
    live_names,
    load_prior,
    parse_key,
    robust_choices,
    split_learners,
    virtual_fleet,
)
from pmol.live import Sample as WireSample
from pmol.scenario import parse_scenario, run_scenario
from pmol.transfer import LiveSource, StreamingLearner, StreamingTerm

pytest.importorskip("msgpack")

DT = 0.01


def _tf(wn: float, zeta: float = 0.45) -> dict:
    return {"num": [wn**2], "den": [1.0, 2 * zeta * wn, wn**2]}


def fleet_scenario(n: int = 4, *, relays: int = 0, duration: float = 3.0, robust=None) -> dict:
    """``n`` sources of different dynamics; with relays, each learns from its own leaders."""
    rng = np.random.default_rng(n)
    wp = np.cumsum(rng.uniform(-1, 1, (max(2, int(duration / 1.0)) + 1, 3)), axis=0)
    vehicles = {"B": {a: _tf(6.0, 0.6) for a in "xyz"}}
    leaders = n - relays
    sources = []
    for k in range(n):
        vehicles[f"A{k}"] = {a: _tf(3.5 + 3.0 * k / max(1, n - 1)) for a in "xyz"}
        src = {
            "vehicle": f"A{k}",
            "scale": [float(x) for x in rng.choice([-2.0, -1.0, 0.5, 1.0, 2.0], 3)],
            "start": [float(x) for x in rng.uniform(-5, 5, 3)],
            "lead": 1 if relays == 0 else (2 if k < leaders else 1),
            "weight": 1.0 / n if relays == 0 else (0.0 if k < leaders else 1.0 / relays),
        }
        if relays and k >= leaders:
            src["scale"] = [1.0, 1.0, 1.0]
            src["learns_from"] = list(range(k - leaders, leaders, relays))
        sources.append(src)
    return {
        "name": f"node-{n}",
        "dt": DT,
        "reference": {
            "waypoints": wp.tolist(),
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },  # fmt: skip
        "vehicles": vehicles,
        "target": {"vehicle": "B"},
        "sources": sources,
        "learning": {"robust_filter": robust or {"kind": "none"}},
        "limits": {"max_shift": 5.0, "max_speed": 100.0, "max_accel": 1e5},
    }


def samples(sc, batch):
    """Every source's signed samples, by round (the batch flights)."""
    keys = development_keys("pmol", live_names(sc))
    out = []
    for k, f in enumerate(batch.sources):
        snd = Sender("pmol", f"source{k}", keys)
        out.append([snd.sample(j, j * DT, f.route[j], f.measured[j], f.shift[j])
                    for j in range(f.route.shape[0])])  # fmt: skip
    return keys, out


def feed(node, keys, packets, *, vehicles=("target",), idle=True):
    """Heard from the vehicles, then every round of samples (each round's sources in turn)."""
    for v in vehicles:
        st = Sender("pmol", v, keys).status(0.0, {"node": v})
        node.on_message(st.key, st.payload, st.attachment, 0.0)
    shifts = {}
    N = len(packets[0])
    for j in range(N):
        now = 1.0 + j * DT
        for src in packets:
            p = src[j]
            node.on_message(p.key, p.payload, p.attachment, now)
        if idle:
            node.note_idle(now)
        node.tick(now)
        for p in node.take_outbox():
            if p.kind == "shift":
                v = parse_key(p.key)[1]
                m = decode("shift", p.payload, "pmol", v)
                shifts.setdefault(v, {})[m.i] = np.array(m.shift)
    return shifts


# ------------------------------------------------------------------ the short path
@pytest.mark.parametrize("nbytes", [16, 32, 64, 65, 100])
def test_signer_from_pad_states_is_hmac_sha256(nbytes):
    key = bytes(range(nbytes))
    s = Signer(key)
    for payload in (b"", b"x", bytes(range(256)) * 3):
        tag = hmac.digest(key, payload, "sha256")
        assert s.tag(payload) == tag
        assert s.verify(payload, tag)
        assert not s.verify(payload + b"!", tag)
        assert not s.verify(payload, tag[:-1])
        assert not s.verify(payload, None)
    assert len(hashlib.sha256().digest()) == 32


def test_decode_sample_equals_decode_and_refuses_what_it_refuses():
    msg = WireSample(
        "source3", 2**63 + 7, 41, 0.41, (1.0, -2.0, 3.5), (1.1, -2.1, 3.4), (0, 0, 0.25)
    )
    payload = encode(msg, "pmol")
    seq, i, t, ref, pos, shift, resent = decode_sample(payload, "pmol", "source3")
    assert decode("sample", payload, "pmol", "source3") == WireSample(
        "source3", seq, i, t, ref, pos, shift, resent
    )
    assert (seq, i, t, ref, shift) == (2**63 + 7, 41, 0.41, (1.0, -2.0, 3.5), (0.0, 0.0, 0.25))
    import msgpack

    def patched(**kw):
        m = msgpack.unpackb(payload)
        m.update(kw)
        return msgpack.packb(m)

    # integers for floats are numbers (another client may send them)
    assert decode_sample(patched(t=3, ref=[1, 2, 3]), "pmol", "source3")[3] == (1.0, 2.0, 3.0)
    for bad, reason in [
        (patched(pos=[1.0, float("nan"), 0.0]), "nonfinite"),
        (patched(t=float("inf")), "nonfinite"),
        (patched(shift=[1.0, 2.0]), "malformed"),
        (patched(ref=[1.0, True, 2.0]), "malformed"),
        (patched(i=-1), "malformed"),
        (patched(resent=1), "malformed"),
        (patched(v=2), "version"),
        (patched(vehicle="source4"), "wrong_vehicle"),
        (b"\xc1", "malformed"),
    ]:
        with pytest.raises(WireError) as err:
            decode_sample(bad, "pmol", "source3")
        assert err.value.reason == reason
    big = (1e308, 1e308, 1e308)  # finite, only their sum overflows
    ok = encode(WireSample("source3", 1, 1, 0.0, big, big, (0, 0, 0)), "pmol")
    assert decode_sample(ok, "pmol", "source3")[3] == big


def test_the_fast_encoder_and_decoder_read_and_write_the_contract_s_messages():
    from pmol.live import SampleDecoder, Shift

    msg = Shift("target", 2**64 - 1, 7, 0.07, (0.1, -0.2, 0.3), (4.1, 0.8, 0.3))
    fast = encode_shift("pmol", "target", 2**64 - 1, 7, 0.07, [0.1, -0.2, 0.3], [4.1, 0.8, 0.3])
    assert decode("shift", fast, "pmol", "target") == msg
    with pytest.raises(WireError):
        encode_shift("pmol", "target", -1, 7, 0.0, [0, 0, 0], [0, 0, 0])
    dec = SampleDecoder("pmol", "source3")
    for seq in (0, 127, 128, 255, 256, 65535, 65536, 2**32 - 1, 2**32, 2**64 - 1):
        for resent in (False, True):
            s = WireSample("source3", seq, seq % 1000, 0.5, (1.0, 2.0, 3.0), (1.0, 2.0, 2.5),
                           (0.0, 0.1, 0.0), resent)  # fmt: skip
            p = encode(s, "pmol")
            assert dec(p) == decode_sample(p, "pmol", "source3")
    # what the short path does not read goes the long way, refused alike
    bad = encode(WireSample("source3", 1, 2, 0.5, (1.0, float("nan"), 3.0), (0, 0, 0),
                            (0, 0, 0)), "pmol")  # fmt: skip
    with pytest.raises(WireError, match="nonfinite"):
        dec(bad)
    with pytest.raises(WireError, match="wrong_vehicle"):
        SampleDecoder("pmol", "source4")(encode(s, "pmol"))


def test_stage_times_are_a_fixed_histogram_within_its_resolution():
    st = StageTimes()
    rng = np.random.default_rng(1)
    x = rng.lognormal(9, 1.2, 20000).astype(np.int64)
    for v in x.tolist():
        st.add(3, v)
    st.raw(4).extend([0, 1, 31, 32, 33])
    for q, got in zip((50, 90, 99), st.percentiles(3, [50, 90, 99]), strict=True):
        want = np.percentile(x, q, method="inverted_cdf")
        assert want <= got <= want * 1.045 + 1
    summary = st.summary()
    assert summary["learn"]["count"] == 20000 and summary["guard"]["count"] == 5
    assert summary["learn"]["max"] == pytest.approx(x.max() / 1e3, abs=1e-3)
    assert summary["receive"] == {"count": 0}
    assert "learn" in st.table() and st._bins.shape == (len(st.stages), StageTimes.BINS)


def _design(sc, *, batched: bool):
    from pmol.scenario import learners

    spec = learners(sc)[-1]
    L = StreamingLearner.design(
        sc.learning.law,
        sc.vehicles[spec.vehicle],
        [LiveSource(t.model, t.scale, t.weight, t.available, t.name) for t in spec.terms],
        max_shift=sc.limits.max_shift,
        inverse=sc.learning.inverse,
        inverse_weights=sc.learning.inverse_weights,
        q=robust_choices(sc)[spec.name].q,
    )
    if batched:
        return L
    return StreamingLearner(
        [StreamingTerm(t.filters, t.available) for t in L.terms], L.max_shift, batched=False
    )


@pytest.mark.parametrize("inverse", ["causal", "stable", "norm-optimal"])
def test_batched_step_equals_one_chain_per_source_and_the_batch_law(inverse):
    data = fleet_scenario(5)
    data["learning"]["inverse"] = inverse
    data["sources"][1]["lead"] = 4  # more preview: another group where the inverse uses it
    data["sources"][3]["lead"] = 4
    sc = parse_scenario(data)
    batch = run_scenario(sc)
    fast, slow = _design(sc, batched=True), _design(sc, batched=False)
    assert sorted(k for g in fast.groups for k in g) == list(range(5)) and slow.groups == []
    flights = [(f.measured_error, f.shift) for f in batch.sources]
    leads = [s.lead for s in sc.sources]
    N = flights[0][0].shape[0]
    got = {id(fast): [], id(slow): []}
    for wall in range(-max(leads), N):
        for k, ((h, s), L) in enumerate(zip(flights, leads, strict=True)):
            t = wall + L
            if 0 <= t < N:
                for live in (fast, slow):
                    got[id(live)].extend(live.push(k, h[t], s[t]))
    for live in (fast, slow):
        got[id(live)].extend(live.finish())
    a, b = np.array(got[id(fast)]), np.array(got[id(slow)])
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-11)
    np.testing.assert_allclose(a, np.clip(batch.learned.raw, -5, 5), rtol=0, atol=1e-10)


def test_batched_step_with_a_robust_filter_equals_one_chain_per_source():
    sc = parse_scenario(fleet_scenario(3, robust={"kind": "lowpass", "cutoff_hz": 4.0}))
    batch = run_scenario(sc)
    fast, slow = _design(sc, batched=True), _design(sc, batched=False)
    flights = [(f.measured_error, f.shift) for f in batch.sources]
    out = {"fast": [], "slow": []}
    N = flights[0][0].shape[0]
    for t in range(N):
        for k, (h, s) in enumerate(flights):
            out["fast"] += fast.push(k, h[t], s[t])
            out["slow"] += slow.push(k, h[t], s[t])
    out["fast"] += fast.finish()
    out["slow"] += slow.finish()
    np.testing.assert_allclose(np.array(out["fast"]), np.array(out["slow"]), rtol=0, atol=1e-11)


def test_dropping_a_source_from_the_start_is_the_law_of_the_others():
    sc = parse_scenario(fleet_scenario(4))
    batch = run_scenario(sc)
    full = _design(sc, batched=True)
    flights = [(f.measured_error, f.shift) for f in batch.sources]
    w = [1 / 3, 1 / 3, 0.0, 1 / 3]
    assert full.drop(2, w) == []
    three = _design(sc, batched=False)
    three.drop(2, w)
    got, want = [], []
    for t in range(flights[0][0].shape[0]):
        for k, (h, s) in enumerate(flights):
            got += full.push_values(k, h[t], s[t])
            want += three.push_values(k, h[t], s[t])
    got += full.finish_values()
    want += three.finish_values()
    assert full.dropped == {2} and len(got) == flights[0][0].shape[0]
    np.testing.assert_allclose(np.array(got), np.array(want), rtol=0, atol=1e-11)


def test_rehearsal_changes_nothing():
    sc = parse_scenario(fleet_scenario(3))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    plain = LearnerNode(sc, keys)
    warm = LearnerNode(sc, keys)
    a = feed(plain, keys, packets)
    # the same messages, with a rehearsal before every round
    st = Sender("pmol", "target", keys).status(0.0, {})
    warm.on_message(st.key, st.payload, st.attachment, 0.0)
    b = {}
    for j in range(len(packets[0])):
        warm.rehearse()
        for src in packets:
            p = src[j]
            warm.on_message(p.key, p.payload, p.attachment, 1.0 + j * DT)
        for p in warm.take_outbox():
            m = decode("shift", p.payload, "pmol", "target")
            b[m.i] = np.array(m.shift)
    assert warm.rehearsals == len(packets[0]) - 1  # none before the first sample
    assert sorted(a["target"]) == sorted(b) == list(range(len(packets[0])))
    for i, s in b.items():
        np.testing.assert_array_equal(s, a["target"][i])


# ------------------------------------------------------------------ load and partitions
def test_a_node_behind_sheds_sources_by_its_rule_and_says_so():
    sc = parse_scenario(fleet_scenario(8, duration=4.0))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    node = LearnerNode(sc, keys, options=LearnerOptions(shed=ShedPolicy(patience=0.5)))
    node.note_idle(1.0)  # then never again: its inbox never empties
    shifts = feed(node, keys, packets, idle=False)["target"]
    st = node.status()
    shed = st["shed"]
    assert shed["events"], "behind for longer than the patience: it must shed"
    ev = shed["events"][0]
    # the rule: the lowest weights first (all equal: the last ones), at most half at once
    assert sorted(ev["sources"]) == [f"source{k}" for k in range(8 - len(ev["sources"]), 8)]
    assert 1 <= len(ev["sources"]) <= 4 and ev["kept"] == 8 - len(ev["sources"])
    assert set(shed["sources"]) == {n for e in shed["events"] for n in e["sources"]}
    assert shed["messages"] == sum(st["sources"][n]["shed_messages"] for n in shed["sources"])
    assert shed["messages"] > 0 and all(st["sources"][n]["shed"] for n in shed["sources"])
    # no shift lost: every sample's shift is published, the weights renormalized
    assert sorted(shifts) == list(range(len(packets[0])))
    assert st["learners"]["target"]["published"] == len(packets[0])
    raw = np.clip(batch.learned.raw, -5, 5)
    first = int(round((ev["t"] - 1.0) / DT))
    early = [i for i in shifts if i < first - 2]
    np.testing.assert_allclose(np.array([shifts[i] for i in early]), raw[early], atol=1e-9)
    # the others' weights renormalized (with exact models every source's term estimates
    # the same shift: the exact law's shift hardly changes)
    w = node._learners[0].weights
    assert sum(w) == pytest.approx(1.0) and all(w[int(n[6:])] == 0 for n in shed["sources"])
    np.testing.assert_allclose(np.array([shifts[i] for i in range(len(shifts))]), raw, atol=1e-6)


def test_a_node_that_keeps_up_sheds_nothing():
    sc = parse_scenario(fleet_scenario(4))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    node = LearnerNode(sc, keys)
    shifts = feed(node, keys, packets)["target"]
    assert node.status()["shed"]["events"] == []
    np.testing.assert_allclose(
        np.array([shifts[i] for i in range(len(shifts))]), np.clip(batch.learned.raw, -5, 5),
        rtol=0, atol=1e-9,
    )  # fmt: skip


def test_split_learners_partitions_the_fleet_deterministically():
    sc = parse_scenario(fleet_scenario(12, relays=3))
    names = learner_names(sc)
    assert names == ["source9", "source10", "source11", "target"]
    parts = split_learners(sc, 2)
    assert sorted(n for p in parts for n in p) == sorted(names)
    assert parts == split_learners(sc, 2) and all(parts)
    assert split_learners(sc, 1) == [tuple(names)]
    with pytest.raises(InputError, match="nodes"):
        split_learners(sc, 0)
    with pytest.raises(InputError, match="learners"):
        LearnerNode(sc, development_keys("pmol", live_names(sc)), learners=("source0",))


def test_partitioned_learner_nodes_publish_what_one_node_does():
    sc = parse_scenario(fleet_scenario(12, relays=3))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    vehicles = learner_names(sc)
    one = feed(LearnerNode(sc, keys), keys, packets, vehicles=vehicles)
    parts = [LearnerNode(sc, keys, learners=p) for p in split_learners(sc, 2)]
    got: dict = {}
    for node in parts:
        for v, s in feed(node, keys, packets, vehicles=vehicles).items():
            assert v not in got, "a learner served twice"
            got[v] = s
    assert sorted(got) == sorted(one) == sorted(vehicles)
    for v in vehicles:
        assert sorted(got[v]) == sorted(one[v]) == list(range(len(packets[0])))
        for i in one[v]:
            np.testing.assert_array_equal(got[v][i], one[v][i])
    # each node subscribed to its learners' sources only, and skips the others' samples
    for node in parts:
        mine = {parse_key(k)[1] for k in node.subscriptions() if k.endswith("/sample")}
        needed = {f"source{t.source}" for L in node._learners for t in L.spec.terms if t.weight}
        assert needed <= mine
        assert node.status()["other_partition_messages"] > 0
    for v in vehicles[:-1]:  # the relays' batch shifts (what they flew)
        k = int(v.removeprefix("source"))
        s = np.array([one[v][i] for i in range(len(one[v]))])
        np.testing.assert_allclose(s, batch.sources[k].shift, rtol=0, atol=1e-9)


# ------------------------------------------------------------------ hooks and faults
class EveryTenthWithheld:
    """A guard that withholds every tenth shift and halves the rest (a repair)."""

    def __init__(self):
        self.calls = 0

    def check(self, vehicle, i, ref, shift):
        self.calls += 1
        if i % 10 == 0:
            return None
        return (shift[0] / 2, shift[1] / 2, shift[2] / 2)


def test_the_shift_guard_hook_repairs_or_withholds_every_shift():
    sc = parse_scenario(fleet_scenario(2))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    guard = EveryTenthWithheld()
    node = LearnerNode(sc, keys, guard=guard)
    shifts = feed(node, keys, packets)["target"]
    N = len(packets[0])
    raw = np.clip(batch.learned.raw, -5, 5)
    assert guard.calls == N and sorted(shifts) == [i for i in range(N) if i % 10]
    for i, s in shifts.items():
        np.testing.assert_allclose(s, raw[i] / 2, rtol=0, atol=1e-12)
    st = node.status()["learners"]["target"]
    assert st["withheld_by_guard"] == len(range(0, N, 10)) and st["published"] == len(shifts)
    assert BoundGuard(1.0).check("t", 0, (0, 0, 0), (0.5, -1.0, 0.0)) == (0.5, -1.0, 0.0)
    assert BoundGuard(1.0).check("t", 0, (0, 0, 0), (0.5, -1.1, 0.0)) is None
    assert BoundGuard(None).check("t", 0, (0, 0, 0), (math.nan, 0.0, 0.0)) is None


def _write_prior(path, t, ref, shift):
    cols = ["t", "ref_x", "ref_y", "ref_z", "setpoint_x", "setpoint_y", "setpoint_z",
            "shift_x", "shift_y", "shift_z"]  # fmt: skip
    data = np.column_stack([t, ref, ref + shift, shift])
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.17g")


def test_a_prior_shift_is_aligned_by_time_and_refused_on_another_route(tmp_path):
    sc = parse_scenario(fleet_scenario(1))
    route = sc.route.sample(DT).positions
    N = route.shape[0]
    shift = 0.01 * np.sin(np.arange(N)[:, None] * DT * np.array([1.0, 2.0, 3.0]))
    path = tmp_path / "SHIFT.csv"
    _write_prior(path, 5.0 + np.arange(N) * DT, route, shift)  # its clock starts at 5 s
    prior = load_prior(path, route, DT)
    np.testing.assert_allclose(prior.shift, shift, rtol=0, atol=1e-15)
    assert prior.covered == N and prior.ref_error < 1e-12
    # a file at half the rate and half as long: interpolated by time, zero beyond its end
    lin = 0.1 + np.arange(N)[:, None] * DT * np.array([0.02, -0.01, 0.03])  # linear: exact
    rows = np.arange(0, N // 2, 2)
    short = tmp_path / "short.csv"
    _write_prior(short, rows * DT, route[rows], lin[rows])
    got = load_prior(short, route, DT)
    inside = np.arange(N) <= rows[-1]
    np.testing.assert_allclose(got.shift[inside], lin[inside], rtol=0, atol=1e-12)
    assert np.all(got.shift[~inside] == 0) and got.covered == inside.sum()
    other = tmp_path / "other.csv"
    _write_prior(other, np.arange(N) * DT, route + [0, 0, 1.0], shift)
    with pytest.raises(InputError, match="route"):
        load_prior(other, route, DT)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,ref_x\n0,1\n")
    with pytest.raises(InputError, match="columns"):
        load_prior(bad, route, DT)
    # a shift file with pmol's header lines above the columns (how it was learned)
    from pmol.io import write_shift

    noted = write_shift(tmp_path / "noted.csv", shift, route, dt=DT, header={"lead": 1})
    assert noted.read_text().startswith("# pmol lead: 1\n")
    np.testing.assert_allclose(load_prior(noted, route, DT).shift, shift, rtol=0, atol=1e-15)


def test_a_prior_shift_is_added_from_the_first_sample_by_the_learner(tmp_path):
    sc = parse_scenario(fleet_scenario(2))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    route = sc.route.sample(DT).positions
    N = route.shape[0]
    shift = np.tile([0.05, -0.02, 0.01], (N, 1))
    _write_prior(tmp_path / "p.csv", np.arange(N) * DT, route, shift)
    prior = load_prior(tmp_path / "p.csv", route, DT)
    node = LearnerNode(sc, keys, priors={"target": prior})
    got = feed(node, keys, packets)["target"]
    raw = np.clip(batch.learned.raw, -5, 5)
    np.testing.assert_allclose(np.array([got[i] for i in range(N)]), raw + shift, atol=1e-9)
    assert node.status()["priors"]["target"]["covered"] == N
    with pytest.raises(InputError, match="priors"):
        LearnerNode(sc, keys, priors={"source0": prior})


def test_the_target_holds_then_decays_a_missing_shift_and_flies_its_prior(tmp_path):
    fb = ShiftFallback(hold=0.05, decay=0.2)
    assert [fb.factor(m, DT) for m in (1, 5, 6, 15, 25, 26)] == pytest.approx(
        [1.0, 1.0, 0.95, 0.5, 0.0, 0.0]
    )
    assert fb.phase(5, DT) == "hold" and fb.phase(10, DT) == "decay" and fb.phase(30, DT) == "zero"
    assert fb.zero_after == pytest.approx(0.25)
    with pytest.raises(InputError, match="fallback.decay"):
        ShiftFallback(decay=-1)
    sc = parse_scenario(fleet_scenario(1, duration=4.0))
    route = sc.route.sample(DT).positions
    N = route.shape[0]
    prior_shift = np.tile([0.02, 0.0, -0.01], (N, 1))
    _write_prior(tmp_path / "p.csv", np.arange(N) * DT, route, prior_shift)
    from pmol.live import Fault, FaultPlan

    faults = FaultPlan([Fault("silence", vehicle="target", message="shift", times=(2.0, 2.6))])
    fleet = virtual_fleet(sc, faults=faults, epoch=1.0, max_speed=100, max_accel=1e5)
    tgt = fleet.target
    tgt.fallback = fb
    tgt.prior = load_prior(tmp_path / "p.csv", route, DT)
    fleet.run(until=8.0)
    st = tgt.status()
    assert st["held"] >= 5 and st["decayed"] >= 15 and st["zeroed"] >= 10
    assert st["recoveries"] >= 1 and st["prior"]["covered"] == N
    h = tgt.history()["shift"]
    gap = np.flatnonzero(~tgt._has[: tgt.i])
    zero = gap[gap >= gap[0] + int(round(fb.zero_after / DT)) + 1]
    # at zero live shift by hold + decay: the vehicle flies its prior shift alone
    np.testing.assert_allclose(h[zero], prior_shift[zero], rtol=0, atol=1e-12)


def test_a_source_that_stops_comes_back_and_restarts_is_detected():
    sc = parse_scenario(fleet_scenario(2, duration=4.0))
    from pmol.live import Fault, FaultPlan

    plan = FaultPlan([Fault("silence", vehicle="source1", message=None, times=(2.0, 2.5))])
    fleet = virtual_fleet(sc, faults=plan, epoch=1.0, max_speed=100, max_accel=1e5)
    src = fleet.vehicles["source1"]

    def reboot(bus):
        src.boot += 1.0  # its next status says it started again

    fleet.bus.call_at(3.0, reboot)
    fleet.run(until=9.0)
    st = fleet.learner.status()["sources"]
    assert st["source1"]["stops"] == 1 and st["source1"]["resumes"] == 1
    assert st["source1"]["restarts"] == 1
    assert st["source0"]["stops"] == 0 and st["source0"]["restarts"] == 0
    assert fleet.learner.done


def test_a_source_stopped_for_good_is_dropped_and_the_target_learns_again():
    from pmol.live import Fault, FaultPlan

    sc = parse_scenario(fleet_scenario(3, duration=6.0))
    plan = FaultPlan([Fault("silence", vehicle="source2", message=None, times=(2.0, 99.0))])
    fleet = virtual_fleet(
        sc, faults=plan, epoch=1.0, max_speed=100, max_accel=1e5,
        learner_kwargs={"drop_after": 1.0},
    )  # fmt: skip
    fleet.run(until=12.0)
    st = fleet.learner.status()
    assert st["shed"]["dropped_stopped"] == ["source2"] and st["shed"]["sources"] == []
    assert st["sources"]["source2"]["dropped_stopped"] and st["sources"]["source2"]["stops"] == 1
    w = fleet.learner._learners[0].weights
    assert w[2] == 0 and sum(w) == pytest.approx(1.0)
    tgt = fleet.target
    assert fleet.learner.done and tgt.i == tgt.length
    missed = np.flatnonzero(~tgt._has[: tgt.i])
    # it waited for the stopped source about watchdog + drop_after, then shifts again
    assert missed.size > 0 and missed.max() < missed.min() + int(round(1.6 / DT))
    assert tgt._has[missed.max() + 1 :].all()


def test_paced_samples_that_come_later_and_later_make_the_node_shed():
    """The backlog is upstream (Zenoh's threads, sockets): the inbox empties at every round,
    but a paced source's samples come later and later against their earliest."""
    sc = parse_scenario(fleet_scenario(8, duration=4.0))
    batch = run_scenario(sc)
    keys, packets = samples(sc, batch)
    node = LearnerNode(sc, keys, options=LearnerOptions(shed=ShedPolicy(patience=0.5)))
    for k in range(8):  # each source's status: it flies in real time
        st = Sender("pmol", f"source{k}", keys).status(0.0, {"pacing": "paced"})
        node.on_message(st.key, st.payload, st.attachment, 0.0)
    st = Sender("pmol", "target", keys).status(0.0, {})
    node.on_message(st.key, st.payload, st.attachment, 0.0)
    N = len(packets[0])
    for j in range(N):
        now = 1.0 + j * DT * 1.25  # the samples arrive 25 % slower than they are flown
        for src in packets:
            p = src[j]
            node.on_message(p.key, p.payload, p.attachment, now)
        node.note_idle(now)
        node.tick(now)
        node.take_outbox()
    ev = node.status()["shed"]["events"]
    assert ev and ev[0]["lag_s"] > 0.1 and ev[0]["handled_per_s"] < ev[0]["arriving_per_s"]
    # handled 1/1.25 of what arrives, with a 15 % margin: keep floor(8 0.85 0.8) = 5
    assert ev[0]["kept"] == 5 and len(ev[0]["sources"]) == 3
    # a paced node on time sheds nothing (the same samples, on time)
    calm = LearnerNode(sc, keys, options=LearnerOptions(shed=ShedPolicy(patience=0.5)))
    for k in range(8):
        st = Sender("pmol", f"source{k}", keys).status(0.0, {"pacing": "paced"})
        calm.on_message(st.key, st.payload, st.attachment, 0.0)
    feed(calm, keys, packets)
    assert calm.status()["shed"]["events"] == []


def test_dropping_a_source_that_lags_the_others_makes_no_jump():
    """The others are some rounds ahead: the drop completes those rounds, on the new weights
    (with the old ones the dropped term's filters, fed zeros, kicked the shift to its
    saturation)."""
    sc = parse_scenario(fleet_scenario(4))
    batch = run_scenario(sc)
    live = _design(sc, batched=True)
    flights = [(f.measured_error, f.shift) for f in batch.sources]
    N = flights[0][0].shape[0]
    out, dropped = [], False
    for t in range(N):
        for k, (h, s) in enumerate(flights):
            if k == 3 and t >= 120:  # source 3 falls behind at 120 ...
                if t == 125 and not dropped:  # ... and is dropped 5 rounds later
                    out += live.drop(3, [1 / 3, 1 / 3, 1 / 3, 0.0])
                    dropped = True
                continue
            out += live.push_values(k, h[t], s[t])
    out += live.finish_values()
    got = np.array(out)
    raw = np.clip(batch.learned.raw, -5, 5)
    assert got.shape == raw.shape and live.saturated_samples == 0
    np.testing.assert_allclose(got, raw, rtol=0, atol=1e-6)  # exact models: the same shift
