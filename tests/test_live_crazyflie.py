"""The Crazyflie bridge (cflib) against a CRTP peer on cflib's UDP driver, on 127.0.0.1
(:class:`pmol.live.CrazyflieSim`: it answers the connection, the log TOC and
log blocks, and flies the commanders as the firmware does, watchdog included)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.live import (
    WDT_SHUTDOWN,
    WDT_STABILIZE,
    CrazyflieError,
    CrazyflieGuard,
    CrazyflieIO,
    CrazyflieOptions,
    CrazyflieSim,
    CrazyflieStopped,
    fly_crazyflie,
    log_period_ms,
)
from pmol.models import VehicleModel
from pmol.sim import LinearStepper

pytest.importorskip("cflib")
pytest.importorskip("msgpack")
pytestmark = pytest.mark.live

DT = 0.02
E = {"num": [36.0], "den": [1.0, 7.2, 36.0]}
MODEL = VehicleModel.from_table("B", {"x": E, "y": E, "z": E}, DT)
START = np.array([0.0, 0.0, 1.0])


def peer(**kw) -> CrazyflieSim:
    return CrazyflieSim(LinearStepper(MODEL), kw.pop("start", START), DT, **kw)


def scenario():
    from pmol.scenario import parse_scenario

    tab = {"x": E, "y": E, "z": E}
    return parse_scenario(
        {
            "dt": DT,
            "reference": {
                "waypoints": [[0, 0, 1], [0.6, 0.2, 1.1]],
                "segment_time": 1.2,
                "final_hold": 0.3,
            },
            "vehicles": {"A": tab, "B": tab},
            "target": {"vehicle": "B"},
            "sources": [{"vehicle": "A", "lead": 1, "weight": 1.0}],
            "limits": {"max_shift": 0.3, "max_speed": 1.0, "max_accel": 4.0},
        }
    )


class Loopback:
    """A link with a learner at the other end: each sample ``i`` of the target brings the
    learner's shift for ``i + 1`` (signed with the learner's key); sample 0's shift is in
    before the flight."""

    def __init__(self, sc, keys, shift, until=None):
        from pmol.live import LEARNER, Sender, vehicle_route

        self.ref = vehicle_route(sc, "target")[0]
        self.keys = keys
        self.learner = Sender("pmol", LEARNER, keys)
        self.shift = np.asarray(shift, dtype=float)
        self.until = until  # the learner falls silent after this sample
        self.packets = []
        self.callbacks = {}
        self.lock = threading.Lock()

    def _send_shift(self, i):
        if i >= self.ref.shape[0] or (self.until is not None and i > self.until):
            return
        p = self.learner.shift("target", i, 0.0, self.shift, self.ref[i] + self.shift)
        cb = self.callbacks.get(p.key)
        if cb is not None:
            cb(p.key, p.payload, p.attachment)

    def subscribe(self, key, callback):
        self.callbacks[key] = callback
        if key.endswith("/shift"):
            self._send_shift(0)

    def declare(self, keys):
        pass

    def matched(self, key):
        return True

    def publish(self, p):
        with self.lock:
            self.packets.append(p)
        if p.kind == "sample" and not p.resent:
            self._send_shift(p.i + 1)

    def samples(self):
        from pmol.live import decode

        return [
            decode("sample", p.payload, "pmol", "target")
            for p in self.packets
            if p.kind == "sample"
        ]


def wait_for(cond, timeout=1.0):
    """The peer gets the packets a moment after they are sent."""
    t_end = time.monotonic() + timeout
    while not cond() and time.monotonic() < t_end:
        time.sleep(0.01)
    assert cond()


def keys_for(sc):
    from pmol.live import development_keys, live_names

    return development_keys("pmol", live_names(sc))


#: Seconds from the call to the flight's sample 0: the bridge connects and starts in them
#: (0.6 s was not always enough on a loaded 2-core machine: the first samples were then
#: flown back to back, before their shifts were in).
LEAD_IN = 1.5


def fly(cf, sc, link, **kw):
    return fly_crazyflie(
        cf.uri,
        sc,
        "target",
        keys_for(sc),
        link,
        epoch=time.time() + LEAD_IN,
        run={"linger": 0.2, "timeout": 20},
        **kw,
    )


def test_log_period_and_options_are_checked():
    assert log_period_ms(0.02) == 20 and log_period_ms(0.025) == 20
    assert log_period_ms(0.001) == 10 and log_period_ms(100.0) == 2550
    with pytest.raises(InputError, match="commander"):
        CrazyflieOptions(commander="mid")
    with pytest.raises(InputError, match="resend"):
        CrazyflieOptions(resend=WDT_STABILIZE)  # not within the level-out timeout
    with pytest.raises(InputError, match="guard.box"):
        CrazyflieGuard(box=((0, 0, 0), (1, 1, -1)))
    with pytest.raises(InputError, match="guard.max_error"):
        CrazyflieGuard(max_error=0)


@pytest.mark.parametrize("commander", ["low", "high"])
def test_a_loopback_flight_samples_out_shifts_in(commander):
    sc = scenario()
    shift = np.array([0.05, -0.03, 0.02])
    with peer() as cf:
        link = Loopback(sc, keys_for(sc), shift)
        st = fly(cf, sc, link, options=CrazyflieOptions(commander=commander, approach_speed=1.0))
        n = link.ref.shape[0]
        # samples out: every sample, signed by the target, the positions the peer flew
        samples = link.samples()
        signed = [p for p in link.packets if p.kind == "sample"]
        assert all(p.attachment == link.keys.tag("target", p.payload) for p in signed)
        assert st["flown"] == n and len(samples) == n and st["crazyflie"]["emergency_stop"] is None
        assert [s.i for s in samples] == list(range(n))
        # shifts in: every one applied (the governor ramps to the constant shift); on a
        # loaded machine one or two may come after their sample flew: then counted, and
        # flown as the fallback (held), never more
        late = st["flown_without_shift"]
        assert st["shifts_applied"] + late == n and late <= 2
        flown_shift = np.array([s.shift for s in samples])
        np.testing.assert_allclose(flown_shift[-1], shift, atol=1e-9)
        assert np.all(np.abs(flown_shift) <= np.abs(shift) + 1e-9)
        # the setpoints the peer received are route + shift (float32 on the wire)
        kind = "position" if commander == "low" else "go_to"
        got = np.array([v[:3] for _, k, v in cf.log.setpoints if k == kind])
        want = np.array(link.ref) + flown_shift
        miss = np.abs(want[:, None, :] - got[None, :, :]).max(axis=2).min(axis=1)
        assert miss.max() < 1e-6
        if commander == "low":
            yaw = {v[3] for _, k, v in cf.log.setpoints if k == "position"}
            assert yaw == {0.0}  # degrees (TYPE_POSITION)
        # the positions published are the peer's estimate (float32), at most a log period old
        pos = np.array([s.pos for s in samples])
        flown = np.array([p for _, p in cf.log.positions])
        gap = np.abs(pos[:, None, :] - flown[None, :, :]).max(axis=2).min(axis=1)
        assert gap.max() < 1e-6

        # the setpoint stream never aged past the commander's level-out timeout, unless the
        # machine stalled the whole process: the peer then saw no setpoint for longer than
        # the timeout and its own ticks stopped too (a bridge that stops sending while the
        # peer ticks on fails)
        def gap(times):
            return float(np.diff(times).max()) if len(times) > 1 else 0.0

        sp_gap = gap([t for t, k, _ in cf.log.setpoints if k == "position"])
        tick_gap = gap([t for t, _ in cf.log.positions])
        if "level-out" in [s for _, s, _ in cf.log.states]:
            assert commander == "low" and sp_gap > WDT_STABILIZE and tick_gap > 0.1
        # after the flight: handed back to the high-level commander, landed, not dropped
        assert cf.state == "landed", cf.log.states
        assert not [r for _, r in cf.log.stops if r != "zero thrust"]
        if commander == "low":
            kinds = [k for _, k, _ in cf.log.setpoints]
            last_pos = max(i for i, k in enumerate(kinds) if k == "position")
            assert kinds[last_pos + 1 : last_pos + 3] == ["go_to", "notify_stop"]


def test_a_silent_learner_decays_the_shift_and_the_stream_goes_on():
    sc = scenario()
    shift = np.array([0.05, -0.03, 0.02])
    with peer() as cf:
        link = Loopback(sc, keys_for(sc), shift, until=40)
        st = fly(cf, sc, link, options=CrazyflieOptions(approach_speed=1.0))
        n = link.ref.shape[0]
        assert st["flown"] == n and st["crazyflie"]["emergency_stop"] is None
        assert st["flown_without_shift"] == n - 41
        flown = np.array([s.shift for s in link.samples()])
        np.testing.assert_allclose(flown[40], shift, atol=1e-9)  # in force while it comes
        assert np.abs(flown[-1]).max() < np.abs(shift).max() / 2  # then it decays
        # the setpoints kept coming at the sample rate: no level-out, and every sample
        # reached the Crazyflie as route + the shift flown
        assert "level-out" not in [s for _, s, _ in cf.log.states]
        got = np.array([v[:3] for _, k, v in cf.log.setpoints if k == "position"])
        want = np.array(link.ref) + flown
        miss = np.abs(want[:, None, :] - got[None, :, :]).max(axis=2).min(axis=1)
        assert miss.max() < 1e-6


def _stop_mid_flight(fault, **options):
    sc = scenario()
    with peer() as cf:
        link = Loopback(sc, keys_for(sc), [0.0, 0.0, 0.0])
        timer = threading.Timer(LEAD_IN + 0.6, fault, args=(cf,))
        timer.start()
        try:
            st = fly(cf, sc, link, options=CrazyflieOptions(**options))
        finally:
            timer.cancel()
        time.sleep(0.3)  # the last packets reach the peer
        return st, cf, link


def test_a_lost_downlink_is_an_emergency_stop():
    st, cf, link = _stop_mid_flight(CrazyflieSim.silence)
    reason = st["crazyflie"]["emergency_stop"]
    assert reason is not None and reason.startswith("link lost"), reason
    assert 0 < st["flown"] < link.ref.shape[0]
    wait_for(lambda: cf.state == "locked")  # the uplink works: the emergency stop arrived
    kinds = [r for _, r in cf.log.stops]
    assert "stop setpoint" in kinds and "emergency stop" in kinds
    t_silent = LEAD_IN + 0.6
    t_stop = min(t for t, r in cf.log.stops if r == "emergency stop")
    # within link_timeout (0.5 s) of the last position, plus a tick
    assert t_stop - t_silent < CrazyflieGuard().link_timeout + 0.3


def test_a_peer_that_is_gone_is_a_lost_link():
    st, cf, link = _stop_mid_flight(CrazyflieSim.stop)
    reason = st["crazyflie"]["emergency_stop"]
    assert reason is not None and reason.startswith("link lost"), reason
    assert 0 < st["flown"] < link.ref.shape[0]


def test_a_diverging_estimate_is_a_guard_violation():
    st, cf, link = _stop_mid_flight(
        lambda c: c.diverge([3.0, 0.0, 0.0]), guard=CrazyflieGuard(max_error=0.3)
    )
    reason = st["crazyflie"]["emergency_stop"]
    assert reason is not None and reason.startswith("guard: x is"), reason
    wait_for(lambda: cf.state == "locked")
    # the last position published was within the guard
    last = link.samples()[-1]
    assert abs(last.pos[0] - (last.ref[0] + last.shift[0])) <= 0.3 + 0.1


def test_the_box_guard_and_the_start_checks():
    with peer(flying=False, start=[0.0, 0.0, 0.0]) as cf:
        io = CrazyflieIO(cf.uri, DT)
        with pytest.raises(CrazyflieError, match="not flying"):
            io.start(START)
        io.close()
        assert cf.log.setpoints == [] or all(k == "rpyt" for _, k, _ in cf.log.setpoints)
    with peer(start=[0.5, 0.0, 1.0]) as cf:
        io = CrazyflieIO(cf.uri, DT)
        with pytest.raises(CrazyflieError, match="0.50 m from the route's start"):
            io.start(START)
        io.close()
    with peer(flying=False, start=[0.5, 0.0, 0.0]) as cf:
        io = CrazyflieIO(cf.uri, DT, CrazyflieOptions(takeoff=True, approach_speed=1.0))
        try:
            io.start(START)  # takes off, flies to the start
            assert np.abs(io.position() - START).max() < 0.1
            box = CrazyflieGuard(box=((-1, -1, 0), (1, 1, 1.5)))
            io.guard = box
            with pytest.raises(CrazyflieStopped, match="outside the box"):
                io.command(np.array([0.0, 0.0, 2.0]), 0)
            wait_for(lambda: cf.state == "locked")
        finally:
            io.close()


def test_the_firmware_watchdog_when_the_node_dies():
    # the facts the bridge relies on, as the peer models them: 0.5 s without a
    # low-level setpoint levels out, 2 s turns the motors off
    with peer() as cf:
        io = CrazyflieIO(cf.uri, DT)
        io.start(START)
        t_last = cf.now()  # the node dies: nothing sent after start()'s hold setpoint
        time.sleep(WDT_SHUTDOWN + 0.4)
        states = {s: t for t, s, _ in cf.log.states}
        assert WDT_STABILIZE <= states["level-out"] - t_last <= WDT_STABILIZE + 0.15
        assert WDT_SHUTDOWN <= states["locked"] - t_last <= WDT_SHUTDOWN + 0.15
        io._closed = True  # nothing to hand back
        io._close_link()
