"""One Flight type and the Python path (issue 17): pmol.fly, pmol.Flight, pmol.learn_shift,
pmol.load_flight, pmol.identify(flight), pmol.io.write_shift, as users call them."""

from __future__ import annotations

import importlib.util

import control
import numpy as np
import pytest

import pmol
from pmol.errors import InputError
from pmol.ilc import run_trials
from pmol.io import SHIFT_COLUMNS, write_shift
from pmol.scenario import parse_scenario, run_scenario
from pmol.sim import LinearSimulator, fly_linear

from conftest import SEED_A, SEED_B

DT = 0.01
A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), DT)
B = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), DT)
ROUTE = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], shape="minjerk", segment_time=1.5)


def _rms(e):
    return np.sqrt(np.mean(e**2, axis=0))


# -- routes ---------------------------------------------------------------------------------
def test_a_sampled_route_keeps_its_transform():
    r = ROUTE.sample(DT)
    assert r.dt == DT and r.positions.shape == (r.samples, 3) and r.t[1] == pytest.approx(DT)
    np.testing.assert_array_equal(r.start, [0, 0, 0])
    np.testing.assert_array_equal(r.scale, [1, 1, 1])
    s = r.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0])
    np.testing.assert_allclose(s.positions, [4, 0, 0] + r.deviation() * [2, 0.5, 0.5])
    np.testing.assert_array_equal(s.scale, [2, 0.5, 0.5])
    np.testing.assert_array_equal(s.origin, r.start)  # the nominal route's start point
    twice = s.transformed(scale=[0.5, 2, 2], start=[0, 0, 0])  # the transform composes
    np.testing.assert_allclose(twice.positions, r.positions, atol=1e-15)
    np.testing.assert_array_equal(twice.scale, [1, 1, 1])
    with pytest.raises(InputError, match="route.scale"):
        r.transformed(scale=[0, 1, 1], start=[0, 0, 0])


# -- fly ---------------------------------------------------------------------------------------
def test_fly_is_the_linear_loop_from_rest_at_the_start_point():
    r = ROUTE.sample(DT).transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0])
    f = pmol.fly(A, r)
    assert isinstance(f, pmol.Flight) and f.model is A and f.vehicle == "A"
    # independent truth: python-control's simulation of the same ZOH loop, from rest
    d = control.c2d(control.tf([16], [1, 2.96, 16]), DT)
    dev = r.positions - r.start
    for i in range(3):
        y = control.forced_response(d, T=np.arange(r.samples) * DT, U=dev[:, i]).outputs
        np.testing.assert_allclose(f.pos[:, i], r.start[i] + y, atol=1e-12)
    np.testing.assert_array_equal(f.route, r.positions)
    np.testing.assert_array_equal(f.error, r.positions - f.pos)
    np.testing.assert_allclose(f.rms_error, _rms(f.error), rtol=1e-14)
    np.testing.assert_array_equal(f.scale, [2, 0.5, 0.5])
    np.testing.assert_array_equal(f.start, [4, 0, 0])
    np.testing.assert_array_equal(f.origin, [0, 0, 0])
    np.testing.assert_allclose(f.unmap_route(f.route), ROUTE.sample(DT).positions, atol=1e-12)
    assert f.measured is f.pos or np.array_equal(f.measured, f.pos)


