"""A sweep on a real Dask cluster: a scheduler and two workers on 127.0.0.1 (subprocesses)."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import tomli_w

from pmol.cli import main
from pmol.studies import load_sweep, run_sweep, store_for
from test_sweep import sweep

distributed = pytest.importorskip("distributed")
pytest.importorskip("pyarrow")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _dask() -> str:
    exe = Path(sys.executable).parent / "dask"
    found = str(exe) if exe.exists() else shutil.which("dask")
    if found is None:
        pytest.skip("the dask command is not installed")
    return found


@pytest.fixture
def cluster(tmp_path):
    dask = _dask()
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    log = open(tmp_path / "dask.log", "wb")  # noqa: SIM115
    procs = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            env=env,
            stdout=log,
            stderr=log,
            cwd=tmp_path,
        )
    ]
    for _ in range(2):
        procs.append(
            subprocess.Popen(
                [
                    dask,
                    "worker",
                    addr,
                    "--host",
                    "127.0.0.1",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--no-nanny",
                    "--death-timeout",
                    "30",
                ],
                env=env,
                stdout=log,
                stderr=log,
                cwd=tmp_path,
            )
        )
    try:
        client = distributed.Client(addr, timeout="30s")
        try:
            client.wait_for_workers(2, timeout=60)
            workers = sorted(client.scheduler_info()["workers"])
        finally:
            client.close()
        yield addr, workers
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        log.close()


def test_sweep_through_a_scheduler_equals_the_serial_sweep(tmp_path, cluster):
    addr, workers = cluster
    data = sweep(
        grid={"sources.0.lead": [1, 4]},
        random={
            "samples": 6,
            "truth.noise_std": {"uniform": [0.0, 0.002]},
            "truth.vehicles.B": {"wn_scale": {"uniform": [0.85, 1.15]}},
        },
        run={"chunk": 2, "guard": "warn"},
    )
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(data))
    assert (
        main(
            [
                "sweep",
                str(f),
                "--out",
                str(tmp_path / "d"),
                "--scheduler",
                addr,
                "--no-progress",
                "--no-figures",
            ]
        )
        == 0
    )
    spec = load_sweep(f)
    dist = store_for(spec, tmp_path / "d").read()
    assert sorted(dist["case"]) == list(range(12)) and (dist["status"] == "ok").all()
    assert set(dist["worker"]) <= set(workers) and len(set(dist["worker"])) == 2
    run_sweep(spec, tmp_path / "s", workers=0, progress=False, log=lambda s: None)
    serial = store_for(spec, tmp_path / "s").read()
    for col in ("rms_error_m", "rms_ratio", "max_abs_shift_m", "convergence_value"):
        assert (dist[col] == serial[col]).all(), col  # the same case gives the same numbers
    assert (tmp_path / "d" / "summary.md").read_text().startswith("# Sweep 's'")
