"""``pmol node vehicle --crazyflie URI``: the target flies a Crazyflie (cflib) live.

The Crazyflie is :class:`pmol.live.CrazyflieSim`, a CRTP peer on cflib's UDP driver in
this process; the learner and the source are ``pmol node`` processes, all on Zenoh over
127.0.0.1. The vehicle node streams the Crazyflie's position as the wire contract's
samples, flies the learned (shifted) setpoint through the commander, and stops the
motors when the link is lost. Bad input ends with status 2 and one line naming the
option.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from pmol.io import read_record
from pmol.live import CrazyflieSim, free_port, vehicle_route
from pmol.models import VehicleModel
from pmol.scenario import load_scenario
from pmol.sim import LinearStepper

pytest.importorskip("cflib")
pytest.importorskip("zenoh")
pytest.importorskip("msgpack")
pytestmark = pytest.mark.live

DT = 0.02
E = "{ num = [36.0], den = [1.0, 7.2, 36.0] }"
SCENARIO = f"""
dt = {DT}
[reference]
waypoints = [[0, 0, 1], [0.6, 0.2, 1.1]]
segment_time = 1.2
final_hold = 0.3
[vehicles.A]
x = {E}
y = {E}
z = {E}
[vehicles.B]
x = {{ num = [16.0], den = [1.0, 2.96, 16.0] }}
y = {{ num = [16.0], den = [1.0, 2.96, 16.0] }}
z = {{ num = [16.0], den = [1.0, 2.96, 16.0] }}
[target]
vehicle = "B"
[[sources]]
vehicle = "A"
lead = 1
[limits]
max_shift = 0.3
max_speed = 2.0
max_accel = 20.0
"""
START = np.array([0.0, 0.0, 1.0])
PMOL = [sys.executable, "-m", "pmol"]


def _run(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*PMOL, *args], capture_output=True, text=True, timeout=timeout)


def _error_line(done: subprocess.CompletedProcess) -> str:
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, (done.returncode, done.stderr)
    return lines[0]


@pytest.fixture
def fleet(tmp_path):
    """The scenario file, a learner listening on 127.0.0.1, and how to fly the rest."""
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ["--scenario", str(scen), "--endpoint", endpoint, "--out", str(tmp_path)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    pipes = dict(stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    procs: list[subprocess.Popen] = []
    learner = subprocess.Popen(
        [*PMOL, "node", "learner", *common, "--handshake", "--timeout", "60"], **pipes
    )
    procs.append(learner)
    assert learner.stdout.readline().strip() == "ready", learner.stderr.read()

    def fly(cf: CrazyflieSim, *extra: str, fault=None) -> subprocess.CompletedProcess:
        """Source and target (on ``cf``) start together once both are connected;
        ``fault(cf)`` 0.6 s into the flight (30 of 76 samples flown)."""
        at = ["--start-at", "stdin", "--timeout", "60"]
        source = subprocess.Popen(
            [*PMOL, "node", "vehicle", *common, "--name", "source0", *at, "--quiet"],
            stdin=subprocess.PIPE,
            **pipes,
        )
        target = subprocess.Popen(
            [*PMOL, "node", "vehicle", *common, "--name", "target", *at, "--crazyflie", cf.uri]
            + ["--wait", "0.2", *extra],  # a loaded machine: every shift in, late or not
            stdin=subprocess.PIPE,
            **pipes,
        )
        procs.extend([source, target])
        for name, p in (("source0", source), ("target", target)):
            assert p.stdout.readline().strip() == "ready", f"{name}: {p.stderr.read()}"
        epoch = time.time() + 1.5  # the Crazyflie connects in the meantime
        for p in (source, target):
            p.stdin.write(f"{epoch!r}\n")
            p.stdin.flush()
        timer = None
        if fault is not None:
            timer = threading.Timer(epoch + 0.6 - time.time(), fault, args=(cf,))
            timer.start()
        try:
            out, err = target.communicate(timeout=90)
        finally:
            if timer is not None:
                timer.cancel()
        source.communicate(timeout=60)
        return subprocess.CompletedProcess(target.args, target.returncode, out, err)

    try:
        yield scen, tmp_path, fly
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.communicate(timeout=10)


def _peer() -> CrazyflieSim:
    model = VehicleModel.from_table(
        "B", {k: {"num": [16.0], "den": [1.0, 2.96, 16.0]} for k in "xyz"}, DT
    )
    return CrazyflieSim(LinearStepper(model), START, DT)


def test_the_target_flies_a_crazyflie_samples_out_shifted_setpoints_in(fleet):
    scen, out, fly = fleet
    sc = load_scenario(scen)
    ref = vehicle_route(sc, "target")[0]
    n = ref.shape[0]
    with _peer() as cf:
        done = fly(cf)
        time.sleep(0.2)
        setpoints = [v[:3] for _, k, v in cf.log.setpoints if k == "position"]
        flown_positions = np.array([p for _, p in cf.log.positions])
        state = cf.state
    assert done.returncode == 0, done.stderr[-3000:]
    assert f"flew {n} of {n} samples; {n} shifts applied, 0 samples without" in done.stdout
    st = json.loads((out / "target_status.json").read_text())
    assert st["crazyflie"]["emergency_stop"] is None
    assert st["crazyflie"]["uri"] == cf.uri and st["crazyflie"]["commander"] == "low"
    assert st["crazyflie"]["positions_received"] > 0
    # samples out: the record holds what was published, the Crazyflie's own estimate
    rec = read_record(out / "target.csv")
    assert rec.n_samples == n
    gap = np.abs(rec.pos[:, None, :] - flown_positions[None, :, :]).max(axis=2).min(axis=1)
    assert gap.max() < 1e-6  # float32 on the radio
    # shifts in: the learner's shifts (learned from the source's flight), through the
    # commander as route + shift, every sample
    assert np.abs(rec.shift).max() > 1e-3
    got = np.array(setpoints)
    want = ref + rec.shift
    miss = np.abs(want[:, None, :] - got[None, :, :]).max(axis=2).min(axis=1)
    assert miss.max() < 1e-6
    # after the flight: handed back to the high-level commander and landed
    assert state == "landed"


def test_a_lost_link_is_an_emergency_stop_said_and_exit_1(fleet):
    scen, out, fly = fleet
    n = vehicle_route(load_scenario(scen), "target")[0].shape[0]
    with _peer() as cf:
        done = fly(cf, fault=CrazyflieSim.silence)  # the downlink is lost mid-flight
        time.sleep(0.3)
        stops = [r for _, r in cf.log.stops]
        state = cf.state
    assert done.returncode == 1, done.stderr[-3000:]
    line = done.stdout.strip().splitlines()[-1]
    assert "emergency stop: link lost" in line, line
    st = json.loads((out / "target_status.json").read_text())
    assert st["crazyflie"]["emergency_stop"].startswith("link lost")
    assert 0 < st["flown"] < n
    assert "stop setpoint" in stops and "emergency stop" in stops
    assert state == "locked"  # the uplink still works: the emergency stop arrived


def test_a_guard_violation_is_an_emergency_stop(fleet):
    """``--max-error`` reaches the bridge's guard: an estimate that drifts away stops it."""
    scen, out, fly = fleet
    with _peer() as cf:
        done = fly(cf, "--max-error", "0.3", fault=lambda c: c.diverge([3.0, 0.0, 0.0]))
        time.sleep(0.3)
        stops = [r for _, r in cf.log.stops]
    assert done.returncode == 1, done.stderr[-3000:]
    assert "emergency stop: guard: x is" in done.stdout.strip().splitlines()[-1]
    st = json.loads((out / "target_status.json").read_text())
    assert st["crazyflie"]["emergency_stop"].startswith("guard: x is")
    assert "emergency stop" in stops


