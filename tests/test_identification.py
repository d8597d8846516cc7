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
from pmol.identification import design_excitation, identify, identify_record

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
        assert m.coupling == [] and len(m.dropped) == 2
        assert all(why for why in m.dropped.values())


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
    assert model.axes["y"].coupling == ["zy"] and model.axes["z"].coupling == []
    assert set(model.axes["y"].dropped) == {"x"} and set(model.axes["z"].dropped) == {"x", "y"}
    for i, ax in [(1, "y"), (2, "z")]:
        assert model.axes[ax].fit > 95.0
        assert _pole_error(model.axes[ax].poles, np.roots(truth[(i, i)][1])) < 0.05
    # the cross term's response matches the truth over the excited band
    f = np.geomspace(0.2, 2.0, 30)
    s = 2j * np.pi * f
    G = model.transfer_functions()["zy"](s)
    G_true = 0.8 * s / np.polyval(D2, s)
    assert np.max(np.abs(G - G_true) / np.abs(G_true)) < 0.1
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
    assert meta["fit_percent"]["x"] == pytest.approx(model.axes["x"].fit, abs=1e-3)
    assert set(meta["dropped_coupling"]) == {"yx", "zx", "xy", "zy", "xz", "yz"}
    # pmol's own vehicle model reads the file and reproduces the simulated output
    from pmol.models.vehicle import VehicleModel

    vm = VehicleModel.from_table("quad_A", table, DT)
    sim = vm.discrete.run(model.u)
    offsets = np.array([model.axes[a].offset for a in "xyz"])
    assert np.allclose(sim + offsets, model.yhat, atol=1e-9)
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
    with pytest.raises(ModelError, match="axis x: (the model explains only|no acceptable)"):
        identify(u, noise, DT, axes="x")
    # an integrating (unstable) "closed loop": position = integral of the setpoint
    integ = np.cumsum(u, axis=0) * DT
    with pytest.raises(ModelError, match="(limit of the identifiable range|DC gain|explains)"):
        identify(u, integ, DT, axes="x", coupling=False)
    with pytest.raises(ModelError, match="(unstable|negative real axis|limit|DC gain)"):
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
    ]:
        with pytest.raises(InputError) as err:
            identify(u, y, DT, **kwargs)
        assert err.value.where == where
    with pytest.raises(InputError) as err:
        identify(u, y[:-1], DT)
    assert err.value.where == "y"
    still = u.copy()
    still[:, 0] = 0.0
    with pytest.raises(InputError) as err:
        identify(still, y, DT, axes="x")
    assert err.value.where.startswith("u[:, 0]")


# ----------------------------------------------------------------- records, CLI
def _record(u, y, dt, vehicle="sim"):
    from pmol.io.records import FlightRecord

    start = np.array([1.0, -2.0, 3.0])
    return FlightRecord.from_arrays(ref=u + start, pos=y + start + 0.01, dt=dt, vehicle=vehicle)


def test_identify_record_and_too_short_record(second_order, excitation):
    truth, y, model = second_order
    rec = _record(excitation.route, y, DT)
    m = identify_record(rec, coupling=False, axes="x")
    # same data up to the start offsets (estimated with the model): same model
    assert m.axes["x"].fit == pytest.approx(model.axes["x"].fit, abs=0.2)
    assert np.allclose(
        np.sort_complex(m.axes["x"].poles), np.sort_complex(model.axes["x"].poles), rtol=0.01
    )
    short = _record(excitation.route[:25], y[:25], DT)
    with pytest.raises(InputError) as err:
        identify_record(short)
    assert err.value.where == "record"


def test_cli_identify(second_order, excitation, tmp_path, capsys):
    from pmol.io.records import write_record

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
    assert table["identification"]["order"] == {"x": 2, "y": 2, "z": 2}
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # too few samples: exit 2, one line, nothing written
    short = write_record(_record(excitation.route[:30], y[:30], DT), tmp_path / "short.csv")
    out2 = tmp_path / "m2.toml"
    rc = main(["identify", str(short), "--out", str(out2), "--plot", str(tmp_path / "f2.png")])
    assert rc == 2 and not out2.exists() and not (tmp_path / "f2.png").exists()
    assert "error" in capsys.readouterr().err


# ------------------------------------------------------------------ PX4 log
@pytest.mark.xfail(
    reason="the import no longer holds NaN setpoints on the ground: the airborne z segment "
    "starts mid-climb (16.8 s), and today's identification is biased by a record that does "
    "not start at rest (issue 7 item 2, the ident helper's work)",
    strict=False,
)
def test_px4_log_gives_a_stable_z_model(shared_data):
    pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')
    path = shared_data / "px4" / "sample_px4_events.ulg"
    from pmol.io.ulog import import_ulog

    rec = import_ulog(path, setpoint_topic="vehicle_local_position_setpoint").record
    # airborne part: where the position loop tracked z (takeoff, loiter, return; not landed)
    rec = rec.select(rec.segments(axes="z", by_mode=False)[0])
    assert rec.dt == pytest.approx(0.1)
    model = identify_record(rec, axes="z")
    m = model.axes["z"]
    assert np.all(m.poles.real < 0)  # stable
    assert math.isfinite(m.fit) and m.fit > 85.0  # reported, and good on the descent
    assert 0.8 < m.dc_gain < 1.2
    assert "z: fit" in model.summary()
    # an unexcited axis is refused by name
    with pytest.raises(InputError) as err:
        identify_record(rec, axes="x")
    assert err.value.where.startswith("u[:, 0]")
