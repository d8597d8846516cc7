"""ArduPilot DataFlash import: the four shared logs, a synthetic Copter 4.1+ log, damage."""

from __future__ import annotations

import struct
import warnings

import numpy as np
import pytest

from pmol.io import Drop
from pmol.io.logs import ImportOptions, LogImportWarning, dataflash_intact, import_dataflash

pytest.importorskip("pymavlink", reason='needs the "logs" extra: pip install "pmol[logs]"')

LOGS = {
    # file: (layout word, [(mode name, start, end, axes)] of the long segments)
    "dkla_log171.bin": ("NTUN", [("LOITER", 71.4, 205.7, "xyz")]),
    "jd_2014-10-18_20-44-05.bin": (
        "NTUN",
        [("LOITER", 12.3, 251.3, "xyz"), ("RTL", 251.4, 300.9, "xyz")],
    ),
    "bag_sample.bin": (
        "PSC",
        [("AUTO", 5.9, 34.9, "xyz"), ("LAND", 35.0, 42.8, "xyz"), ("AUTO", 678.5, 700.7, "xyz")],
    ),
    "bag_log_0036_mechanical_failure.bin": ("CTUN only", [("ALT_HOLD", 85.5, 146.9, "z")]),
}


def quiet(source, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogImportWarning)
        return import_dataflash(source, ImportOptions(**options))


@pytest.fixture(scope="module")
def ap_dir():
    from conftest import shared_data_dir

    d = shared_data_dir()
    if d is None or not (d / "ardupilot").is_dir():
        pytest.skip("shared/data/ardupilot not found")
    return d / "ardupilot"


def independent_modes(path):
    """MODE and EV read with pymavlink directly: (t0, [(t, mode)], [(t, ev id)])."""
    from pymavlink import DFReader

    r = DFReader.DFReader_binary(str(path), zero_time_base=False)
    t0, modes, evs = None, [], []
    while True:
        m = r.recv_match(type=["MODE", "EV", "NTUN", "PSC", "CTUN", "MSG", "PSCN"])
        if m is None:
            break
        t0 = m._timestamp if t0 is None else min(t0, m._timestamp)
        if m.get_type() == "MODE":
            modes.append((m._timestamp, int(getattr(m, "ModeNum", m.Mode))))
        elif m.get_type() == "EV":
            evs.append((m._timestamp, int(m.Id)))
    return t0, [(t - t0, c) for t, c in modes], [(t - t0, i) for t, i in evs]


@pytest.mark.parametrize("name", sorted(LOGS))
def test_shared_logs_import_with_segments_following_modes(ap_dir, name):
    out = quiet(ap_dir / name)
    rec, rep = out.flight, out.report
    layout, expected = LOGS[name]
    assert layout in rep.setpoint_choice
    long = [s for s in rec.segments() if s.duration > 5.0]
    got = [(s.mode_name, s.t_start, s.t_end, "".join(s.axes)) for s in long]
    assert len(got) == len(expected)
    for (m, a, b, ax), (em, ea, eb, eax) in zip(got, expected, strict=True):
        assert (m, ax) == (em, eax)
        assert a == pytest.approx(ea, abs=0.25) and b == pytest.approx(eb, abs=0.25)
    # the record's mode is the logged MODE held at each sample (read independently)
    _, modes, evs = independent_modes(ap_dir / name)
    tm = np.array([t for t, _ in modes])
    cm = np.array([c for _, c in modes])
    i = np.searchsorted(tm, rec.t + 1e-7, side="right") - 1
    np.testing.assert_array_equal(rec.mode, np.where(i >= 0, cm[np.clip(i, 0, None)], -1))
    # no kept sample before arming / while on the ground per the EV events
    ev = {k: [t for t, j in evs if j == k] for k in (10, 11, 18, 28)}
    if ev[28]:
        assert not rec.kept[rec.t < ev[28][0] - 1e-6].any()
    for s in rec.segments():
        part = rec.select(s)
        cols = ["xyz".index(a) for a in s.axes]
        assert np.all(np.isfinite(part.setpoint[:, cols])) and np.all(
            np.isfinite(part.pos[:, cols])
        )


