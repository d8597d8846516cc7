"""Which samples identify which axis (pmol.identification), on constructed flights."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.identification import LEAD_S, TAIL_S, ground_contact, pick_segments, runs

DT = 0.1


def flight():
    """60 s: 5 s on the ground (setpoint 0.6 m above), lift-off, x steps at 20 s and 35 s,
    landing from 45 s with the setpoint going 1 m below the ground, 8 s on the ground."""
    t = np.arange(600) * DT
    sp = np.zeros((t.size, 3))
    pos = np.zeros((t.size, 3))
    sp[:, 2] = 0.6
    lift = t >= 5.0
    pos[lift, 2] = 0.6 * (1 - np.exp(-(t[lift] - 5.0) / 0.8))
    sp[t >= 20.0, 0] = 1.0
    sp[t >= 35.0, 0] = 0.0
    tau = 0.7
    for k in range(1, t.size):  # first-order x loop
        pos[k, 0] = pos[k - 1, 0] + DT / tau * (sp[k - 1, 0] - pos[k - 1, 0])
    land = t >= 45.0
    sp[land, 2] = np.maximum(0.6 - 0.4 * (t[land] - 45.0), -1.0)
    pos[land, 2] = np.maximum(sp[land, 2] + 0.05, 0.0)  # follows, then sits on the ground
    return t, sp, pos


def test_ground_contact_covers_the_ground_and_not_the_flight():
    t, sp, pos = flight()
    g = ground_contact(sp[:, 2], pos[:, 2], DT)
    spans = [(t[a], t[b - 1]) for a, b in runs(g)]
    assert len(spans) == 2
    (a0, a1), (b0, b1) = spans
    assert a0 == 0.0 and 5.0 <= a1 < 9.0  # on the ground, then lift-off while the error decays
    assert 45.0 < b0 < 47.5 and b1 == t[-1]  # touch-down until the end
    assert not g[(t > 10) & (t < 44)].any()


def test_segments_exclude_ground_and_trim_to_the_excitation():
    t, sp, pos = flight()
    segs = pick_segments(sp, pos, DT)
    ((a, b),) = segs["x"].segments
    assert t[a] == pytest.approx(20.0 - LEAD_S)
    assert t[b - 1] == pytest.approx(min(35.0 + TAIL_S, 45.0), abs=1.6)
    assert segs["x"].excitation == pytest.approx(1.0)
    assert segs["x"].dropped["ground contact"] > 0 and segs["x"].dropped["quiet"] > 0
    # z: its setpoint moves only in the 1.5 s of descent before touch-down
    assert segs["z"].segments == () and segs["z"].reason.startswith("too short")
    assert segs["y"].reason.startswith("no excitation")


def test_only_ground_contact_is_named():
    t, sp, pos = flight()
    pos[:, 2] = 0.0  # never lifts off while its setpoint goes from 0.6 m to 1 m below
    sp[:, 2] = np.linspace(0.6, -1.0, t.size)
    segs = pick_segments(sp, pos, DT, axes="z")
    assert segs["z"].reason.startswith("only ground contact")
    # in the air long enough but still: no excitation, and the ground motion is named
    t, sp, pos = flight()
    sp[:, 0] = 0.0
    sp[t > 50, 0] = 0.5  # x moves only once the vehicle is on the ground
    pos[:, 0] = 0.0
    x = pick_segments(sp, pos, DT, axes="x")["x"]
    assert x.reason.startswith("no excitation") and "only during ground contact" in x.reason


def test_a_mode_mask_and_nan_split_the_runs():
    t, sp, pos = flight()
    ctrl = np.ones((t.size, 3), bool)
    ctrl[(t > 30) & (t < 31)] = False  # e.g. a switch to velocity control
    sp[(t > 25) & (t < 25.5), 0] = np.nan
    segs = pick_segments(sp, pos, DT, controlled=ctrl)
    pieces = [(t[a], t[b - 1]) for a, b in segs["x"].segments]
    assert len(pieces) == 2  # 18-25 s and 31-45 s; 25.5-30 s is too short and quiet
    assert pieces[0][1] <= 25.0 and pieces[1][0] >= 31.0
    assert segs["x"].dropped["non-finite"] == 4
    assert segs["x"].dropped["not position-controlled"] == 9


def test_not_controlled_anywhere_is_named():
    t, sp, pos = flight()
    segs = pick_segments(sp, pos, DT, controlled=np.zeros((t.size, 3), bool))
    assert segs["x"].reason.startswith("not position-controlled")


def test_excited_but_short_run_is_too_short():
    t, sp, pos = flight()
    ctrl = np.zeros((t.size, 3), bool)
    ctrl[(t >= 19.0) & (t < 21.0)] = True
    segs = pick_segments(sp, pos, DT, controlled=ctrl)
    assert segs["x"].reason.startswith("too short")
