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

Here too: the ``[vehicles.NAME]`` table read into entries (:func:`parse_entries`; one
entry is a :class:`~pmol.models.TransferEntry`), and the loop to and from python-control
systems (:meth:`VehicleModel.from_control`, :meth:`VehicleModel.to_control`; python-control
is imported only when they run).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from pmol.errors import InputError, ModelError
from pmol.lti import one_step_inverse, zoh
from pmol.models._entry import TransferEntry, check_entry
from pmol.validate import AXES, only_keys, sample_period

#: axis name -> index (x 0, y 1, z 2)
AXIS_INDEX = {a: i for i, a in enumerate(AXES)}
#: the keys of a ``[vehicles.NAME]`` table (``identification``: metadata written by
#: ``pmol identify``; ``identify``: see the scenario format)
TABLE_KEYS = ("x", "y", "z", "coupling", "identification", "identify", "description")
#: bandwidth (rad/s) of the placeholder loop of a missing axis: any stable, minimum-phase,
#: decoupled loop works, since its axis is never learned on
PLACEHOLDER_RAD_S = 10.0


def placeholder_entry(where: str) -> TransferEntry:
    """The loop of a missing axis: a unit-gain first-order lag at :data:`PLACEHOLDER_RAD_S`."""
    return TransferEntry((PLACEHOLDER_RAD_S,), (1.0, PLACEHOLDER_RAD_S), where)


def band_of(where: str, table: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    """The trusted band (Hz) per axis of an identified model: ``identification.AXIS.band_hz``.

    ``pmol identify`` writes it per axis; ``identification.band_hz = {axis = [lo, hi]}``
    is read too.
    """
    ident = table.get("identification", {})
    if not isinstance(ident, Mapping):
        return {}
    found: dict[str, tuple[str, Any]] = {}
    flat = ident.get("band_hz", {})
    if isinstance(flat, Mapping):
        found.update({ax: (f"identification.band_hz.{ax}", v) for ax, v in flat.items()})
    for ax in AXES:
        sub = ident.get(ax)
        if isinstance(sub, Mapping) and "band_hz" in sub:
            found[ax] = (f"identification.{ax}.band_hz", sub["band_hz"])
    out = {}
    for ax, (field, v) in found.items():
        ok = (
            ax in AXES
            and isinstance(v, (list, tuple))
            and len(v) == 2
            and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in v)
            and 0 <= v[0] < v[1]
        )
        if not ok:
            raise InputError(f"{where}.{field}", "[low, high] in Hz, 0 <= low < high", v)
        out[ax] = (float(v[0]), float(v[1]))
    return out


def missing_axes_of(where: str, table: Mapping[str, Any]) -> tuple[str, ...]:
    """Axes a model table declares as not identified (``identification.not_identified``).

    ``not_identified`` may be a list of axis names or a table ``axis = "reason"``.
    """
    ident = table.get("identification", {})
    if not isinstance(ident, Mapping) or "not_identified" not in ident:
        return ()
    value = ident["not_identified"]
    names = list(value) if isinstance(value, (list, tuple, Mapping)) else None
    if names is None or any(n not in AXES for n in names) or len(set(names)) != len(names):
        raise InputError(
            f"{where}.identification.not_identified",
            'a list of distinct axis names among "x", "y", "z" (or a table axis = "reason")',
            value,
        )
    return tuple(a for a in AXES if a in names)


def parse_entries(
    where: str, table: Mapping[str, Any], dt: float
) -> tuple[dict[tuple[int, int], TransferEntry], tuple[str, ...], float]:
    """Read and check a ``[vehicles.NAME]`` table.

    Parameters
    ----------
    where
        The table's field name in error messages, e.g. ``"vehicles.A"``.
    table
        The table (see the module doc).
    dt
        Sample period (s) at which every entry's zero-order-hold model is checked.

    Returns
    -------
    entries : dict
        Entries keyed by ``(output, input)`` axis indices.
    missing : tuple of str
        The axes listed as not identified.
    dt : float
        The checked sample period (s).
    """
    if not isinstance(table, Mapping):
        raise InputError(where, "a table with x, y, z entries", table)
    dt = sample_period("dt", dt)
    only_keys(where, table, TABLE_KEYS)
    if not isinstance(table.get("description", ""), str):
        raise InputError(f"{where}.description", "a string", table["description"])
    if not isinstance(table.get("identification", {}), Mapping):
        raise InputError(f"{where}.identification", "a table", table["identification"])
    entries: dict[tuple[int, int], TransferEntry] = {}
    missing = missing_axes_of(where, table)
    for i, ax in enumerate(AXES):
        if ax in missing:
            if ax in table:
                raise InputError(
                    f"{where}.{ax}",
                    "no entry for an axis listed in identification.not_identified",
                    table[ax],
                )
            continue
        if ax not in table:
            raise InputError(
                f"{where}.{ax}",
                "a table {num = [...], den = [...]} (missing)",
                hint="or list the axis in identification.not_identified",
            )
        entries[(i, i)] = TransferEntry.parse(f"{where}.{ax}", table[ax])
    coupling = table.get("coupling", {})
    if not isinstance(coupling, Mapping):
        raise InputError(f"{where}.coupling", "a table of entries like zy = {num, den}", coupling)
    for key, val in coupling.items():
        if len(key) != 2 or key[0] not in AXES or key[1] not in AXES or key[0] == key[1]:
            raise InputError(
                f"{where}.coupling.{key}",
                "a name '<input><output>' of two different axes, e.g. 'zy'",
                key,
            )
        j, i = AXIS_INDEX[key[0]], AXIS_INDEX[key[1]]
        entries[(i, j)] = TransferEntry.parse(f"{where}.coupling.{key}", val)
    for (i, j), e in entries.items():
        check_entry(e, dt, diagonal=i == j)
    return entries, missing, dt


