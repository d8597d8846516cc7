"""Tests of the RotorPy flight backend and its linear model.

Independent truths used: RotorPy's own ``Multirotor`` / ``SE3Control`` functions
(for the fast port and the second engine), a numerical Jacobian of RotorPy's
closed loop (for the analytic linearisation), hover equilibria derived by hand
(wind drag, payload sag) and translation invariance.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from pmol.errors import InputError, ModelError, OptionalDependencyError

G = 9.81
DT = 0.01


def _hover(n: int, z: float = 1.0) -> np.ndarray:
    sp = np.zeros((n, 3))
    sp[:, 2] = z
    return sp


def _overshoot_rise(y: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Overshoot (%) and 10-90 % rise time (s) of a unit-normalised step response."""
    y = np.asarray(y)
    os_pct = max(0.0, (y.max() - 1.0) * 100.0)
    t10 = np.interp(0.1, y[: np.argmax(y >= 0.9) + 1], t[: np.argmax(y >= 0.9) + 1])
    t90 = np.interp(0.9, y[: np.argmax(y >= 0.9) + 1], t[: np.argmax(y >= 0.9) + 1])
    return os_pct, t90 - t10


# --------------------------------------------------------------------------- no RotorPy


def test_missing_rotorpy_raises_optional_dependency(monkeypatch):
    from pmol.sim import rotorpy

    monkeypatch.setitem(sys.modules, "rotorpy", None)
    with pytest.raises(OptionalDependencyError, match="rotorpy"):
        rotorpy.fly_rotorpy(_hover(3), DT)
    with pytest.raises(OptionalDependencyError, match=r"pmol\[rotorpy\]"):
        rotorpy.linearize_rotorpy("crazyflie")


def test_setpoint_derivatives_exact_on_quadratic():
    from pmol.sim.rotorpy import setpoint_derivatives

    t = np.arange(20) * DT
    r = np.stack([0.5 * 3.0 * t**2, 2.0 * t, np.ones_like(t)], axis=1)
    v, a = setpoint_derivatives(r, DT)
    np.testing.assert_allclose(v[1:-1, 0], 3.0 * t[1:-1], atol=1e-9)
    np.testing.assert_allclose(v[:, 1], 2.0, atol=1e-9)
    np.testing.assert_allclose(a[:, 0], 3.0, atol=1e-6)
    np.testing.assert_allclose(a[:, 1:], 0.0, atol=1e-6)


def test_held_trajectory_holds_samples():
    from pmol.sim.rotorpy import HeldSetpointTrajectory

    sp = np.arange(15, dtype=float).reshape(5, 3)
    traj = HeldSetpointTrajectory(sp, 0.1)
    for i in range(5):
        for frac in (0.0, 0.5, 0.999):
            np.testing.assert_array_equal(traj.update((i + frac) * 0.1)["x"], sp[i])
    np.testing.assert_array_equal(traj.update(10.0)["x"], sp[-1])
    assert np.all(traj.update(0.25)["x_dot"] == 0) and traj.update(0.25)["yaw"] == 0


# --------------------------------------------------------------------------- RotorPy


rotorpy_only = pytest.mark.rotorpy


@pytest.fixture(scope="module")
def rp():
    return pytest.importorskip(
        "rotorpy", reason='needs the "rotorpy" extra: pip install "pmol[rotorpy]"'
    )


@rotorpy_only
def test_vehicles_shipped(rp):
    from pmol.sim.rotorpy import rotorpy_vehicles

    names = rotorpy_vehicles()
    assert {"crazyflie", "hummingbird"} <= set(names)


