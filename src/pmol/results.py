"""The result protocol: what every result pmol returns has, and the helpers behind it.

Every public result type (a run, ILC trials, a learned or constrained shift, an
identified model, a log import, a guard's verdict, a study, ...) satisfies
:class:`Result`:

``dt``
    The sample period (s) of its time series (``None`` where it has none).
``warnings``
    A tuple of strings: everything it had to do or found, in plain words.
``ok``, ``message``
    Whether it succeeded (the one success flag: no ``status``/``success`` beside it
    to read), and one line that says so or why not.
``plot()``
    A matplotlib figure. A figure that fails to draw is never an exception: the
    figure shows the message and a :class:`FigureWarning` says so (:func:`safe_figure`).
``to_frame()``
    A :class:`pandas.DataFrame` of its numbers (needs pandas: extra ``pmol[frame]``).

:func:`frame` builds the frame from named columns, :func:`series_figure` the figure of
per-axis time series and :func:`message_figure` the figure of a message;
:func:`frequency_figure` that of curves over frequency against a bound;
:func:`check_result` says what a type lacks of the protocol; :class:`ResultBase` gives a
result type its ``plot()`` and ``to_frame()`` from a ``_figure()`` and ``_columns()``,
:class:`StaticResult` also ``dt = None`` and no warnings (a result without time series).
"""

from __future__ import annotations

import warnings as _warnings
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from pmol.errors import OptionalDependencyError

__all__ = [
    "Result",
    "FigureWarning",
    "safe_figure",
    "message_figure",
    "series_figure",
    "frame",
    "one_line",
    "check_result",
    "PROTOCOL",
    "ResultBase",
    "StaticResult",
    "frequency_figure",
]

#: the names of the protocol: attributes, then methods
PROTOCOL = ("dt", "warnings", "ok", "message", "plot", "to_frame")


@runtime_checkable
class Result(Protocol):
    """What every result of pmol has (see the module doc)."""

    @property
    def dt(self) -> float | None:
        """Sample period (s) of its time series, or ``None``."""
        ...

    @property
    def warnings(self) -> tuple[str, ...]:
        """Everything it had to do or found."""
        ...

    @property
    def ok(self) -> bool:
        """Whether it succeeded."""
        ...

    @property
    def message(self) -> str:
        """One line: what it is, and why not ok when it is not."""
        ...

    def plot(self) -> Any:
        """A matplotlib figure (never raises for a figure that fails to draw)."""
        ...

    def to_frame(self) -> Any:
        """A pandas DataFrame of its numbers."""
        ...


class FigureWarning(UserWarning):
    """A result's figure could not be drawn; the figure shows why."""


def one_line(text: str) -> str:
    """``text`` on one line (whitespace runs, newlines included, become one space)."""
    return " ".join(str(text).split())


def _figure_class():
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise OptionalDependencyError("matplotlib", "plot", "a result's figure") from exc
    return Figure


