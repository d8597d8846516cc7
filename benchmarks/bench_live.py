"""Benchmark: pmol's learner node against the bare Zenoh echo, at 1 to 64 sources, for minutes.

Run ``python benchmarks/bench_live.py`` (``--quick`` for the CI-sized run, about a
minute); results in ``benchmarks/results/live/`` (``live.json``, ``live.md``). Everything
runs on 127.0.0.1 (Zenoh peers, scouting off), in a plain clone (no git history).

One *client* process (this one) plays every source and every learning vehicle of a
fleet through one Zenoh session: at each round it puts the sources' signed samples
(pre-signed: the client's own work is the same in both runs) and it receives the
shifts. Against it run, one after the other and repeated in the same process:

* the **echo**: a bare Zenoh peer in Python that takes every sample out of a Zenoh
  channel exactly as the node does (key, payload and attachment as Python objects) and,
  once it has all the samples of a round, puts one message back on the target's shift
  key (the round's last sample payload: a message of the shift's size);
* the **node**: ``pmol node learner`` (a real process, its CLI), which verifies and
  decodes every sample, learns, guards, encodes, signs and puts the target's shift.

Latency: from the put of the round's samples (the client's clock) to the arrival of
the reply (echo) or of the shift that needed that round (node). A shift is *in time*
when it arrived before the client put the next round. Every figure is a ratio of the
node's to the echo's, both measured in this process and this run (the machine is
shared: absolute figures move from run to run, the ratios much less).

Parts: the latency grid (1, 4, 16, 32, 64 sources at 100 and 500 Hz), shedding (64
sources at 500 Hz, and more than the node can take), a partitioned fleet (several
targets over two learner nodes), faults over Zenoh (lost, late, duplicated, reordered
samples, answered on request: the shifts equal the batch run's), endurance (10 minutes
at 500 Hz: memory and latency per minute), the learner's stages and the streaming step
alone.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import tomli_w

OUT = Path(__file__).resolve().parent / "results" / "live"
A_TF = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
B_TF = {"num": [36.0], "den": [1.0, 7.2, 36.0]}
FLEET = "pmol"
ECHO_KEY = "bench/echo"  # the echo's replies (not a pmol key: the node ignores them)


# ------------------------------------------------------------------ scenarios
def scenario(n: int, dt: float, duration: float, *, relays: int = 0) -> dict:
    """A target learning from ``n`` sources of other dynamics, scales and starts.

    With ``relays = r``: the last ``r`` sources are relays (lead 1) that each learn from
    their own share of the others (the leaders, lead 2), and the target learns from the
    relays only: ``r + 1`` learning vehicles.
    """
    rng = np.random.default_rng(n)
    seg = 1.5
    n_seg = max(2, int(round(duration / seg)))
    wp = np.cumsum(rng.uniform(-1.0, 1.0, (n_seg + 1, 3)), axis=0)
    vehicles = {"B": {ax: B_TF for ax in "xyz"}}
    sources = []
    leaders = n - relays
    for k in range(n):
        wn = 3.5 + 3.0 * k / max(1, n - 1)
        vehicles[f"A{k}"] = {
            ax: {"num": [wn**2], "den": [1.0, 2 * 0.45 * wn, wn**2]} for ax in "xyz"
        }
        src = {
            "vehicle": f"A{k}",
            "scale": [float(x) for x in rng.choice([-2.0, -1.0, 0.5, 1.0, 2.0], 3)],
            "start": [float(x) for x in rng.uniform(-20, 20, 3)],
            "lead": 1 if relays == 0 else (2 if k < leaders else 1),
            "weight": 1.0 / n if relays == 0 else (0.0 if k < leaders else 1.0 / relays),
        }
        if relays and k >= leaders:
            src["scale"] = [1.0, 1.0, 1.0]
            src["learns_from"] = list(range(k - leaders, leaders, relays))
        sources.append(src)
    return {
        "name": f"bench-{n}",
        "dt": dt,
        "reference": {
            "waypoints": wp.tolist(),
            "shape": "minjerk",
            "segment_time": seg,
            "final_hold": 0.5,
        },
        "vehicles": vehicles,
        "target": {"vehicle": "B"},
        "sources": sources,
        "learning": {"robust_filter": {"kind": "none"}},
        "limits": {"max_shift": 5.0, "max_speed": 100.0, "max_accel": 1e5},
        # the target's envelope: the physics guard runs live (PX4's defaults; no limit on
        # the shift's own acceleration, which a learned shift at 500 Hz exceeds at every
        # segment of a min-jerk route: the guard would then repair, and live != batch)
        "envelope": ENVELOPE,
    }


#: The target's flight envelope in every fleet of the benchmark.
ENVELOPE = {"airframe": "px4", "shift_accel": "none"}


def load() -> float:
    return round(os.getloadavg()[0], 2)


def rss_mb(pid: int | str = "self") -> float:
    with open(f"/proc/{pid}/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def cpu_s(pid: int | str = "self") -> float:
    """User + system CPU seconds of a process so far."""
    with open(f"/proc/{pid}/stat") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    from pmol.live import free_port as fp

    return fp()


def loopback(listen=(), connect=()):
    from pmol.live import loopback_config

    return loopback_config(listen=list(listen), connect=list(connect))


# ------------------------------------------------------------------ the echo
def echo_main(args) -> None:
    """The bare echo (a child): a round's samples in from a channel, one message back."""
    import zenoh

    sys.setswitchinterval(2e-4)  # as the node (pmol.live._launch)
    session = zenoh.open(loopback(listen=[args.endpoint]))
    sub = session.declare_subscriber(f"pmol/{FLEET}/*/sample", zenoh.handlers.FifoChannel(1 << 16))
    pub = session.declare_publisher(
        ECHO_KEY,
        congestion_control=zenoh.CongestionControl.BLOCK,
        priority=zenoh.Priority.REAL_TIME,
    )
    print("ready", flush=True)
    n, count = int(args.sources), 0
    ns = time.perf_counter_ns
    recv_ns, put_ns = [], []
    while True:
        smp = sub.recv()
        t0 = ns()
        key = str(smp.key_expr)
        payload = smp.payload.to_bytes()
        att = smp.attachment
        att = None if att is None else att.to_bytes()
        recv_ns.append(ns() - t0)
        if payload == b"stop":
            break
        count += 1
        if count == n:
            count = 0
            t1 = ns()
            pub.put(payload, attachment=att)
            put_ns.append(ns() - t1)
    del key
    session.close()
    print(
        json.dumps(
            {
                "receive_us": np.percentile(recv_ns, [50, 99]).round(-1).tolist()
                if recv_ns
                else [],
                "put_us": (np.percentile(put_ns, [50, 99]) / 1e3).round(1).tolist()
                if put_ns
                else [],
            }
        )
    )


