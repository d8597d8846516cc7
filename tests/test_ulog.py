"""Tests of pmol.io.logs (PX4 log import) and of ``pmol import-ulog``."""

from __future__ import annotations

import json
import re
import warnings

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.io import Drop, read_record
from pmol.io.logs import (
    Gap,
    ImportOptions,
    LogImportWarning,
    import_ulog,
    ned_to_enu,
    ulog_intact_bytes,
)

PX4_LOGS = (
    "sample_px4_events.ulg",
    "offboard_step_gps_interference.ulg",
    "posctl_battery_brownout.ulg",
    "mission_motor_failure.ulg",
)


def quiet(source, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogImportWarning)
        return import_ulog(source, ImportOptions(**options))


@pytest.fixture(scope="module")
def px4_dir():
    pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')
    from conftest import shared_data_dir

    d = shared_data_dir()
    if d is None or not (d / "px4").is_dir():
        pytest.skip("shared/data/px4 not found (set PMOL_SHARED or put shared/ beside the repo)")
    return d / "px4"


@pytest.fixture(scope="module")
def real_log(px4_dir):
    return px4_dir / "sample_px4_events.ulg"


def raw_topics(path, names):
    """Topics read with pyulog directly (independent of pmol): {name: (t s, data)}."""
    from pyulog import ULog

    u = ULog(str(path))
    out = {}
    for d in u.data_list:
        if d.name in names and d.multi_id == 0:
            t = (d.data["timestamp"].astype(np.int64) - u.start_timestamp) / 1e6
            out[d.name] = (t, d.data)
    return out


def zoh(t_raw, values, t):
    """Last raw value at or before each t (NaN before the first)."""
    i = np.searchsorted(t_raw, t + 1e-7, side="right") - 1
    out = np.asarray(values, dtype=float)[np.clip(i, 0, None)]
    return np.where(i >= 0, out, np.nan)


@pytest.fixture(scope="module")
def imported(real_log):
    return quiet(real_log)


# ------------------------------------------------------------ the real log
def test_real_log_takeoff_is_up_about_2m(imported):
    rec, rep = imported.flight, imported.report
    z_sp, z = rec.setpoint[:, 2], rec.pos[:, 2]
    kept = rec.kept[:, 2]
    ground = np.nanmedian(z[:20])
    assert 1.9 < np.nanmax(z_sp[kept]) - ground < 2.4
    assert 1.8 < np.nanmax(z[kept]) - ground < 2.3
    # on kept samples the vehicle tracks its setpoint (lags the takeoff ramp)
    assert np.median(np.abs(z[kept] - z_sp[kept])) < 0.1
    # the README: x and y barely move
    assert np.ptp(rec.pos[kept][:, :2], axis=0).max() < 0.2
    assert rep.setpoint.name == "vehicle_local_position_setpoint"
    assert rep.setpoint.rate == pytest.approx(10.0, rel=0.05)
    assert "trajectory_setpoint 5 Hz" in rep.setpoint_choice


def test_real_log_grid_and_nothing_held(imported, real_log):
    rec = imported.flight
    assert rec.dt == 0.1 and imported.report.dt_source == "vehicle_local_position rate"
    np.testing.assert_allclose(np.diff(rec.t), 0.1, rtol=0, atol=1e-12)
    raw = raw_topics(real_log, {"vehicle_local_position_setpoint"})
    t_sp, sp = raw["vehicle_local_position_setpoint"]
    for j, (f, sign) in enumerate((("y", 1), ("x", 1), ("z", -1))):
        want = sign * zoh(t_sp, sp[f], rec.t)
        nan = np.isnan(want)
        # the latest raw setpoint is NaN: no value in the record, sample dropped
        assert nan.sum() > 100
        assert np.all(np.isnan(rec.setpoint[nan, j]))
        assert np.all(rec.drop[nan, j] & Drop.NO_SETPOINT)
        np.testing.assert_allclose(rec.setpoint[~nan, j], want[~nan], atol=1e-6)
        assert np.all(np.isfinite(rec.setpoint[rec.kept[:, j], j]))


