"""The real-time runner on simulated devices with an injected clock: record/replay bitwise,
faults stop the chair within one control period, recordings stay readable, the CLI."""

from __future__ import annotations

import uuid
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from click.testing import CliRunner

from ladjax.data.types import features
from ladjax.io.falcon.sim import LinkFaults
from ladjax.io.record import haptic_samples, read_recording, replay, state_digest
from ladjax.io.runner import RunnerConfig
from ladjax.io.session import SimSessionConfig, build_sim_session, run_sim_session

PERIOD = 0.01


class MeanState(NamedTuple):
    n: jax.Array
    mean: jax.Array
    n_help: jax.Array
    mean_a: jax.Array


class Out(NamedTuple):
    command: jax.Array
    assist: jax.Array


def mean_init():
    return MeanState(
        jnp.zeros((), jnp.float32),
        jnp.zeros(19, jnp.float32),
        jnp.zeros((), jnp.float32),
        jnp.zeros(2, jnp.float32),
    )


@jax.jit
def mean_step(state, obs, label=None):
    """A stand-in LAD step: running means of the features and of the helped actions."""
    x = features(obs)
    n = state.n + 1
    mean = state.mean + (x - state.mean) / n
    n_help, mean_a = state.n_help, state.mean_a
    if label is not None:
        h = jnp.asarray(label.h, jnp.float32)
        n_help = n_help + h
        mean_a = mean_a + h * (label.a - mean_a) / jnp.maximum(n_help, 1.0)
    return MeanState(n, mean, n_help, mean_a), Out(obs.user.command, jnp.asarray(False))


@jax.jit
def always_assist(state, obs, label=None):
    return state + 1, {"command": jnp.array([0.1, -0.3], jnp.float32), "assist": jnp.asarray(True)}


def _cfg(tmp_path=None, duration=3.0, **kw):
    return SimSessionConfig(
        duration=duration,
        channel=f"runner-{uuid.uuid4().hex}",
        record=None if tmp_path is None else str(tmp_path / "s.mcap"),
        cycle=kw.pop("cycle", 2.0),
        record_devices_every=10,
        **kw,
    )


def _bitwise_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(
        np.asarray(x).dtype == np.asarray(y).dtype
        and np.asarray(x).tobytes() == np.asarray(y).tobytes()
        for x, y in zip(la, lb, strict=True)
    )


def _commands(rec):
    return [(t, np.asarray(p["command"])) for t, p in rec["/chair/command"]]


def test_record_then_replay_reproduces_the_state_bitwise(tmp_path):
    summary, runner, _ = run_sim_session(_cfg(tmp_path), step=mean_step, state=mean_init())
    assert summary["faults"] == [] and summary["learner_steps"] == 30
    assert summary["demonstrated_help_steps"] > 0  # the demonstrator took over
    rec = read_recording(tmp_path / "s.mcap")
    assert not rec.truncated and rec.summary()["learner_steps"] == 30
    res = replay(rec, mean_step, mean_init())
    assert res.n_steps == 30 and res.digests_checked == 30 and res.first_mismatch is None
    assert _bitwise_equal(res.state, runner.state)
    assert state_digest(res.state) == summary["state_digest"]
    # the check can fail: one changed input is caught at its step
    steps = rec.topics["/learner/step"]
    t, p = steps[17]
    bad = dict(p, laser=[p["laser"][0] - 0.01, *p["laser"][1:]])
    steps[17] = (t, bad)
    res = replay(rec, mean_step, mean_init())
    assert res.first_mismatch == 17 and not _bitwise_equal(res.state, runner.state)


def test_session_drives_the_chair_and_counts_nothing_bad(tmp_path):
    summary, _runner, chair = run_sim_session(_cfg(tmp_path), step=mean_step, state=mean_init())
    for dev in summary["devices"].values():
        assert dev["frames_bad"] == dev["dropped"] == dev["stale"] == 0
    assert (
        summary["can_rx"]["ok"] > 100 and sum(summary["can_rx"].values()) == summary["can_rx"]["ok"]
    )
    rec = read_recording(tmp_path / "s.mcap")
    cmds = np.array([c for _, c in _commands(rec)])
    assert cmds[:, 0].max() > 0.3  # the scripted user drove forward
    h = np.array([p["h"] for _, p in rec["/user/command"]])
    assert h.any() and not h.all()
    # clean shutdown: the chair got zero velocity and a shutdown e-stop
    assert chair.estop and np.all(chair.target == 0)


def test_isolated_device_faults_are_counted_not_fatal(tmp_path):
    faults = LinkFaults(
        drop={500, 900}, garbage={700}, corrupt={1100}, duplicate={1300}, late={1500}
    )
    summary, _, _ = run_sim_session(
        _cfg(tmp_path, user_faults=faults), step=mean_step, state=mean_init()
    )
    assert summary["faults"] == []
    u = summary["devices"]["user"]
    assert u["dropped"] == 5 and u["frames_bad"] >= 1 and u["stale"] == 2


