"""A simulated powered chair behind a CAN bus, and a room it drives in (with a laser).

:class:`SimChair` listens for ``VelocityCommand``, ``HostHeartbeat`` and ``EStop`` frames,
follows the command within acceleration limits (so measured velocity lags the command, as on
the real chair), integrates a planar pose and sends ``Odometry`` and ``ChairHeartbeat``
frames. It has its own watchdog: without a valid command or host heartbeat for
``command_timeout`` it brakes to zero and flags ``Odom_WatchdogStop``; an e-stop latches.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ladjax.data.types import N_LASER
from ladjax.io.can.codec import NODE_STATES, RxFilter, encode
from ladjax.io.clock import Clock


@dataclass(frozen=True)
class Room:
    """A rectangular room ``[0, width] x [0, depth]`` [m] with box obstacles.

    Attributes:
        boxes: ``(x_min, y_min, x_max, y_max)`` obstacles [m].
        max_range: laser range with no return [m] (the reading when nothing is hit).
        fov: laser field of view [rad], centred ahead.
    """

    width: float = 12.0
    depth: float = 8.0
    boxes: tuple[tuple[float, float, float, float], ...] = ((5.0, 3.0, 7.0, 5.0),)
    max_range: float = 4.0
    fov: float = math.pi

    def laser(self, pose) -> np.ndarray:
        """``(15,)`` ranges [m] from pose ``(x, y, heading)``, right-most segment first."""
        x, y, th = pose
        angles = th + np.linspace(-self.fov / 2, self.fov / 2, N_LASER)
        dx, dy = np.cos(angles), np.sin(angles)
        boxes = [(0.0, 0.0, self.width, self.depth, True), *[(*b, False) for b in self.boxes]]
        best = np.full(N_LASER, self.max_range)
        with np.errstate(divide="ignore", invalid="ignore"):
            for x0, y0, x1, y1, inside in boxes:
                tx0, tx1 = (x0 - x) / dx, (x1 - x) / dx
                ty0, ty1 = (y0 - y) / dy, (y1 - y) / dy
                if inside:  # the walls around us: the first exit distance
                    t = np.fmin(np.where(tx0 > 0, tx0, np.inf), np.where(tx1 > 0, tx1, np.inf))
                    t = np.fmin(
                        t, np.fmin(np.where(ty0 > 0, ty0, np.inf), np.where(ty1 > 0, ty1, np.inf))
                    )
                else:  # slab test for an obstacle
                    tmin = np.fmax(np.fmin(tx0, tx1), np.fmin(ty0, ty1))
                    tmax = np.fmin(np.fmax(tx0, tx1), np.fmax(ty0, ty1))
                    t = np.where((tmax >= np.maximum(tmin, 0)) & (tmin > 0), tmin, np.inf)
                best = np.fmin(best, np.nan_to_num(t, nan=np.inf))
        return np.clip(best, 0.0, self.max_range)

    def collides(self, x: float, y: float, radius: float) -> bool:
        if not (radius <= x <= self.width - radius and radius <= y <= self.depth - radius):
            return True
        return any(
            x0 - radius < x < x1 + radius and y0 - radius < y < y1 + radius
            for x0, y0, x1, y1 in self.boxes
        )


@dataclass
class SimChair:
    """A differential-drive chair model answering on a CAN bus.

    Args:
        bus: a python-can bus (the chair's end of a virtual channel).
        clock: session clock.
        room: the world the laser sees.
        pose: initial ``(x [m], y [m], heading [rad])``.
        max_accel: ``(linear [m/s^2], angular [rad/s^2])`` limits.
        command_timeout: the chair's own watchdog [s].
        odom_period: odometry transmit period [s].
        heartbeat_period: heartbeat transmit period [s].
        silent_after: stop sending heartbeats/odometry after this time [s] (fault injection).
    """

    bus: object
    clock: Clock
    room: Room = field(default_factory=Room)
    pose: np.ndarray = field(default_factory=lambda: np.array([1.5, 1.5, 0.0]))
    max_accel: tuple[float, float] = (0.6, 1.5)
    command_timeout: float = 0.1
    odom_period: float = 0.02
    heartbeat_period: float = 0.02
    radius: float = 0.35
    silent_after: float | None = None
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)
    target: np.ndarray = field(default_factory=lambda: np.zeros(2), init=False)
    estop: bool = field(default=False, init=False)
    watchdog_stop: bool = field(default=False, init=False)
    collisions: int = field(default=0, init=False)
    rx: RxFilter = field(init=False)
    _t: float | None = field(default=None, init=False, repr=False)
    _t_cmd: float = field(default=-np.inf, init=False, repr=False)
    _t_hb: float = field(default=-np.inf, init=False, repr=False)
    _t_odom: float = field(default=-np.inf, init=False, repr=False)
    _t_chb: float = field(default=-np.inf, init=False, repr=False)
    _counters: dict[str, int] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        self.rx = RxFilter(max_age=self.command_timeout)
        self.pose = np.asarray(self.pose, float).copy()

    def _send(self, name: str, signals: dict) -> None:
        c = self._counters.get(name, 0)
        self._counters[name] = (c + 1) & 0xF
        self.bus.send(encode(name, signals, c, timestamp=self.clock.now()))

    def laser(self) -> np.ndarray:
        return self.room.laser(self.pose)

    def tick(self) -> None:
        """Process received frames, advance the mechanics to now, transmit what is due."""
        now = self.clock.now()
        while True:
            msg = self.bus.recv(timeout=0.0)
            if msg is None:
                break
            d = self.rx.accept(msg, now)
            if d is None:
                continue
            if d.name == "VelocityCommand":
                self.target = np.array([d.signals["Cmd_Linear"], d.signals["Cmd_Angular"]])
                self._t_cmd = d.timestamp
            elif d.name == "HostHeartbeat":
                self._t_hb = d.timestamp
            elif d.name == "EStop":
                self.estop = True
        self.watchdog_stop = (
            now - self._t_cmd > self.command_timeout or now - self._t_hb > self.command_timeout
        )
        target = np.zeros(2) if (self.estop or self.watchdog_stop) else self.target
        dt = 0.0 if self._t is None else max(now - self._t, 0.0)
        self._t = now
        if dt > 0:
            dv = np.clip(
                target - self.velocity,
                -np.multiply(self.max_accel, dt),
                np.multiply(self.max_accel, dt),
            )
            self.velocity = self.velocity + dv
            v, w = self.velocity
            th = self.pose[2] + w * dt
            nx = self.pose[0] + v * dt * math.cos(th)
            ny = self.pose[1] + v * dt * math.sin(th)
            if self.room.collides(nx, ny, self.radius):
                self.collisions += 1
                self.velocity = np.array([0.0, w])
                nx, ny = self.pose[0], self.pose[1]
            self.pose = np.array([nx, ny, math.atan2(math.sin(th), math.cos(th))])
        if self.silent_after is not None and now >= self.silent_after:
            return
        if now - self._t_odom >= self.odom_period:
            self._t_odom = now
            self._send(
                "Odometry",
                {
                    "Odom_Linear": self.velocity[0],
                    "Odom_Angular": self.velocity[1],
                    "Odom_EStop": float(self.estop),
                    "Odom_WatchdogStop": float(self.watchdog_stop),
                    "Odom_Fault": 0.0,
                },
            )
        if now - self._t_chb >= self.heartbeat_period:
            self._t_chb = now
            state = (
                NODE_STATES["stopped"] if (self.estop or self.watchdog_stop) else NODE_STATES["ok"]
            )
            self._send("ChairHeartbeat", {"ChairHB_State": state})