def _check_continuous(name: str, sys: Any) -> None:
    """Refuse a discrete-time system: pmol discretises the continuous loop itself."""
    if sys.dt not in (0, None) and sys.dt is not True:
        raise ModelError(
            f"vehicle {name!r}: give the continuous-time closed loop (found a discrete "
            f"system with dt = {sys.dt}); pmol discretises it at the scenario's dt"
        )


def _siso_entry(where: str, sys: Any, control: Any) -> dict[str, list[float]]:
    """The ``{num, den}`` table of one continuous SISO python-control system."""
    if not isinstance(sys, (control.TransferFunction, control.StateSpace)):
        raise InputError(where, "a python-control TransferFunction or StateSpace", sys)
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(where, "a SISO system", (sys.noutputs, sys.ninputs))
    if sys.dt not in (0, None) and sys.dt is not True:
        raise ModelError(
            f"{where}: give the continuous-time closed loop (found a discrete system "
            f"with dt = {sys.dt}); pmol discretises it at the scenario's dt"
        )
    tf = control.tf(sys)
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
    # a state-space realisation leaves rounding residue (1e-15 s + 16): drop it
    num = np.where(np.abs(num) < 1e-12 * np.abs(num).max(), 0.0, num)
    return {"num": np.trim_zeros(num, "f").tolist(), "den": den.tolist()}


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
        """Build from python-control systems: one SISO loop for every axis, one per axis,
        or one 3 x 3 system.

        Parameters
        ----------
        name
            The vehicle's name.
        system
            One continuous SISO system (``TransferFunction`` or ``StateSpace``): the
            loop of every axis, x, y and z alike; or a mapping
            ``{"x": Px, "y": Py, "z": Pz}`` of continuous SISO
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
        >>> VehicleModel.from_control("A", P, 0.01)      # every axis
        VehicleModel('A', states=6, dt=0.01)
        >>> VehicleModel.from_control("A", {"x": P, "y": P, "z": P}, 0.01)
        VehicleModel('A', states=6, dt=0.01)
        """
        import control

        if isinstance(system, Mapping) or (
            isinstance(system, (list, tuple)) and not isinstance(system, str)
        ):
            items = (
                dict(system)
                if isinstance(system, Mapping)
                else dict(zip(AXES, system, strict=False))
            )
            if not isinstance(system, Mapping) and len(system) != 3:
                raise InputError(
                    f"vehicles.{name}", "three SISO systems [x, y, z]", f"{len(system)} systems"
                )
            table: dict[str, Any] = {}
            coupling: dict[str, Any] = {}
            for key, sys in items.items():
                where = f"vehicles.{name}.{key}"
                entry = _siso_entry(where, sys, control)
                if key in AXES:
                    table[key] = entry
                elif isinstance(key, str) and len(key) == 2:
                    coupling[key] = entry
                else:
                    raise InputError(where, "an axis x, y, z or a coupling name like 'zy'", key)
            if coupling:
                table["coupling"] = coupling
            return cls.from_table(name, table, dt)
        sys = system
        if getattr(sys, "ninputs", None) == 1 and getattr(sys, "noutputs", None) == 1:
            return cls.from_control(name, {ax: sys for ax in AXES}, dt)  # the loop of every axis
        if getattr(sys, "ninputs", None) != 3 or getattr(sys, "noutputs", None) != 3:
            raise InputError(
                f"vehicles.{name}",
                "a 3-input, 3-output python-control system, or one SISO system per axis",
                (getattr(sys, "noutputs", None), getattr(sys, "ninputs", None)),
            )
        _check_continuous(name, sys)
        if isinstance(sys, control.TransferFunction):
            entries = {}
            for i in range(3):
                for j in range(3):
                    num = np.asarray(sys.num[i][j], dtype=float)
                    if not np.any(num):
                        continue
                    axis = AXES[i] if i == j else f"coupling.{AXES[j]}{AXES[i]}"
                    entries[(i, j)] = TransferEntry.parse(
                        f"vehicles.{name}.{axis}", {"num": num.tolist(), "den": list(sys.den[i][j])}
                    )
                    check_entry(entries[(i, j)], dt, diagonal=i == j)
            return cls(name, entries, dt)
        ss = control.ss(sys)
        return cls(name, None, dt, continuous=(ss.A, ss.B, ss.C, ss.D))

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
        import control

        if form not in ("ss", "tf"):
            raise InputError("form", "'ss' or 'tf'", form)
        names = dict(inputs=[f"sp_{a}" for a in AXES], outputs=[f"pos_{a}" for a in AXES])
        if discrete:
            d = self.discrete
            sys = control.ss(d.A, d.B, d.C, d.D, self.dt, **names)
        elif form == "tf" and self.entries:
            num = [[[0.0] for _ in AXES] for _ in AXES]
            den = [[[1.0] for _ in AXES] for _ in AXES]
            for (i, j), e in self.entries.items():
                num[i][j], den[i][j] = list(e.num), list(e.den)
            return control.tf(num, den, **names)
        else:
            sys = control.ss(*self.continuous, **names)
        return control.tf(sys) if form == "tf" else sys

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
