"""ROS bags without ROS: bags written with ``rosbags`` from a real Crazyflie flight (the
shared NanoBench ``B2_circle_fast_rep2``), read back topic by topic and imported."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError

pytest.importorskip("rosbags")

from pmol.io.logs._rosbag import list_bag, read_topic  # noqa: E402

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
