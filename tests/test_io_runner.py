"""The real-time runner on simulated devices with an injected clock: the LAD model learns
from the demonstrator and assists after, record/replay is bitwise, faults stop the chair
within one control period, recordings stay readable, the CLI. Fault tests use a tiny
stand-in step (no compile of the LAD model)."""

from __future__ import annotations

import gc
import uuid
from typing import NamedTuple

import click
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from click.testing import CliRunner

from ladjax.data.types import features
from ladjax.io.falcon.sim import LinkFaults
from ladjax.io.record import haptic_samples, read_recording, replay, replay_lad, state_digest
from ladjax.io.runner import GCMonitor, LatencyStats, RunnerConfig, exercise_step, lad_model
from ladjax.io.session import SimSessionConfig, build_sim_session, run_sim_session
from ladjax.policy import LADConfig, LADState, load_model, save_model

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


# A small LAD model keeps compiles to one per process; the CLI tests ask for the same one.
# How-to-Help l_U = 0.5 rather than Table 1's 0.1: with 0.1 the regressor's action shrinks to
# zero as soon as the chair's measured velocity leaves the demonstrated one, which in closed
# loop stops the chair in the turn (see the README's I/O section).
SMALL = LADConfig().replace(k_max=4, capacity=10, how_l_user=0.5)
SMALL_CLI = ["--k-max", "4", "--capacity", "10", "--set", "how_l_user=0.5"]


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    """A recorded 12 s demonstration session in which the small LAD model learns: three hard
    right turns taken over by the demonstrator; 120 labelled samples, so SNGD steps too."""
    path = tmp_path_factory.mktemp("lad") / "demo.mcap"
    cfg = SimSessionConfig(
        duration=12.0,
        channel=f"runner-{uuid.uuid4().hex}",
        record=str(path),
        cycle=4.0,
        record_devices_every=10,
    )
    summary, runner, _ = run_sim_session(cfg, step=lad_model(SMALL))
    return summary, runner.state, path


def _assert_states_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)


def test_lad_session_learns_and_replays_bitwise(learned):
    summary, state, path = learned
    lad = summary["lad"]
    assert summary["faults"] == [] and summary["learner_steps"] == 120
    assert lad["labelled_samples"] == 120 and 0 < lad["help_samples"] < 60
    assert lad["agreement_with_demonstrator"] > 0.8  # prequential: predicted, then learned
    assert lad["help_samples"] == summary["demonstrated_help_steps"]
    assert lad["experts_when"] >= 1 and lad["experts_how"] >= 1
    assert int(jnp.sum(state.when.experts.opt.n_steps)) > 0  # the experts adapted (SNGD)
    # record, then replay through the same jitted step: every state leaf is identical
    rec = read_recording(path)
    res = replay_lad(rec, model=lad_model(SMALL))
    assert res.n_steps == 120 and res.digests_checked == 120 and res.first_mismatch is None
    _assert_states_equal(res.state, state)
    assert state_digest(res.state) == summary["state_digest"]
    # the recorded outputs are what the step gave
    outs = [p for _, p in rec["/policy/output"]]
    assert [p["k"] for p in outs] == list(range(120))
    assert [p["assist"] for p in outs] == [bool(o.assist) for o in res.outputs]
    p_help = [float(o.p_help) for o in res.outputs]
    np.testing.assert_array_equal([p["p_help"] for p in outs], p_help)
    # the check can fail: one changed input is caught at its step
    steps = rec.topics["/learner/step"]
    t, p = steps[37]
    steps[37] = (t, dict(p, laser=[p["laser"][0] - 0.01, *p["laser"][1:]]))
    res = replay_lad(rec, model=lad_model(SMALL))
    assert res.first_mismatch == 37
    with pytest.raises(AssertionError):
        _assert_states_equal(res.state, state)


