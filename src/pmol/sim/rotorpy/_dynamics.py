"""A fast, scalar port of RotorPy's multirotor dynamics and SE3 controller.

RotorPy's :class:`~rotorpy.vehicles.multirotor.Multirotor` and
:class:`~rotorpy.controllers.quadrotor_control.SE3Control` evaluate each step
with small numpy arrays and ``scipy.spatial.transform.Rotation``; one controller
call plus one state derivative cost about 0.7 ms, so a 20 s flight at 500 Hz
takes tens of seconds. This module evaluates the same equations with Python
floats (about 15x faster). The equations are those of RotorPy 3.0:

* state ``s = [x(3), v(3), q(4, scalar last), w(3), wind(3), rotor_speeds(n)]``;
* rotor speeds follow the commanded ones with a first-order lag ``tau_m``;
* rotor thrust ``k_eta w_i^2`` (+ translational lift ``k_h |v_xy,i|^2``), rotor
  drag ``-w_i diag(k_d, k_d, k_z) v_i``, flapping moment, parasitic drag
  ``-|v_b| diag(c_D) v_b`` and yaw moments ``k_m w_i^2`` when ``aero`` is on,
  with ``v_i`` the air velocity of rotor ``i`` in the body frame;
* the SE3 controller of Lee et al. with ``F_des = m (-kp e - kd e_dot + a_ff + g e3)``.

The test suite checks both functions against RotorPy's own at random states.

The equations are written once, on sequences of state components: Python floats for
one vehicle (:data:`FLOATS`, the engine of every flight), or numpy arrays ``(K,)`` for
``K`` vehicles at once (:data:`ARRAYS`, the batched flights of the linearisation);
:func:`rk4` integrates them the same way for both.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.sim.rotorpy._setup import G


class _Floats:
    """Arithmetic of one vehicle: Python floats (fast for scalars)."""

    sqrt = staticmethod(math.sqrt)
    copysign = staticmethod(math.copysign)

    @staticmethod
    def unit(q: list[float]) -> list[float]:
        n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        if n > 0 and math.isfinite(n):
            return [c / n for c in q]
        return q


class _Arrays:
    """Arithmetic of many vehicles: each component a numpy array ``(K,)``."""

    sqrt = staticmethod(np.sqrt)
    copysign = staticmethod(np.copysign)

    @staticmethod
    def unit(q: list[Any]) -> list[Any]:
        n = np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        ok = (n > 0) & np.isfinite(n)
        return [np.where(ok, c / np.where(ok, n, 1.0), c) for c in q]


#: One vehicle's state as a list of floats.
FLOATS = _Floats()
#: Many vehicles' states, component by component, as numpy arrays.
ARRAYS = _Arrays()


def _rot(qx: Any, qy: Any, qz: Any, qw: Any, ops: Any = FLOATS) -> tuple[Any, ...]:
    """Row-major rotation matrix of the (normalised) quaternion [x, y, z, w]."""
    n = 1.0 / ops.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx * n, qy * n, qz * n, qw * n
    return (
        1 - 2 * (y * y + z * z),
        2 * (x * y - z * w),
        2 * (x * z + y * w),
        2 * (x * y + z * w),
        1 - 2 * (x * x + z * z),
        2 * (y * z - x * w),
        2 * (x * z - y * w),
        2 * (y * z + x * w),
        1 - 2 * (x * x + y * y),
    )


def _mat3(a: Any) -> tuple[tuple[float, float, float], ...]:
    a = np.asarray(a, dtype=float)
    return tuple(tuple(float(v) for v in row) for row in a)


class FastQuad:
    """State derivative of RotorPy's ``Multirotor`` (``cmd_motor_speeds`` abstraction).

    Parameters
    ----------
    params
        RotorPy ``quad_params`` dict.
    aero
        Whether aerodynamic wrenches are computed (RotorPy's ``aero``).
    """

    def __init__(self, params: dict[str, Any], aero: bool):
        self.m = float(params["mass"])
        J = np.array(
            [
                [params["Ixx"], params["Ixy"], params["Ixz"]],
                [params["Ixy"], params["Iyy"], params["Iyz"]],
                [params["Ixz"], params["Iyz"], params["Izz"]],
            ],
            dtype=float,
        )
        self.J = _mat3(J)
        self.Ji = _mat3(np.linalg.inv(J))
        self.rotors = [tuple(float(c) for c in params["rotor_pos"][k]) for k in params["rotor_pos"]]
        self.n = len(self.rotors)
        self.dirs = [float(d) for d in params["rotor_directions"]]
        self.k_eta = float(params["k_eta"])
        self.k_m = float(params["k_m"])
        self.k_d = float(params.get("k_d", 0.0))
        self.k_z = float(params.get("k_z", 0.0))
        self.k_h = float(params.get("k_h", 0.0))
        self.k_flap = float(params.get("k_flap", 0.0))
        self.cD = (
            float(params.get("c_Dx", 0.0)),
            float(params.get("c_Dy", 0.0)),
            float(params.get("c_Dz", 0.0)),
        )
        self.tau_m = float(params["tau_m"])
        self.w_min = float(params["rotor_speed_min"])
        self.w_max = float(params["rotor_speed_max"])
        self.aero = bool(aero)

    def deriv(self, s: list, cmd: list, ops: Any = FLOATS) -> list:
        """Time derivative of the state ``s`` (16 + n components) under rotor command ``cmd``.

        The components are floats (``ops=FLOATS``) or arrays of one shape (``ARRAYS``).
        """
        x0, x1, x2, v0, v1, v2, qx, qy, qz, qw, w0, w1, w2, a0, a1, a2 = s[:16]
        om = s[16:]
        R = _rot(qx, qy, qz, qw, ops)
        # quaternion derivative 0.5 G^T w (no norm penalty, as RotorPy)
        dq = (
            0.5 * (qw * w0 - qz * w1 + qy * w2),
            0.5 * (qz * w0 + qw * w1 - qx * w2),
            0.5 * (-qy * w0 + qx * w1 + qw * w2),
            0.5 * (-qx * w0 - qy * w1 - qz * w2),
        )
        # body-frame airspeed R^T (v - wind)
        r0, r1, r2 = v0 - a0, v1 - a1, v2 - a2
        b0 = R[0] * r0 + R[3] * r1 + R[6] * r2
        b1 = R[1] * r0 + R[4] * r1 + R[7] * r2
        b2 = R[2] * r0 + R[5] * r1 + R[8] * r2
        F0 = F1 = F2 = 0.0
        M0 = M1 = M2 = 0.0
        aero = self.aero
        k_eta, k_m, k_d, k_z, k_h, k_flap = (
            self.k_eta,
            self.k_m,
            self.k_d,
            self.k_z,
            self.k_h,
            self.k_flap,
        )
        for (px, py, pz), d, w in zip(self.rotors, self.dirs, om, strict=True):
            T = k_eta * w * w
            if aero:
                # local airspeed of the rotor hub: v_b + w x r
                l0 = b0 + w1 * pz - w2 * py
                l1 = b1 + w2 * px - w0 * pz
                l2 = b2 + w0 * py - w1 * px
                T += k_h * (l0 * l0 + l1 * l1)
                f0, f1, f2 = -w * k_d * l0, -w * k_d * l1, T - w * k_z * l2
                # flapping moment -k_flap w (l x e3)
                M0 += -k_flap * w * l1
                M1 += k_flap * w * l0
            else:
                f0 = f1 = 0.0
                f2 = T
            F0 += f0
            F1 += f1
            F2 += f2
            M0 += py * f2 - pz * f1
            M1 += pz * f0 - px * f2
            M2 += px * f1 - py * f0 + d * k_m * w * w
        if aero:
            nb = ops.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
            F0 -= nb * self.cD[0] * b0
            F1 -= nb * self.cD[1] * b1
            F2 -= nb * self.cD[2] * b2
        m = self.m
        dv0 = (R[0] * F0 + R[1] * F1 + R[2] * F2) / m
        dv1 = (R[3] * F0 + R[4] * F1 + R[5] * F2) / m
        dv2 = (R[6] * F0 + R[7] * F1 + R[8] * F2 - m * G) / m
        J, Ji = self.J, self.Ji
        h0 = J[0][0] * w0 + J[0][1] * w1 + J[0][2] * w2
        h1 = J[1][0] * w0 + J[1][1] * w1 + J[1][2] * w2
        h2 = J[2][0] * w0 + J[2][1] * w1 + J[2][2] * w2
        e0 = M0 - (w1 * h2 - w2 * h1)
        e1 = M1 - (w2 * h0 - w0 * h2)
        e2 = M2 - (w0 * h1 - w1 * h0)
        dw0 = Ji[0][0] * e0 + Ji[0][1] * e1 + Ji[0][2] * e2
        dw1 = Ji[1][0] * e0 + Ji[1][1] * e1 + Ji[1][2] * e2
        dw2 = Ji[2][0] * e0 + Ji[2][1] * e1 + Ji[2][2] * e2
        tau = self.tau_m
        return [
            v0,
            v1,
            v2,
            dv0,
            dv1,
            dv2,
            *dq,
            dw0,
            dw1,
            dw2,
            0.0,
            0.0,
            0.0,
            *[(c - w) / tau for c, w in zip(cmd, om, strict=True)],
        ]


class FastSE3:
    """RotorPy's ``SE3Control.update`` (yaw and yaw rate 0), returning rotor speed commands.

    Parameters
    ----------
    ctrl_params
        The controller's ``quad_params``.
    kp_pos, kd_pos
        (3,) position gains.
    kp_att, kd_att
        Attitude gains.
    """

    def __init__(
        self,
        ctrl_params: dict[str, Any],
        kp_pos: NDArray[np.float64],
        kd_pos: NDArray[np.float64],
        kp_att: float,
        kd_att: float,
    ):
        p = ctrl_params
        self.m = float(p["mass"])
        self.J = _mat3(
            [
                [p["Ixx"], p["Ixy"], p["Ixz"]],
                [p["Ixy"], p["Iyy"], p["Iyz"]],
                [p["Ixz"], p["Iyz"], p["Izz"]],
            ]
        )
        self.kp = tuple(float(k) for k in kp_pos)
        self.kd = tuple(float(k) for k in kd_pos)
        self.kp_att = float(kp_att)
        self.kd_att = float(kd_att)
        self.k_eta = float(p["k_eta"])
        k = p["k_m"] / p["k_eta"]
        pos = [np.asarray(p["rotor_pos"][key], dtype=float) for key in p["rotor_pos"]]
        f_to_TM = np.vstack(
            (
                np.ones((1, len(pos))),
                np.array([np.cross(r, [0.0, 0.0, 1.0])[:2] for r in pos]).T,
                (k * np.asarray(p["rotor_directions"], dtype=float)).reshape(1, -1),
            )
        )
        self.TM_to_f = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(f_to_TM))

    def update(self, s: list, xd: list, vd: list, ad: list, ops: Any = FLOATS) -> list:
        """Rotor speed commands (rad/s, before clipping) for state ``s`` and flat outputs.

        The components are floats (``ops=FLOATS``) or arrays of one shape (``ARRAYS``).
        """
        x0, x1, x2, v0, v1, v2, qx, qy, qz, qw, w0, w1, w2 = s[:13]
        kp, kd, m = self.kp, self.kd, self.m
        Fd0 = m * (-kp[0] * (x0 - xd[0]) - kd[0] * (v0 - vd[0]) + ad[0])
        Fd1 = m * (-kp[1] * (x1 - xd[1]) - kd[1] * (v1 - vd[1]) + ad[1])
        Fd2 = m * (-kp[2] * (x2 - xd[2]) - kd[2] * (v2 - vd[2]) + ad[2] + G)
        R = _rot(qx, qy, qz, qw, ops)
        u1 = Fd0 * R[2] + Fd1 * R[5] + Fd2 * R[8]
        nF = ops.sqrt(Fd0 * Fd0 + Fd1 * Fd1 + Fd2 * Fd2)
        c0, c1, c2 = Fd0 / nF, Fd1 / nF, Fd2 / nF  # b3_des
        # b2_des = normalize(b3_des x [1, 0, 0]) for yaw 0
        nb = ops.sqrt(c2 * c2 + c1 * c1)
        d0, d1, d2 = 0.0, c2 / nb, -c1 / nb
        # b1_des = b2_des x b3_des
        e0 = d1 * c2 - d2 * c1
        e1 = d2 * c0 - d0 * c2
        e2 = d0 * c1 - d1 * c0
        # M = R_des^T R, rows are b1, b2, b3 (desired) dotted with columns of R
        Rc = ((R[0], R[3], R[6]), (R[1], R[4], R[7]), (R[2], R[5], R[8]))
        B = ((e0, e1, e2), (d0, d1, d2), (c0, c1, c2))

        def M(i: int, j: int) -> float:
            b, r = B[i], Rc[j]
            return b[0] * r[0] + b[1] * r[1] + b[2] * r[2]

        # att_err = vee(0.5 (M - M^T)) = (-S12, S02, -S01)
        t0 = -0.5 * (M(1, 2) - M(2, 1))
        t1 = 0.5 * (M(0, 2) - M(2, 0))
        t2 = -0.5 * (M(0, 1) - M(1, 0))
        ka, kb = self.kp_att, self.kd_att
        a0, a1, a2 = -ka * t0 - kb * w0, -ka * t1 - kb * w1, -ka * t2 - kb * w2
        J = self.J
        h0 = J[0][0] * w0 + J[0][1] * w1 + J[0][2] * w2
        h1 = J[1][0] * w0 + J[1][1] * w1 + J[1][2] * w2
        h2 = J[2][0] * w0 + J[2][1] * w1 + J[2][2] * w2
        TM = (
            u1,
            J[0][0] * a0 + J[0][1] * a1 + J[0][2] * a2 + (w1 * h2 - w2 * h1),
            J[1][0] * a0 + J[1][1] * a1 + J[1][2] * a2 + (w2 * h0 - w0 * h2),
            J[2][0] * a0 + J[2][1] * a1 + J[2][2] * a2 + (w0 * h1 - w1 * h0),
        )
        out = []
        for row in self.TM_to_f:
            f = (row[0] * TM[0] + row[1] * TM[1] + row[2] * TM[2] + row[3] * TM[3]) / self.k_eta
            out.append(ops.copysign(ops.sqrt(abs(f)), f))
        return out


def rk4(deriv: Any, s: list, cmd: list, h: float, ops: Any = FLOATS) -> list:
    """One classic Runge-Kutta 4 step of ``h`` s of ``deriv``, the quaternion renormalised.

    ``s`` and ``cmd`` are sequences of components (floats, or arrays with ``ARRAYS``).
    """
    k1 = deriv(s, cmd, ops)
    k2 = deriv([a + 0.5 * h * b for a, b in zip(s, k1, strict=True)], cmd, ops)
    k3 = deriv([a + 0.5 * h * b for a, b in zip(s, k2, strict=True)], cmd, ops)
    k4 = deriv([a + h * b for a, b in zip(s, k3, strict=True)], cmd, ops)
    h6 = h / 6.0
    out = [
        a + h6 * (b + 2.0 * c + 2.0 * d + e)
        for a, b, c, d, e in zip(s, k1, k2, k3, k4, strict=True)
    ]
    out[6:10] = ops.unit(out[6:10])
    return out
