"""ROS bags without ROS: rosbag2 folders (SQLite3 or MCAP storage) and ROS 1 ``.bag`` files.

Read with ``rosbags`` (pure Python, the ``ros`` extra), whose ``AnyReader`` opens all
three and knows the standard message types. A position (or a position setpoint) comes
from a topic of one of these types (:data:`POSITION_TYPES`):

``geometry_msgs/msg/PoseStamped``
    ``pose.position``
``geometry_msgs/msg/PointStamped``
    ``point``
``geometry_msgs/msg/TransformStamped``
    ``transform.translation`` (one child frame)
``tf2_msgs/msg/TFMessage``
    ``transforms[i].transform.translation`` of the transforms whose ``child_frame_id``
    is ``frame`` (``--frame CHILD``; needed when the topic carries several)
``nav_msgs/msg/Odometry``
    ``pose.pose.position``

ROS 1 bags name the same types ``geometry_msgs/PoseStamped``; ``rosbags`` gives them the
ROS 2 names. Times are the messages' header stamps by default (``time="header"``: when
the pose was measured or meant), else the record (receive) times (``time="record"``);
a message whose stamp is zero (never set) takes its record time, and the import says
how many did. A message without a position (NaN, or an empty ``TFMessage`` for the
frame) is skipped. The bag's frame is taken as the scenario's (ENU, z up, m: REP 103).

Errors are one line that names the topic and lists the topics that exist
(:class:`~pmol.errors.InputError`): a missing topic, a topic of a type without a
position, an empty topic, a damaged or truncated bag (then the topics listed in the
rosbag2 ``metadata.yaml``, when there is one).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError, OptionalDependencyError

__all__ = [
    "POSITION_TYPES",
    "TIME_SOURCES",
    "BagInfo",
    "TopicInfo",
    "BagTopic",
    "is_bag",
    "list_bag",
    "read_topic",
]

TIME_SOURCES = ("header", "record")


def _pose_stamped(m: Any) -> list[tuple[Any, str, Any]]:
    return [(m.header.stamp, "", m.pose.position)]


def _point_stamped(m: Any) -> list[tuple[Any, str, Any]]:
    return [(m.header.stamp, "", m.point)]


def _transform_stamped(m: Any) -> list[tuple[Any, str, Any]]:
    return [(m.header.stamp, m.child_frame_id, m.transform.translation)]


def _tf_message(m: Any) -> list[tuple[Any, str, Any]]:
    return [(tr.header.stamp, tr.child_frame_id, tr.transform.translation) for tr in m.transforms]


def _odometry(m: Any) -> list[tuple[Any, str, Any]]:
    return [(m.header.stamp, m.child_frame_id, m.pose.pose.position)]


#: Message types with a position: a function of a message giving ``(stamp, child
#: frame, point)`` for each position it holds, and what it reads.
POSITION_TYPES: dict[str, tuple[Callable[[Any], list], str]] = {
    "geometry_msgs/msg/PoseStamped": (_pose_stamped, "pose.position"),
    "geometry_msgs/msg/PointStamped": (_point_stamped, "point"),
    "geometry_msgs/msg/TransformStamped": (_transform_stamped, "transform.translation"),
    "tf2_msgs/msg/TFMessage": (_tf_message, "transforms[].transform.translation"),
    "nav_msgs/msg/Odometry": (_odometry, "pose.pose.position"),
}
_FRAMED = ("tf2_msgs/msg/TFMessage",)


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise OptionalDependencyError("rosbags", "ros", "reading ROS bags") from exc
    return AnyReader, Stores, get_typestore


def is_bag(path: str | os.PathLike) -> str | None:
    """``"rosbag2"`` (a folder with ``metadata.yaml``, or a ``.db3``/``.mcap`` file),
    ``"ros1"`` (a ``#ROSBAG V2.0`` file) or None."""
    p = Path(path)
    if p.is_dir():
        return "rosbag2" if (p / "metadata.yaml").is_file() else None
    if not p.is_file():
        return None
    with open(p, "rb") as fh:
        head = fh.read(16)
    if head.startswith(b"#ROSBAG V2.0"):
        return "ros1"
    if head.startswith(b"\x89MCAP") or p.suffix.lower() in (".mcap", ".db3"):
        return "rosbag2"
    if head.startswith(b"SQLite format 3") and p.suffix.lower() == ".db3":
        return "rosbag2"
    return None


def _metadata_topics(path: Path) -> list[str]:
    """``name (type, count)`` of the topics a rosbag2 ``metadata.yaml`` lists."""
    meta = (path if path.is_dir() else path.parent) / "metadata.yaml"
    if not meta.is_file():
        return []
    try:
        import yaml  # rosbags depends on ruamel; PyYAML may be absent

        data = yaml.safe_load(meta.read_text())
    except Exception:
        try:
            from ruamel.yaml import YAML

            data = YAML(typ="safe").load(meta.read_text())
        except Exception:
            return []
    try:
        info = data["rosbag2_bagfile_information"]["topics_with_message_count"]
        return [
            f"{t['topic_metadata']['name']} ({_short(t['topic_metadata']['type'])}, "
            f"{t['message_count']})"
            for t in info
        ]
    except (KeyError, TypeError):
        return []


def _short(msgtype: str) -> str:
    return msgtype.replace("/msg/", "/")


@contextmanager
def _open(path: str | os.PathLike) -> Iterator[Any]:
    AnyReader, Stores, get_typestore = _rosbags()
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(2, "No such file or directory", str(p))
    kind = is_bag(p)
    if kind is None:
        raise InputError(
            p.name, "a ROS bag (a rosbag2 folder with metadata.yaml, .db3, .mcap or ROS 1 .bag)"
        )
    # a .db3/.mcap file given alone: its folder is the bag when it has the metadata
    target = (
        p.parent
        if (p.is_file() and kind == "rosbag2" and (p.parent / "metadata.yaml").is_file())
        else p
    )
    reader = AnyReader([target], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    try:
        reader.open()
    except Exception as exc:
        listed = _metadata_topics(p)
        found = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        topics = f"; its metadata.yaml lists {', '.join(listed)}" if listed else ""
        raise InputError(
            p.name, "a complete ROS bag", f"damaged or truncated ({found}){topics}"
        ) from None
    try:
        yield reader
    finally:
        reader.close()


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: type, message count, rate, span; frames of transform topics."""

    name: str
    msgtype: str
    count: int
    rate_hz: float
    t_first: float
    t_last: float
    frames: tuple[str, ...] = ()

    @property
    def has_position(self) -> bool:
        """Whether pmol reads a position from this type."""
        return self.msgtype in POSITION_TYPES

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {
            "name": self.name,
            "type": self.msgtype,
            "count": self.count,
            "rate_hz": self.rate_hz if math.isfinite(self.rate_hz) else None,
            "t_first": self.t_first if math.isfinite(self.t_first) else None,
            "t_last": self.t_last if math.isfinite(self.t_last) else None,
            "frames": list(self.frames),
            "position": self.has_position,
        }


@dataclass(frozen=True)
class BagInfo:
    """What a bag holds (:func:`list_bag`)."""

    path: str
    storage: str
    start: float
    duration: float
    topics: tuple[TopicInfo, ...]

    def topic(self, name: str) -> TopicInfo | None:
        """The topic called ``name``, or None."""
        return next((t for t in self.topics if t.name == name), None)

    def lines(self) -> list[str]:
        """A table for ``pmol import BAG --list``."""
        rows = [("topic", "type", "messages", "rate (Hz)", "position")]
        for t in self.topics:
            rate = f"{t.rate_hz:.1f}" if math.isfinite(t.rate_hz) else "-"
            pos = "yes" if t.has_position else "no"
            if t.frames:
                pos += f" (frames {', '.join(t.frames)})"
            rows.append((t.name, _short(t.msgtype), str(t.count), rate, pos))
        w = [max(len(r[k]) for r in rows) for k in range(4)]
        out = [
            f"{Path(self.path).name}: {self.storage}, {self.duration:.2f} s, "
            f"{len(self.topics)} topics"
        ]
        out += ["  ".join(r[k].ljust(w[k]) for k in range(4)) + "  " + r[4] for r in rows]
        return out

    def names(self) -> str:
        """``name (type)`` of every topic, for error messages."""
        return ", ".join(f"{t.name} ({_short(t.msgtype)})" for t in self.topics) or "no topics"


def _storage(path: Path) -> str:
    if path.is_file() and is_bag(path) == "ros1":
        return "ROS 1 bag"
    files = [q.suffix for q in (path.iterdir() if path.is_dir() else [path])]
    if ".mcap" in files:
        return "rosbag2 (MCAP)"
    if ".db3" in files:
        return "rosbag2 (SQLite3)"
    return "rosbag2"


def list_bag(path: str | os.PathLike) -> BagInfo:
    """Topics, types, message counts, rates (by record time) and, for transform topics,
    their child frames."""
    p = Path(path)
    with _open(p) as reader:
        times: dict[str, list[int]] = {}
        frames: dict[str, dict[str, int]] = {}
        types = {c.topic: c.msgtype for c in reader.connections}
        try:
            for con, t, raw in reader.messages(connections=reader.connections):
                times.setdefault(con.topic, []).append(t)
                if con.msgtype in _FRAMED or con.msgtype.endswith("TransformStamped"):
                    msg = reader.deserialize(raw, con.msgtype)
                    fr = frames.setdefault(con.topic, {})
                    for _, child, _ in POSITION_TYPES[con.msgtype][0](msg):
                        fr[child] = fr.get(child, 0) + 1
        except Exception as exc:
            raise InputError(p.name, "a complete ROS bag", f"damaged ({exc})") from None
        start = reader.start_time * 1e-9 if reader.connections else 0.0
        duration = reader.duration * 1e-9 if reader.connections else 0.0
        topics = []
        for name in sorted(types):
            ts = np.asarray(times.get(name, []), dtype=np.int64)
            rate = (
                (ts.size - 1) / ((ts[-1] - ts[0]) * 1e-9)
                if ts.size > 1 and ts[-1] > ts[0]
                else (math.nan)
            )
            topics.append(
                TopicInfo(
                    name=name,
                    msgtype=types[name],
                    count=int(ts.size),
                    rate_hz=float(rate),
                    t_first=float(ts[0] * 1e-9) if ts.size else math.nan,
                    t_last=float(ts[-1] * 1e-9) if ts.size else math.nan,
                    frames=tuple(sorted(frames.get(name, {}))),
                )
            )
        return BagInfo(str(p), _storage(p), start, duration, tuple(topics))


@dataclass(frozen=True, eq=False)
class BagTopic:
    """The positions of one topic: times (s, absolute), ``xyz`` (n, 3) m, and how."""

    topic: str
    msgtype: str
    field: str
    frame: str
    t: np.ndarray
    xyz: np.ndarray
    time: str
    n_messages: int
    n_record_time: int
    n_skipped: int
    frame_id: str = ""

    def note(self) -> str:
        """How the times and values were read."""
        how = f"{self.topic} ({_short(self.msgtype)}) {self.field}"
        if self.frame:
            how += f" of child frame {self.frame!r}"
        stamp = "header stamps" if self.time == "header" else "record (receive) times"
        how += f", {stamp}"
        if self.time == "header" and self.n_record_time:
            how += f" ({self.n_record_time} zero stamps took their record time)"
        if self.n_skipped:
            how += f"; {self.n_skipped} messages without a position skipped"
        return how


def read_topic(
    path: str | os.PathLike,
    topic: str,
    *,
    frame: str | None = None,
    time: str = "header",
    role: str = "position",
    info: BagInfo | None = None,
) -> BagTopic:
    """Read the positions of ``topic`` (see the module doc).

    Parameters
    ----------
    path
        The bag: a rosbag2 folder (or its ``.db3``/``.mcap`` file) or a ROS 1 ``.bag``.
    topic
        Its name, e.g. ``/cf1/pose``.
    frame
        The child frame of a ``tf2_msgs/msg/TFMessage`` (or ``TransformStamped``) topic.
    time
        ``"header"`` (stamps) or ``"record"`` (when the recorder received them).
    role
        What the topic is for (``"position"``, ``"setpoint"``, ``"route"``): named in errors.
    info
        The bag's :func:`list_bag` (read again when None).
    """
    if time not in TIME_SOURCES:
        raise InputError("--time", f"one of {list(TIME_SOURCES)}", time)
    p = Path(path)
    info = list_bag(p) if info is None else info
    where = f"{p.name}: {role} topic {topic}"
    ti = info.topic(topic)
    if ti is None:
        raise InputError(where, f"a topic of the bag ({info.names()})", "no such topic")
    if not ti.has_position:
        with_pos = [t.name for t in info.topics if t.has_position]
        raise InputError(
            where,
            f"a type with a position ({', '.join(_short(k) for k in POSITION_TYPES)}); "
            f"topics with one: {', '.join(with_pos) or 'none'}",
            _short(ti.msgtype),
        )
    if ti.count == 0:
        raise InputError(where, f"messages (the bag's topics: {info.names()})", "an empty topic")
    if ti.frames and frame is None:
        if len(ti.frames) > 1:
            raise InputError(
                f"{where}: --frame",
                f"one of its child frames {', '.join(ti.frames)}",
                None,
            )
        frame = ti.frames[0] if ti.msgtype in _FRAMED else None
    if frame is not None and ti.frames and frame not in ti.frames:
        raise InputError(
            f"{where}: --frame", f"one of its child frames {', '.join(ti.frames)}", frame
        )
    extract, field = POSITION_TYPES[ti.msgtype]
    ts, xyz = [], []
    n_rec = n_skip = 0
    frame_id = ""
    with _open(p) as reader:
        cons = [c for c in reader.connections if c.topic == topic]
        try:
            for con, t_rec, raw in reader.messages(connections=cons):
                msg = reader.deserialize(raw, con.msgtype)
                got = False
                for stamp, child, pt in extract(msg):
                    if frame is not None and child != frame:
                        continue
                    v = (float(pt.x), float(pt.y), float(pt.z))
                    if not all(math.isfinite(c) for c in v):
                        continue
                    if time == "header":
                        s = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
                        if s == 0:
                            s, n_rec = t_rec, n_rec + 1
                    else:
                        s = t_rec
                    ts.append(s)
                    xyz.append(v)
                    got = True
                if not got:
                    n_skip += 1
                elif not frame_id:
                    frame_id = str(getattr(getattr(msg, "header", None), "frame_id", "") or "")
        except Exception as exc:
            raise InputError(p.name, "a complete ROS bag", f"damaged ({exc})") from None
    if not ts:
        what = f"positions of child frame {frame!r}" if frame else "finite positions"
        raise InputError(where, what, f"none in {ti.count} messages")
    t_ns = np.asarray(ts, dtype=np.int64)
    order = np.argsort(t_ns, kind="stable")  # header stamps need not arrive in order
    return BagTopic(
        topic=topic,
        msgtype=ti.msgtype,
        field=field,
        frame=frame or "",
        t=t_ns[order] * 1e-9,
        xyz=np.asarray(xyz, dtype=float)[order],
        time=time,
        n_messages=ti.count,
        n_record_time=n_rec,
        n_skipped=n_skip,
        frame_id=frame_id,
    )


def import_rosbag(source: str | os.PathLike, options: Any) -> Any:
    """Read a ROS bag into a record (the reader of ``--format rosbag``).

    The position topic (``options.pos_topic``) and the setpoint topic
    (``options.setpoint_topic``) are read (:func:`read_topic`), at their own rates, and
    aligned on one grid by the resampler every log shares
    (:func:`pmol.io.logs._resample.resample`): setpoints held (zero-order), positions
    interpolated linearly, nothing across an interval longer than ``max_gap`` (by
    default 3 median periods of each topic), the grid at the position topic's rate
    unless ``dt`` is given. A route topic (``options.ref_topic``) is held on the grid
    as the setpoint is. Times are relative to the earliest message read.
    """
    from pmol.io.logs._import import LogFacts, finish_import, log_path
    from pmol.io.logs._resample import Stream, hold, resample

    p = log_path(source, folder=True)
    info = list_bag(p)
    with_pos = ", ".join(f"{t.name} ({_short(t.msgtype)})" for t in info.topics if t.has_position)
    if not options.pos_topic:
        raise InputError(
            f"{p.name}: --pos-topic", f"the position topic, one of: {with_pos or 'none'}", None
        )
    if not options.setpoint_topic or options.setpoint_topic == "auto":
        raise InputError(
            f"{p.name}: --setpoint-topic",
            f"the setpoint topic, one of: {with_pos or 'none'}",
            None,
        )
    frame, time = options.child_frame, options.stamps

    def read(topic: str, role: str) -> BagTopic:
        ti = info.topic(topic)
        fr = frame if ti is not None and ti.frames else None
        return read_topic(p, topic, frame=fr, time=time, role=role, info=info)

    po = read(options.pos_topic, "position")
    sp = read(options.setpoint_topic, "setpoint")
    rt = read(options.ref_topic, "route") if options.ref_topic else None
    t0 = min(float(po.t[0]), float(sp.t[0]))
    label = str(p)
    axes, fields = (0, 1, 2), tuple(f"{{}}.{a}" for a in "xyz")

    def stream(bt: BagTopic, role: str) -> Stream:
        f = tuple(s.format(bt.field) for s in fields)
        return Stream(bt.topic, bt.t - t0, bt.xyz, axes, f, role)

    sp_s, po_s = stream(sp, "setpoint"), stream(po, "position")
    try:
        grid = resample([sp_s], [po_s], options.dt, options.max_gap, label, f"{po.topic} rate")
    except InputError as exc:
        if time == "header":
            raise InputError(
                exc.where,
                exc.expected,
                exc.found,
                hint="their header stamps may be on different clocks: try --time record",
            ) from None
        raise
    route = None
    if rt is not None:
        from pmol.io._segments import Drop

        r = hold(stream(rt, "setpoint"), grid.t, options.max_gap, label)
        grid.drop[...] |= np.where(r.gap | r.missing, int(Drop.NO_SETPOINT), 0)
        ref_values, gt = r.values, grid.t

        def route(tq: np.ndarray) -> np.ndarray:
            return ref_values[np.searchsorted(gt, tq - 1e-9)]

    st = {s.name: s for s in grid.streams}
    sp_rate, po_rate = st[sp.topic].rate, st[po.topic].rate
    alignment = (
        f"one grid of {grid.dt:.6g} s ({grid.dt_source}): setpoints {sp.topic} "
        f"({sp_rate:.3g} Hz) held, positions {po.topic} ({po_rate:.3g} Hz) interpolated "
        "linearly, nothing across intervals longer than max_gap"
        + (f"; route {rt.topic} held" if rt is not None else "")
    )
    warnings_: list[str] = []
    for bt in (po, sp, rt):
        if bt is not None and bt.n_record_time:
            warnings_.append(
                f"{bt.topic}: {bt.n_record_time} messages have no header stamp (zero); "
                "their record times are used"
            )
    fields_ = {
        a: {"setpoint": sp_s.field(j), "position": po_s.field(j)} for j, a in enumerate("xyz")
    }
    facts = LogFacts(
        source=label,
        fmt="rosbag",
        firmware=info.storage,
        mode=np.full(grid.t.size, -1, dtype=np.int64),
        mode_names={},
        modes=(),
        setpoint_choice=f"topic {sp.note()}",
        fields=fields_,
        warnings=warnings_,
        file_bytes=None,
        intact_bytes=None,
        notes={
            "t0_s": t0,
            "time": "header stamps" if time == "header" else "record (receive) times",
            "position": po.note(),
            "setpoint": sp.note(),
            "route": None if rt is None else rt.note(),
            "alignment": alignment,
            "topics": [t.to_dict() for t in info.topics],
        },
        default_vehicle=p.stem if p.is_file() else p.name,
        route=route,
        window_default=True,
    )
    return finish_import(grid, facts, options)
