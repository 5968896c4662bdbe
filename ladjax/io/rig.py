"""A session on any mix of real and simulated backends (what ``ladjax run/record`` wire).

Each of the two paired haptic devices is given by a spec string:

* ``sim`` - a simulated Falcon (:class:`~ladjax.io.falcon.sim.SimFirmware`) with the
  scripted hand of :mod:`ladjax.io.session`;
* ``ftdi`` or ``ftdi:SERIAL`` - a real Falcon over FTDI USB (pyftdi), the n-th one found
  (the user's is index 0, the demonstrator's index 1) or the one with that USB serial;
* ``replay:FILE`` - the device's recorded stream (``/falcon/<name>``) of a ladjax recording.

The user may hold a joystick instead (``user_device="joystick"``, pygame). The chair is any
python-can interface, ``INTERFACE[:CHANNEL]`` (``socketcan:can0``, ``pcan:PCAN_USBBUS1``,
``kvaser:0``, ``slcan:/dev/ttyACM0``, ``vector:0``, ``virtual``...). A ``virtual`` bus without
a channel gets a fresh one with the simulated chair on it (which also gives the laser); on
any other bus the chair is the real one and the laser is what ``laser`` returns (default:
no return, every beam at its maximum range).

A missing optional library raises :class:`MissingExtra`, whose message names the
``pip install`` that fixes it.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ladjax.data.types import N_LASER
from ladjax.io.clock import Clock, ManualClock, MonotonicClock
from ladjax.io.mcap_write import Recorder
from ladjax.io.runner import HapticLoop, Runner, RunnerConfig


class MissingExtra(ImportError):
    """An optional dependency of the chosen backend is not installed; the message says
    which ``pip install`` adds it."""


class BackendError(ValueError):
    """A backend spec that cannot be used (names the option and what it expects)."""


@dataclass(frozen=True)
class FalconSpec:
    """A parsed ``--falcon`` value: ``kind`` is ``sim``, ``ftdi`` or ``replay``; ``arg`` the
    USB serial (``ftdi``) or the recording (``replay``)."""

    kind: str
    arg: str | None = None

    @property
    def hardware(self) -> bool:
        return self.kind == "ftdi"


@dataclass(frozen=True)
class CanSpec:
    """A parsed ``--can`` value: a python-can interface name and its channel."""

    interface: str
    channel: str | None = None

    @property
    def simulated(self) -> bool:
        """The simulated chair on a fresh virtual bus (no channel given)."""
        return self.interface == "virtual" and self.channel is None


def parse_falcon(spec: str, option: str = "--falcon") -> FalconSpec:
    """Parse ``sim``, ``ftdi``, ``ftdi:SERIAL`` or ``replay:FILE``.

    Raises:
        BackendError: anything else, naming ``option``.
    """
    kind, sep, arg = str(spec).partition(":")
    kind = kind.strip().lower()
    if kind == "sim" and not sep:
        return FalconSpec("sim")
    if kind == "ftdi":
        if sep and not arg:
            raise BackendError(f"{option}: expected ftdi or ftdi:SERIAL, got {spec!r}")
        return FalconSpec("ftdi", arg or None)
    if kind == "replay":
        if not arg:
            raise BackendError(f"{option}: expected replay:FILE (a .mcap recording), got {spec!r}")
        if not os.path.isfile(arg):
            raise BackendError(f"{option}: no such recording {arg!r}")
        return FalconSpec("replay", arg)
    raise BackendError(f"{option}: expected sim, ftdi[:SERIAL] or replay:FILE, got {spec!r}")


def parse_can(spec: str, option: str = "--can") -> CanSpec:
    """Parse ``INTERFACE[:CHANNEL]`` (the channel may itself hold colons, e.g. a COM port
    path after ``slcan:``).

    Raises:
        BackendError: an empty interface, or one python-can does not know.
    """
    iface, sep, channel = str(spec).partition(":")
    iface = iface.strip().lower()
    if not iface or (sep and not channel):
        raise BackendError(
            f"{option}: expected INTERFACE[:CHANNEL], e.g. socketcan:can0, got {spec!r}"
        )
    try:
        from can.interfaces import VALID_INTERFACES  # type: ignore[import-not-found]
    except ImportError as err:
        raise MissingExtra("CAN needs python-can: pip install 'ladjax[io]'") from err
    if iface not in VALID_INTERFACES:
        known = ", ".join(sorted(VALID_INTERFACES))
        raise BackendError(f"{option}: unknown python-can interface {iface!r} (known: {known})")
    return CanSpec(iface, channel or None)


def open_bus(spec: CanSpec, bitrate: int | None = None, channel: str | None = None):
    """Open the python-can bus of ``spec`` (``channel`` fills a missing one).

    Raises:
        MissingExtra: python-can, or the interface's own driver library, is missing.
        BackendError: the interface could not be opened (one line, python-can's reason).
    """
    try:
        import can  # type: ignore[import-not-found]
    except ImportError as err:
        raise MissingExtra("CAN needs python-can: pip install 'ladjax[io]'") from err
    kwargs: dict = {"interface": spec.interface, "channel": spec.channel or channel}
    if bitrate is not None:
        kwargs["bitrate"] = int(bitrate)
    if spec.interface == "virtual":
        kwargs.update(preserve_timestamps=True, receive_own_messages=False)
    try:
        return can.Bus(**kwargs)
    except ImportError as err:
        raise MissingExtra(
            f"--can {spec.interface}: its driver library is missing ({err}); see python-can's "
            f"documentation of the {spec.interface!r} interface"
        ) from err
    except (can.CanError, OSError, ValueError, TypeError) as err:
        where = f"{spec.interface}:{kwargs['channel']}" if kwargs["channel"] else spec.interface
        raise BackendError(f"--can {where}: could not open the bus ({err})") from err


def _need_pyftdi() -> None:
    try:
        import pyftdi.ftdi  # noqa: F401  # type: ignore[import-not-found]
    except ImportError as err:
        raise MissingExtra(
            "--falcon ftdi needs pyftdi (and libusb): pip install 'ladjax[falcon]'"
        ) from err


def _need_pygame() -> None:
    try:
        import pygame  # noqa: F401  # type: ignore[import-not-found]
    except ImportError as err:
        raise MissingExtra(
            "--user-device joystick needs pygame: pip install 'ladjax[joystick]'"
        ) from err


@dataclass
class RigConfig:
    """What a session runs on.

    Attributes:
        user_falcon, demonstrator_falcon: device specs (``sim``, ``ftdi[:SERIAL]``,
            ``replay:FILE``).
        user_device: ``falcon`` or ``joystick`` (the user's input device).
        can: ``INTERFACE[:CHANNEL]`` of the chair's bus.
        bitrate: CAN bit rate [bit/s] (``None``: the interface's default or its setup).
        firmware: the Falcon firmware file (``ftdi`` devices; ladjax ships none).
        duration: session length [s].
        mode: runner mode (``demonstrate``, ``assist``, ``manual``).
        limited: impair the user's right turns and apply the limited-control gain.
        realtime: wall-clock loops (required by real devices and real buses); ``None``:
            real-time exactly when a backend is real.
        record: MCAP output path, or ``None``.
        overwrite: replace an existing ``record`` / ``can_log``.
        can_log: also log every CAN frame to this python-can log (``.log`` candump,
            ``.asc``, ``.blf``...), beside the recording.
        runner: rates, timeouts.
    """

    user_falcon: str = "sim"
    demonstrator_falcon: str = "sim"
    user_device: str = "falcon"
    can: str = "virtual"
    bitrate: int | None = None
    firmware: str | None = None
    duration: float = 60.0
    mode: str = "demonstrate"
    limited: bool = True
    realtime: bool | None = None
    record: str | None = None
    overwrite: bool = False
    can_log: str | None = None
    cycle: float = 12.0
    runner: RunnerConfig = field(default_factory=RunnerConfig)

    def specs(self) -> tuple[FalconSpec, FalconSpec, CanSpec]:
        if self.user_device not in ("falcon", "joystick"):
            raise BackendError(
                f"--user-device: expected falcon or joystick, got {self.user_device!r}"
            )
        return (
            parse_falcon(self.user_falcon, "--user-falcon"),
            parse_falcon(self.demonstrator_falcon, "--demonstrator-falcon"),
            parse_can(self.can),
        )

    def is_hardware(self) -> bool:
        u, d, c = self.specs()
        return (
            (self.user_device == "falcon" and u.hardware)
            or (self.mode == "demonstrate" and d.hardware)
            or self.user_device == "joystick"
            or not c.simulated
        )


def _device(spec: FalconSpec, name: str, index: int, cfg: RigConfig, clock: Clock, script):
    from ladjax.io.falcon import FalconDevice, FtdiTransport, ReplayDevice, SimFirmware
    from ladjax.io.mcap_read import haptic_samples

    if spec.kind == "sim":
        return FalconDevice(SimFirmware(clock, script), clock=clock, name=name)
    if spec.kind == "replay":
        samples = haptic_samples(spec.arg, name)
        if not samples:
            raise BackendError(
                f"--{name}-falcon replay:{spec.arg}: no /falcon/{name} samples in it"
            )
        return ReplayDevice(samples, clock, name=name)
    _need_pyftdi()
    if not cfg.firmware:
        raise BackendError(
            "--firmware: --falcon ftdi needs the Falcon firmware file from your device's SDK "
            "(ladjax does not ship it)"
        )
    if not os.path.isfile(cfg.firmware):
        raise BackendError(f"--firmware: no such file {cfg.firmware!r}")
    transport = FtdiTransport(cfg.firmware, index=index, serial=spec.arg)
    return FalconDevice(transport, clock=clock, name=name)


class LoggedBus:
    """A python-can bus that also writes every frame it sends or receives to a python-can
    :class:`can.Logger` (candump ``.log``, ``.asc``, ``.blf``, ...), stamped as on the bus:
    a sent frame with its own timestamp (the session clock), a received one with the
    receiver's."""

    def __init__(self, bus, path: str | os.PathLike, overwrite: bool = False) -> None:
        import can  # type: ignore[import-not-found]

        path = os.fspath(path)
        if os.path.lexists(path) and not overwrite:
            raise FileExistsError(f"{path}: exists; refusing to overwrite it")
        self.bus = bus
        self.path = path
        self.logger = can.Logger(path)
        self.frames = 0

    def send(self, msg, timeout=None) -> None:
        self.bus.send(msg, timeout)
        self.logger.on_message_received(msg)
        self.frames += 1

    def recv(self, timeout=None):
        msg = self.bus.recv(timeout)
        if msg is not None:
            self.logger.on_message_received(msg)
            self.frames += 1
        return msg

    def shutdown(self) -> None:
        try:
            self.bus.shutdown()
        finally:
            self.logger.stop()

    def __getattr__(self, name: str):
        return getattr(self.bus, name)


def no_laser() -> np.ndarray:
    """Every beam without return (the sensor's maximum range): a rig without a laser."""
    from ladjax.io.ros2_messages import LASER_RANGE_MAX

    return np.full(N_LASER, LASER_RANGE_MAX)


def build_rig_session(
    cfg: RigConfig,
    step=None,
    state=None,
    *,
    clock: Clock | None = None,
    laser: Callable[[], np.ndarray] | None = None,
) -> tuple[Runner, object | None]:
    """Wire a session from ``cfg``; returns the runner (devices open) and the simulated
    chair (``None`` on a real bus). ``step``/``state`` as for :class:`Runner`.

    Raises:
        BackendError: a spec that cannot be used. MissingExtra: a library it needs.
        DeviceUnavailable: a device that is not there.
    """
    from ladjax.io.can import ChairLink, SimChair
    from ladjax.io.session import demonstrator_script, user_script
    from ladjax.policy import LADModel

    u_spec, d_spec, c_spec = cfg.specs()
    if cfg.user_device == "joystick":
        _need_pygame()
    hardware = cfg.is_hardware()
    realtime = hardware if cfg.realtime is None else cfg.realtime
    if clock is None:
        clock = MonotonicClock() if realtime else ManualClock()
    channel = f"ladjax-sim-{uuid.uuid4().hex[:8]}" if c_spec.simulated else None
    chair = None
    closers: list[Callable[[], None]] = []
    try:
        bus = open_bus(c_spec, cfg.bitrate, channel)
        closers.append(bus.shutdown)
        if cfg.can_log:
            bus = LoggedBus(bus, cfg.can_log, cfg.overwrite)
            closers[-1] = bus.shutdown
        if c_spec.simulated:
            chair = SimChair(open_bus(c_spec, cfg.bitrate, channel), clock)
            closers.append(chair.bus.shutdown)
        if cfg.user_device == "joystick":
            from ladjax.io.joystick import JoystickDevice

            user = JoystickDevice(clock=clock, name="user")
        else:
            user = _device(u_spec, "user", 0, cfg, clock, user_script(cfg.duration, cfg.cycle))
        demo = None
        if cfg.mode == "demonstrate":
            demo = _device(
                d_spec, "demonstrator", 1, cfg, clock, demonstrator_script(cfg.duration, cfg.cycle)
            )
        rec = None
        if cfg.record:
            policy = "lad" if step is None or isinstance(step, LADModel) else "custom"
            meta = {
                "mode": cfg.mode,
                "duration": cfg.duration,
                "limited": cfg.limited,
                "policy": policy,
                "control_hz": cfg.runner.control_hz,
                "learner_hz": cfg.runner.learner_hz,
                "backend": "hardware" if hardware else "sim",
                "backends": {
                    "user": cfg.user_device if cfg.user_device == "joystick" else cfg.user_falcon,
                    "demonstrator": cfg.demonstrator_falcon,
                    "can": cfg.can,
                    "bitrate": cfg.bitrate,
                },
            }
            if cfg.can_log:
                meta["can_log"] = os.path.basename(cfg.can_log)
            rec = Recorder(cfg.record, meta, threaded=realtime, overwrite=cfg.overwrite)
            closers.append(rec.abort)
        haptics = HapticLoop.paired(user, demo, clock, limited=cfg.limited, recorder=rec)
        runner_cfg = cfg.runner.with_mode(cfg.mode)
        link = ChairLink(bus, clock)
        laser_fn = chair.laser if chair is not None else (laser or no_laser)
        runner = Runner(
            step,
            state,
            haptics,
            link,
            laser_fn,
            clock,
            runner_cfg,
            recorder=rec,
            peripherals=(chair.tick,) if chair is not None else (),
        )
        haptics.open()
    except BaseException:
        for close in reversed(closers):
            try:
                close()
            except Exception:
                pass
        raise
    runner.realtime_session = realtime  # type: ignore[attr-defined]
    runner.close_hooks.append(bus.shutdown)
    if chair is not None:
        runner.close_hooks.append(chair.bus.shutdown)
    return runner, chair


def run_rig_session(cfg: RigConfig, step=None, state=None, **kwargs) -> tuple[dict, Runner]:
    """Build, run and close a session; returns (summary, runner). The learned state is
    ``runner.state``."""
    from ladjax.io.realtime import safe_stop_signals, signals_deferred

    runner, chair = build_rig_session(cfg, step, state, **kwargs)
    with safe_stop_signals():  # SIGTERM/SIGHUP: the Ctrl-C path, the chair stopped
        try:
            if runner.realtime_session:  # type: ignore[attr-defined]
                runner.run_realtime(cfg.duration)
            else:
                runner.run_lockstep(cfg.duration)
        finally:
            with signals_deferred():
                summary = runner.close()
    if chair is not None:
        summary["chair"] = {
            "pose": chair.pose.tolist(),
            "velocity": chair.velocity.tolist(),
            "estop": chair.estop,
            "collisions": chair.collisions,
        }
    summary["backends"] = {
        "user": cfg.user_device if cfg.user_device == "joystick" else cfg.user_falcon,
        "demonstrator": cfg.demonstrator_falcon if cfg.mode == "demonstrate" else None,
        "can": cfg.can,
    }
    return summary, runner
