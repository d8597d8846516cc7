"""A flight record written while the vehicle flies (a crash loses at most the last second).

The file is a CSV flight record of :mod:`pmol.io.records` (readable by
:func:`~pmol.io.records.read_record`, so ``pmol learn`` can reuse live flights). Its
header and first two rows are written by :func:`~pmol.io.records.write_record` itself
(atomically: the file appears complete); later rows are appended in the same format,
whole lines at a time, every ``flush`` seconds (default 0.5 s) and on close, each
append followed by ``fsync``. A ``kill -9`` therefore leaves a file that reads, with
every sample flown up to the last append.

The periodic appends (formatting, ``write``, ``fsync``: 2-7 ms on a loaded machine) run
in a writer thread, in order, so that the vehicle's loop never waits for the disk;
:meth:`RecordWriter.flush` and :meth:`RecordWriter.close` wait until everything
handed over is on disk.
"""

from __future__ import annotations

import os
import queue
import threading
import time
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from pmol.errors import InputError
from pmol.io import COLUMNS, Flight, write_record

__all__ = ["RecordWriter"]

#: The row layout appended (the record format's column order).
_ROW = ("t",) + tuple(f"{g}_{a}" for g in ("ref", "setpoint", "pos", "shift") for a in "xyz")


class RecordWriter:
    """Append a flight to a CSV record sample by sample.

    Parameters
    ----------
    path
        The record file (``.csv``).
    vehicle, dt, scale, start, origin, meta
        As in :class:`pmol.Flight`.
    flush
        Seconds (wall clock) between two appends to the file.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        vehicle: str,
        dt: float,
        scale: ArrayLike | None = None,
        start: ArrayLike | None = None,
        origin: ArrayLike | None = None,
        meta: dict | None = None,
        flush: float = 0.5,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() == ".parquet":
            raise InputError(
                "record", "a .csv path (a live record is appended as CSV)", str(self.path)
            )
        self.vehicle = vehicle
        self.dt = float(dt)
        self.scale, self.start, self.origin = scale, start, origin
        self.meta = dict(meta or {})
        self.flush_every = float(flush)
        self._rows: list[list[float]] = []
        self._fd: int | None = None
        self._last_flush = time.monotonic()
        self.rows_written = 0
        self._closed = False
        self._jobs: queue.Queue | None = None
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def append(
        self, t: float, ref: ArrayLike, setpoint: ArrayLike, pos: ArrayLike, shift: ArrayLike
    ) -> None:
        """Add one sample (s, m); rows must come at ``t = t_0 + k dt``."""
        row = [float(t)]
        for v in (ref, setpoint, pos, shift):
            row.extend(float(x) for x in np.asarray(v, dtype=float).reshape(3))
        self._rows.append(row)
        if self._fd is None and len(self._rows) >= 2:
            self._start_file()
        elif self._fd is not None and time.monotonic() - self._last_flush >= self.flush_every:
            self._hand_over()

    def _start_file(self) -> None:
        if tuple(COLUMNS) != _ROW:  # pragma: no cover - guards a change of the record format
            raise RuntimeError(f"the record columns are {COLUMNS}, RecordWriter writes {_ROW}")
        a = np.asarray(self._rows[:2])
        rec = Flight.from_arrays(
            t=a[:, 0],
            dt=self.dt,
            route=a[:, 1:4],
            setpoint=a[:, 4:7],
            pos=a[:, 7:10],
            shift=a[:, 10:13],
            vehicle=self.vehicle,
            scale=self.scale,
            start=self.start,
            origin=self.origin,
            meta=self.meta,
        )
        write_record(rec, self.path)
        self._rows = self._rows[2:]
        self.rows_written = 2
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        self.flush()

    def _hand_over(self) -> None:
        """Give the buffered rows to the writer thread (started on first use)."""
        self._last_flush = time.monotonic()
        if self._fd is None or not self._rows:
            return
        if self._thread is None:
            self._jobs = queue.Queue()
            self._thread = threading.Thread(target=self._writer, daemon=True)
            self._thread.start()
        rows, self._rows = self._rows, []
        self._jobs.put(rows)

    def _writer(self) -> None:
        while True:
            rows = self._jobs.get()
            try:
                if rows is not None and self._error is None:
                    self._append(rows)
            except BaseException as exc:  # pragma: no cover - a full disk: report on close
                self._error = exc
            finally:
                self._jobs.task_done()
            if rows is None:
                return

    def _append(self, rows: list[list[float]]) -> None:
        text = "".join(",".join(f"{x:.17g}" for x in row) + "\n" for row in rows)
        view = memoryview(text.encode("ascii"))
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
        os.fsync(self._fd)
        self.rows_written += len(rows)

    def flush(self) -> None:
        """Append the buffered rows (whole lines, one write) and fsync; wait for it."""
        self._hand_over()
        if self._jobs is not None:
            self._jobs.join()
        if self._error is not None:
            err, self._error = self._error, None
            raise err

    def close(self) -> None:
        """Append what is left and close the file."""
        if self._closed:
            return
        self._closed = True
        if self._fd is None and len(self._rows) == 1:
            self._rows = []  # one sample is no record
        try:
            self.flush()
        finally:
            if self._thread is not None:
                self._jobs.put(None)
                self._thread.join()
                self._thread = None
            if self._fd is not None:
                os.close(self._fd)
                self._fd = None

    def __enter__(self) -> RecordWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
