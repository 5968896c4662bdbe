"""Real-time helpers of the live loops: thread priorities, a garbage-collector monitor,
latency statistics, a warm-up that compiles every branch of a step before the session, and
the termination signals turned into the Ctrl-C safe stop.
"""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, ClassVar

import jax
import numpy as np

from ladjax.data.types import N_LASER, EnvironmentState, Label, Observation, UserState

StepFn = Callable[[Any, Observation, Label | None], tuple[Any, Any]]


def set_realtime_priority(priority: int | None, tid: int = 0) -> tuple[int, Any] | None:
    """Put a thread (``tid``; 0: the calling one) under ``SCHED_FIFO`` at ``priority``;
    return what to restore (``None`` if not applied: no priority asked, not Linux, or not
    permitted)."""
    if priority is None or not hasattr(os, "sched_setscheduler"):
        return None
    try:
        old = (os.sched_getscheduler(tid), os.sched_getparam(tid))
        os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (PermissionError, OSError):
        return None
    return old


def restore_priority(old: tuple[int, Any] | None, tid: int = 0) -> None:
    if old is not None:
        try:
            os.sched_setscheduler(tid, old[0], old[1])
        except (PermissionError, OSError):
            pass


def set_process_threads_priority(
    priority: int | None, python_priority: int | None = None
) -> dict[int, tuple[int, Any]]:
    """Put every *other* thread of this process under ``SCHED_FIFO`` (Linux): native threads
    (XLA's CPU client and Eigen pools, which run a jitted call) at ``priority``, Python
    threads (they may hold the GIL) at ``python_priority`` (default ``priority``).

    Without it XLA's threads compete at normal priority with every other process while the
    control loop waits for the step. Python threads must not sit *below* XLA's: one that is
    preempted while holding the GIL would stall the real-time loops for as long as XLA
    computes (priority inversion). Returns ``{tid: old}`` for
    :func:`restore_process_threads`.
    """
    done: dict[int, tuple[int, Any]] = {}
    if priority is None or not os.path.isdir("/proc/self/task"):
        return done
    me = threading.get_native_id()
    python = {t.native_id for t in threading.enumerate()}
    for name in os.listdir("/proc/self/task"):
        tid = int(name)
        if tid == me:
            continue
        prio = priority
        if tid in python and python_priority is not None:
            prio = python_priority
        old = set_realtime_priority(prio, tid)
        if old is not None:
            done[tid] = old
    return done


def restore_process_threads(old: dict[int, tuple[int, Any]]) -> None:
    for tid, o in old.items():
        restore_priority(o, tid)  # a thread that has ended is skipped


