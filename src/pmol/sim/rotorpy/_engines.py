"""The two engines that fly a RotorPy vehicle under its SE3 controller.

Each has ``control(i, t, s) -> raw rotor command`` (speeds, rad/s) and
``step(s, cmd, h) -> new state`` on RotorPy's state vector
``[x(3), v(3), q(4), w(3), wind(3), rotor_speeds(n)]`` as a list of floats:

* :class:`FastEngine` (``"fast"``): pmol's float port of RotorPy's equations
  (:class:`FastQuad`, :class:`FastSE3`) integrated with classic Runge-Kutta 4, the
  quaternion renormalised after each step; a failure of the arithmetic gives NaN;
* :class:`RotorPyEngine` (``"rotorpy"``): RotorPy's own ``SE3Control.update`` and
  ``Multirotor.step`` (its adaptive RK45 integrator), about 15 times slower.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from pmol.sim.rotorpy._dynamics import FastQuad, FastSE3, rk4
from pmol.sim.rotorpy._setup import VehicleSetup
from pmol.sim.rotorpy._trajectory import HeldSetpointTrajectory

ENGINES = ("fast", "rotorpy")


class FastEngine:
    def __init__(self, setup: VehicleSetup, traj: HeldSetpointTrajectory, aero: bool):
        self.quad = FastQuad(setup.params, aero)
        self.ctrl = FastSE3(
            setup.ctrl_params, setup.kp_pos, setup.kd_pos, setup.kp_att, setup.kd_att
        )
        self.x = traj.setpoint.tolist()
        self.v = traj.vel.tolist()
        self.a = traj.acc.tolist()

    def control(self, i: int, t: float, s: list[float]) -> list[float]:
        try:
            return self.ctrl.update(s, self.x[i], self.v[i], self.a[i])
        except (ZeroDivisionError, ValueError, OverflowError):
            return [math.nan] * self.quad.n

    def step(self, s: list[float], cmd: list[float], h: float) -> list[float]:
        try:
            return rk4(self.quad.deriv, s, cmd, h)
        except (ZeroDivisionError, ValueError, OverflowError):
            return [math.nan] * len(s)


class RotorPyEngine:
    def __init__(self, setup: VehicleSetup, traj: HeldSetpointTrajectory, aero: bool):
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.vehicles.multirotor import Multirotor

        self.vehicle = Multirotor(setup.params, control_abstraction="cmd_motor_speeds", aero=aero)
        self.vehicle.motor_noise = 0.0  # pmol adds it with the caller's Generator
        self.ctrl = SE3Control(setup.ctrl_params)
        self.ctrl.kp_pos = setup.kp_pos.copy()
        self.ctrl.kd_pos = setup.kd_pos.copy()
        self.ctrl.kp_att = setup.kp_att
        self.ctrl.kd_att = setup.kd_att
        self.traj = traj
        self.n = int(setup.params["num_rotors"])

    @staticmethod
    def _dict(s: list[float]) -> dict[str, NDArray[np.float64]]:
        a = np.asarray(s, dtype=float)
        return {
            "x": a[0:3],
            "v": a[3:6],
            "q": a[6:10],
            "w": a[10:13],
            "wind": a[13:16],
            "rotor_speeds": a[16:],
        }

    def control(self, i: int, t: float, s: list[float]) -> list[float]:
        with np.errstate(all="ignore"):
            u = self.ctrl.update(t, self._dict(s), self.traj.update(t))
        return np.asarray(u["cmd_motor_speeds"], dtype=float).tolist()

    def step(self, s: list[float], cmd: list[float], h: float) -> list[float]:
        with np.errstate(all="ignore"):
            st = self.vehicle.step(self._dict(s), {"cmd_motor_speeds": np.asarray(cmd)}, h)
        return np.concatenate(
            [st["x"], st["v"], st["q"], st["w"], st["wind"], st["rotor_speeds"]]
        ).tolist()
