"""``pmol live demo``: a scenario flown live, the learner and each vehicle a process of its own.

1. fresh keys (``keys.toml``) and a free port on 127.0.0.1;
2. ``pmol node learner`` listening on ``tcp/127.0.0.1:<port>`` (a peer, scouting off),
   then ``pmol node vehicle`` for the target and every source, connecting to it;
   paced in real time from a common start (or ``fast``: a virtual clock);
3. the vehicles' records (``<name>.csv``), statuses and timings are read back and the
   flight is summed up in the table of ``pmol demo`` (the target's row without
   learning is the simulator's flight with no shift), plus the difference to the batch
   run and the end-to-end latency (:mod:`pmol.live._latency`).

A vehicle that learns needs speed and acceleration limits: the scenario's, else 1.25
times what the batch run's commanded setpoint reaches (printed). In real time a
vehicle waits up to ``wait`` (0.2 s) for a shift: the demo's processes share one
machine, whose scheduler does not always run them on time (a simulator does not mind
a late setpoint; a real vehicle flies it late, so on board ``--wait`` stays at dt / 2).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from pmol.errors import PmolError
from pmol.io import Flight, read_record
from pmol.limits import setpoint_quantities
from pmol.live._auth import write_keys
from pmol.live._latency import end_to_end, summarize
from pmol.live._setup import check_live_scenario, live_names
from pmol.live._wire import TARGET
from pmol.scenario import RunResult, Scenario, learners, run_scenario, source_name

__all__ = ["LiveDemo", "live_demo", "free_port", "demo_limits"]


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _await_ready(procs: dict, timeout: float) -> None:
    """Wait for the line ``ready`` on each process's stdout."""
    t_end = time.monotonic() + timeout
    for name, p in procs.items():
        while True:
            line = p.stdout.readline()
            if line.strip() == "ready":
                break
            if not line or time.monotonic() > t_end:
                p.kill()
                err = p.stderr.read()
                raise PmolError(f"live demo: {name} did not start: {err.strip()[-500:]}")


def demo_limits(sc: Scenario, batch: RunResult) -> dict[str, float]:
    """Speed and acceleration limits: the scenario's, else 1.25 x the batch run's peaks."""
    q = [
        setpoint_quantities(f.route, f.shift, sc.dt, f.start)
        for f in [batch.target, *batch.sources]
    ]
    out = {}
    for key in ("max_speed", "max_accel"):
        given = getattr(sc.limits, key)
        peak = max(float(np.max(np.abs(x[key]))) for x in q)
        out[key] = float(given) if given is not None else float(f"{1.25 * peak:.3g}")
    return out


@dataclass
class LiveDemo:
    """What a live demo produced."""

    result: RunResult
    batch: RunResult
    statuses: dict
    latency: dict
    max_shift_diff_m: float
    max_pos_diff_m: float
    limits: dict
    out: Path
    wall_s: float

    def summary(self) -> str:
        """The table of ``pmol demo`` with the live flight, then the live figures."""
        lat = self.latency
        lines = [self.result.summary(), ""]
        lines.append(
            f"live vs batch: max |shift difference| {self.max_shift_diff_m:.3g} m, "
            f"max |position difference| {self.max_pos_diff_m:.3g} m"
        )
        if lat.get("count"):
            lines.append(
                f"latency, source sample published -> target shift received ({lat['count']} "
                f"shifts): p50 {lat['p50_ms']:.3f} ms, p99 {lat['p99_ms']:.3f} ms, "
                f"max {lat['max_ms']:.3f} ms"
            )
        stages = self.statuses.get("learner", {}).get("stages_us", {})
        if stages.get("verify", {}).get("count"):
            lines.append(
                "learner stages, p50 / p99 us: "
                + ", ".join(
                    f"{k} {v['p50']:.1f} / {v['p99']:.0f}" for k, v in stages.items() if v["count"]
                )
            )
        tgt = self.statuses.get(TARGET, {})
        drops = sum(s.get("drops", {}).get("total", 0) for s in self.statuses.values())
        lines.append(
            f"target: {tgt.get('shifts_applied', 0)} shifts applied, "
            f"{tgt.get('flown_without_shift', 0)} samples without; {drops} messages dropped; "
            f"governor limits {self.limits}"
        )
        return "\n".join(lines)


