"""ROS 2 interop: a recording as a ROS 2 bag, and ROS 2 bags or other tools' MCAP files as
recordings (needs ``rosbags``: ``pip install 'ladjax[ros]'``).

:func:`export_ros2_bag` writes the standard messages of :mod:`ladjax.io.ros2_messages`
(``LaserScan``, ``TwistStamped``, ``Odometry``, ``Bool`` and ladjax's two types) to a ROS 2
bag, at their sample times. :func:`read_ros` reads a ROS 2 bag (a folder, or its ``.db3`` /
``.mcap`` file) or a ROS 2 MCAP file written by another tool into a :class:`Recording` that
:func:`~ladjax.io.compile.compile_demonstration` compiles like a ladjax one. Which topic
plays which part is a topic map, role -> topic (:data:`ROLES` gives the roles and the
defaults, which are the topics ladjax writes):

==================  ======================================  ==============================
role                type                                    meaning
==================  ======================================  ==============================
``user_cmd``        ``geometry_msgs/Twist[Stamped]``        the user's command
``assistant_cmd``   ``geometry_msgs/Twist[Stamped]``        the assistant's command ``a``
``assist``          ``std_msgs/Bool``                       the assistant helps (``h``)
``cmd_vel``         ``geometry_msgs/Twist[Stamped]``        the command the chair executed
``odom``            ``nav_msgs/Odometry``                   the measured velocity
``scan``            ``sensor_msgs/LaserScan``               reduced to the 15 segments
==================  ======================================  ==============================

A role whose topic is not in the file is skipped. Without ``assistant_cmd``, ``a`` is the
user's command while ``h`` (the assistant drove the joystick). Without ``user_cmd``, the
executed command stands in for it. Each message counts at its log (receive) time.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

from ladjax.io import ros2_messages
from ladjax.io.importers import laser_segments
from ladjax.io.mcap_read import Recording, read_recording
from ladjax.io.ros2_messages import MissingRosbags

ROLES: dict[str, str] = {
    "user_cmd": "/lad/user_cmd",
    "assistant_cmd": "/lad/assistant_cmd",
    "assist": "/lad/assist",
    "cmd_vel": "/cmd_vel",
    "odom": "/odom",
    "scan": "/scan",
}
"""The roles of a topic map and their default topics."""

ALIASES = {
    "command": "user_cmd",
    "demonstrator": "assistant_cmd",
    "odometry": "odom",
    "laser": "scan",
}
"""Older role names, still accepted."""


def parse_topic_map(items) -> dict[str, str]:
    """``ROLE=TOPIC`` strings as a topic map (roles checked, aliases resolved).

    Raises:
        ValueError: a malformed item or an unknown role, naming it.
    """
    out: dict[str, str] = {}
    for item in items or ():
        role, sep, topic = str(item).partition("=")
        role = ALIASES.get(role.strip(), role.strip())
        if not sep or not topic.strip():
            raise ValueError(
                f"--topic: expected ROLE=TOPIC, e.g. user_cmd=/joy/cmd_vel, got {item!r}"
            )
        if role not in ROLES:
            raise ValueError(f"--topic: unknown role {role!r} (roles: {', '.join(ROLES)})")
        out[role] = topic.strip()
    return out


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader  # type: ignore[import-not-found]
        from rosbags.rosbag2 import StoragePlugin, Writer  # type: ignore[import-not-found]
    except ImportError as err:
        raise MissingRosbags("ROS 2 bags need rosbags: pip install 'ladjax[ros]'") from err
    return AnyReader, Writer, StoragePlugin


def standard_stream(rec: Recording) -> list[tuple[str, float, str, object]]:
    """Every standard message of a ladjax recording, ``(topic, t, typename, message)``, in
    time order (stable: messages of one instant keep their recorded order)."""
    out = []
    for topic, msgs in rec.topics.items():
        for t, payload in msgs:
            out.extend(ros2_messages.standard_messages(topic, t, payload))
    out.sort(key=lambda m: round(m[1] * 1e9))
    return out


def export_ros2_bag(
    recording: Recording | str | os.PathLike,
    out_path: str | os.PathLike,
    storage: str = "sqlite3",
    overwrite: bool = False,
) -> dict[str, int]:
    """Write a ladjax recording's standard messages to a ROS 2 bag (a folder).

    Args:
        recording: a :class:`Recording` or the path of a ladjax ``.mcap``.
        out_path: the bag folder to create.
        storage: ``"sqlite3"`` (``.db3``, every ROS 2 release) or ``"mcap"``.
        overwrite: replace an existing ``out_path``.

    Returns:
        Messages written per topic.

    Raises:
        FileExistsError: ``out_path`` exists and ``overwrite`` is off.
        ValueError: an unknown ``storage``.
    """
    _, Writer, StoragePlugin = _rosbags()
    plugins = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}
    if storage not in plugins:
        raise ValueError(f"storage: expected 'sqlite3' or 'mcap', got {storage!r}")
    out = Path(out_path)
    if out.exists():
        if not overwrite:
            raise FileExistsError(f"{out}: exists; refusing to overwrite it")
        import shutil

        shutil.rmtree(out) if out.is_dir() else out.unlink()
    rec = recording if isinstance(recording, Recording) else read_recording(recording)
    store = ros2_messages.typestore()
    counts: dict[str, int] = {}
    tmp = out.with_name(out.name + ".partial")
    if tmp.exists():
        raise FileExistsError(f"{tmp}: the partial bag of an interrupted export is in the way")
    try:
        with Writer(tmp, version=8, storage_plugin=plugins[storage]) as writer:
            conns = {}
            for topic, t, typename, msg in standard_stream(rec):
                conn = conns.get(topic)
                if conn is None:
                    conn = conns[topic] = writer.add_connection(topic, typename, typestore=store)
                writer.write(conn, max(round(t * 1e9), 0), ros2_messages.serialize(msg, typename))
                counts[topic] = counts.get(topic, 0) + 1
        _rename_bag(tmp, out)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return counts


def _rename_bag(tmp: Path, out: Path) -> None:
    """Move a finished bag folder into place; its storage file and metadata name follow."""
    os.rename(tmp, out)
    meta = out / "metadata.yaml"
    text = meta.read_text()
    for f in out.iterdir():
        if f.name.startswith(tmp.name):
            new = out.name + f.name[len(tmp.name) :]
            f.rename(out / new)
            text = text.replace(f.name, new)
    meta.write_text(text)


def is_ladjax_recording(path: str | os.PathLike) -> bool:
    """A ``.mcap`` file written by ladjax (its profile), as opposed to another tool's."""
    p = Path(path)
    if p.is_dir() or p.suffix.lower() != ".mcap":
        return False
    with open(p, "rb") as f:
        head = f.read(64)
    # magic (8), then the header record: opcode, length, profile string (length-prefixed)
    if not head.startswith(b"\x89MCAP") or len(head) < 21:
        return False
    n = int.from_bytes(head[17:21], "little")
    return head[21 : 21 + n] == b"ladjax"


