"""The real-time runner: devices -> observation -> LAD step -> chair command, safely.

Two loops:

* the **force loop** (:class:`HapticLoop`, device rate, 1 kHz by default, its own thread on
  hardware): exchanges forces and samples with both haptic devices, runs the paired PD
  controllers and turns the demonstrator's button into ``h_t``;
* the **control loop** (:class:`Runner`, 100 Hz by default): checks that every input is
  fresh, feeds the LAD ``step`` at the learner's rate (10 Hz: every tenth control tick),
  chooses the chair command and hands it to the :class:`~ladjax.io.can.ChairLink`, whose
  watchdog stops the chair when anything goes stale.

The policy is any pure, jitted ``step(state, obs, label_or_None) -> (state, output)`` whose
``output`` has ``command`` ``(2,)`` [m/s, rad/s] and ``assist`` (bool) - an attribute or a key.
Modes: ``"demonstrate"`` (the step learns from the demonstrator's label; the human
demonstrator's command drives the chair while ``h_t``), ``"assist"`` (no labels; the step's
command drives the chair when it assists) and ``"manual"`` (the user alone; the step still
runs and is recorded).

Faults (stale command, lost heartbeat, vanished or silent device) stop the chair within one
control period, are recorded (and flushed) and, with ``stop_on_fault``, end the session.
Loop latency and the step's latency are kept for p50/p99 and overrun counts.
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import jax
import numpy as np

from ladjax.data.types import N_LASER, EnvironmentState, Label, Observation, UserState
from ladjax.data.validate import check_array
from ladjax.io.can.link import ChairLink
from ladjax.io.clock import Clock, ManualClock
from ladjax.io.falcon.device import DeviceLost, HapticDevice, HapticSample
from ladjax.io.haptics import ButtonToggle, CommandMap, PairedControllers
from ladjax.io.record import Recorder, state_digest

StepFn = Callable[[Any, Observation, Label | None], tuple[Any, Any]]


def set_realtime_priority(priority: int | None) -> tuple[int, Any] | None:
    """Put the calling thread under ``SCHED_FIFO`` at ``priority``; return what to restore
    (``None`` if not applied: no priority asked, not Linux, or not permitted)."""
    if priority is None or not hasattr(os, "sched_setscheduler"):
        return None
    try:
        old = (os.sched_getscheduler(0), os.sched_getparam(0))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (PermissionError, OSError):
        return None
    return old


def restore_priority(old: tuple[int, Any] | None) -> None:
    if old is not None:
        try:
            os.sched_setscheduler(0, old[0], old[1])
        except (PermissionError, OSError):
            pass


def output_field(output: Any, name: str) -> Any:
    """``output.name`` or ``output[name]`` (the step's output may be a NamedTuple or a dict)."""
    if isinstance(output, dict):
        return output[name]
    return getattr(output, name)


class HapticSnapshot(NamedTuple):
    """What the force loop last saw (read by the control loop).

    Attributes:
        time: when the force loop produced it [s].
        user: the user's device sample.
        demonstrator: the demonstrator's sample (``None`` without a demonstrator device).
        assist: ``h_t`` from the demonstrator's button.
        user_command: ``(2,)`` the user's command from the grip (after any impairment).
        demonstrator_command: ``(2,)`` the demonstrator's command (zeros without one).
        error: why a device failed (``None`` when both are alive).
    """

    time: float
    user: HapticSample
    demonstrator: HapticSample | None
    assist: bool
    user_command: np.ndarray
    demonstrator_command: np.ndarray
    error: str | None


class HapticLoop:
    """The force loop over a user device and an optional demonstrator device.

    Args:
        user: the user's haptic device.
        demonstrator: the demonstrator's device (``None``: no paired control).
        clock: session clock.
        controllers: the paired PD controllers (Table 2; ``limited_control`` for §6.1.2).
        user_map: grip -> user command (with the impairment's ``right_turn_limit``).
        demonstrator_map: grip -> demonstrator command (no impairment).
        toggle: the demonstrator's button -> ``h_t``.
        rate_hz: loop rate [Hz] when run as a thread.
        recorder: records ``/falcon/<name>`` and ``/haptics`` every ``record_every``-th tick,
            ``record_batch`` samples per message (columns: lists over the samples).
    """

    def __init__(
        self,
        user: HapticDevice,
        demonstrator: HapticDevice | None,
        clock: Clock,
        controllers: PairedControllers | None = None,
        user_map: CommandMap | None = None,
        demonstrator_map: CommandMap | None = None,
        toggle: ButtonToggle | None = None,
        rate_hz: float = 1000.0,
        recorder: Recorder | None = None,
        record_every: int = 1,
        record_batch: int = 10,
    ) -> None:
        self.user, self.demonstrator, self.clock = user, demonstrator, clock
        self.controllers = controllers if controllers is not None else PairedControllers()
        self.user_map = user_map if user_map is not None else CommandMap()
        self.demonstrator_map = demonstrator_map if demonstrator_map is not None else CommandMap()
        self.toggle = toggle if toggle is not None else ButtonToggle()
        self.rate_hz = float(rate_hz)
        self.recorder = recorder
        self.record_every = max(int(record_every), 1)
        self.record_batch = max(int(record_batch), 1)
        self._rows: dict[str, list[tuple]] = {}
        self.ticks = 0
        self.overruns = 0
        self._f_user = np.zeros(3)
        self._f_demo = np.zeros(3)
        self._lock = threading.Lock()
        self._snapshot: HapticSnapshot | None = None
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> None:
        self.user.open()
        if self.demonstrator is not None:
            self.demonstrator.open()

    def close(self) -> None:
        """Stop the thread, zero the forces and close the devices."""
        self.stop()
        self._flush_rows()
        for dev in (self.user, self.demonstrator):
            if dev is None:
                continue
            try:
                dev.exchange(np.zeros(3))
            except Exception:
                pass
            try:
                dev.close()
            except Exception:
                pass

    _COLUMNS: ClassVar[dict[str, tuple[str, ...]]] = {
        "falcon": ("t", "position", "encoders", "buttons", "homed", "fresh", "force"),
        "haptics": ("t", "assist", "target_user", "target_demonstrator", "kp_user"),
    }

    def _buffer(self, topic: str, now: float, *row) -> None:
        """Collect ``record_batch`` rows per message: one JSON message per 10 samples costs
        a tenth of the recorder's time, which the 1 kHz loop and the GIL notice."""
        buf = self._rows.setdefault(topic, [])
        buf.append(row)
        if len(buf) >= self.record_batch:
            self._flush_rows(topic)

    def _flush_rows(self, topic: str | None = None) -> None:
        if self.recorder is None:
            return
        for name in [topic] if topic is not None else list(self._rows):
            rows = self._rows.get(name)
            if not rows:
                continue
            cols = self._COLUMNS["haptics" if name == "/haptics" else "falcon"]
            self.recorder.write(
                name, rows[0][0], {c: [r[i] for r in rows] for i, c in enumerate(cols)}
            )
            self._rows[name] = []

    def snapshot(self) -> HapticSnapshot | None:
        with self._lock:
            return self._snapshot

    def tick(self) -> HapticSnapshot:
        """One force-loop period: exchange with both devices, run the controllers."""
        now = self.clock.now()
        if self._error is not None:
            snap = self._snapshot
            return snap  # type: ignore[return-value]
        try:
            su = self.user.exchange(self._f_user)
            sd = self.demonstrator.exchange(self._f_demo) if self.demonstrator is not None else None
        except DeviceLost as err:
            self._error = str(err)
            with self._lock:
                if self._snapshot is not None:
                    self._snapshot = self._snapshot._replace(error=self._error)
                else:
                    z = HapticSample(-np.inf, np.zeros(3), (0, 0, 0), 0, False, False)
                    self._snapshot = HapticSnapshot(
                        now, z, None, False, np.zeros(2), np.zeros(2), self._error
                    )
            if self.recorder is not None:
                self._flush_rows()
                self.recorder.write(
                    "/fault", now, {"kind": "device_lost", "detail": str(err)}, True
                )
            return self._snapshot  # type: ignore[return-value]
        assist = self.toggle(now, sd.buttons) if sd is not None else False
        c_d = sd.position if sd is not None else np.zeros(3)
        out = self.controllers(now, su.position, c_d, assist)
        self._f_user = out.force_user
        self._f_demo = out.force_demonstrator if sd is not None else np.zeros(3)
        u_cmd = self.user_map(su.position)
        d_cmd = self.demonstrator_map(sd.position) if sd is not None else np.zeros(2)
        snap = HapticSnapshot(now, su, sd, assist, u_cmd, d_cmd, None)
        with self._lock:
            self._snapshot = snap
        if self.recorder is not None and self.ticks % self.record_every == 0:
            for dev, smp, f in (
                (self.user, su, out.force_user),
                (self.demonstrator, sd, out.force_demonstrator),
            ):
                if smp is not None:
                    self._buffer(
                        f"/falcon/{dev.name}",
                        now,
                        smp.time,
                        smp.position,
                        list(smp.encoders),
                        smp.buttons,
                        smp.homed,
                        smp.fresh,
                        f,
                    )
            self._buffer(
                "/haptics", now, now, assist, out.target_user, out.target_demonstrator, out.kp_user
            )
        self.ticks += 1
        return snap

    def start(self, rt_priority: int | None = None) -> None:
        """Run :meth:`tick` at ``rate_hz`` on a thread (hardware and real-time sims),
        optionally under ``SCHED_FIFO`` at ``rt_priority``."""
        if self._thread is not None:
            return
        self._rt_priority = rt_priority
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="ladjax-force-loop", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        self.rt_applied = set_realtime_priority(getattr(self, "_rt_priority", None)) is not None
        period = 1.0 / self.rate_hz
        t_next = self.clock.now()
        while not self._stop.is_set():
            self.tick()
            t_next += period
            now = self.clock.now()
            if now > t_next + period:  # fell a whole period behind: skip, don't burst
                self.overruns += 1
                t_next = now
            self.clock.sleep_until(t_next)

    def stop(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=1.0)
            self._thread = None


@dataclass
class RunnerConfig:
    """Rates, timeouts and behaviour of the runner.

    Attributes:
        control_hz: control loop rate [Hz].
        learner_hz: LAD step rate [Hz] (``control_hz`` must be a multiple).
        command_timeout: the chair link's command timeout [s].
        device_timeout: a device sample older than this is a vanished device [s].
        mode: ``"demonstrate"``, ``"assist"`` or ``"manual"``.
        stop_on_fault: end the session at the first fault (the chair is stopped either way).
        digest_every: record the learner state's digest every this many steps (0: never).
        dtype: float dtype of the observations given to the step.
        laser_max_range: what a non-finite laser reading is replaced by [m] (counted).
        odometry_timeout: measured velocity older than this is a fault [s] (the heartbeat,
            not this, is the chair's liveness signal; this catches a silent odometry).
        rt_priority: in :meth:`Runner.run_realtime`, run the control loop (this priority) and
            the force loop (one higher) under ``SCHED_FIFO`` (Linux; needs CAP_SYS_NICE or
            an rtprio limit). ``None``: normal scheduling. Both loops sleep every period, so
            they cannot monopolise a core.
    """

    control_hz: float = 100.0
    learner_hz: float = 10.0
    command_timeout: float = 0.1
    device_timeout: float = 0.1
    mode: str = "demonstrate"
    stop_on_fault: bool = True
    digest_every: int = 1
    dtype: str = "float32"
    laser_max_range: float = 4.0
    odometry_timeout: float = 0.2
    rt_priority: int | None = None

    def __post_init__(self) -> None:
        if self.mode not in ("demonstrate", "assist", "manual"):
            raise ValueError(f"mode: expected demonstrate, assist or manual, got {self.mode!r}")
        ratio = self.control_hz / self.learner_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"control_hz ({self.control_hz}) must be a multiple of learner_hz "
                f"({self.learner_hz})"
            )


