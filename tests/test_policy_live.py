"""``ladjax.policy.live``: the same step on a packed state, one vector in and one out."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ladjax import data, policy
from ladjax.data import EnvironmentState, Label, Observation, UserState

SMALL = dict(capacity=12, k_max=3, tau=4)
_MODELS: dict = {}


def _obs(i, dtype=np.float32, assistant=False):
    r = np.random.default_rng(i)
    return Observation(
        UserState(r.normal(size=2).astype(dtype), r.normal(size=2).astype(dtype)),
        EnvironmentState(r.uniform(0.5, 4, size=15).astype(dtype)),
        data.AssistantState(r.normal(size=2).astype(dtype)) if assistant else None,
    )


def _models(dtype, **changes):
    """One (model, live model) pair per setting, shared by the examples (one compile each)."""
    key = (np.dtype(dtype).name, tuple(sorted(changes.items())))
    if key not in _MODELS:
        model = policy.lad(donate=True, **SMALL, **changes)
        _MODELS[key] = model, policy.live(model, dtype)
    return _MODELS[key]


def _copy(tree):
    return jax.tree_util.tree_map(lambda a: jnp.array(a, copy=True), tree)


def _assert_same(tree_state, tree_out, live, packed, live_out):
    for a, b in zip(
        jax.tree_util.tree_leaves(tree_state),
        jax.tree_util.tree_leaves(live.unpack(packed)),
        strict=True,
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for field in policy.PolicyOutput._fields:
        want, got = np.asarray(getattr(tree_out, field)), getattr(live_out, field)
        assert np.asarray(got).dtype == want.dtype, field
        assert np.shape(got) == want.shape, field
        np.testing.assert_array_equal(got, want, err_msg=field)


_KINDS = st.lists(st.sampled_from(["help", "no-help", "none", "nan-obs", "nan-label"]), max_size=24)


def _check_bit_identical(kinds, dtype):
    model, live = _models(dtype)
    state = model.init(model.params(dtype))
    packed = live.pack(state)
    for i, kind in enumerate(kinds):
        obs = _obs(i % 7, dtype)
        if kind == "nan-obs":
            obs = obs._replace(environment=EnvironmentState(np.full(15, np.nan, dtype)))
        label = None
        if kind != "none":
            a = np.full(2, np.nan if kind == "nan-label" else 0.1 * (i % 5), dtype)
            label = Label(h=np.bool_(kind != "no-help"), a=a)
        state, out = model.step(state, obs, label)
        packed, live_out = live.step(packed, obs, label)
        _assert_same(state, out, live, packed, live_out)
    assert live.step._cache_size() <= 2


@given(kinds=_KINDS)
def test_live_step_is_bit_identical_to_the_model_step(kinds):
    _check_bit_identical(kinds, np.float32)


@pytest.mark.slow  # compiles both models' programs again in float64 (about 40 s from cold)
@given(kinds=_KINDS)
def test_live_step_is_bit_identical_to_the_model_step_in_float64(kinds):
    _check_bit_identical(kinds, np.float64)


@pytest.mark.slow  # compiles a second pair of models (d = 21)
def test_live_step_with_the_assistant_state_and_compiles_at_most_twice():
    model, live = _models(np.float32, with_assistant=True)
    state = model.init(model.params(np.float32))
    packed = live.pack(state)
    for i in range(8):
        obs = _obs(i, assistant=True)
        label = Label(h=np.bool_(i % 2), a=np.full(2, 0.2, np.float32)) if i % 3 else None
        state, out = model.step(state, obs, label)
        packed, live_out = live.step(packed, obs, label)
        _assert_same(state, out, live, packed, live_out)
    assert live.step._cache_size() == 2
    packed = packed._replace()  # a new tuple of the same arrays: no retrace
    for i in range(4):
        packed, _ = live.step(packed, _obs(i, assistant=True), Label(h=np.True_, a=np.ones(2)))
        packed, _ = live.step(packed, _obs(i, assistant=True))
    assert live.step._cache_size() == 2


def test_pack_copies_so_the_state_stays_valid_and_unpack_round_trips():
    model, live = _models(np.float32)
    state = model.init(model.params(np.float32))
    packed = live.pack(state)
    assert len(jax.tree_util.tree_leaves(packed)) < len(jax.tree_util.tree_leaves(state))
    label = Label(h=np.True_, a=np.ones(2, np.float32))
    packed, _ = live.step(packed, _obs(0), label)  # donates the packed copy, not ``state``
    again, _ = model.step(state, _obs(0), label)
    again, out = model.step(again, _obs(1))
    packed, live_out = live.step(packed, _obs(1))
    _assert_same(again, out, live, packed, live_out)
    round_trip = live.unpack(live.pack(again))
    assert jax.tree_util.tree_structure(round_trip) == jax.tree_util.tree_structure(again)
    jax.tree_util.tree_map(np.testing.assert_array_equal, round_trip, again)
    n = live.step._cache_size()
    packed = packed._replace()  # a new tuple of the same arrays: no retrace
    packed, _ = live.step(packed, _obs(3), label)
    packed, _ = live.step(packed, _obs(4))
    assert live.step._cache_size() == n <= 2
    assert "PackedState(large=[" in repr(packed)
    assert "LiveOutput(p_help=" in repr(live.step(packed, _obs(2))[1])


def test_learning_a_live_model_makes_it_assist_where_it_was_shown():
    # End to end on the host path: help inside a region, then assist there and not far away.
    model, live = _models(np.float32)
    packed = live.pack(model.init(model.params(np.float32)))
    inside = _obs(0)
    far = inside._replace(environment=EnvironmentState(inside.environment.laser + 30.0))
    for _ in range(30):
        packed, _ = live.step(
            packed, inside, Label(h=np.True_, a=np.array([0.3, -0.2], np.float32))
        )
    for _ in range(model.config.tau):
        packed, out = live.step(packed, inside)
    assert bool(out.assist) and out.p_help > 0.5
    np.testing.assert_allclose(out.command, [0.3, -0.2], atol=0.05)
    for _ in range(model.config.tau):
        packed, out = live.step(packed, far)
    assert not bool(out.assist)
    np.testing.assert_array_equal(out.command, far.user.command)
    assert out.policy_output()._fields == policy.PolicyOutput._fields


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda o: o._replace(user=o.user._replace(velocity=np.zeros(3))), "user.velocity"),
        (lambda o: o._replace(user=o.user._replace(command=None)), "user.command"),
        (lambda o: o._replace(environment=EnvironmentState(np.zeros(14))), "environment.laser"),
        (lambda o: o._replace(environment=EnvironmentState(["a"] * 15)), "environment.laser"),
        (lambda o: o._replace(environment=None), "observation.environment"),
        (lambda o: {"user": o.user}, "observation"),
        (lambda o: o._replace(assistant=data.AssistantState(np.zeros(2))), "observation.assistant"),
    ],
)
def test_bad_observations_are_rejected_naming_the_field(bad, match):
    model, live = _models(np.float32)
    packed = live.pack(model.init(model.params(np.float32)))
    with pytest.raises((ValueError, TypeError), match=match):
        live.step(packed, bad(_obs(0)))


def test_bad_labels_states_and_dtypes_are_rejected():
    model, live = _models(np.float32)
    packed = live.pack(model.init(model.params(np.float32)))
    with pytest.raises(ValueError, match="label.a"):
        live.step(packed, _obs(0), Label(h=np.True_, a=np.zeros(3)))
    with pytest.raises(ValueError, match="label.h"):
        live.step(packed, _obs(0), Label(h=np.ones(2, bool), a=np.zeros(2)))
    with pytest.raises(TypeError, match="label"):
        live.step(packed, _obs(0), (True, np.zeros(2)))
    with pytest.raises(ValueError, match="float32 LADState"):
        live.pack(model.init(model.params(np.float64)))
    with pytest.raises(ValueError, match="k_max=3"):
        live.pack(policy.lad(**{**SMALL, "k_max": 2}).init(model.params(np.float32)))
    with pytest.raises(TypeError, match="LADState"):
        live.pack(packed)
    with pytest.raises(TypeError, match="LADModel"):
        policy.live("lad")


def test_observation_vector_takes_lists_and_other_dtypes_like_the_model():
    o = _obs(3, np.float64)
    as_lists = Observation(
        UserState(o.user.velocity.tolist(), o.user.command.tolist()),
        EnvironmentState(o.environment.laser.tolist()),
    )
    want = np.concatenate([o.user.velocity, o.user.command, o.environment.laser]).astype(np.float32)
    for obs in (o, as_lists):
        got = data.observation_vector(obs, np.float32)
        assert got.dtype == np.float32 and got.shape == (19,)
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(
        data.label_vector(Label(h=True, a=[0.5, -1.0])), np.array([1.0, 0.5, -1.0], np.float32)
    )
