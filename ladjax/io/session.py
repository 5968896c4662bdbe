"""A whole paired-haptic session on simulated devices (what ``ladjax run --falcon sim`` runs).

A scripted user drives laps of straight runs and hard right turns with an impaired command
(right turns clamped) and the limited-control gain; a scripted demonstrator takes over
(button toggle) for each hard right turn. Both Falcons are :class:`SimFirmware` units behind
the full codec; the chair is a :class:`SimChair` on a python-can ``virtual`` bus. The policy
is the LAD model (Table 1 by default): it learns from the demonstrator in ``"demonstrate"``
mode and drives the hard turns itself in ``"assist"`` mode once it has learned them.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field

import numpy as np

from ladjax.io.can import ChairLink, SimChair, virtual_bus
from ladjax.io.clock import Clock, ManualClock, MonotonicClock
from ladjax.io.falcon import FalconDevice, FtdiTransport, LinkFaults, ScriptedHand, SimFirmware
from ladjax.io.mcap_write import Recorder
from ladjax.io.realtime import safe_stop_signals, signals_deferred
from ladjax.io.runner import HapticLoop, Runner, RunnerConfig
from ladjax.policy import LADModel

try:  # optional: the [io] extra (a hardware session opens a real bus)
    import can  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover
    can = None


@dataclass
class SimSessionConfig:
    """What to simulate.

    Attributes:
        duration: session length [s].
        mode: runner mode (``demonstrate``, ``assist``, ``manual``).
        limited: impair the user (right turns clamped to 0.15 rad/s, limited-control gain).
        realtime: wall-clock loops with a force-loop thread; else lockstep simulated time.
        channel: virtual CAN channel (default: a fresh unique name).
        record: MCAP output path, or ``None``.
        overwrite: replace an existing ``record`` file (once the new one is finished).
        cycle: period of the scripted lap pattern [s].
        user_faults, demonstrator_faults: link faults for the two Falcons.
        chair_silent_after: the chair stops sending (heartbeat loss) at this time [s].
        record_devices_every: record every n-th force-loop sample.
    """

    duration: float = 60.0
    mode: str = "demonstrate"
    limited: bool = True
    realtime: bool = False
    channel: str | None = None
    record: str | None = None
    overwrite: bool = False
    cycle: float = 12.0
    user_faults: LinkFaults | None = None
    demonstrator_faults: LinkFaults | None = None
    chair_silent_after: float | None = None
    record_devices_every: int = 1
    runner: RunnerConfig = field(default_factory=RunnerConfig)


def user_script(duration: float, cycle: float = 12.0) -> ScriptedHand:
    """Straight runs and one hard right turn per cycle (from 5/12 to 8/12 of it), then a
    gentle left."""
    s = cycle / 12.0
    kf = []
    for c in range(int(np.ceil(duration / cycle)) + 1):
        t = c * cycle
        kf += [
            (t, [0.0, 0.0, 0.0], 0),
            (t + 0.5 * s, [0.035, 0.0, 0.0], 0),
            (t + 5.0 * s, [0.035, 0.0, 0.0], 0),
            (t + 5.3 * s, [0.02, -0.045, 0.0], 0),
            (t + 8.0 * s, [0.02, -0.045, 0.0], 0),
            (t + 8.3 * s, [0.035, 0.01, 0.0], 0),
            (t + 11.7 * s, [0.035, 0.01, 0.0], 0),
        ]
    return ScriptedHand(kf)


def demonstrator_script(duration: float, cycle: float = 12.0, press: float = 0.1) -> ScriptedHand:
    """A light hand in standard mode; presses the centre button (for ``press`` seconds) at
    5.5/12 and 8/12 of each cycle, toggling takeover, and drives the hard turn firmly between."""
    s = cycle / 12.0
    light, firm = 20.0, 400.0
    kf = [(0.0, [0.0, 0.0, 0.0], 0, light)]
    for c in range(int(np.ceil(duration / cycle)) + 1):
        t = c * cycle
        t_on, t_off = t + 5.5 * s, t + 8.0 * s
        kf += [
            (t_on, [0.0, 0.0, 0.0], 1, light),
            (t_on + press, [0.025, -0.05, 0.0], 0, firm),
            (t_off - press, [0.025, -0.05, 0.0], 0, firm),
            (t_off, [0.0, 0.0, 0.0], 1, light),
            (t_off + press, [0.0, 0.0, 0.0], 0, light),
        ]
    return ScriptedHand(kf)


def build_sim_session(
    cfg: SimSessionConfig, step=None, state=None, clock: Clock | None = None
) -> tuple[Runner, SimChair]:
    """Wire a simulated session; returns the runner (devices open) and the chair model.

    Args:
        cfg: what to simulate.
        step: the policy, as for :class:`~ladjax.io.runner.Runner`: ``None`` (the Table 1
            LAD model), a :class:`~ladjax.policy.LADModel`, or a jitted step function.
        state: its initial state (``None``: untrained), e.g. a learned one from
            :func:`ladjax.policy.load_model` or a previous session's ``runner.state``.
        clock: the session clock (default: wall clock if ``cfg.realtime``, else manual).
    """
    if clock is None:
        clock = MonotonicClock() if cfg.realtime else ManualClock()
    if step is None or isinstance(step, LADModel):
        policy_name = "lad"
    else:
        policy_name = getattr(step, "__name__", "custom")
    channel = cfg.channel or f"ladjax-sim-{uuid.uuid4().hex[:8]}"
    chair = SimChair(virtual_bus(channel), clock)
    link = ChairLink(virtual_bus(channel), clock)
    user = FalconDevice(
        SimFirmware(clock, user_script(cfg.duration, cfg.cycle), faults=cfg.user_faults),
        clock=clock,
        name="user",
    )
    demo = None
    if cfg.mode == "demonstrate":
        demo = FalconDevice(
            SimFirmware(
                clock, demonstrator_script(cfg.duration, cfg.cycle), faults=cfg.demonstrator_faults
            ),
            clock=clock,
            name="demonstrator",
        )
    rec = None
    if cfg.record:
        meta = {
            "mode": cfg.mode,
            "duration": cfg.duration,
            "limited": cfg.limited,
            "policy": policy_name,
            "control_hz": cfg.runner.control_hz,
            "learner_hz": cfg.runner.learner_hz,
            "backend": "sim",
        }
        rec = Recorder(cfg.record, meta, threaded=cfg.realtime, overwrite=cfg.overwrite)
    haptics = HapticLoop.paired(
        user,
        demo,
        clock,
        limited=cfg.limited,
        recorder=rec,
        record_every=cfg.record_devices_every,
    )
    if cfg.chair_silent_after is not None:
        chair.silent_after = clock.now() + cfg.chair_silent_after
    runner_cfg = cfg.runner.with_mode(cfg.mode)
    runner = Runner(
        step,
        state,
        haptics,
        link,
        chair.laser,
        clock,
        runner_cfg,
        recorder=rec,
        peripherals=(chair.tick,),
    )
    haptics.open()
    return runner, chair


def run_sim_session(
    cfg: SimSessionConfig, step=None, state=None, clock: Clock | None = None
) -> tuple[dict, Runner, SimChair]:
    """Build, run and close a simulated session; returns (summary, runner, chair).
    ``step`` and ``state`` as in :func:`build_sim_session` (default: an untrained Table 1
    LAD model); the learned state is ``runner.state``."""
    runner, chair = build_sim_session(cfg, step, state, clock)
    with safe_stop_signals():  # SIGTERM/SIGHUP: the Ctrl-C path, the file finished
        try:
            if cfg.realtime:
                runner.run_realtime(cfg.duration)
            else:
                runner.run_lockstep(cfg.duration)
        finally:
            with signals_deferred():
                try:
                    summary = runner.close()
                    chair.tick()
                finally:
                    for bus in (runner.link.bus, chair.bus):
                        bus.shutdown()
    summary["chair"] = {
        "pose": chair.pose.tolist(),
        "velocity": chair.velocity.tolist(),
        "estop": chair.estop,
        "collisions": chair.collisions,
    }
    return summary, runner, chair


def build_hardware_session(
    step=None,
    state=None,
    *,
    firmware: str,
    laser,
    can_interface: str = "socketcan",
    can_channel: str = "can0",
    user_index: int = 0,
    demonstrator_index: int | None = 1,
    record: str | None = None,
    config: RunnerConfig | None = None,
    limited: bool = False,
    transport_factory=None,
    bus=None,
) -> Runner:
    """Wire a real session: two Falcons over FTDI, the chair over any python-can interface.

    Args:
        step: the policy, as for :class:`~ladjax.io.runner.Runner` (``None`` with
            ``state=None``: an untrained Table 1 LAD model; a
            :class:`~ladjax.policy.LADModel` with a learned state to assist).
        state: the policy's initial state (see ``step``).
        firmware: path to *your* Falcon firmware file (ladjax ships none).
        laser: ``() -> (15,)`` laser ranges [m] (e.g. fed from a ROS subscriber).
        can_interface: python-can interface of the chair.
        can_channel: python-can channel of the chair.
        user_index: FTDI device index of the user's Falcon.
        demonstrator_index: FTDI device index of the demonstrator's (``None``: none).
        record: MCAP output path (threaded recorder), or ``None``.
        config: runner configuration (mode, rates, timeouts).
        limited: apply the impairment and the limited-control gain (paper §6.1.2).
        transport_factory: ``(index) -> Transport`` override (tests, other links).
        bus: an already-open python-can bus (overrides ``can_interface``/``can_channel``).

    Returns:
        A runner with the devices open; call ``run_realtime(duration)`` then ``close()``.

    Raises:
        DeviceUnavailable: a Falcon, pyftdi or the firmware file is missing.
    """
    clock = MonotonicClock()
    cfg = config if config is not None else RunnerConfig()

    def transport(i: int):
        return transport_factory(i) if transport_factory is not None else FtdiTransport(firmware, i)

    user = FalconDevice(transport(user_index), clock=clock, name="user")
    demo = None
    if demonstrator_index is not None and cfg.mode == "demonstrate":
        demo = FalconDevice(transport(demonstrator_index), clock=clock, name="demonstrator")
    owns_bus = bus is None
    if owns_bus:
        if can is None:
            raise ImportError("a hardware session needs python-can: pip install 'ladjax[io]'")
        bus = can.Bus(interface=can_interface, channel=can_channel)
    rec = (
        Recorder(record, {"backend": "hardware", "mode": cfg.mode}, threaded=True)
        if record
        else None
    )
    haptics = HapticLoop.paired(user, demo, clock, limited=limited, recorder=rec)
    link = ChairLink(bus, clock)
    try:
        runner = Runner(step, state, haptics, link, laser, clock, cfg, recorder=rec)
        haptics.open()
    except BaseException:
        if rec is not None:
            rec.close()
        if owns_bus:
            bus.shutdown()
        raise
    if owns_bus:
        runner.close_hooks.append(bus.shutdown)
    return runner