@dataclass
class LatencyStats:
    """Per-tick latencies [s] of the control loop and of the LAD step."""

    period: float
    loop: list[float] = field(default_factory=list)
    step: list[float] = field(default_factory=list)
    lateness: list[float] = field(default_factory=list)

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

    def summary(self) -> dict[str, Any]:
        return {
            "loop": self._pct(self.loop),
            "step": self._pct(self.step),
            "lateness": self._pct(self.lateness),
            "overruns": self.overruns,
            "period_ms": self.period * 1e3,
        }


class Runner:
    """The control loop (see the module docstring).

    Args:
        step: the jitted LAD step (or any function of the same protocol).
        state: the initial learner state.
        haptics: the force loop.
        link: the chair link (its watchdog and faults).
        laser: ``() -> (15,)`` current laser ranges [m].
        clock: session clock.
        config: rates, timeouts, mode.
        recorder: optional recorder for every stream.
        peripherals: callables ticked at the top of each control tick (simulated chair).
    """

    def __init__(
        self,
        step: StepFn,
        state: Any,
        haptics: HapticLoop,
        link: ChairLink,
        laser: Callable[[], np.ndarray],
        clock: Clock,
        config: RunnerConfig | None = None,
        recorder: Recorder | None = None,
        peripherals: tuple[Callable[[], None], ...] = (),
    ) -> None:
        self.step, self.state = step, state
        self.haptics, self.link, self.laser, self.clock = haptics, link, laser, clock
        self.config = config if config is not None else RunnerConfig()
        self.recorder = recorder
        self.peripherals = tuple(peripherals)
        self.stats = LatencyStats(1.0 / self.config.control_hz)
        self.ticks = 0
        self.steps = 0
        self.assisted_steps = 0
        self.labelled_help = 0
        self.output: Any = None
        self._t_output = -np.inf
        self._decim = round(self.config.control_hz / self.config.learner_hz)
        self._dtype = np.dtype(self.config.dtype)
        self.stopped = False
        self.laser_sanitized = 0
        self.switch_interval = 2e-4
        link.command_timeout = self.config.command_timeout
        if recorder is not None and link.on_frame is None:
            link.on_frame = self._record_frame

    def _record_frame(self, direction: str, msg, decoded) -> None:
        self.recorder.write(  # type: ignore[union-attr]
            f"/can/{direction}",
            self.clock.now(),
            {
                "id": msg.arbitration_id,
                "data": bytes(msg.data).hex(),
                "accepted": direction == "tx" or decoded is not None,
            },
        )

    def _fault(self, kind: str, detail: str) -> None:
        if not self.link.faulted:
            self.link.fault(kind, detail)

    def _learner_step(self, now: float, snap: HapticSnapshot) -> None:
        cfg, dt = self.config, self._dtype
        odo = self.link.odometry
        vel = np.zeros(2) if odo is None else odo.velocity
        laser = np.asarray(check_array("laser", self.laser(), (N_LASER,), units="[m]"), float)
        bad = ~np.isfinite(laser)
        if bad.any():  # no return reads the sensor's maximum range, never inf/NaN
            self.laser_sanitized += int(bad.sum())
            laser = np.where(bad, cfg.laser_max_range, laser)
        v32 = np.asarray(vel, dt)
        c32 = np.asarray(snap.user_command, dt)
        l32 = np.asarray(laser, dt)
        obs = Observation(UserState(v32, c32), EnvironmentState(l32))
        label = None
        labelled = cfg.mode == "demonstrate" and snap.demonstrator is not None
        a32 = np.asarray(snap.demonstrator_command, dt)
        if labelled:
            label = Label(h=np.asarray(bool(snap.assist)), a=a32)
            self.labelled_help += int(snap.assist)
        t0 = time.perf_counter()
        state, out = self.step(self.state, obs, label)
        jax.block_until_ready(out)
        self.stats.step.append(time.perf_counter() - t0)
        self.state, self.output, self._t_output = state, out, now
        k = self.steps
        self.steps += 1
        assist = bool(np.asarray(output_field(out, "assist")))
        self.assisted_steps += int(assist)
        rec = self.recorder
        if rec is not None:
            rec.write(
                "/learner/step",
                now,
                {
                    "k": k,
                    "t": now,
                    "dtype": dt.name,
                    "velocity": v32,
                    "command": c32,
                    "laser": l32,
                    "labelled": labelled,
                    "h": bool(snap.assist),
                    "a": a32,
                },
            )
            rec.write(
                "/policy/output",
                now,
                {
                    "k": k,
                    "command": np.asarray(output_field(out, "command"), float),
                    "assist": assist,
                },
            )
            rec.write("/laser", now, {"ranges": laser})
            if cfg.digest_every and k % cfg.digest_every == 0:
                rec.write("/learner/digest", now, lambda: {"k": k, "sha256": state_digest(state)})

    def tick(self) -> np.ndarray:
        """One control period at ``clock.now()``; returns the command sent to the chair."""
        t_start = time.perf_counter()
        for p in self.peripherals:
            p()
        now = self.clock.now()
        cfg = self.config
        snap = self.haptics.snapshot()
        if snap is None:
            self._fault("device_lost", "no haptic sample yet")
        elif snap.error is not None:
            self._fault("device_lost", snap.error)
        else:
            age_u = now - snap.user.time
            if age_u > cfg.device_timeout:
                self._fault(
                    "device_lost", f"{self.haptics.user.name}: no sample for {1e3 * age_u:.0f} ms"
                )
            odo = self.link.odometry
            if odo is not None and now - odo.time > cfg.odometry_timeout:
                self._fault("odometry_lost", f"no odometry for {1e3 * (now - odo.time):.0f} ms")
            if snap.demonstrator is not None and cfg.mode == "demonstrate":
                age_d = now - snap.demonstrator.time
                if age_d > cfg.device_timeout:
                    name = self.haptics.demonstrator.name  # type: ignore[union-attr]
                    self._fault("device_lost", f"{name}: no sample for {1e3 * age_d:.0f} ms")
        if snap is not None and snap.error is None and self.ticks % self._decim == 0:
            self._learner_step(now, snap)
        cmd = np.zeros(2)
        src = now
        if snap is not None and snap.error is None:
            src = snap.user.time
            cmd = snap.user_command
            if cfg.mode == "demonstrate" and snap.assist and snap.demonstrator is not None:
                cmd = snap.demonstrator_command
                src = min(src, snap.demonstrator.time)
            elif cfg.mode == "assist" and self.output is not None:
                if bool(np.asarray(output_field(self.output, "assist"))):
                    cmd = np.asarray(output_field(self.output, "command"), float)
                    # the step's command is valid for one learner period
                    src = min(src, self._t_output + 1.0 / cfg.learner_hz)
        self.link.set_command(cmd, src)
        sent = self.link.tick()
        if self.recorder is not None:
            u = snap.user_command if snap is not None else np.zeros(2)
            d = snap.demonstrator_command if snap is not None else np.zeros(2)
            h = bool(snap.assist) if snap is not None else False
            self.recorder.write("/user/command", now, {"user": u, "demonstrator": d, "h": h})
            self.recorder.write(
                "/chair/command", now, {"command": sent, "faulted": self.link.faulted}
            )
            if self.link.odometry is not None:
                o = self.link.odometry
                self.recorder.write("/chair/odometry", now, {"velocity": o.velocity, "t": o.time})
        if (
            self.link.faulted
            and self.recorder is not None
            and not getattr(self, "_fault_written", False)
        ):
            self._fault_written = True
            f = self.link.faults[0]
            self.recorder.write("/fault", f.time, {"kind": f.kind, "detail": f.detail}, flush=True)
        if self.link.faulted and cfg.stop_on_fault:
            self.stopped = True
        self.ticks += 1
        self.stats.loop.append(time.perf_counter() - t_start)
        return sent

    def warmup(self) -> None:
        """Compile the step for both call signatures (with and without a label) before the
        loops start, so the first live step is not a compile. The results are discarded."""
        if getattr(self, "_warm", False):
            return
        dt = self._dtype
        obs = Observation(
            UserState(np.zeros(2, dt), np.zeros(2, dt)), EnvironmentState(np.full(15, 4.0, dt))
        )
        labels = [None]
        if self.config.mode == "demonstrate":
            labels.append(Label(h=np.asarray(False), a=np.zeros(2, dt)))
        for label in labels:
            _, out = self.step(self.state, obs, label)
            # the first host transfers and conversions have one-off costs too
            np.asarray(output_field(out, "command"))
            bool(np.asarray(output_field(out, "assist")))
        check_array("laser", np.asarray(self.laser(), float), (N_LASER,), units="[m]")
        state_digest(self.state)
        self._warm = True

    def run_lockstep(self, duration: float, device_hz: float | None = None) -> None:
        """Simulated time: per control tick, advance a :class:`ManualClock` through the force
        loop's ticks, then run the control tick. Deterministic; as fast as the CPU allows."""
        if not isinstance(self.clock, ManualClock):
            raise TypeError("run_lockstep needs a ManualClock")
        dev_hz = self.haptics.rate_hz if device_hz is None else device_hz
        n_sub = max(round(dev_hz / self.config.control_hz), 1)
        period = 1.0 / self.config.control_hz
        n = round(duration * self.config.control_hz)
        self.warmup()
        t0 = self.clock.now()
        for i in range(n):
            if self.stopped:
                break
            for j in range(n_sub):
                self.clock.set(t0 + (i + (j + 1) / n_sub) * period)
                self.haptics.tick()
            self.tick()

    def run_realtime(
        self, duration: float, should_stop: Callable[[], bool] = lambda: False
    ) -> None:
        """Wall-clock time: the force loop on its own thread, the control loop here."""
        period = 1.0 / self.config.control_hz
        self.warmup()
        # the default 5 ms GIL switch interval would let one loop hold up the other for
        # half a control period
        switch = sys.getswitchinterval()
        sys.setswitchinterval(self.switch_interval)
        # everything allocated so far is long-lived: keep it out of the collector's scans
        gc.collect()
        gc.freeze()
        prio = self.config.rt_priority
        old_prio = set_realtime_priority(prio)
        self.rt_applied = old_prio is not None
        self.haptics.start(None if prio is None else prio + 1)
        if prio is not None and self.recorder is not None:
            self.recorder.set_thread_priority(max(prio - 1, 1))
        try:
            t0 = self.clock.now()
            # wait (up to a second) for the force loop's first sample
            while self.haptics.snapshot() is None and self.clock.now() - t0 < 1.0:
                self.clock.sleep_until(self.clock.now() + 1.0 / self.haptics.rate_hz)
            t_next = self.clock.now()
            t_end = t_next + duration
            while not self.stopped and not should_stop() and t_next < t_end:
                self.clock.sleep_until(t_next)
                self.stats.lateness.append(max(self.clock.now() - t_next, 0.0))
                self.tick()
                t_next += period
                now = self.clock.now()
                if now > t_next + period:
                    t_next = now
        finally:
            self.haptics.stop()
            sys.setswitchinterval(switch)
            restore_priority(old_prio)

    def summary(self) -> dict[str, Any]:
        """A short report of the session: steps, assistance, faults, discards, latency."""
        dev_stats = {self.haptics.user.name: self.haptics.user.stats.as_dict()}
        if self.haptics.demonstrator is not None:
            dev_stats[self.haptics.demonstrator.name] = self.haptics.demonstrator.stats.as_dict()
        return {
            "mode": self.config.mode,
            "control_ticks": self.ticks,
            "learner_steps": self.steps,
            "assisted_steps": self.assisted_steps,
            "demonstrated_help_steps": self.labelled_help,
            "faults": [f._asdict() for f in self.link.faults],
            "devices": dev_stats,
            "can_rx": self.link.rx.stats.as_dict(),
            "laser_sanitized": self.laser_sanitized,
            "rt_priority": self.config.rt_priority if getattr(self, "rt_applied", False) else None,
            "force_loop_ticks": self.haptics.ticks,
            "force_loop_overruns": self.haptics.overruns,
            "latency": self.stats.summary(),
        }

    def close(self) -> dict[str, Any]:
        """Clean shutdown: stop the chair, zero the forces, close devices and the recording.
        Returns :meth:`summary`."""
        self.haptics.close()
        self.link.close()
        summary = self.summary()
        summary["state_digest"] = state_digest(self.state)
        if self.recorder is not None:
            self.recorder.close(summary, self.clock.now())
        return summary
