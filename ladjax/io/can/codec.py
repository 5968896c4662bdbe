"""Encode and validate the chair's CAN frames, defined in ``chair.dbc`` (read by cantools).

Every frame ends with a checksum byte and carries a 4-bit rolling counter, so garbage frames
(bad checksum, unknown id, wrong length) are rejected here and duplicated or dropped frames
can be detected by the receiver (:class:`RxFilter`).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from importlib import resources
from typing import NamedTuple

ESTOP_REASONS = {
    "none": 0,
    "operator": 1,
    "command_timeout": 2,
    "heartbeat_lost": 3,
    "device_lost": 4,
    "shutdown": 5,
    "fault": 6,
}
NODE_STATES = {"boot": 0, "ok": 1, "stopped": 2, "fault": 3}

# signal-name prefix of each message's counter/checksum
_PREFIX = {
    "EStop": "EStop",
    "VelocityCommand": "Cmd",
    "Odometry": "Odom",
    "ChairHeartbeat": "ChairHB",
    "HostHeartbeat": "HostHB",
}


def _import_can():
    try:
        import can  # type: ignore[import-not-found]
        import cantools  # type: ignore[import-not-found]
    except ImportError as err:
        raise ImportError(
            "ladjax.io.can needs python-can and cantools: pip install 'ladjax[io]'"
        ) from err
    return can, cantools


def dbc_path() -> str:
    """Path of the chair's DBC file shipped with ladjax."""
    return str(resources.files("ladjax.io.can").joinpath("chair.dbc"))


@functools.cache
def database():
    """The chair's CAN database (a ``cantools.database.can.Database``)."""
    _, cantools = _import_can()
    return cantools.database.load_file(dbc_path())


