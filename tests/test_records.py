"""Tests of pmol.io: the Flight format, its files and its checks."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from pmol.errors import InputError, OptionalDependencyError
from pmol.io import COLUMNS, Flight, read_record, write_record

DATA = Path(__file__).resolve().parent / "data" / "records"


def make_record(n: int = 200, seed: int = 1, dt: float = 0.01, t0: float = 2.5) -> Flight:
    rng = np.random.default_rng(seed)
    ref = np.cumsum(rng.normal(scale=0.1, size=(n, 3)), axis=0) + [3.0, -1.0, 2.0]
    shift = rng.normal(scale=1e-2, size=(n, 3))
    pos = ref + rng.normal(scale=0.05, size=(n, 3))
    return Flight.from_arrays(
        route=ref,
        shift=shift,
        pos=pos,
        dt=dt,
        t0=t0,
        vehicle="crazyflie-2",
        scale=[0.5, 0.5, 1.0 / 3.0],
        start=[1.0, 2.0, 0.1],
        origin=[0.0, 0.0, 0.0],
        meta={"source": "synthetic", "nested": {"a": [1, 2.5, "x"]}},
    )


def write_text(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def plain_csv(path: Path, n: int = 5, dt: float = 0.1, edit=None) -> Path:
    """A plain CSV (no metadata), rows as lists of strings; ``edit(rows)`` may alter them."""
    head = "t,ref_x,ref_y,ref_z,setpoint_x,setpoint_y,setpoint_z,pos_x,pos_y,pos_z"
    rows = [[repr(k * dt)] + [repr(0.1 * k + j) for j in range(9)] for k in range(n)]
    if edit is not None:
        edit(rows)
    return write_text(path, head + "\n" + "\n".join(",".join(r) for r in rows) + "\n")


# --------------------------------------------------------------- round trips
@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_round_trip_is_bit_exact(tmp_path, ext):
    rec = make_record()
    out = write_record(rec, tmp_path / f"flight.{ext}")
    back = read_record(out)
    assert back.equals(rec)
    for f in ("t", "route", "setpoint", "pos", "shift", "scale", "start", "origin"):
        assert getattr(back, f).dtype == np.float64
        np.testing.assert_array_equal(getattr(back, f), getattr(rec, f))
    assert back.dt == rec.dt and back.vehicle == "crazyflie-2"
    assert back.meta == {"source": "synthetic", "nested": {"a": [1, 2.5, "x"]}}


def test_csv_parquet_csv_gives_the_same_bytes(tmp_path):
    rec = make_record(n=50)
    a = write_record(rec, tmp_path / "a.csv")
    p = write_record(read_record(a), tmp_path / "b.parquet")
    b = write_record(read_record(p), tmp_path / "c.csv")
    assert a.read_bytes() == b.read_bytes()


def test_csv_layout(tmp_path):
    rec = make_record(n=3)
    lines = write_record(rec, tmp_path / "r.csv").read_text().splitlines()
    assert lines[0].startswith("# pmol-record {")
    header = json.loads(lines[0][len("# pmol-record ") :])
    assert header["dt"] == 0.01 and header["vehicle"] == "crazyflie-2"
    assert header["scale"] == [0.5, 0.5, 1.0 / 3.0]
    assert lines[1].split(",") == list(COLUMNS)
    assert len(lines) == 2 + 3
    # repr-exact: each value parses back to the same double
    first = [float(v) for v in lines[2].split(",")]
    assert first[0] == rec.t[0] and first[1:4] == list(rec.route[0])
    assert first[10:13] == list(rec.shift[0])


def test_parquet_metadata_is_json_in_schema(tmp_path):
    pq = pytest.importorskip(
        "pyarrow.parquet", reason='needs the "logs" extra: pip install "pmol[logs]"'
    )
    rec = make_record(n=4)
    table = pq.read_table(write_record(rec, tmp_path / "r.parquet"))
    assert table.column_names == list(COLUMNS)
    header = json.loads(table.schema.metadata[b"pmol-record"])
    assert header["origin"] == [0.0, 0.0, 0.0] and header["meta"]["source"] == "synthetic"


def test_plain_parquet_without_metadata(tmp_path):
    pa = pytest.importorskip("pyarrow", reason='needs the "logs" extra: pip install "pmol[logs]"')
    pq = pytest.importorskip(
        "pyarrow.parquet", reason='needs the "logs" extra: pip install "pmol[logs]"'
    )
    t = 0.02 * np.arange(6)
    cols = {"t": t}
    for g, off in (("ref", 0.0), ("setpoint", 0.5), ("pos", 0.1)):
        for j, a in enumerate("xyz"):
            cols[f"{g}_{a}"] = t + off + j
    pq.write_table(pa.table(cols), tmp_path / "mine.parquet")
    rec = read_record(tmp_path / "mine.parquet")
    assert rec.vehicle == "mine" and rec.dt == pytest.approx(0.02, rel=1e-15)
    np.testing.assert_allclose(rec.shift, 0.5, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(rec.start, [0.0, 1.0, 2.0])


# ---------------------------------------------------------------- plain CSV
def test_plain_user_csv():
    rec = read_record(DATA / "plain_user.csv")
    t = np.round(0.1 * np.arange(11), 1)
    np.testing.assert_array_equal(rec.t, t)
    assert rec.dt == pytest.approx(0.1, rel=1e-12)
    assert rec.vehicle == "plain_user"
    np.testing.assert_allclose(
        rec.route, np.column_stack([0.5 * t, np.ones(11), 2 * t]), atol=1e-12
    )
    np.testing.assert_allclose(
        rec.pos, np.column_stack([0.45 * t, np.full(11, 0.99), 1.9 * t]), atol=1e-12
    )
    np.testing.assert_allclose(rec.shift, np.tile([0.01, 0.0, -0.02], (11, 1)), atol=1e-12)
    np.testing.assert_array_equal(rec.scale, [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(rec.start, [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(rec.origin, [0.0, 1.0, 0.0])
    assert rec.meta == {}
    assert read_record(DATA / "plain_user.csv", vehicle="px4-x500").vehicle == "px4-x500"


def test_shift_columns_may_replace_setpoint(tmp_path):
    head = "t,ref_x,ref_y,ref_z,shift_x,shift_y,shift_z,pos_x,pos_y,pos_z"
    body = "\n".join(f"{0.5 * k!r},1,2,3,0.25,0,-0.5,1,2,3" for k in range(4))
    rec = read_record(write_text(tmp_path / "s.csv", head + "\n" + body + "\n"))
    np.testing.assert_array_equal(rec.setpoint, np.tile([1.25, 2.0, 2.5], (4, 1)))
    assert rec.dt == 0.5


# ------------------------------------------------------------------- errors
def test_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_record(tmp_path / "nope.csv")
    with pytest.raises(FileNotFoundError):
        read_record(tmp_path / "nope.parquet")


def test_missing_column_is_named(tmp_path):
    p = write_text(
        tmp_path / "m.csv",
        "t,ref_x,ref_y,ref_z,setpoint_x,setpoint_y,pos_x,pos_y\n0,1,2,3,4,5,6,7\n",
    )
    with pytest.raises(InputError, match="setpoint_z"):
        read_record(p)


def test_nan_names_column_row_and_line(tmp_path):
    def edit(rows):
        rows[3][8] = "nan"  # pos_y of data row 3, file line 5

    with pytest.raises(InputError) as exc:
        read_record(plain_csv(tmp_path / "n.csv", edit=edit))
    msg = str(exc.value)
    assert "'pos_y'" in msg and "row 3" in msg and "line 5" in msg


def test_empty_cell_and_text_do_not_parse(tmp_path):
    def empty(rows):
        rows[2][4] = ""

    def text(rows):
        rows[1][1] = "abc"

    with pytest.raises(InputError, match=r"line 4, column 'setpoint_x'.*empty"):
        read_record(plain_csv(tmp_path / "e.csv", edit=empty))
    with pytest.raises(InputError, match=r"line 3, column 'ref_x'.*a number.*abc"):
        read_record(plain_csv(tmp_path / "x.csv", edit=text))


def test_time_going_backwards(tmp_path):
    def edit(rows):
        rows[3][0] = "0.15"

    with pytest.raises(InputError, match=r"strictly increasing.*0\.15 after 0\.2.*row 3"):
        read_record(plain_csv(tmp_path / "b.csv", edit=edit))


def test_non_uniform_sampling(tmp_path):
    def edit(rows):
        for k in range(6, 10):
            rows[k][0] = repr(0.1 * k + 0.05)  # one step of 0.15 s at row 6

    with pytest.raises(InputError) as exc:
        read_record(plain_csv(tmp_path / "u.csv", n=10, edit=edit))
    msg = str(exc.value)
    assert "dt = 0.1 s" in msg and "step of 0.15 s" in msg and "row 6" in msg


def test_drift_is_caught(tmp_path):
    """Steps each within tolerance but adding up: t[k] leaves t0 + k dt."""
    steps = 0.1 * (1 + 8e-4 * np.repeat([-1.0, 0.0, 1.0], 133))  # median step 0.1 s
    t = np.concatenate([[0.0], np.cumsum(steps)])
    with pytest.raises(InputError, match="off by"):
        Flight.from_arrays(route=np.zeros((400, 3)), pos=np.zeros((400, 3)), t=t)


def test_rounded_times_are_accepted():
    """Times written with 6 decimals at 300 Hz are uniform within TIME_RTOL."""
    t = np.round(np.arange(3000) / 300.0, 6)
    rec = Flight.from_arrays(route=np.zeros((3000, 3)), pos=np.zeros((3000, 3)), t=t)
    assert rec.dt == pytest.approx(1 / 300, rel=1e-6)


def test_garbage_files(tmp_path):
    (tmp_path / "g.csv").write_bytes(b"\xff\xfe\x00binary\x00\x81")
    with pytest.raises(InputError, match="g.csv"):
        read_record(tmp_path / "g.csv")
    write_text(tmp_path / "h.csv", "")
    with pytest.raises(InputError, match="header"):
        read_record(tmp_path / "h.csv")
    write_text(tmp_path / "j.csv", "# pmol-record {not json\nt,ref_x\n")
    with pytest.raises(InputError, match="JSON"):
        read_record(tmp_path / "j.csv")
    pytest.importorskip("pyarrow", reason='needs the "logs" extra: pip install "pmol[logs]"')
    write_text(tmp_path / "k.parquet", "this is not parquet")
    with pytest.raises(InputError, match="Parquet"):
        read_record(tmp_path / "k.parquet")


def test_ragged_row(tmp_path):
    def edit(rows):
        rows[1].pop()

    with pytest.raises(InputError, match=r"line 3.*10 comma-separated values.*9"):
        read_record(plain_csv(tmp_path / "r.csv", edit=edit))


# -------------------------------------------------------------- constructor
def test_constructor_checks():
    n = 5
    z = np.zeros((n, 3))
    t = 0.1 * np.arange(n)
    ok = dict(t=t, route=z, setpoint=z, pos=z, shift=z, vehicle="v", dt=0.1)
    Flight(**ok)
    with pytest.raises(InputError, match=r"pos: expected shape \(5, 3\)"):
        Flight(**{**ok, "pos": np.zeros((n, 2))})
    bad = z.copy()
    bad[2, 2] = np.inf
    with pytest.raises(InputError, match=r"'ref_z'.*inf at row 2"):
        Flight(**{**ok, "route": bad, "setpoint": bad})
    with pytest.raises(InputError, match="dt = 0.2"):
        Flight(**{**ok, "dt": 0.2})
    with pytest.raises(InputError, match="dt"):
        Flight(**{**ok, "dt": -0.1})
    with pytest.raises(InputError, match=r"shift_y.*row 0"):
        Flight(**{**ok, "shift": z + [0, 1e-6, 0]})
    with pytest.raises(InputError, match="vehicle"):
        Flight(**{**ok, "vehicle": ""})
    with pytest.raises(InputError, match="scale"):
        Flight(**{**ok, "scale": [1.0, 0.0, 1.0]})
    with pytest.raises(InputError, match="meta"):
        Flight(**{**ok, "meta": {"x": np.zeros(2)}})
    with pytest.raises(InputError, match="meta"):
        Flight(**{**ok, "meta": {"x": float("nan")}})
    with pytest.raises(InputError, match="N >= 2"):
        Flight(
            **{**ok, "t": t[:1], "route": z[:1], "setpoint": z[:1], "pos": z[:1], "shift": z[:1]}
        )


def test_record_is_immutable():
    rec = make_record(n=10)
    with pytest.raises(AttributeError):
        rec.dt = 1.0
    with pytest.raises(ValueError):
        rec.pos[0, 0] = 1.0
    src = np.zeros((10, 3))
    r2 = Flight.from_arrays(route=src, pos=src, dt=0.1)
    src[0, 0] = 5.0  # the record holds a copy
    assert r2.route[0, 0] == 0.0


def test_from_arrays_variants():
    ref = np.column_stack([np.arange(4.0), np.zeros(4), np.ones(4)])
    sp = ref + [0.1, 0.0, -0.2]
    r = Flight.from_arrays(route=ref, setpoint=sp, pos=ref, t=[1.0, 1.5, 2.0, 2.5])
    assert r.dt == 0.5 and r.vehicle == "vehicle"
    np.testing.assert_allclose(r.shift, np.tile([0.1, 0.0, -0.2], (4, 1)), atol=1e-15)
    r0 = Flight.from_arrays(route=ref, pos=ref, dt=0.25)
    np.testing.assert_array_equal(r0.shift, 0.0)
    np.testing.assert_array_equal(r0.t, [0.0, 0.25, 0.5, 0.75])
    with pytest.raises(InputError, match="shift"):
        Flight.from_arrays(route=ref, pos=ref, setpoint=sp, shift=np.zeros((4, 3)), dt=0.1)
    with pytest.raises(InputError, match="t, dt"):
        Flight.from_arrays(route=ref, pos=ref)


def test_deviation_and_helpers():
    t = 0.1 * np.arange(3)
    ref = np.array([[1.0, 2.0, 3.0], [1.5, 2.0, 3.5], [2.0, 2.0, 4.0]])
    shift = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, -0.1]])
    pos = np.array([[1.1, 2.0, 2.9], [1.3, 2.1, 3.2], [1.9, 2.0, 3.8]])
    rec = Flight.from_arrays(
        route=ref,
        shift=shift,
        pos=pos,
        t=t,
        scale=[2.0, 1.0, 0.5],
        start=[1, 2, 3],
        origin=[0, 0, 0],
    )
    d = rec.deviation()
    np.testing.assert_allclose(d.route, [[0, 0, 0], [0.5, 0, 0.5], [1.0, 0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(d.setpoint, [[0, 0, 0], [0.6, 0, 0.5], [1.2, 0, 0.9]], atol=1e-15)
    np.testing.assert_allclose(d.pos, [[0, 0, 0], [0.2, 0.1, 0.3], [0.8, 0, 0.9]], atol=1e-15)
    np.testing.assert_allclose(
        rec.deviation(pos_about="route").pos,
        [[0.1, 0, -0.1], [0.3, 0.1, 0.2], [0.9, 0, 0.8]],
        atol=1e-15,
    )
    np.testing.assert_allclose(rec.error, ref - pos)
    # route transform: start + scale (r - origin) and back
    np.testing.assert_allclose(rec.map_route([1.0, 1.0, 2.0]), [3.0, 3.0, 4.0])
    r = np.random.default_rng(3).normal(size=(7, 3))
    np.testing.assert_allclose(rec.unmap_route(rec.map_route(r)), r, atol=1e-14)
    s2 = rec.with_shift(np.full((3, 3), 0.5))
    np.testing.assert_allclose(s2.setpoint, ref + 0.5)
    np.testing.assert_array_equal(s2.pos, pos)
    w = rec.with_route(rec.setpoint)
    np.testing.assert_array_equal(w.shift, 0.0)
    win = rec.window(0.05, 0.25)
    assert len(win) == 2 and win.t[0] == pytest.approx(0.1)


def test_to_frame():
    pytest.importorskip("pandas", reason='needs the "frame" extra: pip install "pmol[frame]"')
    rec = make_record(n=6)
    df = rec.to_frame()
    assert list(df.columns) == list(COLUMNS)
    np.testing.assert_array_equal(df["pos_y"].to_numpy(), rec.pos[:, 1])
    assert df.attrs["vehicle"] == "crazyflie-2" and df.attrs["dt"] == 0.01


def test_to_frame_without_pandas(monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)
    with pytest.raises(OptionalDependencyError, match=r"pandas.*pmol\[frame\]"):
        make_record(n=4).to_frame()


# ------------------------------------------------------------------ atomic
def test_failed_csv_write_leaves_old_file(tmp_path, monkeypatch):
    path = write_record(make_record(n=5000, seed=1), tmp_path / "r.csv")
    before = path.read_bytes()

    def failing(data):
        yield "1,2,3\n"
        raise OSError("disk full")

    monkeypatch.setattr("pmol.io._record._csv_chunks", failing)
    with pytest.raises(OSError, match="disk full"):
        write_record(make_record(n=5000, seed=2), path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["r.csv"]


def test_failed_parquet_write_leaves_old_file(tmp_path, monkeypatch):
    pq = pytest.importorskip(
        "pyarrow.parquet", reason='needs the "logs" extra: pip install "pmol[logs]"'
    )
    path = write_record(make_record(n=100, seed=1), tmp_path / "r.parquet")
    before = path.read_bytes()

    def failing(table, where, **kw):
        Path(where).write_bytes(b"PAR1 half written")
        raise OSError("killed")

    monkeypatch.setattr(pq, "write_table", failing)
    with pytest.raises(OSError, match="killed"):
        write_record(make_record(n=100, seed=2), path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["r.parquet"]


def test_parquet_without_pyarrow(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(OptionalDependencyError, match=r"pyarrow.*pmol\[logs\]"):
        write_record(make_record(n=4), tmp_path / "r.parquet")
    assert list(tmp_path.iterdir()) == []
    write_record(make_record(n=4), tmp_path / "r.csv")  # CSV does not need it


# ------------------------------------------------- modes and drops (format 2)
def moded_record(n: int = 40) -> Flight:
    from pmol.io import Drop

    rec = make_record(n=n)
    drop = np.zeros((n, 3), dtype=np.int64)
    drop[:5] = Drop.DISARMED | Drop.LANDED
    drop[20:25, :2] = Drop.NO_SETPOINT
    mode = np.where(np.arange(n) < 30, 5, 2)
    sp = rec.setpoint.copy()
    sp[20:25, :2] = np.nan  # no setpoint there: NaN, not held
    return Flight.from_arrays(
        t=rec.t,
        route=sp,
        setpoint=sp,
        pos=rec.pos,
        vehicle="copter",
        mode=mode,
        drop=drop,
        mode_names={5: "LOITER", 2: "ALT_HOLD"},
        meta={"import": {"format": "test"}},
    )


@pytest.mark.parametrize("ext", ["csv", "parquet"])
def test_modes_round_trip(tmp_path, ext):
    if ext == "parquet":
        pytest.importorskip("pyarrow", reason='needs the "logs" extra: pip install "pmol[logs]"')
    rec = moded_record()
    back = read_record(write_record(rec, tmp_path / f"m.{ext}"))
    assert back.equals(rec) and back.has_modes and not back.is_complete
    assert back.mode_names == {2: "ALT_HOLD", 5: "LOITER"}
    assert np.isnan(back.setpoint[22, 0]) and back.drop.dtype == np.int64


def test_version_1_layout_is_unchanged_without_modes(tmp_path):
    rec = make_record(n=3)
    lines = write_record(rec, tmp_path / "r.csv").read_text().splitlines()
    assert json.loads(lines[0][len("# pmol-record ") :])["version"] == 1
    assert lines[1].split(",") == list(COLUMNS)
    lines = write_record(moded_record(), tmp_path / "m.csv").read_text().splitlines()
    assert json.loads(lines[0][len("# pmol-record ") :])["version"] == 2
    assert lines[1].split(",") == list(COLUMNS) + ["mode", "drop_x", "drop_y", "drop_z"]


def test_segments_and_select():
    rec = moded_record()
    segs = rec.segments()
    got = [(s.start, s.stop, s.mode_name, "".join(s.axes)) for s in segs]
    assert got == [
        (5, 20, "LOITER", "xyz"),
        (20, 25, "LOITER", "z"),
        (25, 30, "LOITER", "xyz"),
        (30, 40, "ALT_HOLD", "xyz"),
    ]
    xy = [(s.start, s.stop) for s in rec.segments(axes="xy")]
    assert xy == [(5, 20), (25, 30), (30, 40)]
    merged = rec.segments(axes="xy", by_mode=False)
    assert [(s.start, s.stop, s.mode_name) for s in merged] == [
        (5, 20, "LOITER"),
        (25, 40, "LOITER+ALT_HOLD"),
    ]
    part = rec.select(segs[1])
    assert part.n_samples == 5 and np.all(np.isfinite(part.setpoint[:, 2]))
    assert np.all(part.mode == 5) and part.drop.shape == (5, 3)
    counts = rec.drop_counts()
    assert counts["x"] == {"kept": 30, "DISARMED": 5, "LANDED": 5, "NO_SETPOINT": 5}
    assert rec.window(rec.t[5], rec.t[9]).is_complete
    # a complete record without modes: one segment of everything
    plain = make_record(n=10)
    assert [(s.start, s.stop, s.mode, s.axes) for s in plain.segments()] == [
        (0, 10, -1, ("x", "y", "z"))
    ]
    with pytest.raises(InputError, match="axes"):
        rec.segments(axes="xw")


def test_nan_only_where_dropped():
    rec = moded_record()
    drop = rec.drop.copy()
    drop[22, 0] = 0  # claims the NaN sample is kept
    with pytest.raises(InputError, match=r"column 'ref_x'.*kept.*row 22"):
        Flight.from_arrays(
            t=rec.t, route=rec.route, setpoint=rec.setpoint, pos=rec.pos, mode=rec.mode, drop=drop
        )
    with pytest.raises(InputError, match="drop"):
        Flight.from_arrays(
            t=rec.t, route=rec.route, setpoint=rec.setpoint, pos=rec.pos, drop=np.full((40, 3), -1)
        )
    with pytest.raises(InputError, match=r"column 'ref_x'.*finite"):
        Flight.from_arrays(t=rec.t, route=rec.route, setpoint=rec.setpoint, pos=rec.pos)
