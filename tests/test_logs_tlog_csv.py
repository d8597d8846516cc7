"""MAVLink tlog (written with pymavlink's own encoder) and column-mapped CSV import."""

from __future__ import annotations

import struct
import warnings

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.io import Drop, read_record
from pmol.io.logs import (
    ImportOptions,
    LogImportWarning,
    detect_format,
    import_csv,
    import_log,
    parse_column_map,
)


def quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogImportWarning)
        return fn(*args, **kwargs)


# ------------------------------------------------------------------- tlog
def write_tlog(path, corrupt_every=0):
    """20 s of an ArduCopter at 10 Hz (positions 10 Hz, targets 10 Hz, heartbeats 1 Hz).

    GUIDED (4) 0-10 s with position targets (type_mask 0x0DF8: position only),
    10-14 s velocity targets (position ignored: type_mask 0x0DC7), 14-20 s LOITER (5)
    position targets; armed from 1 s; EXTENDED_SYS_STATE on ground until 2 s.
    Target NED = (sin(0.3 t), 0.2 t, -3); position = target delayed by 0.1 s.
    """
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    gcs = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    recv0 = 1.7e9
    out = bytearray()

    def put(t, msg, link=mav):
        out.extend(struct.pack(">Q", int((recv0 + t + 0.003) * 1e6)) + msg.pack(link))

    def target(t):
        return np.sin(0.3 * t), 0.2 * t, -3.0

    for i in range(201):
        t = 0.1 * i
        ms = int(1000 * (5.0 + t))  # boot time 5 s at the start of the log
        if i % 10 == 0:
            mode = 4 if t < 14 else 5
            base = 1 | (128 if t >= 1.0 else 0)
            put(t, mav2.MAVLink_heartbeat_message(2, 3, base, mode, 4, 3))
            put(t, mav2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), gcs)  # a GCS: ignored
            put(t, mav2.MAVLink_extended_sys_state_message(0, 1 if t < 2 else 2))
        x, y, z = target(max(t - 0.1, 0))
        put(t, mav2.MAVLink_local_position_ned_message(ms, x, y, z, 0, 0, 0))
        tx, ty, tz = target(t)
        mask = 0x0DC7 if 10 <= t < 14 else 0x0DF8
        put(
            t,
            mav2.MAVLink_position_target_local_ned_message(
                ms, 1, mask, tx, ty, tz, 0, 0, 0, 0, 0, 0, 0, 0
            ),
        )
        if corrupt_every and i % corrupt_every == 5:
            out[-10] ^= 0xFF  # breaks that packet's CRC
    path.write_bytes(bytes(out))
    return path


def test_tlog_from_pymavlink_writer(tmp_path):
    pytest.importorskip("pymavlink", reason='needs the "logs" extra: pip install "pmol[logs]"')
    path = write_tlog(tmp_path / "flight.tlog")
    assert detect_format(path) == "tlog"
    out = quiet(import_log, path)
    rec, rep = out.flight, out.report
    assert rep.format == "tlog" and rep.firmware == "ArduPilot"
    t = rec.t - rec.t[0]
    assert rec.dt == pytest.approx(0.1) and rec.t[0] == pytest.approx(0.0, abs=1e-6)
    # NED -> ENU: x = east = NED y
    ok = rec.kept[:, 0]
    np.testing.assert_allclose(rec.setpoint[ok, 0], 0.2 * t[ok], atol=1e-6)
    np.testing.assert_allclose(rec.setpoint[ok, 1], np.sin(0.3 * t[ok]), atol=1e-6)
    np.testing.assert_allclose(rec.setpoint[ok, 2], 3.0, atol=1e-6)
    # velocity targets (position bits ignored in type_mask): no setpoint, never held
    vel = (t > 10.05) & (t < 13.95)
    assert np.all(rec.drop[vel] & Drop.NO_SETPOINT) and np.all(np.isnan(rec.setpoint[vel]))
    segs = [(s.mode_name, round(s.t_start, 1), round(s.t_end, 1)) for s in rec.segments()]
    # GUIDED until the first velocity target at 10 s, then LOITER from 14 s
    assert segs == [("GUIDED", 2.0, 9.9), ("LOITER", 14.0, 20.0)]
    assert np.all(rec.drop[t < 0.95] & Drop.DISARMED)
    assert np.all(rec.drop[t < 1.95] & Drop.LANDED)


def test_tlog_with_bad_packets(tmp_path):
    pytest.importorskip("pymavlink", reason='needs the "logs" extra: pip install "pmol[logs]"')
    path = write_tlog(tmp_path / "bad.tlog", corrupt_every=20)
    with pytest.warns(LogImportWarning, match="bad packets"):
        out = import_log(path)
    assert out.flight.n_samples > 150
    # every 20th target packet (i % 20 == 5) was broken: 10 lost, counted, nothing invented
    assert "skipped 10 bad packets" in out.report.warnings[0]
    assert out.report.setpoint.n_raw == 201 - 10 and out.report.position.n_raw == 201