@rotorpy_only
@pytest.mark.parametrize("vehicle", ["crazyflie", "hummingbird", "px4_sihsim_quadx"])
@pytest.mark.parametrize("aero", [True, False])
def test_fast_port_matches_rotorpy(rp, vehicle, aero):
    """pmol's float port equals RotorPy's Multirotor._s_dot_fn and SE3Control.update."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.multirotor import Multirotor

    from pmol.sim.rotorpy import FastQuad, FastSE3, resolve_vehicle

    setup = resolve_vehicle(vehicle, {"k_flap": 2e-6, "c_Dx": 0.01})
    ref_dyn = Multirotor(setup.params, aero=aero)
    ref_ctl = SE3Control(setup.params)
    dyn = FastQuad(setup.params, aero)
    ctl = FastSE3(setup.params, setup.kp_pos, setup.kd_pos, setup.kp_att, setup.kd_att)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        s = np.concatenate(
            [
                rng.normal(size=3),
                3 * rng.normal(size=3),
                q,
                5 * rng.normal(size=3),
                2 * rng.normal(size=3),
                setup.hover_speeds * (1 + 0.3 * rng.normal(size=4)),
            ]
        )
        cmd = setup.hover_speeds * (1 + 0.3 * rng.normal(size=4))
        ref = ref_dyn._s_dot_fn(0.0, s, cmd)
        np.testing.assert_allclose(
            dyn.deriv(s.tolist(), cmd.tolist()), ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max()
        )
        flat = {
            "x": rng.normal(size=3),
            "x_dot": rng.normal(size=3),
            "x_ddot": rng.normal(size=3),
            "yaw": 0.0,
            "yaw_dot": 0.0,
        }
        ref_u = ref_ctl.update(0.0, Multirotor._unpack_state(s), flat)["cmd_motor_speeds"]
        u = ctl.update(
            s.tolist(), flat["x"].tolist(), flat["x_dot"].tolist(), flat["x_ddot"].tolist()
        )
        np.testing.assert_allclose(u, ref_u, rtol=1e-10)


@rotorpy_only
def test_engines_agree(rp):
    """The fast engine and RotorPy's own step (RK45) give the same flight."""
    from pmol.sim.rotorpy import fly_rotorpy

    sp = _hover(31)
    sp[5:, 0] += 0.3
    sp[10:, 2] += 0.2
    kw = dict(vehicle="crazyflie", wind=[1.0, 0.5, 0.0], feedforward="derivatives")
    fast = fly_rotorpy(sp, DT, **kw)
    ref = fly_rotorpy(sp, DT, engine="rotorpy", **kw)
    assert fast.ok and ref.ok
    assert np.abs(fast.pos - ref.pos).max() < 1e-7  # m
    assert np.abs(fast.vel - ref.vel).max() < 1e-6  # m/s
    assert fast.wall_time < ref.wall_time


@rotorpy_only
@pytest.mark.parametrize("vehicle", ["crazyflie", "hummingbird"])
def test_hover_stays_put(rp, vehicle):
    from pmol.sim.rotorpy import fly_rotorpy

    start = np.array([0.3, -0.2, 1.5])
    f = fly_rotorpy(np.tile(start, (501, 1)), DT, vehicle=vehicle)
    assert f.ok and f.pos.shape == (501, 3) and f.t[-1] == pytest.approx(5.0)
    assert np.abs(f.pos - start).max() < 1e-9  # m, an exact equilibrium
    assert not f.saturated.any()
    m = f.params["mass"]
    np.testing.assert_allclose(f.thrust, m * G, rtol=1e-9)


@rotorpy_only
def test_constant_wind_offset_matches_rotor_drag(rp):
    """At rest in wind w, rotor drag k_d sum(w_i) w is balanced by kp m e: e = c w / kp."""
    from pmol.sim.rotorpy import fly_rotorpy, resolve_vehicle

    wind = np.array([1.0, -0.5, 0.0])
    f = fly_rotorpy(_hover(801), DT, vehicle="crazyflie", wind=wind)
    setup = resolve_vehicle("crazyflie")
    c = setup.params["k_d"] * setup.hover_speeds.sum() / setup.params["mass"]
    expected = c * wind[:2] / setup.kp_pos[:2]
    assert f.ok
    np.testing.assert_allclose(f.pos[-1, :2] - f.setpoint[-1, :2], expected, rtol=0.01)
    # no aero: the wind cannot act
    with pytest.raises(InputError, match="aero"):
        fly_rotorpy(_hover(5), DT, wind=wind, aero=False)


