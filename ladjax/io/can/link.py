"""The host's side of the chair link: velocity commands, heartbeats and the safety watchdog.

:class:`ChairLink` is ticked by the control loop (100 Hz by default). Each tick it drains the
bus (odometry, the chair's heartbeat), runs the watchdog and sends one velocity command. The
watchdog latches a :class:`Fault` and from then on sends only zero velocity (and an e-stop
frame) when

* the command it was given is older than ``command_timeout`` (default 100 ms) - the loop that
  produces commands stalled or its inputs went stale;
* the chair's heartbeat has not been seen for ``heartbeat_timeout``;
* the chair reports an emergency stop, its fault state (heartbeat) or its fault flag
  (odometry);
* :meth:`ChairLink.fault` is called (a device vanished, the operator stopped, ...).

The heartbeat's liveness is judged by when it *arrived* on the host's clock, not by its
stamp; frames stamped in the future or jumping ahead are discarded and counted by the
receive filter (:class:`~ladjax.io.can.codec.RxFilter`).

Because the check runs at the top of every tick, zero velocity goes out on the first tick
after a timeout expires: within one control period.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ladjax.io._check import vector
from ladjax.io.can.codec import ESTOP_REASONS, NODE_STATES, Decoded, RxFilter, encode, layouts
from ladjax.io.clock import Clock


class Fault(NamedTuple):
    """A safety fault.

    Attributes:
        time: when it was detected [s].
        kind: ``"command_timeout"``, ``"heartbeat_lost"``, ``"device_lost"``, ``"chair_estop"``,
            ``"chair_fault"``, ``"operator"``, ``"signal"``, ``"fault"``.
        detail: a human-readable explanation.
    """

    time: float
    kind: str
    detail: str


class Odometry(NamedTuple):
    """The chair's measured velocity and flags (from the ``Odometry`` frame).

    Attributes:
        time: frame timestamp [s].
        velocity: ``(2,)`` ``(v_x [m/s], v_theta [rad/s])``.
        estop, watchdog_stop, fault: the chair's stop flags.
    """

    time: float
    velocity: np.ndarray
    estop: bool
    watchdog_stop: bool
    fault: bool


@dataclass
class ChairLink:
    """Host side of the CAN link to the chair (any python-can bus).

    Args:
        bus: a ``can.BusABC`` (``can.Bus(interface="virtual", channel=...)`` by default in
            the CLI). Frames are stamped with ``clock`` time, so open virtual buses with
            ``preserve_timestamps=True`` to keep them.
        clock: the session clock.
        command_timeout: maximum age of the command being sent [s].
        heartbeat_timeout: maximum silence of the chair's heartbeat [s].
        heartbeat_period: period of the host's heartbeat [s].
        max_rx_age: received frames older than this are discarded as late [s].
        on_frame: optional ``callback(direction, message, decoded_or_None)`` for recording.
    """

    bus: object
    clock: Clock
    command_timeout: float = 0.1
    heartbeat_timeout: float = 0.1
    heartbeat_period: float = 0.02
    max_rx_age: float = 0.1
    on_frame: object = None
    rx: RxFilter = field(init=False)
    faults: list[Fault] = field(default_factory=list, init=False)
    odometry: Odometry | None = field(default=None, init=False)
    sent_commands: int = field(default=0, init=False)
    _cmd: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False, repr=False)
    _cmd_time: float | None = field(default=None, init=False, repr=False)
    _t_open: float | None = field(default=None, init=False, repr=False)
    _t_chair_hb: float | None = field(default=None, init=False, repr=False)
    _chair_fault: str | None = field(default=None, init=False, repr=False)
    _t_host_hb: float = field(default=-np.inf, init=False, repr=False)
    _counters: dict[str, int] = field(default_factory=dict, init=False, repr=False)
    last_sent: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)

    def __post_init__(self) -> None:
        self.rx = RxFilter(max_age=self.max_rx_age)
        layouts()  # parse the DBC now, not inside the first control tick

    @property
    def faulted(self) -> bool:
        return bool(self.faults)

    def _send(self, name: str, signals: dict[str, float]) -> None:
        c = self._counters.get(name, 0)
        self._counters[name] = (c + 1) & 0xF
        msg = encode(name, signals, c, timestamp=self.clock.now())
        self.bus.send(msg)
        if self.on_frame is not None:
            self.on_frame("tx", msg, None)

    def set_command(self, command, source_time: float) -> None:
        """Give the command ``(u_x [m/s], u_theta [rad/s])`` computed from inputs sampled at
        ``source_time`` [s]; it is sent on the following ticks while younger than the timeout."""
        cmd = vector("command", command, 2, "(u_x [m/s], u_theta [rad/s])")
        if not np.all(np.isfinite(cmd)):
            self.fault("fault", f"non-finite command {cmd.tolist()}")
            return
        self._cmd, self._cmd_time = cmd, float(source_time)

    def fault(self, kind: str, detail: str) -> None:
        """Record a fault and stop the chair now (zero velocity and an e-stop frame)."""
        now = self.clock.now()
        self.faults.append(Fault(now, kind, detail))
        reason = ESTOP_REASONS.get(kind, ESTOP_REASONS["fault"])
        self._send("EStop", {"EStop_Reason": reason})
        self._send_velocity(np.zeros(2))

    def _send_velocity(self, cmd: np.ndarray) -> None:
        self._send("VelocityCommand", {"Cmd_Linear": cmd[0], "Cmd_Angular": cmd[1]})
        self.last_sent = cmd
        self.sent_commands += 1

    def poll(self) -> list[Decoded]:
        """Drain the bus without blocking; return the accepted frames."""
        now = self.clock.now()
        out = []
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            d = self.rx.accept(msg, now)
            if self.on_frame is not None:
                self.on_frame("rx", msg, d)
            if d is None:
                continue
            out.append(d)
            if d.name == "ChairHeartbeat":
                self._t_chair_hb = now  # alive as of its arrival, whatever its stamp
                if round(d.signals["ChairHB_State"]) == NODE_STATES["fault"]:
                    self._chair_fault = "the chair reports its fault state (heartbeat)"
            elif d.name == "Odometry":
                s = d.signals
                self.odometry = Odometry(
                    d.timestamp,
                    np.array([s["Odom_Linear"], s["Odom_Angular"]]),
                    bool(s["Odom_EStop"]),
                    bool(s["Odom_WatchdogStop"]),
                    bool(s["Odom_Fault"]),
                )
                if self.odometry.fault:
                    self._chair_fault = "the chair reports a fault (odometry fault flag)"
        return out

    def tick(self) -> np.ndarray:
        """One control period: poll, watchdog, send the command (or zero). Returns what was sent."""
        now = self.clock.now()
        if self._t_open is None:
            self._t_open = now
        self.poll()
        if not self.faults:
            if self._cmd_time is not None and now - self._cmd_time > self.command_timeout:
                self.fault(
                    "command_timeout",
                    f"command is {1e3 * (now - self._cmd_time):.0f} ms old "
                    f"(timeout {1e3 * self.command_timeout:.0f} ms)",
                )
            hb = self._t_chair_hb if self._t_chair_hb is not None else self._t_open
            if not self.faults and now - hb > self.heartbeat_timeout:
                self.fault(
                    "heartbeat_lost",
                    f"no chair heartbeat for {1e3 * (now - hb):.0f} ms "
                    f"(timeout {1e3 * self.heartbeat_timeout:.0f} ms)",
                )
            if not self.faults and self.odometry is not None and self.odometry.estop:
                self.fault("chair_estop", "the chair reports an emergency stop")
            if not self.faults and self._chair_fault is not None:
                self.fault("chair_fault", self._chair_fault)
        if now - self._t_host_hb >= self.heartbeat_period:
            self._t_host_hb = now
            state = NODE_STATES["fault"] if self.faults else NODE_STATES["ok"]
            self._send("HostHeartbeat", {"HostHB_State": state})
        cmd = np.zeros(2) if self.faults or self._cmd_time is None else self._cmd
        self._send_velocity(cmd)
        return cmd

    def close(self, repeats: int = 3) -> None:
        """Stop the chair for a clean shutdown: zero velocity ``repeats`` times and an e-stop."""
        for _ in range(repeats):
            self._send_velocity(np.zeros(2))
        self._send("EStop", {"EStop_Reason": ESTOP_REASONS["shutdown"]})
