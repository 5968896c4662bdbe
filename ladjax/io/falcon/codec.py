"""The Falcon's 16-byte serial frame, both directions, and a resyncing parser.

Layout of one frame::

    byte  0      '<' (0x3C)
    bytes 1-12   three 16-bit values, four nibbles each, least-significant nibble first,
                 every nibble stored as ``nibble + 0x41`` (so 'A'..'P')
    byte  13     status + 0x41
    byte  14     0x41
    byte  15     '>' (0x3E)

Device-to-host values are the three encoder counts (signed 16-bit) and the status byte holds
the homing bits in the high nibble (one per motor) and the grip buttons in the low nibble.
Host-to-device values are the three motor commands (signed 16-bit) and the status byte holds
the LED bits (bits 1-3) and the homing-mode request (bit 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

FRAME_LEN = 16
START = 0x3C  # '<'
END = 0x3E  # '>'
OFFSET = 0x41  # 'A': added to every nibble and to the status byte
PAD = 0x41  # byte 14

MAX_DEVICE_STATUS = 0x7F  # 3 homing bits (4-6) + 4 button bits (0-3)
MAX_HOST_STATUS = 0x0F  # 3 LED bits (1-3) + homing mode (bit 0)

BUTTON_CENTER = 0x1
BUTTON_PLUS = 0x2
BUTTON_FORWARD = 0x4
BUTTON_MINUS = 0x8
LED_GREEN = 0x2
LED_BLUE = 0x4
LED_RED = 0x8
HOMING_MODE = 0x1


class FrameError(ValueError):
    """A malformed frame: wrong length, delimiters, nibble bytes, pad or status."""


class DeviceFrame(NamedTuple):
    """A decoded device-to-host frame.

    Attributes:
        encoders: the three motors' encoder counts (signed 16-bit), motor order 0, 1, 2.
        buttons: grip button bits (``BUTTON_*``), 0-15.
        homed: homing bits, one per motor (bit i set: motor i is homed), 0-7.
    """

    encoders: tuple[int, int, int]
    buttons: int
    homed: int


class HostFrame(NamedTuple):
    """A decoded host-to-device frame.

    Attributes:
        commands: the three motor commands (signed 16-bit), motor order 0, 1, 2.
        leds: LED bits (``LED_*``).
        homing_mode: whether the host asks the firmware to home the motors.
    """

    commands: tuple[int, int, int]
    leds: int
    homing_mode: bool


def _check_int16(name: str, values) -> tuple[int, int, int]:
    vals = tuple(int(v) for v in values)
    if len(vals) != 3:
        raise ValueError(f"{name}: expected 3 values, got {len(vals)}")
    for v in vals:
        if not -0x8000 <= v <= 0x7FFF:
            raise ValueError(f"{name}: values must be signed 16-bit, got {v}")
    return vals  # type: ignore[return-value]


def encode_frame(values, status: int) -> bytes:
    """Pack three signed 16-bit values and a status byte (0..0xBE) into a 16-byte frame."""
    vals = _check_int16("values", values)
    if not 0 <= status <= 0xFF - OFFSET:
        raise ValueError(f"status: expected 0..{0xFF - OFFSET:#x}, got {status}")
    out = bytearray(FRAME_LEN)
    out[0] = START
    i = 1
    for v in vals:
        u = v & 0xFFFF
        for k in range(4):
            out[i] = ((u >> (4 * k)) & 0xF) + OFFSET
            i += 1
    out[13] = status + OFFSET
    out[14] = PAD
    out[15] = END
    return bytes(out)


def decode_values(frame: bytes | bytearray | memoryview) -> tuple[tuple[int, int, int], int]:
    """Validate a frame and return its three signed 16-bit values and raw status.

    Raises:
        FrameError: on a wrong length, delimiter, pad byte, nibble byte or status byte.
    """
    if len(frame) != FRAME_LEN:
        raise FrameError(f"frame: expected {FRAME_LEN} bytes, got {len(frame)}")
    if frame[0] != START or frame[15] != END:
        raise FrameError(f"frame: bad delimiters {frame[0]:#04x} .. {frame[15]:#04x}")
    if frame[14] != PAD:
        raise FrameError(f"frame: byte 14 must be {PAD:#04x}, got {frame[14]:#04x}")
    vals = []
    i = 1
    for _ in range(3):
        u = 0
        for k in range(4):
            nib = frame[i] - OFFSET
            if not 0 <= nib <= 0xF:
                raise FrameError(f"frame: byte {i} ({frame[i]:#04x}) is not a nibble + 0x41")
            u |= nib << (4 * k)
            i += 1
        vals.append(u - 0x10000 if u & 0x8000 else u)
    status = frame[13] - OFFSET
    if status < 0:
        raise FrameError(f"frame: status byte {frame[13]:#04x} is below 0x41")
    return (vals[0], vals[1], vals[2]), status


def encode_device_frame(encoders, buttons: int = 0, homed: int = 0) -> bytes:
    """Encode a device-to-host frame (what the firmware sends; used by the simulator)."""
    if not 0 <= buttons <= 0xF:
        raise ValueError(f"buttons: expected 4 bits (0..15), got {buttons}")
    if not 0 <= homed <= 0x7:
        raise ValueError(f"homed: expected 3 bits (0..7), got {homed}")
    return encode_frame(encoders, (homed << 4) | buttons)


def decode_device_frame(frame: bytes | bytearray | memoryview) -> DeviceFrame:
    """Decode a device-to-host frame. Raises :class:`FrameError` if it is malformed."""
    vals, status = decode_values(frame)
    if status > MAX_DEVICE_STATUS:
        raise FrameError(f"frame: device status {status:#04x} has undefined bits")
    return DeviceFrame(encoders=vals, buttons=status & 0xF, homed=(status >> 4) & 0x7)


def encode_host_frame(commands, leds: int = 0, homing_mode: bool = False) -> bytes:
    """Encode a host-to-device frame (motor commands, LEDs, homing request)."""
    if leds & ~(LED_GREEN | LED_BLUE | LED_RED):
        raise ValueError(f"leds: only bits 1-3 are LEDs, got {leds:#x}")
    return encode_frame(commands, leds | (HOMING_MODE if homing_mode else 0))


def decode_host_frame(frame: bytes | bytearray | memoryview) -> HostFrame:
    """Decode a host-to-device frame (used by the simulated firmware)."""
    vals, status = decode_values(frame)
    if status > MAX_HOST_STATUS:
        raise FrameError(f"frame: host status {status:#04x} has undefined bits")
    return HostFrame(commands=vals, leds=status & 0xE, homing_mode=bool(status & HOMING_MODE))


@dataclass
class FrameParser:
    """Split a byte stream into valid frames, discarding and counting everything else.

    Feed it whatever the link returned; it keeps an incomplete tail for the next call and
    resynchronises on the next ``'<'`` after a bad frame, so one corrupted frame costs
    one frame, not the stream.

    Attributes:
        device: parse device-to-host frames (``True``) or host-to-device frames.
        frames_ok: valid frames returned so far.
        frames_bad: 16-byte candidates that started with ``'<'`` but failed validation.
        bytes_discarded: bytes thrown away (garbage between frames and bad frames).
    """

    device: bool = True
    frames_ok: int = 0
    frames_bad: int = 0
    bytes_discarded: int = 0
    _buf: bytearray = field(default_factory=bytearray, repr=False)

    def feed(self, data: bytes | bytearray) -> list[DeviceFrame] | list[HostFrame]:
        """Append ``data`` and return the complete valid frames it finished, oldest first."""
        self._buf.extend(data)
        buf = self._buf
        out = []
        decode = decode_device_frame if self.device else decode_host_frame
        pos = 0
        while True:
            start = buf.find(START, pos)
            if start < 0:
                self.bytes_discarded += len(buf) - pos
                pos = len(buf)
                break
            self.bytes_discarded += start - pos
            pos = start
            if len(buf) - pos < FRAME_LEN:
                break
            try:
                out.append(decode(bytes(buf[pos : pos + FRAME_LEN])))
            except FrameError:
                self.frames_bad += 1
                self.bytes_discarded += 1
                pos += 1
                continue
            self.frames_ok += 1
            pos += FRAME_LEN
        del buf[:pos]
        return out

    def reset(self) -> None:
        """Drop any buffered partial frame (after reopening the link)."""
        self._buf.clear()