def test_real_log_positions_match_raw(imported, real_log):
    rec = imported.flight
    raw = raw_topics(real_log, {"vehicle_local_position"})
    _, lp = raw["vehicle_local_position"]
    from pyulog import ULog

    start = ULog(str(real_log), ["vehicle_local_position"]).start_timestamp
    for j, (f, flag, sign) in enumerate(
        (("y", "xy_valid", 1), ("x", "xy_valid", 1), ("z", "z_valid", -1))
    ):
        ok = lp[flag].astype(bool)
        tp = (lp["timestamp_sample"][ok].astype(np.int64) - start) / 1e6
        kept = rec.kept[:, j]
        want = np.interp(rec.t, tp, sign * lp[f][ok].astype(float))
        np.testing.assert_allclose(rec.pos[kept, j], want[kept], atol=1e-6)
        # invalid estimates are dropped, not used
        bad = rec.drop[:, j] & Drop.POSITION_INVALID
        assert (bad != 0).sum() == (98 if j < 2 else 4)
    assert imported.report.max_time_offset <= 0.0045


def test_real_log_segments_follow_modes(imported, real_log):
    """Every kept sample: armed, position enabled, in the nav_state read by pyulog."""
    rec = imported.flight
    raw = raw_topics(real_log, {"vehicle_status", "vehicle_land_detected"})
    tv, vs = raw["vehicle_status"]
    nav = zoh(tv, vs["nav_state"], rec.t)
    armed = zoh(tv, vs["arming_state"], rec.t) == 2
    tl, ld = raw["vehicle_land_detected"]
    landed = zoh(tl, ld["landed"], rec.t) == 1
    segs = rec.segments()
    assert [s.mode_name for s in segs] == ["TAKEOFF", "LOITER", "RTL"]
    for s in segs:
        sl = slice(s.start, s.stop)
        assert np.all(nav[sl] == s.mode) and np.all(armed[sl]) and not landed[sl].any()
        assert s.axes == ("x", "y", "z")
    # airborne between takeoff (armed 14.9 s) and landing: the segments cover it
    assert segs[0].t_start == pytest.approx(16.8, abs=0.3) and segs[-1].t_end > 27.0
    kept = rec.kept.any(axis=1)
    assert np.all(armed[kept]) and not landed[kept].any()
    assert np.all(rec.mode == np.where(np.isnan(nav), -1, nav))


def test_real_log_report_counts(imported):
    rep, rec = imported.report, imported.flight
    for stats in (rep.position, rep.setpoint):
        assert stats.n_used + stats.n_dropped == stats.n_raw == 313
    assert rep.n_samples == rec.n_samples
    assert rep.gaps == () and rep.warnings == ()
    assert [m.name for m in rep.modes] == ["LOITER", "TAKEOFF", "LOITER", "RTL", "LOITER"]
    meta = rec.meta["import"]
    assert json.loads(json.dumps(meta)) == meta
    assert meta["n_samples"] == rec.n_samples and len(meta["segments"]) == 3
    assert sum(d["kept"] for d in rep.drops.values()) == int(rec.kept.sum())
    text = rep.summary()
    for word in ("segments    3", "TAKEOFF", "DISARMED", "LANDED", "gaps        none"):
        assert word in text


def test_trajectory_setpoint_not_consumed_is_dropped(real_log):
    out = quiet(real_log, setpoint_topic="trajectory_setpoint")
    rec, rep = out.flight, out.report
    assert rep.setpoint.name == "trajectory_setpoint"
    assert rep.setpoint.rate == pytest.approx(5.0, rel=0.05)
    raw = raw_topics(real_log, {"vehicle_local_position_setpoint"})
    t_c, c = raw["vehicle_local_position_setpoint"]
    ctrl_nan = np.isnan(zoh(t_c, c["z"], rec.t))
    nc = (rec.drop[:, 2] & Drop.NOT_CONSUMED) != 0
    np.testing.assert_array_equal(nc, ctrl_nan & np.isfinite(rec.setpoint[:, 2]) | nc & ctrl_nan)
    assert nc.sum() > 10  # e.g. on the ground after arming, where the controller idles
    assert not rec.kept[ctrl_nan].any()


