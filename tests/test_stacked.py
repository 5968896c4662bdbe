"""The experts' packed storage (``ladjax.mixture.Stacked``) and what it must keep true."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ladjax import policy
from ladjax.data import EnvironmentState, Label, Observation, UserState
from ladjax.mixture import Layout, MixtureConfig, Stacked, unstacked
from ladjax.policy.experts import mixtures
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


@pytest.mark.parametrize("packed", [True, False], ids=["packed", "per-leaf"])
def test_learning_step_copies_no_expert_buffer(packed):
    """Every read of the experts is ordered before their in-place update, so the learning
    program copies no whole packed buffer (or, stored per leaf, no large stacked leaf). XLA
    did (1.5 MB a step at K_max = 10) while one prediction output was left out of the
    targets' dependencies, and while the int32 row of an updated expert was computed from
    float32 reads that the float32 write did not wait for. Paper sizes: XLA's fusion
    choices, and so the copies, depend on them."""
    cfg = policy.LADConfig(k_max=10, layout=Layout(pack_experts=packed))
    model = policy.lad(cfg, donate=True)
    state = model.init()
    obs = _obs(cfg)
    label = Label(h=np.bool_(True), a=np.zeros(2, np.float32))
    hlo = model.step.jitted.lower(state, obs, label).compile().as_text()
    experts = [b for m in (state.when, state.how) for b in jax.tree_util.tree_leaves(m.experts)]
    buffers = {tuple(np.shape(b)) for b in experts if packed or np.size(b) >= 1000}
    copied = {
        tuple(int(n) for n in dims.split(",") if n)
        for dims in re.findall(r"= \w+\[([\d,]*)\][^ ]* copy\(", hlo)
    }
    assert not (buffers & copied), f"the learning step copies expert buffers {buffers & copied}"


def test_leaves_and_rows_are_aligned():
    s = Stacked.pack(_tree())
    for f in s.layout.leaves:
        item = np.dtype(s.layout.dtypes[f.buffer]).itemsize
        assert (f.offset * item) % 128 == 0
    for b in s.buffers:
        assert (b.shape[-1] * b.dtype.itemsize) % 128 == 0
    np.testing.assert_array_equal(s.tree["a"], _tree()["a"])  # padding read as nothing


def _stream(cfg, n, seed=0):
    r = np.random.default_rng(seed)
    # laser ranges are distances: non-negative, or the model holds them as invalid
    obs = [
        Observation(UserState(f[0:2], f[2:4]), EnvironmentState(np.abs(f[4:])))
        for f in r.normal(size=(n, cfg.dim)).astype(np.float32)
    ]
    helps, actions = r.random(n) < 0.5, r.normal(size=(n, 2)).astype(np.float32)
    return obs, [Label(h=np.bool_(h), a=a) for h, a in zip(helps, actions, strict=True)]


def test_plain_and_packed_storage_agree(tmp_path):
    """``pack_experts`` changes how the experts are stored, not what the model computes:
    the same stream gives bit-identical states and outputs, and each saves and loads."""
    cfgs = [
        policy.LADConfig(k_max=3, capacity=6, layout=Layout(pack_experts=p)) for p in (True, False)
    ]
    obs, labels = _stream(cfgs[0], 60)
    results = []
    for cfg in cfgs:
        model = policy.lad(cfg)
        state = model.init()
        outs = []
        for i, (o, lab) in enumerate(zip(obs, labels, strict=True)):
            state, out = model.step(state, o, lab if i < 45 else None)
            outs.append(out)
        assert isinstance(state.when.experts, Stacked) is cfg.layout.pack_experts
        path = tmp_path / f"model_{cfg.layout.pack_experts}.npz"
        policy.save_model(path, cfg, state)
        _, loaded = policy.load_model(path)
        assert isinstance(loaded.when.experts, Stacked) is cfg.layout.pack_experts
        for a, b in zip(
            jax.tree_util.tree_leaves(unstacked(state)),
            jax.tree_util.tree_leaves(unstacked(loaded)),
            strict=True,
        ):
            np.testing.assert_array_equal(a, b)
        results.append((unstacked(state), outs))
    (s1, o1), (s2, o2) = results
    for a, b in zip(jax.tree_util.tree_leaves(s1), jax.tree_util.tree_leaves(s2), strict=True):
        np.testing.assert_array_equal(a, b)
    for a, b in zip(jax.tree_util.tree_leaves(o1), jax.tree_util.tree_leaves(o2), strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(policy.count_experts(state)[0]) >= 1


def test_sync_routing_stores_experts_as_the_config_says():
    packed = policy.LADConfig(k_max=3, capacity=5, adapt=False)
    plain = packed.replace(layout=Layout(pack_experts=False))
    (when_p, _), (when_q, _) = mixtures(packed), mixtures(plain)
    s = policy.init(packed).when
    assert isinstance(s.experts, Stacked)
    q = when_q.sync_routing(s)  # a packed state handed to a plain-storage mixture
    assert not isinstance(q.experts, Stacked)
    back = when_p.sync_routing(q)
    assert isinstance(back.experts, Stacked)
    for a, b in zip(
        jax.tree_util.tree_leaves(unstacked(s)),
        jax.tree_util.tree_leaves(unstacked(back)),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def test_pack_experts_must_be_a_bool():
    with pytest.raises(ValueError, match="pack_experts"):
        policy.LADConfig(layout=Layout(pack_experts="yes"))
    with pytest.raises(ValueError, match="pack_experts"):
        MixtureConfig(k_max=2, layout=Layout(pack_experts=1))
