"""The ``pmol`` command line: a thin layer over the library.

Every sub-command lives in its own module of this package and defines

* ``COMMAND``: its name on the command line,
* ``HELP``: one line of help,
* ``add_arguments(parser)``: its options,
* ``run(args) -> int``: the library calls it makes; returns the exit status.

Errors the user caused (:class:`pmol.errors.PmolError`, a missing file) end the
program with status 2 and one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

from pmol.errors import PmolError

__all__ = ["main", "build_parser"]


def _command_modules() -> list:
    mods = []
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{info.name}")
        if hasattr(mod, "COMMAND"):
            mods.append(mod)
    return mods


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser with every registered sub-command."""
    from pmol import __version__

    parser = argparse.ArgumentParser(
        prog="pmol",
        description="Physical-Model-Oriented Learning: learn a UAV's setpoint shift "
        "from the flights of other UAVs.",
    )
    parser.add_argument("--version", action="version", version=f"pmol {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _command_modules():
        aliases = list(getattr(mod, "ALIASES", ()))
        p = sub.add_parser(mod.COMMAND, aliases=aliases, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pmol`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except PmolError as exc:
        print(f"pmol {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        name = exc.filename if exc.filename is not None else exc
        print(f"pmol {args.command}: error: file not found: {name}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pmol {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the output went to a pipe that closed (e.g. `| head`)
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