# ------------------------------------------------------- the other PX4 logs
@pytest.mark.parametrize("name", PX4_LOGS)
def test_every_px4_log_imports_and_segments_are_consistent(px4_dir, name):
    out = quiet(px4_dir / name)
    rec = out.flight
    assert rec.n_samples > 200 and rec.has_modes
    segs = rec.segments()
    assert segs, "no segment"
    for s in segs:
        part = rec.select(s)
        cols = ["xyz".index(a) for a in s.axes]
        assert np.all(np.isfinite(part.setpoint[:, cols])) and np.all(
            np.isfinite(part.pos[:, cols])
        )
        assert np.all(part.mode == s.mode)
    # the record's mode is vehicle_status.nav_state held at the grid times
    raw = raw_topics(px4_dir / name, {"vehicle_status"})
    tv, vs = raw["vehicle_status"]
    nav = zoh(tv, vs["nav_state"], rec.t)
    np.testing.assert_array_equal(rec.mode, np.where(np.isnan(nav), -1, nav))


def test_position_mode_log_drops_velocity_controlled_axes(px4_dir):
    path = px4_dir / "posctl_battery_brownout.ulg"
    out = quiet(path)
    rec = out.flight
    raw = raw_topics(path, {"vehicle_local_position_setpoint"})
    t_sp, sp = raw["vehicle_local_position_setpoint"]
    nan_x = np.isnan(zoh(t_sp, sp["y"], rec.t))  # ENU x = NED y
    nan_z = np.isnan(zoh(t_sp, sp["z"], rec.t))
    assert 0.3 < nan_x.mean() < 0.7 and 0.4 < nan_z.mean() < 0.8  # sticks moved often
    assert not rec.kept[nan_x, 0].any() and not rec.kept[nan_z, 2].any()
    assert np.all(np.isnan(rec.setpoint[nan_x, 0]))  # never held
    assert {s.mode_name for s in rec.segments()} == {"POSCTL"}
    xy = rec.segments(axes="xy", min_samples=50)
    assert xy and all(s.duration > 4.9 for s in xy)


def test_mission_log_without_control_mode_warns_and_reports_holes(px4_dir):
    path = px4_dir / "mission_motor_failure.ulg"
    with pytest.warns(LogImportWarning, match="vehicle_control_mode"):
        out = import_ulog(path)
    assert any("nav_state" in w for w in out.report.warnings)
    assert out.report.gaps  # logger dropouts in position and setpoint topics
    holes = quiet(path, setpoint_topic="trajectory_setpoint").report
    long = [g for g in holes.gaps if g.topic == "trajectory_setpoint" and g.length > 1.0]
    assert len(long) >= 5 and max(g.length for g in long) == pytest.approx(1.81, abs=0.02)
    rec = quiet(path, setpoint_topic="trajectory_setpoint").flight
    for g in long:
        inside = (rec.t > g.start + 1e-6) & (rec.t < g.end - 1e-6)
        assert np.all(rec.drop[inside] & Drop.GAP) and np.all(np.isnan(rec.setpoint[inside]))
    assert {s.mode_name for s in rec.segments()} <= {"MISSION", "RTL"}


def test_offboard_log_has_one_offboard_segment(px4_dir):
    rec = quiet(px4_dir / "offboard_step_gps_interference.ulg").flight
    segs = rec.segments(min_samples=20)
    assert [s.mode_name for s in segs] == ["OFFBOARD"]
    assert segs[0].duration > 50 and segs[0].axes == ("x", "y", "z")
    part = rec.select(segs[0])
    assert 0.7 < np.ptp(part.setpoint[:, 0]) < 1.0  # the ~0.85 m step east


# --------------------------------------------------------- truncated, corrupt
@pytest.mark.parametrize("cut", [300_000, 700_003, 1_100_017])
def test_truncated_log_imports_what_is_intact(real_log, tmp_path, cut):
    data = real_log.read_bytes()
    path = tmp_path / "cut.ulg"
    path.write_bytes(data[:cut])
    intact, why = ulog_intact_bytes(data[:cut])
    assert why == "truncated" and cut - 1000 < intact < cut
    with warnings.catch_warnings(record=True) as caught:  # a short cut warns of more too
        warnings.simplefilter("always")
        out = import_ulog(path, ImportOptions(dt=0.1))
    said = [str(w.message) for w in caught if issubclass(w.category, LogImportWarning)]
    assert any(re.search(rf"truncated.*{intact:,} of {cut:,} bytes", s) for s in said), said
    full = quiet(real_log).flight
    rec = out.flight
    assert out.report.intact_bytes == intact and out.report.file_bytes == cut
    # what is there is the start of the full flight, sample for sample
    n = rec.n_samples
    assert n > 30 and rec.t[-1] < full.t[-1]
    np.testing.assert_array_equal(rec.t, full.t[:n])
    np.testing.assert_array_equal(rec.pos[: n - 2], full.pos[: n - 2])


