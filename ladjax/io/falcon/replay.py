"""A haptic device that plays back recorded samples against the session clock."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ladjax.io.clock import Clock
from ladjax.io.falcon.device import DeviceLost, DeviceStats, HapticSample


class ReplayDevice:
    """Replays :class:`HapticSample` s by time; the commanded force is ignored.

    Sample times are re-based so the first sample plays at the time :meth:`open` is called.
    After the last sample the device reports ``exhausted``; with ``lost_at_end`` it raises
    :class:`DeviceLost` instead, like a device that vanished.
    """

    def __init__(
        self,
        samples: Sequence[HapticSample],
        clock: Clock,
        name: str = "replay",
        lost_at_end: bool = False,
    ) -> None:
        if not samples:
            raise ValueError("samples: expected at least one recorded sample")
        self.samples = list(samples)
        self.times = np.array([s.time for s in self.samples], float)
        self.clock = clock
        self.name = name
        self.lost_at_end = lost_at_end
        self.stats = DeviceStats()
        self._t0 = 0.0
        self._last = -1

    @property
    def exhausted(self) -> bool:
        return self.clock.now() - self._t0 + self.times[0] > self.times[-1]

    def open(self) -> None:
        self._t0 = self.clock.now()

    def close(self) -> None:
        pass

    def exchange(self, force) -> HapticSample:
        now = self.clock.now()
        if self.lost_at_end and self.exhausted:
            raise DeviceLost(f"{self.name}: end of recording")
        i = int(np.searchsorted(self.times, now - self._t0 + self.times[0], side="right")) - 1
        i = max(i, 0)
        fresh = i != self._last
        if fresh:
            self.stats.frames_ok += 1
        else:
            self.stats.dropped += 1
        self._last = i
        s = self.samples[i]
        return s._replace(time=s.time - self.times[0] + self._t0, fresh=fresh)
