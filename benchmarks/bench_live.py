"""Benchmark: the live link's latency, the learner's time per sample, memory over an hour.

Run ``python benchmarks/bench_live.py`` (``--quick`` for a short run; results in
``benchmarks/results/live/``). Three parts:

1. End-to-end latency, source sample published -> target shift received, at 100 Hz and
   500 Hz with 1, 4 and 16 sources. Every run is three processes on 127.0.0.1: the real
   learner (``pmol node learner``), the real target (``pmol node vehicle --name
   target``, flying its simulator in real time) and a source emulator publishing the
   sources' signed samples at their times (the batch flights of the sources, so that no
   source simulator competes for the CPU). The latency of shift ``i`` is counted from the
   publication of the last source sample it needs (``i + lead``). In the same run, Zenoh's
   raw round trip (a 120-byte payload and a 32-byte attachment, ping -> echo -> pong,
   two processes, at the same rate) is measured: the live path is two hops, as a round
   trip is.
2. The learner's time per source sample (its own counters: gate, reorder window, the
   streaming filters, encoding and signing the shift), and the streaming filters alone
   in this process (:class:`pmol.transfer.streaming.StreamingLearner`).
3. Memory of a one-hour flight at 100 Hz on a virtual clock
   (:func:`pmol.live.fleet.virtual_fleet`: learner, target and source in this process):
   the resident set size every five virtual minutes.

The machine is shared: the load average is recorded beside the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import tomli_w

OUT = Path(__file__).resolve().parent / "results" / "live"
A = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
B = {"num": [36.0], "den": [1.0, 7.2, 36.0]}


def scenario(n_sources: int, dt: float, duration: float) -> dict:
    """A target learning from ``n_sources`` sources of other dynamics, scales and starts."""
    rng = np.random.default_rng(n_sources)
    seg = 1.5
    n_seg = max(2, int(round(duration / seg)))
    wp = np.cumsum(rng.uniform(-1.0, 1.0, (n_seg + 1, 3)), axis=0)
    vehicles = {"B": {ax: B for ax in "xyz"}}
    sources = []
    for k in range(n_sources):
        wn = 3.5 + 3.0 * k / max(1, n_sources - 1)
        vehicles[f"A{k}"] = {
            ax: {"num": [wn**2], "den": [1.0, 2 * 0.45 * wn, wn**2]} for ax in "xyz"
        }
        sources.append(
            {
                "vehicle": f"A{k}",
                "scale": [float(x) for x in rng.choice([-2.0, -1.0, 0.5, 1.0, 2.0], 3)],
                "start": [float(x) for x in rng.uniform(-20, 20, 3)],
                "lead": 1,
                "weight": 1.0 / n_sources,
            }
        )
    return {
        "name": f"bench-{n_sources}",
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
        "limits": {"max_shift": 5.0},
    }


def load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


# ------------------------------------------------------------------ child processes
def emulate(args) -> None:
    """The sources: publish every source's signed samples at their times (a child)."""
    from pmol.live.auth import load_keys
    from pmol.live.link import Sender
    from pmol.live.transport import ZenohTransport, loopback_config
    from pmol.scenario import load_scenario, run_scenario, source_name

    sys.setswitchinterval(2e-4)  # as the nodes (pmol.live.launch)
    sc = load_scenario(args.scenario)
    keys = load_keys(args.keys)
    batch = run_scenario(sc)
    # BLOCK: one session sends every source's sample at once (a vehicle sends one per
    # sample, and sends lost ones again on request, which the emulator does not)
    link = ZenohTransport(
        loopback_config(connect=[args.endpoint], listen=[args.listen]), congestion="block"
    )
    names = [source_name(sc, k) for k in range(len(sc.sources))]
    senders = [Sender("pmol", n, keys) for n in names]
    flights = [(f.route.tolist(), f.measured.tolist(), f.shift.tolist()) for f in batch.sources]
    keys_ = [f"pmol/pmol/{n}/sample" for n in names]
    link.declare(keys_)
    t_end = time.monotonic() + 30
    while not all(link.matched(k) for k in keys_) and time.monotonic() < t_end:
        time.sleep(0.01)
    print("ready", flush=True)
    epoch = float(sys.stdin.readline())
    N = len(flights[0][0])
    sent = np.full((len(names), N), np.nan)
    dt = sc.dt
    lead = sc.sources[0].lead
    for j in range(N):
        t = epoch + (j - lead) * dt
        while True:
            d = t - time.time()
            if d <= 0:
                break
            time.sleep(d if d > 0.002 else 0)  # spin the last 2 ms: publish on time
        # sign every source's sample first, then put them back to back (16 vehicles
        # publish at the same instant; the puts only queue for Zenoh's transmit thread)
        now = time.time()
        pkts = [
            snd.sample(j, now, ref[j], pos[j], sh[j])
            for snd, (ref, pos, sh) in zip(senders, flights, strict=True)
        ]
        for k, pkt in enumerate(pkts):
            link.publish(pkt)
            sent[k, j] = time.monotonic()
    # the raw round trip, at the same rate, with an echo process connected to us
    rtt = []
    got = threading.Event()
    stamp = {}

    def pong(key, payload, att):
        stamp["t"] = time.monotonic()
        got.set()

    link.subscribe("bench/pong", pong)
    from pmol.live.link import Packet

    time.sleep(0.3)
    ping = Packet("bench/ping", b"x" * 120, b"y" * 32, "ping")
    for _ in range(args.pings):
        got.clear()
        t0 = time.monotonic()
        link.publish(ping)
        if got.wait(1.0):
            rtt.append(stamp["t"] - t0)
        time.sleep(max(0.0, dt - (time.monotonic() - t0)))
    link.publish(Packet("bench/ping", b"stop", b"", "ping"))
    time.sleep(0.2)
    link.close()
    Path(args.result).write_text(
        json.dumps({"sent": {n: sent[k].tolist() for k, n in enumerate(names)}, "rtt": rtt})
    )


