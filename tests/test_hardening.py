"""Hostile input at every entry point: each case ends with status 2 and one line.

Every case runs ``pmol.cli.main`` in-process in a fresh working directory and
checks what the README promises for bad input:

* exit status 2 (usage errors too), nothing on stdout, exactly one line on
  stderr that starts with ``pmol`` and names the argument or field as the user
  wrote it (``where``); usage errors also point to ``--help``;
* no Python warning raised on the way (a warning would print before the line);
* nothing written or left behind: the working directory (inputs, earlier
  outputs, unrelated files) is byte-for-byte as before, with no staging files;
* under 2 s of wall time and under 1 GiB of new address space (``RLIMIT_AS`` is
  lowered to the current size + 1 GiB while the case runs, so an allocation
  that is not refused up front fails the case instead of swapping the machine).

The cases are the issue's list (issue 11, item 8) and, beyond it, a sweep of
hostile values over every command-line option and every scenario field
(``FUZZ_*``): there a value may also be valid (exit 0), but an error must still
be one line naming the option or field.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import math
import os
import resource
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from pmol.cli import main

from conftest import shared_data_dir

GIB = 2**30
TIME_LIMIT_S = 2.0
HARD_TIMEOUT_S = 30  # a case that hangs fails instead of hanging the suite

SECOND = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
FAST = {"num": [36.0], "den": [1.0, 7.2, 36.0]}


def scenario() -> dict:
    """A small valid scenario (251 samples) that every scenario case mutates."""
    return {
        "name": "hostile",
        "dt": 0.01,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0]],
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },
        "vehicles": {
            "A": {"x": SECOND, "y": SECOND, "z": SECOND},
            "B": {"x": FAST, "y": FAST, "z": FAST},
        },
        "target": {"vehicle": "B"},
        "sources": [
            {"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [4.0, 0.0, 0.0], "lead": 1}
        ],
        "learning": {"law": "exact", "robust_filter": {"kind": "none"}},
        "limits": {"max_shift": 5.0},
        "truth": {"noise_std": 0.0, "seed": 0},
    }


# ------------------------------------------------------------------ inputs
@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    """Valid input files every case may read (never written by a case)."""
    d = tmp_path_factory.mktemp("hardening-inputs")
    sc = scenario()
    (d / "sc.toml").write_text(tomli_w.dumps(sc))
    (d / "models.toml").write_text(tomli_w.dumps({"vehicles": sc["vehicles"]}))
    (d / "route.toml").write_text(tomli_w.dumps({"dt": sc["dt"], "reference": sc["reference"]}))
    with contextlib.redirect_stdout(None):
        argv = ["run", str(d / "sc.toml"), "--out", str(d / "run"), "--records", "--no-figures"]
        assert main(argv) == 0
        assert (
            main(["excite", "--dt", "0.01", "--duration", "20", "--out", str(d / "exc.csv")]) == 0
        )
    (d / "rec.csv").write_bytes((d / "run" / "records" / "source0.csv").read_bytes())
    # the route as CSV (t, ref_x, ref_y, ref_z)
    series = np.loadtxt(d / "run" / "series.csv", delimiter=",", skiprows=1)
    head = (d / "run" / "series.csv").read_text().splitlines()[0].split(",")
    cols = [head.index(c) for c in ("t", "target_ref_x", "target_ref_y", "target_ref_z")]
    np.savetxt(
        d / "route.csv", series[:, cols], delimiter=",", header="t,ref_x,ref_y,ref_z", comments=""
    )
    # a flight of A on the excitation route, as a record to identify
    from pmol.io import Flight, write_record
    from pmol.models import VehicleModel
    from pmol.sim import fly_linear

    exc = np.loadtxt(d / "exc.csv", delimiter=",", skiprows=1)
    ref = exc[:, 1:4]
    model = VehicleModel.from_table("A", sc["vehicles"]["A"], 0.01)
    pos = fly_linear(model, ref, np.zeros(3))
    pos = pos + 1e-4 * np.random.default_rng(0).standard_normal(pos.shape)
    write_record(Flight.from_arrays(route=ref, pos=pos, dt=0.01, vehicle="A"), d / "ident.csv")
    for p in d.rglob("*"):
        if p.is_file():
            p.chmod(0o444)
    return d


def _ulog() -> Path | None:
    data = shared_data_dir()
    p = None if data is None else data / "px4" / "sample_px4_events.ulg"
    return p if p is not None and p.is_file() else None


# ------------------------------------------------------------------ a case
@dataclass
class Case:
    """One hostile command line.

    ``argv`` may hold ``{in}`` (the inputs directory) and ``{w}`` (the working
    directory); ``where`` must appear in the error line (``None``: with
    ``may_pass``, an exit 0 is fine too); ``setup(w)`` prepares the working
    directory (files in the way, a bad scenario).
    """

    id: str
    argv: list[str]
    where: str | None
    setup: Callable[[Path], None] | None = None
    needs: str = ""
    may_pass: bool = False
    usage: bool = False
    marks: list = field(default_factory=list)


def _snapshot(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "link:" + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            out[rel] = "dir"
        else:
            out[rel] = "special"
    return out


def _address_space() -> int:
    with open("/proc/self/statm") as fh:
        return int(fh.read().split()[0]) * resource.getpagesize()


@contextlib.contextmanager
def _limits(extra_bytes: int, seconds: float):
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = _address_space() + extra_bytes
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))

    def _alarm(signum, frame):
        raise TimeoutError(f"the case ran over {seconds} s")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _run(case: Case, inputs: Path, work: Path, capsys) -> tuple[int, str, str, float, list]:
    argv = [a.replace("{in}", str(inputs)).replace("{w}", str(work)) for a in case.argv]
    capsys.readouterr()
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught, _limits(GIB, HARD_TIMEOUT_S):
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse's own exit (usage errors before the fix)
            code = exc.code if isinstance(exc.code, int) else 1
    elapsed = time.perf_counter() - t0
    out, err = capsys.readouterr()
    return code, out, err, elapsed, list(caught)


def check(case: Case, inputs: Path, tmp_path: Path, capsys, monkeypatch) -> None:
    if case.needs == "ulog":
        pytest.importorskip("pyulog", reason='needs the "logs" extra: pip install "pmol[logs]"')
        if _ulog() is None:
            pytest.skip(
                "shared/data/px4 not found (set PMOL_SHARED or put shared/ beside the repo)"
            )
    if case.needs == "rosbags":
        pytest.importorskip("rosbags", reason='needs the "ros" extra: pip install "pmol[ros]"')
    if case.needs == "rotorpy":
        pytest.importorskip(
            "rotorpy", reason='needs the "rotorpy" extra: pip install "pmol[rotorpy]"'
        )
    work = tmp_path / "w"
    work.mkdir()
    if case.setup is not None:
        case.setup(work)
    monkeypatch.chdir(work)
    before = _snapshot(work)
    code, out, err, elapsed, caught = _run(case, inputs, work, capsys)
    if case.may_pass and code == 0:
        return
    lines = err.splitlines()
    assert code == 2, f"exit {code}; stderr: {err[-2000:]}"
    assert len(lines) == 1 and err.endswith("\n"), f"not one line: {err[-2000:]!r}"
    line = lines[0]
    assert line.startswith("pmol") and " error: " in line, line
    assert "Traceback" not in err
    # a fuzzed value that is valid input may still give a shift the guard refuses to fly:
    # that refusal is an answer (it names the fix), not an input error
    refused = case.may_pass and "the shift is not flyable" in line
    if case.where is not None and not refused:
        where = case.where.replace("{in}", str(inputs)).replace("{w}", str(work))
        assert where in line, f"{where!r} not named in: {line}"
    if case.usage:
        assert "--help" in line, line
    assert out == "", f"stdout: {out[-500:]!r}"
    assert not caught, [str(w.message) for w in caught]
    assert _snapshot(work) == before, "the working directory changed"
    assert elapsed < TIME_LIMIT_S, f"{elapsed:.2f} s"


# ------------------------------------------------------------------ helpers
def _file(name: str, text: str | bytes = "x\n") -> Callable[[Path], None]:
    def setup(w: Path) -> None:
        p = w / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(text, bytes):
            p.write_bytes(text)
        else:
            p.write_text(text)

    return setup


def _dir_with_file(name: str) -> Callable[[Path], None]:
    return _file(f"{name}/notes.txt", "my own notes\n")


def _fifo(name: str) -> Callable[[Path], None]:
    return lambda w: os.mkfifo(w / name)


def _both(*setups: Callable[[Path], None]) -> Callable[[Path], None]:
    def setup(w: Path) -> None:
        for s in setups:
            s(w)

    return setup


DELETE = object()


def _mutated(path: str, value, base: dict | None = None) -> dict:
    data = copy.deepcopy(base if base is not None else scenario())
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        if isinstance(node, list):
            node = node[int(k)]
        else:
            node = node.setdefault(k, {})
    last = keys[-1]
    if isinstance(node, list):
        if value is DELETE:
            del node[int(last)]
        else:
            node[int(last)] = value
    elif value is DELETE:
        node.pop(last, None)
    else:
        node[last] = value
    return data


def _scenario_file(data: dict, name: str = "bad.toml") -> Callable[[Path], None]:
    return _file(name, tomli_w.dumps(data))


def run_case(id: str, data: dict, where: str, **kw) -> Case:
    return Case(
        f"scenario-{id}",
        ["run", "{w}/bad.toml", "--out", "{w}/out", "--no-figures"],
        where,
        _scenario_file(data),
        **kw,
    )


def field_case(path: str, value, where: str | None = None, **kw) -> Case:
    label = f"{path}={value!r}"[:60] if value is not DELETE else f"{path}-missing"
    return run_case(label, _mutated(path, value), where or path, **kw)


# ------------------------------------------------------------------ commands
LEARN = [
    "learn",
    "--from",
    "{in}/rec.csv",
    "--models",
    "{in}/models.toml",
    "--target",
    "B",
    "--route",
    "{in}/route.toml",
    "--out",
    "{w}/shift.csv",
]
EXCITE = ["excite", "--dt", "0.01", "--duration", "20", "--out", "{w}/e.csv"]
IDENTIFY = ["identify", "{in}/ident.csv", "--out", "{w}/m.toml"]
IMPORT = ["import-ulog", "ULOG", "--out", "{w}/r.csv"]
RUN = ["run", "{in}/sc.toml", "--out", "{w}/out", "--no-figures"]
DEMO = ["demo", "--out", "{w}/out", "--no-figures"]
REPRODUCE = ["reproduce", "--out", "{w}/out", "--no-figures"]
FILE_COMMANDS = {"learn": LEARN, "excite": EXCITE, "identify": IDENTIFY, "import-ulog": IMPORT}
DIR_COMMANDS = {"run": RUN, "demo": DEMO, "reproduce": REPRODUCE}


def _with(argv: list[str], option: str, value: str | None) -> list[str]:
    """``argv`` with ``option``'s value replaced (or the option added; None: removed)."""
    argv = list(argv)
    if option in argv:
        i = argv.index(option)
        if value is None:
            del argv[i : i + 2]
        else:
            argv[i + 1] = value
    elif value is not None:
        argv += [option, value]
    return argv


