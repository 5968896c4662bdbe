"""Novint Falcon haptic devices: frame codec, delta-robot kinematics and backends.

Backends: :class:`FalconDevice` over :class:`FtdiTransport` (real hardware, your firmware)
or :class:`SimFirmware` (simulated mechanics and firmware), and :class:`ReplayDevice`.
"""

from ladjax.io.falcon.codec import (
    DeviceFrame,
    FrameError,
    FrameParser,
    HostFrame,
    decode_device_frame,
    decode_host_frame,
    encode_device_frame,
    encode_host_frame,
)
from ladjax.io.falcon.device import (
    DeviceLost,
    DeviceStats,
    DeviceUnavailable,
    FalconDevice,
    HapticDevice,
    HapticSample,
    Transport,
)
from ladjax.io.falcon.ftdi import FirmwareLoad, FtdiTransport
from ladjax.io.falcon.kinematics import (
    DEFAULT_GEOMETRY,
    FalconGeometry,
    Kinematics,
    force_to_torque,
    forward_kinematics,
    inverse_kinematics,
)
from ladjax.io.falcon.replay import ReplayDevice
from ladjax.io.falcon.sim import HandInput, LinkFaults, ScriptedHand, SimFirmware

__all__ = [
    "DEFAULT_GEOMETRY",
    "DeviceFrame",
    "DeviceLost",
    "DeviceStats",
    "DeviceUnavailable",
    "FalconDevice",
    "FalconGeometry",
    "FirmwareLoad",
    "FrameError",
    "FrameParser",
    "FtdiTransport",
    "HandInput",
    "HapticDevice",
    "HapticSample",
    "HostFrame",
    "Kinematics",
    "LinkFaults",
    "ReplayDevice",
    "ScriptedHand",
    "SimFirmware",
    "Transport",
    "decode_device_frame",
    "decode_host_frame",
    "encode_device_frame",
    "encode_host_frame",
    "force_to_torque",
    "forward_kinematics",
    "inverse_kinematics",
]
