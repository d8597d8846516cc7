"""Live nodes on real Zenoh sessions on 127.0.0.1 (peer mode, tcp/tls endpoints on free
ports, scouting off): the demo in separate processes equals the batch run, faults on
the link, a rogue and a replaying session, mutual TLS, a learner killed mid-flight."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from pmol.io import read_record
from pmol.limits import setpoint_quantities
from pmol.live import (
    Fault,
    FaultPlan,
    KeyRing,
    LearnerNode,
    Sender,
    SimIO,
    VehicleNode,
    ZenohTransport,
    development_keys,
    live_names,
    loopback_config,
    run_node,
    tls_config,
)
from pmol.scenario import builtin_text, load_builtin, parse_scenario, run_scenario, simulator_of
from pmol.sim import stepper_for

zenoh = pytest.importorskip("zenoh")
pytest.importorskip("msgpack")
pytestmark = pytest.mark.live

TAB_A = {k: {"num": [16.0], "den": [1.0, 2.96, 16.0]} for k in "xyz"}
TAB_B = {k: {"num": [36.0], "den": [1.0, 7.2, 36.0]} for k in "xyz"}
SHORT = {
    "name": "short",
    "dt": 0.01,
    "reference": {
        "waypoints": [[4, 0, 0], [5, 0, 0], [5, 1, 0.5]],
        "shape": "minjerk",
        "segment_time": 1.0,
        "final_hold": 0.5,
    },
    "vehicles": {"A": TAB_A, "B": TAB_B},
    "target": {"vehicle": "B"},
    "sources": [
        {"vehicle": "A", "scale": [2, 0.5, 0.5], "start": [0, 0, 0], "lead": 2, "weight": 1.0}
    ],
    "limits": {"max_shift": 1.0, "max_speed": 4.0, "max_accel": 200.0},
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def vehicle(sc, name, keys, **kw):
    spec = sc.target if name == "target" else sc.sources[int(name[-1])].vehicle
    return VehicleNode(sc, name, keys, SimIO(stepper_for(simulator_of(sc, spec))), **kw)


def run_threads(pairs, timeout=30.0):
    """Run (node, transport) pairs in threads until all are done; close the sessions."""
    threads = [
        threading.Thread(target=run_node, args=(n, t), kwargs={"timeout": timeout, "linger": 0.3})
        for n, t in pairs
    ]
    try:
        for th in threads:
            th.start()
            time.sleep(0.05)
        for th in threads:
            th.join(timeout + 5)
    finally:
        for _, t in pairs:
            t.close()


@pytest.mark.slow
def test_cli_live_demo_fast_equals_batch_and_its_records_are_reusable(tmp_path, capsys):
    from pmol.cli import main

    assert main(["live", "demo", "--fast", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for row in ("source0", "target, no learning", "target, exact law", "latency", "p99"):
        assert row in out
    sc = load_builtin("seed_unified")
    batch = run_scenario(sc)
    tgt = read_record(tmp_path / "target.csv")
    src = read_record(tmp_path / "source0.csv")
    np.testing.assert_allclose(tgt.shift, batch.target.shift, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tgt.pos, batch.target.pos, rtol=0, atol=1e-9)
    np.testing.assert_allclose(src.pos, batch.sources[0].pos, rtol=0, atol=1e-9)
    # the same table as pmol demo, with the live flight's numbers (equal to the batch's)
    assert batch.summary().splitlines()[3] in out  # the learned target's row
    status = json.loads((tmp_path / "target_status.json").read_text())
    assert status["shifts_applied"] == 1551 and status["drops"]["total"] == 0
    assert json.loads((tmp_path / "learner_status.json").read_text())["done"]
    assert (tmp_path / "scenario.toml").read_text() == builtin_text("seed_unified")


def test_lost_duplicated_rogue_and_replayed_messages_over_zenoh():
    sc = parse_scenario(SHORT)
    keys = development_keys("pmol", live_names(sc))
    ep = f"tcp/127.0.0.1:{free_port()}"
    ep_target = f"tcp/127.0.0.1:{free_port()}"  # the target listens too: the rogue gets in
    learner = LearnerNode(sc, keys)
    tgt = vehicle(sc, "target", keys, pacing="lockstep")
    src = vehicle(sc, "source0", keys, pacing="lockstep")
    lossy = FaultPlan(
        [
            Fault("drop", vehicle="source0", indices=range(100, 103)),
            Fault("duplicate", vehicle="source0", indices=range(200, 205)),
        ]
    )
    pairs = [
        (learner, ZenohTransport(loopback_config(listen=[ep]), congestion="block")),
        (
            tgt,
            ZenohTransport(loopback_config(listen=[ep_target], connect=[ep]), congestion="block"),
        ),
        (src, ZenohTransport(loopback_config(connect=[ep]), faults=lossy, congestion="block")),
    ]
    # a rogue session: forged shifts (another key), then the learner's own shifts replayed
    rogue = zenoh.open(loopback_config(connect=[ep, ep_target]))
    captured = []
    sniff = rogue.declare_subscriber(
        "pmol/pmol/target/shift",
        lambda s: captured.append((s.payload.to_bytes(), s.attachment.to_bytes())),
    )
    forger = Sender("pmol", "learner", KeyRing({"learner": b"f" * 32}))
    stop = threading.Event()

    sent = {"forged": 0, "replayed": 0}

    def attack():
        # once the flight is under way: 50 forged shifts, then 5 of the learner's own again
        while tgt.i < 20 and not stop.is_set():
            time.sleep(0.001)
        for i in range(50):
            j = min(tgt.i + 5 + i, tgt.length - 1)
            p = forger.shift("target", j, 0.0, [0.9] * 3, tgt.ref[j] + 0.9)
            rogue.put(
                p.key,
                p.payload,
                attachment=p.attachment,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            sent["forged"] += 1
        for payload, att in list(captured[:5]):
            rogue.put(
                "pmol/pmol/target/shift",
                payload,
                attachment=att,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            sent["replayed"] += 1

    attacker = threading.Thread(target=attack)
    attacker.start()
    try:
        run_threads(pairs)
    finally:
        stop.set()
        attacker.join()
        sniff.undeclare()
        rogue.close()
    batch = run_scenario(sc)
    assert tgt._has.all()  # every shift reached the target in time
    np.testing.assert_allclose(tgt._shifts, np.clip(batch.learned.raw, -1, 1), rtol=0, atol=1e-9)
    # and it flew them (the governor binds only at the last sample, where the law jumps)
    np.testing.assert_allclose(tgt.history()["shift"][:-1], tgt._shifts[:-1], rtol=0, atol=1e-9)
    st = learner.status()
    assert st["sources"]["source0"]["resent_received"] >= 3
    assert learner.drops["replay"] == 5  # the network's duplicates
    assert sent == {"forged": 50, "replayed": 5}
    assert tgt.drops["bad_tag"] == 50 and tgt.drops["replay"] == 5
    assert tgt.counts["shifts_applied"] == tgt.length


def _certs(d: Path) -> dict:
    """A CA and a node certificate (127.0.0.1) signed by it, in ``d``."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    d.mkdir(parents=True, exist_ok=True)
    now = datetime.datetime.now(datetime.timezone.utc)

    def pem(name, key, cert):
        (d / f"{name}.key").write_bytes(
            key.private_bytes(
                serialization.Encoding.PEM,
                serialization.PrivateFormat.PKCS8,
                serialization.NoEncryption(),
            )
        )
        (d / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))

    def build(subject, issuer, pub, sign_key, ca):
        b = (
            x509.CertificateBuilder()
            .subject_name(subject)
            .issuer_name(issuer)
            .public_key(pub)
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(hours=1))
            .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True)
        )
        if not ca:
            b = b.add_extension(
                x509.SubjectAlternativeName([x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                critical=False,
            )
        return b.sign(sign_key, hashes.SHA256())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "pmol test CA")])
    pem("ca", ca_key, build(ca_name, ca_name, ca_key.public_key(), ca_key, True))
    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "pmol node")])
    pem("node", key, build(name, ca_name, key.public_key(), ca_key, False))
    return {"root_ca": d / "ca.pem", "certificate": d / "node.pem", "private_key": d / "node.key"}


