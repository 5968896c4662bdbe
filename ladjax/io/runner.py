"""The real-time runner: devices -> observation -> LAD step -> chair command, safely.

Two loops:

* the **force loop** (:class:`HapticLoop`, device rate, 1 kHz by default, its own thread on
  hardware): exchanges forces and samples with both haptic devices, runs the paired PD
  controllers and turns the demonstrator's button into ``h_t``;
* the **control loop** (:class:`Runner`, 100 Hz by default): checks that every input is
  fresh, feeds the LAD ``step`` at the learner's rate (10 Hz: every tenth control tick),
  chooses the chair command and hands it to the :class:`~ladjax.io.can.ChairLink`, whose
  watchdog stops the chair when anything goes stale.

The policy is the LAD model's jitted step (:func:`ladjax.policy.lad`; Table 1 by default),
or any pure, jitted ``step(state, obs, label_or_None) -> (state, output)`` whose ``output``
has ``command`` ``(2,)`` [m/s, rad/s] and ``assist`` (bool) - an attribute or a key.
Modes: ``"demonstrate"`` (the step learns from the demonstrator's label ``(h_t, a_t)``; the
human demonstrator's command drives the chair while ``h_t``), ``"assist"`` (no labels; the
step's command drives the chair when it assists) and ``"manual"`` (the user alone; the step
still runs and is recorded).

In wall-clock runs the step is *pipelined* (``RunnerConfig.pipeline``): the control tick
only dispatches it (JAX runs it asynchronously) and applies its output at the first tick
after it completes, so a slow step never holds up the 100 Hz loop or the watchdog; in
lockstep (simulated time) it completes within its tick, as before. Either way the recorded
inputs and the state sequence are identical, so replay is bitwise.

Faults (stale command, lost heartbeat, vanished or silent device) stop the chair within one
control period, are recorded (and flushed) and, with ``stop_on_fault``, end the session.
Loop latency, the step's latency, wake-up lateness and garbage-collector pauses are kept;
overruns are counted and attributed to the step, the collector or a late wake-up.
"""

from __future__ import annotations

import gc
import os
import queue
import sys
import threading
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import jax
import numpy as np

from ladjax.data.types import N_LASER, EnvironmentState, Label, Observation, UserState
from ladjax.data.validate import check_array
from ladjax.io.can.link import ChairLink
from ladjax.io.clock import Clock, ManualClock
from ladjax.io.digest import state_digest
from ladjax.io.falcon.device import DeviceLost, HapticDevice, HapticSample
from ladjax.io.haptics import ButtonToggle, CommandMap, PairedControllers
from ladjax.io.lad_model import lad_config_json, lad_model
from ladjax.io.mcap_write import Recorder
from ladjax.io.realtime import (
    GCMonitor,
    LatencyStats,
    StepFn,
    StopSignal,
    exercise_step,
    restore_priority,
    restore_process_threads,
    safe_stop_signals,
    set_process_threads_priority,
    set_realtime_priority,
)
from ladjax.policy import LADModel, LADState, count_experts, save_model

# the names users import from here (the helpers now live in ladjax.io.realtime / lad_model)
__all__ = [
    "GCMonitor",
    "HapticLoop",
    "HapticSnapshot",
    "LatencyStats",
    "Runner",
    "RunnerConfig",
    "StepFn",
    "StopSignal",
    "exercise_step",
    "lad_model",
    "output_field",
    "restore_priority",
    "restore_process_threads",
    "set_process_threads_priority",
    "set_realtime_priority",
]


