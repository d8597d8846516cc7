"""The MAVLink bridge against an autopilot that behaves as PX4's offboard interface does
(:class:`pmol.live.OffboardAutopilot`), over UDP on 127.0.0.1."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from pmol.live import (
    MASK_POS,
    MASK_POS_VEL_ACC,
    MavlinkError,
    MavlinkIO,
    OffboardAutopilot,
    enu_to_ned,
    import_mavutil,
    route_derivatives,
    type_mask,
)
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.sim import LinearStepper

pytest.importorskip("pymavlink")
pytestmark = pytest.mark.live

DT = 0.02
E = {"num": [36.0], "den": [1.0, 7.2, 36.0]}
MODEL = VehicleModel.from_table("B", {"x": E, "y": E, "z": {"num": [25.0], "den": [1, 8, 25]}}, DT)


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def route():
    return Route([[1.0, 2.0, 3.0], [2.0, 2.5, 3.5]], "minjerk", 0.8, 0.4).sample(DT)


def test_frames_and_type_masks():
    v = np.array([[1.0, 2.0, 3.0], [-4.0, 5.0, -6.0]])
    np.testing.assert_array_equal(enu_to_ned(v), [[2.0, 1.0, -3.0], [5.0, -4.0, 6.0]])
    np.testing.assert_array_equal(enu_to_ned(enu_to_ned(v)), v)
    # position + velocity + acceleration (+ yaw) = 2048, position (+ yaw) = 2552
    assert type_mask(True, True) == 2048 and type_mask(False, True) == 2552
    assert MASK_POS_VEL_ACC == type_mask(True, False) == 3072
    assert MASK_POS == type_mask(False, False) == 3576


def test_bridge_engages_offboard_streams_ned_and_the_loss_timeout_holds():
    ref = route()
    port = free_udp_port()
    with OffboardAutopilot(f"udpin:127.0.0.1:{port}", LinearStepper(MODEL), ref.start, DT) as ap:
        io = MavlinkIO(f"udpout:127.0.0.1:{port}", DT, ref.positions, timeout=5.0)
        try:
            _fly_and_crash(ap, io, ref)
        finally:
            io._stop.set()  # the reader thread ends whatever happened
            if io._thread is not None:
                io._thread.join()
            if io._conn is not None:
                io._conn.close()


def _fly_and_crash(ap, io, ref):
    io.start(ref.start)
    assert ap.mode == "OFFBOARD" and io.in_control() and io.autopilot == "px4"
    t_first = ap.log.setpoints[0].t
    t_on = next(t for t, m in ap.log.modes if m == "OFFBOARD")
    assert t_on - t_first > 1.0  # engaged only after more than 1 s of stream
    seen = []
    t = time.monotonic()
    for i in range(ref.samples):
        seen.append(io.position())
        io.command(ref.positions[i] + 0.01, i)
        t += DT
        time.sleep(max(0.0, t - time.monotonic()))
    # the setpoints as the autopilot got them: NED, local frame, route feedforward
    flown = [sp for sp in ap.log.setpoints if sp.t > t_on]
    assert {sp.frame for sp in flown} == {1} and {sp.type_mask for sp in flown} == {3072}
    vel, acc = route_derivatives(ref.positions, DT)
    mid = ref.samples // 2
    got = min(
        flown,
        key=lambda sp: np.abs(np.array(sp.pos) - enu_to_ned(ref.positions[mid] + 0.01)).sum(),
    )
    np.testing.assert_allclose(got.vel, enu_to_ned(vel[mid]), atol=1e-6)
    np.testing.assert_allclose(got.acc, enu_to_ned(acc[mid]), atol=1e-5)
    # it flew the model: the positions it reported are the model's flight on the
    # setpoints it held at each of its ticks (exactly), what the bridge read are those
    # positions (float32 on the wire), and what it held are the bridge's setpoints
    n = min(len(ap.log.positions), len(ap.log.held))  # the autopilot is still flying
    log = list(zip(ap.log.positions[:n], ap.log.held[:n], strict=True))
    model = LinearStepper(MODEL)
    model.reset(ref.start)
    flown = np.array([p for (_, p), _ in log])
    replay = np.array([model.step(sp) for _, sp in log])
    np.testing.assert_allclose(flown, replay, rtol=0, atol=1e-12)
    seen = np.array(seen)
    assert np.isfinite(seen[3:]).all()
    gap = np.abs(seen[3:, None, :] - flown[None, :, :]).max(axis=2).min(axis=1)
    assert gap.max() < 1e-5
    sent = ref.positions + 0.01
    held = np.array([sp for (t, _), sp in log if t > t_on + 0.1])
    miss = np.abs(held[:, None, :] - sent[None, :, :]).max(axis=2).min(axis=1)
    assert miss.max() < 1e-5
    # the node dies (no hand-over): after COM_OF_LOSS_T = 1 s the autopilot holds
    io._stop.set()
    io._thread.join()
    t_last = ap.log.setpoints[-1].t
    time.sleep(1.4)
    t_hold, mode = ap.log.modes[-1]
    assert mode == "AUTO_LOITER" and 1.0 <= t_hold - t_last <= 1.2
    held = [p for t_, p in ap.log.positions if t_ > t_hold + 0.3]
    assert np.ptp(np.array(held), axis=0).max() < 0.02  # holds where it was


def test_offboard_is_refused_without_a_stream_and_unarmed_vehicles_are_not_flown():
    ref = route()
    port = free_udp_port()
    with OffboardAutopilot(f"udpin:127.0.0.1:{port}", LinearStepper(MODEL), ref.start, DT) as ap:
        mav = import_mavutil().mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        try:
            for _ in range(6):  # 0.3 s of stream only
                mav.mav.set_position_target_local_ned_send(
                    0, 1, 1, 1, 3576, 2, 1, -3, 0, 0, 0, 0, 0, 0, 0, 0
                )
                time.sleep(0.05)
            mav.mav.command_long_send(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0)
            ack = mav.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            assert ack is not None and ack.result == 1  # MAV_RESULT_TEMPORARILY_REJECTED
            assert ap.mode == "POSCTL"
        finally:
            mav.close()
    port = free_udp_port()
    sim = LinearStepper(MODEL)
    with OffboardAutopilot(f"udpin:127.0.0.1:{port}", sim, ref.start, DT, armed=False):
        io = MavlinkIO(f"udpout:127.0.0.1:{port}", DT, ref.positions, timeout=1.5)
        with pytest.raises(MavlinkError, match="armed"):
            io.start(ref.start)
        io.close()


class NullTransport:
    """A link to nowhere (this test flies one vehicle alone)."""

    def __init__(self):
        self.packets = []

    def subscribe(self, key, callback):
        pass

    def declare(self, keys):
        pass

    def publish(self, p):
        self.packets.append(p)

    def matched(self, key):
        return True


@pytest.mark.slow
def test_a_vehicle_node_flies_its_route_through_the_bridge(tmp_path):
    from pmol.io import read_record
    from pmol.live import RecordWriter, VehicleNode, development_keys, live_names, run_node
    from pmol.scenario import parse_scenario

    tab = {"x": E, "y": E, "z": E}
    sc = parse_scenario(
        {
            "dt": DT,
            "reference": {
                "waypoints": [[0, 0, 1], [0.5, 0, 1]],
                "segment_time": 0.6,
                "final_hold": 0.2,
            },
            "vehicles": {"A": tab, "B": tab},
            "target": {"vehicle": "B"},
            "sources": [{"vehicle": "A", "lead": 1, "weight": 1.0}],
        }
    )
    port = free_udp_port()
    ref = sc.route.sample(DT)
    with OffboardAutopilot(f"udpin:127.0.0.1:{port}", LinearStepper(MODEL), ref.start, DT) as ap:
        io = MavlinkIO(f"udpout:127.0.0.1:{port}", DT, ref.positions, timeout=5.0)
        rec = RecordWriter(tmp_path / "source0.csv", vehicle="source0", dt=DT)
        node = VehicleNode(
            sc,
            "source0",
            development_keys("pmol", live_names(sc)),
            io,
            pacing="paced",
            epoch=time.time() + 3.5,
            recorder=rec,
        )
        link = NullTransport()
        try:
            run_node(node, link, timeout=15)
        finally:
            io.close()
            rec.close()
        assert node.done and node.counts["position_missing"] <= 2
        samples = [p for p in link.packets if p.kind == "sample"]
        assert len(samples) == ref.samples - node.counts["position_missing"]
        flown = read_record(tmp_path / "source0.csv")
        assert flown.n_samples >= ref.samples - 2
        np.testing.assert_allclose(flown.pos[-1], ref.positions[-1], atol=0.05)
        # the stream has stopped: after COM_OF_LOSS_T (1 s) the autopilot holds position
        # (polled: on a loaded machine the node may return before the timeout has passed)
        deadline = time.monotonic() + 5.0
        while ap.mode != "AUTO_LOITER" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ap.mode == "AUTO_LOITER"  # handed back to a position hold