def test_lad_model_assists_after_learning(learned, tmp_path):
    _, state, _ = learned
    cfg = _cfg(tmp_path, duration=8.0, mode="assist", cycle=4.0)
    summary, runner, _chair = run_sim_session(cfg, step=lad_model(SMALL), state=state)
    assert summary["faults"] == [] and summary["learner_steps"] == 80
    lad = summary["lad"]
    # no labels in assist mode: nothing more learned, but it takes over in the hard turns
    assert lad["labelled_samples"] == 120 and lad["steps_in_model"] == 200
    assert 0 < summary["assisted_steps"] < 40
    rec = read_recording(tmp_path / "s.mcap")
    outs = {p["k"]: p for _, p in rec["/policy/output"]}
    steps = [(t, p["k"]) for t, p in rec["/learner/step"]]
    cmds = dict(_commands(rec))
    for t, k in steps:  # at an assisted step the chair gets the policy's command
        if outs[k]["assist"]:
            np.testing.assert_allclose(cmds[t], outs[k]["command"], atol=1e-3)
    phase = np.array([t for t, _ in steps]) % cfg.cycle / cfg.cycle
    assisted = np.array([outs[k]["assist"] for _, k in steps])
    # the demonstrator took over from 5.5/12 to 8/12 of each cycle: so does the model, and it
    # lets go after the turn
    takeover = (phase > 5.5 / 12) & (phase < 8.0 / 12)
    straight = (phase < 5.0 / 12) | (phase > 8.5 / 12)
    assert assisted[takeover].mean() > 0.6 and not assisted[straight].any()
    # replay needs the learned state it started from
    with pytest.raises(ValueError, match="trained model"):
        replay_lad(rec, model=lad_model(SMALL))
    assert replay_lad(rec, state=state, model=lad_model(SMALL)).first_mismatch is None
    # save, load: the same model
    runner.save_model(tmp_path / "m.npz")
    config, loaded = load_model(tmp_path / "m.npz")
    assert config == SMALL
    _assert_states_equal(loaded, runner.state)


def test_pipelined_realtime_lad_session_replays_bitwise(tmp_path):
    cfg = _cfg(tmp_path, duration=1.0, realtime=True)
    assert cfg.runner.pipeline
    summary, runner, _ = run_sim_session(cfg, step=lad_model(SMALL))
    assert summary["learner_steps"] >= 5 and summary["pipeline"]
    assert summary["latency"]["step"]["n"] == summary["learner_steps"]
    assert set(summary["latency"]["overrun_causes"]) == {"stall", "late", "step", "gc", "other"}
    assert runner._waiter is None and runner._pending is None
    res = replay_lad(tmp_path / "s.mcap", model=lad_model(SMALL))
    assert res.n_steps == summary["learner_steps"] and res.first_mismatch is None
    _assert_states_equal(res.state, runner.state)


def test_warmup_stream_takes_the_lad_steps_branches():
    model = lad_model(SMALL)
    s = exercise_step(model.step, model.init(), 300)
    assert int(s.n_invalid) == 1 and int(s.n_labelled) == 300 - 6 - 1  # 6 unlabelled, 1 held
    for mix in (s.when, s.how):
        assert int(jnp.sum(mix.active)) >= 1
        assert int(jnp.max(mix.experts.gp.size)) == SMALL.capacity  # an expert filled up
        assert int(jnp.max(mix.experts.gp.n_seen)) > SMALL.capacity  # and went on: deletions
        assert int(jnp.sum(mix.experts.opt.n_steps)) > 0  # SNGD steps and rebuilds


def test_default_policy_is_the_table1_lad_model():
    from ladjax.commands.run import build_model

    model, state = build_model(None, None, None, None)  # what `ladjax run` uses by default
    assert model.config == LADConfig() and state is None
    assert build_model(None, 10, None, False)[0].config == LADConfig(k_max=10, adapt=False)
    assert build_model(None, None, None, None, ["how_l_user=0.5", "rebuild=sites"])[
        0
    ].config == LADConfig().replace(how_l_user=0.5, rebuild="sites")
    for word in ("False", "false"):  # Python's spelling too: "False" is a truthy string
        assert build_model(None, None, None, None, [f"adapt={word}"])[0].config.adapt is False
    with pytest.raises(click.BadParameter, match="k_max") as err:
        build_model(None, 0, None, None)
    assert err.value.param_hint == "--k-max"
    with pytest.raises(click.BadParameter, match="with_assistant: expected a bool") as err:
        build_model(None, None, None, None, ["with_assistant=yes"])
    assert err.value.param_hint == "--set"
    runner, chair = build_sim_session(_cfg(duration=0.1))
    try:
        assert runner.model is not None and runner.model.config == LADConfig()
        assert isinstance(runner.state, LADState) and int(runner.state.n_steps) == 0
    finally:
        runner.close()
        runner.link.bus.shutdown()
        chair.bus.shutdown()


