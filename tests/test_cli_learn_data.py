"""Learning from real flights on the command line: ``pmol improve`` and ``pmol learn`` on
real records (the step-by-step contract), shift files with their header, ``--applied``,
and bad input. The learned shift is judged by an independent model of the next flight."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pmol import Flight, load_flight
from pmol.cli import main
from pmol.io import read_shift, write_shift
from pmol.learn import place_shift

DT = 0.01
#: a model file as pmol identify writes one (kept small: identification has its own tests)
MODEL = "".join(
    f"[vehicles.cf.{ax}]\nnum = [{w * w}]\nden = [1.0, {1.2 * w}, {w * w}]\n"
    for ax, w in (("x", 3.0), ("y", 3.0), ("z", 2.0))
)


def _route_csv(path, flight: Flight):
    keep = np.all(np.isfinite(flight.route), axis=1)
    t = np.arange(int(keep.sum())) * flight.dt
    np.savetxt(path, np.column_stack([t, flight.route[keep]]), delimiter=",",
               header="t,ref_x,ref_y,ref_z", comments="")  # fmt: skip
    return flight.route[keep]


def _ratio(nxt: Flight, shift: np.ndarray, route: np.ndarray) -> np.ndarray:
    """Per axis RMS(e_next - G s) / RMS(e_next), G a 2nd-order + delay fit of the next flight
    (scipy only: not the learner's model), over the next flight's flying window."""
    from scipy.optimize import least_squares
    from scipy.signal import cont2discrete, lfilter

    def lag2(u, tau, w, z, k, y0=0.0):
        num, den, _ = cont2discrete(([k * w * w], [1, 2 * z * w, w * w]), nxt.dt, "zoh")
        d = tau / nxt.dt
        n0 = int(d)
        f = d - n0
        ud = np.concatenate([np.zeros(n0 + 1), u])[: u.size + 1]
        ud = (1 - f) * ud[1:] + f * ud[:-1]
        return lfilter(np.ravel(num), den, ud - y0) + y0

    # the route placed on the next flight (the shift file's own grid starts with it)
    first = int(np.flatnonzero(np.all(np.isfinite(nxt.route), axis=1))[0])
    n = route.shape[0]
    e = (nxt.route - nxt.pos)[first : first + n]
    fly = np.flatnonzero(nxt.setpoint[first : first + n, 2] > 0.45)
    w = slice(fly[0] + 200, fly[-1] + 1)
    out = []
    for i in range(3):
        u, y = nxt.setpoint[first : first + n, i], nxt.pos[first : first + n, i]
        best = None
        for w0 in (1.5, 3.0):
            r = least_squares(lambda th, u=u, y=y: lag2(u, *th, y0=y[0]) - y, [0.05, w0, 0.6, 1.0],
                              bounds=([0, 0.1, 0.05, 0.3], [2, 60, 4, 3]))  # fmt: skip
            best = r if best is None or r.cost < best.cost else best
        pred = e[:, i] - lag2(shift[:, i], *best.x)
        out.append(math.sqrt(np.mean(pred[w] ** 2) / np.mean(e[w, i] ** 2)))
    return np.array(out)


def test_improve_learns_the_next_flight_from_the_last_log(shared_data, tmp_path, capsys):
    folder = shared_data / "crazyflie"
    nxt = load_flight(folder / "B2_circle_fast_rep3.csv")
    route = _route_csv(tmp_path / "route.csv", nxt)
    out = tmp_path / "shift.csv"
    code = main(["improve", str(folder / "B2_circle_fast_rep2.csv"), "--route",
                 str(tmp_path / "route.csv"), "--out", str(out), "--quiet"])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "lap 1 of 1: offset" in text and "route residual" in text
    sf = read_shift(out)
    assert sf.shift.shape == route.shape and sf.dt == pytest.approx(nxt.dt)
    assert np.allclose(sf.route, route, atol=1e-12)
    assert np.allclose(sf.setpoint, sf.route + sf.shift, atol=1e-12)
    # the header says where the route was found in the last flight, and what was learned
    place = sf.header["alignment"][0]["placements"][0]
    assert place["residual"] < 0.1 and place["covered_samples"] > 0.9 * route.shape[0]
    assert [a["axis"] for a in sf.header["axes"]] == ["x", "y", "z"]
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["samples"] == route.shape[0]
    html = out.with_suffix(".html").read_text()
    assert "Per axis" in html and "error before" in html
    # judged on the next flight by a model the learner never saw: the data README's ceilings
    # are 0.116 (x), 0.136 (y), 0.234 (z); x holds the 1 m take-off step's transient, which
    # no flyable shift undoes (its flyable optimum measured 0.18)
    ratio = _ratio(nxt, sf.shift, route)
    assert ratio[0] <= 0.18 + 0.06 and ratio[1] <= 0.136 + 0.05 and ratio[2] <= 0.234 + 0.05, ratio


def test_learn_keeps_the_step_by_step_contract_on_real_records(shared_data, tmp_path):
    folder = shared_data / "crazyflie"
    rec = tmp_path / "rep2.csv"
    assert main(["import", str(folder / "B2_circle_fast_rep2.csv"), "--out", str(rec),
                 "--vehicle", "cf"]) == 0  # fmt: skip
    nxt = load_flight(folder / "B2_circle_fast_rep3.csv")
    route = _route_csv(tmp_path / "route.csv", nxt)
    (tmp_path / "m.toml").write_text(MODEL)
    out = tmp_path / "shift.csv"
    args = ["learn", "--from", str(rec), "--models", str(tmp_path / "m.toml"), "--target", "cf",
            "--route", str(tmp_path / "route.csv"), "--out", str(out), "--no-figures",
            "--quiet"]  # fmt: skip
    assert main(args) == 0
    sf = read_shift(out)
    assert sf.shift.shape == route.shape
    assert sf.header["learner"] == "pmol.learn.learn_from_data"
    assert not out.with_suffix(".png").exists()
    assert np.all(_ratio(nxt, sf.shift, route) <= 1.02)


def test_place_shift_recovers_a_flown_shift_at_an_offset():
    t = np.arange(2000) * DT
    route = np.column_stack([np.cos(t), np.sin(0.7 * t), 1 + 0.2 * np.sin(0.3 * t)])
    shift = 0.05 * np.column_stack([np.sin(2 * t), np.cos(1.3 * t), np.sin(0.9 * t)])
    lead = 137  # the flight starts 1.37 s before the shift file's first sample
    sp = np.full((2400, 3), np.nan)
    sp[lead : lead + 2000] = route + shift
    got = place_shift(sp, route + shift, shift, DT)
    assert np.allclose(got[lead : lead + 2000], shift, atol=1e-6)  # offset to ~1e-4 sample
    assert np.all(got[:lead] == 0.0) and np.all(got[lead + 2000 :] == 0.0)


def test_a_shift_file_keeps_its_header_and_reads_back(tmp_path):
    route = np.column_stack([np.arange(50) * 0.1, np.zeros(50), np.ones(50)])
    shift = np.full((50, 3), 0.01)
    p = write_shift(tmp_path / "s.csv", shift, route, dt=DT, header={"alignment": {"laps": 2}})
    sf = read_shift(p)
    assert sf.header == {"alignment": {"laps": 2}}
    assert np.allclose(sf.shift, shift) and sf.dt == pytest.approx(DT)
    # a CSV reader that skips comments reads the same table (numpy, as pandas does)
    table = np.loadtxt(p, delimiter=",", comments="#", skiprows=2)
    assert table.shape == (50, 10)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--window", "5:2"], "--window"),
        (["--offset", "nan"], "--offset"),
        (["--envelope", "jumbo"], "--envelope"),
        (["--axes", "xw"], "--axes"),
    ],
)
def test_improve_bad_input_exits_2_with_one_line(tmp_path, capsys, extra, needle):
    log = tmp_path / "log.csv"
    log.write_text("t,x\n0,1\n")
    code = main(["improve", str(log), "--out", str(tmp_path / "s.csv"), *extra])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], err


def test_learn_refuses_model_bounds_on_real_records(shared_data, tmp_path, capsys):
    folder = shared_data / "crazyflie"
    rec = tmp_path / "rep2.csv"
    assert main(["import", str(folder / "B2_circle_slow_rep2.csv"), "--out", str(rec),
                 "--vehicle", "cf"]) == 0  # fmt: skip
    capsys.readouterr()
    (tmp_path / "m.toml").write_text(MODEL)
    code = main(["learn", "--from", str(rec), "--models", str(tmp_path / "m.toml"), "--target",
                 "cf", "--route", str(rec), "--out", str(tmp_path / "s.csv"), "--max-shift",
                 "0.2"])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--max-shift" in err[0] and "--envelope" in err[0]
    assert not (tmp_path / "s.csv").exists()