def _needs(argv: list[str]) -> str:
    return "ulog" if "ULOG" in argv else ""


def _cmd(id: str, argv: list[str], where: str | None, **kw) -> Case:
    kw.setdefault("needs", _needs(argv))
    return Case(id, argv, where, **kw)


CASES: list[Case] = []

# --- outputs (the list: an existing file, under a file, a long name, /proc, ...)
LONG = "n" * 300
for name, argv in FILE_COMMANDS.items():
    CASES += [
        _cmd(
            f"{name}-out-existing-dir",
            _with(argv, "--out", "{w}/d"),
            "--out",
            setup=_dir_with_file("d"),
        ),
        _cmd(
            f"{name}-out-empty-dir",
            _with(argv, "--out", "{w}/d"),
            "--out",
            setup=lambda w: (w / "d").mkdir(),
        ),
        _cmd(
            f"{name}-out-under-file", _with(argv, "--out", "{w}/f/x.csv"), "--out", setup=_file("f")
        ),
        _cmd(f"{name}-out-long-name", _with(argv, "--out", "{w}/" + LONG), "--out"),
        _cmd(f"{name}-out-long-dir", _with(argv, "--out", "{w}/" + LONG + "/x.csv"), "--out"),
        _cmd(f"{name}-out-under-proc", _with(argv, "--out", "/proc/pmol-hardening/x.csv"), "--out"),
        _cmd(f"{name}-out-in-proc", _with(argv, "--out", "/proc/x.csv"), "--out"),
        _cmd(f"{name}-out-fifo", _with(argv, "--out", "{w}/fifo"), "--out", setup=_fifo("fifo")),
        _cmd(f"{name}-out-empty", _with(argv, "--out", ""), "--out"),
        _cmd(f"{name}-out-missing", _with(argv, "--out", None), "--out", usage=True),
    ]