def test_flipped_bytes_do_not_break_the_import(real_log, tmp_path):
    data = bytearray(real_log.read_bytes())
    rng = np.random.default_rng(7)
    for i in rng.integers(50_000, len(data), 40):
        data[i] ^= 0xFF
    path = tmp_path / "flipped.ulg"
    path.write_bytes(bytes(data))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = import_ulog(path)
    assert any(issubclass(w.category, LogImportWarning) for w in caught)
    assert out.report.intact_bytes < len(data)
    assert out.flight.n_samples > 30 and np.all(np.abs(out.flight.pos[out.flight.kept]) < 1e6)


def test_intact_walk():
    assert ulog_intact_bytes(b"not a log") == (0, "corrupt")


# --------------------------------------------------------- synthetic logs
class FakeDataset:
    def __init__(self, name, data, multi_id=0):
        self.name, self.data, self.multi_id = name, data, multi_id


class FakeULog:
    def __init__(self, start_timestamp, datasets):
        self.start_timestamp, self.data_list = start_timestamp, datasets

    def __repr__(self):
        return "<fake ulog>"


START = 5_000_000


def _ts(t):
    return (START + np.round(np.asarray(t) * 1e6)).astype(np.uint64)


def fake_log(sp_fields=("position[0]", "position[1]", "position[2]"), states=True):
    """Position at 10 Hz, x = 2t, y = -t, z = -t^2 (NED), samples 0.5 and 2.1-2.4 s
    missing, z invalid at 1.2 s, sample 0.8 s logged twice. Setpoint at 5 Hz,
    j = 0..15 at 0.2 j s: NED (10 + j, 20 + j, -(1 + j)), all NaN at j = 0, y NaN at j = 3.
    States: armed from 0 s, landed until 0.25 s, POSCTL, then ALTCTL (z only) from 1.55 s."""
    ks = [k for k in range(31) if k != 5 and not 21 <= k <= 24]
    ks = sorted(ks + [8])
    t = np.array(ks) * 0.1
    x, y, z = 2 * t, -t, -(t**2)
    dup = np.flatnonzero(np.array(ks) == 8)[1]
    x[dup] = y[dup] = z[dup] = 99.0  # the repeated timestamp carries junk
    z_valid = np.array([k != 12 for k in ks], dtype=np.uint8)
    pos = FakeDataset(
        "vehicle_local_position",
        {
            "timestamp": _ts(t),
            "x": x,
            "y": y,
            "z": z,
            "xy_valid": np.ones(len(ks), np.uint8),
            "z_valid": z_valid,
        },
    )
    j = np.arange(16)
    spx, spy, spz = 10.0 + j, 20.0 + j, -(1.0 + j)
    spx[0] = spy[0] = spz[0] = np.nan
    spy[3] = np.nan
    sp = FakeDataset(
        "trajectory_setpoint",
        {"timestamp": _ts(0.2 * j), sp_fields[0]: spx, sp_fields[1]: spy, sp_fields[2]: spz},
    )
    sets = [pos, sp]
    if states:
        ts = _ts([-0.5, 1.55])
        sets += [
            FakeDataset(
                "vehicle_status",
                {"timestamp": ts, "nav_state": np.array([2, 1]), "arming_state": np.array([2, 2])},
            ),
            FakeDataset(
                "vehicle_control_mode",
                {
                    "timestamp": ts,
                    "flag_control_position_enabled": np.array([1, 0], np.uint8),
                    "flag_control_altitude_enabled": np.array([1, 1], np.uint8),
                },
            ),
            FakeDataset(
                "vehicle_land_detected",
                {"timestamp": _ts([-0.5, 0.25]), "landed": np.array([1, 0], np.uint8)},
            ),
        ]
    return FakeULog(START, sets)


