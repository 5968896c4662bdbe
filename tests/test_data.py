"""ladjax.data: observation validation, window buffer, demonstrations and their files."""

import dataclasses
import os
import stat

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import backend_compiles

from ladjax import data
from ladjax.data import EnvironmentState, Label, Observation, UserState


def _obs(t=None, seed=0):
    r = np.random.default_rng(seed)
    lead = () if t is None else (t,)
    return data.observation(
        velocity=r.normal(size=(*lead, 2)),
        command=r.normal(size=(*lead, 2)),
        laser=r.uniform(0.1, 5.0, size=(*lead, 15)),
    )


def test_features_order_and_dim():
    obs = _obs()
    f = data.features(obs)
    assert f.shape == (19,) and data.feature_dim() == 19
    np.testing.assert_array_equal(f[:2], obs.user.velocity)
    np.testing.assert_array_equal(f[2:4], obs.user.command)
    np.testing.assert_array_equal(f[4:], obs.environment.laser)
    assert data.feature_names()[3] == "u_theta"
    with_a = obs._replace(assistant=data.AssistantState(command=jnp.ones(2)))
    assert data.features(with_a).shape == (21,)


@pytest.mark.parametrize(
    "field, bad, message",
    [
        ("velocity", np.zeros(3), "observation.user.velocity: expected shape (..., 2)"),
        ("command", np.zeros((4, 1)), "observation.user.command: expected shape (2,)"),
        (
            "laser",
            np.zeros(14),
            "observation.environment.laser: expected shape (15,) laser ranges [m]",
        ),
    ],
)
def test_observation_bad_shapes_name_the_field(field, bad, message):
    kwargs = dict(velocity=np.zeros(2), command=np.zeros(2), laser=np.ones(15))
    kwargs[field] = bad
    with pytest.raises(ValueError) as err:
        data.observation(**kwargs)
    assert message in str(err.value)


def test_observation_missing_and_wrong_types():
    with pytest.raises(ValueError, match="observation.user.command: missing"):
        data.validate_observation(
            Observation(UserState(jnp.zeros(2), None), data.EnvironmentState(jnp.ones(15)))
        )
    with pytest.raises(TypeError, match="observation: expected ladjax.data.Observation"):
        data.validate_observation({"user": None})
    with pytest.raises(TypeError, match="observation.user.velocity: expected a real floating"):
        data.observation(velocity=np.array(["a", "b"]), command=np.zeros(2), laser=np.ones(15))
    with pytest.raises(ValueError, match=r"observation.user.velocity: expected shape \(2, 2\)"):
        data.validate_observation(_obs(3), batch_shape=(2,))


def test_label_validation():
    data.validate_label(Label(h=jnp.array(True), a=jnp.zeros(2)))
    with pytest.raises(ValueError, match="label.a"):
        data.validate_label(Label(h=jnp.array(True), a=jnp.zeros(3)))
    with pytest.raises(ValueError, match="label.h"):
        data.validate_label(Label(h=jnp.zeros(2), a=jnp.zeros(2)))


def test_window_padding_ready_and_order():
    tau, d = 4, 3
    state = data.window_init(tau, d, jnp.float64)
    push = jax.jit(data.window_push)
    u = np.arange(6 * d, dtype=float).reshape(6, d)
    state, out = push(state, u[0])
    # Before tau inputs exist the older rows repeat the first input, and ready is false.
    np.testing.assert_array_equal(out.window, np.broadcast_to(u[0], (tau, d)))
    assert not out.ready and out.valid
    for t in range(1, 6):
        state, out = push(state, u[t])
        assert bool(out.ready) == (t + 1 >= tau)
    np.testing.assert_array_equal(out.window, u[2:6])  # oldest row first
    assert push._cache_size() == 1


def test_window_holds_last_value_on_nonfinite_input():
    state = data.window_init(3, 2, jnp.float64)
    state, _ = data.window_push(state, jnp.array([jnp.nan, 1.0]))  # nothing to hold yet
    assert int(state.count) == 0 and int(state.n_invalid) == 1
    state, _ = data.window_push(state, jnp.array([1.0, 2.0]))
    state, out = data.window_push(state, jnp.array([jnp.inf, 0.0]))
    assert not out.valid and int(state.n_invalid) == 2
    np.testing.assert_array_equal(out.window[-1], [1.0, 2.0])
    assert np.isfinite(out.window).all()


def test_windows_of_matches_pushes():
    u = np.random.default_rng(0).normal(size=(7, 2))
    w, ready = data.windows_of(jnp.asarray(u), 3)
    state = data.window_init(3, 2, jnp.float64)
    for t in range(7):
        state, out = data.window_push(state, u[t])
        np.testing.assert_array_equal(w[t], out.window)
        assert bool(ready[t]) == bool(out.ready)
    with pytest.raises(ValueError, match="u: expected shape"):
        data.window_push(state, jnp.zeros(3))


