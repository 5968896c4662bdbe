"""The haptic-device protocol and the Falcon device that runs any byte transport.

A :class:`HapticDevice` is what the force loop talks to: ``exchange(force)`` sends a grip
force and returns the newest :class:`HapticSample`. :class:`FalconDevice` implements it on top
of a :class:`Transport` (the FTDI link, or the simulated firmware of
:mod:`ladjax.io.falcon.sim`), so the same codec and kinematics run on real and simulated
hardware.

Robustness: malformed bytes are discarded and counted by the :class:`FrameParser`; an exchange
that returns no frame is counted as ``dropped`` and returns the previous sample marked
``fresh=False`` (its ``time`` does not advance, so a consumer sees its age grow); extra frames
that arrive together are ``stale`` and only the newest is used; a transport error raises
:class:`DeviceLost`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from ladjax.io.clock import Clock, MonotonicClock
from ladjax.io.falcon.codec import FrameParser, encode_host_frame
from ladjax.io.falcon.fast import FastKinematics
from ladjax.io.falcon.kinematics import DEFAULT_GEOMETRY, FalconGeometry


class DeviceLost(RuntimeError):
    """The device stopped answering or its link failed (unplugged, powered off, I/O error)."""


class DeviceUnavailable(RuntimeError):
    """A device backend cannot start: its library, the device or its firmware is missing."""


class HapticSample(NamedTuple):
    """One reading of a haptic device.

    Attributes:
        time: host time [s] when the reading arrived (the device's clock).
        position: ``(3,)`` grip position [m] in the grip frame (centred grip = 0).
        encoders: ``(3,)`` raw encoder counts.
        buttons: grip button bits.
        homed: whether all motors are homed.
        fresh: ``False`` when no new frame came in this exchange (the values are the last ones).
    """

    time: float
    position: np.ndarray
    encoders: tuple[int, int, int]
    buttons: int
    homed: bool
    fresh: bool = True


@dataclass
class DeviceStats:
    """Counters of what a device discarded (all start at zero).

    Attributes:
        frames_ok: valid frames decoded.
        frames_bad: malformed frames discarded.
        bytes_discarded: garbage bytes discarded (including bad frames).
        dropped: exchanges that produced no new frame.
        stale: valid frames superseded by a newer one in the same exchange.
        kinematics_failed: frames whose counts gave no forward-kinematics solution.
    """

    frames_ok: int = 0
    frames_bad: int = 0
    bytes_discarded: int = 0
    dropped: int = 0
    stale: int = 0
    kinematics_failed: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@runtime_checkable
class HapticDevice(Protocol):
    """A 3-DOF haptic device (Falcon, joystick, replay)."""

    name: str
    stats: DeviceStats

    def open(self) -> None:
        """Connect and get ready (upload firmware, home); raise :class:`DeviceUnavailable`."""
        ...

    def close(self) -> None:
        """Zero the force and disconnect (idempotent)."""
        ...

    def exchange(self, force: np.ndarray) -> HapticSample:
        """Send grip force ``(3,)`` [N] and return the newest sample; raise :class:`DeviceLost`."""
        ...


class Transport(Protocol):
    """A byte link to a Falcon's firmware."""

    def open(self) -> None: ...

    def close(self) -> None: ...

    def write(self, data: bytes) -> None:
        """Send bytes; raise ``OSError`` when the link is gone."""
        ...

    def read(self) -> bytes:
        """Return the bytes received so far (possibly none); raise ``OSError`` when gone."""
        ...


class FalconDevice:
    """A Novint Falcon behind any :class:`Transport` (codec + kinematics + homing).

    Args:
        transport: the byte link (``FtdiTransport`` or ``SimFirmware``).
        geometry: kinematic geometry and scales.
        clock: time source for sample stamps and the homing timeout.
        name: label used in recordings and errors.
        leds: LED bits to show (``codec.LED_*``).
        home_timeout: seconds to wait for homing in :meth:`open` (``0``: skip homing).
    """

    def __init__(
        self,
        transport: Transport,
        geometry: FalconGeometry = DEFAULT_GEOMETRY,
        clock: Clock | None = None,
        name: str = "falcon",
        leds: int = 0,
        home_timeout: float = 5.0,
    ) -> None:
        self.transport = transport
        self.kin = FastKinematics(geometry)
        self.clock = clock if clock is not None else MonotonicClock()
        self.name = name
        self.leds = leds
        self.home_timeout = float(home_timeout)
        self.stats = DeviceStats()
        self._parser = FrameParser(device=True)
        self._homing_mode = False
        self._is_open = False
        self._sample = HapticSample(
            time=float("-inf"),
            position=np.zeros(3),
            encoders=(0, 0, 0),
            buttons=0,
            homed=False,
            fresh=False,
        )
        self.last_command = np.zeros(3)
        self.last_scale = 1.0

    @property
    def sample(self) -> HapticSample:
        """The newest sample (``time = -inf`` before the first frame)."""
        return self._sample

    def open(self) -> None:
        self.transport.open()
        self._parser.reset()
        self._is_open = True
        if self.home_timeout > 0:
            self.home()

    def home(self) -> None:
        """Ask the firmware to home until all three homing bits are set.

        Raises:
            DeviceUnavailable: if homing does not finish within ``home_timeout``.
        """
        t0 = self.clock.now()
        self._homing_mode = True
        try:
            while not self._sample.homed:
                self.exchange(np.zeros(3))
                if self.clock.now() - t0 > self.home_timeout:
                    raise DeviceUnavailable(
                        f"{self.name}: homing did not finish within {self.home_timeout} s; "
                        "move the grip through its full range and try again"
                    )
                self.clock.sleep_until(self.clock.now() + 1e-3)
        finally:
            self._homing_mode = False

    def close(self) -> None:
        if not self._is_open:
            return
        self._is_open = False
        try:
            self.transport.write(encode_host_frame((0, 0, 0), 0, False))
        except OSError:
            pass
        self.transport.close()

    def exchange(self, force) -> HapticSample:
        """Send ``force`` (3,) [N] (Jacobian transpose at the last position) and read back."""
        force = np.asarray(force, dtype=float)
        if force.shape != (3,):
            raise ValueError(f"force: expected shape (3,) [N], got {force.shape}")
        if not np.all(np.isfinite(force)):
            force = np.zeros(3)
        p = self._sample.position
        cmd_f, scale = self.kin.force_to_commands(
            (float(p[0]), float(p[1]), float(p[2])),
            (float(force[0]), float(force[1]), float(force[2])),
        )
        cmd = tuple(round(c) for c in cmd_f)
        self.last_command = np.array(cmd)
        self.last_scale = scale
        frame = encode_host_frame(cmd, self.leds, self._homing_mode)
        try:
            self.transport.write(frame)
            data = self.transport.read()
        except OSError as err:
            raise DeviceLost(f"{self.name}: link failed: {err}") from err
        before_bad, before_disc = self._parser.frames_bad, self._parser.bytes_discarded
        frames = self._parser.feed(data)
        self.stats.frames_bad += self._parser.frames_bad - before_bad
        self.stats.bytes_discarded += self._parser.bytes_discarded - before_disc
        self.stats.frames_ok += len(frames)
        if not frames:
            self.stats.dropped += 1
            self._sample = self._sample._replace(fresh=False)
            return self._sample
        self.stats.stale += len(frames) - 1
        f = frames[-1]
        pos, _, ok = self.kin.fk(self.kin.counts_to_angles(f.encoders), tuple(p.tolist()))
        if not ok:
            self.stats.kinematics_failed += 1
            self._sample = self._sample._replace(fresh=False)
            return self._sample
        self._sample = HapticSample(
            time=self.clock.now(),
            position=np.array(pos),
            encoders=f.encoders,
            buttons=f.buttons,
            homed=f.homed == 0x7,
            fresh=True,
        )
        return self._sample