def test_gap_longer_than_the_timeout_stops_the_chair(tmp_path):
    gap = set(range(1200, 1400))  # 200 exchanges at 1 kHz: 200 ms without a user frame
    summary, runner, _chair = run_sim_session(
        _cfg(tmp_path, user_faults=LinkFaults(drop=gap)), step=mean_step, state=mean_init()
    )
    assert [f["kind"] for f in summary["faults"]] == ["device_lost"]
    rec = read_recording(tmp_path / "s.mcap")
    samples = haptic_samples(rec, "user")
    # the last good sample time, then the first zero command within one period of the expiry
    t_last = max(s.time for s in samples if s.fresh and s.time < summary["faults"][0]["time"])
    cmds = _commands(rec)
    first_zero = next(t for t, c in cmds if t > t_last and not c.any())
    expiry = t_last + runner.config.device_timeout
    assert expiry < first_zero <= expiry + PERIOD + 1e-6
    assert all(c.any() for t, c in cmds if t_last < t < expiry)  # no false alarm before it
    assert rec.faults()[0]["kind"] == "device_lost"


def test_vanished_device_stops_the_chair_and_recording_survives_truncation(tmp_path):
    summary, _, _chair = run_sim_session(
        _cfg(tmp_path, duration=4.0, user_faults=LinkFaults(vanish_after=2000)),
        step=mean_step,
        state=mean_init(),
    )
    assert summary["faults"][0]["kind"] == "device_lost"
    path = tmp_path / "s.mcap"
    rec = read_recording(path)
    t_fault = rec.faults()[0]
    t_vanish = min(t for t, p in rec["/fault"])
    cmds = _commands(rec)
    first_zero = next(t for t, c in cmds if t >= t_vanish and not c.any())
    assert first_zero <= t_vanish + PERIOD + 1e-6
    assert summary["control_ticks"] < 400  # the session ended at the fault
    # a crash right after the fault: cut the file just after the fault's flush
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    for frac in (0.6, 0.8, 0.9):
        cut.write_bytes(data[: int(len(data) * frac)])
        r = read_recording(cut)
        assert r.truncated
        ks = [p["k"] for _, p in r["/learner/step"]]
        assert ks == list(range(len(ks))) and len(ks) > 5
        res = replay(r, mean_step, mean_init())
        assert res.first_mismatch is None
    assert t_fault["detail"]


def test_lost_chair_heartbeat_stops_the_session(tmp_path):
    summary, _, _ = run_sim_session(
        _cfg(tmp_path, chair_silent_after=1.0), step=mean_step, state=mean_init()
    )
    assert [f["kind"] for f in summary["faults"]] == ["heartbeat_lost"]
    assert 1.0 < summary["faults"][0]["time"] <= 1.0 + 0.1 + 2 * PERIOD


def test_assist_mode_applies_the_policy_command():
    cfg = _cfg(mode="assist", duration=1.0)
    summary, runner, _chair = run_sim_session(
        cfg, step=always_assist, state=jnp.zeros((), jnp.int32)
    )
    assert summary["faults"] == [] and summary["assisted_steps"] == summary["learner_steps"] == 10
    assert int(runner.state) == 10
    assert runner.link.sent_commands > 90


def test_runner_config_validation():
    with pytest.raises(ValueError, match="mode"):
        RunnerConfig(mode="auto")
    with pytest.raises(ValueError, match="multiple"):
        RunnerConfig(control_hz=100.0, learner_hz=30.0)


def test_realtime_session_runs_threads_and_shuts_down():
    cfg = _cfg(duration=0.3, realtime=True)
    summary, runner, _ = run_sim_session(cfg, step=mean_step, state=mean_init())
    assert summary["learner_steps"] >= 1 and summary["force_loop_ticks"] > 10
    assert runner.haptics._thread is None  # the force loop thread has stopped


