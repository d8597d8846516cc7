"""Linear closed loop of a RotorPy vehicle under its SE3 controller, about hover.

Small-signal model from the position setpoint to the position, per axis, derived
from RotorPy's equations (see :mod:`pmol.sim.rotorpy`) at hover
with yaw 0. With ``rho = (m_c / m) (k_eta / k_eta_c)`` (controller's model over the
truth; 1 without ``controller_overrides``), rotor lag ``tau = tau_m`` and the
commanded acceleration ``a = kp (r - p) - kd p' [+ kd r' + r'']``:

* x (pitch, ``J = Iyy``; y likewise with roll and ``Ixx``)::

      p'' = g theta - c p'                                translational rotor drag
      theta'' = alpha - D theta' + F p'                   rotor inflow damping, flapping
      tau alpha' = sigma (kp_att (theta_d - theta) - kd_att theta') - alpha
      theta_d = rho a / g

  so ``P = p / a = rho sigma kp_att / ((s^2 + c s) A(s) - g F s (tau s + 1))`` with
  ``A(s) = (tau s + 1)(s^2 + D s) + sigma (kd_att s + kp_att)``, ``sigma = (k_eta / k_eta_c)
  (J_c / J)``, ``c = k_d sum(w_i) / m``, ``D = k_z sum(w_i r_i,perp^2) / J``,
  ``F = k_flap sum(w_i) / J`` (aero terms only when ``aero``);
* z: ``tau a_T' = rho a - a_T``, ``p'' = a_T - c_z p'`` with ``c_z = k_z sum(w_i) / m``.

The closed loop is ``p / r = N P / (1 + P (kd s + kp))`` with ``N = kp`` (no
feedforward) or ``N = s^2 + kd s + kp`` (derivative feedforward). Quadratic
aerodynamic terms (parasitic drag, translational lift) vanish at hover. Not
modelled: the controller's sample-and-hold at the simulation rate (a delay of
about half a simulation step) and saturation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.sim.rotorpy._setup import G, VehicleSetup, resolve_vehicle
from pmol.validate import sample_period

FEEDFORWARDS = ("none", "derivatives")


def _trim(p: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.atleast_1d(np.asarray(p, dtype=float))
    scale = np.max(np.abs(p)) if p.size else 0.0
    nz = np.flatnonzero(np.abs(p) > 1e-13 * scale)
    return p[nz[0] :] if nz.size else np.zeros(1)


@dataclass(frozen=True)
class RotorPyLinearModel:
    """Per-axis continuous closed loop from position setpoint to position.

    Attributes
    ----------
    vehicle
        RotorPy parameter set.
    num, den
        Per axis (x, y, z), polynomial coefficients in ``s`` (highest power first),
        ``den`` monic. Position and setpoint in m, time in s.
    feedforward
        ``"none"`` or ``"derivatives"``.
    attitude_lag
        (3,) equivalent first-order lag (s) of the inner loop of each axis: the
        pitch (x) and roll (y) attitude loops ``(D + sigma kd_att) / (sigma kp_att)``
        and the rotor lag ``tau_m`` (z).
    hover_offset
        (3,) steady-state position minus setpoint at hover (m): a z sag
        ``g (1 / rho - 1) / kp_z`` when the controller's mass or thrust model is wrong.
    kp_pos, kd_pos
        (3,) SE3 position gains used (1/s^2, 1/s).
    dt
        Sample period (s) used by :meth:`discrete` (None if not given).
    """

    vehicle: str
    num: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    den: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]
    feedforward: str
    attitude_lag: NDArray[np.float64]
    hover_offset: NDArray[np.float64]
    kp_pos: NDArray[np.float64]
    kd_pos: NDArray[np.float64]
    dt: float | None = None

    def poles(self) -> list[NDArray[np.complex128]]:
        """Closed-loop poles (1/s) per axis."""
        return [np.roots(d) for d in self.den]

    def dcgain(self) -> NDArray[np.float64]:
        """(3,) steady-state gain per axis (1 for a type-1 loop)."""
        return np.array([n[-1] / d[-1] for n, d in zip(self.num, self.den, strict=True)])

    def to_control(self) -> list[Any]:
        """Per-axis :class:`control.TransferFunction` (continuous)."""
        import control

        return [control.tf(n, d) for n, d in zip(self.num, self.den, strict=True)]

    def step(self, t: ArrayLike) -> NDArray[np.float64]:
        """Unit step responses (len(t), 3) at times ``t`` (s, starting at 0)."""
        from scipy import signal

        t = np.asarray(t, dtype=float)
        out = np.empty((t.size, 3))
        for k, (n, d) in enumerate(zip(self.num, self.den, strict=True)):
            _, y = signal.step((n, d), T=t)
            out[:, k] = y
        return out

    def discrete(self, dt: float | None = None) -> list[Any]:
        """Per-axis exact sampled model for setpoint samples held over ``dt``.

        The position response to a held input is discretised with a zero-order
        hold. With ``feedforward="derivatives"`` the fed derivatives are the
        central differences RotorPy flights use, ``(r[i+1] - r[i-1]) / (2 dt)``
        and ``(r[i+1] - 2 r[i] + r[i-1]) / dt^2`` (the controller sees one setpoint
        sample ahead); the model from ``r`` to ``p`` is then biproper (``p[i]``
        depends on ``r[i]``) and exact away from the two end samples.

        Returns
        -------
        list of control.TransferFunction
            Discrete, with period ``dt`` (s).
        """
        import control

        dt = self.dt if dt is None else dt
        dt = sample_period("dt", dt)
        out = []
        for k, (n, d) in enumerate(zip(self.num, self.den, strict=True)):
            if self.feedforward == "none":
                out.append(control.c2d(control.tf(n, d), dt, "zoh"))
                continue
            # p / u with u = kp r + kd v + a held (strictly proper, zoh), times the FIR
            kp, kd = self.kp_pos[k], self.kd_pos[k]
            inner = control.c2d(control.tf([n[-1] / kp], d), dt, "zoh")
            bz = np.asarray(inner.num[0][0], dtype=float)
            az = np.asarray(inner.den[0][0], dtype=float)
            # kp + kd (z - 1/z)/(2 dt) + (z - 2 + 1/z)/dt^2, times z / z
            fir = np.array([kd / (2 * dt) + 1 / dt**2, kp - 2 / dt**2, -kd / (2 * dt) + 1 / dt**2])
            out.append(control.tf(np.polymul(bz, fir), np.polymul(az, [1.0, 0.0]), dt))
        return out

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict form (lists), e.g. for TOML or JSON."""
        return {
            "vehicle": self.vehicle,
            "feedforward": self.feedforward,
            "num": [n.tolist() for n in self.num],
            "den": [d.tolist() for d in self.den],
            "attitude_lag": self.attitude_lag.tolist(),
            "hover_offset": self.hover_offset.tolist(),
            "kp_pos": self.kp_pos.tolist(),
            "kd_pos": self.kd_pos.tolist(),
            "dt": self.dt,
        }


