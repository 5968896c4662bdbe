"""The ``--topic ROLE=TOPIC`` option of the commands that read ROS 2 bags and other tools'
MCAP files (``train``, ``replay``), and telling those inputs from ladjax's own."""

from __future__ import annotations

import os
from pathlib import Path

import click


def topic_option(f):
    return click.option(
        "--topic",
        "topic_map",
        multiple=True,
        metavar="ROLE=TOPIC",
        help="Which topic of a ROS 2 bag / other tool's MCAP plays which role (repeatable): "
        "user_cmd, assistant_cmd, cmd_vel (Twist or TwistStamped), assist (Bool), odom "
        "(Odometry), scan (LaserScan); e.g. --topic user_cmd=/joy/cmd_vel. Defaults: the "
        "topics ladjax writes (/lad/user_cmd, /lad/assistant_cmd, /lad/assist, /cmd_vel, "
        "/odom, /scan).",
    )(f)


def parse_topics(items) -> dict[str, str]:
    from ladjax.io.ros2_bag import parse_topic_map

    try:
        return parse_topic_map(items)
    except ValueError as err:
        raise click.BadParameter(str(err).removeprefix("--topic: "), param_hint="--topic") from None


def is_ros_input(path: str | os.PathLike) -> bool:
    """A ROS 2 bag (folder or its storage file) or an MCAP file another tool wrote."""
    from ladjax.io.ros2_bag import is_ladjax_recording

    p = Path(path)
    if p.is_dir() or p.suffix.lower() == ".db3":
        return True
    if p.suffix.lower() != ".mcap" or not p.is_file():
        return False
    with open(p, "rb") as f:
        if not f.read(8).startswith(b"\x89MCAP"):
            return False  # not MCAP at all: the ladjax reader says so
    return not is_ladjax_recording(p)


def load_ros_demonstration(path, topics: dict[str, str], rate_hz: float):
    """The demonstration of a ROS input (raw streams resampled at ``rate_hz``)."""
    from ladjax.io.compile import compile_demonstration
    from ladjax.io.ros2_bag import read_ros
    from ladjax.io.ros2_messages import MissingRosbags

    try:
        rec = read_ros(path, topics)
    except MissingRosbags as err:
        raise click.ClickException(str(err)) from None
    return compile_demonstration(rec, rate_hz=rate_hz, source="raw")