def test_overruns_are_attributed():
    st = LatencyStats(0.01)
    st.note(0, 0.004, 0.0, 0.0, 0.0)  # on time: not kept
    st.note(1, 0.012, 0.0, 0.009, 0.0)  # waiting for the step
    st.note(2, 0.011, 0.0, 0.0, 0.003)  # a collection
    st.note(3, 0.002, 0.015, 0.0, 0.0, t=1.0)  # woke up late
    st.note(4, 0.030, 0.0, 0.001, 0.001)  # something else
    st.note(5, 0.001, 0.030, 0.0, 0.0, t=2.0)  # woke up late, and so did the force loop
    assert st.causes([2.02]) == {"stall": 1, "late": 1, "step": 1, "gc": 1, "other": 1}
    with GCMonitor() as mon:
        gc.collect()
    assert mon.summary()["collections"] >= 1 and mon.total > 0
    assert mon not in gc.callbacks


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


def test_cli_run_record_replay(learned, tmp_path):
    from ladjax.cli import main

    r = CliRunner().invoke(
        main,
        [
            "run",
            "--falcon",
            "sim",
            "--can",
            "virtual",
            "--duration",
            "1",
            *SMALL_CLI,
            "--save-model",
            str(tmp_path / "m.npz"),
        ],
    )
    assert r.exit_code == 0, r.output
    assert "learner steps" in r.output and "faults: none" in r.output
    assert "LAD (K_max 4, capacity 10): 10 labelled samples" in r.output
    assert "experts grown" in r.output and (tmp_path / "m.npz").exists()
    # assist with the fixture's learned model
    _, state, _ = learned
    save_model(tmp_path / "learned.npz", SMALL, state)
    r = CliRunner().invoke(
        main,
        ["run", "--mode", "assist", "--duration", "9", "--model", str(tmp_path / "learned.npz")],
    )
    assert r.exit_code == 0, r.output
    assert "120 labelled samples" in r.output and "assisted steps" in r.output
    n_assisted = int(r.output.split(" assisted)")[0].rsplit(", ", 1)[1])
    assert n_assisted > 0  # the hard turn (5-8 s of the 12 s cycle)
    # record (continuing from the learned model), replay bitwise, compile
    out = tmp_path / "r.mcap"
    r = CliRunner().invoke(
        main,
        ["record", "--duration", "1", "--model", str(tmp_path / "learned.npz"), "--out", str(out)],
    )
    assert r.exit_code == 0, r.output
    npz = tmp_path / "r.npz"
    r = CliRunner().invoke(main, ["replay", str(out), "--npz", str(npz)])
    assert r.exit_code != 0 and "--model" in r.output  # it needs the model it started from
    r = CliRunner().invoke(
        main,
        ["replay", str(out), "--model", str(tmp_path / "learned.npz"), "--npz", str(npz)],
    )
    assert r.exit_code == 0, r.output
    assert "bitwise identical" in r.output and "identical to the session's" in r.output
    assert "130 labelled samples" in r.output and npz.exists()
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
    # the process "dies" here: no footer, the data is in the partial file
    data = open(runner.recorder.partial_path, "rb").read()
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


class _BusDown(Exception):
    pass


def _spy_sends(runner):
    sent = []
    orig = runner.link._send
    runner.link._send = lambda name, sig: (sent.append((name, dict(sig))), orig(name, sig))[1]
    return sent


