"""A gamepad/joystick as a (force-less) haptic device, for desktop demonstrations.

The paper's simulation demonstrations used a joystick. :class:`JoystickDevice` maps two stick
axes to a grip position (so the same grip-to-command map and runner apply) and the stick's
buttons to button bits; forces are ignored. The backend is pygame, imported only when the
device opens.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ladjax.io.clock import Clock, MonotonicClock
from ladjax.io.falcon.device import DeviceLost, DeviceStats, DeviceUnavailable, HapticSample


class JoystickDevice:
    """A joystick read through pygame, presented as a :class:`HapticDevice`.

    Args:
        index: joystick index.
        forward_axis: axis for grip ``x`` (forward); pushing the stick forward usually reads
            negative, hence ``invert``.
        turn_axis: axis for grip ``y`` (left positive).
        invert: negate (forward, turn) axis readings.
        travel: grip displacement [m] at full stick deflection.
        deadzone: stick deflection (0..1) read as zero.
        joystick: for tests, an object with pygame's joystick API (``get_axis``,
            ``get_button``, ``get_numbuttons``); then pygame is not used.
    """

    def __init__(
        self,
        index: int = 0,
        forward_axis: int = 1,
        turn_axis: int = 0,
        invert: tuple[bool, bool] = (True, True),
        travel: float = 0.05,
        deadzone: float = 0.05,
        clock: Clock | None = None,
        name: str = "joystick",
        joystick: Any = None,
    ) -> None:
        self.index, self.forward_axis, self.turn_axis = index, forward_axis, turn_axis
        self.invert, self.travel, self.deadzone = invert, float(travel), float(deadzone)
        self.clock = clock if clock is not None else MonotonicClock()
        self.name = name
        self.stats = DeviceStats()
        self._js = joystick
        self._pygame = None

    def open(self) -> None:
        if self._js is not None:
            return
        try:
            import pygame  # type: ignore[import-not-found]
        except ImportError as err:
            raise DeviceUnavailable(
                "the joystick device needs pygame (`pip install pygame`)"
            ) from err
        pygame.init()
        pygame.joystick.init()
        if pygame.joystick.get_count() <= self.index:
            raise DeviceUnavailable(
                f"index: joystick {self.index} requested, {pygame.joystick.get_count()} found"
            )
        self._pygame = pygame
        self._js = pygame.joystick.Joystick(self.index)
        self._js.init()

    def close(self) -> None:
        if self._pygame is not None:
            self._pygame.joystick.quit()
            self._pygame = None
            self._js = None

    def _axis(self, i: int, inv: bool) -> float:
        v = float(self._js.get_axis(i))
        v = -v if inv else v
        if abs(v) < self.deadzone:
            return 0.0
        return float(np.clip(v, -1.0, 1.0))

    def exchange(self, force) -> HapticSample:
        if self._js is None:
            raise DeviceLost(f"{self.name}: not open")
        try:
            if self._pygame is not None:
                self._pygame.event.pump()
            x = self._axis(self.forward_axis, self.invert[0]) * self.travel
            y = self._axis(self.turn_axis, self.invert[1]) * self.travel
            n = min(int(self._js.get_numbuttons()), 4)
            buttons = sum(1 << b for b in range(n) if self._js.get_button(b))
        except Exception as err:
            raise DeviceLost(f"{self.name}: {err}") from err
        self.stats.frames_ok += 1
        return HapticSample(
            time=self.clock.now(),
            position=np.array([x, y, 0.0]),
            encoders=(0, 0, 0),
            buttons=buttons,
            homed=True,
        )
