"""A simulated Falcon: firmware emulation over a byte transport, with a scripted hand.

:class:`SimFirmware` is a :class:`~ladjax.io.falcon.device.Transport`: it decodes the host's
frames, applies the motor torques (through the Jacobian) to a spring-damper grip pushed by a
:class:`ScriptedHand`, and answers with encoder counts from the inverse kinematics, so the
host runs the full decode path (parser, counts -> angles -> forward kinematics). It can also
inject link faults (:class:`LinkFaults`) for tests: dropped, late, duplicated and garbage
frames, and a device that vanishes.
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ladjax.io.clock import Clock
from ladjax.io.falcon.codec import FrameParser, encode_device_frame
from ladjax.io.falcon.fast import FastKinematics
from ladjax.io.falcon.kinematics import DEFAULT_GEOMETRY, FalconGeometry


class HandInput(NamedTuple):
    """What the (scripted) hand does at one instant.

    Attributes:
        target: ``(3,)`` where the hand pulls the grip [m] (grip frame).
        buttons: grip button bits held.
        stiffness: hand spring [N/m] (``0``: hand off the grip).
    """

    target: np.ndarray
    buttons: int = 0
    stiffness: float = 300.0


class ScriptedHand:
    """A hand following keyframes: linear interpolation of the target; buttons and stiffness
    held until the next keyframe. Time is measured from the first call.

    Args:
        keyframes: ``(t [s], target (3,) [m], buttons[, stiffness [N/m]])`` in increasing
            time; before the first and after the last keyframe the nearest one holds.
        stiffness: hand spring [N/m] for keyframes that do not give one.
    """

    def __init__(self, keyframes: Sequence[tuple], stiffness: float = 300.0) -> None:
        if not keyframes:
            raise ValueError("keyframes: expected at least one (t, target, buttons)")
        self.t = np.array([k[0] for k in keyframes], float)
        if np.any(np.diff(self.t) < 0):
            raise ValueError("keyframes: times must be non-decreasing")
        self.targets = np.array([k[1] for k in keyframes], float).reshape(-1, 3)
        self.buttons = [int(k[2]) for k in keyframes]
        self.stiffnesses = [float(k[3]) if len(k) > 3 else float(stiffness) for k in keyframes]
        self.t0: float | None = None
        self._tl = self.t.tolist()
        self._xl = [tuple(x) for x in self.targets.tolist()]

    def __call__(self, t: float) -> HandInput:
        if self.t0 is None:
            self.t0 = t
        s = t - self.t0
        # plain floats and bisect: this runs once per device tick (1 kHz)
        i = max(bisect.bisect_right(self._tl, s) - 1, 0)
        if i + 1 < len(self._tl) and s > self._tl[i]:
            t0, t1 = self._tl[i], self._tl[i + 1]
            w = (s - t0) / (t1 - t0) if t1 > t0 else 1.0
            a, b = self._xl[i], self._xl[i + 1]
            target = (a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1]), a[2] + w * (b[2] - a[2]))
        else:
            target = self._xl[i]
        return HandInput(np.array(target), self.buttons[i], self.stiffnesses[i])


def resting_hand(t: float) -> HandInput:
    """A hand that holds the grip at the centre."""
    return HandInput(np.zeros(3), 0, 300.0)


@dataclass
class LinkFaults:
    """Faults the simulated link injects (all off by default).

    Scheduled faults name the exchange index (0-based count of host frames received).

    Attributes:
        drop: exchanges whose answer is lost.
        garbage: exchanges answered with random bytes instead of a frame.
        corrupt: exchanges whose answer has one nibble byte corrupted.
        duplicate: exchanges answered twice (the same frame).
        late: exchanges whose answer is held back and delivered with the next one.
        vanish_after: from this exchange on the link raises ``OSError`` (unplugged).
        drop_prob, garbage_prob: random rates per exchange (seeded by ``seed``).
    """

    drop: set[int] = field(default_factory=set)
    garbage: set[int] = field(default_factory=set)
    corrupt: set[int] = field(default_factory=set)
    duplicate: set[int] = field(default_factory=set)
    late: set[int] = field(default_factory=set)
    vanish_after: int | None = None
    drop_prob: float = 0.0
    garbage_prob: float = 0.0
    seed: int = 0


class SimFirmware:
    """Simulated Falcon firmware and mechanics behind a byte :class:`Transport` interface.

    Each host frame advances the mechanics by the clock time since the previous one
    (clamped to ``max_dt``) and queues one answer frame.

    Args:
        clock: the session clock (a :class:`~ladjax.io.clock.ManualClock` in tests).
        hand: ``hand(t) -> HandInput``, the scripted hand.
        geometry: the simulated unit's geometry.
        faults: link faults to inject.
        mass: moving mass at the grip [kg].
        damping: viscous damping of the mechanism [N s/m].
        homing_frames: host frames with the homing bit needed before the unit reports homed.
    """

    def __init__(
        self,
        clock: Clock,
        hand: Callable[[float], HandInput] = resting_hand,
        geometry: FalconGeometry = DEFAULT_GEOMETRY,
        faults: LinkFaults | None = None,
        mass: float = 0.15,
        damping: float = 2.0,
        homing_frames: int = 3,
        max_dt: float = 5e-3,
    ) -> None:
        self.clock = clock
        self.hand = hand
        self.geometry = geometry
        self.faults = faults if faults is not None else LinkFaults()
        self.mass, self.damping = float(mass), float(damping)
        self.homing_frames = int(homing_frames)
        self.max_dt = float(max_dt)
        self._kin = FastKinematics(geometry)
        self._rng = np.random.default_rng(self.faults.seed)
        self._parser = FrameParser(device=False)
        self.position = np.zeros(3)
        self.velocity = np.zeros(3)
        self.exchanges = 0
        self.homed = 0
        self._homing_count = 0
        self._out = bytearray()
        self._held = b""
        self._t_last: float | None = None
        self._open = False
        self.last_commands = (0, 0, 0)

    def open(self) -> None:
        if self.faults.vanish_after is not None and self.exchanges >= self.faults.vanish_after:
            raise OSError("simulated Falcon is unplugged")
        self._open = True

    def close(self) -> None:
        self._open = False

    def write(self, data: bytes) -> None:
        if not self._open:
            raise OSError("simulated Falcon link is closed")
        f = self.faults
        if f.vanish_after is not None and self.exchanges >= f.vanish_after:
            raise OSError("simulated Falcon vanished")
        for frame in self._parser.feed(data):
            self._answer(frame)

    def read(self) -> bytes:
        if not self._open:
            raise OSError("simulated Falcon link is closed")
        out = bytes(self._out)
        self._out.clear()
        return out

    def _integrate(self, commands, hand: HandInput, dt: float, n_sub: int = 4) -> None:
        g = self.geometry
        tpc = g.torque_per_command
        tau = (commands[0] * tpc, commands[1] * tpc, commands[2] * tpc)
        p = [float(x) for x in self.position]
        v = [float(x) for x in self.velocity]
        f_motor = self._kin.torque_to_force((p[0], p[1], p[2]), tau)
        target = [float(x) for x in hand.target]
        k, c, m, lim = hand.stiffness, self.damping, self.mass, g.workspace
        h = dt / n_sub
        for _ in range(n_sub):
            for i in range(3):  # semi-implicit Euler per axis
                f = f_motor[i] + k * (target[i] - p[i]) - c * v[i]
                v[i] += h * f / m
                p[i] += h * v[i]
                if p[i] > lim or p[i] < -lim:  # the mechanism's end stops
                    p[i] = lim if p[i] > 0 else -lim
                    v[i] = 0.0
        self.position, self.velocity = np.array(p), np.array(v)

    def _answer(self, frame) -> None:
        i = self.exchanges
        self.exchanges += 1
        now = self.clock.now()
        dt = 1e-3 if self._t_last is None else min(max(now - self._t_last, 0.0), self.max_dt)
        self._t_last = now
        if frame.homing_mode:
            self._homing_count += 1
            if self._homing_count >= self.homing_frames:
                self.homed = 0x7
        hand = self.hand(now)
        self.last_commands = frame.commands
        self._integrate(frame.commands, hand, dt)
        # with the Jacobian, so that the next tick's force map at this point is memoised
        out = self._kin.ik_jacobian(tuple(self.position.tolist()))
        th = None if out is None else out[0]
        counts = self._kin.angles_to_counts(th) if th is not None else (0, 0, 0)
        c = [min(max(k, -0x8000), 0x7FFF) for k in counts]
        reply = encode_device_frame(c, hand.buttons & 0xF, self.homed)
        f = self.faults
        if self._held:
            self._out += self._held
            self._held = b""
        if i in f.drop or (f.drop_prob and self._rng.random() < f.drop_prob):
            return
        if i in f.garbage or (f.garbage_prob and self._rng.random() < f.garbage_prob):
            self._out += self._rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
            return
        if i in f.corrupt:
            b = bytearray(reply)
            b[3] = 0x20
            self._out += b
            return
        if i in f.late:
            self._held = reply
            return
        self._out += reply
        if i in f.duplicate:
            self._out += reply