def test_tlog_without_targets_is_refused_by_name(tmp_path):
    pytest.importorskip("pymavlink", reason='needs the "logs" extra: pip install "pmol[logs]"')
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    mav = mav2.MAVLink(None, srcSystem=1, srcComponent=1)
    buf = b"".join(
        struct.pack(">Q", 10**15 + k)
        + mav2.MAVLink_local_position_ned_message(k, 0, 0, 0, 0, 0, 0).pack(mav)
        for k in range(5)
    )
    (tmp_path / "p.tlog").write_bytes(buf)
    with pytest.raises(InputError, match="POSITION_TARGET_LOCAL_NED.*LOCAL_POSITION_NED"):
        import_log(tmp_path / "p.tlog")


# -------------------------------------------------------------------- CSV
def write_optitrack(path, seed=0):
    """100 Hz motion capture, times in ms with jitter, positions in mm, NED;
    `target_*` setpoints and `ot*` positions; 40 ms of dropout (empty cells) at 3 s."""
    rng = np.random.default_rng(seed)
    n = 1000
    t = 10.0 * np.arange(n) + rng.uniform(-0.5, 0.5, n)  # ms
    ts = t / 1000
    north, east, down = np.sin(ts), 0.5 * ts, -1.0 - 0.1 * ts
    rows = ["timestamp,target_x,target_y,target_z,otX,otY,otZ,flight_mode"]
    for k in range(n):
        pos = [1000 * north[k] + 1.0, 1000 * east[k], 1000 * down[k]]
        cells = [
            f"{t[k]:.3f}",
            f"{1000 * north[k]:.3f}",
            f"{1000 * east[k]:.3f}",
            f"{1000 * down[k]:.3f}",
        ]
        cells += ["" if 300 <= k < 304 else f"{v:.3f}" for v in pos]
        cells.append("hover" if ts[k] < 5 else "track")
        rows.append(",".join(cells))
    path.write_text("\n".join(rows) + "\n")
    return path


MAP = (
    "t=timestamp,setpoint_x=target_x,setpoint_y=target_y,setpoint_z=target_z,"
    "pos_x=otX,pos_y=otY,pos_z=otZ,mode=flight_mode"
)


def test_optitrack_csv_with_column_map(tmp_path):
    path = write_optitrack(tmp_path / "ot.csv")
    # the whole file (no flying window): this checks the resampling of every row
    opts = ImportOptions(
        columns=MAP, time_unit="ms", length_unit="mm", frame="ned", flying_window=False
    )
    out = import_csv(path, opts)
    rec, rep = out.flight, out.report
    assert rec.dt == pytest.approx(0.01)
    # independent truth: the raw rows, last one at or before each grid time (zero-order hold)
    raw = np.genfromtxt(path, delimiter=",", skip_header=1, usecols=range(7))
    tr = raw[:, 0] / 1000 - rep.notes["t0_s"]
    i = np.searchsorted(tr, rec.t + 1e-7, side="right") - 1
    kept = rec.kept.all(axis=1)
    np.testing.assert_allclose(rec.setpoint[kept, 0], raw[i, 2][kept] / 1000, atol=1e-9)  # east
    np.testing.assert_allclose(rec.setpoint[kept, 1], raw[i, 1][kept] / 1000, atol=1e-9)  # north
    np.testing.assert_allclose(rec.setpoint[kept, 2], -raw[i, 3][kept] / 1000, atol=1e-9)  # up
    ok = np.isfinite(raw[:, 4])
    want_north = np.interp(rec.t, tr[ok], raw[ok, 4] / 1000)
    np.testing.assert_allclose(rec.pos[kept, 1], want_north[kept], atol=1e-9)
    # the 40 ms dropout (50 ms between valid samples > 3 periods): not interpolated
    hole = (rec.t > tr[299] + 1e-6) & (rec.t < tr[304] - 1e-6)
    assert hole.sum() >= 4 and np.all(rec.drop[hole] & Drop.POSITION_INVALID)
    assert np.all(np.isnan(rec.pos[hole]))
    names = [s.mode_name for s in rec.segments(min_samples=50)]
    assert names == ["hover", "hover", "track"]
    assert rep.fields["x"]["setpoint"] == "ot.csv.target_y*0.001"


def test_csv_map_errors(tmp_path):
    path = write_optitrack(tmp_path / "ot.csv")
    with pytest.raises(InputError, match="--map"):
        parse_column_map("t=timestamp,speed=v")
    with pytest.raises(InputError, match="column 'nope'"):
        import_csv(path, ImportOptions(columns="t=timestamp,setpoint_x=nope,pos_x=otX"))
    with pytest.raises(InputError, match="--map"):
        import_log(path)  # a CSV needs a map


def test_cli_import_csv_and_format_errors(tmp_path, capsys):
    path = write_optitrack(tmp_path / "ot.csv")
    out = tmp_path / "r.csv"
    args = ["import", str(path), "--out", str(out), "--map", MAP]
    assert main(args + ["--time-unit", "ms", "--length-unit", "mm", "--frame", "ned"]) == 0
    text = capsys.readouterr().out
    assert "segments" in text and "column map (NED, ms, mm)" in text
    rec = read_record(out)
    assert rec.has_modes and rec.meta["import"]["format"] == "csv"
    (tmp_path / "x.dat").write_bytes(b"\x00\x01\x02garbage")
    assert main(["import", str(tmp_path / "x.dat"), "--out", str(tmp_path / "y.csv")]) == 2
    err = capsys.readouterr().err
    assert "--format" in err and len(err.strip().splitlines()) == 1