@pytest.mark.parametrize(
    "args, option",
    [
        (["--crazyflie", "radio:/0/80"], "--crazyflie"),
        (["--crazyflie", "udp://127.0.0.1:1", "--fast"], "--fast"),
        (["--crazyflie", "udp://127.0.0.1:1", "--mavlink", "udp:x"], "--mavlink"),
        (["--crazyflie", "udp://127.0.0.1:1", "--box", "0,0,0,1,1"], "--box"),
        (["--crazyflie", "udp://127.0.0.1:1", "--max-error", "0"], "--max-error"),
        (["--crazyflie", "udp://127.0.0.1:1", "--link-timeout", "nan"], "--link-timeout"),
        (["--crazyflie", "udp://127.0.0.1:1", "--commander", "mid"], "--commander"),
        (["--commander", "high"], "--commander"),
        (["--takeoff"], "--takeoff"),
    ],
)
def test_bad_crazyflie_options_exit_2_naming_the_option(tmp_path, args, option):
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO)
    done = _run("node", "vehicle", "--scenario", str(scen), "--name", "target", *args)
    line = _error_line(done)
    assert line.startswith("pmol node") and f"{option}" in line.split("error: ", 1)[1][:40]
    assert "Traceback" not in done.stderr


def test_a_crazyflie_that_does_not_answer_is_one_line(tmp_path):
    scen = tmp_path / "s.toml"
    scen.write_text(SCENARIO)
    port = free_port()  # nobody there
    done = _run(
        "node", "vehicle", "--scenario", str(scen), "--name", "target", "--quiet",
        "--crazyflie", f"udp://127.0.0.1:{port}", "--endpoint", f"tcp/127.0.0.1:{free_port()}",
        "--timeout", "30",
    )  # fmt: skip
    line = _error_line(done)
    assert f"udp://127.0.0.1:{port}" in line, line