@rotorpy_only
@pytest.mark.parametrize("vehicle", ["crazyflie", "hummingbird"])
def test_step_x_settles_like_linear_model(rp, vehicle):
    """0.5 m step in x: steady state, overshoot, rise time and shape vs the linear model."""
    import control

    from pmol.sim.rotorpy import fly_rotorpy, linearize_rotorpy

    n = 601
    sp = _hover(n)
    sp[1:, 0] = 0.5
    f = fly_rotorpy(sp, DT, vehicle=vehicle)
    lin = linearize_rotorpy(vehicle, dt=DT)
    assert f.ok
    assert abs(f.pos[-1, 0] - 0.5) < 1e-4  # m, after 6 s
    assert np.abs(f.pos[-1, 1:] - sp[-1, 1:]).max() < 1e-4
    t = f.t[1:] - DT  # the step starts at t_1
    os_sim, tr_sim = _overshoot_rise(f.pos[1:, 0] / 0.5, t)
    t_fine = np.linspace(0, 6, 6001)
    os_lin, tr_lin = _overshoot_rise(lin.step(t_fine)[:, 0], t_fine)
    assert abs(os_sim - os_lin) < 0.2  # percentage points
    assert abs(tr_sim - tr_lin) < 0.02  # s
    _, y = control.forced_response(lin.discrete()[0], T=f.t, U=sp[:, 0])
    assert np.abs(f.pos[:, 0] - y).max() < 0.03 * 0.5  # within 3 % of the step


