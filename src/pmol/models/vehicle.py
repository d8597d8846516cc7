"""Closed-loop vehicle models: position setpoint (x, y, z) to position (x, y, z).

A vehicle's closed loop is given per axis as a continuous-time transfer function
(numerator and denominator coefficients, highest power first), with optional
off-diagonal coupling entries, or as a python-control system. pmol discretises it
with zero-order hold at the scenario's ``dt`` (the autopilot holds a position
setpoint between samples), which gives a strictly proper discrete model: a
setpoint applied at ``t_i`` first moves the position at ``t_{i+1}``.

Coupling entries are named ``"<input><output>"``: ``"zy"`` is the map from the z
setpoint to the y position, i.e. the entry ``P[y, z]``.

An axis may be *missing* (not identified, e.g. a log in which the vehicle never
moved along it): a model file then leaves its entry out and lists it under
``identification.not_identified`` (``pmol identify`` writes that). Such an axis
gets a placeholder loop (a first-order lag of unit DC gain, decoupled from the
other axes) so that the 3 x 3 machinery runs, and nothing is learned on it: the
learning laws give it no shift and say so (:attr:`VehicleModel.missing_axes`).

Its pieces: :mod:`pmol.models.entry` (one entry, :class:`TransferEntry`),
:mod:`pmol.models.vehicle_table` (the ``[vehicles.NAME]`` table, missing axes) and
:mod:`pmol.models.vehicle_control` (to and from python-control). The names that moved
there are importable from here too.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from pmol.errors import InputError, ModelError
from pmol.lti import one_step_inverse, zoh
from pmol.models import vehicle_control
from pmol.models.entry import DC_GAIN_RANGE as DC_GAIN_RANGE  # re-exported
from pmol.models.entry import MAX_ORDER as MAX_ORDER  # re-exported
from pmol.models.entry import TransferEntry
from pmol.models.vehicle_table import (
    AXIS_INDEX,
    band_of,
    missing_axes_of,
    parse_entries,
    placeholder_entry,
)
from pmol.models.vehicle_table import PLACEHOLDER_RAD_S as PLACEHOLDER_RAD_S  # re-exported
from pmol.models.vehicle_table import TABLE_KEYS as TABLE_KEYS  # re-exported
from pmol.validate import AXES, sample_period

__all__ = ["AXES", "TransferEntry", "VehicleModel", "missing_axes_of"]


class VehicleModel:
    """A vehicle's closed loop from position setpoint to position, 3 x 3.

    Parameters
    ----------
    name
        The vehicle's name (used in messages).
    entries
        Continuous-time entries keyed by ``(output, input)`` axis indices;
        the three diagonal entries are required.
    dt
        Sample period (s) of the zero-order-hold discretisation.

    missing
        Axes that were not identified (see the module doc): their diagonal entry
        must be absent from ``entries`` and no coupling may involve them.

    Attributes
    ----------
    discrete : DiscreteSS
        The discretised closed loop ``P`` (3 inputs, 3 outputs, ``D = 0``).
    missing_axes : tuple of str
        The axes that were not identified (placeholder loops, never learned on).
    """

    def __init__(
        self,
        name: str,
        entries: Mapping[tuple[int, int], TransferEntry] | None,
        dt: float,
        *,
        continuous: tuple[NDArray, NDArray, NDArray, NDArray] | None = None,
        missing: tuple[str, ...] | list[str] = (),
    ) -> None:
        dt = sample_period("dt", dt)
        self.name = name
        self.dt = float(dt)
        self.entries = dict(entries or {})
        self.missing_axes = tuple(a for a in AXES if a in set(missing))
        #: the band (Hz) per axis where an identified model is trusted; empty if not identified
        self.trusted_band_hz: dict[str, tuple[float, float]] = {}
        if len(self.missing_axes) == len(AXES):
            raise InputError(f"vehicles.{name}", "at least one identified axis", "none")
        gone = {AXIS_INDEX[a] for a in self.missing_axes}
        for i, j in self.entries:
            if i in gone or j in gone:
                what = AXES[i] if i == j else f"coupling.{AXES[j]}{AXES[i]}"
                raise InputError(
                    f"vehicles.{name}.{what}",
                    "no entry on an axis listed as not identified",
                    f"an entry on axis {AXES[i] if i in gone else AXES[j]}",
                )
        if continuous is None:
            full = dict(self.entries)
            for i, ax in enumerate(AXES):
                if ax in self.missing_axes:
                    full[(i, i)] = placeholder_entry(f"vehicles.{name}.{ax}")
                elif (i, i) not in full:
                    raise InputError(f"vehicles.{name}.{ax}", "a table {num, den} (missing)")
            continuous = self._realise(full)
        elif self.missing_axes:
            raise InputError(
                f"vehicles.{name}", "missing axes only for a model given by entries", missing
            )
        self.continuous = tuple(np.asarray(m, dtype=float) for m in continuous)
        A, B, C, D = self.continuous
        if A.size and np.any(np.linalg.eigvals(A).real >= 0):
            raise ModelError(f"vehicle {name!r}: unstable continuous closed loop")
        if np.any(D != 0):
            raise ModelError(f"vehicle {name!r}: the closed loop must be strictly proper (D = 0)")
        self.discrete = zoh(A, B, C, D, self.dt, name=f"P[{name}]")

    # -- construction ------------------------------------------------------------
    @staticmethod
    def _realise(entries: Mapping[tuple[int, int], TransferEntry]):
        blocks = []
        for (i, j), e in sorted(entries.items()):
            a, b, c, d = signal.tf2ss(e.num, e.den)
            blocks.append((i, j, a, b, c))
        n = sum(a.shape[0] for *_, a, _b, _c in blocks)
        A = np.zeros((n, n))
        B = np.zeros((n, 3))
        C = np.zeros((3, n))
        k = 0
        for i, j, a, b, c in blocks:
            m = a.shape[0]
            A[k : k + m, k : k + m] = a
            B[k : k + m, j] = b[:, 0]
            C[i, k : k + m] = c[0]
            k += m
        return A, B, C, np.zeros((3, 3))

    @classmethod
    def from_table(
        cls, name: str, table: Mapping[str, Any], dt: float, *, where: str | None = None
    ) -> VehicleModel:
        """Build from a scenario's ``[vehicles.NAME]`` table (see the module doc).

        ``where`` is the field name used in error messages (default ``vehicles.NAME``).
        """
        where = where or f"vehicles.{name}"
        entries, missing, dt = parse_entries(where, table, dt)
        model = cls(name, entries, dt, missing=missing)
        model.trusted_band_hz = band_of(where, table)
        return model

    @classmethod
    def from_control(cls, name: str, system: Any, dt: float) -> VehicleModel:
        """Build from python-control systems: one SISO loop per axis, or one 3 x 3 system.

        Parameters
        ----------
        name
            The vehicle's name.
        system
            Either a mapping ``{"x": Px, "y": Py, "z": Pz}`` of continuous SISO
            ``TransferFunction`` or ``StateSpace`` objects (position setpoint of an
            axis to its position), optionally with coupling entries named
            ``"<input><output>"`` (``"zy"``: z setpoint to y position); or a
            sequence ``[Px, Py, Pz]``; or one 3-input, 3-output continuous system
            (``TransferFunction`` or ``StateSpace``, inputs and outputs ordered x, y, z).
        dt
            Sample period (s) of the zero-order-hold discretisation.

        Returns
        -------
        VehicleModel
            Continuous systems are discretised with zero-order hold at ``dt``; a
            discrete system is refused (give the continuous loop).

        Examples
        --------
        >>> import control
        >>> P = control.tf([16.0], [1.0, 2.96, 16.0])
        >>> VehicleModel.from_control("A", {"x": P, "y": P, "z": P}, 0.01)
        VehicleModel('A', states=6, dt=0.01)
        """
        return vehicle_control.from_control(cls, name, system, dt)

    def to_control(self, discrete: bool = False, form: str = "ss") -> Any:
        """The closed loop as a python-control system (3 inputs, 3 outputs, x, y, z).

        Parameters
        ----------
        discrete
            ``False`` (default): the continuous loop this model was built from;
            ``True``: its zero-order-hold discretisation at :attr:`dt` (what pmol flies).
        form
            ``"ss"`` (default) a ``StateSpace``; ``"tf"`` a ``TransferFunction``
            (its entries from the table when the model was given by entries).

        Returns
        -------
        control.StateSpace or control.TransferFunction
            Inputs ``sp_x, sp_y, sp_z`` (setpoints, m), outputs ``pos_x, pos_y, pos_z`` (m).
        """
        return vehicle_control.to_control(self, discrete, form)

    # -- analysis ----------------------------------------------------------------
    def frequency_response(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """Continuous-time frequency response at ``f_hz`` (Hz); ``(len(f), 3, 3)``."""
        A, B, C, D = self.continuous
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        out = np.empty((f.size, 3, 3), dtype=complex)
        eye = np.eye(A.shape[0])
        for k, fk in enumerate(f):
            out[k] = C @ np.linalg.solve(2j * np.pi * fk * eye - A, B) + D
        return out

    def is_integrating(self, atol: float = 1e-8) -> bool:
        """Whether the DC gain is the identity (integral action in every axis)."""
        return bool(np.allclose(self.discrete.dcgain(), np.eye(3), atol=atol, rtol=0))

    def continuous_dcgain(self) -> NDArray[np.float64]:
        """DC gain ``P(0)`` of the continuous closed loop, ``(3, 3)``."""
        A, B, C, D = self.continuous
        return D - C @ np.linalg.solve(A, B)

    def with_unit_dc_gain(self, name: str | None = None) -> VehicleModel:
        """The same dynamics with the DC gain made the identity: ``P(s) P(0)^-1``.

        A position loop with integral action has ``P(0) = I``; a model fitted to
        noisy data misses it by a little, which leaves ``T = I - P`` without its
        zero at DC (the exact law then sees an integrator that is not there).
        Scaling the inputs by ``P(0)^-1`` restores it without touching the poles.
        """
        A, B, C, D = self.continuous
        G0 = self.continuous_dcgain()
        try:
            K = np.linalg.inv(G0)
        except np.linalg.LinAlgError:
            raise ModelError(f"vehicle {self.name!r}: singular DC gain {G0.tolist()}") from None
        entries = {}
        if np.allclose(G0, np.diag(np.diag(G0)), rtol=0, atol=1e-12):
            for (i, j), e in self.entries.items():
                k = K[j, j]
                entries[(i, j)] = TransferEntry(tuple(c * k for c in e.num), e.den, e.where)
        if self.missing_axes:  # the placeholders have unit gain: only the entries change
            if not entries:
                raise ModelError(
                    f"vehicle {self.name!r}: a coupled DC gain {np.round(G0, 4).tolist()} with "
                    f"axes {list(self.missing_axes)} not identified cannot be made the identity"
                )
            out = VehicleModel(name or self.name, entries, self.dt, missing=self.missing_axes)
        else:
            out = VehicleModel(name or self.name, entries, self.dt, continuous=(A, B @ K, C, D))
        out.trusted_band_hz = dict(self.trusted_band_hz)
        return out

    def transmission_zeros(self) -> NDArray[np.complex128]:
        """Zeros of the discrete closed loop (poles of its one-sample-advance inverse)."""
        osi = one_step_inverse(self.discrete)
        if osi.system is None:
            raise ModelError(f"vehicle {self.name!r}: {osi.reason}")
        return osi.zeros

    def step_peak(self, axis: int = 0, duration: float = 10.0) -> float:
        """Peak of the discrete response of ``axis`` to a unit setpoint step on ``axis``."""
        n = int(round(duration / self.dt)) + 1
        u = np.zeros((n, 3))
        u[:, axis] = 1.0
        return float(self.discrete.run(u)[:, axis].max())

    def to_table(self) -> dict[str, Any]:
        """The ``[vehicles.NAME]`` table (only for models given by entries)."""
        if not self.entries:
            raise ModelError(f"vehicle {self.name!r} was given in state space: no entry table")
        out: dict[str, Any] = {}
        coupling = {}
        for (i, j), e in sorted(self.entries.items()):
            if i == j:
                out[AXES[i]] = e.to_table()
            else:
                coupling[f"{AXES[j]}{AXES[i]}"] = e.to_table()
        if coupling:
            out["coupling"] = coupling
        if self.missing_axes:
            out["identification"] = {"not_identified": list(self.missing_axes)}
        return out

    @property
    def learned_axes(self) -> NDArray[np.bool_]:
        """``(3,)`` mask of the axes that have a model (not :attr:`missing_axes`)."""
        return np.array([a not in self.missing_axes for a in AXES])

    def __repr__(self) -> str:
        return f"VehicleModel({self.name!r}, states={self.discrete.n_states}, dt={self.dt})"
