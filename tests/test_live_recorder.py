"""Writes off the loop thread: the live record, the status file; the timing histogram."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from pmol.io import read_record
from pmol.live import Histogram, RecordWriter


def _rows(n: int, rng: np.random.Generator) -> np.ndarray:
    """``(n, 12)``: ref, setpoint = ref + shift, pos, shift (m)."""
    x = rng.normal(size=(n, 12))
    x[:, 3:6] = x[:, 0:3] + x[:, 9:12]
    return x


@pytest.mark.parametrize("flush", [0.0, 0.5])
def test_every_row_reaches_the_file_in_order(tmp_path, flush):
    rng = np.random.default_rng(3)
    dt = 0.01
    x = _rows(700, rng)
    path = tmp_path / "v.csv"
    rec = RecordWriter(path, vehicle="v", dt=dt, flush=flush)
    for k, r in enumerate(x):
        rec.append(k * dt, r[0:3], r[3:6], r[6:9], r[9:12])
    rec.close()
    got = read_record(path)
    assert got.n_samples == len(x) and rec.rows_written == len(x)
    # the rows are written with 17 significant digits: they read back exactly
    np.testing.assert_array_equal(got.route, x[:, 0:3])
    np.testing.assert_array_equal(got.setpoint, x[:, 3:6])
    np.testing.assert_array_equal(got.pos, x[:, 6:9])
    np.testing.assert_array_equal(got.shift, x[:, 9:12])


def test_appends_leave_the_loop_thread_and_flush_waits_for_them(tmp_path):
    path = tmp_path / "v.csv"
    rec = RecordWriter(path, vehicle="v", dt=0.01, flush=0.0)
    x = _rows(50, np.random.default_rng(4))
    for k, r in enumerate(x):
        rec.append(k * 0.01, r[0:3], r[3:6], r[6:9], r[9:12])
    writers = [t for t in threading.enumerate() if t is rec._thread]
    assert writers and writers[0] is not threading.current_thread()
    rec.flush()  # returns once every row handed over is on disk
    assert rec.rows_written == 50
    assert path.read_text().count("\n") == read_record(path).n_samples + _header_lines(path)
    rec.close()
    assert rec._thread is None and not writers[0].is_alive()


def _header_lines(path) -> int:
    text = path.read_text().splitlines()
    return sum(1 for line in text if not line[:1].lstrip("-").isdigit())


def test_histogram_percentiles_match_one_at_a_time():
    h = Histogram()
    rng = np.random.default_rng(5)
    x = rng.exponential(1e-4, 20_000)
    for v in x:
        h.add(v)
    qs = [0, 1, 50, 90, 99, 99.9, 100]
    # one pass over the bins gives each percentile as a scan of the bins would
    ref = []
    for q in qs:
        rank, seen = max(1, int(np.ceil(q / 100 * h.count))), 0
        for b, n in enumerate(h._bins):
            seen += n
            if seen >= rank:
                ref.append(min(h.LOW * h.STEP**b, h.max))
                break
    assert h.percentiles(qs) == ref
    for q in (50, 90, 99):  # where the samples are dense: within the bins' 1 %
        assert h.percentile(q) == pytest.approx(np.percentile(x, q), rel=0.011)


def test_status_file_is_written_off_the_loop_and_the_final_one_wins(tmp_path):
    import json
    import time

    from pmol.live import StatusWriter

    class Node:
        n = 0

        def status(self):
            self.n += 1
            return {"n": self.n}

    node, path = Node(), tmp_path / "s.json"
    w = StatusWriter(path, period=0.0)
    for _ in range(20):
        w(node)
    assert w._thread is not None and w._thread is not threading.current_thread()
    w(node, force=True)  # after any write under way; nothing older comes after it
    time.sleep(0.05)
    assert json.loads(path.read_text()) == {"n": 21}