@rotorpy_only
@pytest.mark.parametrize(
    "vehicle, overrides, controller_overrides, feedforward",
    [
        ("crazyflie", None, None, "none"),
        ("hummingbird", {"k_flap": 2e-5, "kp_pos": [4.0, 5.0, 12.0]}, None, "none"),
        ("crazyflie", {"mass": 0.039}, {"mass": 0.030, "Iyy": 1.2e-5}, "none"),
        ("px4_sihsim_quadx", {"kd_att": 40.0}, None, "derivatives"),
    ],
)
def test_linear_model_matches_rotorpy_jacobian(
    rp, vehicle, overrides, controller_overrides, feedforward
):
    """Analytic (num, den) equal the frequency response of RotorPy's linearised closed loop."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.vehicles.multirotor import Multirotor

    from pmol.sim.rotorpy import linearize_setup, resolve_vehicle

    setup = resolve_vehicle(vehicle, overrides, controller_overrides)
    lin = linearize_setup(setup, feedforward)
    dyn = Multirotor(setup.params, aero=True)
    ctl = SE3Control(setup.ctrl_params)
    ctl.kp_pos, ctl.kd_pos = setup.kp_pos, setup.kd_pos
    s0 = np.zeros(20)
    s0[9] = 1.0
    s0[16:] = setup.hover_speeds
    s0[0:3] = lin.hover_offset  # the equilibrium for setpoint 0

    def f(s, r, v, a):
        flat = {"x": r, "x_dot": v, "x_ddot": a, "yaw": 0.0, "yaw_dot": 0.0}
        cmd = ctl.update(0.0, Multirotor._unpack_state(s), flat)["cmd_motor_speeds"]
        return dyn._s_dot_fn(0.0, s, np.clip(cmd, dyn.rotor_speed_min, dyn.rotor_speed_max))

    z = np.zeros(3)
    assert np.abs(f(s0, z, z, z)).max() < 1e-9
    eps = np.r_[np.full(16, 1e-6), np.full(4, 1e-2)]
    A = np.empty((20, 20))
    for i in range(20):
        d = np.zeros(20)
        d[i] = eps[i]
        A[:, i] = (f(s0 + d, z, z, z) - f(s0 - d, z, z, z)) / (2 * eps[i])
    for ax in range(3):
        e = np.zeros(3)
        e[ax] = 1e-6
        Br = (f(s0, e, z, z) - f(s0, -e, z, z)) / 2e-6
        Bv = (f(s0, z, e, z) - f(s0, z, -e, z)) / 2e-6
        Ba = (f(s0, z, z, e) - f(s0, z, z, -e)) / 2e-6
        for w in (0.3, 1.0, 3.0, 10.0, 30.0):
            s = 1j * w
            b = Br + (s * Bv + s**2 * Ba if feedforward == "derivatives" else 0.0)
            H = np.linalg.solve(s * np.eye(20) - A, b)[ax]
            G_lin = np.polyval(lin.num[ax], s) / np.polyval(lin.den[ax], s)
            assert abs(H - G_lin) < 1e-6 * abs(G_lin), (ax, w)


@rotorpy_only
@pytest.mark.parametrize("feedforward", ["none", "derivatives"])
def test_discrete_model_predicts_small_flight(rp, feedforward):
    """A 2 cm single-axis manoeuvre follows the sampled linear model within 2 %."""
    import control

    from pmol.sim.rotorpy import fly_rotorpy, linearize_rotorpy

    n, amp = 401, 0.02
    t = np.arange(n) * DT
    u = np.clip(t / 1.5, 0, 1)
    shape = amp * u**3 * (10 - 15 * u + 6 * u**2) * np.sin(2 * np.pi * 0.7 * t)
    lin = linearize_rotorpy("hummingbird", feedforward=feedforward, dt=DT)
    P = lin.discrete()
    for ax in (0, 2):
        sp = _hover(n)
        sp[:, ax] += shape
        f = fly_rotorpy(sp, DT, vehicle="hummingbird", feedforward=feedforward)
        _, y = control.forced_response(P[ax], T=t, U=sp[:, ax] - sp[0, ax])
        assert np.abs(f.pos[:, ax] - sp[0, ax] - y).max() < 0.02 * amp, ax


@rotorpy_only
def test_constant_shift_shifts_trajectory(rp):
    from pmol.sim.rotorpy import fly_rotorpy

    n = 601
    sp = _hover(n)
    sp[50:, 0] += 0.4
    sp[100:, 1] -= 0.2
    shift = np.array([0.3, -0.2, 0.1])
    base = fly_rotorpy(sp, DT)
    start = sp[0]
    shifted = fly_rotorpy(sp + shift, DT, start=start)  # same start, shifted setpoint
    assert base.ok and shifted.ok
    np.testing.assert_allclose(shifted.pos[-1] - base.pos[-1], shift, atol=1e-4)
    moved = fly_rotorpy(sp + shift, DT)  # start moves with it: pure translation
    np.testing.assert_allclose(moved.pos - base.pos, np.tile(shift, (n, 1)), atol=1e-9)


@rotorpy_only
def test_heavier_vehicle_and_other_vehicle_differ(rp):
    """A 30 % payload the controller ignores sags and overshoots as its linear model says."""
    from pmol.sim.rotorpy import fly_rotorpy, linearize_rotorpy

    n = 601
    sp = _hover(n)
    sp[1:, 0] = 0.3
    nominal = fly_rotorpy(sp, DT)
    heavy_kw = dict(overrides={"mass": 0.039}, controller_overrides={"mass": 0.030})
    lin_n = linearize_rotorpy("crazyflie")
    lin_h = linearize_rotorpy("crazyflie", **heavy_kw)
    sag = -G * 0.3 / nominal.gains["kp_pos"][2]  # g (1/rho - 1) / kp_z with rho = 1/1.3
    assert lin_h.hover_offset[2] == pytest.approx(sag, rel=1e-12)
    sagging = fly_rotorpy(_hover(601), DT, **heavy_kw)  # starts at the setpoint, sinks
    assert sagging.pos[-1, 2] - 1.0 == pytest.approx(sag, rel=1e-3)
    # the step from the sagged equilibrium (a sinking vehicle has less thrust to tilt with)
    heavy = fly_rotorpy(sp, DT, start=sp[0] + lin_h.hover_offset, **heavy_kw)
    assert nominal.ok and heavy.ok
    assert np.abs(heavy.pos[:, 2] - 1.0 - sag).max() < 1e-3
    t = nominal.t[1:] - DT
    tf = np.linspace(0, 6, 6001)
    for flight, lin in ((nominal, lin_n), (heavy, lin_h)):
        os_sim, _ = _overshoot_rise(flight.pos[1:, 0] / 0.3, t)
        os_lin, _ = _overshoot_rise(lin.step(tf)[:, 0], tf)
        assert abs(os_sim - os_lin) < 0.3
    assert np.abs(heavy.pos[:, 0] - nominal.pos[:, 0]).max() > 0.01  # m: measurably different
    other = fly_rotorpy(sp, DT, vehicle="hummingbird")
    assert np.abs(other.pos[:, 0] - nominal.pos[:, 0]).max() > 0.02


@rotorpy_only
def test_bad_names_and_values_raise_input_error(rp):
    from pmol.sim.rotorpy import fly_rotorpy, linearize_rotorpy

    sp = _hover(5)
    with pytest.raises(InputError, match="vehicle.*crazyflie.*hummingbird.*'nope'"):
        fly_rotorpy(sp, DT, vehicle="nope")
    with pytest.raises(InputError, match=r"overrides.*'mass'.*'masss'"):
        fly_rotorpy(sp, DT, overrides={"masss": 0.04})
    with pytest.raises(InputError, match="kp_pos"):
        linearize_rotorpy("crazyflie", {"kp_pos": [1.0, -2.0, 3.0]})
    with pytest.raises(InputError, match="controller_overrides"):
        fly_rotorpy(sp, DT, controller_overrides={"kp_pos": 3.0})
    with pytest.raises(InputError, match="mass"):
        fly_rotorpy(sp, DT, overrides={"mass": -1.0})
    with pytest.raises(InputError, match="hover"):
        fly_rotorpy(sp, DT, overrides={"mass": 0.2})  # beyond the crazyflie's thrust
    with pytest.raises(InputError, match="sim_rate_hz"):
        fly_rotorpy(sp, DT, sim_rate_hz=450.0)
    with pytest.raises(InputError, match="setpoint"):
        fly_rotorpy(np.zeros((5, 2)), DT)
    with pytest.raises(InputError, match="setpoint"):
        fly_rotorpy(np.full((5, 3), np.nan), DT)
    with pytest.raises(InputError, match="dt"):
        fly_rotorpy(sp, 0.0)
    with pytest.raises(InputError, match="feedforward"):
        fly_rotorpy(sp, DT, feedforward="full")
    with pytest.raises(InputError, match="rng"):
        fly_rotorpy(sp, DT, overrides={"motor_noise_std": 5.0})


@rotorpy_only
def test_infeasible_jump_reports_status_not_nan(rp):
    from pmol.sim.rotorpy import fly_rotorpy

    n = 301
    sp = _hover(n)
    sp[10:, 0] += 1000.0
    far = fly_rotorpy(sp, DT)
    assert far.status == "diverged" and "max_error" in far.message
    assert far.pos.shape[0] == 11 and np.all(np.isfinite(far.pos))
    with pytest.raises(ModelError, match="diverged"):
        far.raise_for_status()
    flip = fly_rotorpy(sp, DT, max_error=None)  # no fly-away limit: it flips over
    assert flip.status == "crashed" and "flipped" in flip.message
    assert 11 < flip.pos.shape[0] < n
    assert np.all(np.isfinite(flip.pos)) and np.all(np.isfinite(flip.attitude))
    assert flip.saturated.any()


@rotorpy_only
def test_motor_noise_uses_the_given_generator(rp):
    from pmol.sim.rotorpy import fly_rotorpy

    sp = _hover(101)
    kw = dict(overrides={"motor_noise_std": 5.0})
    a = fly_rotorpy(sp, DT, rng=np.random.default_rng(1), **kw)
    b = fly_rotorpy(sp, DT, rng=np.random.default_rng(1), **kw)
    c = fly_rotorpy(sp, DT, rng=np.random.default_rng(2), **kw)
    np.testing.assert_array_equal(a.pos, b.pos)
    assert np.abs(a.pos - c.pos).max() > 1e-5
    assert np.abs(a.pos - sp).max() < 0.05


@rotorpy_only
def test_to_frame(rp):
    pytest.importorskip("pandas", reason='needs the "frame" extra: pip install "pmol[frame]"')
    from pmol.sim.rotorpy import fly_rotorpy

    f = fly_rotorpy(_hover(11), DT)
    df = f.to_frame()
    assert list(df.columns[:3]) == ["x", "y", "z"] and len(df) == 11
    np.testing.assert_allclose(df.index.to_numpy(), f.t)
