"""Input validation shared by every layer: reading TOML, and the checks of user values.

Every check raises :class:`pmol.errors.InputError` naming the argument or field as
the user wrote it, what was expected and what was found.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from pmol.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["read_toml", "tomllib"]


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes an :class:`InputError` naming the file."""
    p = Path(path)
    with open(p, "rb") as fh:  # FileNotFoundError propagates
        data = fh.read()
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(str(p), "a valid TOML file", None, hint=str(exc)) from None
