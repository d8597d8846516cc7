"""Crazyflie logs (``--format crazyflie``, and found without it): every shared NanoBench
flight, and the same flights as cflib/cfclient would log them (``stateEstimate.x``,
``ctrltarget.x``, a ``Timestamp`` in ms that wraps)."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.io import ImportOptions, import_log, read_record
from pmol.io.logs import crazyflie_columns, detect_format, looks_like_crazyflie


@pytest.fixture
def flights(shared_data):
    files = sorted((shared_data / "crazyflie").glob("B*.csv"))
    assert files
    return files


def _source(path):
    a = np.genfromtxt(path, delimiter=",", names=True)
    return a


def _match(rec, a, t0, pos_cols):
    """Largest |record - source| (m) over the window: positions (interpolated at the grid
    times) and setpoints (the last sample at or before each grid time)."""
    ts = a["t"] - t0
    tq = rec.t
    pos = np.column_stack([np.interp(tq, ts, a[c]) for c in pos_cols])
    i = np.searchsorted(ts, tq + 1e-7, side="right") - 1
    sp = np.column_stack([a[f"sp_ctrltarget_{k}"][i] for k in "xyz"])
    return float(np.abs(rec.pos - pos).max()), float(np.abs(rec.setpoint - sp).max())


def test_every_shared_flight_within_1_cm_over_its_window(flights):
    for f in flights:
        assert detect_format(f) == "crazyflie", f.name
        with pytest.warns() if f.stem == "B2_circle_medium_rep3" else _nowarn():
            out = import_log(f, ImportOptions())
        rec, rep = out.flight, out.report
        assert rep.format == "crazyflie"
        a = _source(f)
        ep, es = _match(rec, a, rep.notes["t0_s"], ("px", "py", "pz"))
        assert ep < 0.01 and es < 0.01, (f.name, ep, es)
        # the window starts after the take-off: the setpoint is at its flying height and
        # the vehicle there too; the record keeps the flight, from 0.5 s of rest on the
        # ground before the take-off (a step response the learner uses) to the landing
        w = rep.window
        assert w["source"] == "found" and 0.04 < w["ground_m"] < 0.08
        k = int(np.searchsorted(rec.t, w["t_start"] - 1e-9))
        assert w["t_start"] > 4.0 and rec.setpoint[k, 2] > w["ground_m"] + 0.4
        assert abs(rec.pos[k, 2] - rec.setpoint[k, 2]) < 0.25
        assert w["flight_t"][0] == pytest.approx(rec.t[0], abs=1e-6)
        assert abs(rec.pos[0, 2] - w["ground_m"]) < 0.02  # at rest on the ground
        assert rec.setpoint[0, 2] < w["ground_m"] + 0.1
        assert "motion capture (px, py, pz)" in rep.notes["position_source"]
        assert "degrees" in rep.notes["crazyflie"]["yaw_setpoint"]
        if f.stem == "B2_circle_medium_rep3":  # the estimator diverges at ~32 s
            assert rec.t[-1] < 33.0
            assert any("crash" in x or "landing" in x for x in rep.warnings)
        else:
            assert rec.t[-1] > 34.0 and not rep.warnings, (f.name, rep.warnings)


class _nowarn:
    def __enter__(self):
        import warnings

        self._cm = warnings.catch_warnings()
        self._cm.__enter__()
        warnings.simplefilter("error")

    def __exit__(self, *exc):
        self._cm.__exit__(*exc)


def _cflib_log(path, out, *, mocap: bool, wrap: bool):
    """The flight as cfclient logs it: ``Timestamp`` (ms, 24 bits) and cflib names."""
    a = _source(path)
    ms = np.round((a["t"] - a["t"][0]) * 1000).astype(np.int64)
    if wrap:
        ms = (ms + 2**24 - 20_000) % 2**24  # the Crazyflie's clock wraps 20 s into the log
    cols = {"Timestamp": ms}
    for k in "xyz":
        cols[f"stateEstimate.{k}"] = a[f"est_stateEstimate_{k}"]
    for k in "xyz":
        cols[f"ctrltarget.{k}"] = a[f"sp_ctrltarget_{k}"]
    cols["ctrltarget.yaw"] = a["sp_ctrltarget_yaw"]
    if mocap:
        for k in "xyz":
            cols[f"locSrv.{k}"] = a[f"p{k}"]
    names = list(cols)
    rows = np.column_stack([cols[n] for n in names])
    with open(out, "w") as fh:
        fh.write(",".join(names) + "\n")
        for r in rows:
            fh.write(f"{int(r[0])}," + ",".join(f"{v:.9f}" for v in r[1:]) + "\n")
    return a


@pytest.mark.parametrize("mocap, wrap", [(False, False), (True, True)])
def test_cflib_names_and_a_wrapping_clock(tmp_path, flights, mocap, wrap):
    src = next(f for f in flights if f.stem == "B5_helix_medium_rep2")
    path = tmp_path / "cf_log.csv"
    a = _cflib_log(src, path, mocap=mocap, wrap=wrap)
    assert detect_format(path) == "crazyflie"
    out = import_log(path)
    rec, rep = out.flight, out.report
    want = ("px", "py", "pz") if mocap else tuple(f"est_stateEstimate_{k}" for k in "xyz")
    # times are ms: rebuild the source's times as the file has them (rounded to 1 ms)
    a = a.copy()
    a["t"] = np.round((a["t"] - a["t"][0]) * 1000) / 1000
    ep, es = _match(rec, a, 0.0, want)  # both clocks start at the first row
    assert ep < 0.01 and es < 0.01, (ep, es)
    src_label = "locSrv" if mocap else "stateEstimate"
    assert src_label in rep.notes["position_source"]
    assert rep.notes["crazyflie"]["time"].startswith("Timestamp in ms")
    assert rec.dt == pytest.approx(0.01)


def test_columns_found_by_name():
    nb = "t,px,py,pz,est_stateEstimate_x,est_stateEstimate_y,est_stateEstimate_z,"
    nb += "sp_ctrltarget_x,sp_ctrltarget_y,sp_ctrltarget_z,sp_ctrltarget_yaw"
    c = crazyflie_columns(nb.split(","))
    assert c.map["pos_x"] == "px" and c.map["setpoint_z"] == "sp_ctrltarget_z"
    assert c.yaw_column == "sp_ctrltarget_yaw" and c.time_unit == "s"
    # any column order, the estimator when there is no motion capture
    names = ["ctrltarget.z", "stateEstimate.y", "time", "ctrltarget.x", "stateEstimate.x"]
    names += ["ctrltarget.y", "stateEstimate.z"]
    c = crazyflie_columns(names, time_values=[0, 10, 20, 30])
    assert c.map["t"] == "time" and c.time_unit == "ms"  # samples 10 apart: ms
    assert c.position_source.startswith("the onboard estimator")
    assert looks_like_crazyflie(names) and not looks_like_crazyflie(["t", "x", "y"])
    with pytest.raises(InputError, match="setpoint columns ctrltarget"):
        crazyflie_columns(["t", "stateEstimate.x", "stateEstimate.y", "stateEstimate.z"])
    with pytest.raises(InputError, match="a time column"):
        crazyflie_columns(names[:2] + names[3:])


def test_the_cli_on_a_shared_flight(tmp_path, flights, capsys):
    src = next(f for f in flights if f.stem == "B2_circle_fast_rep2")
    out = tmp_path / "r.csv"
    assert main(["import", str(src), "--format", "crazyflie", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "window" in text and "take-off" in text and "motion capture" in text
    rec = read_record(out)
    assert rec.meta["import"]["window"]["cuts"]
    # the whole file on request
    out2 = tmp_path / "all.csv"
    assert main(["import", str(src), "--no-window", "--out", str(out2)]) == 0
    assert read_record(out2).t[0] < 0.05
    # the negative case imports, with its warning
    bad = next(f for f in flights if f.stem == "B2_circle_medium_rep3")
    capsys.readouterr()
    assert main(["import", str(bad), "--out", str(tmp_path / "bad.csv")]) == 0
    cap = capsys.readouterr()
    assert "warning" in cap.out and ("crash" in cap.out or "landing" in cap.out)
