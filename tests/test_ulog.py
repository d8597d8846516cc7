"""Tests of pmol.io.ulog (PX4 log import) and of ``pmol import-ulog``."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.io.records import read_record
from pmol.io.ulog import Gap, import_ulog, ned_to_enu

LOG_NAME = "sample_px4_events.ulg"


def _px4_candidates() -> list[Path]:
    repo = Path(__file__).resolve().parents[1]
    cands = []
    env = os.environ.get("PMOL_SHARED")
    if env:
        cands += [Path(env) / "data" / "px4", Path(env) / "px4", Path(env)]
    cands += [repo.parent / "shared" / "data" / "px4", repo / "shared" / "data" / "px4"]
    return cands


@pytest.fixture(scope="module")
def real_log() -> Path:
    pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')
    for c in _px4_candidates():
        if (c / LOG_NAME).is_file():
            return c / LOG_NAME
    pytest.skip(
        f"PX4 sample log {LOG_NAME} not found in {[str(c) for c in _px4_candidates()]}; "
        "set PMOL_SHARED to the shared/ folder"
    )


@pytest.fixture(scope="module")
def raw(real_log):
    """The raw topics, read with pyulog directly (independent of pmol)."""
    from pyulog import ULog

    u = ULog(str(real_log))
    out = {"start": u.start_timestamp}
    for name in (
        "trajectory_setpoint",
        "vehicle_local_position",
        "vehicle_local_position_setpoint",
    ):
        out[name] = u.get_dataset(name).data
    return out


@pytest.fixture(scope="module")
def imported(real_log):
    return import_ulog(real_log)


# ------------------------------------------------------------ the real log
def test_real_log_takeoff_is_up_about_2m(imported):
    rec, rep = imported.record, imported.report
    z_sp, z = rec.setpoint[:, 2], rec.pos[:, 2]
    # the first large setpoint excursion (the takeoff) goes up: positive in ENU
    first_big = np.flatnonzero(np.abs(z_sp - z_sp[0]) > 1.0)[0]
    assert z_sp[first_big] - z_sp[0] > 1.0
    assert 1.9 < z_sp.max() - z_sp[0] < 2.4
    assert 1.8 < z.max() - z[0] < 2.3
    # the vehicle reached its setpoint near the top (within 0.15 m)
    top = np.argmax(z)
    assert abs(z[top] - z_sp[top]) < 0.15
    # x, y barely move (README: "x and y barely move")
    assert np.ptp(rec.pos[:, :2], axis=0).max() < 0.2
    assert rep.setpoint.name == "trajectory_setpoint"


def test_real_log_grid_is_uniform_and_finite(imported):
    rec, rep = imported.record, imported.report
    assert rec.dt == 0.1 and rep.dt_source == "position topic"
    np.testing.assert_allclose(np.diff(rec.t), 0.1, rtol=0, atol=1e-12)
    for a in (rec.t, rec.ref, rec.setpoint, rec.pos, rec.shift):
        assert np.all(np.isfinite(a))
    np.testing.assert_array_equal(rec.shift, 0.0)  # the reference is the setpoint
    np.testing.assert_array_equal(rec.ref, rec.setpoint)


def test_real_log_matches_raw_topics(imported, raw):
    """Second implementation: NED -> ENU by hand, interpolation and hold from raw arrays."""
    rec = imported.record
    lp = raw["vehicle_local_position"]
    valid = lp["xy_valid"].astype(bool) & lp["z_valid"].astype(bool)
    tp = (lp["timestamp_sample"][valid].astype(np.int64) - raw["start"]) / 1e6
    east, north, up = lp["y"][valid], lp["x"][valid], -lp["z"][valid].astype(np.float64)
    np.testing.assert_allclose(rec.pos[:, 0], np.interp(rec.t, tp, east), atol=1e-9)
    np.testing.assert_allclose(rec.pos[:, 1], np.interp(rec.t, tp, north), atol=1e-9)
    np.testing.assert_allclose(rec.pos[:, 2], np.interp(rec.t, tp, up), atol=1e-9)
    ts = raw["trajectory_setpoint"]
    tsp = (ts["timestamp"].astype(np.int64) - raw["start"]) / 1e6
    for k in range(0, rec.n_samples, 7):
        j = max(i for i in range(tsp.size) if tsp[i] <= rec.t[k] + 1e-7)
        want = [ts["position[1]"][j], ts["position[0]"][j], -ts["position[2]"][j]]
        np.testing.assert_allclose(rec.setpoint[k], want, atol=1e-9)
    # the grid sits on the raw position samples up to their 4 ms jitter
    assert imported.report.max_time_offset <= 0.0045


def test_real_log_report_counts(imported, raw):
    rep, rec = imported.report, imported.record
    lp, ts = raw["vehicle_local_position"], raw["trajectory_setpoint"]
    for stats, data in ((rep.position, lp), (rep.setpoint, ts)):
        assert stats.n_raw == data["timestamp"].size
        assert stats.n_used + stats.n_missing + stats.n_dropped == stats.n_raw
    invalid = ~(lp["xy_valid"].astype(bool) & lp["z_valid"].astype(bool))
    assert rep.position.n_missing == int(invalid.sum()) == 98
    leading_nan = int(np.argmax(np.isfinite(ts["position[0]"])))
    assert rep.setpoint.n_missing == leading_nan == 50
    assert rep.n_samples == rec.n_samples == int(np.floor(np.ptp(rep.span) / rep.dt + 1e-9)) + 1
    assert rep.n_measured + rep.n_interpolated == rep.n_samples
    assert rep.n_interpolated == 0 and rep.gaps == () and not rep.cut
    # one grid sample per raw position sample inside the span, give or take one
    tp = (lp["timestamp_sample"][~invalid].astype(np.int64) - raw["start"]) / 1e6
    inside = int(((tp >= rep.span[0] - 1e-9) & (tp <= rep.span[1] + 1e-9)).sum())
    assert abs(inside - rep.n_samples) <= 1
    assert rep.position.rate == pytest.approx(10.0, rel=0.05)
    assert rep.setpoint.rate == pytest.approx(5.0, rel=0.05)
    assert rep.common_span[0] <= rep.span[0] and rep.span[1] <= rep.common_span[1]
    meta = rec.meta["import_ulog"]
    assert json.loads(json.dumps(meta)) == meta
    assert meta["n_samples"] == rec.n_samples


def test_real_log_local_position_setpoint_nan_is_held(real_log, raw):
    out = import_ulog(real_log, setpoint_topic="vehicle_local_position_setpoint")
    rec, rep = out.record, out.report
    assert rep.setpoint.name == "vehicle_local_position_setpoint"
    assert np.all(np.isfinite(rec.setpoint))
    sp = raw["vehicle_local_position_setpoint"]
    nan_rows = np.flatnonzero(np.isnan(sp["z"]))
    first = np.flatnonzero(np.isfinite(sp["z"]))[0]
    assert rep.setpoint.n_missing == first  # leading NaN samples are dropped
    later = int((nan_rows > first).sum())  # NaN samples after the first finite one: held
    assert later > 0 and rep.setpoint_nan_raw == (later, later, later)
    assert rep.n_setpoint_held > 0
    held = rep.setpoint_nan_held[:, 2]
    # held samples carry the last finite raw value
    last_finite = -sp["z"][np.flatnonzero(np.isfinite(sp["z"]))[-1]]
    np.testing.assert_allclose(rec.setpoint[held, 2], last_finite, atol=1e-9)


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


def fake_log(sp_fields=("position[0]", "position[1]", "position[2]"), extra=()):
    """Position at 10 Hz, x = 2t, y = -t, z = -t^2 (NED), samples 0.5 and 2.1-2.4 s
    missing, z invalid at 1.2 s, sample 0.8 s logged twice. Setpoint at 5 Hz,
    j = 0..15 at 0.2 j s: NED (10 + j, 20 + j, -(1 + j)), all NaN at j = 0, y NaN at j = 3."""
    ks = [k for k in range(31) if k != 5 and not 21 <= k <= 24]
    ks = sorted(ks + [8])
    t = np.array(ks) * 0.1
    ts = (START + 100_000 * np.array(ks)).astype(np.uint64)
    x, y, z = 2 * t, -t, -(t**2)
    dup = np.flatnonzero(np.array(ks) == 8)[1]
    x[dup] = y[dup] = z[dup] = 99.0  # the repeated timestamp carries junk
    z_valid = np.array([k != 12 for k in ks], dtype=np.uint8)
    pos = FakeDataset(
        "vehicle_local_position",
        {
            "timestamp": ts,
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
        {
            "timestamp": (START + 200_000 * j).astype(np.uint64),
            sp_fields[0]: spx,
            sp_fields[1]: spy,
            sp_fields[2]: spz,
        },
    )
    return FakeULog(START, [pos, sp, *extra])


def test_synthetic_resampling_by_hand():
    out = import_ulog(fake_log())
    rec, rep = out.record, out.report
    t = 0.2 + 0.1 * np.arange(19)  # longest gap-free span 0.2 .. 2.0 s
    np.testing.assert_allclose(rec.t, t, atol=1e-12)
    assert rec.dt == 0.1 and rec.vehicle == "px4"
    # positions (ENU = NED y, NED x, -NED z); z interpolated by hand at 0.5 and 1.2 s
    z = t**2
    z[3] = (0.4**2 + 0.6**2) / 2  # 0.26
    z[10] = (1.1**2 + 1.3**2) / 2  # 1.45
    np.testing.assert_allclose(rec.pos, np.column_stack([-t, 2 * t, z]), atol=1e-12)
    assert np.flatnonzero(rep.pos_interpolated).tolist() == [3, 10]
    assert rep.n_interpolated == 2 and rep.n_measured == 17
    # setpoints: zero-order hold of sample j = floor(t / 0.2); NED y NaN at j = 3 holds 22
    jj = 1 + np.arange(19) // 2
    east = 20.0 + jj
    east[jj == 3] = 22.0
    np.testing.assert_allclose(rec.setpoint, np.column_stack([east, 10.0 + jj, 1.0 + jj]))
    assert np.flatnonzero(rep.setpoint_nan_held[:, 0]).tolist() == [4, 5]
    assert not rep.setpoint_nan_held[:, 1:].any()
    assert rep.setpoint_nan_raw == (1, 0, 0)
    # counts
    assert (rep.position.n_raw, rep.position.n_dropped, rep.position.n_missing) == (27, 1, 1)
    assert rep.position.n_used == 25
    assert (rep.setpoint.n_raw, rep.setpoint.n_missing, rep.setpoint.n_used) == (16, 1, 15)
    assert rep.gaps == (Gap("vehicle_local_position", 2.0, 2.5),)
    assert rep.gaps[0].length == pytest.approx(0.5)
    assert rep.cut and rep.common_span == pytest.approx((0.2, 3.0))
    assert rep.span == pytest.approx((0.2, 2.0))
    assert rep.max_gap == pytest.approx({"trajectory_setpoint": 0.6, "vehicle_local_position": 0.3})
    assert rec.meta["import_ulog"]["interpolated_ranges"] == [[3, 4], [10, 11]]
    assert "gaps        1 longer than max_gap" in rep.summary()


def test_synthetic_larger_max_gap_bridges():
    out = import_ulog(fake_log(), max_gap=0.6)
    rec, rep = out.record, out.report
    assert rep.gaps == () and not rep.cut and rec.n_samples == 29  # 0.2 .. 3.0 s
    k = int(np.argmin(np.abs(rec.t - 2.2)))
    assert rec.pos[k, 2] == pytest.approx(4.0 + (6.25 - 4.0) * 0.2 / 0.5, abs=1e-12)  # 4.9
    assert rep.n_interpolated == 2 + 4  # 0.5, 1.2 and 2.1 .. 2.4 s


def test_synthetic_gap_can_raise():
    with pytest.raises(InputError, match=r"vehicle_local_position.*0\.3 s.*2\.000\.\.2\.500"):
        import_ulog(fake_log(), on_gap="raise")


def test_synthetic_dt_and_ref_arguments():
    out = import_ulog(fake_log(), dt=0.2, ref=lambda t: np.zeros((t.size, 3)), vehicle="x500")
    rec = out.record
    assert out.report.dt_source == "argument" and rec.n_samples == 10 and rec.vehicle == "x500"
    np.testing.assert_array_equal(rec.ref, 0.0)
    np.testing.assert_array_equal(rec.shift, rec.setpoint)
    with pytest.raises(InputError, match="dt"):
        import_ulog(fake_log(), dt=0.0)


def test_old_px4_field_names_and_fallback():
    old = import_ulog(fake_log(sp_fields=("x", "y", "z")))
    np.testing.assert_array_equal(old.record.setpoint, import_ulog(fake_log()).record.setpoint)
    # trajectory_setpoint NaN everywhere: fall back to vehicle_local_position_setpoint
    log = fake_log()
    for f in ("position[0]", "position[1]", "position[2]"):
        log.data_list[1].data[f] = np.full(16, np.nan)
    lps = FakeDataset(
        "vehicle_local_position_setpoint",
        {
            "timestamp": (START + 100_000 * np.arange(31)).astype(np.uint64),
            "x": np.ones(31),
            "y": np.full(31, 2.0),
            "z": np.full(31, -3.0),
        },
    )
    log.data_list.append(lps)
    out = import_ulog(log)
    assert out.report.setpoint.name == "vehicle_local_position_setpoint"
    np.testing.assert_array_equal(out.record.setpoint, np.tile([2.0, 1.0, 3.0], (21, 1)))


def test_missing_topics_are_named():
    log = fake_log()
    battery = FakeDataset("battery_status", {"timestamp": np.array([1], np.uint64)})
    no_sp = FakeULog(START, [log.data_list[0], battery])
    with pytest.raises(InputError) as exc:
        import_ulog(no_sp)
    msg = str(exc.value)
    for name in (
        "trajectory_setpoint",
        "vehicle_local_position_setpoint",
        "battery_status",
        "vehicle_local_position",
    ):
        assert name in msg
    no_pos = FakeULog(START, [log.data_list[1]])
    with pytest.raises(InputError, match=r"'vehicle_local_position'.*\['trajectory_setpoint'\]"):
        import_ulog(no_pos)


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
    out = tmp_path / "flight.parquet"
    pytest.importorskip("pyarrow", reason='needs the "logs" extra: pip install "pmol[logs]"')
    assert main(["import-ulog", str(real_log), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("10 Hz", "5 Hz", "dt          0.1 s", "interpolated", "gaps        none"):
        assert word in text
    rec = read_record(out)
    assert rec.vehicle == "sample_px4_events" and rec.dt == 0.1
    np.testing.assert_array_equal(rec.pos, import_ulog(real_log).record.pos)
    assert (
        main(["import-ulog", str(real_log), "--out", str(tmp_path / "f.csv"), "--dt", "0.2"]) == 0
    )
    assert read_record(tmp_path / "f.csv").dt == 0.2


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
    assert main(["import-ulog", str(tmp_path / "none.ulg"), "--out", str(out)]) == 2
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["nosp.ulg"]


def test_without_pyulog(tmp_path, monkeypatch):
    import sys

    from pmol.errors import OptionalDependencyError

    (tmp_path / "x.ulg").write_bytes(b"ULog\x01\x12")
    monkeypatch.setitem(sys.modules, "pyulog", None)
    with pytest.raises(OptionalDependencyError, match=r"pyulog.*pmol\[logs\]"):
        import_ulog(tmp_path / "x.ulg")