# ------------------------------------------------------------------ the client
class Fleet:
    """A benchmark fleet: scenario, keys, and every source sample pre-signed by round."""

    def __init__(self, data: dict, tmp: Path, *, signed: bool = True) -> None:
        from pmol.live import learner_names, live_names, load_keys, write_keys
        from pmol.scenario import parse_scenario, source_name

        self.data = data
        self.sc = sc = parse_scenario(data)
        self.dir = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.scen = tmp / "s.toml"
        self.scen.write_text(tomli_w.dumps(data))
        self.keys_path = write_keys(tmp / "k.toml", live_names(sc))
        self.keys = load_keys(self.keys_path)
        self.names = [source_name(sc, k) for k in range(len(sc.sources))]
        self.leads = [int(s.lead) for s in sc.sources]
        self.learners = learner_names(sc)
        self.learner_leads = {
            v: (0 if v == "target" else self.leads[self.names.index(v)]) for v in self.learners
        }
        self.dt = sc.dt
        self.length = sc.route.sample(sc.dt).samples
        self.batch = None
        self.offset = max(self.leads)  # round m is put at epoch + (m - offset) dt
        self.rounds = self.length + self.offset  # round m: source k's sample m - offset + lead_k
        if signed:
            self._sign()
        else:
            self._live_signers()

    def _live_signers(self) -> None:
        """Sign on the fly (a long flight): each source's route, a small error, no shift."""
        import msgpack

        from pmol.live import SeqCounter

        route = self.sc.route.sample(self.dt)
        self._refs = [
            route.transformed(s.scale, s.start).positions.tolist() for s in self.sc.sources
        ]
        self._signers = [self.keys.signer(n) for n in self.names]
        self._seq = SeqCounter()
        self._packb = msgpack.packb

    def round_packets(self, m: int) -> list:
        """The samples of round ``m`` (pre-signed, or signed now)."""
        if self.batch is not None:
            return self.packets[m]
        from pmol.live import Packet

        out = []
        for k, (name, lead) in enumerate(zip(self.names, self.leads, strict=True)):
            j = m - self.offset + lead
            if not 0 <= j < self.length:
                continue
            r = self._refs[k][j]
            e = 0.01 * np.sin(0.7 * j * self.dt + k)
            msg = {"v": 1, "fleet": FLEET, "vehicle": name, "seq": self._seq(), "i": j,
                   "t": j * self.dt, "ref": r, "pos": [r[0] - e, r[1] + e, r[2]],
                   "shift": [0.0, 0.0, 0.0]}  # fmt: skip
            payload = self._packb(msg, use_bin_type=True)
            key = f"pmol/{FLEET}/{name}/sample"
            out.append(Packet(key, payload, self._signers[k].tag(payload), "sample", j))
        return out

    def _sign(self) -> None:
        from pmol.live import Sender
        from pmol.scenario import run_scenario

        self.batch = run_scenario(self.sc)
        flights = [
            (f.route.tolist(), f.measured.tolist(), f.shift.tolist()) for f in self.batch.sources
        ]
        top = self.offset
        self.packets: list[list] = [[] for _ in range(self.rounds)]
        from pmol.live import SeqCounter

        self.senders = []
        t0 = time.time_ns()  # every sequence counts up from now by one: the resent samples
        # and a relay's status, made later from the same sender, stay the newest
        for k, (name, lead) in enumerate(zip(self.names, self.leads, strict=True)):
            snd = Sender(FLEET, name, self.keys, SeqCounter(clock=lambda: t0))
            ref, pos, sh = flights[k]
            for j in range(self.length):
                m = j - lead + top
                self.packets[m].append(snd.sample(j, j * self.dt, ref[j], pos[j], sh[j]))
            self.senders.append(snd)  # its sequence goes on: a resent sample is the newest

    def sender_of(self, vehicle: str):
        """The pre-signing sender of a source (None: not a source, or signing live)."""
        if vehicle in self.names and getattr(self, "senders", None):
            return self.senders[self.names.index(vehicle)]
        return None

    def batch_shift(self, vehicle: str) -> np.ndarray:
        if vehicle == "target":
            return np.clip(self.batch.learned.raw, -5.0, 5.0)
        k = self.names.index(vehicle)
        return self.batch.sources[k].shift

    def needed_round(self, vehicle: str, i: int) -> int:
        """The round whose samples shift ``i`` of ``vehicle`` needs last."""
        return i - self.learner_leads[vehicle] + self.offset


class Receiver:
    """Takes every shift out of a channel in its own thread and stamps it (ns)."""

    def __init__(self, session, key: str) -> None:
        import zenoh

        self.sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(1 << 18))
        self.got: list[tuple[int, str, bytes]] = []
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._stop = False
        self._thread.start()

    def _run(self) -> None:
        got = self.got
        while not self._stop:
            smp = self.sub.recv()
            t = time.perf_counter_ns()
            got.append((t, str(smp.key_expr), smp.payload.to_bytes()))

    def close(self, session) -> None:
        self._stop = True
        session.put(str(self.sub.key_expr).replace("*", "target"), b"")  # wake it
        time.sleep(0.05)
        self._thread.join(timeout=2.0)