def test_synthetic_resampling_by_hand():
    out = quiet(fake_log())
    rec, rep = out.flight, out.report
    t = 0.1 * np.arange(31)  # 0 .. 3.0 s, the gap 2.0 .. 2.5 s marked, not cut
    np.testing.assert_allclose(rec.t, t, atol=1e-12)
    assert rec.dt == 0.1 and rec.vehicle == "px4"
    # positions (ENU = NED y, NED x, -NED z); z interpolated by hand at 0.5 and 1.2 s
    z = t**2
    z[5] = (0.4**2 + 0.6**2) / 2
    z[12] = (1.1**2 + 1.3**2) / 2
    want = np.column_stack([-t, 2 * t, z])
    gap = (t > 2.0 + 1e-9) & (t < 2.5 - 1e-9)
    np.testing.assert_allclose(rec.pos[~gap], want[~gap], atol=1e-12)
    assert np.all(np.isnan(rec.pos[gap]))  # nothing across a gap
    assert np.all(rec.drop[gap] & Drop.GAP)
    assert rep.gaps == (Gap("vehicle_local_position", 2.0, 2.5),)
    # setpoints: zero-order hold of sample j = floor(t / 0.2); NaN never held
    jj = np.arange(31) // 2
    east = 20.0 + jj
    east[(jj == 0) | (jj == 3)] = np.nan
    sp = np.column_stack([east, 10.0 + jj, 1.0 + jj])
    sp[jj == 0] = np.nan
    np.testing.assert_array_equal(np.isnan(rec.setpoint), np.isnan(sp))
    np.testing.assert_allclose(rec.setpoint[~np.isnan(sp)], sp[~np.isnan(sp)])
    nos = (rec.drop & Drop.NO_SETPOINT) != 0
    assert np.flatnonzero(nos[:, 0]).tolist() == [0, 1, 6, 7]
    # states: landed until 0.25 s, ALTCTL (z only) from 1.55 s
    assert np.all(rec.drop[:3] & Drop.LANDED) and not (rec.drop[3:] & Drop.LANDED).any()
    altctl = t >= 1.55
    assert np.all(rec.drop[altctl, :2] & Drop.NOT_POSITION_MODE)
    assert not (rec.drop[:, 2] & Drop.NOT_POSITION_MODE).any()
    np.testing.assert_array_equal(rec.mode, np.where(altctl, 1, 2))
    segs = [(s.start, s.stop, s.mode_name, s.axes) for s in rec.segments(min_samples=1)]
    assert segs == [
        (3, 6, "POSCTL", ("x", "y", "z")),
        (6, 8, "POSCTL", ("y", "z")),
        (8, 16, "POSCTL", ("x", "y", "z")),  # z invalid at 1.2 s: 1.1 .. 1.3 s bridged
        (16, 21, "ALTCTL", ("z",)),
        (25, 31, "ALTCTL", ("z",)),
    ]
    # counts
    assert (rep.position.n_raw, rep.position.n_dropped, rep.position.n_missing) == (27, 1, 1)
    assert (rep.setpoint.n_raw, rep.setpoint.n_missing) == (16, 2)
    assert rep.n_interpolated == 2  # 0.5 s (missing) and 1.2 s (invalid z)


def test_synthetic_cut_and_raise():
    out = quiet(fake_log(), on_gap="cut")
    assert out.flight.t[0] == pytest.approx(0.0) and out.flight.t[-1] == pytest.approx(2.0)
    with pytest.raises(InputError, match=r"vehicle_local_position.*2\.000\.\.2\.500"):
        quiet(fake_log(), on_gap="raise")
    bridged = quiet(fake_log(), max_gap=0.6).flight
    k = int(np.argmin(np.abs(bridged.t - 2.2)))
    assert bridged.pos[k, 2] == pytest.approx(4.0 + (6.25 - 4.0) * 0.2 / 0.5, abs=1e-12)
    assert bridged.kept[k, 2]


def test_synthetic_dt_and_ref_arguments():
    out = quiet(fake_log(), dt=0.2, ref=lambda t: np.zeros((t.size, 3)), vehicle="x500")
    rec = out.flight
    assert out.report.dt_source == "argument" and rec.n_samples == 16 and rec.vehicle == "x500"
    np.testing.assert_array_equal(rec.route, 0.0)
    np.testing.assert_array_equal(rec.shift[rec.kept], rec.setpoint[rec.kept])
    with pytest.raises(InputError, match="dt"):
        import_ulog(fake_log(), ImportOptions(dt=0.0))