def test_loiter_log_values_match_ntun(ap_dir):
    """NTUN cm north/east -> ENU m: x = DPosY/100, y = DPosX/100; CTUN.DAlt is z."""
    from pymavlink import DFReader

    path = ap_dir / "dkla_log171.bin"
    rec = quiet(path).flight
    r = DFReader.DFReader_binary(str(path), zero_time_base=False)
    t0, rows, ctun = None, [], []
    while True:
        m = r.recv_match(type=["NTUN", "CTUN", "MODE", "EV", "MSG", "PSC", "PSCN"])
        if m is None:
            break
        t0 = m._timestamp if t0 is None else t0
        if m.get_type() == "NTUN":
            rows.append((m._timestamp, m.DPosX, m.DPosY, m.PosX, m.PosY))
        if m.get_type() == "CTUN":
            ctun.append((m._timestamp, m.DAlt, m.Alt))
    a = np.array(rows)
    a[:, 0] -= t0
    seg = rec.segments()[0]
    part = rec.select(seg)
    i = np.searchsorted(a[:, 0], part.t + 1e-7, side="right") - 1
    np.testing.assert_allclose(part.setpoint[:, 0], a[i, 2] / 100, atol=1e-6)
    np.testing.assert_allclose(part.setpoint[:, 1], a[i, 1] / 100, atol=1e-6)
    np.testing.assert_allclose(part.pos[:, 1], np.interp(part.t, a[:, 0], a[:, 3] / 100), atol=1e-6)
    c = np.array(ctun)
    c[:, 0] -= t0
    j = np.searchsorted(c[:, 0], part.t + 1e-7, side="right") - 1
    np.testing.assert_allclose(part.setpoint[:, 2], c[j, 1], atol=1e-6)
    # the manifest: the target travels tens of metres in LOITER, error rms about 0.4 m
    assert np.ptp(part.setpoint[:, 1]) > 50
    err = part.pos - part.setpoint
    assert 0.2 < np.sqrt(np.mean(err[:, 0] ** 2)) < 0.7


def test_long_disarmed_gap_is_reported_not_bridged(ap_dir):
    out = quiet(ap_dir / "bag_sample.bin")
    rec = out.flight
    long = [g for g in out.report.gaps if g.length > 600]
    assert long and all(g.topic in ("PSC", "CTUN") for g in long)
    mid = (rec.t > 100) & (rec.t < 600)
    assert np.all(rec.drop[mid] & Drop.GAP) and np.all(np.isnan(rec.pos[mid]))


# ------------------------------------------------------- synthetic 4.1+ log
_CHARS = {"Q": "Q", "f": "f", "B": "B", "M": "B", "Z": "64s", "N": "16s", "n": "4s", "b": "b"}


def _fmt_msg(typ: int, name: str, fmt: str, cols: str) -> bytes:
    length = 3 + struct.calcsize("<" + "".join(_CHARS[c] for c in fmt))
    body = struct.pack("<BB4s16s64s", typ, length, name.encode(), fmt.encode(), cols.encode())
    return b"\xa3\x95\x80" + body


def _msg(typ: int, fmt: str, *values) -> bytes:
    return bytes([0xA3, 0x95, typ]) + struct.pack("<" + "".join(_CHARS[c] for c in fmt), *values)


