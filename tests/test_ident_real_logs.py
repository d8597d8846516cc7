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
    # a partial vehicle that pmol reads back: the identified axes only
    from pmol.models import load_vehicle_models

    (vm,) = load_vehicle_models([out], 0.1).values()
    u = np.zeros((300, 3))
    u[20:, 0] = 1.0
    step = vm.discrete.run(u)[:, 0]
    assert step[-1] == pytest.approx(1.0, abs=1e-3) and 1.0 < step.max() < 1.1


def test_sample_log_gives_a_z_model_without_the_landing(shared_data, tmp_path):
    """x and y barely move (no excitation); z climbs 2 m and lands, its setpoint going 1 m
    below the ground: identified from the default command, without the touch-down."""
    log = shared_data / "px4" / "sample_px4_events.ulg"
    rc, out = _identify(log, tmp_path)
    assert rc == 0
    vehicle = next(iter(tomllib.loads(out.read_text())["vehicles"].values()))
    meta = vehicle["identification"]
    assert meta["identified"] == ["z"]
    z = meta["z"]
    assert z["fit_percent"] > 85.0 and z["dc_gain"] == 1.0
    assert np.all(_poles(z).real < 0)
    t0, t1 = z["segments_s"][-1]
    assert t1 < 26.0  # before the touch-down (the vehicle stops following at 26.2 s)
    for ax in "xy":
        assert meta[ax]["reason"].startswith("no excitation")
    # issue 7: the window including the landing gave a fit of -61 %; here it is refused
    from pmol.identification import identify
    from pmol.io.logs import import_log

    rec = import_log(log).flight
    run = rec.segments(axes="z", by_mode=False)[0]  # the position loop's own run
    assert rec.t[run.stop - 1] > 27.0  # ... which includes the touch-down
    with pytest.raises(ModelError, match="z: (fit below|no acceptable)"):
        identify(rec, axes="z", segments=[(run.start, run.stop)])


@pytest.mark.parametrize("name", ["dkla_log171.bin", "jd_2014-10-18_20-44-05.bin"])
def test_ardupilot_loiter_logs_give_x_and_y(shared_data, tmp_path, name):
    pytest.importorskip("pymavlink", reason='needs the "logs" extra')
    rc, out = _identify(shared_data / "ardupilot" / name, tmp_path)
    assert rc == 0
    vehicle = next(iter(tomllib.loads(out.read_text())["vehicles"].values()))
    meta = vehicle["identification"]
    for ax in "xy":
        info = meta[ax]
        assert info["status"] == "identified", info
        assert info["fit_percent"] >= 70.0 and info["dc_gain"] == 1.0
        # velocity feed-forward: the position follows the stick-driven target within a
        # sample or two; said so, not hidden
        assert np.all(_poles(info).real < 0) and info["warnings"]
    for seg in meta["x"]["segments_s"]:
        assert seg[0] > 60.0 if name.startswith("dkla") else seg[0] > 12.0  # in the air


def test_mission_log_explains_every_axis(shared_data):
    """A mission with holes in the log and a motor failure: whatever is identified is
    checked and warned about; what is not says why."""
    from pmol.identification import identify
    from pmol.io.logs import import_log

    with pytest.warns(UserWarning):  # no vehicle_control_mode in this old log
        rec = import_log(shared_data / "px4" / "mission_motor_failure.ulg").flight
    model = identify(rec)
    assert set(model.status) == {"x", "y", "z"}
    for ax, st in model.status.items():
        if st.identified:
            m = model.axes[ax]
            assert m.dc_gain == 1.0 and m.fit >= 50.0 and np.all(m.damping >= 0.2)
        else:
            assert st.reason
    assert model.axes and model.not_identified
