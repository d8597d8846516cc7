"""Progress: a callback through the runner, a status line only on a terminal."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
import time

import pytest

from pmol.progress import TerminalProgress, cli_progress, report
from pmol.scenario import load_builtin, run_scenario


class FakeTTY(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_report_without_a_callback_does_nothing_and_with_one_passes_everything():
    report(None, "nothing", 1, 2)
    seen = []
    report(lambda *a: seen.append(a), "step", 1, 4)
    assert seen == [("step", 1, 4)]


def test_the_line_is_drawn_kept_alive_and_cleared():
    tty = FakeTTY()
    with TerminalProgress(tty, interval=0.01) as p:
        p("flight of source0", 1, 4)
        time.sleep(0.05)  # the ticker redraws meanwhile
    text = tty.getvalue()
    assert text.count("\rpmol: flight of source0 1/4 (25 %)") >= 2
    assert text.endswith("\r")  # cleared: the last write blanks the line
    cleared = text.rsplit("\r", 2)[-2]
    assert cleared.strip() == ""


def test_no_display_off_a_terminal_or_when_quiet():
    assert cli_progress(stream=io.StringIO()) is None
    assert cli_progress(quiet=True, stream=FakeTTY()) is None
    p = cli_progress(stream=FakeTTY())
    assert isinstance(p, TerminalProgress)
    p.close()


def test_the_runner_reports_every_step_in_order():
    seen = []
    run_scenario(load_builtin("seed_unified"), progress=lambda *a: seen.append(a))
    whats = [w for w, _, _ in seen]
    assert whats[0].startswith("flight of source0")
    assert whats[1].startswith("learning") and whats[2].startswith("flights of the target")
    assert [d for _, d, _ in seen] == [1, 2, 3] and {t for *_, t in seen} == {4}


@pytest.mark.skipif(sys.platform == "win32", reason="needs a POSIX pseudo-terminal")
@pytest.mark.parametrize("quiet", [False, True])
def test_the_cli_draws_on_a_real_terminal_unless_quiet(tmp_path, quiet):
    master, slave = pty.openpty()
    argv = [sys.executable, "-m", "pmol", "demo", "--out", str(tmp_path / "d"), "--no-figures"]
    if quiet:
        argv.append("--quiet")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=slave, stdin=subprocess.DEVNULL)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    out, _ = proc.communicate(timeout=120)
    os.close(master)
    err = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0 and b"RMS error" in out
    assert ("pmol: flight of source0" in err) is not quiet
