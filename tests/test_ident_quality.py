"""The checks an engineer makes on a model (pmol.identification), on the numbers of
the models issue 7 found accepted without a warning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pmol.identification import (
    damping,
    excited_band,
    fast_poles,
    natural_frequency_hz,
    peak_gain_db,
    resonance,
    unsupported_poles,
)


def pair(wn, zeta):
    return wn * (-zeta + 1j * math.sqrt(1 - zeta**2)), wn * (-zeta - 1j * math.sqrt(1 - zeta**2))


def test_damping_and_natural_frequency():
    p = np.array([*pair(4.0, 0.37), -12.0])
    assert damping(p) == pytest.approx([0.37, 0.37, 1.0])
    assert natural_frequency_hz(p) == pytest.approx(np.array([4, 4, 12]) / (2 * np.pi))


def test_peak_gain_of_a_second_order_loop_is_the_textbook_value():
    wn, zeta = 5.0, 0.16
    peak_db, f = peak_gain_db([wn**2], [1.0, 2 * zeta * wn, wn**2], 50.0)
    Mr = 1.0 / (2 * zeta * math.sqrt(1 - zeta**2))
    assert peak_db == pytest.approx(20 * math.log10(Mr), abs=0.01)
    assert f == pytest.approx(wn * math.sqrt(1 - 2 * zeta**2) / (2 * math.pi), rel=1e-3)


@pytest.mark.parametrize("zeta", [0.095, 0.16])
def test_issue_z_resonance_is_a_resonance(zeta):
    """Accepted before: damping 0.095-0.16 (+13-17 dB)."""
    wn = 6.0
    p = np.array(pair(wn, zeta))
    why = resonance(p, [wn**2], np.real(np.poly(p)), 5.0)
    assert why is not None and "damping" in why


def test_a_peak_above_6_db_with_fine_damping_is_named():
    # damping 0.3 but a lead zero: |P| peaks at +9 dB
    num, den = [10.0, 60.0], [1.0, 4.0, 60.0]
    p = np.roots(den)
    assert damping(p).min() > 0.2
    why = resonance(p, num, den, 5.0)
    assert why is not None and "gain peak" in why
    assert resonance(p, None, None, 5.0) is None  # damping alone is fine


def test_undamped_pair_far_above_the_excited_band_is_unsupported():
    """Accepted before: a nearly undamped pair at 15 rad/s from a setpoint moving below 0.3 Hz."""
    p = np.array([*pair(15.0, 0.02), -1.0])
    why = unsupported_poles(p, (0.02, 0.3), (0.02, 0.2))
    assert why is not None and "2.39 Hz" in why
    # the same pair is supported when the setpoint excites up to 1 Hz
    assert unsupported_poles(p, (0.02, 1.0), (0.02, 0.2)) is None
    # a fast real pole above the band is a fast loop, noted but not refused
    fast = np.array([*pair(1.0, 0.7), -30.0])
    assert unsupported_poles(fast, (0.02, 0.3), (0.02, 0.2)) is None
    assert "fast" in fast_poles(fast, (0.02, 0.3))
    # no trusted band: nothing is supported
    assert "no trusted band" in unsupported_poles(fast, (0.02, 0.3), (math.nan, math.nan))


def test_excited_band_of_a_step_and_of_a_slow_sine():
    dt = 0.1
    t = np.arange(600) * dt
    step = (t > 20).astype(float)
    lo, hi = excited_band([step], dt)
    assert hi > 4.0  # a step excites every frequency up to Nyquist (5 Hz)
    sine = np.sin(2 * np.pi * 0.1 * t)
    lo, hi = excited_band([sine], dt)
    assert 0.05 < hi < 0.3