_EXERCISED: weakref.WeakSet = weakref.WeakSet()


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
        self.overrun_times: list[float] = []
        self._f_user = np.zeros(3)
        self._f_demo = np.zeros(3)
        self._lock = threading.Lock()
        self._snapshot: HapticSnapshot | None = None
        self._error: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @classmethod
    def paired(
        cls,
        user: HapticDevice,
        demonstrator: HapticDevice | None,
        clock: Clock,
        *,
        limited: bool,
        recorder: Recorder | None = None,
        record_every: int = 1,
    ) -> HapticLoop:
        """The session's force loop: the paired PD controllers and the user's impairment.

        ``limited`` turns on the controllers' ``limited_control`` and caps the user's right
        turns at 0.15 of full command (the §6.1.2 impairment); the demonstrator's grip maps
        to a command unimpaired. Every session backend builds its loop this way, so the
        impairment is defined once.
        """
        return cls(
            user,
            demonstrator,
            clock,
            controllers=PairedControllers(limited_control=limited),
            user_map=CommandMap(right_turn_limit=0.15 if limited else None),
            demonstrator_map=CommandMap(),
            recorder=recorder,
            record_every=record_every,
        )

    def open(self) -> None:
        """Open both devices; if the demonstrator's fails, the user's is closed again."""
        self.user.open()
        if self.demonstrator is not None:
            try:
                self.demonstrator.open()
            except BaseException:
                try:
                    self.user.close()
                except Exception:
                    pass
                raise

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
                self.overrun_times.append(now)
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
        rt_priority: in :meth:`Runner.run_realtime`, run the control loop (this priority),
            the force loop (one higher), and the recorder and the process's other threads -
            XLA's, which run the step - (one lower) under ``SCHED_FIFO`` (Linux; needs
            CAP_SYS_NICE or an rtprio limit). ``None``: normal scheduling. The loops sleep
            every period and XLA's threads only run the step, so none can monopolise a core.
        pipeline: in :meth:`Runner.run_realtime`, dispatch the step without waiting for it
            and apply its output at the first control tick after it completes (at most one
            learner period later; the next step waits for it). ``False``: wait within the
            tick. Lockstep runs always wait (deterministic schedule).
        gc: Python's garbage collector during :meth:`Runner.run_realtime`: ``"freeze"``
            (collect, then freeze everything allocated before the loop so collections only
            scan what the loop allocates), ``"disable"`` (freeze, and no automatic
            collections until the loop ends; one collection then) or ``"default"``.
            Collection pauses are measured either way (``summary()["gc"]``).
        warmup_steps: before :meth:`Runner.run_realtime`, run a LAD step this many times on
            a throwaway state (:meth:`Runner.warmup`; once per step and process; 0: off).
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
    pipeline: bool = True
    gc: str = "freeze"
    warmup_steps: int = 300

    def with_mode(self, mode: str) -> RunnerConfig:
        """This config with ``mode`` set (itself when it already has that mode)."""
        if self.mode == mode:
            return self
        return RunnerConfig(**{**self.__dict__, "mode": mode})

    def __post_init__(self) -> None:
        if self.mode not in ("demonstrate", "assist", "manual"):
            raise ValueError(f"mode: expected demonstrate, assist or manual, got {self.mode!r}")
        if self.gc not in ("freeze", "disable", "default"):
            raise ValueError(f"gc: expected freeze, disable or default, got {self.gc!r}")
        ratio = self.control_hz / self.learner_hz
        if ratio < 1 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"control_hz ({self.control_hz}) must be a multiple of learner_hz "
                f"({self.learner_hz})"
            )


class _Pending(NamedTuple):
    """A dispatched step whose output the control loop has not applied yet."""

    k: int
    t_obs: float
    t_dispatch: float
    output: Any
    h: bool | None