def echo(args) -> None:
    """Zenoh's raw round trip: republish every ping as a pong (a child)."""
    import queue

    from pmol.live.link import Packet
    from pmol.live.transport import ZenohTransport, loopback_config

    link = ZenohTransport(loopback_config(connect=[args.endpoint]))
    q: queue.SimpleQueue = queue.SimpleQueue()
    link.subscribe("bench/ping", lambda k, p, a: q.put((p, a)))
    link.declare(["bench/pong"])
    print("ready", flush=True)
    while True:
        p, a = q.get()
        if p == b"stop":
            break
        link.publish(Packet("bench/pong", p, a or b"", "pong"))
    link.close()


# ------------------------------------------------------------------ part 1
def _ready(p, name):
    line = p.stdout.readline()
    if line.strip() != "ready":
        raise RuntimeError(f"{name} did not start: {p.stderr.read()[-2000:]}")


def latency_run(n_sources: int, rate: float, duration: float, tmp: Path) -> dict:
    from pmol.live.auth import write_keys
    from pmol.live.demo import free_port
    from pmol.live.latency import end_to_end, summarize
    from pmol.live.learner import live_names
    from pmol.scenario import parse_scenario

    dt = 1.0 / rate
    data = scenario(n_sources, dt, duration)
    sc = parse_scenario(data)
    d = tmp / f"{int(rate)}hz_{n_sources}"
    d.mkdir(parents=True)
    scen = d / "s.toml"
    scen.write_text(tomli_w.dumps(data))
    keys = write_keys(d / "k.toml", live_names(sc))
    ep, ep_src = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    pipes = dict(
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    node = [sys.executable, "-m", "pmol", "node"]
    common = [
        "--scenario",
        str(scen),
        "--keys",
        str(keys),
        "--endpoint",
        ep,
        "--out",
        str(d),
        "--quiet",
        "--timeout",
        str(duration + 60),
    ]
    learner = subprocess.Popen(node + ["learner", *common, "--handshake"], **pipes)
    _ready(learner, "learner")
    target = subprocess.Popen(
        node
        + [
            "vehicle",
            *common,
            "--name",
            "target",
            "--start-at",
            "stdin",
            "--timing",
            "--max-speed",
            "100",
            "--max-accel",
            "100000",
            "--wait",
            repr(dt / 2),
        ],
        **pipes,
    )
    pings = int(min(2000, duration * rate))
    emu = subprocess.Popen(
        [
            sys.executable,
            __file__,
            "--emulate",
            "--scenario",
            str(scen),
            "--keys",
            str(keys),
            "--endpoint",
            ep,
            "--listen",
            ep_src,
            "--result",
            str(d / "emu.json"),
            "--pings",
            str(pings),
        ],
        **pipes,
    )
    _ready(target, "target")
    _ready(emu, "emulator")
    echo_p = subprocess.Popen([sys.executable, __file__, "--echo", "--endpoint", ep_src], **pipes)
    _ready(echo_p, "echo")
    epoch = time.time() + 1.0
    for p in (target, emu):
        p.stdin.write(f"{epoch!r}\n")
        p.stdin.flush()
    for name, p in (("emulator", emu), ("echo", echo_p), ("target", target), ("learner", learner)):
        try:
            _, err = p.communicate(timeout=duration + 90)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
        if p.returncode not in (0, 1):
            raise RuntimeError(f"{name} exited {p.returncode}: {err[-2000:]}")
    emu_res = json.loads((d / "emu.json").read_text())
    timing = json.loads((d / "target_timing.json").read_text())
    received = {int(i): t for i, t in timing["shift_received"].items()}
    leads = {n: 1 for n in emu_res["sent"]}
    lat = end_to_end(emu_res["sent"], received, leads)
    lat_first = end_to_end(emu_res["sent"], received, leads, since="first")
    learner_st = json.loads((d / "learner_status.json").read_text())
    target_st = json.loads((d / "target_status.json").read_text())
    rtt = np.asarray(emu_res["rtt"])
    N = len(next(iter(emu_res["sent"].values())))
    return {
        "rate_hz": rate,
        "sources": n_sources,
        "samples": N,
        "latency": summarize(lat),
        "latency_from_first": summarize(lat_first),
        "zenoh_round_trip": summarize(rtt),
        "shifts_received": len(received),
        "shifts_in_time": target_st["shifts_applied"],
        "learner_time_per_sample_us": learner_st["learn_time_us"],
        "learner_robust_filter": learner_st["robust_filter"]["target"],
        "learner_drops": learner_st["drops"]["by_reason"],
        "target_drops": target_st["drops"]["by_reason"],
        "load_average": load(),
    }


# ------------------------------------------------------------------ part 2
def streaming_time(n_sources: int, dt: float, n: int = 3000) -> dict:
    """The streaming filters alone: time per source sample (median of 3 runs, us)."""
    from pmol.live.auth import development_keys
    from pmol.live.learner import LearnerNode, live_names
    from pmol.scenario import parse_scenario

    sc = parse_scenario(scenario(n_sources, dt, n * dt))
    h = 0.01 * np.ones(3)
    s = np.zeros(3)
    runs = []
    for _ in range(3):
        node = LearnerNode(sc, development_keys("pmol", live_names(sc)))
        L = node._learners[-1].streaming
        t0 = time.perf_counter()
        for _ in range(n):
            for k in range(n_sources):
                L.push(k, h, s)
        runs.append((time.perf_counter() - t0) / (n * n_sources))
    return {"sources": n_sources, "us_per_source_sample": round(float(np.median(runs)) * 1e6, 2)}


# ------------------------------------------------------------------ part 3
def rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def memory_hour(hours: float) -> dict:
    from pmol.live.fleet import virtual_fleet
    from pmol.scenario import parse_scenario

    data = scenario(1, 0.01, hours * 3600.0)
    sc = parse_scenario(data)
    fleet = virtual_fleet(sc, max_speed=100.0, max_accel=1e5, epoch=1.0)
    points = []
    period = 300.0 if hours >= 0.5 else 60.0

    def probe(bus):
        points.append(
            {
                "virtual_s": round(bus.now - 1.0, 1),
                "rss_mb": round(rss_mb(), 1),
                "samples_learned": fleet.learner._learners[-1].emitted,
            }
        )
        if bus.now < hours * 3600.0:
            bus.call_at(bus.now + period, probe)

    fleet.bus.call_at(1.0, probe)
    tic = time.perf_counter()
    fleet.run()
    wall = time.perf_counter() - tic
    probe(fleet.bus)
    st = fleet.learner.status()
    return {
        "virtual_hours": hours,
        "samples": fleet.target.length,
        "wall_s": round(wall, 1),
        "rss": points,
        "rss_growth_mb_after_first_5_min": round(points[-1]["rss_mb"] - points[1]["rss_mb"], 1)
        if len(points) > 1
        else None,
        "learner_time_per_sample_us": st["learn_time_us"],
        "target_done": fleet.target.done,
        "load_average": load(),
    }


# ------------------------------------------------------------------ report
def _ms(d: dict, key: str, digits: int = 3) -> str:
    x = d.get(key)
    return "-" if x is None else f"{x:.{digits}f} ms"


def _table(rows: list[dict]) -> list[str]:
    lines = [
        "| rate | sources | shifts in time / received / samples | latency p50 | p99 | max | "
        "from first p50 | p99 | Zenoh RTT p50 | p99 | max | learner/sample p50 | p99 | "
        "load (1 min) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        la, z, ln = r["latency"], r["zenoh_round_trip"], r["learner_time_per_sample_us"]
        lf = r.get("latency_from_first", {})
        lines.append(
            f"| {r['rate_hz']:g} Hz | {r['sources']} | {r['shifts_in_time']} / "
            f"{r['shifts_received']} / {r['samples']} | "
            f"{_ms(la, 'p50_ms')} | {_ms(la, 'p99_ms')} | {_ms(la, 'max_ms', 2)} | "
            f"{_ms(lf, 'p50_ms')} | {_ms(lf, 'p99_ms')} | "
            f"{_ms(z, 'p50_ms')} | {_ms(z, 'p99_ms')} | {_ms(z, 'max_ms', 2)} | "
            f"{ln.get('p50', float('nan')):.0f} us | {ln.get('p99', float('nan')):.0f} us | "
            f"{r['load_average'][0]:.2f} |"
        )
    return lines


def markdown(res: dict, before: dict | None = None) -> str:
    lines = [
        "# Live link: latency, learner time, memory",
        "",
        "`python benchmarks/bench_live.py` on a 2-core machine shared with other jobs "
        "(the load average of each run in the last column and in `live.json`). Latency: "
        "source sample published -> target shift received (the learner and the target as "
        "`pmol node` processes, the sources emulated by one process), against Zenoh's raw "
        "round trip (ping -> echo -> pong, same payload size and rate, same run).",
        "",
        "A shift is *in time* when it reached the target before the target flew its sample: "
        "the target flies sample `i` at `epoch + i dt` if its shift is in, else `wait = dt/2` "
        "later without it (counted `late` in its drops). With a lead of one sample the "
        "source sample the shift needs is published at that same instant `epoch + i dt`, so "
        "the whole chain (the emulator signing and putting 16 samples, two hops, the "
        "learner) has `dt/2` (5 ms at 100 Hz, 1 ms at 500 Hz): shifts that miss it are "
        "received, not lost.",
        "",
        *_table(res["latency"]),
    ]
    lines += ["", "Streaming filters alone (this process, median of 3):", ""]
    lines += [
        f"- {s['sources']} sources: {s['us_per_source_sample']} us per source sample"
        for s in res["streaming"]
    ]
    m = res["memory"]
    lines += [
        "",
        f"Memory, {m['virtual_hours']:g} h at 100 Hz on a virtual clock ({m['samples']} "
        f"samples, {m['wall_s']} s wall): RSS "
        + ", ".join(f"{p['virtual_s'] / 60:.0f} min {p['rss_mb']} MB" for p in m["rss"])
        + f"; growth after the first 5 min: {m['rss_growth_mb_after_first_5_min']} MB.",
        "",
        "The vehicle keeps its whole flight (10 floats a sample, what a restarted learner "
        "asks for) in buffers written through when the node starts, so their memory is "
        "committed before take-off; allocated with `np.empty`/`np.zeros` (before "
        "2026-12-22) the OS committed their pages as the flight filled them and the RSS "
        "grew 29.9 MB over the hour (80 bytes x 360,051 samples = 28.8 MB) with no "
        "Python allocation growing.",
        "",
    ]
    if before is not None:
        lines += [
            "## Before the latency work (`live_before.json`)",
            "",
            "Same benchmark before: express publishers (one socket write per put, in the "
            "caller), each subscriber's callbacks in a Python thread of their own, the "
            "status file (atomic write with fsync) and the record's fsync in the node's "
            "loop, the emulator signing and putting one sample after the other, a shift "
            "published only after the node's whole queue was handled.",
            "",
            *_table(before["latency"]),
            "",
        ]
    if res.get("baseline_same_session"):
        lines += [
            "The code before the latency work, rerun just after on the same machine "
            "(`baseline_same_session` in `live.json`; latency part only):",
            "",
            *_table(res["baseline_same_session"]),
            "",
        ]
    if res.get("notes"):
        lines += [res["notes"], ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short flights, 6 virtual minutes")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument(
        "--memory-only",
        action="store_true",
        help="rerun the one-hour memory flight only, keeping the latency results in live.json",
    )
    ap.add_argument("--emulate", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    for opt in ("--scenario", "--keys", "--endpoint", "--listen", "--result"):
        ap.add_argument(opt, help=argparse.SUPPRESS)
    ap.add_argument("--pings", type=int, default=1000, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.emulate:
        return emulate(args)
    if args.echo:
        return echo(args)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.memory_only:
        res = json.loads((out / "live.json").read_text())
        res["memory"] = memory_hour(0.1 if args.quick else 1.0)
        (out / "live.json").write_text(json.dumps(res, indent=1) + "\n")
        before_path = out / "live_before.json"
        before = json.loads(before_path.read_text()) if before_path.is_file() else None
        (out / "live.md").write_text(markdown(res, before))
        print(markdown(res, before))
        return None
    res = {"latency": [], "streaming": [], "memory": None}
    with tempfile.TemporaryDirectory(prefix="bench-live-") as tmp:
        for rate, duration in (
            (100.0, 4.0 if args.quick else 12.0),
            (500.0, 2.0 if args.quick else 5.0),
        ):
            for n in (1, 4, 16):
                r = latency_run(n, rate, duration, Path(tmp))
                print(json.dumps(r), flush=True)
                res["latency"].append(r)
    for n in (1, 4, 16):
        res["streaming"].append(streaming_time(n, 0.01))
    res["memory"] = memory_hour(0.1 if args.quick else 1.0)
    (out / "live.json").write_text(json.dumps(res, indent=1) + "\n")
    before_path = out / "live_before.json"
    before = json.loads(before_path.read_text()) if before_path.is_file() else None
    (out / "live.md").write_text(markdown(res, before))
    print(markdown(res, before))


if __name__ == "__main__":
    main()