def _flight(label: str, vehicle: str, sc: Scenario, path: Path) -> Flight:
    rec = read_record(path)
    return Flight.from_arrays(
        route=rec.route,
        pos=rec.pos,
        shift=rec.shift,
        dt=sc.dt,
        vehicle=vehicle,
        scale=rec.scale,
        start=rec.start,
        origin=rec.origin,
        meta={"flight": label},
    )


def _start_nodes(sc, base, common, names, limits, *, fast, wait, timeout) -> dict:
    """The learner, then every vehicle; paced: one start time for all once connected."""
    learning = {L.name for L in learners(sc)}
    pipes = dict(stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    procs = {"learner": subprocess.Popen(base + ["learner", *common, "--handshake"], **pipes)}
    _await_ready({"learner": procs["learner"]}, timeout)  # the learner listens first
    for name in names:
        cmd = base + ["vehicle", *common, "--name", name, "--timing"]
        cmd += ["--fast"] if fast else ["--start-at", "stdin", "--wait", repr(wait)]
        if name in learning:
            cmd += ["--max-speed", repr(limits["max_speed"])]
            cmd += ["--max-accel", repr(limits["max_accel"])]
        procs[name] = subprocess.Popen(cmd, **pipes)
    if not fast:
        # every vehicle connected: one start time for all, a second ahead
        _await_ready({n: procs[n] for n in names}, timeout)
        start_at = time.time() + 1.0
        for name in names:
            procs[name].stdin.write(f"{start_at!r}\n")
            procs[name].stdin.flush()
    return procs


def live_demo(
    sc: Scenario,
    scenario_text: str,
    out: str | os.PathLike,
    *,
    fast: bool = False,
    timeout: float = 300.0,
    python: str = sys.executable,
    quiet: bool = True,
    wait: float = 0.2,
) -> LiveDemo:
    """Fly ``sc`` live in separate processes on loopback (see the module doc)."""
    check_live_scenario(sc)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scen = out / "scenario.toml"
    scen.write_text(scenario_text)
    keys = write_keys(out / "keys.toml", live_names(sc))
    batch = run_scenario(sc)
    limits = demo_limits(sc, batch)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    base = [python, "-m", "pmol", "node"]
    common = [
        "--scenario",
        str(scen),
        "--keys",
        str(keys),
        "--endpoint",
        endpoint,
        "--out",
        str(out),
        "--timeout",
        str(timeout),
    ] + (["--quiet"] if quiet else [])
    names = [TARGET] + [source_name(sc, k) for k in range(len(sc.sources))]
    tic = time.monotonic()
    procs = _start_nodes(sc, base, common, names, limits, fast=fast, wait=wait, timeout=timeout)
    failed = []
    try:
        for name, p in procs.items():
            try:
                _, err = p.communicate(timeout=timeout + 30)
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
            if p.returncode != 0:
                failed.append(f"{name} (exit {p.returncode}): {err.strip()[-500:]}")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
    wall = time.monotonic() - tic
    if failed:
        raise PmolError("live demo: a node failed: " + "; ".join(failed))
    statuses = {}
    for name in ["learner", *names]:
        path = out / f"{name}_status.json"
        if path.exists():
            statuses[name] = json.loads(path.read_text())
    target = _flight("target", sc.target, sc, out / f"{TARGET}.csv")
    sources = [
        _flight(f"source{k}", s.vehicle, sc, out / f"{source_name(sc, k)}.csv")
        for k, s in enumerate(sc.sources)
    ]
    result = replace(batch, target=target, sources=sources, warnings=list(batch.warnings))
    timing = {n: json.loads((out / f"{n}_timing.json").read_text()) for n in names}
    sent = {n: timing[n]["sample_sent"] for n in names}
    received = {int(i): t for i, t in timing[TARGET]["shift_received"].items()}
    leads = {t.name: t.available for t in learners(sc)[-1].terms if t.weight}
    lat = summarize(end_to_end(sent, received, leads))
    return LiveDemo(
        result=result,
        batch=batch,
        statuses=statuses,
        latency=lat,
        max_shift_diff_m=float(np.max(np.abs(target.shift - batch.target.shift))),
        max_pos_diff_m=float(np.max(np.abs(target.pos - batch.target.pos))),
        limits=limits,
        out=out,
        wall_s=wall,
    )