def play(fleet: Fleet, endpoint: str | list[str], *, faults=None, drain: float = 1.5) -> dict:
    """Put every round at its time on a session connected to ``endpoint``(s); collect replies.

    ``faults``: ``{"drop": set of (k, j), "delay": {(k, j): rounds}, "dup": set}`` of
    source ``k``'s sample ``j``; the client then answers the node's requests.
    """
    import zenoh

    sys.setswitchinterval(2e-4)
    session = zenoh.open(loopback(connect=[endpoint] if isinstance(endpoint, str) else endpoint))
    pubs = {
        name: session.declare_publisher(
            f"pmol/{FLEET}/{name}/sample",
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
        )
        for name in fleet.names
    }
    rx = Receiver(session, f"pmol/{FLEET}/*/shift")
    rx_echo = Receiver(session, ECHO_KEY)
    req = session.declare_subscriber(f"pmol/{FLEET}/*/request", zenoh.handlers.FifoChannel(4096))
    t_end = time.monotonic() + 20
    while not all(p.matching_status.matching for p in pubs.values()) and time.monotonic() < t_end:
        time.sleep(0.01)
    time.sleep(0.5)  # the echo and every node subscribed (matching says only "some")
    announce(fleet, session)  # every vehicle says it is there, and paced (as at its start)
    time.sleep(0.3)
    sent = np.zeros(fleet.rounds, dtype=np.int64)
    sent_end = np.zeros(fleet.rounds, dtype=np.int64)
    later: dict[int, list] = {}
    resends = 0
    epoch = time.perf_counter() + 0.2
    for m in range(fleet.rounds):
        t = epoch + m * fleet.dt
        d = t - time.perf_counter()
        if d > 0:
            time.sleep(d)  # no spinning: the cores are shared (the stamp is taken after)
        packets = fleet.round_packets(m)
        sent[m] = time.perf_counter_ns()
        for p in packets:
            if faults is None:
                pubs_put(pubs, p)
                continue
            kj = (fleet.names.index(p.key.split("/")[2]), p.i)
            if kj in faults["drop"]:
                continue
            if kj in faults["delay"]:
                later.setdefault(m + faults["delay"][kj], []).append(p)
                continue
            pubs_put(pubs, p)
            if kj in faults["dup"]:
                pubs_put(pubs, p)
        for p in later.pop(m, []):
            pubs_put(pubs, p)
        sent_end[m] = time.perf_counter_ns()
        if faults is not None:
            resends += answer_requests(fleet, req, pubs)
        if m % int(round(1.0 / fleet.dt)) == 0:
            announce(fleet, session)
    t_stop = time.monotonic() + drain
    while time.monotonic() < t_stop:
        if faults is not None:
            resends += answer_requests(fleet, req, pubs)
        time.sleep(0.002)
    rx.close(session)
    rx_echo.close(session)
    for p in pubs.values():
        p.put(b"stop")
    time.sleep(0.1)
    session.close()
    return {
        "sent": sent,
        "sent_end": sent_end,
        "got": list(rx.got),
        "echo": list(rx_echo.got),
        "resends": resends,
    }


def announce(fleet: Fleet, session) -> None:
    """Every vehicle's status, as a vehicle sends it at start and every second: its name and
    its pacing (a source's continues its samples' sequence numbers)."""
    from pmol.live import Sender

    if not hasattr(fleet, "_status_senders"):
        fleet._status_senders = {
            v: fleet.sender_of(v) or Sender(FLEET, v, fleet.keys)
            for v in dict.fromkeys([*fleet.learners, *fleet.names])
        }
    for v, snd in fleet._status_senders.items():
        st = snd.status(time.time(), {"node": v, "pacing": "paced"})
        session.put(st.key, st.payload, attachment=st.attachment)


def pubs_put(pubs, p) -> None:
    pubs[p.key.split("/")[2]].put(p.payload, attachment=p.attachment)


def answer_requests(fleet: Fleet, req, pubs) -> int:
    """Send again what the node asked for (as a vehicle does), flagged resent."""
    from pmol.live import decode

    n = 0
    msg = req.try_recv()
    while msg is not None:
        key = str(msg.key_expr)
        vehicle = key.split("/")[2]
        r = decode("request", msg.payload.to_bytes(), FLEET, vehicle)
        k = fleet.names.index(vehicle)
        f = fleet.batch.sources[k]
        snd = fleet.senders[k]
        for j in range(r.first, min(r.stop, fleet.length)):
            p = snd.sample(j, j * fleet.dt, f.route[j], f.measured[j], f.shift[j], resent=True)
            pubs_put(pubs, p)
            n += 1
        msg = req.try_recv()
    return n


# ------------------------------------------------------------------ analysis
def _pct(x: np.ndarray) -> dict:
    if x.size == 0:
        return {"count": 0}
    p50, p99 = np.percentile(x, [50, 99])
    return {
        "count": int(x.size),
        "p50_us": round(float(p50), 1),
        "p99_us": round(float(p99), 1),
        "max_us": round(float(x.max()), 1),
    }


def analyse_echo(fleet: Fleet, res: dict) -> dict:
    """Latency of every reply: from the put of its round to its arrival."""
    from pmol.live import decode_sample

    sent = res["sent"]
    lat, in_time, rounds = [], 0, []
    seen = set()
    for t, _key, payload in res["echo"]:
        if not payload:
            continue
        name = _payload_vehicle(payload)
        k = fleet.names.index(name)
        _, j, *_ = decode_sample(payload, FLEET, name)
        m = j - fleet.leads[k] + fleet.offset
        if m in seen:
            continue
        seen.add(m)
        rounds.append(m)
        lat.append((t - sent[m]) / 1e3)
        deadline = sent[m + 1] if m + 1 < fleet.rounds else sent[m] + fleet.dt * 1e9
        in_time += int(t < deadline)
    lat = np.asarray(lat)
    return {"latency": _pct(lat), "replies": len(seen), "rounds": fleet.rounds,
            "in_time": in_time, "_lat": lat, "_m": np.asarray(rounds)}  # fmt: skip


def _payload_vehicle(payload: bytes) -> str:
    import msgpack

    return msgpack.unpackb(payload, raw=False, use_list=False)["vehicle"]


