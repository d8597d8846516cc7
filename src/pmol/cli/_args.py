"""Argument types and declarations shared by the sub-commands.

Every value is checked when the command line is parsed, before anything is read
or computed: a bad value ends the program with status 2 and one line naming the
option as the user wrote it (``pmol excite: error: --dt: expected a sample period
> 0 s, found '-1'``).

* The ``type=`` converters (:func:`sample_period`, :func:`positive`,
  :func:`nonnegative`, :func:`fraction`, :func:`count`, :func:`finite`,
  :func:`input_file`) turn a string into a checked value.
* :func:`add_output` declares an output file or directory; the command line
  checks it up front (:func:`pmol.io.check_output_file`,
  :func:`~pmol.io.check_output_dir`) and, for a directory, adds ``--overwrite``.
* :func:`add_input` declares an input file (checked to exist and be a file).
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: ``argparse`` defaults keys under which declared outputs and inputs are kept.
OUTPUTS = "_pmol_outputs"
INPUTS = "_pmol_inputs"


def _fail(expected: str, text: str, hint: str = "") -> argparse.ArgumentTypeError:
    msg = f"expected {expected}, found {text!r}"
    return argparse.ArgumentTypeError(msg + (f" ({hint})" if hint else ""))


def _float(text: str, expected: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _fail(expected, text) from None
    if not math.isfinite(value):
        raise _fail(expected, text)
    return value


def finite(text: str) -> float:
    """A finite number."""
    return _float(text, "a finite number")


def positive(text: str) -> float:
    """A finite number > 0."""
    value = _float(text, "a number > 0")
    if value <= 0:
        raise _fail("a number > 0", text)
    return value


def seconds(text: str) -> float:
    """A finite number of seconds (any sign)."""
    return _float(text, "a finite number of seconds")


def time_span(text: str, *, also: str = "") -> tuple[float | None, float | None]:
    """``T0:T1`` (s; either side may be empty; finite, ``T0 < T1``); ``also`` names the
    other values the option takes, for the message."""
    a, sep, b = text.partition(":")
    try:
        if not sep:
            raise ValueError
        t0 = float(a) if a.strip() else None
        t1 = float(b) if b.strip() else None
    except ValueError:
        raise _fail(f"T0:T1 (s; either may be empty){also}", text) from None
    if any(v is not None and not math.isfinite(v) for v in (t0, t1)) or (
        t0 is not None and t1 is not None and not t0 < t1
    ):
        raise _fail("T0:T1 with finite T0 < T1", text)
    return (t0, t1)


def nonnegative(text: str) -> float:
    """A finite number >= 0."""
    value = _float(text, "a number >= 0")
    if value < 0:
        raise _fail("a number >= 0", text)
    return value


def sample_period(text: str) -> float:
    """A sample period: a finite number of seconds > 0."""
    value = _float(text, "a sample period > 0 s")
    if value <= 0:
        raise _fail("a sample period > 0 s", text)
    return value


def fraction(text: str) -> float:
    """A number in [0, 1)."""
    value = _float(text, "a fraction in [0, 1)")
    if not 0 <= value < 1:
        raise _fail("a fraction in [0, 1)", text)
    return value


def count(minimum: int = 0, maximum: int | None = None) -> Callable[[str], int]:
    """A whole number within ``[minimum, maximum]``."""
    want = f"a whole number >= {minimum}" + (f" and <= {maximum}" if maximum is not None else "")

    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise _fail(want, text) from None
        if value < minimum or (maximum is not None and value > maximum):
            raise _fail(want, text)
        return value

    convert.__name__ = "count"
    return convert


def input_file(text: str) -> str:
    """An existing, readable file (not a directory)."""
    p = Path(text)
    if not text:
        raise _fail("a file path", text)
    if not p.exists():
        raise _fail("an existing file", text, "file not found")
    if not p.is_file():
        raise _fail("a file", text, "a directory" if p.is_dir() else "not a regular file")
    if not os.access(p, os.R_OK):
        raise _fail("a readable file", text, "permission denied")
    return text


def axes(text: str) -> str:
    """Distinct axis letters among x, y, z, e.g. ``xyz`` or ``z``."""
    from pmol.validate import AXES

    if not text or any(a not in AXES for a in text) or len(set(text)) != len(text):
        raise _fail("distinct letters among 'xyz', e.g. 'xyz' or 'z'", text)
    return text


def name(text: str) -> str:
    """A safe name (see :func:`pmol.validate.identifier`)."""
    from pmol.errors import InputError
    from pmol.validate import identifier

    try:
        return identifier("", text)
    except InputError as exc:
        raise _fail(exc.expected, text) from None


def _declare(parser: argparse.ArgumentParser, key: str, item: tuple) -> None:
    items = list(parser.get_default(key) or [])
    parser.set_defaults(**{key: [*items, item]})


def add_output(
    parser: argparse.ArgumentParser,
    flag: str = "--out",
    *,
    kind: str,
    help: str,
    **kwargs: Any,
) -> argparse.Action:
    """Declare an output ``flag``: ``kind`` ``"file"`` or ``"dir"`` (which adds ``--overwrite``).

    The path is checked before the command runs; with ``"dir"`` a non-empty
    directory that pmol did not write is refused unless ``--overwrite`` is given.
    """
    if kind not in ("file", "dir"):
        raise ValueError(kind)
    action = parser.add_argument(flag, help=help, **kwargs)
    _declare(parser, OUTPUTS, (action.dest, flag, kind))
    if kind == "dir" and "--overwrite" not in parser._option_string_actions:
        parser.add_argument(
            "--overwrite",
            action="store_true",
            help="Replace the output directory even if pmol did not write it (deletes its files)",
        )
    return action


def add_input(parser: argparse.ArgumentParser, *names: str, help: str, **kwargs: Any):
    """Declare an input file argument (checked to exist and be a readable file)."""
    kwargs.setdefault("type", input_file)
    action = parser.add_argument(*names, help=help, **kwargs)
    _declare(parser, INPUTS, (action.dest, names[0]))
    return action


def add_quiet(parser: argparse.ArgumentParser) -> None:
    """``--quiet``: no progress line on stderr (there is one only on a terminal)."""
    parser.add_argument(
        "--quiet",
        action="store_true",
        help="No progress display on stderr (shown only when stderr is a terminal)",
    )
