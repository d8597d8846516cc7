"""Progress of long computations: a callback, and a display for terminals.

Library functions that can take more than a few seconds (a scenario run with
RotorPy flights, identification, limits QPs, ILC trials) accept
``progress: Progress | None``, a callable ``progress(what, done, total)``:
``what`` names the step in words, ``done`` and ``total`` count its units
(``total`` may be None). They call it through :func:`report`, which does nothing
without a callback, so the library stays silent by default.

:class:`TerminalProgress` draws one line on a terminal's stderr (the step, its
count, the elapsed time, redrawn at most ten times a second and kept alive by a
ticker thread while a step runs) and clears it when closed.
:func:`cli_progress` gives one only when stderr is a terminal and ``--quiet`` is
not set: piped or logged output gets nothing extra.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import TextIO

__all__ = ["Progress", "report", "TerminalProgress", "cli_progress"]

#: ``progress(what, done, total)``
Progress = Callable[[str, float, "float | None"], None]


def report(progress: Progress | None, what: str, done: float = 0, total: float | None = None):
    """Call ``progress`` if there is one."""
    if progress is not None:
        progress(what, done, total)


class TerminalProgress:
    """One self-updating status line on ``stream`` (a terminal).

    Parameters
    ----------
    stream
        Where to draw (default ``sys.stderr``).
    interval
        Seconds between redraws (the ticker thread redraws the elapsed time).
    """

    def __init__(self, stream: TextIO | None = None, interval: float = 0.1) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.interval = float(interval)
        self._start = time.monotonic()
        self._text = ""
        self._width = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._tick, name="pmol-progress", daemon=True)
        self._thread.start()

    def __call__(self, what: str, done: float = 0, total: float | None = None) -> None:
        if total:
            count = f" {done:g}/{total:g} ({100.0 * done / total:.0f} %)"
        elif done:
            count = f" {done:g}"
        else:
            count = ""
        with self._lock:
            self._text = f"{what}{count}"
        self._draw()

    def _tick(self) -> None:
        while not self._stop.wait(self.interval):
            self._draw()

    def _draw(self) -> None:
        with self._lock:
            if self._stop.is_set() or not self._text:
                return
            line = f"pmol: {self._text}  [{time.monotonic() - self._start:.0f} s]"
            pad = max(0, self._width - len(line))
            self._width = len(line)
            try:
                self.stream.write("\r" + line + " " * pad)
                self.stream.flush()
            except (OSError, ValueError):  # the terminal went away
                self._stop.set()

    def close(self) -> None:
        """Stop the ticker and clear the line."""
        with self._lock:
            self._stop.set()
            width, self._width = self._width, 0
        self._thread.join(timeout=1.0)
        if width:
            try:
                self.stream.write("\r" + " " * width + "\r")
                self.stream.flush()
            except (OSError, ValueError):
                pass

    def __enter__(self) -> TerminalProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def cli_progress(quiet: bool = False, stream: TextIO | None = None) -> TerminalProgress | None:
    """A :class:`TerminalProgress` when ``stream`` (stderr) is a terminal and not ``quiet``."""
    stream = stream if stream is not None else sys.stderr
    isatty = getattr(stream, "isatty", None)
    if quiet or not (callable(isatty) and isatty()):
        return None
    return TerminalProgress(stream)