@pytest.mark.parametrize("realtime", [False, True])
def test_an_error_in_a_control_tick_stops_the_chair_and_is_recorded(tmp_path, realtime):
    cfg = _cfg(
        tmp_path,
        duration=3.0,
        cycle=12.0,
        realtime=realtime,
        runner=RunnerConfig(mode="demonstrate"),
    )
    runner, chair = build_sim_session(cfg, step=mean_step, state=mean_init())
    sent = _spy_sends(runner)
    t_fail = runner.clock.now() + 1.5

    def laser():  # e.g. a ROS subscriber that raises
        if runner.clock.now() > t_fail:
            raise RuntimeError("laser driver died")
        return chair.laser()

    runner.laser = laser
    try:
        with pytest.raises(RuntimeError, match="laser driver died"):
            if realtime:
                runner.run_realtime(3.0)
            else:
                runner.run_lockstep(3.0)
        moving = [s for n, s in sent if n == "VelocityCommand" and s["Cmd_Linear"] > 0.05]
        assert moving, "the chair never moved before the error"
        assert sent[-1] == ("VelocityCommand", {"Cmd_Linear": 0.0, "Cmd_Angular": 0.0})
        assert "EStop" in [n for n, _ in sent[-3:]]
        (fault,) = runner.link.faults
        assert fault.kind == "fault" and "laser driver died" in fault.detail
        summary = runner.close()
    finally:
        runner.link.bus.shutdown()
        chair.bus.shutdown()
    rec = read_recording(tmp_path / "s.mcap")
    assert [f["kind"] for f in rec.faults()] == ["fault"]
    assert not rec.truncated and rec.summary()["faults"] == summary["faults"]


def test_close_finishes_the_recording_when_the_can_interface_fails(tmp_path):
    runner, chair = build_sim_session(
        _cfg(tmp_path, duration=1.0), step=mean_step, state=mean_init()
    )
    try:
        runner.run_lockstep(1.0)

        def send(msg):
            raise _BusDown("CAN interface down (ENETDOWN)")

        runner.link.bus.send = send
        with pytest.raises(_BusDown):
            runner.close()
    finally:
        runner.link.bus.shutdown()
        chair.bus.shutdown()
    rec = read_recording(tmp_path / "s.mcap")
    assert not rec.truncated
    summary = rec.summary()
    assert summary["learner_steps"] == runner.steps and "ENETDOWN" in summary["close_errors"][0]


def test_hardware_session_shuts_down_the_bus_it_opened(monkeypatch):
    import can

    from ladjax.io.clock import MonotonicClock
    from ladjax.io.falcon.device import DeviceUnavailable
    from ladjax.io.falcon.sim import SimFirmware
    from ladjax.io.session import build_hardware_session

    created = []
    make_bus = can.Bus

    def spy_bus(*args, **kwargs):
        created.append(make_bus(*args, **kwargs))
        return created[-1]

    monkeypatch.setattr(can, "Bus", spy_bus)
    clock = MonotonicClock()
    user_open = {}

    class Missing:
        def open(self):
            raise DeviceUnavailable("demonstrator: no Falcon found")

    def transports(i):
        if i == 1:
            return Missing()
        t = SimFirmware(clock)
        opened, closed = t.open, t.close
        t.open = lambda: (user_open.update(now=True), opened())[1]
        t.close = lambda: (user_open.update(now=False), closed())[1]
        return t

    kw = dict(firmware="unused", laser=lambda: np.full(15, 4.0), can_interface="virtual")
    with pytest.raises(DeviceUnavailable):
        build_hardware_session(
            mean_step,
            mean_init(),
            can_channel=f"hw-{uuid.uuid4().hex}",
            transport_factory=transports,
            **kw,
        )
    assert user_open == {"now": False}  # the user's Falcon was opened, then closed again
    assert created[-1]._is_shutdown
    runner = build_hardware_session(
        mean_step,
        mean_init(),
        can_channel=f"hw-{uuid.uuid4().hex}",
        transport_factory=lambda i: SimFirmware(clock),
        **kw,
    )
    assert not created[-1]._is_shutdown
    runner.close()
    assert created[-1]._is_shutdown
