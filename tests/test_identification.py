"""Tests of pmol.identification: simulated flights of known closed loops, a real PX4 log.

Truth is independent of the module: records are simulated with python-control
(``sample_system`` ZOH + ``forced_response``) from known continuous transfer
functions, with 2 mm white measurement noise, excited by the module's own
excitation design.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError, ModelError
from pmol.identification import design_excitation, identify

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

DT = 0.01
NOISE = 0.002  # m
D2 = [1.0, 2.96, 16.0]


def _simulate(entries, u, dt, noise, rng):
    """``entries``: {(out, in): (num, den)} continuous; ZOH by python-control."""
    y = np.zeros_like(u)
    t = np.arange(u.shape[0]) * dt
    for (i, j), (num, den) in entries.items():
        sysd = control.sample_system(control.tf(num, den), dt, method="zoh")
        y[:, i] += control.forced_response(sysd, T=t, U=u[:, j]).outputs
    return y + noise * rng.standard_normal(y.shape)


def _pole_error(found, true):
    """Largest relative distance of a true pole to its nearest found pole (orders equal)."""
    found, true = np.asarray(found, complex), np.asarray(true, complex)
    assert found.size == true.size
    return max(np.min(np.abs(found - p)) / abs(p) for p in true)


@pytest.fixture(scope="module")
def excitation():
    return design_excitation(
        DT, 60.0, band_hz=(0.1, 5.0), amplitude=0.5, max_speed=2.0, max_accel=8.0
    )


@pytest.fixture(scope="module")
def second_order(excitation):
    truth = {
        (0, 0): ([16.0], D2),
        (1, 1): ([9.0], [1.0, 3.6, 9.0]),
        (2, 2): ([25.0], [1.0, 7.0, 25.0]),
    }
    y = _simulate(truth, excitation.route, DT, NOISE, np.random.default_rng(11))
    return truth, y, identify(excitation.route, y, DT, source="sim-2nd")


def test_second_order_fit_and_poles(second_order):
    truth, _, model = second_order
    for i, ax in enumerate("xyz"):
        m = model.axes[ax]
        assert m.order == 2
        assert m.fit > 95.0, (ax, m.fit)
        assert _pole_error(m.poles, np.roots(truth[(i, i)][1])) < 0.05
        assert m.dc_gain == pytest.approx(1.0, abs=0.02)
        assert np.all(m.pole_std > 0) and np.all(m.pole_std < 0.05 * np.abs(m.poles))
        _within_3_sigma(m.poles, m.pole_std, np.roots(truth[(i, i)][1]))
        # no cross terms in the truth: every one is dropped, with a reason
        assert m.coupling == {} and len(m.dropped) == 2
        assert all(why for why in m.dropped.values())
        # started at rest, held out inside the segment, identified
        assert model.status[ax].identified and m.segments and m.held_out


def test_trusted_band_is_where_the_model_is_right(second_order, excitation):
    """Inside the trusted band the frequency response is within 5 % of the truth."""
    truth, _, model = second_order
    for i, ax in enumerate("xyz"):
        lo, hi = model.axes[ax].band_hz
        assert 1.0 / 60.0 * 0.99 <= lo < 0.2 and 0.8 < hi <= 5.5, (ax, lo, hi)
        f = np.geomspace(lo, hi, 60)
        s = 2j * np.pi * f
        G_true = np.polyval(truth[(i, i)][0], s) / np.polyval(truth[(i, i)][1], s)
        G = model.transfer_functions()[ax](s)
        assert np.max(np.abs(G - G_true) / np.abs(G_true)) < 0.05


def _within_3_sigma(found, std, true):
    """Every true pole is within 3 standard deviations (as reported) of a found one."""
    for p in np.asarray(true, complex):
        k = int(np.argmin(np.abs(found - p)))
        assert abs(found[k] - p) <= 3 * std[k] + 1e-9, (p, found[k], std[k])


def test_third_order_attitude_lag():
    """An attitude lag pole at 12 rad/s, one axis excited (1 m, 3 m/s, 15 m/s^2)."""
    d3 = np.convolve(D2, [1.0, 12.0])
    truth = {(0, 0): ([d3[-1]], d3)}
    ex = design_excitation(
        DT, 60.0, band_hz=(0.2, 3.0), amplitude=1.0, max_speed=3.0, max_accel=15.0, axes="x"
    )
    y = _simulate(truth, ex.route, DT, NOISE, np.random.default_rng(5))
    model = identify(ex.route, y, DT, coupling=False, axes="x")
    m = model.axes["x"]
    assert m.order == 3, m.order_scan
    assert set(model.status) == {"x"}
    assert m.fit > 95.0
    assert _pole_error(m.poles, np.roots(d3)) < 0.05, m.poles
    _within_3_sigma(m.poles, m.pole_std, np.roots(d3))
    # the 2nd-order model was tried and found worse on the held-out data
    assert isinstance(m.order_scan[2], float) and m.order_scan[2] < m.fit
    assert list(model.axes) == ["x"]


def test_coupled_model_keeps_only_the_real_cross_term(excitation):
    truth = {
        (0, 0): ([16.0], D2),
        (1, 1): ([16.0], D2),
        (2, 2): ([25.0], [1.0, 7.0, 25.0]),
        (1, 2): ([0.8, 0.0], D2),
    }  # z setpoint -> y position, a washout
    y = _simulate(truth, excitation.route, DT, NOISE, np.random.default_rng(2))
    model = identify(excitation.route, y, DT, axes="yz")  # x is excited, a candidate input
    assert list(model.axes["y"].coupling) == ["z"] and model.axes["z"].coupling == {}
    assert set(model.axes["y"].dropped) == {"x"} and set(model.axes["z"].dropped) == {"x", "y"}
    for i, ax in [(1, "y"), (2, "z")]:
        assert model.axes[ax].fit > 95.0
        assert _pole_error(model.axes[ax].poles, np.roots(truth[(i, i)][1])) < 0.05
    # the cross term's response matches the truth over the excited band, with its own poles
    f = np.geomspace(0.2, 2.0, 30)
    s = 2j * np.pi * f
    G = model.transfer_functions()["zy"](s)
    G_true = 0.8 * s / np.polyval(D2, s)
    assert np.max(np.abs(G - G_true) / np.abs(G_true)) < 0.1
    c = model.axes["y"].coupling["z"]
    assert c.name == "zy" and c.dc_gain == 0.0 and c.p_value < 1e-3 and c.held_out_gain > 0.01
    assert _pole_error(c.poles, np.roots(D2)) < 0.05
    # without coupling the y fit is worse
    plain = identify(excitation.route, y, DT, coupling=False, axes="y")
    assert plain.axes["y"].fit < model.axes["y"].fit - 2.0


def test_model_file_round_trip(second_order, tmp_path):
    truth, y, model = second_order
    path = model.write(tmp_path / "model.toml", "quad_A")
    table = tomllib.loads(path.read_text())["vehicles"]["quad_A"]
    for ax in "xyz":
        assert table[ax]["den"][0] == 1.0 and len(table[ax]["den"]) == 3
    meta = table["identification"]
    assert meta["method"] == "oe" and meta["source"] == "sim-2nd"
    assert meta["identified"] == ["x", "y", "z"] and meta["not_identified"] == []
    x = meta["x"]
    assert x["status"] == "identified"
    assert x["fit_percent"] == pytest.approx(model.axes["x"].fit, abs=1e-3)
    assert x["dc_gain"] == 1.0 and x["order"] == 2
    assert len(x["poles"]) == 2 and len(x["damping"]) == 2
    zeta, wn = 2.96 / 8.0, 4.0
    assert x["damping"][0] == pytest.approx(zeta, rel=0.05)
    assert x["natural_frequency_hz"][0] == pytest.approx(wn / (2 * math.pi), rel=0.05)
    assert set(x["coupling_dropped"]) == {"yx", "zx"}
    # pmol's own reader: the model file gives the same dynamics as python-control does
    from pmol.models import load_vehicle_models

    vm = load_vehicle_models([path], DT)["quad_A"]
    t = np.arange(model.u.shape[0]) * DT
    for i, ax in enumerate("xyz"):
        tf = model.transfer_functions()[ax]
        ref = control.forced_response(control.sample_system(tf, DT), T=t, U=model.u[:, i])
        u = np.zeros_like(model.u)
        u[:, i] = model.u[:, i]
        assert np.allclose(vm.discrete.run(u)[:, i], ref.outputs, atol=1e-9)
    # the simulated output is that response plus a decaying initial-state transient (here
    # from rest) and a constant disturbance
    sim = vm.discrete.run(model.u)
    late = slice(1000, None)
    offsets = np.array([model.axes[a].offsets[0] for a in "xyz"])
    assert np.max(np.abs(model.yhat[late] - sim[late] - offsets)) < 2e-3
    # a bad name raises and leaves the file as it was
    before = path.read_text()
    with pytest.raises(InputError):
        model.write(path, "bad name")
    assert path.read_text() == before


def test_transfer_functions_and_frame(second_order):
    _, _, model = second_order
    tfs = model.transfer_functions()
    assert set(tfs) == {"x", "y", "z"}
    for ax in "xyz":
        assert isinstance(tfs[ax], control.TransferFunction)
        assert control.dcgain(tfs[ax]) == pytest.approx(model.axes[ax].dc_gain)
    P = model.transfer_matrix()
    assert (P.noutputs, P.ninputs) == (3, 3)
    frame = model.to_frame()
    assert list(frame.index) == ["x", "y", "z"] and (frame["fit_percent"] > 95).all()
    assert frame["identified"].all()


def test_plot_has_time_and_bode_panels(second_order):
    _, _, model = second_order
    fig = model.plot()  # written to a file in test_cli_identify
    titles = [ax.get_title() for ax in fig.axes]
    assert sum(t.startswith("trusted") for t in titles) == 3
    assert sum("fit" in t for t in titles) == 3


def test_arx_is_exact_without_noise(excitation):
    """On noise-free data the ARX fit and its matrix-log ZOH inverse recover the truth."""
    d3 = np.convolve(D2, [1.0, 20.0])
    truth = {(0, 0): ([d3[-1]], d3)}
    y = _simulate(truth, excitation.route, DT, 0.0, np.random.default_rng(0))
    model = identify(excitation.route, y, DT, method="arx", order=3, axes="x", coupling=False)
    assert _pole_error(model.axes["x"].poles, np.roots(d3)) < 1e-6
    assert model.axes["x"].fit > 99.99


def test_nfoursid_without_noise(excitation):
    """The optional subspace method (nfoursid) is exact on noise-free data, too."""
    pytest.importorskip("nfoursid", reason='needs the "sysid" extra: pip install "pmol[sysid]"')
    truth = {(0, 0): ([16.0], D2)}
    u = excitation.route[:2500]
    y = _simulate(truth, u, DT, 0.0, np.random.default_rng(0))
    model = identify(u, y, DT, method="nfoursid", order=2, axes="x", coupling=False)
    assert _pole_error(model.axes["x"].poles, np.roots(D2)) < 1e-4


def test_garbage_is_refused(excitation):
    u = excitation.route[:3000]
    rng = np.random.default_rng(4)
    noise = 0.05 * rng.standard_normal(u.shape)  # no relation to the setpoint
    with pytest.raises(ModelError, match="no axis could be identified .x: (fit below|no accept)"):
        identify(u, noise, DT, axes="x")
    # an integrating (unstable) "closed loop": position = integral of the setpoint
    integ = np.cumsum(u, axis=0) * DT
    with pytest.raises(ModelError, match="(limit of the identifiable range|fit below|not deter)"):
        identify(u, integ, DT, axes="x", coupling=False)
    with pytest.raises(ModelError, match="(unstable|negative real axis|limit|fit below)"):
        identify(u, integ, DT, axes="x", coupling=False, method="arx", order=2)


def test_too_few_samples_and_bad_arguments(excitation):
    u = excitation.route
    y = u.copy()
    with pytest.raises(InputError) as err:
        identify(u[3000:3030], y[3000:3030], DT)
    assert err.value.where == "u" and "samples" in str(err.value)
    for kwargs, where in [
        ({"order": 7}, "order"),
        ({"method": "magic"}, "method"),
        ({"holdout": 1.5}, "holdout"),
        ({"delay": 0}, "delay"),
        ({"segments": [(5, 3)]}, "segments"),
        ({"controlled": np.ones((5, 3), bool)}, "controlled"),
        ({"ground": np.ones(5, bool)}, "ground"),
        ({"dc_gain_range": (2.0, 1.0)}, "dc_gain_range"),
    ]:
        with pytest.raises(InputError) as err:
            identify(u, y, DT, **kwargs)
        assert err.value.where == where
    with pytest.raises(InputError) as err:
        identify(u, y[:-1], DT)
    assert err.value.where == "y"


# ----------------------------------------------------------------- records, CLI
def _record(u, y, dt, vehicle="sim"):
    from pmol.io import Flight

    start = np.array([1.0, -2.0, 3.0])
    return Flight.from_arrays(route=u + start, pos=y + start, dt=dt, vehicle=vehicle)


def test_identify_a_flight_and_too_short_a_flight(second_order, excitation):
    truth, y, model = second_order
    rec = _record(excitation.route, y, DT)
    m = identify(rec, coupling=False, axes="x")
    # same data in another origin: same model
    assert m.axes["x"].fit == pytest.approx(model.axes["x"].fit, abs=0.2)
    assert np.allclose(
        np.sort_complex(m.axes["x"].poles), np.sort_complex(model.axes["x"].poles), rtol=0.01
    )
    short = _record(excitation.route[:25], y[:25], DT)
    with pytest.raises(InputError) as err:
        identify(short)
    assert err.value.where == "flight"


def test_cli_identify(second_order, excitation, tmp_path, capsys):
    from pmol.io import write_record

    _, y, _ = second_order
    half = slice(0, 2001)  # 20 s are enough here
    rec_path = write_record(
        _record(excitation.route[half], y[half], DT, vehicle="quad_B"), tmp_path / "flight.csv"
    )
    out, fig = tmp_path / "model.toml", tmp_path / "fit.png"
    rc = main(["identify", str(rec_path), "--out", str(out), "--no-coupling", "--plot", str(fig)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "x: fit" in text and "poles" in text and "trusted" in text
    table = tomllib.loads(out.read_text())["vehicles"]["quad_B"]
    assert [table["identification"][a]["order"] for a in "xyz"] == [2, 2, 2]
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # too few samples: exit 2, one line, nothing written
    short = write_record(_record(excitation.route[:30], y[:30], DT), tmp_path / "short.csv")
    out2 = tmp_path / "m2.toml"
    rc = main(["identify", str(short), "--out", str(out2), "--plot", str(tmp_path / "f2.png")])
    assert rc == 2 and not out2.exists() and not (tmp_path / "f2.png").exists()
    assert "error" in capsys.readouterr().err


def test_cli_identify_no_axis_is_an_error(excitation, tmp_path, capsys):
    """No excitation anywhere: exit 2, one line naming every axis' reason, nothing written."""
    from pmol.io import write_record

    u = np.zeros((2000, 3))
    rec = write_record(_record(u, u.copy(), DT, vehicle="still"), tmp_path / "still.csv")
    out = tmp_path / "m.toml"
    assert main(["identify", str(rec), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert not out.exists() and "x: no excitation" in err and "z: no excitation" in err