def _demo(t, seed=0):
    obs = _obs(t, seed)
    r = np.random.default_rng(seed + 1)
    label = Label(h=r.uniform(size=t) > 0.5, a=r.normal(size=(t, 2)))
    return data.demonstration(obs, label, metadata={"course": "fig3a", "seed": seed})


def test_demonstration_stack_pads_and_masks():
    a, b = _demo(5, 0), _demo(8, 1)
    s = data.stack_demonstrations([a, b])
    assert s.batch_shape == (2,) and s.n_steps == 8
    np.testing.assert_array_equal(s.mask[0], [True] * 5 + [False] * 3)
    # padded steps repeat the last real step and are never labelled "assist"
    np.testing.assert_array_equal(
        s.observation.user.velocity[0, 5:], np.repeat(a.observation.user.velocity[4:5], 3, 0)
    )
    assert not np.asarray(s.label.h[0, 5:]).any()
    assert s.meta["course"] == "fig3a" and "seed" not in s.meta
    assert s.meta["n_steps_each"] == (5, 8)
    assert s.inputs().shape == (2, 8, 19)
    first = s[0]
    assert first.batch_shape == () and first.n_steps == 8
    # a Demonstration is a pytree: it goes through jit unchanged
    out = jax.jit(lambda d: d)(s)
    assert out.meta == s.meta


def test_demonstration_save_load_round_trip(tmp_path):
    s = data.stack_demonstrations([_demo(5, 0), _demo(8, 1)])
    path = tmp_path / "demo.npz"
    data.save_demonstrations(path, s)
    back = data.load_demonstrations(path)
    assert back.meta == s.meta
    for x, y in zip(jax.tree_util.tree_leaves(back), jax.tree_util.tree_leaves(s), strict=True):
        np.testing.assert_array_equal(x, y)


def test_demonstration_truncated_or_foreign_file(tmp_path):
    s = _demo(6)
    path = tmp_path / "demo.npz"
    data.save_demonstrations(path, s)
    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="truncated or foreign"):
        data.load_demonstrations(tmp_path / "cut.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a ladjax demonstration"):
        data.load_demonstrations(tmp_path / "other.npz")
    with pytest.raises(FileNotFoundError):
        data.load_demonstrations(tmp_path / "missing.npz")


def test_demonstration_rejects_mismatched_shapes():
    obs = _obs(5)
    with pytest.raises(ValueError, match="label.a"):
        data.demonstration(obs, Label(h=np.zeros(5, bool), a=np.zeros((4, 2))))
    with pytest.raises(ValueError, match="mask"):
        data.demonstration(
            obs, Label(h=np.zeros(5, bool), a=np.zeros((5, 2))), mask=np.ones(4, bool)
        )
    with pytest.raises(TypeError, match="metadata"):
        data.demonstration(obs, Label(h=np.zeros(5, bool), a=np.zeros((5, 2))), metadata={"x": {}})
    assert dataclasses.is_dataclass(_demo(3))


def test_mackey_glass_is_chaotic_attractor():
    s = data.mackey_glass(2000)
    assert s.shape == (2000,) and np.isfinite(s).all()
    assert 0.2 < s.min() < 0.6 and 1.1 < s.max() < 1.5
    np.testing.assert_array_equal(s, data.mackey_glass(2000))  # deterministic
    noisy = data.mackey_glass(2000, noise_std=0.1, seed=3)
    assert 0.08 < np.std(noisy - s) < 0.12
    u, y = data.delay_embedding(s)
    np.testing.assert_array_equal(u[1:, 0], y[:-1, 0])


def test_padding_keeps_masked_gaps_and_every_real_step():
    # a recording compiled with a stale tick masked out mid-drive: steps 0, 1, 3, 4 are real
    d = _demo(5, 2)
    d = dataclasses.replace(d, mask=jnp.array([True, True, False, True, True]))
    p = data.pad_to(d, 8)
    np.testing.assert_array_equal(p.mask, [True, True, False, True, True, False, False, False])
    vel = np.asarray(d.observation.user.velocity)
    np.testing.assert_array_equal(p.observation.user.velocity[:5], vel)  # the last real one kept
    np.testing.assert_array_equal(p.observation.user.velocity[5:], np.repeat(vel[4:5], 3, 0))
    assert not np.asarray(p.label.h[5:]).any()
    s = data.stack_demonstrations([d, _demo(7, 3)])
    np.testing.assert_array_equal(s.mask[0], p.mask[:7])
    assert s.meta["n_steps_each"] == (4, 7)
    # trailing masked steps repeat the last real step, as before
    tail = dataclasses.replace(d, mask=jnp.array([True, True, True, False, False]))
    np.testing.assert_array_equal(
        data.pad_to(tail, 6).observation.user.velocity[3:], np.repeat(vel[2:3], 3, 0)
    )
    with pytest.raises(ValueError, match="no steps to pad from"):
        data.pad_to(jax.tree.map(lambda x: x[:0], d), 4)


