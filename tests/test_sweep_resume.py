"""A sweep killed (SIGKILL) mid-run and started again completes without rerunning a case."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import tomli_w

from pmol.studies import load_sweep, run_sweep, store_for
from test_sweep import sweep

pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("pandas")


def test_killed_sweep_resumes_without_rerunning_finished_cases(tmp_path):
    data = sweep(
        random={"samples": 40, "truth.noise_std": {"uniform": [0.0, 0.002]}},
        run={"chunk": 1, "flush_rows": 1, "batch_fleets": False, "guard": "warn"},
    )
    f = tmp_path / "s.toml"
    f.write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "pmol", "sweep", str(f), "--out", str(out), "--workers", "0"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    results = out / "results"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if results.is_dir() and len(list(results.glob("part-*.parquet"))) >= 8:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the sweep ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    before = {p.name: p.read_bytes() for p in results.glob("part-*.parquet")}
    spec = load_sweep(f)
    store = store_for(spec, out)
    done = store.finished()
    assert 8 <= len(done) < spec.n_cases
    outcome = run_sweep(spec, out, workers=0, progress=False, log=lambda s: None)
    assert outcome.skipped == len(done)
    assert outcome.ran == spec.n_cases - len(done)
    df = store.read()
    assert sorted(df["case"]) == list(range(spec.n_cases))  # each case exactly once
    assert (df["status"] == "ok").all()
    for name, blob in before.items():  # nothing written before the kill was touched
        assert (results / name).read_bytes() == blob
    again = run_sweep(spec, out, workers=0, progress=False, log=lambda s: None)
    assert (again.skipped, again.ran) == (spec.n_cases, 0)


def test_a_directory_of_another_sweep_is_refused(tmp_path):
    a = load_sweep_from(tmp_path / "a.toml", sweep(grid={"sources.0.lead": [1, 2]}))
    run_sweep(a, tmp_path / "out", workers=0, progress=False, log=lambda s: None)
    b = load_sweep_from(tmp_path / "b.toml", sweep(grid={"sources.0.lead": [1, 3]}))
    with pytest.raises(Exception, match="holds sweep"):
        run_sweep(b, tmp_path / "out", workers=0, progress=False, log=lambda s: None)


def load_sweep_from(path, data):
    path.write_text(tomli_w.dumps(data))
    return load_sweep(path)
