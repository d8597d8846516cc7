"""ROS bags without ROS: bags written with ``rosbags`` from a real Crazyflie flight (the
shared NanoBench ``B2_circle_fast_rep2``), read back topic by topic and imported."""

from __future__ import annotations

import re

import numpy as np
import pytest

from pmol.errors import InputError

pytest.importorskip("rosbags")

from pmol.io.logs import list_bag, read_topic  # noqa: E402

from rosbag_writer import write_bag  # noqa: E402

FLIGHT = "B2_circle_fast_rep2.csv"


@pytest.fixture(scope="module")
def flight(request):
    from conftest import shared_data_dir

    d = shared_data_dir()
    if d is None or not (d / "crazyflie" / FLIGHT).is_file():
        pytest.skip("the shared Crazyflie flights are not here")
    a = np.genfromtxt(d / "crazyflie" / FLIGHT, delimiter=",", names=True)
    t = a["t"]
    pos = np.column_stack([a["px"], a["py"], a["pz"]])
    sp = np.column_stack([a["sp_ctrltarget_x"], a["sp_ctrltarget_y"], a["sp_ctrltarget_z"]])
    return t, pos, sp


@pytest.mark.parametrize(
    "storage, pos_kind",
    [
        ("sqlite3", "pose"),
        ("mcap", "pose"),
        ("ros1", "pose"),
        ("sqlite3", "odometry"),
        ("mcap", "tf"),
        ("sqlite3", "point"),
        ("mcap", "transform"),
    ],
)
def test_topics_read_back_exactly(tmp_path, flight, storage, pos_kind):
    t, pos, sp = flight
    n = 600  # 6 s are enough to check every value
    path = tmp_path / ("bag.bag" if storage == "ros1" else "bag")
    write_bag(path, t[:n], pos[:n], sp[:n], storage=storage, pos_kind=pos_kind)
    info = list_bag(path)
    pos_topic = "/tf" if pos_kind == "tf" else "/cf1/pose"
    ti = info.topic(pos_topic)
    assert ti.count == n and ti.has_position
    assert ti.rate_hz == pytest.approx(100.0, rel=0.05)
    assert info.topic("/cf1/cmd_position").count == n // 2
    if pos_kind == "tf":
        assert ti.frames == ("cf1", "cf2")
        with pytest.raises(InputError, match="--frame: expected one of its child frames cf1, cf2"):
            read_topic(path, pos_topic, info=info)
    got = read_topic(path, pos_topic, frame="cf1" if pos_kind == "tf" else None, info=info)
    np.testing.assert_allclose(got.t, t[:n], rtol=0, atol=2e-6)  # header stamps (ns)
    np.testing.assert_allclose(got.xyz, pos[:n], rtol=0, atol=1e-12)
    rec = read_topic(path, pos_topic, frame="cf1" if pos_kind == "tf" else None, time="record")
    assert np.all(rec.t - t[:n] > 0.003) and np.all(rec.t - t[:n] < 0.0051)  # receive times
    spt = read_topic(path, "/cf1/cmd_position", role="setpoint")
    np.testing.assert_allclose(spt.xyz, sp[:n:2], rtol=0, atol=1e-12)
    assert "header stamps" in got.note() and "record" in rec.note()


def test_bad_bags_are_one_line_naming_the_topic(tmp_path, flight):
    t, pos, sp = flight
    path = write_bag(tmp_path / "bag", t[:100], pos[:100], sp[:100], storage="mcap")
    with pytest.raises(InputError) as e:
        read_topic(path, "/cf1/odom")
    msg = str(e.value)
    assert "\n" not in msg and "/cf1/odom" in msg
    assert "/cf1/pose (geometry_msgs/PoseStamped)" in msg and "/cf1/cmd_position" in msg
    # a topic of a type without a position
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    S = ts.types["std_msgs/msg/String"]
    path2 = write_bag(
        tmp_path / "bag2",
        t[:50],
        pos[:50],
        None,
        extra={"/status": ("std_msgs/msg/String", [(t[0], S(data="ok"))])},
    )
    with pytest.raises(InputError, match=r"setpoint topic /status: expected a type with a posi"):
        read_topic(path2, "/status", role="setpoint")
    # an empty topic
    path3 = write_bag(tmp_path / "bag3", t[:50], pos[:50], sp[:0], storage="sqlite3")
    with pytest.raises(InputError, match="cmd_position: expected messages.*found 'an empty topic'"):
        read_topic(path3, "/cf1/cmd_position", role="setpoint")
    # truncated: the MCAP file cut; its metadata.yaml still lists the topics
    mcap = next(path.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError) as e:
        list_bag(path)
    msg = str(e.value)
    assert "\n" not in msg and "truncated" in msg and "/cf1/pose" in msg
    # not a bag at all
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(InputError, match="a ROS bag"):
        list_bag(tmp_path / "x.txt")


