"""The ``pmol`` command line: a thin layer over the library.

Every sub-command lives in its own module of this package and defines

* ``COMMAND``: its name on the command line,
* ``HELP``: one line of help, in sentence case without a final period,
* ``add_arguments(parser)``: its options (every one with a ``help``; outputs
  through :func:`pmol.cli._args.add_output`, input files through
  :func:`~pmol.cli._args.add_input`),
* ``run(args) -> int``: the library calls it makes; returns the exit status,
* optionally ``WHERE``: library argument names mapped to its options
  (e.g. ``{"cutoff_hz": "--lowpass-hz"}``), for errors raised by the library,
* optionally ``writes(args) -> bool``: whether this invocation writes its
  outputs (``demo --print-scenario`` does not; they are then not checked).

A new private module (``_name.py``) with these names is a new command: nothing else
needs changing.

Errors the user caused end the program with status 2 and one line on stderr,
never a traceback: a usage error (with a pointer to ``--help``), a bad value or
file (:class:`pmol.errors.PmolError`, naming the option or field as written),
an output path that cannot be written (checked before anything is computed), a
file the system refuses to read or write (:class:`OSError`). Warnings raised
while a command runs are printed as one ``warning:`` line each after it
succeeds, and dropped when it fails (the error line says what went wrong).
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import re
import sys
import warnings
from collections.abc import Sequence
from types import ModuleType

from pmol.errors import InputError, PmolError

__all__ = ["main", "build_parser", "command_modules"]


class UsageError(Exception):
    """An argparse usage error (raised instead of printing the usage and exiting)."""

    def __init__(self, prog: str, message: str):
        super().__init__(message)
        self.prog = prog
        self.message = message


class HelpFormatter(argparse.HelpFormatter):
    """The one help style: each option's help, then ``(default: ...)`` when it has one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "%(default)" in text
            or action.required
            or default is None
            or default is False
            or default == argparse.SUPPRESS
            or isinstance(action, (argparse._HelpAction, argparse._VersionAction))
        ):
            return text
        if isinstance(default, (list, tuple)):
            default = " ".join(str(d) for d in default)
        return f"{text} (default: {str(default).replace('%', '%%')})"


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (see :class:`UsageError`)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", HelpFormatter)
        kwargs["add_help"] = False
        super().__init__(*args, **kwargs)
        self.add_argument("-h", "--help", action="help", help="Show this help and exit")

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(self.prog, message)


def command_modules() -> list[ModuleType]:
    """The sub-command modules (the private modules with a ``COMMAND``), by name."""
    mods = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name in ("_args", "_common"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "COMMAND"):
            mods.append(mod)
    return mods


def build_parser() -> Parser:
    """Build the argument parser with every registered sub-command."""
    from pmol import __version__

    parser = Parser(
        prog="pmol",
        description="Physical-Model-Oriented Learning: learn a UAV's setpoint shift "
        "from the flights of other UAVs.",
    )
    parser.add_argument(
        "--version",
        action="version",
        version=f"pmol {__version__}",
        help="Show the version and exit",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for mod in command_modules():
        aliases = list(getattr(mod, "ALIASES", ()))
        p = sub.add_parser(mod.COMMAND, aliases=aliases, help=mod.HELP, description=mod.HELP + ".")
        mod.add_arguments(p)
        p.set_defaults(
            _run=mod.run,
            _where=getattr(mod, "WHERE", {}),
            _writes=getattr(mod, "writes", None),
            _parser=p,
        )
    return parser


# ------------------------------------------------------------------ messages
_CHOICE = re.compile(r"argument (?P<arg>\S+): invalid choice: (?P<found>.+?) \(choose from (.+)\)")


def _usage_line(message: str) -> str:
    """argparse's message in pmol's form: ``WHERE: expected ..., found ...``."""
    m = _CHOICE.fullmatch(message)
    if m:
        choices = [c.strip().strip("'") for c in m.group(3).split(",")]
        found = m.group("found").strip("'")
        from pmol.validate import did_you_mean

        hint = did_you_mean(found, choices)
        msg = f"{m.group('arg')}: expected one of {choices}, found {found!r}"
        return msg + (f" ({hint})" if hint else "")
    if message.startswith("argument "):
        return message[len("argument ") :]
    return message


def _option_names(args: argparse.Namespace) -> dict[str, str]:
    """Library argument names (the options' dests) -> the options as typed."""
    parser: argparse.ArgumentParser | None = getattr(args, "_parser", None)
    names: dict[str, str] = {}
    if parser is not None:
        for action in parser._actions:
            if action.option_strings:
                names[action.dest] = max(action.option_strings, key=len)
    names.update(getattr(args, "_where", {}))
    return names


def _renamed(exc: InputError, args: argparse.Namespace) -> str:
    """The message of ``exc`` with a library argument name replaced by its option."""
    msg = str(exc)
    m = re.match(r"[A-Za-z_][A-Za-z0-9_]*", exc.where)
    if m is None or not msg.startswith(exc.where):
        return msg
    rest = exc.where[m.end() :]
    option = _option_names(args).get(m.group())
    if option is None or (rest and rest[0] not in "[."):
        return msg
    return option + rest + msg[len(exc.where) :]


def _check_paths(args: argparse.Namespace) -> None:
    """The declared outputs, checked before the command runs (see :mod:`pmol.cli._args`)."""
    from pmol.cli._args import INPUTS, OUTPUTS
    from pmol.io import check_output_dir, check_output_file

    writes = getattr(args, "_writes", None)
    if writes is not None and not writes(args):
        return
    inputs = {}
    for dest, flag in getattr(args, INPUTS, []):
        values = getattr(args, dest)
        for v in values if isinstance(values, list) else [values]:
            if v is not None:
                inputs[os.path.realpath(v)] = flag
    for dest, flag, kind in getattr(args, OUTPUTS, []):
        value = getattr(args, dest)
        if value is None:
            continue
        if kind == "file":
            check_output_file(value, flag)
            if os.path.realpath(value) in inputs:
                raise InputError(
                    flag,
                    "a path other than the inputs",
                    value,
                    hint=f"it is the {inputs[os.path.realpath(value)]} file",
                )
        else:
            check_output_dir(value, flag, overwrite=bool(getattr(args, "overwrite", False)))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pmol`` console script."""
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:
            args._parser.error(f"unrecognized arguments: {' '.join(extra)}")
    except UsageError as exc:
        print(
            f"{exc.prog}: error: {_usage_line(exc.message)} (see {exc.prog} --help)",
            file=sys.stderr,
        )
        return 2
    prog = f"pmol {args.command}"
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:  # the filters in force apply
            _check_paths(args)
            status = int(args._run(args) or 0)
    except InputError as exc:
        print(f"{prog}: error: {_renamed(exc, args)}", file=sys.stderr)
        return 2
    except PmolError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the output went to a pipe that closed (e.g. `| head`)
        sys.stderr.close()
        return 0
    except OSError as exc:  # a file the system refuses to read or write (or a full disk)
        what = exc.strerror or str(exc)
        where = f"{exc.filename}: " if exc.filename is not None else ""
        print(f"{prog}: error: {where}{what}", file=sys.stderr)
        return 2
    except MemoryError:
        print(
            f"{prog}: error: not enough memory for this input "
            "(see PMOL_MEMORY_BUDGET in the README)",
            file=sys.stderr,
        )
        return 2
    for w in caught:
        print(f"{prog}: warning: {str(w.message).splitlines()[0]}", file=sys.stderr)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
