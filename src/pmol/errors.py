"""Exceptions raised by pmol.

Every error that a user can cause names the argument (or scenario field), the
expected value and the value found, so that the command line can print it as one
line. Domain errors subclass the built-in they refine, as python-control does.
"""

from __future__ import annotations

__all__ = [
    "PmolError",
    "InputError",
    "ModelError",
    "PreviewError",
    "LearningError",
    "OptionalDependencyError",
]


class PmolError(Exception):
    """Base class of every error pmol raises on purpose."""


class InputError(PmolError, ValueError):
    """Bad user input: wrong type, shape, range or missing field.

    Parameters
    ----------
    where
        The argument or scenario field, e.g. ``"sources[0].scale"``.
    expected
        What was expected, in words.
    found
        What was found (its ``repr`` is shown).
    """

    def __init__(self, where: str, expected: str, found: object = None, *, hint: str = ""):
        self.where = where
        self.expected = expected
        self.found = found
        self.hint = hint
        msg = f"{where}: expected {expected}"
        if found is not None:
            msg += f", found {found!r}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)


class ModelError(PmolError, ValueError):
    """A model that cannot be used: unstable, improper, wrong shape or sample period."""


class PreviewError(PmolError, ValueError):
    """A filter needs more preview (samples ahead) than the data give."""


class LearningError(PmolError, RuntimeError):
    """Learning cannot produce a bounded shift (e.g. an unstable inverse)."""


class OptionalDependencyError(PmolError, ImportError):
    """An optional extra is needed, e.g. ``pip install "pmol[rotorpy]"``."""

    def __init__(self, package: str, extra: str, purpose: str):
        super().__init__(
            f"{purpose} needs the optional package {package!r}: "
            f'install it with pip install "pmol[{extra}]"'
        )
