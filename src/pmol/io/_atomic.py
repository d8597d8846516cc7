"""Atomic file and directory writes, and the checks of an output path made up front.

A crash (or an error) in the middle of writing never leaves a half-written file
in place of a good one, nor an output directory that looks complete.

* :func:`atomic_path` / :func:`atomic_write_bytes` write a file through a
  temporary sibling and :func:`os.replace`.
* :func:`staged_directory` writes a directory into a fresh hidden sibling and,
  when complete, swaps it into place whole: nothing of an earlier run survives
  beside the new files. It marks what it writes with a :data:`MARKER` file and
  replaces only a directory that is new, empty or so marked; any other
  directory is refused unless ``overwrite=True`` (``--overwrite`` on the command line).
* :func:`check_output_file` / :func:`check_output_dir` find every problem of an
  output path (an existing file or directory in the way, a parent that is a
  file, a name over the file system's limit, a directory that cannot be
  written) before anything is computed, and name the argument as the user
  wrote it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

from pmol.errors import InputError

#: File that :func:`staged_directory` puts in every directory it writes.
MARKER = ".pmol-output"
_MARKER_TEXT = (
    "This directory was written by pmol. pmol replaces it whole when it writes to the\n"
    "same output again; delete this file to protect the directory from that.\n"
)


def _name_max(directory: Path) -> int:
    try:
        return int(os.pathconf(directory, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - not POSIX
        return 255


def _existing_ancestor(path: Path) -> tuple[Path, list[str]]:
    """The nearest ancestor of ``path`` that exists, and the names below it to create."""
    missing: list[str] = []
    p = path
    while not os.path.lexists(p):
        missing.append(p.name)
        if p.parent == p:
            break
        p = p.parent
    return p, missing[::-1]


def _short(name: str) -> str:
    """A prefix for temporary siblings that keeps them well under ``NAME_MAX``."""
    return name[:40] or "out"


def _check_names(path: Path, where: str) -> Path:
    """Refuse names over the file system's limits; return the nearest existing ancestor."""
    anc, missing = _existing_ancestor(path)
    limit = _name_max(anc if anc.is_dir() else anc.parent)
    for name in [*missing, path.name]:
        if len(os.fsencode(name)) > limit:
            raise InputError(
                where,
                f"names of at most {limit} bytes (the file system's limit)",
                f"a name of {len(os.fsencode(name))} bytes",
            )
    try:
        path_max = int(os.pathconf(anc if anc.is_dir() else anc.parent, "PC_PATH_MAX"))
    except (OSError, ValueError, AttributeError):  # pragma: no cover - not POSIX
        path_max = 4096
    if len(os.fsencode(str(path.absolute()))) >= path_max:
        raise InputError(where, f"a path of less than {path_max} bytes", "a longer path")
    return anc


def _check_parent(path: Path, where: str, probe: bool) -> None:
    anc, _ = _existing_ancestor(path.parent if path.name else path)
    if not anc.is_dir():
        raise InputError(where, "a path under a directory", str(path), hint=f"{anc} is a file")
    if probe:
        try:
            fd, tmp = tempfile.mkstemp(prefix=".pmol-probe-", dir=anc)
        except OSError as exc:
            raise InputError(
                where,
                "a path in a directory pmol can write",
                str(path),
                hint=f"cannot create files in {anc}: {exc.strerror or exc}",
            ) from None
        os.close(fd)
        os.unlink(tmp)


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a pipe"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a special file"


def check_output_file(path: str | os.PathLike, where: str = "", *, probe: bool = True) -> Path:
    """Check that a file can be written at ``path``, before anything is computed.

    Refused: an empty path, an existing directory or device in the way, a parent
    that is a file, a name longer than the file system allows, and (with
    ``probe``) a directory in which no file can be created (tried with a file
    that is removed at once). ``where`` names the argument in the error
    (default: the path).
    """
    p = Path(path)
    where = where or str(path)
    if not str(path):
        raise InputError(where, "a file path", str(path))
    _check_names(p, where)
    if os.path.lexists(p):
        st = os.stat(p) if p.exists() else os.lstat(p)
        if not stat.S_ISREG(st.st_mode) and not stat.S_ISLNK(st.st_mode):
            raise InputError(where, "a new or a regular file", f"{p} is {_kind(st.st_mode)}")
    _check_parent(p, where, probe)
    return p


def _entries(p: Path) -> list[str]:
    try:
        return os.listdir(p)
    except OSError as exc:
        raise InputError(str(p), "a directory pmol can read", exc.strerror or str(exc)) from None


def check_output_dir(path: str | os.PathLike, where: str = "", *, overwrite: bool = False) -> Path:
    """Check that a directory can be written (or replaced) at ``path``, before computing.

    Refused: an empty path, an existing file in the way, a parent that is a
    file, a name too long, a parent in which nothing can be created, the
    current directory or one of its parents, and, unless ``overwrite``, a non-empty
    directory that pmol did not write (no :data:`MARKER` in it).
    """
    p = Path(path)
    where = where or str(path)
    if not str(path):
        raise InputError(where, "a directory path", str(path))
    _check_names(p, where)
    if os.path.lexists(p) and not p.is_dir():
        raise InputError(where, "a directory (new, empty or written by pmol)", f"{p} is a file")
    if p.is_dir():
        here = Path.cwd().resolve()
        target = p.resolve()
        if here == target or target in here.parents:
            raise InputError(
                where,
                "a directory that does not hold the current directory",
                str(path),
                hint="pmol replaces its output directory whole",
            )
        entries = _entries(p)
        if entries and MARKER not in entries and not overwrite:
            raise InputError(
                where,
                "a new or empty directory, or one pmol wrote",
                f"{p} with {len(entries)} entries pmol did not write",
                hint="choose another directory, or replace this one with --overwrite",
            )
    _check_parent(p.resolve() if p.is_dir() else p, where, probe=True)
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success move it onto ``path``.

    The temporary file is on the same file system, so the final
    :func:`os.replace` is atomic. On any exception the temporary file is removed
    and ``path`` is untouched. An output that cannot be a file (a directory in
    the way, a parent that is a file, a name too long) is refused first.
    """
    path = Path(path)
    check_output_file(path, probe=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{_short(path.name)}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp makes the file private (0600); give it the mode a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


@contextlib.contextmanager
def staged_directory(
    out: str | os.PathLike, *, overwrite: bool = False, where: str = ""
) -> Iterator[Path]:
    """Yield a staging directory; on success it replaces ``out`` whole.

    Files are written into a fresh hidden sibling of ``out``. Only when the
    block ends without an exception is it renamed to ``out`` (an existing
    ``out``, new, empty or written by pmol, is moved aside first and deleted
    after the swap). On an exception the staging directory is removed and
    ``out`` is left as it was. A non-empty ``out`` that pmol did not write is
    refused before the block runs, unless ``overwrite`` (see :func:`check_output_dir`).
    """
    out = Path(out)
    if out.is_symlink():  # replace the directory it points to, not the link
        out = out.resolve()
    check_output_dir(out, where, overwrite=overwrite)
    parent = out.parent if str(out.parent) else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{_short(out.name)}.", suffix=".staging", dir=parent))
    old: Path | None = None
    try:
        yield stage
        (stage / MARKER).write_text(_MARKER_TEXT)
        if out.is_dir():
            old = Path(tempfile.mkdtemp(prefix=f".{_short(out.name)}.", suffix=".old", dir=parent))
            os.replace(out, old)  # old is an empty directory: the rename replaces it
        try:
            os.replace(stage, out)
        except OSError:
            if old is not None:  # put the earlier output back
                os.replace(old, out)
                old = None
            raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
