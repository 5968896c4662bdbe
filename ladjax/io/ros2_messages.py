"""The standard, self-describing view of a session: ROS 2 message types, one message per sample.

A ladjax recording carries, beside its own JSON topics (which replay needs bit for bit), the
same samples as ROS 2 messages: schema encoding ``ros2msg`` (the message definition text,
dependencies included, travels in the file) and message encoding ``cdr``. Foxglove opens
these with its laser-scan, odometry and plot panels, ``ros2 bag`` and ``rosbags`` read them,
and :func:`ladjax.io.ros2_bag.export_ros2_bag` copies them to a ROS 2 bag unchanged.

ROS 2 definitions were chosen over Foxglove's own schemas because one encoding then serves
both worlds: Foxglove decodes ``ros2msg``/``cdr`` natively, while ROS 2 tools do not read
Foxglove's protobuf or JSON schemas, and ``rosbags`` (the ROS interop extra) provides the
standard definitions and the CDR serialiser, so nothing is hand-encoded.

==============================  =================================  ==========================
topic                           type                               from (ladjax JSON topic)
==============================  =================================  ==========================
``/scan``                       ``sensor_msgs/msg/LaserScan``      ``/laser`` (15 beams)
``/lad/user_cmd``               ``geometry_msgs/msg/TwistStamped`` ``/user/command`` user
``/lad/assistant_cmd``          ``geometry_msgs/msg/TwistStamped`` ``/user/command`` demo
``/lad/assist``                 ``std_msgs/msg/Bool``              ``/user/command`` ``h``
``/cmd_vel``                    ``geometry_msgs/msg/TwistStamped`` ``/chair/command``
``/odom``                       ``nav_msgs/msg/Odometry``          ``/chair/odometry``
``/falcon/<name>/state``        ``ladjax_msgs/msg/FalconState``    ``/falcon/<name>`` rows
``/lad/model_step``             ``ladjax_msgs/msg/ModelStep``      ``/policy/output``
==============================  =================================  ==========================

Each message's log time and header stamp are the sample's own time on the session clock
(a Falcon sample: when the force loop read it; a command: the control tick that sent it).
Twist ``linear.x`` is the forward velocity [m/s] and ``angular.z`` the turn rate [rad/s]
(REP-103, counter-clockwise positive); the odometry carries the measured velocity only (its
pose is zero: the chair reports no pose). The 15 laser beams are the minimum range of 15
equal segments from right (-90 deg) to left (+90 deg); a beam without return reads
``range_max``.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterator, Mapping
from functools import cache
from typing import Any

import numpy as np

from ladjax.data.types import N_LASER

LASER_RANGE_MAX = 4.0
"""Default ``range_max`` [m] of the exported scans (the simulated chair's sensor)."""

LADJAX_MSGS = {
    "ladjax_msgs/msg/FalconState": """\
# One force-loop sample of a Novint Falcon (grip frame: x forward, y left, z up).
std_msgs/Header header
geometry_msgs/Point position     # grip position [m]
int32[3] encoders                # raw encoder counts of the three arms
uint8 buttons                    # grip button bits
bool homed                       # the unit reports all three arms homed
bool fresh                       # a new frame arrived since the previous sample
geometry_msgs/Vector3 force      # grip force commanded at this sample [N]
""",
    "ladjax_msgs/msg/ModelStep": """\
# One step of the LAD model (10 Hz): its prediction before learning, and the label it got.
std_msgs/Header header
uint32 k                         # learner step index
bool labelled                    # a demonstrator label was given to this step
bool h                           # the demonstrated label h (false when not labelled)
float64 p_help                   # p(h = 1 | x) of the When-to-Help mixture
float64 action_var               # latent variance V[f(x)] of the action [(m/s)^2, (rad/s)^2]
float64 action_noise             # the How-to-Help noise variance sigma_n^2 (same units)
bool assist                      # the policy takes over
geometry_msgs/Twist command      # the command of this step [m/s, rad/s]
""",
}

TOPICS: dict[str, str] = {
    "/scan": "sensor_msgs/msg/LaserScan",
    "/lad/user_cmd": "geometry_msgs/msg/TwistStamped",
    "/lad/assistant_cmd": "geometry_msgs/msg/TwistStamped",
    "/lad/assist": "std_msgs/msg/Bool",
    "/cmd_vel": "geometry_msgs/msg/TwistStamped",
    "/odom": "nav_msgs/msg/Odometry",
    "/lad/model_step": "ladjax_msgs/msg/ModelStep",
}
"""The fixed standard topics and their types (plus ``/falcon/<name>/state``)."""

FALCON_TYPE = "ladjax_msgs/msg/FalconState"


class MissingRosbags(ImportError):
    """The ROS interop needs ``rosbags``."""


@cache
def typestore():
    """The ROS 2 (Humble) type store with ladjax's two message types added."""
    try:
        from rosbags.typesys import (  # type: ignore[import-not-found]
            Stores,
            get_types_from_msg,
            get_typestore,
        )
    except ImportError as err:
        raise MissingRosbags("ROS 2 messages need rosbags: pip install 'ladjax[ros]'") from err
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict = {}
    for name, text in LADJAX_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def available() -> bool:
    """Whether ``rosbags`` is installed (the standard view is written only then)."""
    try:
        typestore()
    except MissingRosbags:
        return False
    return True


@cache
def schema_text(typename: str) -> bytes:
    """The ``ros2msg`` schema of ``typename``: its definition and every dependency's."""
    text, _ = typestore().generate_msgdef(typename, ros_version=2)
    return text.encode()


def schema_name(typename: str) -> str:
    """The MCAP schema name ROS 2 uses: ``pkg/msg/Type``."""
    return typename


def serialize(msg: Any, typename: str) -> bytes:
    """CDR bytes of a message (little-endian, as ROS 2 writes them); bytes pass through."""
    if isinstance(msg, bytes | bytearray):
        return bytes(msg)
    return bytes(typestore().serialize_cdr(msg, typename))


def deserialize(data: bytes, typename: str) -> Any:
    return typestore().deserialize_cdr(data, typename)


def _stamp(t: float):
    T = typestore().types
    ns = max(round(t * 1e9), 0)
    return T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(t: float, frame: str):
    return typestore().types["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame)


def _vec(x: float = 0.0, y: float = 0.0, z: float = 0.0):
    return typestore().types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _twist(cmd) -> Any:
    c = np.asarray(cmd, float).reshape(2)
    return typestore().types["geometry_msgs/msg/Twist"](linear=_vec(c[0]), angular=_vec(z=c[1]))


def twist_stamped(t: float, cmd, frame: str = "base_link"):
    """``geometry_msgs/TwistStamped`` of a command ``(linear [m/s], angular [rad/s])``."""
    return typestore().types["geometry_msgs/msg/TwistStamped"](
        header=_header(t, frame), twist=_twist(cmd)
    )


def laser_scan(t: float, ranges, range_max: float = LASER_RANGE_MAX, frame: str = "laser"):
    """``sensor_msgs/LaserScan`` of the 15 segment ranges [m], right-most first."""
    r = np.asarray(ranges, np.float32).reshape(N_LASER)
    inc = math.pi / N_LASER
    return typestore().types["sensor_msgs/msg/LaserScan"](
        header=_header(t, frame),
        angle_min=-math.pi / 2 + inc / 2,
        angle_max=math.pi / 2 - inc / 2,
        angle_increment=inc,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.0,
        range_max=float(max(range_max, float(r.max()))),
        ranges=r,
        intensities=np.zeros(0, np.float32),
    )


def odometry(t: float, velocity, frame: str = "odom", child: str = "base_link"):
    """``nav_msgs/Odometry`` carrying the measured velocity (pose zero: not measured)."""
    T = typestore().types
    pose = T["geometry_msgs/msg/PoseWithCovariance"](
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
        covariance=np.zeros(36),
    )
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=_twist(velocity), covariance=np.zeros(36)
    )
    return T["nav_msgs/msg/Odometry"](
        header=_header(t, frame), child_frame_id=child, pose=pose, twist=twist
    )


def falcon_state(t: float, position, encoders, buttons, homed, fresh, force, frame: str):
    T = typestore().types
    p = np.asarray(position, float).reshape(3)
    return T[FALCON_TYPE](
        header=_header(t, frame),
        position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
        encoders=np.asarray(encoders, np.int32).reshape(3),
        buttons=int(buttons),
        homed=bool(homed),
        fresh=bool(fresh),
        force=_vec(*np.asarray(force, float).reshape(3)),
    )


def _align(n: int, k: int) -> int:
    return (n + k - 1) // k * k


@cache
def _falcon_layout(frame: str) -> tuple[struct.Struct, bytes]:
    """The packed layout of a ``FalconState`` whose frame id is ``frame``: CDR aligns each
    field to its size, counted from after the 4-byte encapsulation header, and only the
    frame id's length moves the padding."""
    name = frame.encode() + b"\0"
    n = 8 + 4 + len(name)  # stamp, frame_id length and bytes
    pad_pos = _align(n, 8) - n
    n = _align(n, 8) + 24
    pad_enc = _align(n, 4) - n
    n = _align(n, 4) + 12 + 3
    pad_force = _align(n, 8) - n
    fmt = f"<4siII{len(name)}s{pad_pos}x3d{pad_enc}x3iB??{pad_force}x3d"
    return struct.Struct(fmt), name


def falcon_state_cdr(
    t: float, position, encoders, buttons: int, homed: bool, fresh: bool, force, frame: str
) -> bytes:
    """CDR bytes of a ``FalconState``, packed directly: the same bytes as
    ``serialize(falcon_state(...), FALCON_TYPE)`` at a small fraction of its cost, which
    matters at two devices times 1 kHz on the recorder's thread (it shares the GIL with the
    control loops)."""
    layout, name = _falcon_layout(frame)
    ns = max(round(t * 1e9), 0)
    return layout.pack(
        b"\x00\x01\x00\x00",
        ns // 1_000_000_000,
        ns % 1_000_000_000,
        len(name),
        name,
        float(position[0]),
        float(position[1]),
        float(position[2]),
        int(encoders[0]),
        int(encoders[1]),
        int(encoders[2]),
        int(buttons),
        bool(homed),
        bool(fresh),
        float(force[0]),
        float(force[1]),
        float(force[2]),
    )


def model_step(t: float, payload: Mapping[str, Any]):
    h = payload.get("h")

    def num(key: str) -> float:
        v = payload.get(key)
        return float("nan") if v is None else float(v)

    return typestore().types["ladjax_msgs/msg/ModelStep"](
        header=_header(t, "base_link"),
        k=int(payload.get("k", 0)),
        labelled=h is not None,
        h=bool(h),
        p_help=num("p_help"),
        action_var=num("action_var"),
        action_noise=num("action_noise"),
        assist=bool(payload.get("assist", False)),
        command=_twist(payload.get("command", (0.0, 0.0))),
    )


def standard_messages(topic: str, t: float, payload: Mapping[str, Any]) -> Iterator[tuple]:
    """The standard messages ``(ros_topic, t [s], typename, message)`` of one ladjax
    message (none for topics without a standard view: ``/session``, ``/learner/*``, ...).
    ``message`` is a rosbags message object, or its CDR ``bytes`` already packed.

    A batched ``/falcon/<name>`` message gives one ``FalconState`` per sample, each at its
    own sample time.
    """
    if topic == "/laser":
        yield "/scan", t, TOPICS["/scan"], laser_scan(t, payload["ranges"])
    elif topic == "/user/command":
        ts = TOPICS["/lad/user_cmd"]
        yield "/lad/user_cmd", t, ts, twist_stamped(t, payload["user"])
        yield "/lad/assistant_cmd", t, ts, twist_stamped(t, payload["demonstrator"])
        yield (
            "/lad/assist",
            t,
            TOPICS["/lad/assist"],
            typestore().types["std_msgs/msg/Bool"](data=bool(payload["h"])),
        )
    elif topic == "/chair/command":
        yield "/cmd_vel", t, TOPICS["/cmd_vel"], twist_stamped(t, payload["command"])
    elif topic == "/chair/odometry":
        yield "/odom", t, TOPICS["/odom"], odometry(t, payload["velocity"])
    elif topic == "/policy/output":
        yield "/lad/model_step", t, TOPICS["/lad/model_step"], model_step(t, payload)
    elif topic.startswith("/falcon/") and topic.count("/") == 2:
        name = topic.rsplit("/", 1)[1]
        cols = ("t", "position", "encoders", "buttons", "homed", "fresh", "force")
        if not isinstance(payload.get("t"), list):
            rows = [tuple(payload[c] for c in cols)]
        else:
            rows = zip(*(payload[c] for c in cols), strict=True)
        for ts_, pos, enc, buttons, homed, fresh, force in rows:
            if ts_ is None or not math.isfinite(ts_):
                continue  # no frame from the device yet: not a sample
            # the sample's time: when the force loop read it (its stamp, not the batch's)
            yield (
                f"{topic}/state",
                float(ts_),
                FALCON_TYPE,
                falcon_state_cdr(ts_, pos, enc, buttons, homed, fresh, force, f"falcon_{name}"),
            )