for name, argv in DIR_COMMANDS.items():
    CASES += [
        _cmd(f"{name}-out-existing-file", _with(argv, "--out", "{w}/f"), "--out", setup=_file("f")),
        _cmd(
            f"{name}-out-under-file", _with(argv, "--out", "{w}/f/out"), "--out", setup=_file("f")
        ),
        _cmd(f"{name}-out-long-name", _with(argv, "--out", "{w}/" + LONG), "--out"),
        _cmd(f"{name}-out-under-proc", _with(argv, "--out", "/proc/pmol-hardening/out"), "--out"),
        _cmd(
            f"{name}-out-unrelated-files",
            _with(argv, "--out", "{w}/d"),
            "--out",
            setup=_dir_with_file("d"),
        ),
        _cmd(f"{name}-out-cwd", _with(argv, "--out", "."), "--out", setup=_file("notes.txt")),
        _cmd(
            f"{name}-out-cwd-overwrite",
            [*_with(argv, "--out", "."), "--overwrite"],
            "--out",
            setup=_file("notes.txt"),
        ),
        _cmd(f"{name}-out-parent-overwrite", [*_with(argv, "--out", ".."), "--overwrite"], "--out"),
        _cmd(f"{name}-out-empty", _with(argv, "--out", ""), "--out"),
    ]
CASES += [
    _cmd("identify-plot-format", [*IDENTIFY, "--plot", "{w}/p.xyz"], "--plot"),
    _cmd(
        "learn-out-is-its-route",
        _with(_with(LEARN, "--route", "{w}/route.toml"), "--out", "{w}/route.toml"),
        "--out",
        setup=lambda w: (w / "route.toml").write_bytes(
            Path(os.environ["PMOL_HARDENING_IN"], "route.toml").read_bytes()
        ),
    ),
    _cmd(
        "identify-plot-existing-dir",
        [*IDENTIFY, "--plot", "{w}/p"],
        "--plot",
        setup=_dir_with_file("p"),
    ),
    _cmd(
        "identify-plot-under-file", [*IDENTIFY, "--plot", "{w}/f/p.png"], "--plot", setup=_file("f")
    ),
    _cmd("identify-plot-under-proc", [*IDENTIFY, "--plot", "/proc/p.png"], "--plot"),
    _cmd(
        "learn-out-is-its-record",
        _with(_with(LEARN, "--from", "{w}/rec.csv"), "--out", "{w}/rec.csv"),
        "--out",
        setup=lambda w: (w / "rec.csv").write_bytes(
            Path(os.environ["PMOL_HARDENING_IN"], "rec.csv").read_bytes()
        ),
    ),
]

# --- inputs: a directory, missing, empty, garbage
for label, argv, option, target in [
    ("run", RUN, None, "{in}/sc.toml"),
    ("learn-from", LEARN, "--from", "{in}/rec.csv"),
    ("learn-models", LEARN, "--models", "{in}/models.toml"),
    ("learn-route", LEARN, "--route", "{in}/route.toml"),
    ("identify", IDENTIFY, None, "{in}/ident.csv"),
    ("import-ulog", [*IMPORT[:1], "{w}/f.ulg", *IMPORT[2:]], None, "{w}/f.ulg"),
]:

    def swap(value: str, argv=argv, option=option, target=target) -> list[str]:
        if option is not None:
            return _with(argv, option, value)
        return [value if a == target else a for a in argv]

    CASES += [
        Case(f"{label}-input-is-dir", swap("{w}/d"), "{w}/d", setup=lambda w: (w / "d").mkdir()),
        Case(f"{label}-input-missing", swap("{w}/missing.x"), "{w}/missing.x"),
        Case(f"{label}-input-empty-path", swap(""), None, usage=False),
    ]
    if label != "import-ulog":
        ext = Path(target).suffix
        CASES += [
            Case(
                f"{label}-input-empty-file",
                swap("{w}/empty" + ext),
                None,
                setup=_file("empty" + ext, ""),
            ),
            Case(
                f"{label}-input-garbage",
                swap("{w}/junk" + ext),
                "junk",
                setup=_file("junk" + ext, b"\x00\xff\xfe junk ==\n[[["),
            ),
        ]
CASES += [
    Case(
        "run-input-huge-toml",
        ["run", "{w}/huge.toml", "--out", "{w}/o"],
        "huge.toml",
        setup=_file("huge.toml", "# padding\n" * 2_000_000),
    ),
    Case(
        "learn-target-dir-toml",
        _with(LEARN, "--target", "{w}/t.toml"),
        "t.toml",
        setup=lambda w: (w / "t.toml").mkdir(),
    ),
    Case(
        "import-ulog-not-a-ulog",
        ["import-ulog", "{w}/x.ulg", "--out", "{w}/r.csv"],
        "x.ulg",
        setup=_file("x.ulg", "not a log"),
    ),
    Case(
        "import-ulog-empty",
        ["import-ulog", "{w}/x.ulg", "--out", "{w}/r.csv"],
        "x.ulg",
        setup=_file("x.ulg", ""),
    ),
    Case(
        "import-ulog-truncated",
        ["import-ulog", "{w}/x.ulg", "--out", "{w}/r.csv"],
        "x.ulg",
        setup=_file("x.ulg", b"ULog\x01\x12"),
    ),
]


# --- route files (learn --route)
def route_case(id: str, text: str, where: str, name: str = "route_bad.toml", **kw) -> Case:
    return Case(
        f"route-{id}", _with(LEARN, "--route", "{w}/" + name), where, setup=_file(name, text), **kw
    )