def _match(rec, t_src, pos, sp, t0):
    """p99 of |record - source| (m) for positions (interpolated) and setpoints (held)."""
    tq = rec.t + t0
    want_pos = np.column_stack([np.interp(tq, t_src, pos[:, k]) for k in range(3)])
    i = np.clip(np.searchsorted(t_src, tq + 1e-7, side="right") - 1, 0, t_src.size - 1)
    kept = rec.kept.all(axis=1)
    ep = np.abs(rec.pos - want_pos)[kept]
    es = np.abs(rec.setpoint - sp[i])[kept]
    return float(np.quantile(ep, 0.99)), float(np.quantile(es, 0.99))


@pytest.mark.parametrize(
    "storage, pos_kind, setpoint_every",
    [
        ("sqlite3", "pose", 1),
        ("mcap", "pose", 1),
        ("sqlite3", "odometry", 1),
        ("mcap", "tf", 1),
        ("ros1", "pose", 1),
        ("mcap", "pose", 4),  # setpoints at 25 Hz, positions at 100 Hz
    ],
)
def test_a_bag_of_a_real_flight_imports_to_1_cm(
    tmp_path, flight, storage, pos_kind, setpoint_every
):
    from pmol.io import ImportOptions, import_log

    t, pos, sp = flight
    path = tmp_path / ("bag.bag" if storage == "ros1" else "bag")
    write_bag(path, t, pos, sp, storage=storage, pos_kind=pos_kind, setpoint_every=setpoint_every)
    opts = ImportOptions(
        pos_topic="/tf" if pos_kind == "tf" else "/cf1/pose",
        setpoint_topic="/cf1/cmd_position",
        child_frame="cf1" if pos_kind == "tf" else None,
        vehicle="cf1",
    )
    out = import_log(path, opts)
    rec, rep = out.flight, out.report
    assert rep.format == "rosbag" and rec.vehicle == "cf1"
    # the flying window: after the take-off step (the setpoint's jump at ~5.5 s)
    w = rep.window
    assert w["source"] == "found" and 5.5 < w["t_start"] < 7.0 and w["t_end"] > 35.0
    assert rec.dt == pytest.approx(0.01)
    # the setpoint topic at its own rate: held on the grid (as the bag holds it)
    sp_held = sp[::setpoint_every]
    t_held = t[::setpoint_every]
    t0 = rep.notes["t0_s"]
    ep, _ = _match(rec, t, pos, sp, t0)
    _, es = _match(rec, t_held, pos[::setpoint_every], sp_held, t0)
    assert ep < 0.01 and es < 0.01, (ep, es)
    if setpoint_every == 1:
        _, es_src = _match(rec, t, pos, sp, t0)
        assert es_src < 0.01
    assert "held" in rep.notes["alignment"] and "interpolated" in rep.notes["alignment"]
    assert f"{100 / setpoint_every:.3g} Hz" in rep.notes["alignment"]


def test_record_times_and_the_cli(tmp_path, flight, capsys):
    from pmol.cli import main
    from pmol.io import read_record

    t, pos, sp = flight
    path = write_bag(tmp_path / "bag", t, pos, sp, storage="mcap")
    assert main(["import", str(path), "--list"]) == 0
    text = capsys.readouterr().out
    assert "/cf1/pose" in text and "geometry_msgs/PoseStamped" in text and "rate (Hz)" in text
    assert re.search(r"/cf1/pose +geometry_msgs/PoseStamped +4225 +(99\.9|100\.0) ", text)
    out = tmp_path / "r.csv"
    argv = ["import", str(path), "--pos-topic", "/cf1/pose", "--setpoint-topic"]
    argv += ["/cf1/cmd_position", "--vehicle", "cf1", "--out", str(out), "--time", "record"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "window" in text and "aligned" in text and "record (receive) times" in text
    rec = read_record(out)
    assert rec.vehicle == "cf1" and rec.meta["import"]["notes"]["time"].startswith("record")
    # a given window
    out2 = tmp_path / "r2.csv"
    argv2 = [a if a != str(out) else str(out2) for a in argv] + ["--window", "10:20"]
    assert main(argv2) == 0
    rec2 = read_record(out2)
    assert rec2.t[0] == pytest.approx(10.0, abs=0.011) and rec2.t[-1] == pytest.approx(
        20.0, abs=0.011
    )
    capsys.readouterr()
    # errors: one line, exit 2
    bad = ["import", str(path), "--pos-topic", "/cf1/nope", "--setpoint-topic"]
    bad += ["/cf1/cmd_position", "--out", str(tmp_path / "x.csv")]
    assert main(bad) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "/cf1/nope" in err and "/cf1/pose" in err
    assert main(["import", str(path), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert "--pos-topic" in err and "/cf1/pose (geometry_msgs/PoseStamped)" in err