def test_mutual_tls_on_loopback(tmp_path):
    pytest.importorskip("cryptography")
    good = _certs(tmp_path / "fleet")
    other = _certs(tmp_path / "other")  # a certificate from another CA
    sc = parse_scenario(SHORT)
    keys = development_keys("pmol", live_names(sc))
    ep = f"tls/127.0.0.1:{free_port()}"
    learner = LearnerNode(sc, keys)
    tgt = vehicle(sc, "target", keys, pacing="lockstep")
    src = vehicle(sc, "source0", keys, pacing="lockstep")
    pairs = [
        (
            learner,
            ZenohTransport(tls_config(loopback_config(listen=[ep]), **good), congestion="block"),
        ),
        (
            tgt,
            ZenohTransport(tls_config(loopback_config(connect=[ep]), **good), congestion="block"),
        ),
        (
            src,
            ZenohTransport(tls_config(loopback_config(connect=[ep]), **good), congestion="block"),
        ),
    ]
    no_cert = loopback_config(connect=[ep])
    no_cert.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(good["root_ca"])))
    other_ca = tls_config(loopback_config(connect=[ep]), **{**other, "root_ca": good["root_ca"]})
    intruders = [zenoh.open(other_ca), zenoh.open(no_cert)]
    try:
        run_threads(pairs)
        peers = [list(s.info.peers_zid()) for s in intruders]
    finally:
        for s in intruders:
            s.close()
    assert tgt.counts["shifts_applied"] == tgt.length  # the fleet flew over mTLS
    assert peers == [[], []]  # no session without a certificate of the fleet's CA