ROUTE_TOML = (
    "dt = 0.01\n[reference]\nwaypoints = [[0, 0, 0], [1, 0, 0]]\n"
    "segment_time = 1.0\nfinal_hold = 0.5\n"
)
CASES += [
    route_case("reference-abc", 'dt = 0.01\nreference = "abc"\n', "reference"),
    route_case("reference-array", "dt = 0.01\nreference = [1, 2]\n", "reference"),
    route_case(
        "waypoints-abc", 'dt = 0.01\n[reference]\nwaypoints = "abc"\n', "reference.waypoints"
    ),
    route_case(
        "waypoints-2d",
        "dt = 0.01\n[reference]\nwaypoints = [[0, 0], [1, 0]]\n",
        "reference.waypoints[0]",
    ),
    route_case(
        "waypoints-huge",
        "dt = 0.01\n[reference]\nwaypoints = [[0, 0, 0], [1e300, 0, 0]]\n",
        "reference.waypoints[1]",
    ),
    route_case(
        "waypoints-nan",
        "dt = 0.01\n[reference]\nwaypoints = [[0, 0, 0], [nan, 0, 0]]\n",
        "reference.waypoints[1][0]",
    ),
    route_case(
        "shape",
        ROUTE_TOML.replace("segment_time", 'shape = "spline"\nsegment_time'),
        "reference.shape",
    ),
    route_case(
        "shap", ROUTE_TOML.replace("segment_time", 'shap = "step"\nsegment_time'), "reference.shap"
    ),
    route_case("dt-1e-9", ROUTE_TOML.replace("dt = 0.01", "dt = 1e-9"), "dt"),
    route_case("dt-1e-7", ROUTE_TOML.replace("dt = 0.01", "dt = 1e-7"), "dt"),
    route_case("dt-0", ROUTE_TOML.replace("dt = 0.01", "dt = 0"), "dt"),
    route_case("dt-abc", ROUTE_TOML.replace("dt = 0.01", 'dt = "abc"'), "dt"),
    route_case(
        "segment-huge",
        ROUTE_TOML.replace("segment_time = 1.0", "segment_time = 1e12"),
        "segment_time",
    ),
    route_case(
        "hold-nan",
        ROUTE_TOML.replace("final_hold = 0.5", "final_hold = nan"),
        "reference.final_hold",
    ),
    route_case("no-dt", ROUTE_TOML.replace("dt = 0.01\n", ""), "route_bad.toml"),
    route_case("csv-header-only", "t,ref_x,ref_y,ref_z\n", "route_bad.csv", name="route_bad.csv"),
    route_case(
        "csv-one-row", "t,ref_x,ref_y,ref_z\n0,0,0,0\n", "route_bad.csv", name="route_bad.csv"
    ),
    route_case("csv-empty", "", "route_bad.csv", name="route_bad.csv"),
    route_case("csv-no-columns", "a,b\n1,2\n3,4\n", "route_bad.csv", name="route_bad.csv"),
    route_case(
        "csv-text",
        "t,ref_x,ref_y,ref_z\n0,0,0,0\n0.01,a,0,0\n",
        "route_bad.csv",
        name="route_bad.csv",
    ),
    route_case(
        "csv-nan",
        "t,ref_x,ref_y,ref_z\n0,0,0,0\n0.01,nan,0,0\n0.02,0,0,0\n",
        "route_bad.csv",
        name="route_bad.csv",
    ),
    route_case(
        "csv-backwards",
        "t,ref_x,ref_y,ref_z\n0,0,0,0\n0.02,0,0,0\n0.01,0,0,0\n",
        "route_bad.csv",
        name="route_bad.csv",
    ),
    route_case(
        "csv-jitter",
        "t,ref_x,ref_y,ref_z\n0,0,0,0\n0.01,0,0,0\n0.025,0,0,0\n0.03,0,0,0\n",
        "route_bad.csv",
        name="route_bad.csv",
    ),
    route_case(
        "csv-huge",
        "t,ref_x,ref_y,ref_z\n0,0,0,0\n0.01,1e300,0,0\n0.02,0,0,0\n",
        "route_bad.csv",
        name="route_bad.csv",
    ),
    route_case(
        "csv-short-row",
        "t,ref_x,ref_y,ref_z\n0,0,0,0\n0.01,0\n",
        "route_bad.csv",
        name="route_bad.csv",
    ),
]


# --- model files (learn --models)
def model_case(id: str, vehicles: dict, where: str, **kw) -> Case:
    return Case(
        f"models-{id}",
        _with(LEARN, "--models", "{w}/m_bad.toml"),
        where,
        setup=_file("m_bad.toml", tomli_w.dumps({"vehicles": vehicles})),
        **kw,
    )


def _veh(**changes) -> dict:
    v = {"A": {"x": SECOND, "y": SECOND, "z": SECOND}, "B": {"x": FAST, "y": FAST, "z": FAST}}
    for path, value in changes.items():
        name, key = path.split("__", 1)
        if value is DELETE:
            del v[name][key]
        else:
            v[name][key] = value
    return v


CASES += [
    model_case(
        "coeff-1e300", _veh(A__x={"num": [1e300], "den": [1.0, 2.0, 1e300]}), "vehicles.A.x"
    ),
    model_case("num-1e300", _veh(A__x={"num": [1e300], "den": [1.0, 2.96, 16.0]}), "vehicles.A.x"),
    model_case(
        "den-1e-300", _veh(A__y={"num": [16.0], "den": [1e-300, 2.0, 16.0]}), "vehicles.A.y"
    ),
    model_case(
        "num-1e-300", _veh(A__y={"num": [1e-300], "den": [1.0, 2.96, 16.0]}), "vehicles.A.y"
    ),
    model_case(
        "damping-1e-300", _veh(A__z={"num": [16.0], "den": [1.0, 1e-300, 16.0]}), "vehicles.A.z"
    ),
    model_case("order-1000", _veh(A__z={"num": [1.0], "den": [1.0] * 1000}), "vehicles.A.z.den"),
    model_case("unstable", _veh(A__x={"num": [1.0], "den": [1.0, -1.0, 4.0]}), "vehicles.A.x"),
    model_case("typo-key", _veh(A__xx=SECOND), "vehicles.A.xx"),
    model_case("typo-num", _veh(A__x={"nmu": [16.0], "den": [1.0, 2.96, 16.0]}), "vehicles.A.x"),
    model_case("entry-str", _veh(A__x="x"), "vehicles.A.x"),
    model_case("num-str", _veh(A__x={"num": ["16"], "den": [1.0, 2.96, 16.0]}), "vehicles.A.x.num"),
    model_case(
        "num-bool", _veh(A__x={"num": [True], "den": [1.0, 2.96, 16.0]}), "vehicles.A.x.num"
    ),
    model_case("missing-axis", _veh(A__z=DELETE), "vehicles.A.z"),
    model_case("coupling-str", _veh(A__coupling="x"), "vehicles.A.coupling"),
    model_case("coupling-zz", _veh(A__coupling={"zz": SECOND}), "vehicles.A.coupling.zz"),
    model_case("identify", {"A": {"identify": True}, "B": _veh()["B"]}, "vehicles.A"),
    model_case("name-slash", {"a/b": _veh()["A"], "B": _veh()["B"]}, "a/b"),
    model_case("no-vehicles", {}, "m_bad.toml"),
    model_case("vehicle-str", {"A": "fast", "B": _veh()["B"]}, "vehicles.A"),
    Case("learn-target-unknown", _with(LEARN, "--target", "Q"), "--target"),
    Case("learn-target-empty", _with(LEARN, "--target", ""), "--target"),
]

