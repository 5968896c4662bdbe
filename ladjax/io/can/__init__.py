"""The chair's CAN interface: DBC-defined frames, the host link with its watchdog, a simulated
chair. Works with any python-can interface; tests and the CLI default to ``virtual``."""

from ladjax.io.can.codec import (
    ESTOP_REASONS,
    CanFrameError,
    Decoded,
    RxFilter,
    RxStats,
    checksum,
    database,
    dbc_path,
    decode,
    encode,
)
from ladjax.io.can.link import ChairLink, Fault, Odometry
from ladjax.io.can.sim_chair import Room, SimChair


def virtual_bus(channel: str, **kwargs):
    """A python-can ``virtual`` bus on ``channel`` that keeps the sender's timestamps."""
    import can

    kwargs.setdefault("preserve_timestamps", True)
    return can.Bus(interface="virtual", channel=channel, receive_own_messages=False, **kwargs)


__all__ = [
    "ESTOP_REASONS",
    "CanFrameError",
    "ChairLink",
    "Decoded",
    "Fault",
    "Odometry",
    "Room",
    "RxFilter",
    "RxStats",
    "SimChair",
    "checksum",
    "database",
    "dbc_path",
    "decode",
    "encode",
    "virtual_bus",
]