def test_a_learner_that_dies_mid_flight_ramps_the_target_then_catches_up():
    sc = parse_scenario({**SHORT, "reference": {**SHORT["reference"], "final_hold": 2.0}})
    keys = development_keys("pmol", live_names(sc))
    ep = f"tcp/127.0.0.1:{free_port()}"
    epoch = time.time() + 1.0
    tgt = vehicle(sc, "target", keys, pacing="paced", epoch=epoch, wait=0.03)
    src = vehicle(sc, "source0", keys, pacing="paced", epoch=epoch)
    first, second = LearnerNode(sc, keys), LearnerNode(sc, keys)
    t1 = ZenohTransport(loopback_config(listen=[ep]))
    dead = threading.Event()
    pairs = [
        (tgt, ZenohTransport(loopback_config(connect=[ep]))),
        (src, ZenohTransport(loopback_config(connect=[ep]))),
    ]
    th1 = threading.Thread(target=run_node, args=(first, t1), kwargs={"stop": dead})
    th1.start()

    def crash_and_restart():
        time.sleep(max(0.0, epoch + 1.0 - time.time()))
        dead.set()  # mid-flight (sample ~100 of 401): it stops and its session goes away
        th1.join()
        t1.close()
        time.sleep(0.3)
        t2 = ZenohTransport(loopback_config(listen=[ep]))
        try:
            run_node(second, t2, timeout=15, linger=0.3)
        finally:
            t2.close()

    restart = threading.Thread(target=crash_and_restart)
    restart.start()
    run_threads(pairs, timeout=20)
    restart.join()
    assert second.done  # the new learner ran through the flight from sample 0 and finished
    h = tgt.history()
    q = setpoint_quantities(h["ref"], h["shift"], sc.dt, tgt.start)
    for k, v in SHORT["limits"].items():
        assert np.abs(q[k]).max() <= v
    without = np.flatnonzero(~tgt._has)
    assert without.size >= 25  # the outage flown without shifts, ramping
    assert tgt._has[-100:].mean() >= 0.9  # the last second of the flight with them again
    assert src.counts["resent"] >= 100