# --- numbers on the command line (the list and a sweep over every option)
CASES += [
    _cmd("learn-max-shift--1", _with(LEARN, "--max-shift", "-1"), "--max-shift"),
    _cmd("learn-max-shift-0", _with(LEARN, "--max-shift", "0"), "--max-shift"),
    _cmd("learn-max-shift-nan", _with(LEARN, "--max-shift", "nan"), "--max-shift"),
    _cmd("learn-max-shift-inf", _with(LEARN, "--max-shift", "inf"), "--max-shift"),
    _cmd("learn-lowpass--1", _with(LEARN, "--lowpass-hz", "-1"), "--lowpass-hz"),
    _cmd("learn-lowpass-0", _with(LEARN, "--lowpass-hz", "0"), "--lowpass-hz"),
    _cmd("learn-lowpass-nan", _with(LEARN, "--lowpass-hz", "nan"), "--lowpass-hz"),
    _cmd("learn-lowpass-nyquist", _with(LEARN, "--lowpass-hz", "50"), "--lowpass-hz"),
    _cmd("learn-lowpass-1e-9", _with(LEARN, "--lowpass-hz", "1e-9"), "--lowpass-hz"),
    _cmd("learn-weights-text", _with(LEARN, "--weights", "a,b"), "--weights"),
    _cmd("learn-weights-nan", _with(LEARN, "--weights", "nan"), "--weights"),
    _cmd("learn-weights-negative", _with(LEARN, "--weights", "-1,2"), "--weights"),
    _cmd("learn-weights-count", _with(LEARN, "--weights", "0.5,0.5"), "--weights"),
    _cmd("learn-weights-sum", _with(LEARN, "--weights", "0.7"), "--weights"),
    _cmd("learn-law", _with(LEARN, "--law", "magic"), "--law", usage=True),
    _cmd("excite-dt-1e-9", _with(EXCITE, "--dt", "1e-9"), "--dt"),
    _cmd("excite-dt-1e-7", _with(EXCITE, "--dt", "1e-7"), "--dt"),
    _cmd("excite-duration-1e12", _with(EXCITE, "--duration", "1e12"), "--duration"),
    _cmd("excite-band-reversed", [*EXCITE, "--band", "3", "1"], "--band"),
    _cmd("excite-band-nyquist", [*EXCITE, "--band", "0.1", "1e9"], "--band"),
    _cmd("excite-band-one", [*EXCITE, "--band", "0.1"], "--band", usage=True),
    _cmd("excite-seed--1", _with(EXCITE, "--seed", "-1"), "--seed"),
    _cmd("excite-axes-q", _with(EXCITE, "--axes", "q"), "--axes"),
    _cmd("excite-axes-empty", _with(EXCITE, "--axes", ""), "--axes"),
    _cmd("excite-axes-double", _with(EXCITE, "--axes", "xx"), "--axes"),
    _cmd("excite-kind", _with(EXCITE, "--kind", "chirp"), "--kind", usage=True),
    _cmd("identify-holdout-1", [*IDENTIFY, "--holdout", "1"], "--holdout"),
    _cmd("identify-holdout-neg", [*IDENTIFY, "--holdout", "-0.1"], "--holdout"),
    _cmd("identify-order-0", [*IDENTIFY, "--order", "0"], "--order"),
    _cmd("identify-order-9", [*IDENTIFY, "--order", "9"], "--order"),
    _cmd("identify-delay--1", [*IDENTIFY, "--delay", "-1"], "--delay"),
    _cmd("identify-delay-huge", [*IDENTIFY, "--delay", "1000000000"], "--delay"),
    _cmd("identify-window-reversed", [*IDENTIFY, "--window", "5", "1"], "--window"),
    _cmd("identify-window-outside", [*IDENTIFY, "--window", "100", "200"], "--window"),
    _cmd("identify-window-nan", [*IDENTIFY, "--window", "nan", "1"], "--window"),
    _cmd("identify-axes-q", [*IDENTIFY, "--axes", "q"], "--axes"),
    _cmd("identify-name-slash", [*IDENTIFY, "--name", "a/b"], "--name"),
    _cmd("import-ulog-dt-1e-9", [*IMPORT, "--dt", "1e-9"], "--dt", needs="ulog"),
    _cmd("import-ulog-dt-0", [*IMPORT, "--dt", "0"], "--dt", needs="ulog"),
    _cmd("import-ulog-max-gap-0", [*IMPORT, "--max-gap", "0"], "--max-gap", needs="ulog"),
    _cmd("import-ulog-vehicle-slash", [*IMPORT, "--vehicle", ""], "--vehicle", needs="ulog"),
]

# --- the newer options of learn and import
CSVLOG = ["import", "{in}/ident.csv", "--format", "csv", "--out", "{w}/r.csv"]
CASES += [
    _cmd(
        "learn-inverse-weights-zero", _with(LEARN, "--inverse-weights", "0,0"), "--inverse-weights"
    ),
    _cmd("learn-inverse-weights-text", _with(LEARN, "--inverse-weights", "a"), "--inverse-weights"),
    _cmd(
        "learn-inverse-weights-one", _with(LEARN, "--inverse-weights", "1e-4"), "--inverse-weights"
    ),
    _cmd("learn-route-tolerance-0", _with(LEARN, "--route-tolerance", "0"), "--route-tolerance"),
    _cmd(
        "learn-route-tolerance-nan", _with(LEARN, "--route-tolerance", "nan"), "--route-tolerance"
    ),
    _cmd("learn-geofence-min-two", _with(LEARN, "--geofence-min", "1,2"), "--geofence-min"),
    _cmd("learn-geofence-min-text", _with(LEARN, "--geofence-min", "a,b,c"), "--geofence-min"),
    _cmd("learn-geofence-max-nan", _with(LEARN, "--geofence-max", "nan,1,1"), "--geofence-max"),
    _cmd("learn-geofence-max-inf", _with(LEARN, "--geofence-max", "inf,1,1"), "--geofence-max"),
    _cmd(
        "learn-geofence-reversed",
        [*LEARN, "--geofence-min", "1,1,1", "--geofence-max", "0,0,0"],
        "--geofence-max",
    ),
    _cmd(
        "learn-geofence-without-start",
        _with(LEARN, "--geofence-min", "0.5,-5,-5"),
        "--geofence-min",
    ),
    _cmd(
        "learn-geofence-infeasible",
        [*LEARN, "--max-shift", "0.01", "--geofence-max", "0.5,5,5"],
        "--geofence-max",
    ),
    _cmd("learn-max-overshoot-0", _with(LEARN, "--max-overshoot", "0"), "--max-overshoot"),
    _cmd("learn-max-overshoot--1", _with(LEARN, "--max-overshoot", "-1"), "--max-overshoot"),
    _cmd("learn-max-overshoot-nan", _with(LEARN, "--max-overshoot", "nan"), "--max-overshoot"),
    _cmd("learn-max-overshoot-two", _with(LEARN, "--max-overshoot", "1,2"), "--max-overshoot"),
    _cmd("learn-robust-bogus", _with(LEARN, "--robust-filter", "magic"), "--robust-filter"),
    _cmd("learn-robust-lowpass-no-hz", _with(LEARN, "--robust-filter", "lowpass"), "--lowpass-hz"),
    _cmd("import-format-bogus", _with(CSVLOG, "--format", "xls"), "--format", usage=True),
    _cmd("import-map-bogus", [*CSVLOG, "--map", "t=nope"], "--map"),
    _cmd("import-map-unknown-key", [*CSVLOG, "--map", "tt=t"], "--map"),
    _cmd("import-time-unit", [*CSVLOG, "--time-unit", "fortnight"], "--time-unit", usage=True),
    _cmd("import-csv-max-gap--1", [*CSVLOG, "--max-gap", "-1"], "--max-gap"),
    Case(
        "import-garbage-bin",
        ["import", "{w}/x.bin", "--out", "{w}/r.csv"],
        "x.bin",
        setup=_file("x.bin", b"\xa3\x95" + b"\x00" * 64),
    ),
    Case(
        "import-garbage-tlog",
        ["import", "{w}/x.tlog", "--out", "{w}/r.csv"],
        "x.tlog",
        setup=_file("x.tlog", b"\xfe\x09" + b"\x01" * 64),
    ),
    field_case(
        "learning.robust_filter", {"kind": "causal-lowpass"}, "learning.robust_filter.cutoff_hz"
    ),
    field_case(
        "learning.robust_filter",
        {"kind": "auto", "cutoff_hz": 2.0},
        "learning.robust_filter.cutoff_hz",
    ),
]