class Runner:
    """The control loop (see the module docstring).

    Args:
        step: the policy: ``None`` (the LAD model with Table 1 settings), a
            :class:`~ladjax.policy.LADModel` (``ladjax.policy.lad(...)``), or any jitted step
            function of the same protocol.
        state: the initial learner state (``None``: an untrained model's ``init()``; required
            for a plain step function). A state loaded with :func:`ladjax.policy.load_model`
            assists from the start in ``"assist"`` mode.
        haptics: the force loop.
        link: the chair link (its watchdog and faults).
        laser: ``() -> (15,)`` current laser ranges [m].
        clock: session clock.
        config: rates, timeouts, mode.
        recorder: optional recorder for every stream.
        peripherals: callables ticked at the top of each control tick (simulated chair).

    Attributes:
        close_hooks: callables that :meth:`close` runs after the chair is stopped and
            before the recording is closed, e.g. shutting down a CAN bus the session opened.
    """

    def __init__(
        self,
        step: StepFn | LADModel | None,
        state: Any,
        haptics: HapticLoop,
        link: ChairLink,
        laser: Callable[[], np.ndarray],
        clock: Clock,
        config: RunnerConfig | None = None,
        recorder: Recorder | None = None,
        peripherals: tuple[Callable[[], None], ...] = (),
    ) -> None:
        if step is None:
            step = lad_model()
        self.model: LADModel | None = step if isinstance(step, LADModel) else None
        if self.model is not None:
            step = self.model.step
            if state is None:
                state = self.model.init()
        elif state is None:
            raise ValueError("state: a plain step function needs its initial state")
        self.step, self.state = step, state
        self.haptics, self.link, self.laser, self.clock = haptics, link, laser, clock
        self.config = config if config is not None else RunnerConfig()
        self.recorder = recorder
        self.peripherals = tuple(peripherals)
        self.stats = LatencyStats(1.0 / self.config.control_hz)
        self.gc = GCMonitor()
        self.ticks = 0
        self.steps = 0
        self.assisted_steps = 0
        self.labelled_help = 0
        self.labelled_steps = 0
        self.agreed_steps = 0
        self.output: Any = None
        self.output_assist = False
        self.output_command = np.zeros(2)
        self._t_output = -np.inf
        self._pending: _Pending | None = None
        self._pipelined = False
        self._waits: queue.SimpleQueue | None = None
        self._waiter: threading.Thread | None = None
        self._step_wait = 0.0
        self._decim = round(self.config.control_hz / self.config.learner_hz)
        self._dtype = np.dtype(self.config.dtype)
        self.stopped = False
        self.realtime = False
        self.close_hooks: list[Callable[[], None]] = []
        self._fault_written = False
        self.laser_sanitized = 0
        self.switch_interval = 2e-4
        link.command_timeout = self.config.command_timeout
        if recorder is not None and link.on_frame is None:
            link.on_frame = self._record_frame
        self.initial_digest = state_digest(self.state)
        if recorder is not None:
            recorder.write("/learner/model", clock.now(), self._model_record())

    def _model_record(self) -> dict[str, Any]:
        """What replay needs to rebuild the step: the LAD config and the initial state."""
        if self.model is None:
            name = getattr(self.step, "__name__", type(self.step).__name__)
            return {"policy": name, "initial_digest": self.initial_digest}
        return {
            "policy": "lad",
            "config": lad_config_json(self.model.config),
            "dtype": np.asarray(self.state.w_h).dtype.name,
            "initial_digest": self.initial_digest,
        }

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

    def _write_fault(self) -> None:
        """Record the session's first fault, flushed (once)."""
        if self.recorder is not None and not self._fault_written and self.link.faults:
            self._fault_written = True
            f = self.link.faults[0]
            self.recorder.write("/fault", f.time, {"kind": f.kind, "detail": f.detail}, flush=True)

    def _emergency_stop(self, err: BaseException) -> None:
        """A control loop died (an exception in a tick, Ctrl-C): stop the chair and record
        why, flushed. Every part is guarded, so the caller can re-raise ``err`` itself."""
        self.stopped = True
        del self.stats.lateness[len(self.stats.loop) :]  # the failed tick's, if it has one
        try:
            if self.link.faulted:
                self.link.close(repeats=1)  # zero velocity and an e-stop again
            elif isinstance(err, StopSignal):
                self.link.fault("signal", f"session stopped by {err.name}")
            else:
                self.link.fault("fault", f"control loop stopped by {err!r}")
        except Exception as stop_err:  # the chair's host-heartbeat watchdog stops it
            err.add_note(f"ladjax: sending the stop failed too: {stop_err!r}")
        try:
            self._write_fault()
        except Exception as rec_err:
            err.add_note(f"ladjax: recording the fault failed too: {rec_err!r}")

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
        if self._pending is not None:  # the previous step is still running: wait for it
            self.stats.late_outputs += 1
            self._apply_output(block=True)
        t0 = time.perf_counter()
        state, out = self.step(self.state, obs, label)
        t_dispatch = time.perf_counter() - t0
        self.stats.dispatch.append(t_dispatch)
        self._step_wait += t_dispatch
        k = self.steps
        self.steps += 1
        self.state = state
        self._pending = _Pending(k, now, t0, out, bool(snap.assist) if labelled else None)
        if self._waits is not None:
            self._waits.put((t0, out))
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
            rec.write("/laser", now, {"ranges": laser})
            if cfg.digest_every and k % cfg.digest_every == 0:
                # evaluated by the (threaded) recorder: it waits for the state, not the loop
                rec.write("/learner/digest", now, lambda: {"k": k, "sha256": state_digest(state)})
        if not self._pipelined:
            self._apply_output(block=True)

    @staticmethod
    def _ready(x: Any) -> bool:
        is_ready = getattr(x, "is_ready", None)
        return True if is_ready is None else bool(is_ready())

    def _apply_output(self, block: bool) -> None:
        """Take the pending step's output once it has completed (``block``: wait for it)."""
        p = self._pending
        if p is None:
            return
        assist_x = output_field(p.output, "assist")
        command_x = output_field(p.output, "command")
        if not block and not (self._ready(assist_x) and self._ready(command_x)):
            return
        t_wait = time.perf_counter()
        jax.block_until_ready(p.output)
        if self._waits is None:
            self.stats.step.append(time.perf_counter() - p.t_dispatch)
        assist = bool(np.asarray(assist_x))
        command = np.asarray(command_x, float)
        self._step_wait += time.perf_counter() - t_wait
        self._pending = None
        self.output, self._t_output = p.output, p.t_obs
        self.output_assist, self.output_command = assist, command
        self.assisted_steps += int(assist)
        if p.h is not None:
            self.labelled_steps += 1
            self.agreed_steps += int(assist == p.h)
        if self.recorder is not None:
            payload = {"k": p.k, "command": command, "assist": assist, "h": p.h}
            for name in ("p_help", "action_var", "action_noise"):
                try:
                    payload[name] = float(np.asarray(output_field(p.output, name)))
                except (AttributeError, KeyError, TypeError):
                    pass
            self.recorder.write("/policy/output", p.t_obs, payload)

    def _wait_steps(self) -> None:
        """Waiter thread (pipelined runs): time each step from dispatch to completion."""
        assert self._waits is not None
        while True:
            item = self._waits.get()
            if item is None:
                return
            t0, out = item
            jax.block_until_ready(out)
            self.stats.step.append(time.perf_counter() - t0)

    def tick(self) -> np.ndarray:
        """One control period at ``clock.now()``; returns the command sent to the chair."""
        t_start = time.perf_counter()
        gc0, self._step_wait = self.gc.total, 0.0
        for p in self.peripherals:
            p()
        now = self.clock.now()
        cfg = self.config
        self._apply_output(block=False)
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
            elif cfg.mode == "assist" and self.output is not None and self.output_assist:
                cmd = self.output_command
                # the step's command is valid for one learner period after its observation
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
        self._write_fault()
        if self.link.faulted and cfg.stop_on_fault:
            self.stopped = True
        loop = time.perf_counter() - t_start
        self.stats.loop.append(loop)
        late = self.stats.lateness[-1] if len(self.stats.lateness) > self.ticks else 0.0
        self.stats.note(self.ticks, loop, late, self._step_wait, self.gc.total - gc0, now - late)
        self.ticks += 1
        return sent

    def warmup(self, exercise: int = 0) -> None:
        """Compile the step for both call signatures (with and without a label) before the
        loops start, so the first live step is not a compile. The results are discarded.

        ``exercise``: in ``"demonstrate"`` mode, also run the step this many times from the
        state on a synthetic stream and discard the result (:func:`exercise_step`), once per
        step function and process. XLA:CPU initialises some kernels of a program (dots,
        factorisations) the first time they *execute*, so the first live step that takes a
        new branch of the LAD step (a first deletion, a first SNGD step, ...) would
        otherwise cost tens of ms more. (Without labels the step has no such branches.)
        """
        if not getattr(self, "_warm", False):
            dt = self._dtype
            obs = Observation(
                UserState(np.zeros(2, dt), np.zeros(2, dt)),
                EnvironmentState(np.full(15, 4.0, dt)),
            )
            labels = [None]
            if self.config.mode == "demonstrate":
                labels.append(Label(h=np.asarray(False), a=np.zeros(2, dt)))
            for label in labels:
                _, out = self.step(self.state, obs, label)
                # the first host transfers and conversions have one-off costs too
                np.asarray(output_field(out, "command"))
                bool(np.asarray(output_field(out, "assist")))
                self._ready(output_field(out, "assist"))
            check_array("laser", np.asarray(self.laser(), float), (N_LASER,), units="[m]")
            state_digest(self.state)
            self._warm = True
        learns = self.config.mode == "demonstrate"
        if exercise and learns and self.model is not None and self.step not in _EXERCISED:
            exercise_step(self.step, self.state, exercise, self._dtype)
            _EXERCISED.add(self.step)

    def run_lockstep(self, duration: float, device_hz: float | None = None) -> None:
        """Simulated time: per control tick, advance a :class:`ManualClock` through the force
        loop's ticks, then run the control tick. Deterministic; as fast as the CPU allows.
        ``SIGTERM``/``SIGHUP`` stop it as Ctrl-C does
        (:func:`~ladjax.io.realtime.safe_stop_signals`).
        """
        with safe_stop_signals():
            self._run_lockstep(duration, device_hz)

    def _warmup_or_stop(self, *args) -> None:
        try:
            self.warmup(*args)
        except BaseException as err:  # Ctrl-C or a signal during the warm-up: stop safely
            self._emergency_stop(err)
            raise

    def _run_lockstep(self, duration: float, device_hz: float | None) -> None:
        if not isinstance(self.clock, ManualClock):
            raise TypeError("run_lockstep needs a ManualClock")
        dev_hz = self.haptics.rate_hz if device_hz is None else device_hz
        n_sub = max(round(dev_hz / self.config.control_hz), 1)
        period = 1.0 / self.config.control_hz
        n = round(duration * self.config.control_hz)
        self._warmup_or_stop()
        t0 = self.clock.now()
        try:
            with self.gc:
                for i in range(n):
                    if self.stopped:
                        break
                    for j in range(n_sub):
                        self.clock.set(t0 + (i + (j + 1) / n_sub) * period)
                        self.haptics.tick()
                    self.tick()
        except BaseException as err:
            self._emergency_stop(err)
            raise

    def run_realtime(
        self, duration: float, should_stop: Callable[[], bool] = lambda: False
    ) -> None:
        """Wall-clock time: the force loop on its own thread, the control loop here.
        ``SIGTERM``/``SIGHUP`` stop it as Ctrl-C does
        (:func:`~ladjax.io.realtime.safe_stop_signals`).
        """
        with safe_stop_signals():
            self._run_realtime(duration, should_stop)

    def _run_realtime(self, duration: float, should_stop: Callable[[], bool]) -> None:
        cfg = self.config
        period = 1.0 / cfg.control_hz
        self._warmup_or_stop(cfg.warmup_steps)
        self.realtime = True
        # the default 5 ms GIL switch interval would let one loop hold up the other for
        # half a control period
        switch = sys.getswitchinterval()
        sys.setswitchinterval(self.switch_interval)
        if cfg.pipeline:
            self._pipelined = True
            self._waits = queue.SimpleQueue()
            self._waiter = threading.Thread(
                target=self._wait_steps, name="ladjax-step-waiter", daemon=True
            )
            self._waiter.start()
        prio = cfg.rt_priority
        # Python threads (the recorder, the waiter) just below the control loop, XLA's native
        # threads (they run the step) below them: no GIL holder is ever preempted by XLA
        old_threads = set_process_threads_priority(
            None if prio is None else max(prio - 2, 1), None if prio is None else max(prio - 1, 1)
        )
        old_prio = set_realtime_priority(prio)
        self.rt_applied = old_prio is not None
        gc_enabled = gc.isenabled()
        if cfg.gc != "default":
            # everything allocated so far is long-lived: keep it out of the collector's scans
            gc.collect()
            gc.freeze()
            if cfg.gc == "disable":
                gc.disable()
        self.haptics.start(None if prio is None else prio + 1)
        try:
            with self.gc:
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
                self._apply_output(block=True)
        except BaseException as err:
            self._emergency_stop(err)
            raise
        finally:
            self.haptics.stop()
            if self._waits is not None:
                self._waits.put(None)
                if self._waiter is not None:
                    self._waiter.join(timeout=5.0)
                self._waits, self._waiter = None, None
            self._pipelined = False
            if gc_enabled:
                gc.enable()
            if cfg.gc != "default":
                gc.unfreeze()
            sys.setswitchinterval(switch)
            restore_priority(old_prio)
            restore_process_threads(old_threads)

    def lad_summary(self) -> dict[str, Any] | None:
        """The LAD numbers of the session (``None`` if the state is not a LAD model's)."""
        s = self.state
        if not isinstance(s, LADState):
            return None
        n_when, n_how = count_experts(s)
        out = {
            "labelled_samples": int(s.n_labelled),
            "help_samples": int(s.n_help),
            "experts_when": int(n_when),
            "experts_how": int(n_how),
            "assisted_steps": self.assisted_steps,
            "steps_in_model": int(s.n_steps),
            "invalid_inputs": int(s.n_invalid),
        }
        if self.model is not None:
            out["k_max"] = self.model.config.k_max
            out["capacity"] = self.model.config.capacity
        if self.labelled_steps:
            # prequential: the step predicted h before learning from it
            out["agreement_with_demonstrator"] = self.agreed_steps / self.labelled_steps
        return out

    def save_model(self, path: str | os.PathLike) -> None:
        """Save the learned LAD model (config and state) with
        :func:`ladjax.policy.save_model`; reload it with :func:`ladjax.policy.load_model`."""
        if self.model is None:
            raise TypeError("save_model: this runner's step is not a ladjax.policy.LADModel")
        self._apply_output(block=True)
        save_model(path, self.model.config, self.state)

    def summary(self) -> dict[str, Any]:
        """A short report of the session: steps, assistance, faults, discards, latency."""
        self._apply_output(block=True)
        dev_stats = {self.haptics.user.name: self.haptics.user.stats.as_dict()}
        if self.haptics.demonstrator is not None:
            dev_stats[self.haptics.demonstrator.name] = self.haptics.demonstrator.stats.as_dict()
        out = {
            "mode": self.config.mode,
            "realtime": self.realtime,
            "control_ticks": self.ticks,
            "learner_steps": self.steps,
            "assisted_steps": self.assisted_steps,
            "demonstrated_help_steps": self.labelled_help,
            "faults": [f._asdict() for f in self.link.faults],
            "devices": dev_stats,
            "can_rx": self.link.rx.stats.as_dict(),
            "laser_sanitized": self.laser_sanitized,
            "rt_priority": self.config.rt_priority if getattr(self, "rt_applied", False) else None,
            "pipeline": self.config.pipeline and self.realtime,
            "force_loop_ticks": self.haptics.ticks,
            "force_loop_overruns": self.haptics.overruns,
            "latency": self.stats.summary(self.haptics.overrun_times),
            "gc": {"mode": self.config.gc, **self.gc.summary()},
        }
        lad_numbers = self.lad_summary()
        if lad_numbers is not None:
            out["lad"] = lad_numbers
        return out

    def close(self) -> dict[str, Any]:
        """Clean shutdown: stop the chair, zero the forces, close devices and the recording.
        Returns :meth:`summary`.

        Every part runs even when an earlier one fails (a CAN interface that went down, a
        device that vanished): the recording is always finished, with the summary or with
        the errors in its place. The first error is raised afterwards.
        """
        errors: list[BaseException] = []

        def attempt(fn, *args):
            try:
                return fn(*args)
            except Exception as err:
                errors.append(err)
                return None

        attempt(self.link.close)
        attempt(self.haptics.close)
        for hook in self.close_hooks:
            attempt(hook)
        summary = attempt(self.summary)
        if summary is not None:
            summary["state_digest"] = attempt(state_digest, self.state)
            summary["initial_digest"] = self.initial_digest
        summary = summary or {}
        if errors:
            summary["close_errors"] = [repr(e) for e in errors]
        if self.recorder is not None:
            attempt(self.recorder.close, summary, self.clock.now())
        if errors:
            raise errors[0]
        return summary
