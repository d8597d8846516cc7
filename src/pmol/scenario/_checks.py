"""Checks of learning settings shared by the scenario file and the command line.

* :func:`lowpass_cutoff`: a robust low-pass cutoff that the route can carry.
* :func:`ilc_gains`: ``[iterations] gains`` against the chosen law.
* :func:`check_run_size`: the memory a run plans to use, refused up front.

The per-sample byte counts below are planning figures, about three times what
``tracemalloc`` measured on the example scenario at 2,500 and 12,500 samples
(peak growth per sample: 120 B per flight, 2.2 KiB with the limits QP, 450 B
per ILC trial, 650 B per sample of an identification flight).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pmol.errors import InputError
from pmol.ilc import GAIN_CHECKS
from pmol.lti import ZeroPhaseFIR
from pmol.models import TransferEntry, VehicleModel
from pmol.scenario._choices import ILC_GAINS, ILC_OPTIONS
from pmol.validate import (
    check_memory,
    memory_budget,
    only_keys,
    positive,
    sample_count,
    table,
)

#: planned bytes per sample and flight (route, positions, errors, shifts, filters)
FLIGHT_BYTES = 1024
#: planned bytes per sample of the speed/acceleration limits QP
QP_BYTES = 8192
#: planned bytes per sample and ILC trial
TRIAL_BYTES = 1536
#: planned bytes per sample of an identification flight (excitation and fit)
IDENTIFY_BYTES = 2048


def lowpass_cutoff(where: str, value: Any, dt: float, samples: int) -> float:
    """A cutoff (Hz) below Nyquist whose zero-phase filter fits in the route.

    The low pass spans 2.25 periods of its cutoff on each side
    (:meth:`~pmol.lti.ZeroPhaseFIR.lowpass_half`); a filter longer than
    the whole route is refused, which also bounds its size.
    """
    f = positive(where, value, unit="Hz")
    nyq = 0.5 / dt
    if f >= nyq:
        raise InputError(where, f"a cutoff below the Nyquist frequency {nyq:g} Hz", value)
    if ZeroPhaseFIR.lowpass_half(f, dt) >= samples:
        lowest = 2.25 / ((samples - 1) * dt)
        raise InputError(
            where,
            f"a cutoff of at least {lowest:.3g} Hz (its filter spans 2.25 periods each side, "
            f"at most the route's {samples} samples)",
            value,
        )
    return f


def ilc_gains(where: str, law: str, gains: Any, dt: float, samples: int) -> dict[str, Any]:
    """``gains`` checked against ``law``: only its own gains (and ``q_hz``), each valid."""
    gains = table(where, gains)
    only_keys(where, gains, [*ILC_GAINS[law], *ILC_OPTIONS])
    out: dict[str, Any] = {}
    for key, value in gains.items():
        w = f"{where}.{key}"
        if key == "q_hz":
            out[key] = lowpass_cutoff(w, value, dt, samples)
        else:
            GAIN_CHECKS[key](w, value)
            out[key] = value
    return out


def input_loop(where: str, value: Any, dt: float, name: str) -> VehicleModel:
    """``{x = {num, den}, y = ..., z = ...}``: a plant-input-to-position loop ``Gu``.

    Continuous, per axis, strictly proper and stable like a vehicle's entry; its DC
    gain is not checked (an integrating controller makes it 0).
    """
    tab = table(where, value)
    only_keys(where, tab, ("x", "y", "z"))
    entries = {}
    for i, ax in enumerate("xyz"):
        if ax not in tab:
            raise InputError(f"{where}.{ax}", "a table {num = [...], den = [...]} (missing)")
        entries[(i, i)] = TransferEntry.parse(f"{where}.{ax}", tab[ax])
    return VehicleModel(name, entries, dt)


def check_run_size(
    dt: float,
    duration: float,
    *,
    where_duration: str,
    flights: int,
    qp: bool = False,
    trials: int = 0,
    identify: Mapping[str, float] | None = None,
) -> None:
    """Refuse a run whose planned memory exceeds the budget, naming the field that drives it.

    ``duration`` is the route's (s; ``where_duration`` the field that makes it
    long), ``flights`` the flights of the route (sources, target with and
    without learning), ``identify`` the duration (s) of each identification
    flight by vehicle name.
    """
    samples = duration / dt + 1.0
    per_sample = flights * FLIGHT_BYTES + (QP_BYTES if qp else 0)
    trial = samples * trials * TRIAL_BYTES
    ident = {k: (d / dt + 1.0) * IDENTIFY_BYTES for k, d in (identify or {}).items()}
    total = samples * per_sample + trial + sum(ident.values())
    if total <= memory_budget():
        return
    if ident and max(ident.values()) > total / 2:
        name = max(ident, key=ident.__getitem__)
        sample_count(
            identify[name],
            dt,
            total / (identify[name] / dt + 1.0),
            where_duration=f"vehicles.{name}.identification.duration",
        )
    if trial > total / 2:
        check_memory(
            "iterations.trials", total, trials, what=f"{trials} trials of {samples:.3g} samples"
        )
    sample_count(duration, dt, total / samples, where_duration=where_duration)