def analyse_node(fleet: Fleet, res: dict, *, check_batch: bool = True) -> dict:
    """Latency and timeliness of every shift, and its difference to the batch run's."""
    from pmol.live import decode

    sent = res["sent"]
    per = {v: {"lat": [], "i": [], "in_time": 0, "received": set(), "diff": 0.0}
           for v in fleet.learners}  # fmt: skip
    dup = 0
    for t, key, payload in res["got"]:
        if not payload:
            continue
        vehicle = key.split("/")[2]
        msg = decode("shift", payload, FLEET, vehicle)
        d = per[vehicle]
        if msg.i in d["received"]:
            dup += 1
            continue
        d["received"].add(msg.i)
        m = fleet.needed_round(vehicle, msg.i)
        d["lat"].append((t - sent[m]) / 1e3)
        d["i"].append(msg.i)
        deadline = sent[m + 1] if m + 1 < fleet.rounds else sent[m] + fleet.dt * 1e9
        d["in_time"] += int(t < deadline)
        if check_batch and fleet.batch is not None:
            want = fleet.batch_shift(vehicle)[msg.i]
            d["diff"] = max(d["diff"], float(np.max(np.abs(np.asarray(msg.shift) - want))))
    out = {}
    for v, d in per.items():
        lat = np.asarray(d["lat"])
        out[v] = {
            "latency": _pct(lat),
            "received": len(d["received"]),
            "samples": fleet.length,
            "in_time": d["in_time"],
            "max_diff_batch_m": d["diff"],
            "_lat": lat,
            "_i": np.asarray(d["i"]),
        }
    return {"learners": out, "duplicates": dup}


# ------------------------------------------------------------------ one run
def _ready(p, name) -> None:
    for _ in range(20):  # the first line that says ready (a profiler may speak first)
        line = p.stdout.readline()
        if line.strip() == "ready":
            return
        if not line:
            break
    p.kill()
    raise RuntimeError(f"{name} did not start: {p.stderr.read()[-2000:]}")


def _pipes() -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return dict(stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                env=env)  # fmt: skip


class RssWatch:
    """The resident set size of some processes every ``period`` s, in a thread."""

    def __init__(self, pids: list[int], period: float) -> None:
        self.points: list[tuple[float, list[float]]] = []
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, args=(pids, period), daemon=True)
        self._thread.start()

    def _run(self, pids, period) -> None:
        while not self._stop.wait(period):
            try:
                self.points.append((time.monotonic() - self._t0, [rss_mb(p) for p in pids],
                                    [cpu_s(p) for p in pids]))  # fmt: skip
            except OSError:
                return

    def stop(self) -> list:
        self._stop.set()
        self._thread.join(timeout=2)
        return self.points


def node_run(
    fleet: Fleet,
    *,
    tag: str,
    extra=(),
    partitions: int = 1,
    faults=None,
    with_echo: bool = True,
    watch: float | None = None,
) -> dict:
    """``pmol node learner`` (``partitions`` of them) against the client; its status and stats."""
    procs, eps = [], []
    for part in range(partitions):
        ep = f"tcp/127.0.0.1:{free_port()}"
        out = fleet.dir / f"{tag}-{part}"
        cmd = [sys.executable, "-m", "pmol", "node", "learner", "--scenario", str(fleet.scen),
               "--keys", str(fleet.keys_path), "--endpoint", ep, "--out", str(out), "--quiet",
               "--handshake", "--stats", "--timeout", str(fleet.rounds * fleet.dt + 60),
               *extra]  # fmt: skip
        if partitions > 1:
            cmd += ["--partition", f"{part}/{partitions}"]
        if os.environ.get("BENCH_NODE_PREFIX"):  # e.g. a profiler
            cmd = os.environ["BENCH_NODE_PREFIX"].split() + cmd
        p = subprocess.Popen(cmd, **_pipes())
        _ready(p, "learner")
        procs.append((p, out))
        eps.append(ep)
    echo = None
    if with_echo:
        ep = f"tcp/127.0.0.1:{free_port()}"
        echo = subprocess.Popen(
            [sys.executable, __file__, "--echo", "--endpoint", ep, "--sources",
             str(len(fleet.names))], **_pipes(),
        )  # fmt: skip
        _ready(echo, "echo")
        eps.append(ep)
    rss = RssWatch([p.pid for p, _ in procs], watch) if watch else None
    res = play(fleet, eps, faults=faults)
    rss_points = rss.stop() if rss is not None else []
    echo_stats = ""
    if echo is not None:
        try:
            echo_stats, _ = echo.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            echo.kill()
            echo_stats, _ = echo.communicate()
    statuses, stats = [], []
    for p, out in procs:
        try:
            so, se = p.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            p.kill()
            so, se = p.communicate()
        statuses.append(json.loads((out / "learner_status.json").read_text()))
        stats.append(so)
    ana = analyse_node(fleet, res)
    put = (res["sent_end"] - res["sent"]) / 1e3
    ana.update(load=load(), resends=res["resends"], statuses=statuses, stats_text=stats,
               rss=rss_points, sent=res["sent"], client_put_us=_pct(put))  # fmt: skip
    if echo is not None:
        ana["echo"] = analyse_echo(fleet, res)
        ana["echo"]["stats"] = echo_stats.strip()
    return ana


CALM = {"limit": 3.0, "wait": 30.0}


def calm(limit: float, wait: float) -> float:
    """Wait up to ``wait`` s for the 1-minute load average to fall below ``limit``."""
    wait = min(wait, CALM["wait"])
    t_end = time.monotonic() + wait
    while load() > limit and time.monotonic() < t_end:
        time.sleep(5)
    return load()


def _ratio(node: dict, echo: dict, key: str) -> float | None:
    a, b = node.get(key), echo.get(key)
    return None if not a or not b else round(a / b, 3)