def _ros_messages(path: Path, topics: set[str]) -> Iterator[tuple[str, float, object]]:
    """``(topic, t [s], message)`` of the wanted topics of a ROS 2 bag or ROS 2 MCAP file."""
    _rosbags()  # says what to install
    bag = path
    if (
        path.is_file()
        and path.suffix.lower() in (".db3", ".mcap")
        and ((path.parent / "metadata.yaml").exists())
    ):
        bag = path.parent
    if bag.is_dir():
        # rosbag2's reader, not AnyReader: a bag folder named like ``OUT.bag`` would be taken
        # for a ROS 1 bag by its suffix
        from rosbags.rosbag2 import Reader  # type: ignore[import-not-found]

        store = ros2_messages.typestore()
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if c.topic in topics]
            if not conns:  # (an empty selection would read every connection)
                return
            for conn, ts, raw in reader.messages(connections=conns):
                yield conn.topic, ts * 1e-9, store.deserialize_cdr(raw, conn.msgtype)
        return
    # a bare MCAP file of another tool: decode by the schemas it carries
    try:
        from mcap.reader import make_reader  # type: ignore[import-not-found]
        from mcap_ros2.decoder import DecoderFactory  # type: ignore[import-not-found]
    except ImportError as err:
        raise MissingRosbags(
            "reading ROS 2 MCAP files needs mcap-ros2-support: pip install 'ladjax[ros]'"
        ) from err
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        try:
            for _, channel, message, decoded in reader.iter_decoded_messages(topics=sorted(topics)):
                yield channel.topic, message.log_time * 1e-9, decoded
        except Exception as err:  # the mcap library's own errors on a damaged file
            raise ValueError(f"{path}: not a readable ROS 2 MCAP file ({err!r})") from err