# --- CSV as found in the wild, Crazyflie logs and ROS bags (import)
WILD_MAP = "t=t,pos_x=p[0],pos_y=p[1],pos_z=p[2],setpoint_x=s[0],setpoint_y=s[1],setpoint_z=s[2]"
WILD = "t,p,s\n" + "".join(
    f'{i / 100:.2f},"[{i / 100:.2f}, 0, 1]","[{i / 100:.2f}, 0, 1]"\n' for i in range(20)
)
CFLOG = "Timestamp,stateEstimate.x,stateEstimate.y,stateEstimate.z,ctrltarget.x,ctrltarget.y\n"
WILDLOG = ["import", "{w}/wild.csv", "--out", "{w}/r.csv", "--map", WILD_MAP]
BAG = ["import", "{w}/bag", "--pos-topic", "/cf1/pose", "--setpoint-topic", "/cf1/sp"]
BAG += ["--out", "{w}/r.csv"]


def _bag(truncate: bool = False, kind: str = "pose") -> Callable[[Path], None]:
    """A rosbag2 (MCAP) folder with /cf1/pose (PoseStamped, or a String) and /cf1/sp."""

    def setup(w: Path) -> None:
        sys.path.insert(0, str(Path(__file__).parent))
        from rosbag_writer import write_bag

        t = 100.0 + 0.01 * np.arange(50)
        p = np.column_stack([np.zeros(50), np.zeros(50), np.ones(50)])
        write_bag(w / "bag", t, p, p, storage="mcap", setpoint_topic="/cf1/sp")
        if truncate:
            f = next((w / "bag").glob("*.mcap"))
            f.write_bytes(f.read_bytes()[:400])

    return setup


CASES += [
    Case(
        "import-wild-vector-short",
        [*WILDLOG[:-1], WILD_MAP.replace("p[2]", "p[5]")],
        "column 'p'",
        setup=_file("wild.csv", WILD),
    ),
    Case(
        "import-wild-vector-whole",
        [*WILDLOG[:-1], WILD_MAP.replace("p[0]", "p")],
        "column 'p'",
        setup=_file("wild.csv", WILD),
    ),
    Case(
        "import-wild-no-common-axis",
        [*WILDLOG[:-1], "t=t,pos_x=p[0],setpoint_y=s[1]"],
        "--map",
        setup=_file("wild.csv", WILD),
    ),
    Case(
        "import-wild-text-time",
        WILDLOG,
        "line 3, column 't'",
        setup=_file("wild.csv", WILD.replace("\n0.01,", "\nsoon,", 1)),
    ),
    Case(
        "import-wild-quote-open",
        WILDLOG,
        "wild.csv",
        setup=_file("wild.csv", 't,p,s\n0,"[1, 2, 3],"[1,2,3]"\n'),
    ),
    Case(
        "import-crazyflie-no-setpoint-z",
        ["import", "{w}/cf.csv", "--format", "crazyflie", "--out", "{w}/r.csv"],
        "ctrltarget",
        setup=_file("cf.csv", CFLOG + "0,0,0,0,0,0\n"),
    ),
    Case(
        "import-bag-folder-without-metadata",
        [*BAG[:2], "--out", "{w}/r.csv"],
        "bag",
        setup=lambda w: (w / "bag").mkdir(),
        usage=False,
    ),
    Case(
        "import-bag-missing-topic",
        _with(BAG, "--pos-topic", "/cf1/odom"),
        "/cf1/odom",
        setup=_bag(),
        needs="rosbags",
    ),
    Case(
        "import-bag-no-pos-topic",
        _with(BAG, "--pos-topic", None),
        "--pos-topic",
        setup=_bag(),
        needs="rosbags",
    ),
    Case("import-bag-truncated", BAG, "bag", setup=_bag(truncate=True), needs="rosbags"),
    Case(
        "import-bag-frame-on-csv",
        [*WILDLOG, "--frame", "cf1"],
        "--frame",
        setup=_file("wild.csv", WILD),
    ),
    Case(
        "import-window-reversed",
        [*WILDLOG, "--window", "5:1"],
        "--window",
        usage=True,
        setup=_file("wild.csv", WILD),
    ),
    Case(
        "import-window-outside",
        [*WILDLOG, "--window", "100:200"],
        "--window",
        setup=_file("wild.csv", WILD),
    ),
    Case(
        "import-list-not-a-bag",
        ["import", "{w}/wild.csv", "--list"],
        "--list",
        setup=_file("wild.csv", WILD),
    ),
]

# --- usage errors: one line with a pointer to --help
CASES += [
    Case("usage-no-command", [], "COMMAND", usage=True),
    Case("usage-unknown-command", ["lern"], "lern", usage=True),
    Case("usage-run-no-scenario", ["run", "--out", "{w}/o"], "SCENARIO", usage=True),
    Case("usage-excite-missing", ["excite", "--dt", "0.01"], "--duration", usage=True),
    Case("usage-excite-dt-no-value", ["excite", "--dt"], "--dt", usage=True),
    Case("usage-excite-dt-text", _with(EXCITE, "--dt", "fast"), "--dt", usage=True),
    Case("usage-unknown-option", [*EXCITE, "--frobnicate", "1"], "--frobnicate", usage=True),
    Case(
        "usage-extra-positional",
        ["run", "{in}/sc.toml", "{in}/sc.toml", "--out", "{w}/o"],
        "sc.toml",
        usage=True,
    ),
    Case(
        "usage-demo-scenario",
        ["demo", "--scenario", "bogus", "--out", "{w}/o"],
        "--scenario",
        usage=True,
    ),
    Case("usage-ambiguous", [*EXCITE, "--max", "1"], "--max", usage=True),
]

