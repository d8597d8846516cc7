"""Identification of real flight logs from the default command (issue 7's "done when")."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import ModelError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')


def _identify(log, tmp_path, *flags):
    out = tmp_path / "model.toml"
    rc = main(["identify", str(log), "--out", str(out), *flags])
    return rc, out


def _poles(entry):
    return np.array([complex(re, im) for re, im in entry["poles"]])


def test_offboard_step_log_gives_x_and_y_from_the_default_command(shared_data, tmp_path, capsys):
    log = shared_data / "px4" / "offboard_step_gps_interference.ulg"
    rc, out = _identify(log, tmp_path)
    assert rc == 0
    text = capsys.readouterr().out
    assert "x: fit" in text and "y: fit" in text
    vehicle = next(iter(tomllib.loads(out.read_text())["vehicles"].values()))
    meta = vehicle["identification"]
    for ax in "xy":
        info = meta[ax]
        assert info["status"] == "identified"
        assert info["fit_percent"] >= 85.0, info
        assert info["dc_gain"] == 1.0
        p = _poles(info)
        fn = np.abs(p) / (2 * np.pi)
        zeta = -p.real / np.abs(p)
        pair = np.abs(p.imag) > 0
        # a PX4 position loop: its oscillatory pair between 0.1 and 1 Hz, well damped;
        # no pole faster than 1 Hz or slower than the record
        assert pair.any() and np.all((fn[pair] > 0.1) & (fn[pair] < 1.0)), fn
        assert np.all(zeta[pair] > 0.3), zeta
        assert np.all((fn > 0.03) & (fn < 1.0)), fn
        lo, hi = info["band_hz"]
        assert 0 < lo < hi
        # the x and y setpoints step together: a coupling between them cannot be identified
        other = "y" if ax == "x" else "x"
        assert info["coupling_dropped"][f"{other}{ax}"].startswith("not identifiable")
        assert ax in vehicle and vehicle[ax]["den"][0] == 1.0
    # the z step is one event: held out, nothing is left to validate it on
    assert meta["z"]["status"] == "not identified" and "z" not in vehicle
    assert "fit below threshold" in meta["z"]["reason"]


def test_sample_log_gives_a_z_model(shared_data, tmp_path):
    """x and y barely move (no excitation); z climbs 2 m and lands: identified without the
    landing. The setpoint topic the position loop consumed at 10 Hz is
    vehicle_local_position_setpoint (trajectory_setpoint is logged at 5 Hz)."""
    log = shared_data / "px4" / "sample_px4_events.ulg"
    rc, out = _identify(log, tmp_path, "--setpoint-topic", "vehicle_local_position_setpoint")
    assert rc == 0
    vehicle = next(iter(tomllib.loads(out.read_text())["vehicles"].values()))
    meta = vehicle["identification"]
    assert meta["identified"] == ["z"]
    z = meta["z"]
    assert z["fit_percent"] > 85.0 and z["dc_gain"] == 1.0
    assert np.all(_poles(z).real < 0)
    t0, t1 = z["segments_s"][-1]
    assert t1 < 26.3  # ends before the touch-down (the setpoint goes 1 m below the ground)
    for ax in "xy":
        assert meta[ax]["reason"].startswith("no excitation")


def test_mission_log_explains_every_axis(shared_data):
    """A 20 s gap-free span of a mission with a motor failure: nothing trustworthy, and
    each axis says why."""
    from pmol.identification import identify_record
    from pmol.io.ulog import import_ulog

    imp = import_ulog(shared_data / "px4" / "mission_motor_failure.ulg")
    with pytest.raises(ModelError) as err:
        identify_record(imp.record, controlled=~imp.report.setpoint_nan_held)
    msg = str(err.value)
    for ax in "xyz":
        assert f"{ax}: " in msg
    assert "damping" in msg or "fit below threshold" in msg