def test_fly_takes_an_array_or_a_learned_shift_and_measures_with_noise():
    r = ROUTE.sample(DT)
    s = np.full((r.samples, 3), 0.01)
    f = pmol.fly(B, r, shift=s)
    np.testing.assert_array_equal(f.setpoint, r.positions + s)
    np.testing.assert_array_equal(f.pos, fly_linear(B, r.positions + s, r.start))
    src = pmol.fly(A, r.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
    learned = pmol.learn_shift(B, [src], law="exact", lead=1)
    g = pmol.fly(B, r, shift=learned)
    np.testing.assert_array_equal(g.shift, learned.shift)
    n = pmol.fly(B, r, noise=0.002, rng=np.random.default_rng(3), label="noisy")
    assert n.label == "noisy" and n.meta == {"flight": "noisy"}
    assert 0.0015 < np.std(n.measured - n.pos) < 0.0025
    np.testing.assert_array_equal(n.pos, pmol.fly(B, r).pos)  # noise is on the measurement
    same = pmol.fly(LinearSimulator(B), r)  # any simulator
    np.testing.assert_array_equal(same.pos, pmol.fly(B, r).pos)


@pytest.mark.parametrize(
    "call, where",
    [
        (lambda r: pmol.fly(B, r.positions), "route"),
        (lambda r: pmol.fly(B, pmol.Route([[0, 0, 0], [1, 0, 0]]).sample(0.02)), "route.dt"),
        (lambda r: pmol.fly(B, r, shift=np.zeros((3, 3))), "shift"),
        (lambda r: pmol.fly("B", r), "vehicle"),
        (lambda r: pmol.fly(B, r, noise=0.01), "rng"),
        (lambda r: pmol.fly(B, r, noise=-1.0), "noise"),
    ],
)
def test_fly_refuses_what_it_cannot_fly(call, where):
    with pytest.raises(InputError) as err:
        call(ROUTE.sample(DT))
    assert err.value.where == where


def test_fly_rotorpy_through_the_simulator_choice():
    pytest.importorskip("rotorpy")
    r = pmol.Route([[0, 0, 0], [0.3, 0, 0]], segment_time=1.0, final_hold=0.5).sample(DT)
    f = pmol.fly(pmol.RotorPySpec("crazyflie"), r)
    assert isinstance(f, pmol.Flight) and f.model is None and f.vehicle == "crazyflie"
    assert float(np.max(f.rms_error)) < 0.2


# -- the Flight ---------------------------------------------------------------------------------
def test_a_flight_with_dropped_samples_has_its_error_on_the_kept_ones():
    r = ROUTE.sample(DT)
    f = pmol.fly(B, r)
    drop = np.zeros((f.n_samples, 3), np.int64)
    drop[:50, 1] = int(pmol.io.Drop.LANDED)
    pos = f.pos.copy()
    pos[:50, 1] = np.nan
    g = pmol.Flight.from_arrays(route=f.route, pos=pos, dt=DT, drop=drop)
    np.testing.assert_allclose(g.rms_error[[0, 2]], f.rms_error[[0, 2]])
    np.testing.assert_allclose(g.rms_error[1], _rms(f.error[50:, 1]))
    assert not g.is_complete


def test_a_flight_checks_its_measured_positions_and_model():
    f = pmol.fly(B, ROUTE.sample(DT))
    with pytest.raises(InputError, match=r"measured: expected shape"):
        pmol.Flight.from_arrays(route=f.route, pos=f.pos, dt=DT, measured=f.pos[:10])
    with pytest.raises(InputError, match="model.dt"):
        pmol.Flight.from_arrays(route=f.route, pos=f.pos, dt=0.02, model=B)


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_save_and_load_keep_the_file_format(tmp_path, ext):
    if ext == "parquet":
        pytest.importorskip("pyarrow")
    f = pmol.fly(A, ROUTE.sample(DT).transformed([2, 0.5, 0.5], [4, 0, 0]), label="source0")
    path = f.save(tmp_path / f"f.{ext}")
    back = pmol.Flight.load(path)
    assert back.model is None  # a file holds data, not the model
    for name in ("t", "route", "setpoint", "pos", "shift", "scale", "start", "origin"):
        np.testing.assert_array_equal(getattr(back, name), getattr(f, name))
    assert back.label == "source0" and back.vehicle == "A"
    if ext == "csv":
        head = path.read_text().splitlines()[1]
        assert head.startswith("t,ref_x,ref_y,ref_z,setpoint_x")  # columns unchanged on disk
    assert pmol.load_flight(path).equals(back)


def test_plot_and_frame_of_a_flight():
    pd = pytest.importorskip("pandas")
    Figure = pytest.importorskip("matplotlib.figure").Figure
    r = ROUTE.sample(DT)
    before, after = pmol.fly(B, r), pmol.fly(B, r, shift=np.full((r.samples, 3), 0.01))
    fig = after.plot(compare=before)
    assert isinstance(fig, Figure) and len(fig.axes) == 6
    assert len(fig.axes[0].lines) == 3  # route, this flight, the other
    df = after.to_frame()
    assert isinstance(df, pd.DataFrame) and df["ref_x"].iloc[-1] == r.positions[-1, 0]


# -- learn_shift ---------------------------------------------------------------------------------
def test_learn_shift_from_a_simulated_flight_is_exact():
    r = ROUTE.sample(DT)
    src = pmol.fly(A, r.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
    for law, lead in (("exact", 1), ("auto", None), ("exact", 5)):
        learned = pmol.learn_shift(B, [src], law=law, lead=lead)
        assert isinstance(learned, pmol.LearnedShift) and learned.ok
        assert learned.dt == DT and learned.shift.shape == (r.samples, 3)
        np.testing.assert_allclose(learned.t, r.t)
        after, before = pmol.fly(B, r, shift=learned), pmol.fly(B, r)
        assert np.all(after.rms_error < 1e-9 * before.rms_error), law
    seed = pmol.learn_shift(B, [src], law="seed", lead=1)
    ratio = pmol.fly(B, r, shift=seed).rms_error / pmol.fly(B, r).rms_error
    assert np.all(ratio < 1.0) and np.all(ratio > 1e-6)  # the seed's law approximates


def test_learn_shift_equals_the_source_terms_it_builds():
    """Independent truth: the same term written by hand through pmol.transfer."""
    from pmol.transfer import SourceTerm, combine_terms

    r = ROUTE.sample(DT)
    src = pmol.fly(A, r.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
    term = SourceTerm(A, np.array([2, 0.5, 0.5]), src.route - src.pos, src.shift, 1.0, 1, "A")
    by_hand = combine_terms("exact", B, [term])
    learned = pmol.learn_shift(B, [src], law="exact", lead=1)
    np.testing.assert_allclose(learned.shift, by_hand.shift, rtol=0, atol=1e-12)


def test_learn_shift_on_a_route_of_its_own_and_from_two_flights():
    r = ROUTE.sample(DT)
    big = r.transformed(scale=[1.5, 1.5, 1.5], start=[0, 0, 0])  # the learner flies this
    a = pmol.fly(A, r.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
    c = pmol.fly(A, r.transformed(scale=[1, 1, 2], start=[0, 3, 0]))
    learned = pmol.learn_shift(B, [a, c], route=big, law="exact", lead=2)
    assert np.all(pmol.fly(B, big, shift=learned).rms_error < 1e-9)
    with pytest.raises(InputError, match=r"flights\[0\]\.route"):
        pmol.learn_shift(B, [a.with_route(a.route[::-1].copy())], law="exact")


@pytest.mark.parametrize(
    "kw, where",
    [
        (dict(flights=[]), "flights"),
        (dict(law="magic"), "law"),
        (dict(lead=-1), "lead"),
        (dict(vehicle="B"), "vehicle"),
    ],
)
def test_learn_shift_refuses_bad_arguments(kw, where):
    src = pmol.fly(A, ROUTE.sample(DT))
    args = dict(vehicle=B, flights=[src], law="exact")
    args.update(kw)
    with pytest.raises(InputError) as err:
        pmol.learn_shift(args.pop("vehicle"), args.pop("flights"), **args)
    assert err.value.where == where


def test_real_flights_need_the_data_learner(tmp_path):
    f = pmol.fly(A, ROUTE.sample(DT))
    real = pmol.Flight.load(f.save(tmp_path / "real.csv"))  # no model: real data
    with pytest.raises(InputError) as err:
        pmol.learn_shift(B, [real], law="exact")
    assert err.value.where == "flights" and "without a model" in str(err.value)
    assert "\n" not in str(err.value)
    if importlib.util.find_spec("pmol.learn._data") is None:  # until the data learner lands
        with pytest.raises(InputError) as err:
            pmol.learn_shift(B, [real])
        assert err.value.where == "flights"
        assert "flights with a vehicle model (simulated), or the data learner" in str(err.value)


# -- real data: load, identify, shift files ----------------------------------------------
def test_load_flight_identify_and_write_shift(tmp_path):
    from pmol.identification import design_excitation

    exc = design_excitation(DT, 20.0, band_hz=(0.1, 2.0), amplitude=0.3,
                            rng=np.random.default_rng(0))  # fmt: skip
    flown = pmol.fly(A, pmol.SampledRoute(exc.route, DT, np.zeros(3)))
    rows = ["t,sx,sy,sz,px,py,pz"] + [
        ",".join(f"{v:.12g}" for v in (k * DT, *exc.route[k], *flown.pos[k]))
        for k in range(flown.n_samples)
    ]
    (tmp_path / "log.csv").write_text("\n".join(rows) + "\n")
    cmap = "t=t,setpoint_x=sx,setpoint_y=sy,setpoint_z=sz,pos_x=px,pos_y=py,pos_z=pz"
    log = pmol.load_flight(tmp_path / "log.csv", columns=cmap, vehicle="A")
    assert isinstance(log, pmol.Flight) and log.model is None and log.vehicle == "A"
    model = pmol.identify(log, coupling=False)
    assert model.ok and min(model.fit.values()) > 99.0
    src = pmol.fly(A, ROUTE.sample(DT).transformed([2, 0.5, 0.5], [4, 0, 0]))
    learned = pmol.learn_shift(B, [src], law="exact", lead=1)
    route = ROUTE.sample(DT)
    path = write_shift(tmp_path / "SHIFT.csv", learned, route)
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert path.read_text().splitlines()[0] == ",".join(SHIFT_COLUMNS)
    np.testing.assert_allclose(data[:, 0], route.t, atol=1e-15)
    np.testing.assert_array_equal(data[:, 1:4], route.positions)
    np.testing.assert_array_equal(data[:, 7:10], learned.shift)
    with pytest.raises(InputError, match="dt"):
        write_shift(tmp_path / "x.csv", learned, route, dt=0.02)


# -- every flown flight is a Flight ----------------------------------------------------------
def test_scenario_and_trial_flights_are_flights():
    data = {
        "name": "f", "dt": DT,
        "reference": {"waypoints": [[0, 0, 0], [1, 0, 0]], "segment_time": 1.0,
                      "final_hold": 0.5},
        "vehicles": {"A": SEED_A, "B": SEED_B}, "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "scale": [2, 1, 1], "start": [3, 0, 0], "lead": 1}],
        "learning": {"law": "exact"},
        "truth": {"noise_std": 0.0005, "seed": 1},
    }  # fmt: skip
    res = run_scenario(parse_scenario(data))
    flights = [res.target, res.target_nolearn, *res.sources]
    assert all(type(f) is pmol.Flight for f in flights)
    assert [f.label for f in flights] == ["target", "target_nolearn", "source0"]
    assert res.target.model is not None and res.target.model.name == "B"
    assert not np.array_equal(res.target.measured, res.target.pos)  # measured with noise
    np.testing.assert_array_equal(res.sources[0].scale, [2, 1, 1])
    trials = run_trials(B, B, ROUTE.sample(DT), trials=2, law="inverse", check="off")
    assert all(type(f) is pmol.Flight for f in trials.flights) and len(trials.flights) == 2
    np.testing.assert_allclose(trials.flights[1].error, trials.errors[1], atol=1e-15)