def summarize_run(r: dict, vehicle: str = "target") -> dict:
    """One run's figures: node and echo latency, ratios, timeliness, shedding, batch difference."""
    t, e = r["learners"][vehicle], r["echo"]
    st = r["statuses"][0]
    return {
        "node": t["latency"],
        "echo": e["latency"],
        "ratio_p50": _ratio(t["latency"], e["latency"], "p50_us"),
        "ratio_p99": _ratio(t["latency"], e["latency"], "p99_us"),
        "in_time": t["in_time"],
        "received": t["received"],
        "samples": t["samples"],
        "echo_in_time": e["in_time"],
        "echo_rounds": e["rounds"],
        "max_diff_batch_m": t["max_diff_batch_m"],
        "shed_sources": st["shed"]["sources"],
        "shed_messages": st["shed"]["messages"],
        "shed_events": st["shed"]["events"],
        "node_published": sum(v["published"] for v in st["learners"].values()),
        "withheld": sum(v["withheld_by_guard"] for v in st["learners"].values()),
        "guard": _guard_brief(st.get("guard")),
        "stages_us": st["stages_us"],
        "load": r["load"],
    }


def _guard_brief(g: dict | None) -> dict:
    """The node's guard: its kind and, for the physics guard, the target's counts."""
    if not g:
        return {}
    out = {"kind": g.get("kind")}
    v = g.get("vehicles", {}).get("target")
    if v:
        out.update({k: v[k] for k in ("checked", "repaired", "binding", "infeasible",
                                     "breaches", "envelope")})  # fmt: skip
    return out


def config_runs(
    n: int, rate: float, duration: float, reps: int, tmp: Path, *, alone: bool = False
) -> dict:
    """``reps`` runs of ``n`` sources at ``rate`` Hz (node and echo together in each).

    ``alone``: also ``reps`` runs of the node without the echo (the echo takes the same
    samples out of Zenoh too: at 32 and 64 sources at 500 Hz the two together are more
    than this machine's two shared cores carry, and the node's timeliness is its own).
    """
    fleet = Fleet(scenario(n, 1.0 / rate, duration), tmp / f"{n}x{int(rate)}")
    runs = []
    solo = []
    for rep in range(reps):
        calm(3.0, 60.0)
        if alone:
            a = node_run(fleet, tag=f"a{rep}", with_echo=False)
            solo.append(summarize_alone(a))
            calm(3.0, 60.0)
        r = node_run(fleet, tag=f"r{rep}")
        runs.append(summarize_run(r))
        keys = ("ratio_p50", "ratio_p99", "in_time", "received", "load")
        brief = {k: runs[-1][k] for k in keys}
        print(json.dumps({"sources": n, "rate": rate, "rep": rep, **brief}), flush=True)
    med = {
        k: float(np.median([x[k] for x in runs if x[k] is not None]))
        for k in ("ratio_p50", "ratio_p99")
        if any(x[k] is not None for x in runs)
    }
    out = {"sources": n, "rate_hz": rate, "samples": fleet.length, "runs": runs, **med}
    if solo:
        out["alone"] = solo
    return out


def summarize_alone(r: dict) -> dict:
    """A run of the node without the echo: its timeliness, what it shed, its stages."""
    t = r["learners"]["target"]
    st = r["statuses"][0]
    return {
        "node": t["latency"],
        "in_time": t["in_time"],
        "received": t["received"],
        "samples": t["samples"],
        "node_published": sum(v["published"] for v in st["learners"].values()),
        "shed_sources": st["shed"]["sources"],
        "shed_messages": st["shed"]["messages"],
        "shed_events": st["shed"]["events"],
        "max_diff_batch_m": t["max_diff_batch_m"],
        "client_put_us": r["client_put_us"],
        "load": r["load"],
    }


# ------------------------------------------------------------------ partition, faults
def partition_run(n: int, relays: int, rate: float, duration: float, nodes: int, tmp: Path):
    """Several targets (``relays`` relays and the target) over ``nodes`` learner nodes."""
    fleet = Fleet(scenario(n, 1.0 / rate, duration, relays=relays), tmp / "partition")
    calm(3.0, 60.0)
    r = node_run(fleet, tag="part", partitions=nodes, with_echo=False)
    per = {}
    for v, d in r["learners"].items():
        per[v] = {k: d[k] for k in ("received", "samples", "in_time", "max_diff_batch_m")}
        per[v]["latency"] = d["latency"]
    return {
        "sources": n,
        "relays": relays,
        "rate_hz": rate,
        "nodes": nodes,
        "served": [st["serves"] for st in r["statuses"]],
        "other_partition_messages": [st["other_partition_messages"] for st in r["statuses"]],
        "learners": per,
        "load": r["load"],
    }