class CanFrameError(ValueError):
    """A received frame that is not a valid chair frame (unknown id, length or checksum)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def checksum(frame_id: int, payload: bytes) -> int:
    """``0xFF - ((sum(payload) + id_lo + id_hi) & 0xFF)`` over all bytes but the checksum."""
    return 0xFF - ((sum(payload) + (frame_id & 0xFF) + (frame_id >> 8)) & 0xFF)


class Decoded(NamedTuple):
    """A validated frame.

    Attributes:
        name: message name from the DBC (``"Odometry"`` ...).
        signals: physical signal values (SI units), counter and checksum removed.
        counter: the 4-bit rolling counter.
        timestamp: the frame's timestamp [s]: the bus's or the recording's from
            :func:`decode`, on the receiver's clock from :meth:`RxFilter.accept`.
    """

    name: str
    signals: dict[str, float]
    counter: int
    timestamp: float


class _Signal(NamedTuple):
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None


class _Layout(NamedTuple):
    name: str
    frame_id: int
    length: int
    signals: tuple[_Signal, ...]
    counter: str
    checksum: str


@functools.cache
def layouts() -> tuple[dict[str, _Layout], dict[int, _Layout]]:
    """Bit layouts of every message, taken from the DBC through cantools.

    Packing with these layouts (integer shifts) is about 50 times faster than
    ``cantools``' generic ``encode``/``decode``, which matters at 100 Hz in Python. Only
    little-endian signals are used by ``chair.dbc``; anything else is rejected at load.
    """
    by_name, by_id = {}, {}
    for msg in database().messages:
        sigs = []
        for sig in msg.signals:
            if sig.byte_order != "little_endian":
                raise ValueError(f"{dbc_path()}: {sig.name} must be little-endian (Intel)")
            sigs.append(
                _Signal(
                    sig.name,
                    sig.start,
                    sig.length,
                    sig.is_signed,
                    float(sig.scale),
                    float(sig.offset),
                    None if sig.minimum is None else float(sig.minimum),
                    None if sig.maximum is None else float(sig.maximum),
                )
            )
        prefix = _PREFIX[msg.name]
        lay = _Layout(
            msg.name,
            msg.frame_id,
            msg.length,
            tuple(sigs),
            f"{prefix}_Counter",
            f"{prefix}_Checksum",
        )
        by_name[msg.name] = lay
        by_id[msg.frame_id] = lay
    return by_name, by_id


def encode(name: str, signals: dict[str, float], counter: int, timestamp: float = 0.0):
    """Build a ``can.Message`` for message ``name`` with its counter and checksum filled in.

    Physical values outside the DBC range are clamped (a command is never silently wrapped).
    """
    can, _ = _import_can()
    lay = layouts()[0][name]
    word = 0
    for sig in lay.signals:
        if sig.name == lay.checksum:
            continue
        if sig.name == lay.counter:
            raw = counter & 0xF
        else:
            v = float(signals.get(sig.name, 0.0))
            if sig.minimum is not None and sig.maximum is not None:
                v = min(max(v, sig.minimum), sig.maximum)
            raw = round((v - sig.offset) / sig.scale)
        word |= (raw & ((1 << sig.length) - 1)) << sig.start
    data = bytearray(word.to_bytes(lay.length, "little"))
    data[-1] = checksum(lay.frame_id, bytes(data[:-1]))
    return can.Message(
        arbitration_id=lay.frame_id, data=bytes(data), is_extended_id=False, timestamp=timestamp
    )


def decode(message) -> Decoded:
    """Validate and decode a ``can.Message``.

    Raises:
        CanFrameError: ``kind`` is ``"unknown_id"``, ``"bad_length"``, ``"bad_checksum"`` or
            ``"error_frame"``.
    """
    if getattr(message, "is_error_frame", False) or getattr(message, "is_remote_frame", False):
        raise CanFrameError("error_frame", "error or remote frame")
    lay = layouts()[1].get(message.arbitration_id)
    if lay is None or message.is_extended_id:
        raise CanFrameError("unknown_id", f"unknown CAN id {message.arbitration_id:#x}")
    data = bytes(message.data)
    if len(data) != lay.length:
        raise CanFrameError(
            "bad_length", f"{lay.name}: expected {lay.length} bytes, got {len(data)}"
        )
    if data[-1] != checksum(lay.frame_id, data[:-1]):
        raise CanFrameError("bad_checksum", f"{lay.name}: checksum mismatch")
    word = int.from_bytes(data, "little")
    values: dict[str, float] = {}
    counter = 0
    for sig in lay.signals:
        raw = (word >> sig.start) & ((1 << sig.length) - 1)
        if sig.signed and raw >> (sig.length - 1):
            raw -= 1 << sig.length
        if sig.name == lay.counter:
            counter = raw
        elif sig.name != lay.checksum:
            values[sig.name] = raw * sig.scale + sig.offset
    return Decoded(lay.name, values, counter, message.timestamp)


@dataclass
class RxStats:
    """What a receiver accepted and discarded.

    Attributes:
        ok: frames accepted.
        unknown_id, bad_length, bad_checksum, error_frame: garbage frames discarded.
        duplicate: a repeat of the last accepted frame (same counter and data) discarded.
        late: a frame older than the last accepted one of its id, or older than the
            staleness limit when it arrived, discarded.
        dropped: frames missing by the rolling counter (counted, nothing discarded).
        bad_timestamp: a frame stamped with a non-finite time, discarded (it would make
            every later frame's age unknowable).
        future: a frame stamped later than its arrival on a bus that shares the clock's
            time base, discarded (it would read as alive for as long as it is ahead).
        jump: a frame whose stamp ran ahead of the bus's newest one by more than the time
            that passed on arrival, discarded (on a bus with a clock of its own it would
            shift the bus's offset and make every genuine frame after it look late).
    """

    ok: int = 0
    unknown_id: int = 0
    bad_length: int = 0
    bad_checksum: int = 0
    error_frame: int = 0
    duplicate: int = 0
    late: int = 0
    dropped: int = 0
    bad_timestamp: int = 0
    future: int = 0
    jump: int = 0

    @property
    def discarded(self) -> int:
        return (
            self.unknown_id
            + self.bad_length
            + self.bad_checksum
            + self.error_frame
            + self.duplicate
            + self.late
            + self.bad_timestamp
        )

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass
class RxFilter:
    """Validate received frames: garbage, duplicates, late frames and counter gaps.

    Frame timestamps are mapped onto the caller's clock (the ``now`` given to
    :meth:`accept`) before they are judged or returned. A bus whose first frame is stamped
    within ``same_base_within`` of ``now`` shares the clock's time base (a simulated chair,
    a virtual bus opened with ``preserve_timestamps=True``, a log replayed on its own
    times), and its timestamps are used as they are. Otherwise the bus keeps a clock of its
    own: SocketCAN, for one, stamps frames with the kernel's epoch time while the session
    clock counts from boot. Its frames are then placed at ``timestamp + offset``, with
    ``offset`` the smallest ``now - timestamp`` seen so far (the least-delayed frame is
    taken to have arrived at once), allowed to rise by ``drift`` seconds a second so that
    it follows the two clocks drifting apart. Without that mapping a heartbeat stamped in
    epoch time would look 1.8e9 s younger than ``now`` forever.

    Args:
        max_age: a frame that is older than ``max_age`` on arrival is late [s].
        same_base_within: how far the first frame's timestamp may be from ``now`` for the
            bus to count as sharing the clock's time base [s].
        drift: how fast the offset of a bus with its own clock may rise [s/s]; 1e-3 is
            20 times the worst crystal's drift and delays detecting a stall of ``S``
            seconds by ``drift * S``.
        max_future: how far a frame on a bus sharing the clock's time base may be stamped
            after its arrival (clock granularity) [s]; later ones are discarded as ``future``.
        max_jump: how far a frame's stamp may run ahead of the bus's newest accepted stamp
            beyond the time that passed since that one arrived [s] (queueing and jitter);
            more is a ``jump``, discarded.

    A frame is judged against the newest *accepted* stamp, so one stray stamp from the
    future is dropped and counted instead of making the genuine frames after it "late".
    """

    max_age: float = 0.1
    same_base_within: float = 10.0
    drift: float = 1e-3
    max_future: float = 0.01
    max_jump: float = 0.1
    stats: RxStats = field(default_factory=RxStats)
    offset: float | None = field(default=None, init=False)
    """Seconds added to a frame's timestamp to put it on the caller's clock (``None``
    before the first frame; 0 for a bus on the clock's own time base)."""
    _foreign: bool = field(default=False, init=False, repr=False)
    _t_offset: float = field(default=0.0, init=False, repr=False)
    _last: dict[int, tuple[int, bytes, float]] = field(default_factory=dict, repr=False)
    _newest: tuple[float, float] | None = field(default=None, init=False, repr=False)

    def _host_time(self, stamp: float, now: float) -> float:
        lag = now - stamp
        if self.offset is None:
            self._foreign = not abs(lag) <= self.same_base_within
            self.offset = lag if self._foreign else 0.0
        elif self._foreign:
            rise = self.drift * max(now - self._t_offset, 0.0)
            self.offset = min(self.offset + rise, lag)
        self._t_offset = now
        return stamp + self.offset

    def accept(self, message, now: float) -> Decoded | None:
        """Return the decoded frame with its timestamp on the caller's clock, or ``None``
        (and count why) if it must be discarded."""
        try:
            d = decode(message)
        except CanFrameError as err:
            setattr(self.stats, err.kind, getattr(self.stats, err.kind) + 1)
            return None
        if not math.isfinite(d.timestamp):
            self.stats.bad_timestamp += 1
            return None
        stamp = float(d.timestamp)
        if self.offset is not None and not self._foreign and stamp > now + self.max_future:
            self.stats.future += 1
            return None
        if self._newest is not None:
            s0, n0 = self._newest
            if stamp - s0 > max(now - n0, 0.0) + self.max_jump:
                self.stats.jump += 1
                return None
        host_t = self._host_time(stamp, now)
        if host_t > now + self.max_future:
            self.stats.future += 1
            return None
        key = message.arbitration_id
        data = bytes(message.data)
        last = self._last.get(key)
        if last is not None:
            counter, ldata, lts = last
            if d.counter == counter and data == ldata:
                self.stats.duplicate += 1
                return None
            if d.timestamp < lts:  # out of order: arrived, so not a drop, but unusable
                self.stats.late += 1
                self._last[key] = (d.counter, data, lts)
                return None
            self.stats.dropped += (d.counter - counter - 1) & 0xF
        if now - host_t > self.max_age:
            # it arrived (so it is not a drop) but too late to use
            self.stats.late += 1
            self._last[key] = (d.counter, data, last[2] if last else d.timestamp)
            return None
        self._last[key] = (d.counter, data, d.timestamp)
        if self._newest is None or stamp >= self._newest[0]:
            self._newest = (stamp, now)
        self.stats.ok += 1
        return d._replace(timestamp=host_t)
