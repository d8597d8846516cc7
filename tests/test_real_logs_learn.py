"""`pmol learn` on real logs: a shift that passes the guard, or a refusal naming the fix.

Issue 7: on a real log's self-transfer, pmol 0.1 wrote shifts of 101 m alternating sign
every sample, with exit 0. Now every outcome is a flyable shift or exit 2 with the fix.
"""

from __future__ import annotations

import numpy as np
import pytest

from pmol.cli import main
from pmol.transfer import CHATTER_FRACTION, route_excursion

pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')
pytest.importorskip("pymavlink", reason='needs the "logs" extra: pip install "pmol[logs]"')


def _prepare(shared_data, tmp_path, name):
    stem = name.split("/")[-1].split(".")[0]
    rec, model = tmp_path / f"{stem}.csv", tmp_path / f"{stem}.toml"
    assert main(["import", str(shared_data / name), "--out", str(rec)]) == 0
    assert main(["identify", str(shared_data / name), "--out", str(model)]) == 0
    return rec, model, stem


def _check_outcome(status, err, out):
    if status == 0:  # written: bounded by the route's excursion, no chatter
        data = np.loadtxt(out, delimiter=",", skiprows=1)
        route, shift = data[:, 1:4], data[:, 7:10]
        bound = route_excursion(route)
        assert np.all(np.isfinite(shift)) and np.abs(shift).max() <= bound
        d = np.diff(shift, axis=0)
        assert np.abs(d).max() < CHATTER_FRACTION * bound * 10  # no sample-to-sample jumps
    else:
        assert status == 2 and not out.exists()
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "not flyable" in lines[0] and "fix:" in lines[0]


def test_self_transfer_of_a_px4_offboard_flight(shared_data, tmp_path, capsys):
    rec, model, stem = _prepare(shared_data, tmp_path, "px4/offboard_step_gps_interference.ulg")
    out = tmp_path / "shift.csv"
    argv = [
        "learn",
        "--from",
        str(rec),
        "--models",
        str(model),
        "--target",
        stem,
        "--route",
        str(rec),
        "--out",
        str(out),
        "--law",
        "exact",  # the model-based law on a real record: its guard (the data learner below)
    ]
    capsys.readouterr()
    status = main(argv)
    captured = capsys.readouterr()
    _check_outcome(status, captured.err, out)
    assert status == 0 and "flyability: passed" in captured.out


def test_between_two_ardupilot_loiter_flights(shared_data, tmp_path, capsys):
    src, src_model, src_name = _prepare(shared_data, tmp_path, "ardupilot/dkla_log171.bin")
    _, tgt_model, _ = _prepare(shared_data, tmp_path, "ardupilot/jd_2014-10-18_20-44-05.bin")
    out = tmp_path / "shift.csv"
    argv = [
        "learn",
        "--from",
        str(src),
        "--models",
        str(src_model),
        "--target",
        str(tgt_model),
        "--route",
        str(src),
        "--out",
        str(out),
        "--law",
        "exact",
    ]
    capsys.readouterr()
    status = main(argv)
    captured = capsys.readouterr()
    _check_outcome(status, captured.err, out)
    # measured: the shift would make the error the models predict worse, so it is refused
    assert status == 2 and "predicted RMS error worse" in captured.err
    # and why: the source's model predicts almost none of its measured tracking error
    assert "record 0 (dkla_log171): its model explains" in captured.err


@pytest.mark.parametrize(
    ("name", "airframe"),
    [("px4/offboard_step_gps_interference.ulg", "px4"), ("ardupilot/dkla_log171.bin", "ardupilot")],
)
def test_real_records_go_to_the_data_learner_and_keep_the_envelope(
    shared_data, tmp_path, capsys, name, airframe
):
    from pmol.io import read_shift
    from pmol.limits import airframe_envelope

    rec, model, stem = _prepare(shared_data, tmp_path, name)
    out = tmp_path / "shift.csv"
    argv = ["learn", "--from", str(rec), "--models", str(model), "--target", stem, "--route",
            str(rec), "--out", str(out), "--no-figures", "--quiet"]  # fmt: skip
    capsys.readouterr()
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "lap 1 of 1" in text  # the route found in the flight, printed
    sf = read_shift(out)
    assert sf.header["learner"] == "pmol.learn.learn_from_data"
    assert np.all(np.isfinite(sf.shift))
    # the shift's own rates within the airframe's envelope (the learner's constraints)
    env = airframe_envelope(airframe)
    v = np.abs(np.diff(sf.shift, axis=0)) / sf.dt
    a = np.abs(np.diff(sf.shift, 2, axis=0)) / sf.dt**2
    assert v.max() <= env.shift_speed * (1 + 1e-3) + 1e-9
    assert a.max() <= env.shift_accel * (1 + 1e-2) + 1e-9