def _twist(m) -> list[float]:
    tw = getattr(m, "twist", m)  # TwistStamped or Twist
    return [float(tw.linear.x), float(tw.angular.z)]


def _zoh(times: list[float], values: list, t: float, default):
    i = int(np.searchsorted(np.asarray(times), t, side="right")) - 1
    return values[i] if i >= 0 else default


def read_ros(path: str | os.PathLike, topics: Mapping[str, str] | None = None) -> Recording:
    """Read a ROS 2 bag or a ROS 2 MCAP file into a :class:`Recording` of ladjax topics
    (``/user/command``, ``/chair/command``, ``/chair/odometry``, ``/laser``).

    Args:
        path: a bag folder, its ``.db3``/``.mcap`` file, or a bare ROS 2 ``.mcap``.
        topics: role -> topic overrides of :data:`ROLES`.

    Raises:
        ValueError: none of the mapped topics is in the file (says which were looked for).
    """
    roles = {**ROLES, **{ALIASES.get(k, k): v for k, v in dict(topics or {}).items()}}
    by_topic: dict[str, list[str]] = {}
    for role, topic in roles.items():
        by_topic.setdefault(topic, []).append(role)
    got: dict[str, list[tuple[float, object]]] = {r: [] for r in roles}
    p = Path(path)
    for topic, t, m in _ros_messages(p, set(by_topic)):
        for role in by_topic[topic]:
            got[role].append((t, m))
    if not any(got.values()):
        wanted = ", ".join(f"{r}={t}" for r, t in roles.items())
        raise ValueError(f"{p}: none of the topics {wanted} is in it (map them with --topic)")
    rec = Recording(path=os.fspath(p), metadata={"imported_from": os.fspath(p)})
    for role in got:
        got[role].sort(key=lambda x: x[0])
    a_t = [t for t, _ in got["assist"]]
    a_v = [bool(m.data) for _, m in got["assist"]]
    d_t = [t for t, _ in got["assistant_cmd"]]
    d_v = [_twist(m) for _, m in got["assistant_cmd"]]
    users = got["user_cmd"] or got["cmd_vel"]
    cmds = []
    for t, m in users:
        u = _twist(m)
        h = _zoh(a_t, a_v, t, False)
        a = _zoh(d_t, d_v, t, [0.0, 0.0]) if d_t else (u if h else [0.0, 0.0])
        cmds.append((t, {"user": u, "demonstrator": a, "h": h}))
    rec.topics["/user/command"] = cmds
    rec.topics["/chair/command"] = [(t, {"command": _twist(m)}) for t, m in got["cmd_vel"]]
    rec.topics["/chair/odometry"] = [(t, {"velocity": _twist(m.twist)}) for t, m in got["odom"]]
    rec.topics["/laser"] = [
        (t, {"ranges": laser_segments(m.ranges, m.angle_min, m.angle_increment, m.range_max)})
        for t, m in got["scan"]
    ]
    rec.topics = {k: v for k, v in rec.topics.items() if v}
    return rec


def read_any(path: str | os.PathLike, topics: Mapping[str, str] | None = None) -> Recording:
    """A ladjax recording as it is, anything else (ROS 2 bag, other tools' MCAP) through
    :func:`read_ros` with the topic map."""
    if is_ladjax_recording(path):
        return read_recording(path)
    return read_ros(path, topics)
