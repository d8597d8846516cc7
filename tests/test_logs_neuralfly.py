"""Neural-Fly experiment files (``--format neuralfly``, and found without it), written in
the data set's layout (pandas: an index column, list cells) from a simulated vehicle with
a known loop: read back exactly, and learned from end to end."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.signal import cont2discrete, lfilter

import pmol
from pmol.cli import main
from pmol.io import ImportOptions, import_log
from pmol.io.logs import detect_format
from pmol.learn import learn_from_data

DT = 0.02  # the data set's 50 Hz
T_LAG = 0.25  # s, the simulated position loop


def _route(n=2500):
    t = np.arange(n) * DT
    return t, np.column_stack([1.25 * np.sin(t), 0 * t, 0.75 * np.sin(2 * t)])


def _wind(t):
    """A disturbance that repeats on the route (a steady push and one at the lap's rate)."""
    return np.column_stack([0.06 + 0.04 * np.sin(t), 0 * t, -0.03 + 0.02 * np.cos(2 * t)])


def _fly(setpoint, t, rng):
    b, a, _ = cont2discrete(([1.0], [T_LAG, 1.0]), DT, method="zoh")
    b, a = np.ravel(b), np.ravel(a)
    y = np.column_stack([lfilter(b, a, setpoint[:, i] - setpoint[0, i]) + setpoint[0, i]
                         for i in range(3)])  # fmt: skip
    return y + _wind(t) + rng.normal(0.0, 0.002, y.shape)


def _write(path, t, p, p_d):
    """As the data set's ``utils.save_data`` writes it (pandas ``to_csv`` of list cells)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["", "t", "p", "p_d", "v", "q", "fa"])
        for i in range(t.size):
            w.writerow([i, repr(float(t[i])), str(p[i].tolist()), str(p_d[i].tolist()),
                        str([0.0, 0.0, 0.0]), str([1.0, 0.0, 0.0, 0.0]),
                        str([0.1, -0.2, 0.3])])  # fmt: skip


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_a_file_is_found_and_read_back_exactly(tmp_path, rng):
    t, r = _route(1000)
    p = _fly(r, t, rng)
    path = tmp_path / "custom_figure8_baseline_35wind.csv"
    _write(path, t, p, r)
    assert detect_format(path) == "neuralfly"
    out = import_log(path, ImportOptions(flying_window=False))
    rec, rep = out.flight, out.report
    assert rep.format == "neuralfly" and rec.dt == pytest.approx(DT)
    k = np.rint((rec.t + rep.notes["t0_s"]) / DT).astype(int)
    np.testing.assert_allclose(rec.pos, p[k], atol=1e-12)
    np.testing.assert_allclose(rec.setpoint, r[k], atol=1e-12)
    nf = rep.notes["neuralfly"]
    assert (nf["vehicle"], nf["trajectory"], nf["method"], nf["condition"]) == (
        "custom", "figure8", "baseline", "35wind",
    )  # fmt: skip
    assert "ENU" in nf["frame"]
    # --frame ned: north-east-down axes converted (x east = NED y, z up = -NED z)
    ned = import_log(path, ImportOptions(flying_window=False, frame="ned")).flight
    np.testing.assert_allclose(ned.pos[:, 0], p[k, 1], atol=1e-12)
    np.testing.assert_allclose(ned.pos[:, 2], -p[k, 2], atol=1e-12)


def test_learned_from_a_flight_the_next_one_tracks_better(tmp_path, rng):
    t, r = _route()
    path = tmp_path / "custom_figure8_baseline_nowind.csv"
    _write(path, t, _fly(r, t, rng), r)
    flight = pmol.load_flight(path)
    t0 = flight.meta["import"]["notes"]["t0_s"]
    learned = learn_from_data(None, [flight], route=flight.route)
    assert learned.ok
    k = np.rint((flight.t + t0) / DT).astype(int)
    shift = np.zeros_like(r)
    shift[k] = learned.shift
    before = r - _fly(r, t, rng)
    after = r - _fly(r + shift, t, rng)
    inside = np.zeros(t.size, bool)
    inside[k[k > k[0] + int(2.0 / DT)]] = True  # from 2 s into the learned part
    rms0 = np.sqrt(np.mean(before[inside] ** 2, axis=0))
    rms1 = np.sqrt(np.mean(after[inside] ** 2, axis=0))
    assert rms1[0] < 0.3 * rms0[0] and rms1[2] < 0.3 * rms0[2], (rms0, rms1)


def test_the_command_line_learns_from_two_files(tmp_path, rng, capsys):
    t, r = _route()
    files = []
    for cond in ("nowind", "35wind"):
        files.append(tmp_path / f"custom_figure8_baseline_{cond}.csv")
        _write(files[-1], t, _fly(r, t, rng), r)
    out = tmp_path / "shift.csv"
    assert main(["improve", *map(str, files), "--out", str(out), "--no-figures"]) == 0
    s = pmol.io.read_shift(out)
    assert np.all(np.isfinite(s.shift)) and np.abs(s.shift).max() > 0.02


def test_a_file_without_its_columns_is_refused_in_one_line(tmp_path, capsys):
    path = tmp_path / "x.csv"
    path.write_text(',t,p\n0,0.0,"[0, 0, 0]"\n')
    assert main(["import", str(path), "--format", "neuralfly", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "columns t, p and p_d" in err[0] and "x.csv" in err[0]
