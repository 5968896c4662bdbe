"""Environment behaviour of ladjax.sim: laser vs MuJoCo C, impairment, demonstrator,
assist hook, batching, compile counts, collisions, demonstrations."""

from __future__ import annotations

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from ladjax.data.types import N_LASER, Observation  # noqa: E402
from ladjax.sim import (  # noqa: E402
    batched_rollout,
    cached_env,
    episode_params,
    load_rollout,
    randomized_params,
    rollout,
    save_rollout,
    to_demonstration,
)
from ladjax.sim import driver as drv  # noqa: E402
from ladjax.sim.wheelchair import LASER_MAX_RANGE  # noqa: E402

rollout_mod = importlib.import_module("ladjax.sim.rollout")
T = 520  # control steps of the shared rollouts (one compile each for batched and single)


@pytest.fixture(scope="module")
def env():
    return cached_env(course="fig3a")


@pytest.fixture(scope="module")
def demo_batch(env):
    params = randomized_params(4, 2, "demonstrator")
    return params, batched_rollout(env, params, T)


def _c_laser(env, pose):
    """Laser ranges from MuJoCo's C ``mj_ray`` along the model's laser sites at ``pose``."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:3] = pose
    mujoco.mj_forward(m, d)
    out = np.zeros(N_LASER)
    gid = np.zeros(1, np.int32)
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    for j in range(N_LASER):
        s = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"laser_{j:02d}")
        vec = d.site_xmat[s].reshape(3, 3)[:, 2].copy()
        dist = mujoco.mj_ray(m, d, d.site_xpos[s], vec, group, 1, env.chair_body, gid)
        out[j] = LASER_MAX_RANGE if dist < 0 else min(dist, LASER_MAX_RANGE)
    return out


def test_laser_equals_mujoco_c_mj_ray(env):
    rng = np.random.default_rng(0)
    line = env.course.line
    idx = rng.integers(0, len(line.s), 12)
    poses = np.concatenate(
        [
            line.points[idx] + rng.normal(0, 0.1, (12, 2)),
            (line.heading[idx] + rng.normal(0, 0.4, 12))[:, None],
        ],
        axis=1,
    )
    poses = np.concatenate([poses, [[3.1, 2.0, 1.0], [5.6, 1.0, -0.3]]])
    laser = jax.jit(jax.vmap(lambda p: env.laser(env.template, p)))(jnp.asarray(poses, jnp.float32))
    ref = np.stack([_c_laser(env, p) for p in np.asarray(poses, np.float32)])
    assert np.all(np.isfinite(np.asarray(laser)))
    assert np.abs(np.asarray(laser) - ref).max() <= 1e-4
    assert ref.min() > 0.05 and (ref < LASER_MAX_RANGE).any()


def test_laser_on_rollout_poses_equals_mj_ray(env):
    res = rollout(env, episode_params("impaired", seed=1), T)
    poses = np.asarray(res.records.pose)[::40]
    laser = np.asarray(res.records.observation.environment.laser)[::40]
    ref = np.stack([_c_laser(env, p) for p in poses])
    assert np.abs(laser - ref).max() <= 1e-4


def test_impairment_clamps_right_turns_only():
    cmds = jnp.array([[0.5, -0.5], [0.5, -0.1], [0.3, 0.5], [0.0, 0.0], [0.7, -0.15]])
    out = jax.vmap(lambda c: drv.impair(c, jnp.float32(0.15), jnp.array(True)))(cmds)
    np.testing.assert_allclose(out[:, 0], cmds[:, 0])
    np.testing.assert_allclose(out[:, 1], [-0.15, -0.1, 0.5, 0.0, -0.15], rtol=1e-6)
    off = jax.vmap(lambda c: drv.impair(c, jnp.float32(0.15), jnp.array(False)))(cmds)
    np.testing.assert_allclose(off, cmds)


def test_impaired_rollout_commands(env):
    res = rollout(env, episode_params("impaired", seed=2), T)
    u = np.asarray(res.records.observation.user.command)
    d = np.asarray(res.records.desired)
    assert u[:, 1].min() >= -0.15 - 1e-6
    assert d[:, 1].min() < -0.3  # the driver wanted a hard right turn ...
    right = d[:, 1] < -0.15
    np.testing.assert_allclose(u[~right], d[~right], atol=1e-6)  # ... only that was changed
    np.testing.assert_allclose(u[:, 0], d[:, 0], atol=1e-6)
    base = rollout(env, episode_params("baseline", seed=2), T)
    np.testing.assert_allclose(
        np.asarray(base.records.observation.user.command), np.asarray(base.records.desired)
    )
    # start_offset 0: the chair starts on the line, and its first lap is still timed
    first = float(np.asarray(rollout_mod.lap_times(base.final))[0])
    assert 30.0 < first < T * 0.1, first


def _zone_mask(env, progress, kinds):
    inside, _ = jax.vmap(lambda p: drv.zones(env, p))(jnp.asarray(progress).reshape(-1))
    sel = np.array([k in kinds for k in env.course.zone_kinds])
    return np.asarray(inside)[:, sel].any(axis=1).reshape(np.shape(progress))


@pytest.mark.parametrize("course,steps", [("fig3a", T), ("fig3b", 800)])
def test_demonstrator_assists_only_in_hard_right_zones(course, steps, demo_batch):
    env = cached_env(course=course)
    if course == "fig3a":
        res = demo_batch[1]
    else:
        res = batched_rollout(env, randomized_params(4, 2, "demonstrator"), steps)
    h = np.asarray(res.records.label.h)
    prog = np.asarray(res.records.progress)
    in_hard = _zone_mask(env, prog, {"hard_right"})
    in_other = _zone_mask(env, prog, {"soft_right", "left"})
    assert h.sum() > 20
    assert not np.any(h & ~in_hard)
    assert not np.any(h & in_other)
    # the soft right zones are driven (and turned right in), but never assisted
    in_soft = _zone_mask(env, prog, {"soft_right"})
    u = np.asarray(res.records.observation.user.command)
    assert in_soft.sum() > 5 and (u[..., 1][in_soft] < 0).any()
    # every hard right zone visited was assisted
    inside, _ = jax.vmap(jax.vmap(lambda p: drv.zones(env, p)))(jnp.asarray(prog))
    for z in np.flatnonzero(env.course.hard):
        visited = np.asarray(inside)[..., z]  # (B, T)
        assert visited.any()
        assert (h & visited).any(-1)[visited.any(-1)].all(), env.course.zone_names[z]
    # labels: the assistive action is the driver's unimpaired turn plus noise
    a = np.asarray(res.records.label.a)
    assert np.all(a[~h] == 0)
    assert a[h][:, 1].mean() < -0.3
    assert int(res.final.collisions.sum()) == 0


def test_batched_rollout_equals_single_rollouts(env, demo_batch):
    params, batch = demo_batch
    for i in range(2):
        p = jax.tree_util.tree_map(lambda x, i=i: x[i], params)
        one = rollout(env, p, T)
        np.testing.assert_allclose(
            np.asarray(batch.records.pose[i]), np.asarray(one.records.pose), atol=1e-5
        )
        np.testing.assert_allclose(
            np.asarray(batch.records.observation.environment.laser[i]),
            np.asarray(one.records.observation.environment.laser),
            atol=1e-5,
        )
        np.testing.assert_array_equal(
            np.asarray(batch.records.label.h[i]), np.asarray(one.records.label.h)
        )


def test_reset_step_and_rollout_compile_once(env):
    reset = jax.jit(env.reset)
    step = jax.jit(env.step)
    for cond, seed in (("baseline", 0), ("impaired", 1), ("demonstrator", 2)):
        st = reset(episode_params(cond, seed=seed, v_max=0.6 + 0.01 * seed, start_offset=0.1))
        for _ in range(2):
            st, _, _rec = step(st)
    assert reset._cache_size() == 1
    assert step._cache_size() == 1
    before = rollout_mod._batched._cache_size()
    for seed, cond in ((10, "baseline"), (11, "impaired"), (12, "demonstrator")):
        batched_rollout(env, randomized_params(seed, 2, cond, v_max_range=(0.5, 0.6)), T)
    assert rollout_mod._batched._cache_size() - before <= 1
    # the step is one program: its jaxpr does not depend on the condition's values
    s0 = reset(episode_params("baseline"))
    s1 = reset(episode_params("demonstrator", seed=5))
    j0 = jax.make_jaxpr(env.step)(s0)
    j1 = jax.make_jaxpr(env.step)(s1)
    assert str(j0) == str(j1)


def test_assist_hook_drives_assistance(env):
    def hook(count, obs: Observation):
        assert obs.environment.laser.shape == (N_LASER,)
        flag = obs.user.command[1] < -0.1  # take over on any clamped right turn
        return count + flag.astype(jnp.int32), flag, jnp.array([0.2, -0.5])

    res = batched_rollout(
        env, randomized_params(1, 2, "assisted"), 260, assist=hook, assist_state=jnp.int32(0)
    )
    h = np.asarray(res.records.label.h)
    u = np.asarray(res.records.observation.user.command)
    ex = np.asarray(res.records.executed)
    assert h.sum() > 5
    np.testing.assert_array_equal(h, u[..., 1] < -0.1)
    np.testing.assert_array_equal(np.asarray(res.assist_state), h.sum(-1))
    np.testing.assert_allclose(ex[h][:, 1], -0.5)
    assert (ex[h][:, 0] <= 0.2 + 1e-6).all()
    np.testing.assert_allclose(
        np.asarray(res.records.label.a)[h], np.tile([0.2, -0.5], (h.sum(), 1))
    )


def test_collision_detection(env):
    pts = env.course.line.points
    assert not bool(drv.footprint_hits(env, jnp.array([*pts[0], 0.0])))
    w = env.course.walls[4]  # the island bar
    assert bool(drv.footprint_hits(env, jnp.array([w[0], w[1] + 0.2, 0.3])))
    assert bool(drv.footprint_hits(env, jnp.array([w[0], w[1] - w[3] - 0.24, 0.0])))
    assert not bool(drv.footprint_hits(env, jnp.array([w[0], w[1] - w[3] - 0.26, 0.0])))

    def ram(s, obs):  # drive straight at 0.7 m/s, ignoring the course
        return s, jnp.array(True), jnp.array([0.7, 0.0])

    res = rollout(env, episode_params("assisted"), 80, assist=ram)
    # the safety layer stops the chair short of the wall
    assert int(res.final.collisions) == 0
    assert float(res.records.executed[-1, 0]) < 0.05


def test_demonstration_arrays_roundtrip(env, demo_batch, tmp_path):
    res = demo_batch[1]
    demo = to_demonstration(env, res, "demonstrator", {"seed": 4})
    assert demo.observation.user.velocity.shape == (2, T, 2)
    assert demo.observation.environment.laser.shape == (2, T, N_LASER)
    assert demo.inputs().shape == (2, T, 19)
    n_real = np.asarray(demo.mask).sum(-1)  # the lap (about 45 s) ends inside 52 s
    assert (n_real < T).all() and (n_real > 400).all()
    assert not np.asarray(demo.label.h)[~np.asarray(demo.mask)].any()
    assert demo.meta["course"] == "fig3a" and demo.meta["condition"] == "demonstrator"
    assert demo.meta["rate_hz"] == pytest.approx(10.0)
    path = tmp_path / "demo.npz"
    save_rollout(path, demo)
    back = load_rollout(path)
    assert back.meta == demo.meta
    for a, b in zip(jax.tree_util.tree_leaves(demo), jax.tree_util.tree_leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="condition"):
        to_demonstration(env, res, "nonsense")


def test_rollout_input_validation(env):
    with pytest.raises(ValueError, match="n_steps"):
        rollout(env, episode_params(), 0)
    with pytest.raises(ValueError, match="batched"):
        batched_rollout(env, episode_params(), 5)
    with pytest.raises(ValueError, match="unbatched"):
        rollout(env, randomized_params(0, 2), 5)
    with pytest.raises(ValueError, match=r"n_laps: at most SimConfig.max_laps = 3"):
        rollout(env, episode_params(n_laps=4), 5)
    with pytest.raises(ValueError, match=r"assist: the hook must return .* command \(3,\)"):
        rollout(
            env, episode_params(), 5, assist=lambda s, o: (s, True, jnp.zeros(3)), assist_state=0
        )