def linearize_setup(
    setup: VehicleSetup, feedforward: str = "none", dt: float | None = None, *, aero: bool = True
) -> RotorPyLinearModel:
    """:func:`linearize_rotorpy` for an already resolved :class:`VehicleSetup`."""
    if feedforward not in FEEDFORWARDS:
        raise InputError("feedforward", f"one of {list(FEEDFORWARDS)}", feedforward)
    if dt is not None:
        dt = sample_period("dt", dt)
    p, c = setup.params, setup.ctrl_params
    tau = float(p["tau_m"])
    om = setup.hover_speeds
    rpos = np.array([p["rotor_pos"][k] for k in p["rotor_pos"]], dtype=float)
    ratio = p["k_eta"] / c["k_eta"]
    rho = c["mass"] / p["mass"] * ratio
    m = p["mass"]
    k_d, k_z, k_flap = (float(p.get(k, 0.0)) if aero else 0.0 for k in ("k_d", "k_z", "k_flap"))
    kpa, kda = setup.kp_att, setup.kd_att
    nums, dens, lags = [], [], []
    for axis in range(3):
        kp, kd = setup.kp_pos[axis], setup.kd_pos[axis]
        ff = np.array([kp]) if feedforward == "none" else np.array([1.0, kd, kp])
        if axis < 2:
            # x tilts about body y (pitch, Iyy, arms along x); y about body x (roll)
            J_key = "Iyy" if axis == 0 else "Ixx"
            J = p[J_key]
            sigma = ratio * c[J_key] / J
            arm = rpos[:, 0] if axis == 0 else rpos[:, 1]
            c_lin = k_d * om.sum() / m
            D = k_z * np.sum(om * arm**2) / J
            F = k_flap * om.sum() / J
            A = np.polyadd(np.polymul([tau, 1.0], [1.0, D, 0.0]), sigma * np.array([kda, kpa]))
            den = np.polyadd(
                np.polymul([1.0, c_lin, 0.0], A),
                rho * sigma * kpa * np.array([kd, kp]),
            )
            den = np.polysub(den, G * F * np.array([tau, 1.0, 0.0]))
            num = rho * sigma * kpa * ff
            lags.append((D + sigma * kda) / (sigma * kpa))
        else:
            c_z = k_z * om.sum() / m
            den = np.polyadd(np.polymul([tau, 1.0], [1.0, c_z, 0.0]), rho * np.array([kd, kp]))
            num = rho * ff
            lags.append(tau)
        lead = den[0]
        nums.append(_trim(num / lead))
        dens.append(_trim(den / lead))
    offset = np.array([0.0, 0.0, -G * (1.0 / rho - 1.0) / setup.kp_pos[2]])
    return RotorPyLinearModel(
        vehicle=setup.name,
        num=tuple(nums),  # type: ignore[arg-type]
        den=tuple(dens),  # type: ignore[arg-type]
        feedforward=feedforward,
        attitude_lag=np.array(lags),
        hover_offset=offset,
        kp_pos=setup.kp_pos.copy(),
        kd_pos=setup.kd_pos.copy(),
        dt=None if dt is None else float(dt),
    )


def linearize_rotorpy(
    vehicle: str = "crazyflie",
    overrides: dict[str, Any] | None = None,
    feedforward: str = "none",
    dt: float | None = None,
    *,
    aero: bool = True,
    controller_overrides: dict[str, Any] | None = None,
) -> RotorPyLinearModel:
    """Nominal linear closed loop (position setpoint to position) of a RotorPy vehicle.

    Parameters
    ----------
    vehicle, overrides, controller_overrides, aero, feedforward
        As for :func:`~pmol.sim.rotorpy.fly_rotorpy`.
    dt
        Sample period (s) kept for :meth:`RotorPyLinearModel.discrete`.

    Returns
    -------
    RotorPyLinearModel
        Per-axis continuous (num, den), the inner-loop lags and the hover offset.

    Examples
    --------
    >>> lin = linearize_rotorpy("crazyflie")          # doctest: +SKIP
    >>> lin.den[0]  # x: 5th order, monic             # doctest: +SKIP
    """
    setup = resolve_vehicle(vehicle, overrides, controller_overrides)
    return linearize_setup(setup, feedforward, dt, aero=aero)