def synthetic_41_log(path, duration=20.0):
    """A Copter 4.1+ DataFlash log: PSCN/PSCE/PSCD (m, NED) at 10 Hz, MODE, EV, MSG.

    STABILIZE 0-5 s, LOITER 5-15 s, ALT_HOLD 15-20 s; armed at 1 s, airborne at 3 s.
    Target north = sin(0.5 t), east = 0.5 t, down = -(2 + 0.1 t); actual = target - 0.05.
    """
    out = bytearray(_fmt_msg(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns"))
    defs = {
        "PSCN": (201, "TimeUS,TPN,PN,DVN,TVN,VN,DAN,TAN,AN"),
        "PSCE": (202, "TimeUS,TPE,PE,DVE,TVE,VE,DAE,TAE,AE"),
        "PSCD": (203, "TimeUS,TPD,PD,DVD,TVD,VD,DAD,TAD,AD"),
    }
    for name, (typ, cols) in defs.items():
        out += _fmt_msg(typ, name, "Qffffffff", cols)
    out += _fmt_msg(204, "MODE", "QMBB", "TimeUS,Mode,ModeNum,Rsn")
    out += _fmt_msg(205, "EV", "QB", "TimeUS,Id")
    out += _fmt_msg(206, "MSG", "QZ", "TimeUS,Message")
    t_boot = 100.0
    out += _msg(206, "QZ", int(t_boot * 1e6), b"ArduCopter V4.5.7 (synthetic)")
    events = [
        (0.0, "mode", 0),
        (1.0, "ev", 10),
        (3.0, "ev", 28),
        (5.0, "mode", 5),
        (15.0, "mode", 2),
    ]
    k = 0
    for i in range(int(duration * 10) + 1):
        t = 0.1 * i
        while k < len(events) and events[k][0] <= t + 1e-9:
            te, kind, v = events[k]
            us = int((t_boot + te) * 1e6)
            out += _msg(204, "QMBB", us, v, v, 1) if kind == "mode" else _msg(205, "QB", us, v)
            k += 1
        us = int((t_boot + t) * 1e6)
        tgt = {"PSCN": np.sin(0.5 * t), "PSCE": 0.5 * t, "PSCD": -(2 + 0.1 * t)}
        for name, (typ, _) in defs.items():
            out += _msg(typ, "Qffffffff", us, tgt[name], tgt[name] - 0.05, 0, 0, 0, 0, 0, 0)
    path.write_bytes(bytes(out))
    return path


def test_synthetic_copter_41_log(tmp_path):
    from pymavlink import DFReader

    path = synthetic_41_log(tmp_path / "c41.bin")
    # a real DataFlash byte stream: pymavlink reads it back
    r = DFReader.DFReader_binary(str(path), zero_time_base=False)
    first = r.recv_match(type="PSCN")
    assert first.TPN == pytest.approx(0.0) and first.PN == pytest.approx(-0.05)
    out = quiet(path)
    rec, rep = out.flight, out.report
    assert "PSCN/PSCE/PSCD" in rep.setpoint_choice and "4.5.7" in rep.firmware
    assert rep.fields["z"] == {"setpoint": "-PSCD.TPD", "position": "-PSCD.PD"}
    t = rec.t - rec.t[0]
    np.testing.assert_allclose(rec.setpoint[:, 0], 0.5 * t, atol=1e-5)  # east
    np.testing.assert_allclose(rec.setpoint[:, 1], np.sin(0.5 * t), atol=1e-5)  # north
    np.testing.assert_allclose(rec.setpoint[:, 2], 2 + 0.1 * t, atol=1e-5)  # up
    np.testing.assert_allclose(
        rec.pos - rec.setpoint, -0.05 * np.array([1, 1, -1]) * np.ones_like(rec.pos), atol=1e-5
    )
    segs = [
        (s.mode_name, round(s.t_start, 1), round(s.t_end, 1), "".join(s.axes))
        for s in rec.segments()
    ]
    assert segs == [("LOITER", 5.0, 14.9, "xyz"), ("ALT_HOLD", 15.0, 20.0, "z")]
    assert np.all(rec.drop[t < 0.95] & Drop.DISARMED)
    assert np.all(rec.drop[t < 2.95] & Drop.LANDED)


# ------------------------------------------------------------------ damage
def test_truncated_and_corrupt_dataflash(ap_dir, tmp_path):
    data = (ap_dir / "bag_sample.bin").read_bytes()
    full = quiet(ap_dir / "bag_sample.bin", dt=0.1).flight
    for cut in (200_003, 400_001, 700_007):
        p = tmp_path / f"cut{cut}.bin"
        p.write_bytes(data[:cut])
        _, kept, _, why = dataflash_intact(data[:cut])
        assert why == "truncated" and cut - 600 < kept < cut
        with pytest.warns(LogImportWarning, match=rf"truncated.*{kept:,} of {cut:,} bytes"):
            out = import_dataflash(p, ImportOptions(dt=0.1))
        rec = out.flight
        n = rec.n_samples
        assert n > 50 and out.report.intact_bytes == kept
        np.testing.assert_allclose(rec.t, full.t[:n], atol=1e-9)
        ok = rec.kept[: n - 2]
        np.testing.assert_array_equal(rec.pos[: n - 2][ok], full.pos[: n - 2][ok])
    # flipped header bytes: those messages are skipped and counted, the rest imports
    b = bytearray(data)
    starts = [i for i in range(300_000, 600_000) if b[i] == 0xA3 and b[i + 1] == 0x95][::40]
    for i in starts:
        b[i] ^= 0xFF
    p = tmp_path / "flipped.bin"
    p.write_bytes(bytes(b))
    with pytest.warns(LogImportWarning, match="corrupt bytes"):
        out = import_dataflash(p)
    assert out.report.intact_bytes < len(b)
    assert [s.mode_name for s in out.flight.segments() if s.duration > 5][:1] == ["AUTO"]
