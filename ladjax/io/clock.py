"""Clocks for the real-time loops: the wall clock for hardware and a manual one for tests.

Every time-dependent part of :mod:`ladjax.io` (watchdogs, timeouts, the runner's schedule)
takes a :class:`Clock`, so tests drive time explicitly and never sleep.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol


class Clock(Protocol):
    """A monotonic clock in seconds."""

    def now(self) -> float:
        """Current time [s] (monotonic; the origin is arbitrary)."""
        ...

    def sleep_until(self, t: float) -> None:
        """Block until :meth:`now` is at least ``t`` [s] (return at once if it already is)."""
        ...


class MonotonicClock:
    """The host's monotonic clock (``time.perf_counter``); sleeps coarsely, then spins.

    ``spin_s`` is the final stretch spent busy-waiting, because ``time.sleep`` on a loaded
    Linux host often overshoots by a millisecond or more.
    """

    def __init__(self, spin_s: float = 0.0) -> None:
        self.spin_s = float(spin_s)

    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        while True:
            remaining = t - time.perf_counter()
            if remaining <= 0:
                return
            if remaining > self.spin_s:
                time.sleep(remaining - self.spin_s)
            else:
                time.sleep(0)


class ManualClock:
    """A clock that only moves when told to: :meth:`advance`, :meth:`set` or :meth:`sleep_until`.

    Thread-safe, so one test thread can drive a loop running in another.
    """

    def __init__(self, start: float = 0.0) -> None:
        self._t = float(start)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._t

    def advance(self, dt: float) -> float:
        """Move time forward by ``dt`` >= 0 seconds; return the new time."""
        if dt < 0:
            raise ValueError(f"dt: must be >= 0 s, got {dt}")
        with self._lock:
            self._t += dt
            return self._t

    def set(self, t: float) -> None:
        """Jump to time ``t`` (never backwards)."""
        with self._lock:
            if t < self._t:
                raise ValueError(f"t: a monotonic clock cannot go back from {self._t} to {t}")
            self._t = float(t)

    def sleep_until(self, t: float) -> None:
        with self._lock:
            self._t = max(self._t, float(t))