def test_building_and_padding_demonstrations_of_new_lengths_compiles_nothing():
    # Eager jnp on host arrays compiles a small program per new shape (0.2-0.7 s a
    # demonstration on a CPU): a folder of recordings of different lengths paid it for each.
    def stream(n):
        rng = np.random.default_rng(n)
        obs = Observation(
            UserState(rng.normal(size=(n, 2)), rng.normal(size=(n, 2))),
            EnvironmentState(rng.uniform(0.2, 4.0, size=(n, 15))),
        )
        return obs, Label(h=rng.random(n) < 0.3, a=rng.normal(size=(n, 2)))

    with backend_compiles() as compiles:
        demos = [data.demonstration(*stream(n)) for n in (37, 53, 61)]
        padded = data.pad_to(demos[0], 71)
        stacked = data.stack_demonstrations(demos)
    assert compiles == []
    assert padded.n_steps == 71 and stacked.batch_shape == (3,)
    assert isinstance(stacked.mask, jax.Array) and stacked.observation.user.velocity.dtype == (
        jnp.result_type(float)
    )


def _stream(n, seed=0):
    rng = np.random.default_rng(seed)
    obs = Observation(
        UserState(rng.normal(size=(n, 2)), rng.normal(size=(n, 2))),
        EnvironmentState(rng.uniform(0.2, 4.0, size=(n, 15))),
    )
    return obs, Label(h=rng.random(n) < 0.3, a=rng.normal(size=(n, 2)))


def test_demonstration_values_that_shapes_cannot_catch(tmp_path):
    obs, lab = _stream(5)
    # astype(bool) read a NaN flag as "helped"; a demonstration has no unlabelled step
    for bad, shown in ((np.nan, "nan"), (0.3, "0.3"), (np.inf, "inf"), (2, "2")):
        h = np.array([0.0, bad, 1.0, 0.0, 1.0])
        with pytest.raises(
            ValueError, match=rf"label\.h: expected 0/1 \(the assist flag\), got {shown}"
        ):
            data.demonstration(obs, lab._replace(h=h))
    d = data.demonstration(obs, lab._replace(h=np.array([0.0, 1.0, 1.0, 0.0, 1.0])))
    np.testing.assert_array_equal(np.asarray(d.label.h), [False, True, True, False, True])
    with pytest.raises(ValueError, match="mask: expected 0/1"):
        data.demonstration(obs, lab, mask=np.full(5, 0.5))
    with pytest.raises(ValueError, match="time: expected finite"):
        data.demonstration(obs, lab, time=np.array([0, 0.1, np.nan, 0.3, 0.4]))
    with pytest.raises(ValueError, match="time: expected non-decreasing"):
        data.demonstration(obs, lab, time=np.array([0, 0.1, 0.05, 0.3, 0.4]))
    for rate in (0.0, -10.0, float("nan")):
        with pytest.raises(ValueError, match="rate_hz"):
            data.demonstration(obs, lab, rate_hz=rate)
    with pytest.raises(TypeError, match=r"metadata: keys must be str, got int"):
        data.demonstration(obs, lab, metadata={1: 2})
    with pytest.raises(TypeError, match="length: expected an int"):
        data.pad_to(data.demonstration(obs, lab), 8.0)


def test_demonstration_files_keep_their_metadata_and_the_users_umask(tmp_path):
    obs, lab = _stream(6)
    meta = {"pairs": ((1, 2), (3, 4)), "seed": np.int64(3), "gain": np.float32(0.5)}
    d = data.demonstration(obs, lab, metadata=meta)
    path = tmp_path / "d.npz"
    old = os.umask(0o022)
    try:
        data.save_demonstrations(path, d)
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o644  # not owner-only
    back = data.load_demonstrations(path)
    assert back.meta["pairs"] == ((1, 2), (3, 4)) and back.meta["seed"] == 3
    assert back.metadata == d.metadata


def test_stacking_refuses_mixed_rates_and_file_errors_name_the_file(tmp_path):
    a = data.demonstration(*_stream(5), rate_hz=10.0)
    b = data.demonstration(*_stream(5), rate_hz=20.0)
    with pytest.raises(ValueError, match=r"sample rates differ \(\[10\.0, 20\.0\] Hz\)"):
        data.stack_demonstrations([a, b])
    path = tmp_path / "bad.npz"
    data.save_demonstrations(path, a)
    with np.load(path) as z:
        arrays = dict(z)
    arrays["environment.laser"] = arrays["environment.laser"][:, :14]
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=r"bad\.npz: .*environment\.laser: expected shape"):
        data.load_demonstrations(path)