@pytest.mark.slow
def test_a_record_survives_kill_9_mid_flight(tmp_path):
    import tomli_w

    scen = tmp_path / "s.toml"
    scen.write_text(tomli_w.dumps(SHORT))
    start = time.time() + 5.0  # the process is up by then (imports take seconds here)
    cmd = [
        sys.executable,
        "-m",
        "pmol",
        "node",
        "vehicle",
        "--scenario",
        str(scen),
        "--name",
        "source0",
        "--endpoint",
        f"tcp/127.0.0.1:{free_port()}",
        "--out",
        str(tmp_path),
        "--quiet",
        "--start-at",
        repr(start),
    ]
    p = subprocess.Popen(cmd, env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    # no learner: a source flies alone; kill it mid-flight, once its record holds 100 of
    # its 251 samples (on its own progress, not the wall clock: a loaded machine starts
    # the process late or runs it slowly, which is not what this tests)
    path = tmp_path / "source0.csv"
    seen, t_end = 0, time.time() + 60.0
    while seen < 100 and p.poll() is None and time.time() < t_end:
        time.sleep(0.02)
        try:
            seen = read_record(path).n_samples
        except Exception:  # not there yet, or no whole sample yet
            seen = 0
    p.send_signal(signal.SIGKILL)
    killed = time.time()
    p.wait()
    assert p.returncode == -signal.SIGKILL and seen >= 100  # killed while it flew
    rec = read_record(path)
    flown = (killed - start) / 0.01
    # nothing the record held is lost; no sample in it that was not flown yet; mid-flight
    assert seen <= rec.n_samples <= min(flown + 5, 250)
    batch = run_scenario(parse_scenario(SHORT)).sources[0]
    np.testing.assert_allclose(rec.pos, batch.pos[: rec.n_samples], rtol=0, atol=1e-12)
    assert rec.meta["live"] and rec.vehicle == "source0"


def test_the_learner_s_channel_loop_over_zenoh_equals_batch_and_times_its_stages(tmp_path):
    """``pmol node learner``'s loop (samples drained from a Zenoh channel, a doorbell for its
    timers) against lockstep vehicles on real sessions: every shift equals the batch run's,
    the stage histogram saw every sample, and a source that falls silent is asked again."""
    from pmol.live import STAGES, run_learner_node

    sc = parse_scenario(SHORT)
    keys = development_keys("pmol", live_names(sc))
    ep = f"tcp/127.0.0.1:{free_port()}"
    learner = LearnerNode(sc, keys)
    tgt = vehicle(sc, "target", keys, pacing="lockstep")
    src = vehicle(sc, "source0", keys, pacing="lockstep")
    lossy = FaultPlan([Fault("drop", vehicle="source0", indices=range(50, 53))])
    lt = ZenohTransport(loopback_config(listen=[ep]), congestion="block")
    pairs = [
        (tgt, ZenohTransport(loopback_config(connect=[ep]), congestion="block")),
        (src, ZenohTransport(loopback_config(connect=[ep]), faults=lossy, congestion="block")),
    ]
    th = threading.Thread(
        target=run_learner_node, args=(learner, lt), kwargs={"timeout": 30.0, "linger": 0.3}
    )
    th.start()
    time.sleep(0.2)
    try:
        run_threads(pairs)
    finally:
        th.join(35)
        lt.close()
    assert learner.done and tgt.i == tgt.length
    batch = np.clip(run_scenario(sc).learned.raw, -1.0, 1.0)
    np.testing.assert_allclose(tgt._shifts[tgt._has], batch[tgt._has], rtol=0, atol=1e-9)
    assert tgt._has.sum() == tgt.length
    st = learner.status()
    assert st["sources"]["source0"]["resent_received"] >= 3
    stages = st["stages_us"]
    assert set(stages) == set(STAGES)
    assert stages["verify"]["count"] >= tgt.length and stages["publish"]["count"] >= tgt.length
    assert stages["round"]["count"] >= tgt.length - 3  # a shift made by a message


def _exchange(listen_cfg, connect_cfg, sizes, key="pmol/t/x/sample"):
    """Put payloads of ``sizes`` from a listening session to a connected one; what arrives."""
    a, b = zenoh.open(listen_cfg), zenoh.open(connect_cfg)
    try:
        sub = b.declare_subscriber(key, zenoh.handlers.FifoChannel(1024))
        pub = a.declare_publisher(key)
        t_end = time.monotonic() + 10
        while not pub.matching_status.matching and time.monotonic() < t_end:
            time.sleep(0.01)
        got = []
        for n in sizes:
            pub.put(bytes([n % 251]) * n)
            smp, t_end = None, time.monotonic() + 5.0
            while smp is None and time.monotonic() < t_end:
                smp = sub.try_recv()
                if smp is None:
                    time.sleep(0.001)
            got.append(None if smp is None else len(smp.payload.to_bytes()))  # None: lost
        return got
    finally:
        a.close()
        b.close()


def test_a_busy_link_holds_no_message_back_for_batching_and_carries_every_wire_size():
    from pmol.errors import InputError
    from pmol.live import MAX_MESSAGE_BYTES

    hold = "transport/link/tx/queue/batching/time_limit"
    assert json.loads(zenoh.Config().get_json(hold)) == 1  # Zenoh's default: 1 ms
    assert json.loads(loopback_config().get_json(hold)) == 0
    assert json.loads(loopback_config(batch_hold_ms=3).get_json(hold)) == 3
    for bad in (-1, 0.5, True):
        with pytest.raises(InputError, match="batch_hold_ms"):
            loopback_config(batch_hold_ms=bad)
    # small, then up to the wire's cap in jumps (above 3,072 bytes Zenoh goes through
    # shared memory on one machine), between sessions of either setting
    sizes = [60, MAX_MESSAGE_BYTES, 100, MAX_MESSAGE_BYTES // 2, 1, MAX_MESSAGE_BYTES]
    for hold_l, hold_c in ((0, 0), (0, 1), (1, 0)):
        ep = f"tcp/127.0.0.1:{free_port()}"
        got = _exchange(
            loopback_config(listen=[ep], batch_hold_ms=hold_l),
            loopback_config(connect=[ep], batch_hold_ms=hold_c),
            sizes,
        )
        assert got == sizes