def test_missing_states_degrade_with_warnings():
    with pytest.warns(LogImportWarning, match="nav_state"):
        out = import_ulog(fake_log(states=False))
    assert out.flight.segments() == []  # modes unknown: nothing kept
    log = fake_log()
    log.data_list = [d for d in log.data_list if d.name != "vehicle_control_mode"]
    with pytest.warns(LogImportWarning, match="vehicle_control_mode"):
        out = import_ulog(log)
    # nav_state fallback: POSCTL xyz, ALTCTL z, as with the flags
    np.testing.assert_array_equal(out.flight.drop, quiet(fake_log()).flight.drop)


def test_old_px4_field_names():
    old = quiet(fake_log(sp_fields=("x", "y", "z")))
    new = quiet(fake_log())
    np.testing.assert_array_equal(old.flight.setpoint, new.flight.setpoint)
    assert old.report.fields["x"]["setpoint"] == "trajectory_setpoint.y"
    assert new.report.fields["z"]["setpoint"] == "-trajectory_setpoint.position[2]"


def test_missing_topics_are_named():
    log = fake_log()
    battery = FakeDataset("battery_status", {"timestamp": np.array([1], np.uint64)})
    no_sp = FakeULog(START, [log.data_list[0], battery])
    with pytest.raises(InputError) as exc:
        import_ulog(no_sp)
    msg = str(exc.value)
    for name in ("trajectory_setpoint", "vehicle_local_position_setpoint", "battery_status"):
        assert name in msg
    no_pos = FakeULog(START, [log.data_list[1]])
    with pytest.raises(InputError, match=r"'vehicle_local_position'.*\['trajectory_setpoint'\]"):
        import_ulog(no_pos)


def test_too_few_setpoints_names_the_topic_fields():
    log = fake_log()
    sp = log.data_list[1]
    sp.data = {k: v[:2] for k, v in sp.data.items()}
    sp.data["timestamp"] = np.array([0, 0], np.uint64)  # both times invalid
    with pytest.raises(InputError, match=r"trajectory_setpoint\.position\[1\]"):
        quiet(log)


def test_ned_to_enu():
    np.testing.assert_array_equal(ned_to_enu([[1.0, 2.0, 3.0]]), [[2.0, 1.0, -3.0]])


def test_not_a_ulog(tmp_path):
    pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')
    (tmp_path / "x.ulg").write_text("definitely not a ULog")
    with pytest.raises(InputError, match="a PX4 ULog file"):
        import_ulog(tmp_path / "x.ulg")
    with pytest.raises(FileNotFoundError):
        import_ulog(tmp_path / "missing.ulg")


# --------------------------------------------------------------------- CLI
def test_cli_writes_record_and_report(real_log, tmp_path, capsys):
    pytest.importorskip("pyarrow", reason='needs the "logs" extra: pip install "pmol[logs]"')
    out = tmp_path / "flight.parquet"
    assert main(["import-ulog", str(real_log), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("10.4 Hz", "5 Hz", "dt          0.1 s", "segments    3", "gaps        none"):
        assert word in text
    rec = read_record(out)
    assert rec.vehicle == "sample_px4_events" and rec.dt == 0.1
    assert rec.equals(quiet(real_log).flight)
    assert main(["import", str(real_log), "--out", str(tmp_path / "f.csv"), "--dt", "0.2"]) == 0
    back = read_record(tmp_path / "f.csv")
    assert back.dt == 0.2 and [s.mode_name for s in back.segments()][0] == "TAKEOFF"


def test_cli_writes_nothing_on_error(real_log, tmp_path, capsys):
    from pyulog import ULog

    u = ULog(str(real_log), ["vehicle_local_position"])
    if not hasattr(u, "write_ulog"):
        pytest.skip("this pyulog cannot write ULog files")
    u.write_ulog(str(tmp_path / "nosp.ulg"))
    out = tmp_path / "r.csv"
    assert main(["import-ulog", str(tmp_path / "nosp.ulg"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "trajectory_setpoint" in err and "vehicle_local_position" in err
    assert len(err.strip().splitlines()) == 1
    assert main(["import", str(tmp_path / "none.ulg"), "--out", str(out)]) == 2
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nosp.ulg"]


def test_without_pyulog(tmp_path, monkeypatch):
    import sys

    from pmol.errors import OptionalDependencyError

    (tmp_path / "x.ulg").write_bytes(b"ULog\x01\x12\x35" + bytes(9))
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(OptionalDependencyError, match=r"pyulog.*pmol\[logs\]"):
        import_ulog(tmp_path / "x.ulg")