# --- scenario fields (the list, then every table)
CASES += [
    field_case("dt", 1e-9),
    field_case("dt", 1e-7),
    field_case("dt", 0.0),
    field_case("dt", -0.01),
    field_case("dt", math.nan),
    field_case("dt", math.inf),
    field_case("dt", "abc"),
    field_case("dt", True),
    field_case("dt", [0.01]),
    field_case("dt", DELETE),
    run_case("unknown-top-dtt", {**scenario(), "dtt": 0.01}, "dtt"),
    field_case("name", 5),
    field_case("name", ""),
    field_case("reference", "abc"),
    field_case("reference", DELETE),
    field_case("reference.waypoints", "x"),
    field_case("reference.waypoints", [[0, 0, 0]]),
    field_case("reference.waypoints", [[0, 0, 0], [1e300, 0, 0]], "reference.waypoints[1]"),
    field_case("reference.waypoints", [[0, 0, 0], ["a", 0, 0]], "reference.waypoints[1][0]"),
    field_case("reference.shape", "spline"),
    field_case("reference.shape", 3),
    field_case("reference.segment_time", 0),
    field_case("reference.segment_time", 1e12, "reference.segment_time"),
    field_case("reference.final_hold", 1e12, "reference.final_hold"),
    field_case("reference.final_hold", -1),
    field_case("reference.shap", "step"),
    field_case("vehicles", "abc"),
    field_case("vehicles", {}),
    field_case("vehicles.A", "x"),
    field_case("vehicles.A.xx", SECOND),
    field_case("vehicles.A.x", {"num": [1e300], "den": [1.0, 2.0, 1e300]}),
    field_case("vehicles.A.x", {"num": [16.0], "den": [1.0] * 1000}, "vehicles.A.x.den"),
    field_case("vehicles.A.x.num", "x"),
    field_case("vehicles.A.x.den", DELETE),
    field_case("vehicles.A.coupling", {"zz": SECOND}, "vehicles.A.coupling.zz"),
    field_case("vehicles.A.description", 5),
    run_case("vehicle-name-slash", _mutated("vehicles.a/b", _veh()["A"]), "a/b"),
    run_case(
        "identify-no-truth", _mutated("vehicles.A", {"identify": True}), "vehicles.A.identify"
    ),
    run_case(
        "identify-typo",
        _mutated("vehicles.A", {"identify": True, "identification": {"duraton": 40}}),
        "vehicles.A.identification.duraton",
    ),
    run_case(
        "identify-huge",
        _mutated(
            "truth.vehicles.A",
            _veh()["A"],
            _mutated("vehicles.A", {"identify": True, "identification": {"duration": 1e9}}),
        ),
        "vehicles.A.identification.duration",
    ),
    run_case(
        "identify-order",
        _mutated("vehicles.A", {"identify": True, "identification": {"order": 99}}),
        "vehicles.A.identification.order",
    ),
    field_case("target", "B"),
    field_case("target.vehicle", "Q"),
    field_case("target.vehicle", DELETE),
    field_case("target.extra", 1),
    field_case("sources", "x"),
    field_case("sources", []),
    field_case("sources.0", "x", "sources[0]"),
    field_case("sources.0", {}, "sources[0].vehicle"),
    field_case("sources.0.scale", "big", "sources[0].scale"),
    field_case("sources.0.scale", [0.0, 1.0, 1.0], "sources[0].scale"),
    field_case("sources.0.scale", [1e300, 1.0, 1.0], "sources[0].scale"),
    field_case("sources.0.scale", [1.0, 1.0], "sources[0].scale"),
    field_case("sources.0.start", [math.nan, 0.0, 0.0], "sources[0].start[0]"),
    field_case("sources.0.start", [1e300, 0.0, 0.0], "sources[0].start"),
    field_case("sources.0.lead", -1, "sources[0].lead"),
    field_case("sources.0.lead", 1.5, "sources[0].lead"),
    field_case("sources.0.lead", "some", "sources[0].lead"),
    field_case("sources.0.lead", True, "sources[0].lead"),
    field_case("sources.0.weight", -1.0, "sources[0].weight"),
    field_case("sources.0.weight", math.nan, "sources[0].weight"),
    field_case("sources.0.weight", 0.7, "sources[].weight"),
    field_case("sources.0.weight", "x", "sources[0].weight"),
    field_case("sources.0.learns_from", [0], "sources[0].learns_from"),
    field_case("sources.0.learns_from", "x", "sources[0].learns_from"),
    field_case("sources.0.name", "a/b", "sources[0].name"),
    field_case("sources.0.name", "", "sources[0].name"),
    field_case("sources.0.name", 5, "sources[0].name"),
    field_case("sources.0.name", "x" * 100, "sources[0].name"),
    field_case("sources.0.scael", [1, 1, 1], "sources[0].scael"),
    run_case(
        "sources-duplicate-name",
        _mutated(
            "sources",
            [
                {"vehicle": "A", "name": "leader", "weight": 0.5},
                {"vehicle": "A", "name": "leader", "weight": 0.5, "lead": 2},
            ],
        ),
        "sources[1].name",
    ),
    field_case("learning", "x"),
    field_case("learning.law", "magic"),
    field_case("learning.lwa", "exact"),
    field_case("learning.robust_filter", "x"),
    field_case("learning.robust_filter", {"kind": "lowpass"}, "learning.robust_filter.cutoff_hz"),
    field_case(
        "learning.robust_filter",
        {"kind": "lowpass", "cutoff_hz": 80.0},
        "learning.robust_filter.cutoff_hz",
    ),
    field_case(
        "learning.robust_filter",
        {"kind": "lowpass", "cutoff_hz": -1.0},
        "learning.robust_filter.cutoff_hz",
    ),
    field_case(
        "learning.robust_filter",
        {"kind": "lowpass", "cutoff_hz": 1e-9},
        "learning.robust_filter.cutoff_hz",
    ),
    field_case("learning.robust_filter", {"kind": "bogus"}, "learning.robust_filter.kind"),
    field_case(
        "learning.robust_filter",
        {"kind": "none", "cutof_hz": 2.0},
        "learning.robust_filter.cutof_hz",
    ),
    field_case("learning.inverse", "magic"),
    field_case("learning.uncertainty", {"bond": 0.3}, "learning.uncertainty.bond"),
    field_case("learning.uncertainty", {"bound": -1.0}, "learning.uncertainty.bound"),
    field_case("learning.inverse_weights", [0.0, 0.0]),
    field_case("learning.inverse_weights", [1.0]),
    field_case("learning.inverse_weights", ["a", 1.0], "learning.inverse_weights[0]"),
    field_case("limits.max_shfit", 1.0),
    field_case("limits.max_shift", -1.0),
    field_case("limits.max_shift", math.nan),
    field_case("limits.max_shift", "x"),
    field_case("limits.max_speed", 0.0),
    field_case("truth.noise_std", -1.0),
    field_case("truth.noise_std", 1e300),
    field_case("truth.noise_std", "x"),
    field_case("truth.noize_std", 0.1),
    field_case("truth.seed", -1),
    field_case("truth.seed", 1.5),
    field_case("truth.seed", "x"),
    field_case("truth.source_noise_std", [0.1, 0.2]),
    field_case("truth.vehicles.Q", _veh()["A"], "truth.vehicles.Q"),
    field_case("truth.vehicles.A", "x"),
    field_case(
        "truth.vehicles.A",
        {"x": SECOND, "y": SECOND, "z": SECOND, "w": SECOND},
        "truth.vehicles.A.w",
    ),
    field_case("iterations.trials", 1000000000),
    field_case("iterations.trials", -1),
    field_case("iterations.trials", 1.5),
    field_case("iterations.trials", "3"),
    field_case("iterations.trials", True),
    field_case("iterations.trails", 2),
    field_case("iterations.law", "magic"),
    field_case("iterations.start", "x"),
    field_case("iterations.gains", "x"),
    field_case("iterations.gains", {"bogus": 1}, "iterations.gains.bogus"),
    field_case("iterations.gains", {"lamda": 1e-4}, "iterations.gains.lamda"),
    field_case("iterations.gains", {"lam": -1.0}, "iterations.gains.lam"),
    field_case("iterations.gains", {"lam": "x"}, "iterations.gains.lam"),
    field_case("iterations.gains", {"kp": 1.0}, "iterations.gains.kp"),
    field_case("iterations.gains", {"q_hz": -1.0}, "iterations.gains.q_hz"),
    field_case("iterations.gains", {"q_hz": 1e9}, "iterations.gains.q_hz"),
    # output bounds apply to the transfer too: one no shift within max_shift can keep (the
    # route reaches x = 1), and one that leaves out the start point
    run_case(
        "geofence-infeasible",
        {**scenario(), "limits": {"max_shift": 0.01, "geofence_max": [0.5, 5.0, 5.0]}},
        "limits.geofence_max",
    ),
    run_case(
        "geofence-without-start",
        _mutated("limits.geofence_min", [0.1, -5.0, -5.0]),
        "limits.geofence_min",
    ),
    field_case("limits.geofence_min", [1.0, 1.0], "limits.geofence_min"),
    field_case("limits.geofence_max", [1.0, "x", 2.0]),
    field_case("limits.max_overshoot", -0.1),
    field_case("iterations.step", 1.5),
    field_case("iterations.output_margin", -0.01),
]
ROTORPY = [
    ({"rotorpy": "crazyflei"}, "truth.vehicles.A.rotorpy"),
    ({"rotorpy": "crazyflie", "mas": 0.03}, "truth.vehicles.A.mas"),
    ({"rotorpy": "crazyflie", "feedfoward": "none"}, "truth.vehicles.A.feedfoward"),
    ({"rotorpy": "crazyflie", "wind": "x"}, "truth.vehicles.A.wind"),
    ({"rotorpy": "crazyflie", "aero": "yes"}, "truth.vehicles.A.aero"),
    (
        {"rotorpy": "crazyflie", "controller_overrides": {"mas": 0.03}},
        "truth.vehicles.A.controller_overrides.mas",
    ),
    ({"rotorpy": "crazyflie", "mass": -1.0}, "truth.vehicles.A.mass"),
    ({"rotorpy": 5}, "truth.vehicles.A.rotorpy"),
]
CASES += [field_case("truth.vehicles.A", table, where, needs="rotorpy") for table, where in ROTORPY]