def message_figure(text: str, *, title: str | None = None):
    """A figure that shows ``text`` (what could not be drawn, and why)."""
    fig = _figure_class()(figsize=(6.0, 2.0))
    ax = fig.add_subplot()
    ax.set_axis_off()
    ax.text(0.5, 0.5, text, ha="center", va="center", wrap=True, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def series_figure(
    t: Any, series: Mapping[str, Any], *, title: str = "", unit: str = "m", kind: str = "plot"
):
    """Per axis (rows x, y, z) the ``(N, 3)`` arrays of ``series`` against ``t`` (s),
    one line each, labelled by their keys (``kind="step"``: drawn as held samples)."""
    fig = _figure_class()(figsize=(8.0, 5.5), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0]
    t = np.asarray(t, dtype=float)
    for i, ax in enumerate(axs):
        for name, a in series.items():
            y = np.asarray(a, dtype=float)[:, i]
            if kind == "step":
                ax.step(t, y, where="post", lw=1.0, label=name)
            else:
                ax.plot(t, y, lw=1.0, label=name)
        ax.set_ylabel(f"{'xyz'[i]} ({unit})", fontsize=9)
        ax.grid(True, color="0.9", lw=0.6)
        ax.tick_params(labelsize=8)
    axs[-1].set_xlabel("t (s)", fontsize=9)
    if len(series) > 1:
        axs[0].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    return fig


def frequency_figure(
    f_hz: Any, curves: Mapping[str, Any], *, bound: float = 1.0, title: str = "",
    ylabel: str = "sigma_max",
):  # fmt: skip
    """``curves`` (name -> values over ``f_hz``, Hz, log axis) against the ``bound``."""
    fig = _figure_class()(figsize=(6.0, 3.4), layout="constrained")
    ax = fig.add_subplot()
    for name, y in curves.items():
        if y is not None:
            ax.semilogx(f_hz, y, label=name)
    ax.axhline(bound, color="k", lw=0.8, ls="--", label="bound")
    ax.set_xlabel("f (Hz)")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    if title:
        ax.set_title(title[:110], fontsize=9)
    return fig


def safe_figure(draw: Callable[[], Any], what: str):
    """``draw()``, or, if it raises, a :func:`message_figure` of the error with a
    :class:`FigureWarning`: a figure never takes its result with it.

    Raises
    ------
    OptionalDependencyError
        Only when matplotlib itself is missing (no figure can be made).
    """
    _figure_class()
    try:
        return draw()
    except OptionalDependencyError:
        raise
    except Exception as exc:  # noqa: BLE001 - any drawing failure becomes the figure's text
        text = f"{what}: the figure could not be drawn ({type(exc).__name__}: {exc})"
        _warnings.warn(one_line(text), FigureWarning, stacklevel=2)
        return message_figure(text)


def frame(columns: Mapping[str, Any], *, attrs: Mapping[str, Any] | None = None, what: str = ""):
    """A :class:`pandas.DataFrame` of named columns (equal lengths; a scalar is one row,
    a row of a 2-D array one cell), ``attrs`` attached.

    Raises
    ------
    OptionalDependencyError
        If pandas is not installed (extra ``pmol[frame]``).
    """
    try:
        import pandas as pd
    except ImportError as exc:
        raise OptionalDependencyError("pandas", "frame", what or "to_frame") from exc
    cols: dict[str, Any] = {}
    for k, v in columns.items():
        if isinstance(v, np.ndarray):
            cols[k] = v if v.ndim == 1 else list(v)
        elif isinstance(v, (list, tuple)):
            cols[k] = list(v)
        else:
            cols[k] = [v]
    df = pd.DataFrame(cols)
    if attrs:
        df.attrs.update(dict(attrs))
    return df


def check_result(obj: Any) -> list[str]:
    """What ``obj`` lacks of :class:`Result` (empty when it satisfies the protocol):
    missing names, a ``warnings`` that is not a tuple of strings, an ``ok`` that is not a
    bool, a ``message`` that is not one line, a ``dt`` that is not a positive number."""
    bad = [n for n in PROTOCOL if not hasattr(obj, n)]
    if bad:
        return [f"no {n}" for n in bad]
    w, ok, msg, dt = obj.warnings, obj.ok, obj.message, obj.dt
    if not isinstance(w, tuple) or not all(isinstance(x, str) for x in w):
        bad.append(f"warnings is {type(w).__name__}, not a tuple of str")
    if not isinstance(ok, bool):
        bad.append(f"ok is {type(ok).__name__}, not bool")
    if not isinstance(msg, str) or "\n" in msg or not msg:
        bad.append(f"message is not one non-empty line: {msg!r}")
    if dt is not None and not (isinstance(dt, float) and dt > 0):
        bad.append(f"dt is {dt!r}, not a positive float or None")
    for n in ("plot", "to_frame"):
        if not callable(getattr(obj, n)):
            bad.append(f"{n} is not callable")
    return bad


def _flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, Mapping):
            out.update(_flat(v, f"{prefix}{k}."))
        elif v is None or isinstance(v, (str, bool, int, float, np.generic)):
            out[f"{prefix}{k}"] = v
        else:
            out[f"{prefix}{k}"] = repr(v) if not isinstance(v, (list, tuple)) else list(v)
    return out


class ResultBase:
    """``plot()`` and ``to_frame()`` of a result type, from its ``_figure()`` (default: a
    figure of its :attr:`message`) and its ``_columns()`` (default: one row of its
    ``to_dict()``, nested keys joined by dots)."""

    def plot(self):
        """The result's figure; one that cannot be drawn shows why (:func:`safe_figure`)."""
        return safe_figure(self._figure, f"the figure of {type(self).__name__}")

    def to_frame(self):
        """The result's numbers as a pandas DataFrame."""
        return frame(self._columns(), what=f"{type(self).__name__}.to_frame")

    def _figure(self):
        return message_figure(one_line(self.message), title=type(self).__name__)

    def _columns(self) -> dict[str, Any]:
        row = _flat(self.to_dict())  # type: ignore[attr-defined]
        return {k: [v] for k, v in row.items()}


class StaticResult(ResultBase):
    """A result without time series: ``dt`` is ``None`` and, unless the type says
    otherwise, it has no warnings (its verdict is ``ok``)."""

    @property
    def dt(self) -> None:
        """None: no time series."""
        return None

    @property
    def warnings(self) -> tuple[str, ...]:
        """Nothing beside the verdict."""
        return ()
