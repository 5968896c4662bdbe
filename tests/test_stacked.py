"""The experts' packed storage (``ladjax.mixture.Stacked``) and what it must keep true."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ladjax import policy
from ladjax.data import EnvironmentState, Label, Observation, UserState
from ladjax.mixture import Stacked, unstacked
from ladjax.sogp.state import SOGPState


def _tree(k=3):
    r = np.random.default_rng(0)
    return {
        "a": jnp.asarray(r.normal(size=(k, 4, 2)), jnp.float32),
        "b": jnp.asarray(r.integers(0, 9, size=(k,)), jnp.int32),
        "c": jnp.asarray(r.random((k, 5)) > 0.5),
        "d": jnp.asarray(r.normal(size=(k,)), jnp.float32),
    }


def test_pack_round_trip_and_one_buffer_per_dtype():
    t = _tree()
    s = Stacked.pack(t)
    assert len(jax.tree_util.tree_leaves(s)) == 3  # float32, int32, bool
    for name in t:
        np.testing.assert_array_equal(s.tree[name], t[name])
        assert s.tree[name].dtype == t[name].dtype


def test_take_and_put_touch_one_expert():
    t = _tree()
    s = Stacked.pack(t)
    one = s.take(1)
    for name in t:
        np.testing.assert_array_equal(one[name], t[name][1])
    new = jax.tree_util.tree_map(lambda a: a + 1 if a.dtype != bool else ~a, one)
    put = jax.jit(lambda s, k, e: s.put(k, e))(s, jnp.int32(1), new)
    for name in t:
        np.testing.assert_array_equal(put.tree[name][1], new[name])
        np.testing.assert_array_equal(put.tree[name][0], t[name][0])
        np.testing.assert_array_equal(put.tree[name][2], t[name][2])
    kept = s.put(1, new, where=False)
    for name in t:
        np.testing.assert_array_equal(kept.tree[name], t[name])


def test_attribute_access_reads_the_stacked_pytree():
    cfg = policy.LADConfig(k_max=4, capacity=5, adapt=False)
    state = policy.init(cfg)
    experts = state.how.experts
    assert isinstance(experts, Stacked)
    assert isinstance(experts.tree, SOGPState)
    assert experts.basis.shape == (4, cfg.capacity + 1, cfg.tau, cfg.dim)
    assert not hasattr(experts, "gp")  # a plain SOGP expert has no .gp
    with pytest.raises(AttributeError):
        experts.no_such_field


def test_vmap_and_tree_map_see_the_buffers():
    t = _tree()
    s = Stacked.pack(t)
    rev = jax.tree_util.tree_map(lambda a: a[::-1], s)  # reverses the experts
    np.testing.assert_array_equal(rev.tree["a"], t["a"][::-1])
    # two copies of the stack on a new leading axis, the second with its numbers doubled
    batched = jax.tree_util.tree_map(lambda a: jnp.stack([a, a if a.dtype == bool else 2 * a]), s)
    sums = jax.vmap(lambda e: e.take(0)["a"].sum())(batched)
    np.testing.assert_allclose(sums, [t["a"][0].sum(), 2 * t["a"][0].sum()], rtol=1e-6)


def test_wrong_expert_structure_is_rejected():
    s = Stacked.pack(_tree())
    with pytest.raises(ValueError, match="structure"):
        s.put(0, {"a": jnp.zeros((4, 2))})
    bad = dict(s.take(0), a=jnp.zeros((3, 2), jnp.float32))
    with pytest.raises(ValueError, match=r"float32\(4, 2\)"):
        s.put(0, bad)
    with pytest.raises(ValueError, match="leading shape"):
        Stacked.pack({"a": jnp.zeros((3, 2)), "b": jnp.zeros((4,))})


def test_unstacked_names_every_expert_leaf():
    cfg = policy.LADConfig(k_max=3, capacity=5)
    state = policy.init(cfg)
    names = {
        jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_leaves_with_path(unstacked(state))
    }
    assert ".when.experts.gp.basis" in names and ".how.experts.opt.average" in names
    assert len(jax.tree_util.tree_leaves(state)) < len(names)


def _obs(cfg):
    f = np.linspace(0.1, 1.0, cfg.dim).astype(np.float32)
    return Observation(UserState(f[0:2], f[2:4]), EnvironmentState(f[4:]))


def test_learning_step_copies_no_expert_buffer():
    """Every read of the experts is ordered before their in-place update, so the learning
    program copies no whole packed buffer. XLA did (1.5 MB a step at K_max = 10) while one
    prediction output was left out of the targets' dependencies, and while the int32 row of
    an updated expert was computed from float32 reads that the float32 write did not wait
    for. Paper sizes: XLA's fusion choices, and so the copies, depend on them."""
    cfg = policy.LADConfig(k_max=10)
    model = policy.lad(cfg, donate=True)
    state = model.init()
    obs = _obs(cfg)
    label = Label(h=np.bool_(True), a=np.zeros(2, np.float32))
    hlo = model.step.jitted.lower(state, obs, label).compile().as_text()
    buffers = {tuple(np.shape(b)) for m in (state.when, state.how) for b in m.experts.buffers}
    copied = {
        tuple(int(n) for n in dims.split(",") if n)
        for dims in re.findall(r"= \w+\[([\d,]*)\][^ ]* copy\(", hlo)
    }
    assert not (buffers & copied), f"the learning step copies expert buffers {buffers & copied}"