# ------------------------------------------------------------------ fuzz
NUMBERS = ["", "-1", "0", "nan", "inf", "-inf", "1e-9", "1e300", "x", "-", "1,2"]
OPTIONS = {
    "excite": (
        EXCITE,
        ["--dt", "--duration", "--amplitude", "--max-speed", "--max-accel", "--seed"],
    ),
    "learn": (LEARN, ["--max-shift", "--lowpass-hz", "--weights"]),
    "identify": (IDENTIFY, ["--holdout", "--delay", "--order"]),
    "import-ulog": (IMPORT, ["--dt", "--max-gap"]),
}
FUZZ_OPTIONS = [
    Case(
        f"fuzz-{cmd}{opt}={value}", _with(argv, opt, value), opt, needs=_needs(argv), may_pass=True
    )
    for cmd, (argv, opts) in OPTIONS.items()
    for opt in opts
    for value in NUMBERS
]

VALUES = [DELETE, "x", -1, 0, 1e300, math.nan, True, [], {}, [1, 2]]
FIELDS = [
    "name",
    "dt",
    "reference.waypoints",
    "reference.shape",
    "reference.segment_time",
    "reference.final_hold",
    "vehicles.A.x",
    "vehicles.A.x.num",
    "vehicles.A.x.den",
    "vehicles.B.z.den",
    "vehicles.A.coupling",
    "target.vehicle",
    "sources.0.vehicle",
    "sources.0.scale",
    "sources.0.start",
    "sources.0.lead",
    "sources.0.weight",
    "sources.0.learns_from",
    "sources.0.name",
    "learning.law",
    "learning.robust_filter",
    "learning.inverse",
    "learning.uncertainty",
    "learning.inverse_weights",
    "limits.max_shift",
    "limits.max_speed",
    "truth.noise_std",
    "truth.seed",
    "truth.source_noise_std",
    "truth.vehicles",
    "iterations.trials",
    "iterations.law",
    "iterations.start",
    "iterations.gains",
]
# an error about a field names its table at least (a value may also be valid: exit 0)
FUZZ_FIELDS = [
    run_case(
        f"fuzz-{path}={'missing' if v is DELETE else repr(v)[:20]}",
        _mutated(path, v),
        path.split(".")[0],
        may_pass=True,
    )
    for path in FIELDS
    for v in VALUES
]


def _params(cases: list[Case]):
    return [pytest.param(c, id=c.id, marks=c.marks) for c in cases]


@pytest.fixture(autouse=True)
def _inputs_env(inputs, monkeypatch):
    monkeypatch.setenv("PMOL_HARDENING_IN", str(inputs))


@pytest.mark.parametrize("case", _params(CASES))
def test_hostile_input(case, inputs, tmp_path, capsys, monkeypatch):
    if "ULOG" in case.argv:
        case = Case(
            **{**case.__dict__, "argv": [str(_ulog()) if a == "ULOG" else a for a in case.argv]}
        )
    check(case, inputs, tmp_path, capsys, monkeypatch)


@pytest.mark.parametrize("case", _params(FUZZ_OPTIONS + FUZZ_FIELDS))
def test_fuzz(case, inputs, tmp_path, capsys, monkeypatch):
    if "ULOG" in case.argv:
        case = Case(
            **{**case.__dict__, "argv": [str(_ulog()) if a == "ULOG" else a for a in case.argv]}
        )
    check(case, inputs, tmp_path, capsys, monkeypatch)


# ------------------------------------------------------------------ the real program
@pytest.mark.parametrize(
    "argv,where",
    [
        (["excite", "--dt", "x"], "--dt"),
        (["run", "missing.toml", "--out", "o"], "missing.toml"),
    ],
)
def test_console_script_prints_one_line(argv, where, tmp_path):
    """The installed program (not only ``main``): exit 2, one line on stderr, no traceback."""
    proc = subprocess.run(
        [sys.executable, "-m", "pmol", *argv],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
        env={**os.environ, "PYTHONWARNINGS": "default"},
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and where in proc.stderr, proc.stderr
    assert list(tmp_path.iterdir()) == []
