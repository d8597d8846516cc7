"""The wire contract, keys and tags, the replay window, the reorder window, the governor
placeholder and the timing histogram."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.live import (
    MAX_MESSAGE_BYTES,
    Drops,
    Gate,
    Histogram,
    KeyRing,
    ReorderWindow,
    ReplayWindow,
    Sample,
    Sender,
    SeqCounter,
    Shift,
    WireError,
    decode,
    encode,
    key_expr,
    load_keys,
    parse_key,
    write_keys,
)

msgpack = pytest.importorskip("msgpack")

KEYS = KeyRing({n: bytes([i + 1]) * 32 for i, n in enumerate(["learner", "target", "source0"])})


def test_messages_round_trip_exactly():
    s = Sample("source0", 2**63 + 5, 17, 0.17, (1.0, 2.0, 3.0), (0.1, -0.2, 1e-300), (0, 0, 0))
    got = decode("sample", encode(s, "f1"), "f1", "source0")
    assert got == Sample(
        "source0", 2**63 + 5, 17, 0.17, (1.0, 2.0, 3.0), (0.1, -0.2, 1e-300), (0.0, 0.0, 0.0)
    )
    h = Shift("target", 3, 4, 5.0, (0.1, 0.2, 0.3), (1.1, 2.2, 3.3))
    assert decode("shift", encode(h, "pmol"), "pmol", "target") == h
    assert key_expr("pmol", "source0", "sample") == "pmol/pmol/source0/sample"
    assert parse_key("pmol/f/target/shift") == ("f", "target", "shift")
    assert parse_key("pmol/f/target/other") is None and parse_key("x/f/t/shift") is None


def _raw(**kw):
    m = {
        "v": 1,
        "fleet": "pmol",
        "vehicle": "source0",
        "seq": 1,
        "i": 0,
        "t": 0.0,
        "ref": [0, 0, 0],
        "pos": [0, 0, 0],
        "shift": [0, 0, 0],
    }
    m.update(kw)
    return msgpack.packb({k: v for k, v in m.items() if v is not None})


@pytest.mark.parametrize(
    "payload, reason",
    [
        (b"\xc1garbage", "malformed"),
        (msgpack.packb([1, 2, 3]), "malformed"),
        (_raw(v=2), "version"),
        (_raw(v=None), "version"),
        (_raw(fleet="other"), "wrong_fleet"),
        (_raw(vehicle="source1"), "wrong_vehicle"),
        (_raw(pos=[0, float("nan"), 0]), "nonfinite"),
        (_raw(t=float("inf")), "nonfinite"),
        (_raw(ref=[0, 0]), "malformed"),
        (_raw(ref=[0, "a", 0]), "malformed"),
        (_raw(i=-1), "malformed"),
        (_raw(i=True), "malformed"),
        (_raw(seq=None), "malformed"),
        (_raw(resent="yes"), "malformed"),
        (b"\x00" * (MAX_MESSAGE_BYTES + 1), "oversized"),
    ],
)
def test_decoding_refuses_with_a_reason(payload, reason):
    with pytest.raises(WireError) as exc:
        decode("sample", payload, "pmol", "source0")
    assert exc.value.reason == reason


def test_the_gate_checks_key_size_tag_and_replay_and_counts_each():
    drops = Drops("learner")
    gate = Gate("pmol", KEYS, ["target", "source0"], drops)
    snd = Sender("pmol", "source0", KEYS)
    p = snd.sample(0, 0.0, [0, 0, 0], [0, 0, 0], [0, 0, 0])
    assert gate.admit(p.key, p.payload, p.attachment) is not None
    assert gate.admit(p.key, p.payload, p.attachment) is None  # the same message again
    assert gate.admit("pmol/pmol/source9/sample", p.payload, p.attachment) is None
    assert gate.admit("pmol/other/source0/sample", p.payload, p.attachment) is None
    q = snd.sample(1, 0.0, [0, 0, 0], [0, 0, 0], [0, 0, 0])
    assert gate.admit(q.key, q.payload, None) is None
    assert gate.admit(q.key, q.payload, b"x" * 32) is None
    assert gate.admit(q.key, q.payload + b"\x00", q.attachment) is None  # changed payload
    assert gate.admit(q.key, b"\x00" * 5000, q.attachment) is None
    # a message signed by someone else's key: source0's sample signed as the learner
    fake = Sender("pmol", "learner", KEYS)._packet(decode("sample", q.payload, "pmol", "source0"))
    assert gate.admit(fake.key, fake.payload, fake.attachment) is None
    assert gate.admit(q.key, q.payload, q.attachment) is not None
    assert dict(drops.by_reason) == {
        "replay": 1,
        "unknown_vehicle": 2,
        "unsigned": 1,
        "bad_tag": 3,
        "oversized": 1,
    }
    assert drops.as_dict()["by_sender"]["source0"]["bad_tag"] == 3


def test_replay_window_accepts_each_seq_once_and_tolerates_reordering():
    w = ReplayWindow(window=0.001, max_skew=None)  # 1000 us
    assert w.check(5000) is None
    assert w.check(4500) is None  # reordered, within the window
    assert w.check(4500) == "replay"
    assert w.check(5000) == "replay"
    assert w.check(3999) == "replay"  # older than the window
    assert w.check(7000) is None and w.check(6500) is None and w.check(5999) == "replay"
    seq = SeqCounter(clock=lambda: 10_000)
    assert [seq(), seq(), seq()] == [10, 11, 12]  # strictly increasing even on a frozen clock
    floor = ReplayWindow(max_skew=1.0)
    assert floor.check(SeqCounter()() - 2_000_000) == "stale_seq"  # 2 s behind


def test_key_files(tmp_path):
    path = write_keys(tmp_path / "k.toml", ["learner", "target"])
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    ring = load_keys(path, needed=["learner", "target"])
    assert ring.verify("target", b"x", ring.tag("target", b"x"))
    assert not ring.verify("learner", b"x", ring.tag("target", b"x"))
    with pytest.raises(InputError, match="source0"):
        load_keys(path, needed=["learner", "source0"])
    (tmp_path / "short.toml").write_text('[keys]\nlearner = "abcd"\n')
    with pytest.raises(InputError, match="at least 16 bytes") as exc:
        load_keys(tmp_path / "short.toml")
    assert "abcd" not in str(exc.value)  # secrets are never echoed
    (tmp_path / "bad.toml").write_text('[keys]\nlearner = "zz' + "0" * 40 + '"\n')
    with pytest.raises(InputError, match="hex"):
        load_keys(tmp_path / "bad.toml")


def test_reorder_window_releases_in_order_and_reports_gaps():
    w = ReorderWindow(4, 10)
    assert w.offer(0, "a") is None and w.release() == [(0, "a")]
    assert w.offer(2, "c") is None and w.release() == []
    assert w.has_gap and w.missing() == (1, 2)
    assert w.offer(2, "c") == "duplicate" and w.offer(0, "a") == "duplicate"
    assert w.offer(5, "f") == "overflow"  # beyond next + size
    assert w.missing() == (1, 2)
    assert w.offer(1, "b") is None and w.release() == [(1, "b"), (2, "c")]
    assert w.missing() == (3, 6)  # up to the overflowed one seen
    assert w.offer(10, "x") == "beyond_end"
    out = []
    for i in range(3, 10):
        w.offer(i, i)
        out += w.release()
    assert [i for i, _ in out] == list(range(3, 10))
    assert w.ended and w.missing() is None


def test_histogram_percentiles_in_constant_memory():
    h = Histogram()
    rng = np.random.default_rng(0)
    x = rng.lognormal(-9, 1, 100_000)
    for v in x:
        h.add(v)
    for q in (50, 99):
        assert h.percentile(q) == pytest.approx(np.percentile(x, q), rel=0.011)
    assert h.max == x.max() and h.count == x.size
    assert math.isnan(Histogram().percentile(50))
    assert h.summary()["p99"] == pytest.approx(np.percentile(x, 99) * 1e6, rel=0.011)
