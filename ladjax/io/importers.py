"""Importing other logs into the ladjax MCAP layout.

:func:`import_can_log` reads the chair's frames from a python-can log (BLF, ASC, candump) and
:func:`import_rosbag` a ROS 1/2 bag (via ``rosbags``); both write a recording that
:func:`~ladjax.io.compile.compile_demonstration` compiles like a live one.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ladjax.data.types import N_LASER
from ladjax.io.can.codec import RxFilter
from ladjax.io.mcap_write import Recorder

try:  # optional: the [io] extra
    import can  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover
    can = None


def can_messages_to_recording(messages: Iterable, recorder: Recorder) -> dict[str, int]:
    """Write CAN frames (``can.Message`` s) to ``recorder``: every frame to ``/can/rx``
    (marked accepted or not), the chair's commands and odometry decoded to
    ``/chair/command`` and ``/chair/odometry``, at the frames' timestamps. ``recorder`` is
    anything with :meth:`Recorder.write`. Returns the counts, discards by reason included."""
    filt = RxFilter(max_age=math.inf)
    counts = {"frames": 0, "accepted": 0}
    for msg in messages:
        counts["frames"] += 1
        t = float(msg.timestamp)
        d = filt.accept(msg, t)
        recorder.write(
            "/can/rx",
            t,
            {
                "id": msg.arbitration_id,
                "data": bytes(msg.data).hex(),
                "accepted": d is not None,
                "name": None if d is None else d.name,
            },
        )
        if d is None:
            continue
        counts["accepted"] += 1
        if d.name == "Odometry":
            v = [d.signals["Odom_Linear"], d.signals["Odom_Angular"]]
            recorder.write("/chair/odometry", t, {"velocity": v})
        elif d.name == "VelocityCommand":
            c = [d.signals["Cmd_Linear"], d.signals["Cmd_Angular"]]
            recorder.write("/chair/command", t, {"command": c})
    counts.update({f"discarded_{k}": v for k, v in filt.stats.as_dict().items() if k != "ok"})
    return counts


@contextmanager
def can_log_reader(path: str) -> Iterator:
    """python-can's reader of the log at ``path``, stopped on leaving.

    A ``ValueError, TypeError, IndexError, KeyError, EOFError`` or ``OSError`` raised while
    the log is opened or read (python-can's parsers raise these on text or bytes that are
    not their format) leaves as one ``ValueError`` naming ``path``. Needs python-can.
    """
    try:
        reader = can.LogReader(path)
        try:
            yield reader
        finally:
            stop = getattr(reader, "stop", None)
            if stop is not None:
                stop()
    except (ValueError, TypeError, IndexError, KeyError, EOFError, OSError) as err:
        raise ValueError(f"{path}: not a CAN log python-can can read ({err})") from err


def import_can_log(
    log_path: str | os.PathLike, out_path: str | os.PathLike, overwrite: bool = False
) -> dict[str, int]:
    """Convert a python-can log (``.blf``, ``.asc``, candump ``.log``, ...) of the chair's
    frames to a ladjax MCAP recording. Invalid frames are kept in ``/can/rx`` (marked
    ``accepted: false``) and counted. Returns the counts. The output is created only when
    the whole log was read.

    Raises:
        FileNotFoundError: no ``log_path``.
        FileExistsError: ``out_path`` exists and ``overwrite`` is off.
        ValueError: ``log_path`` is not a log python-can reads, or holds no frame.
    """
    if can is None:
        raise ImportError("importing CAN logs needs python-can: pip install 'ladjax[io]'")
    log_path = os.fspath(log_path)
    if not os.path.isfile(log_path):
        raise FileNotFoundError(log_path)
    with Recorder(
        out_path, {"imported_from": os.path.basename(log_path)}, overwrite=overwrite
    ) as rec:
        with can_log_reader(log_path) as reader:
            counts = can_messages_to_recording(reader, rec)
        if counts["frames"] == 0:
            raise ValueError(f"{log_path}: no CAN frames in it (not a CAN log?)")
        rec.write("/session", 0.0, {"event": "end", "summary": counts})
    return counts


ROS_TOPICS = {
    "command": "/cmd_vel",
    "odometry": "/odom",
    "laser": "/scan",
    "assist": "/lad/assist",
    "demonstrator": "/lad/demonstrator_cmd",
}


def laser_segments(
    ranges, angle_min: float, angle_increment: float, range_max: float
) -> list[float]:
    """Reduce a planar scan to 15 forward segments (min range per segment over -90..90 deg,
    right-most first); no return reads ``range_max``."""
    r = np.asarray(ranges, float)
    ang = angle_min + angle_increment * np.arange(len(r))
    r = np.where(np.isfinite(r) & (r > 0), np.minimum(r, range_max), range_max)
    edges = np.linspace(-math.pi / 2, math.pi / 2, N_LASER + 1)
    out = []
    for k in range(N_LASER):
        sel = (ang >= edges[k]) & (ang < edges[k + 1])
        out.append(float(r[sel].min()) if sel.any() else float(range_max))
    return out


def import_rosbag(
    bag_path: str | os.PathLike,
    out_path: str | os.PathLike,
    topics: Mapping[str, str] | None = None,
    overwrite: bool = False,
) -> dict[str, int]:
    """Convert a ROS 1/2 bag to a ladjax MCAP recording (needs ``pip install rosbags``).

    Args:
        topics: role -> ROS topic; roles ``command`` (geometry_msgs/Twist, the user's
            command), ``odometry`` (nav_msgs/Odometry), ``laser`` (sensor_msgs/LaserScan) and
            ``assist`` (std_msgs/Bool, the demonstrator's ``h``), ``demonstrator``
            (geometry_msgs/Twist, the demonstrator's command ``a``; without it ``a`` is the
            command while ``h``); default :data:`ROS_TOPICS`. Roles whose topic is absent from
            the bag are skipped.
    """

    # rosbags is an optional extra that only this function needs: imported on use
    try:
        from rosbags.highlevel import AnyReader  # type: ignore[import-not-found]
    except ImportError as err:
        raise ImportError("importing ROS bags needs rosbags: pip install rosbags") from err
    try:
        from rosbags.typesys import Stores, get_typestore  # type: ignore[import-not-found]

        default_store = get_typestore(Stores.ROS2_HUMBLE)
    except ImportError:  # older rosbags
        default_store = None
    roles = {**ROS_TOPICS, **dict(topics or {})}
    by_topic = {v: k for k, v in roles.items()}
    counts = dict.fromkeys(roles, 0)
    h = False
    demo: list[float] | None = None
    with (
        AnyReader([Path(bag_path)], default_typestore=default_store) as reader,
        Recorder(out_path, {"imported_from": str(bag_path)}, overwrite=overwrite) as rec,
    ):
        conns = [c for c in reader.connections if c.topic in by_topic]
        for conn, ts, raw in reader.messages(connections=conns):
            role = by_topic[conn.topic]
            m = reader.deserialize(raw, conn.msgtype)
            t = ts * 1e-9
            counts[role] += 1
            if role == "command":
                u = [m.linear.x, m.angular.z]
                a = demo if demo is not None else (u if h else [0.0, 0.0])
                rec.write("/user/command", t, {"user": u, "demonstrator": a, "h": h})
            elif role == "demonstrator":
                demo = [m.linear.x, m.angular.z]
            elif role == "odometry":
                tw = m.twist.twist
                rec.write("/chair/odometry", t, {"velocity": [tw.linear.x, tw.angular.z]})
            elif role == "laser":
                seg = laser_segments(m.ranges, m.angle_min, m.angle_increment, m.range_max)
                rec.write("/laser", t, {"ranges": seg})
            elif role == "assist":
                h = bool(m.data)
    return counts
