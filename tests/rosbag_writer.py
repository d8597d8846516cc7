"""Write ROS bags of a flight with ``rosbags``' writers (rosbag2 SQLite3 / MCAP, ROS 1).

``write_bag(path, t, pos, setpoint, ...)``: positions on ``/cf1/pose`` (or TF, Odometry,
...), setpoints on ``/cf1/cmd_position`` every ``setpoint_every``-th sample; header stamps
are ``t``, record (receive) times ``t + delay`` (+ a jitter below 1 ms).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

POS_KINDS = ("pose", "point", "transform", "tf", "odometry")


def _types(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def _stamp(ts, t: float):
    T = ts.types["builtin_interfaces/msg/Time"]
    sec = int(np.floor(t))
    return T(sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def _header(ts, t: float, frame: str, ros1: bool, seq: int):
    H = ts.types["std_msgs/msg/Header"]
    if ros1:
        return H(seq=seq, stamp=_stamp(ts, t), frame_id=frame)
    return H(stamp=_stamp(ts, t), frame_id=frame)


def _msg(ts, kind: str, t: float, p, ros1: bool, seq: int, child: str = "cf1"):
    g = ts.types
    P = g["geometry_msgs/msg/Point"]
    Q = g["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
    V = g["geometry_msgs/msg/Vector3"]
    x, y, z = (float(v) for v in p)
    hdr = _header(ts, t, "world", ros1, seq)
    if kind == "pose":
        pose = g["geometry_msgs/msg/Pose"](position=P(x=x, y=y, z=z), orientation=Q)
        return g["geometry_msgs/msg/PoseStamped"](header=hdr, pose=pose)
    if kind == "point":
        return g["geometry_msgs/msg/PointStamped"](header=hdr, point=P(x=x, y=y, z=z))
    if kind in ("transform", "tf"):
        tr = g["geometry_msgs/msg/Transform"](translation=V(x=x, y=y, z=z), rotation=Q)
        one = g["geometry_msgs/msg/TransformStamped"](
            header=hdr, child_frame_id=child, transform=tr
        )
        if kind == "transform":
            return one
        # a second vehicle in the same TF message, elsewhere
        tr2 = g["geometry_msgs/msg/Transform"](translation=V(x=x + 5.0, y=y - 5.0, z=z), rotation=Q)
        two = g["geometry_msgs/msg/TransformStamped"](
            header=hdr, child_frame_id="cf2", transform=tr2
        )
        return g["tf2_msgs/msg/TFMessage"](transforms=[one, two])
    if kind == "odometry":
        cov = np.zeros(36)
        pose = g["geometry_msgs/msg/Pose"](position=P(x=x, y=y, z=z), orientation=Q)
        pwc = g["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov)
        tw = g["geometry_msgs/msg/Twist"](
            linear=V(x=0.0, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=0.0)
        )
        twc = g["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov)
        return g["nav_msgs/msg/Odometry"](header=hdr, child_frame_id=child, pose=pwc, twist=twc)
    raise ValueError(kind)


_TYPE = {
    "pose": "geometry_msgs/msg/PoseStamped",
    "point": "geometry_msgs/msg/PointStamped",
    "transform": "geometry_msgs/msg/TransformStamped",
    "tf": "tf2_msgs/msg/TFMessage",
    "odometry": "nav_msgs/msg/Odometry",
}


def write_bag(
    path: str | Path,
    t: np.ndarray,
    pos: np.ndarray,
    setpoint: np.ndarray | None,
    *,
    storage: str = "sqlite3",
    pos_kind: str = "pose",
    setpoint_kind: str = "pose",
    pos_topic: str | None = None,
    setpoint_topic: str = "/cf1/cmd_position",
    setpoint_every: int = 2,
    delay: float = 0.004,
    extra: dict | None = None,
    seed: int = 0,
) -> Path:
    """A bag of the flight (``storage``: ``sqlite3``, ``mcap`` or ``ros1``)."""
    rng = np.random.default_rng(seed)
    ros1 = storage == "ros1"
    ts = _types(ros1)
    path = Path(path)
    pos_topic = pos_topic or ("/tf" if pos_kind == "tf" else "/cf1/pose")
    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(path)
        ser = ts.serialize_ros1
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(path, version=8, storage_plugin=plugin)
        ser = ts.serialize_cdr
    items = []
    with writer as w:
        cp = w.add_connection(pos_topic, _TYPE[pos_kind], typestore=ts)
        for i in range(t.size):
            items.append((t[i], cp, _msg(ts, pos_kind, t[i], pos[i], ros1, i), _TYPE[pos_kind]))
        if setpoint is not None:
            cs = w.add_connection(setpoint_topic, _TYPE[setpoint_kind], typestore=ts)
            for i in range(0, min(t.size, setpoint.shape[0]), setpoint_every):
                m = _msg(ts, setpoint_kind, t[i], setpoint[i], ros1, i)
                items.append((t[i], cs, m, _TYPE[setpoint_kind]))
        for topic, (msgtype, msgs) in (extra or {}).items():
            ce = w.add_connection(topic, msgtype, typestore=ts)
            for te, m in msgs:
                items.append((te, ce, m, msgtype))
        items.sort(key=lambda it: it[0])
        for te, con, m, msgtype in items:
            rec = te + delay + rng.uniform(0, 1e-3)
            w.write(con, int(round(rec * 1e9)), ser(m, msgtype))
    return path
