"""The flying window (:func:`pmol.io._window.flying_window`): synthetic flights whose
take-off, step and landing are known, and the shared Crazyflie flights."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.io import flying_window, window_between

DT = 0.01


def lag(sp: np.ndarray, tau: float = 0.25, start=None) -> np.ndarray:
    """A first-order lag per axis (time constant ``tau``): the vehicle."""
    a = DT / (tau + DT)
    out = np.empty_like(sp)
    out[0] = sp[0] if start is None else start
    for i in range(1, sp.shape[0]):
        out[i] = out[i - 1] + a * (sp[i] - out[i - 1])
    return out


def flight(ground=0.05, hover=1.0, route_s=20.0, step=True, land=True, rest=2.0):
    """Rest, climb (2 s ramp), hover (1 s), a jump to the route's start (or not), a
    circle, a landing jump and descent, rest."""
    parts = []
    n_rest = int(rest / DT)
    parts.append(np.tile([0.0, 0.0, 0.0], (n_rest, 1)))  # the setpoint on the ground: 0
    ramp = np.linspace(ground, hover, int(2.0 / DT))
    parts.append(np.column_stack([np.zeros_like(ramp), np.zeros_like(ramp), ramp]))
    parts.append(np.tile([0.0, 0.0, hover], (int(1.0 / DT), 1)))
    tt = np.arange(0, route_s, DT)
    w = 2 * np.pi / 5.0
    r = 1.0 if step else 0.0
    if step:
        circ = np.column_stack([np.cos(w * tt), np.sin(w * tt), np.full_like(tt, hover)])
    else:  # a figure through the hover point: no jump
        circ = np.column_stack([np.sin(w * tt), np.sin(2 * w * tt) / 2, np.full_like(tt, hover)])
    parts.append(circ)
    end = circ[-1]
    if land:
        parts.append(np.tile([r * 0 + 0.3, -0.3, hover], (int(1.0 / DT), 1)))  # landing jump
        down = np.linspace(hover, ground, int(2.0 / DT))
        parts.append(np.column_stack([np.full_like(down, 0.3), np.full_like(down, -0.3), down]))
        parts.append(np.tile([0.0, 0.0, 0.0], (n_rest, 1)))
    else:
        parts.append(np.tile(end, (n_rest, 1)))
    sp = np.vstack(parts)
    # the vehicle: at rest on the ground (it cannot go below it), else a lag
    pos = lag(np.maximum(sp, [-np.inf, -np.inf, ground]), start=[0.0, 0.0, ground])
    pos[:n_rest] = [0.0, 0.0, ground]
    t = DT * np.arange(sp.shape[0])
    marks = {
        "climb": rest,
        "step": rest + 3.0,
        "landing": rest + 3.0 + route_s if land else None,
    }
    return t, sp, pos, marks


def _settings():
    t, sp, pos, _ = flight()
    return flying_window(t, sp, pos).settings


SETTINGS = None


def setting(key):
    global SETTINGS
    if SETTINGS is None:
        SETTINGS = _settings()
    return SETTINGS[key]


def test_a_flight_with_take_off_step_and_landing():
    t, sp, pos, m = flight(ground=0.05)
    w = flying_window(t, sp, pos)
    assert w.ground == pytest.approx(0.05, abs=1e-9)
    assert w.takeoff_step == pytest.approx(m["step"], abs=0.06) and w.jumped == "x"
    assert w.landing_step == pytest.approx(m["landing"], abs=0.06)
    # it starts after the step, once x's error stayed within its band, and not later
    # than the bound; it ends before the landing step
    assert m["step"] < w.t_start < m["step"] + 2.0
    assert w.t_end < m["landing"]
    k = w.start
    assert np.all(
        np.abs(pos - sp)[k : k + int(setting("settle_hold_s") / DT), 0] <= w.band[0] + 1e-12
    )
    reasons = " | ".join(c.reason for c in w.cuts)
    assert "take-off and hover" in reasons and "landing" in reasons and "ground" in reasons
    assert not w.warnings
    # the cuts and the window tile the flight
    spans = sorted([(c.start, c.stop) for c in w.cuts] + [(w.start, w.stop)])
    assert spans[0][0] == 0 and spans[-1][1] == t.size
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))
    d = w.to_dict()
    assert d["ground_m"] == pytest.approx(0.05) and d["settings"]["min_height_m"] == setting(
        "min_height_m"
    )


def test_the_ground_is_measured_not_assumed():
    for ground in (0.0, 0.3, 0.6):
        t, sp, pos, m = flight(ground=ground, hover=ground + 1.0)
        sp[sp[:, 2] == 0.0, 2] = ground - 0.05  # a setpoint below the resting vehicle
        w = flying_window(t, sp, pos)
        assert w.ground == pytest.approx(ground, abs=1e-9)
        assert w.t_start > m["step"]


def test_a_route_without_a_jump_cuts_the_climb():
    t, sp, pos, m = flight(step=False)
    w = flying_window(t, sp, pos)
    assert w.jumped == "" and w.takeoff_step is None
    assert (
        m["climb"] + 2.0 < w.t_start < m["climb"] + 2.0 + setting("max_settle_s")
    )  # after the ramp
    assert any("climb" in c.reason for c in w.cuts)


def test_a_log_that_starts_in_the_air():
    t, sp, pos, m = flight()
    a = int((m["step"] - 0.5) / DT)
    w = flying_window(t[a:] - t[a], sp[a:], pos[a:])
    assert w.ground is not None  # from the rest after landing
    assert w.takeoff_step == pytest.approx(0.5, abs=0.06)
    w2 = flying_window(t[a:-500], sp[a:-500], pos[a:-500])  # no rest at either end
    assert w2.ground is None and w2.takeoff_step is not None


def test_an_end_that_is_not_a_landing_warns():
    t, sp, pos, m = flight(land=False, route_s=30.0)
    k = int((m["step"] + 20.0) / DT)
    pos[k:, 2] = np.maximum(pos[k, 2] - 1.0 * (t[k:] - t[k]), 0.05)  # it falls
    w = flying_window(t, sp, pos)
    assert w.t_end == pytest.approx(t[k], abs=0.6)
    assert any("crash" in x for x in w.warnings)


def test_a_step_that_never_settles_is_bounded_and_warned():
    t, sp, pos, m = flight(route_s=60.0)  # its band comes from the middle of the flight
    k = int(m["step"] / DT)
    pos[k : k + int((setting("max_settle_s") + 2) / DT), 0] = (
        5.0  # far off for longer than the bound
    )
    w = flying_window(t, sp, pos)
    assert w.t_start == pytest.approx(m["step"] + setting("max_settle_s"), abs=0.1)
    assert any("did not settle" in x for x in w.warnings)


def test_overrides_and_bad_input():
    t, sp, pos, _ = flight()
    w = window_between(t, 5.0, 9.0)
    assert w.source == "given" and w.t_start == pytest.approx(5.0) and w.t_end == pytest.approx(9.0)
    assert [c.reason for c in w.cuts] == ["before --window", "after --window"]
    assert window_between(t, None, 3.0).start == 0
    with pytest.raises(InputError, match="T0 < T1"):
        window_between(t, 9.0, 5.0)
    with pytest.raises(InputError, match="at least 2 samples"):
        window_between(t, 1e4, 2e4)
    with pytest.raises(InputError, match="setpoint above"):
        flying_window(t, np.zeros_like(sp), pos * 0 + 0.05)
    with pytest.raises(InputError, match="shape"):
        flying_window(t, sp[:, :2], pos)


def _shared(path):
    a = np.genfromtxt(path, delimiter=",", names=True)
    t = a["t"] - a["t"][0]
    g = np.arange(0.0, t[-1], 0.01)
    sp = np.column_stack([np.interp(g, t, a[f"sp_ctrltarget_{k}"]) for k in "xyz"])
    po = np.column_stack([np.interp(g, t, a[f"p{k}"]) for k in "xyz"])
    return g, sp, po


def test_the_shared_crazyflie_flights(shared_data):
    files = sorted((shared_data / "crazyflie").glob("B*.csv"))
    assert files
    for f in files:
        t, sp, po = _shared(f)
        w = flying_window(t, sp, po)
        assert 0.04 < w.ground < 0.08, f.name
        climb = t[np.argmax(sp[:, 2] > w.ground + setting("min_height_m"))]
        # after take-off: the setpoint has reached its flying height, the vehicle too
        assert w.t_start > climb + 1.0, f.name
        assert np.abs(po[w.start, 2] - sp[w.start, 2]) < 0.25, f.name
        assert w.duration > 25.0, f.name
        if f.stem == "B2_circle_medium_rep3":  # the estimator diverges at ~32 s
            assert w.t_end < 33.0 and any("landing" in x for x in w.warnings), w.warnings
            assert any("crash" in x for x in w.warnings), w.warnings
        else:
            assert not w.warnings, (f.name, w.warnings)