def fault_plan(fleet: Fleet, seed: int = 3) -> dict:
    """Lost, late (reordered) and duplicated samples, spread over every source and the flight."""
    rng = np.random.default_rng(seed)
    n, N = len(fleet.names), fleet.length
    pick = lambda count: {(int(rng.integers(n)), int(j)) for j in rng.integers(5, N - 5, count)}  # noqa: E731
    drop, late, dup = pick(N // 40), pick(N // 40), pick(N // 40)
    late -= drop
    dup -= drop | late
    return {"drop": drop, "delay": {kj: int(rng.integers(1, 4)) for kj in late}, "dup": dup}


def faults_run(n: int, rate: float, duration: float, tmp: Path) -> dict:
    """Faults over Zenoh, answered on request: every shift must equal the batch run's."""
    fleet = Fleet(scenario(n, 1.0 / rate, duration), tmp / "faults")
    plan = fault_plan(fleet)
    calm(3.0, 60.0)
    r = node_run(fleet, tag="faults", faults=plan, with_echo=False)
    t = r["learners"]["target"]
    st = r["statuses"][0]
    return {
        "sources": n,
        "rate_hz": rate,
        "samples": fleet.length,
        "lost": len(plan["drop"]),
        "late": len(plan["delay"]),
        "duplicated": len(plan["dup"]),
        "resent_by_client": r["resends"],
        "requests": sum(v["requests"] for v in st["sources"].values()),
        "received": t["received"],
        "in_time": t["in_time"],
        "max_diff_batch_m": t["max_diff_batch_m"],
        "learner_drops": st["drops"]["by_reason"],
        "load": r["load"],
    }


# ------------------------------------------------------------------ endurance
def endurance_run(n: int, rate: float, minutes: float, tmp: Path) -> dict:
    """A long flight: the node's memory every 5 s, latency per minute (node and echo)."""
    os.environ.setdefault("PMOL_MEMORY_BUDGET", str(64 * 2**30))  # a check of batch runs only
    fleet = Fleet(scenario(n, 1.0 / rate, minutes * 60.0), tmp / "endurance", signed=False)
    calm(3.0, 60.0)
    r = node_run(fleet, tag="endurance", watch=5.0)
    sent = r["sent"]
    per_round = int(round(60.0 / fleet.dt))
    node_lat, node_m = r["learners"]["target"]["_lat"], r["learners"]["target"]["_i"]
    echo_lat, echo_m = r["echo"]["_lat"], r["echo"]["_m"] - fleet.offset
    minutes_out = []
    n_min = int(fleet.length // per_round)  # whole minutes only
    for k in range(n_min):
        nl = node_lat[(node_m >= k * per_round) & (node_m < (k + 1) * per_round)]
        el = echo_lat[(echo_m >= k * per_round) & (echo_m < (k + 1) * per_round)]
        if nl.size < 10 or el.size < 10:
            continue
        minutes_out.append({
            "minute": k + 1,
            "node_p50_us": round(float(np.percentile(nl, 50)), 1),
            "node_p99_us": round(float(np.percentile(nl, 99)), 1),
            "echo_p50_us": round(float(np.percentile(el, 50)), 1),
            "echo_p99_us": round(float(np.percentile(el, 99)), 1),
        })  # fmt: skip
    rss = [(round(t, 1), round(v[0], 2)) for t, v, _ in r["rss"]]
    after = [v for t, v in rss if t >= 60.0]
    t = r["learners"]["target"]
    del sent
    return {
        "sources": n,
        "rate_hz": rate,
        "minutes": minutes,
        "samples": fleet.length,
        "received": t["received"],
        "in_time": t["in_time"],
        "rss_mb": rss,
        "rss_growth_mb_after_first_minute": round(max(after) - after[0], 2) if after else None,
        "minutes_latency": minutes_out,
        "p99_last_over_first": _last_over_first(minutes_out, "node_p99_us"),
        "echo_p99_last_over_first": _last_over_first(minutes_out, "echo_p99_us"),
        "shed_sources": r["statuses"][0]["shed"]["sources"],
        "load": r["load"],
    }  # fmt: skip


def _last_over_first(minutes: list[dict], key: str) -> float | None:
    if len(minutes) < 2:
        return None
    return round(minutes[-1][key] / minutes[0][key], 3)


# ------------------------------------------------------------------ in-process parts
def streaming_step(n: int, rounds: int = 2000) -> dict:
    """One round of ``n`` sources through the learner's streaming step, batched and not (us)."""
    import timeit

    from pmol.live import LearnerNode, development_keys, live_names
    from pmol.scenario import parse_scenario
    from pmol.transfer import StreamingLearner

    sc = parse_scenario(scenario(n, 0.002, rounds * 0.004))
    node = LearnerNode(sc, development_keys(FLEET, live_names(sc)))
    L = node._learners[-1].streaming
    alone = StreamingLearner([StreamingTerm_copy(t) for t in L.terms], L.max_shift, batched=False)
    h, s = (0.01, -0.02, 0.03), (0.0, 0.0, 0.0)
    out = {"sources": n}
    for name, learner in (("batched", L), ("per_source", alone)):

        def rnd(learner=learner):
            for k in range(n):
                learner.push_values(k, h, s)

        t = min(timeit.repeat(rnd, number=max(1, rounds // 10), repeat=5)) / max(1, rounds // 10)
        out[f"{name}_us_per_round"] = round(t * 1e6, 2)
    out["speedup"] = round(out["per_source_us_per_round"] / out["batched_us_per_round"], 2)
    return out


def StreamingTerm_copy(term):
    """A fresh term of the same design (its own state)."""
    from pmol.transfer import StreamingTerm

    return StreamingTerm(term.filters, term.available)


def virtual_faults() -> dict:
    """Every fault of the link on a virtual clock, the learner restarted mid-flight: the
    shifts it published (by both learners) equal the batch run's."""
    import logging

    from pmol.live import Fault, FaultPlan, decode, parse_key, virtual_fleet
    from pmol.scenario import parse_scenario, run_scenario

    logging.getLogger("pmol.live").setLevel(logging.ERROR)  # the faults are the point here
    data = scenario(4, 0.01, 6.0)
    sc = parse_scenario(data)
    raw = np.clip(run_scenario(sc).learned.raw, -5.0, 5.0)
    faults = [
        Fault("drop", vehicle="source0", indices=range(100, 104)),
        Fault("delay", vehicle="source1", indices=[150, 151], seconds=0.05),
        Fault("duplicate", vehicle="source2", indices=range(200, 210)),
        Fault("silence", vehicle="source3", message=None, times=(3.0, 3.4)),
    ]
    fleet = virtual_fleet(sc, faults=FaultPlan(faults), epoch=1.0, max_speed=100, max_accel=1e5)
    fleet.bus.keep_published = True
    fleet.bus.call_at(2.2, lambda bus: fleet.kill_learner())
    fleet.bus.call_at(2.5, lambda bus: fleet.new_learner())
    fleet.run(until=12.0)
    diff, seen = 0.0, set()
    for p in fleet.bus.published:
        parsed = parse_key(p.key)
        if parsed and parsed[2] == "shift":
            m = decode("shift", p.payload, FLEET, "target")
            seen.add(m.i)
            diff = max(diff, float(np.max(np.abs(np.asarray(m.shift) - raw[m.i]))))
    tgt = fleet.target.status()
    return {
        "faults": [
            "4 lost",
            "2 late (reordered)",
            "10 duplicated",
            "0.4 s silent source",
            "learner killed at 2.2 s, restarted at 2.5 s",
        ],  # fmt: skip
        "shifts": len(seen),
        "samples": int(raw.shape[0]),
        "max_diff_batch_m": diff,
        "target": {
            k: tgt[k]
            for k in (
                "shifts_applied",
                "flown_without_shift",
                "held",
                "decayed",
                "zeroed",
                "recoveries",
            )
        },  # fmt: skip
    }


# ------------------------------------------------------------------ report
def criteria(res: dict) -> list[dict]:
    """The issue's done criteria, each measured and judged."""
    grid = {(c["sources"], c["rate_hz"]): c for c in res["grid"]}
    out = []

    def ratio_row(n, rate):
        c = grid.get((n, rate))
        if c is None:
            return None
        ok = c.get("ratio_p50", 9) <= 1.5 and c.get("ratio_p99", 9) <= 1.5
        return {"criterion": f"{n} source(s) at {rate:g} Hz: p50 and p99 at most 1.5x the echo's",
                "measured": f"p50 {c.get('ratio_p50')}x, p99 {c.get('ratio_p99')}x (median of "
                f"{len(c['runs'])} runs)", "ok": bool(ok)}  # fmt: skip

    for n, rate in ((1, 100.0), (16, 500.0)):
        row = ratio_row(n, rate)
        if row:
            out.append(row)
    c = grid.get((32, 500.0))
    if c:
        runs = c.get("alone") or c["runs"]
        frac = [r["in_time"] / r["samples"] for r in runs]
        out.append({"criterion": "32 sources at 500 Hz: at least 99 % of shifts in time",
                    "measured": ", ".join(f"{100 * f:.2f} %" for f in frac)
                    + (" (node alone)" if c.get("alone") else ""),
                    "ok": bool(np.median(frac) >= 0.99)})  # fmt: skip
    c = grid.get((64, 500.0))
    if c:
        runs = c["runs"] + c.get("alone", [])
        lost = [r["samples"] - r["received"] for r in runs]
        shed = [len(r["shed_sources"]) for r in runs]
        out.append({"criterion": "64 sources at 500 Hz: no shift lost silently, shedding counted",
                    "measured": f"shifts not received {lost}, sources shed {shed} (each named "
                    "with its messages, time and reason in the node's status)",
                    "ok": all(x == 0 for x in lost)})  # fmt: skip
    e = res.get("endurance")
    if e:
        ok = (e["rss_growth_mb_after_first_minute"] or 0) < 5.0 and (
            e["p99_last_over_first"] or 9) <= 1.2  # fmt: skip
        out.append({"criterion": f"{e['minutes']:g} minutes at {e['rate_hz']:g} Hz: memory growth "
                    "under 5 MB after warm-up, last minute's p99 within 1.2x of the first's",
                    "measured": f"{e['rss_growth_mb_after_first_minute']} MB, p99 last/first "
                    f"{e['p99_last_over_first']} (echo {e['echo_p99_last_over_first']})",
                    "ok": bool(ok)})  # fmt: skip
    f, v = res.get("faults"), res.get("virtual_faults")
    if f and v:
        ok = f["max_diff_batch_m"] <= 1e-9 and f["received"] == f["samples"]
        ok = ok and v["max_diff_batch_m"] <= 1e-9 and v["shifts"] == v["samples"]
        out.append({"criterion": "live equals batch to 1e-9 m with faults interleaved",
                    "measured": f"Zenoh {f['max_diff_batch_m']:.2g} m ({f['received']}/"
                    f"{f['samples']} shifts), virtual clock {v['max_diff_batch_m']:.2g} m "
                    f"({v['shifts']}/{v['samples']})", "ok": bool(ok)})  # fmt: skip
    return out


def _grid_table(grid: list[dict]) -> list[str]:
    lines = [
        "| sources | rate | runs | node p50 / p99 (us) | echo p50 / p99 (us) | ratio p50 | "
        "ratio p99 | in time (node) | in time (echo) | received | shed | max diff batch | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c in grid:
        for k, r in enumerate(c["runs"]):
            n, e = r["node"], r["echo"]
            lines.append(
                f"| {c['sources']} | {c['rate_hz']:g} Hz | {k + 1}/{len(c['runs'])} | "
                f"{n.get('p50_us', '-')} / {n.get('p99_us', '-')} | "
                f"{e.get('p50_us', '-')} / {e.get('p99_us', '-')} | {r['ratio_p50']} | "
                f"{r['ratio_p99']} | {r['in_time']}/{r['samples']} | "
                f"{r['echo_in_time']}/{r['echo_rounds']} | {r['received']} | "
                f"{len(r['shed_sources'])} | {r['max_diff_batch_m']:.1e} | {r['load']} |"
            )
    return lines


def _stage_table(grid: list[dict]) -> list[str]:
    from pmol.live import STAGES

    lines = ["| sources x rate | " + " | ".join(STAGES) + " |",
             "|---|" + "---|" * len(STAGES)]  # fmt: skip
    for c in grid:
        st = c["runs"][0]["stages_us"]
        cells = [f"{st[s].get('p50', 0):.1f} / {st[s].get('p99', 0):.0f}" if st[s].get("count")
                 else "-" for s in STAGES]  # fmt: skip
        lines.append(f"| {c['sources']} x {c['rate_hz']:g} Hz | " + " | ".join(cells) + " |")
    return lines


def markdown(res: dict) -> str:
    lines = [
        "# Live learner node against the bare Zenoh echo",
        "",
        f"`python benchmarks/bench_live.py{' --quick' if res['quick'] else ''}`, "
        f"{res['when']}, {res['machine']}. The client plays every source and learning "
        "vehicle through one Zenoh session; the bare echo (a Python peer taking the same "
        "samples out of a channel, one reply per round) and `pmol node learner` receive the "
        "same puts at the same time, so each ratio compares the two under the same load. "
        "Latency: from the put of the round a shift needs to its arrival; *in time*: before "
        "the next round was put. Loads are the 1-minute load average of the machine (shared "
        "with other sessions; the benchmark waits up to a minute for it to fall below 3).",
        "",
        "## Done criteria",
        "",
        "| criterion | measured | met |",
        "|---|---|---|",
    ]
    lines += [f"| {c['criterion']} | {c['measured']} | {'yes' if c['ok'] else 'NO'} |"
              for c in res["criteria"]]  # fmt: skip
    lines += ["", "## Latency, node against echo, every run", "", *_grid_table(res["grid"])]
    alone = [(c, r) for c in res["grid"] for r in c.get("alone", [])]
    if alone:
        lines += ["", "## The node alone (no echo beside it), 32 and 64 sources at 500 Hz", "",
                  "| sources | node p50 / p99 (us) | in time | received | shed | client put p50 / "
                  "p99 (us) | load |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for c, r in alone:
            n, cp = r["node"], r["client_put_us"]
            lines.append(
                f"| {c['sources']} | {n.get('p50_us')} / {n.get('p99_us')} | {r['in_time']}/"
                f"{r['samples']} | {r['received']} | {len(r['shed_sources'])} | "
                f"{cp.get('p50_us')} / {cp.get('p99_us')} | {r['load']} |"
            )
    lines += ["", "## Where the node's time goes (first run of each; p50 / p99 us per sample "
              "or shift; `round` is the node's part of the latency)", "",
              *_stage_table(res["grid"])]  # fmt: skip
    lines += ["", "## The physics guard live (the target's shifts, first run of each)", "",
              "| sources x rate | guard | checked | repaired | binding | infeasible | breaches "
              "| guard stage p50 / p99 (us) |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for c in res["grid"]:
        r = c["runs"][0]
        g, gs = r.get("guard") or {}, r["stages_us"].get("guard", {})
        lines.append(
            f"| {c['sources']} x {c['rate_hz']:g} Hz | {g.get('kind', '-')} | "
            f"{g.get('checked', '-')} | {g.get('repaired', '-')} | "
            f"{', '.join(f'{k} {v}' for k, v in (g.get('binding') or {}).items()) or '-'} | "
            f"{g.get('infeasible', '-')} | {g.get('breaches', '-')} | "
            f"{gs.get('p50', 0):.1f} / {gs.get('p99', 0):.0f} |"
        )
    env = next((r["guard"].get("envelope") for c in res["grid"] for r in c["runs"]
                if (r.get("guard") or {}).get("envelope")), None)  # fmt: skip
    if env:
        lines += ["", f"Envelope: {env}."]
    shed = [(c, r) for c in res["grid"] for r in c["runs"] + c.get("alone", [])
            if r["shed_events"]]  # fmt: skip
    if shed:
        lines += ["", "## Load shed", ""]
        for c, r in shed:
            for ev in r["shed_events"]:
                names = ev["sources"]
                which = ", ".join(names) if len(names) <= 4 else f"{names[0]} ... {names[-1]}"
                lines.append(
                    f"- {c['sources']} sources at {c['rate_hz']:g} Hz: behind for {ev['busy_s']} s "
                    f"(samples {ev.get('lag_s', 0)} s late; handled {ev['handled_per_s']} "
                    f"samples/s of {ev['arriving_per_s']} arriving), shed {len(names)} ({which}), "
                    f"kept {ev['kept']}; {r['shed_messages']} messages skipped in the run"
                )
    for key, title in (("partition", "Several targets over several learner nodes"),
                       ("faults", "Faults over Zenoh"), ("virtual_faults", "Faults, virtual clock"),
                       ("endurance", "Endurance")):  # fmt: skip
        if res.get(key):
            lines += ["", f"## {title}", "", "```json", json.dumps(_brief(res[key]), indent=1),
                      "```"]  # fmt: skip
    if res.get("streaming"):
        lines += [
            "",
            "## The streaming step alone (this process, us per round of all sources)",
            "",
            "| sources | batched | one chain per source | speed-up |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {s['sources']} | {s['batched_us_per_round']} | "
            f"{s['per_source_us_per_round']} | {s['speedup']}x |"
            for s in res["streaming"]
        ]
    if res.get("notes"):
        lines += ["", res["notes"]]
    return "\n".join(lines) + "\n"


def _brief(d: dict) -> dict:
    out = dict(d)
    if "rss_mb" in out:
        rss = out["rss_mb"]
        out["rss_mb"] = rss[:: max(1, len(rss) // 12)] + rss[-1:]
    return out


def _clean(obj):
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the CI-sized run (about a minute)")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument("--only", default=None, help="comma-separated parts: grid, partition, "
                    "faults, endurance, streaming")  # fmt: skip
    ap.add_argument("--reps", type=int, default=None)
    ap.add_argument("--minutes", type=float, default=None, help="endurance flight (default 10)")
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    ap.add_argument("--sources", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.echo:
        return echo_main(args)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parts = set(args.only.split(",")) if args.only else {
        "grid", "partition", "faults", "endurance", "streaming"}  # fmt: skip
    quick = args.quick
    if quick:
        CALM["wait"] = 0.0  # CI: no waiting for a quieter machine
    reps = args.reps or (1 if quick else 3)
    res: dict = {"quick": quick, "when": time.strftime("%Y-%m-%d %H:%M"),
                 "machine": f"{os.cpu_count()} cores, {platform.python_implementation()} "
                 f"{platform.python_version()}", "grid": []}  # fmt: skip
    grid = [(1, 100.0), (4, 500.0)] if quick else [
        (n, r) for r in (100.0, 500.0) for n in (1, 4, 16, 32, 64)]  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        tmp = Path(tmp)
        if "grid" in parts:
            for n, rate in grid:
                dur = (1.5 if quick else 4.0) if rate == 100.0 else (1.0 if quick else 3.0)
                alone = rate == 500.0 and n >= 32
                res["grid"].append(config_runs(n, rate, dur, reps, tmp, alone=alone))
        if "partition" in parts and not quick:
            res["partition"] = partition_run(64, 8, 500.0, 3.0, 2, tmp)
        if "faults" in parts:
            res["faults"] = faults_run(4, 100.0, 1.5 if quick else 5.0, tmp)
            res["virtual_faults"] = virtual_faults()
        if "endurance" in parts and not quick:
            res["endurance"] = endurance_run(16, 500.0, args.minutes or 10.0, tmp)
    if "streaming" in parts:
        res["streaming"] = [streaming_step(n, 200 if quick else 2000) for n in (1, 16, 64)]
    res["criteria"] = criteria(res)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = "live_quick" if quick else "live"
    (out / f"{name}.json").write_text(json.dumps(_clean(res), indent=1) + "\n")
    (out / f"{name}.md").write_text(markdown(res))
    print(markdown(res))
    return None


if __name__ == "__main__":
    main()