def exercise_step(step: StepFn, state: Any, n: int = 300, dtype=np.float32, seed: int = 0):
    """Run ``step`` ``n`` times from ``state`` on a synthetic stream that takes every branch
    of the LAD step: slowly wandering features (experts spawn, fill to capacity, delete,
    re-factorise), constant stretches (non-novel samples: projected updates), help in
    alternate blocks of 10 (both mixtures learn, SNGD steps and rebuilds after its
    warm-up), a non-finite observation, unlabelled steps. Returns the final state (discard
    it: it learned nothing real)."""
    rng = np.random.default_rng(seed)
    v, c, a = np.zeros(2), np.zeros(2), np.zeros(2)
    laser = np.full(N_LASER, 2.0)
    out = None
    for k in range(n):
        if (k // 25) % 4 != 3:  # every fourth block of 25 holds still
            v = np.clip(v + 0.05 * rng.normal(size=2), -1.0, 1.0)
            c = np.clip(c + 0.05 * rng.normal(size=2), -1.0, 1.0)
            a = np.clip(a + 0.05 * rng.normal(size=2), -1.0, 1.0)
            laser = np.clip(laser + 0.1 * rng.normal(size=N_LASER), 0.2, 4.0)
        las = np.full(N_LASER, np.nan) if k == n // 2 else laser
        obs = Observation(
            UserState(v.astype(dtype), c.astype(dtype)), EnvironmentState(las.astype(dtype))
        )
        label = None if k % 50 == 49 else Label(h=np.asarray((k // 10) % 2 == 0), a=a.astype(dtype))
        state, out = step(state, obs, label)
    jax.block_until_ready((state, out))
    return state


class GCMonitor:
    """Times every garbage collection (any thread) through ``gc.callbacks``."""

    def __init__(self) -> None:
        self.pauses: list[tuple[int, float]] = []
        self.total = 0.0
        self._t0 = 0.0

    def __call__(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            dt = time.perf_counter() - self._t0
            self.total += dt
            self.pauses.append((int(info.get("generation", -1)), dt))

    def __enter__(self) -> GCMonitor:
        gc.callbacks.append(self)
        return self

    def __exit__(self, *exc) -> None:
        if self in gc.callbacks:
            gc.callbacks.remove(self)

    def summary(self) -> dict[str, Any]:
        if not self.pauses:
            return {"collections": 0}
        ms = np.array([d for _, d in self.pauses]) * 1e3
        gens = [g for g, _ in self.pauses]
        return {
            "collections": len(ms),
            "by_generation": {str(g): gens.count(g) for g in sorted(set(gens))},
            "total_ms": float(ms.sum()),
            "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()),
        }


@dataclass
class LatencyStats:
    """Per-tick latencies [s] of the control loop and of the LAD step (``step``: dispatch to
    completion; ``dispatch``: the call's own time in the control thread), and the ticks that
    overran with what they spent their time on."""

    period: float
    loop: list[float] = field(default_factory=list)
    step: list[float] = field(default_factory=list)
    dispatch: list[float] = field(default_factory=list)
    lateness: list[float] = field(default_factory=list)
    late_outputs: int = 0
    overrun_ticks: list[dict[str, float]] = field(default_factory=list)

    @staticmethod
    def _pct(x: list[float]) -> dict[str, float]:
        if not x:
            return {"n": 0}
        a = np.asarray(x) * 1e3
        return {
            "n": int(a.size),
            "p50_ms": float(np.percentile(a, 50)),
            "p99_ms": float(np.percentile(a, 99)),
            "max_ms": float(a.max()),
            "mean_ms": float(a.mean()),
        }

    @property
    def overruns(self) -> int:
        """Ticks whose work took longer than the period, or that started a period late."""
        loop = np.asarray(self.loop)
        late = np.asarray(self.lateness) if self.lateness else np.zeros_like(loop)
        return int(np.sum((loop > self.period) | (late > self.period)))

    def note(
        self, tick: int, loop: float, late: float, in_step: float, in_gc: float, t: float = 0.0
    ) -> None:
        """Keep an overrunning tick: its loop time, lateness, and the time spent waiting for
        the step and in garbage collections during it [s]; ``t``: when it was due [s]."""
        if loop > self.period or late > self.period:
            self.overrun_ticks.append(
                {"tick": tick, "t": t, "loop": loop, "late": late, "step": in_step, "gc": in_gc}
            )

    def causes(self, force_loop_overruns: list[float] | None = None) -> dict[str, int]:
        """Overruns by cause: ``stall`` (woke up a period late while the force loop also fell
        a period behind: the whole process was held up - the OS, the hypervisor, or a thread
        holding the GIL), ``late`` (woke up a period late, alone), ``step`` (waiting for the
        LAD step made it overrun), ``gc`` (a collection did), ``other``."""
        out = {"stall": 0, "late": 0, "step": 0, "gc": 0, "other": 0}
        fl = np.asarray(force_loop_overruns or [], float)
        for t in self.overrun_ticks:
            if t["late"] > self.period:
                due = t.get("t", 0.0)
                both = fl.size and np.any((fl >= due) & (fl <= due + t["late"] + self.period))
                out["stall" if both else "late"] += 1
            elif t["step"] > 0 and t["loop"] - t["step"] <= self.period:
                out["step"] += 1
            elif t["gc"] > 0 and t["loop"] - t["gc"] <= self.period:
                out["gc"] += 1
            else:
                out["other"] += 1
        return out

    def summary(self, force_loop_overruns: list[float] | None = None) -> dict[str, Any]:
        return {
            "loop": self._pct(self.loop),
            "step": self._pct(self.step),
            "dispatch": self._pct(self.dispatch),
            "lateness": self._pct(self.lateness),
            "overruns": self.overruns,
            "overrun_causes": self.causes(force_loop_overruns),
            "late_outputs": self.late_outputs,
            "period_ms": self.period * 1e3,
        }


class StopSignal(KeyboardInterrupt):
    """A termination signal (``SIGTERM``, ``SIGHUP``) arrived: stop as on Ctrl-C.

    A :class:`KeyboardInterrupt`, so every path that stops the chair, records the fault and
    finishes the recording on Ctrl-C takes it too.

    Attributes:
        signum: the signal's number (a command exits with ``128 + signum``).
    """

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        self.name = signal.Signals(self.signum).name
        super().__init__(self.name)


class _Signals:
    """Process-wide state of :func:`safe_stop_signals` (signals reach the main thread only)."""

    depth = 0
    previous: ClassVar[dict[int, Any]] = {}
    received: int | None = None
    raised = False
    deferred = 0

    @classmethod
    def handler(cls, signum: int, frame: Any) -> None:
        if cls.received is None:
            cls.received = signum
        if cls.raised or cls.deferred:
            return  # one stop at a time; a stop being finished is not interrupted
        cls.raised = True
        raise StopSignal(signum)


STOP_SIGNALS = tuple(
    getattr(signal, name) for name in ("SIGTERM", "SIGHUP") if hasattr(signal, name)
)


@contextlib.contextmanager
def safe_stop_signals() -> Iterator[None]:
    """While inside, ``SIGTERM`` and ``SIGHUP`` raise :class:`StopSignal` in the main thread,
    once: the live loops then stop the chair (e-stop and zero velocity first), record the
    fault and finish the recording, as for Ctrl-C. Further signals during that stop are
    ignored. Nests; the previous handlers come back on leaving the outermost. Outside the
    main thread it does nothing (Python delivers signals to the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _Signals.depth == 0:
        _Signals.received, _Signals.raised, _Signals.deferred = None, False, 0
        _Signals.previous = {}
        for sig in STOP_SIGNALS:
            with contextlib.suppress(ValueError, OSError):
                _Signals.previous[sig] = signal.signal(sig, _Signals.handler)
    _Signals.depth += 1
    try:
        yield
    finally:
        _Signals.depth -= 1
        if _Signals.depth == 0:
            for sig, old in _Signals.previous.items():
                signal.signal(sig, old)
            _Signals.previous = {}


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Inside :func:`safe_stop_signals`: a stop signal arriving in this block (a clean
    shutdown that must finish) is held and raised as :class:`StopSignal` at its end."""
    _Signals.deferred += 1
    try:
        yield
    finally:
        _Signals.deferred -= 1
    if not _Signals.deferred and _Signals.received is not None and not _Signals.raised:
        _Signals.raised = True
        raise StopSignal(_Signals.received)