def test_cli_run_record_replay(tmp_path):
    from ladjax.cli import main

    r = CliRunner().invoke(main, ["run", "--falcon", "sim", "--can", "virtual", "--duration", "1"])
    assert r.exit_code == 0, r.output
    assert "learner steps" in r.output and "faults: none" in r.output
    out = tmp_path / "r.mcap"
    r = CliRunner().invoke(main, ["record", "--duration", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    npz = tmp_path / "r.npz"
    r = CliRunner().invoke(main, ["replay", str(out), "--npz", str(npz)])
    assert r.exit_code == 0, r.output
    assert "bitwise identical" in r.output and npz.exists()
    from ladjax.data.demonstration import load_demonstrations

    assert load_demonstrations(npz).n_steps == 10


@pytest.mark.parametrize(
    "kw, kind",
    [
        ({"user_faults": LinkFaults(drop=set(range(1200, 1400)))}, "device_lost"),
        ({"demonstrator_faults": LinkFaults(vanish_after=1500)}, "device_lost"),
        ({"chair_silent_after": 1.2}, "heartbeat_lost"),
    ],
)
def test_recording_is_readable_up_to_the_fault_after_a_crash(tmp_path, kw, kind):
    cfg = _cfg(tmp_path, **kw)
    runner, chair = build_sim_session(cfg, step=mean_step, state=mean_init())
    runner.run_lockstep(cfg.duration)
    assert runner.link.faults[0].kind == kind
    offsets = list(runner.recorder.flush_offsets)
    runner.recorder._file.flush()
    data = (tmp_path / "s.mcap").read_bytes()  # the process "dies" here: no footer
    runner.link.bus.shutdown()
    chair.bus.shutdown()
    # the fault was flushed at once: the file up to the last flush holds it
    cut = tmp_path / "cut.mcap"
    for extra in (0, 7, 500):  # a clean cut, and cuts inside a partly written chunk
        cut.write_bytes(data[: offsets[-1] + extra][: len(data)])
        rec = read_recording(cut)
        assert rec.truncated and rec.faults() and rec.faults()[-1]["kind"] == kind
        ks = [p["k"] for _, p in rec["/learner/step"]]
        assert ks == list(range(len(ks))) and len(ks) >= 10
        assert replay(rec, mean_step, mean_init()).first_mismatch is None


def test_replay_device_drives_a_session_from_a_recording(tmp_path):
    from ladjax.io.falcon.replay import ReplayDevice

    cfg = _cfg(tmp_path, duration=2.0)
    cfg.record_devices_every = 1
    run_sim_session(cfg, step=mean_step, state=mean_init())
    samples = haptic_samples(tmp_path / "s.mcap", "user")
    assert len(samples) > 1900
    cfg2 = _cfg(duration=1.5, mode="manual")
    runner, chair = build_sim_session(cfg2, step=mean_step, state=mean_init())
    runner.haptics.user = ReplayDevice(samples, runner.clock, name="user")
    runner.haptics.user.open()
    runner.run_lockstep(cfg2.duration)
    summary = runner.close()
    runner.link.bus.shutdown()
    chair.bus.shutdown()
    assert summary["faults"] == [] and summary["learner_steps"] == 15
    assert chair.velocity[0] > 0.1  # the recorded user drives the chair again


def test_hardware_session_needs_the_users_firmware(tmp_path):
    from ladjax.io.can import virtual_bus
    from ladjax.io.falcon.device import DeviceUnavailable
    from ladjax.io.session import build_hardware_session

    bus = virtual_bus(f"hw-{uuid.uuid4().hex}")
    try:
        with pytest.raises(DeviceUnavailable, match="firmware"):
            build_hardware_session(
                mean_step,
                mean_init(),
                firmware=str(tmp_path / "none.bin"),
                laser=lambda: np.full(15, 4.0),
                bus=bus,
            )
    finally:
        bus.shutdown()


def test_hardware_session_wiring_with_simulated_transports(tmp_path):
    from ladjax.io.can import SimChair, virtual_bus
    from ladjax.io.clock import MonotonicClock
    from ladjax.io.falcon.sim import SimFirmware
    from ladjax.io.session import build_hardware_session

    ch = f"hw-{uuid.uuid4().hex}"
    host, chair_bus = virtual_bus(ch), virtual_bus(ch)
    clock = MonotonicClock()
    chair = SimChair(chair_bus, clock)
    runner = build_hardware_session(
        mean_step,
        mean_init(),
        firmware="unused",
        laser=chair.laser,
        bus=host,
        record=str(tmp_path / "hw.mcap"),
        transport_factory=lambda i: SimFirmware(clock),
    )
    runner.peripherals = (chair.tick,)
    runner.run_realtime(0.3)
    summary = runner.close()
    host.shutdown()
    chair_bus.shutdown()
    assert summary["learner_steps"] >= 1
    assert read_recording(tmp_path / "hw.mcap").summary() is not None


def test_bad_laser_is_caught_at_the_boundary_or_sanitised():
    runner, chair = build_sim_session(_cfg(duration=0.5), step=mean_step, state=mean_init())
    try:
        runner.warmup()
        readings = iter([np.full(15, np.inf), np.r_[np.nan, np.ones(14)]])
        runner.laser = lambda: next(readings)
        runner.run_lockstep(0.2)
        assert runner.laser_sanitized == 16 and not runner.link.faults
        runner.laser = lambda: np.ones(14)
        runner.stopped = False
        with pytest.raises(ValueError, match=r"laser: expected shape \(\.\.\., 15\)"):
            runner.run_lockstep(0.1)
    finally:
        runner.close()
        runner.link.bus.shutdown()
        chair.bus.shutdown()
