"""API contract: one compile per shape, vmap over states, clear errors, non-finite samples."""

import inspect
import pickle
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import backend_compiles, compile_count

from ladjax import sogp
from ladjax.policy import sweeps

TAU, D, CAP = 4, 3, 6


def _xy(seed, n=None):
    r = np.random.default_rng(seed)
    shape = (TAU, D) if n is None else (n, TAU, D)
    return jnp.asarray(r.normal(size=shape), jnp.float32), jnp.asarray(
        r.normal(size=() if n is None else n), jnp.float32
    )


def test_update_compiles_once_across_values_and_eps():
    gp = sogp.regressor(CAP, TAU, D)
    update = jax.jit(gp.update)
    predict = jax.jit(gp.predict)
    for i, (ls, eps) in enumerate([(1.0, 1e-3), (0.5, 0.0), (2.0, 0.1), (1.3, 1e-5)]):
        state = gp.init(gp.params(lengthscale=ls, eps=eps, dtype=jnp.float32))
        for j in range(CAP + 3):  # through growth, full capacity and deletions
            state, _ = update(state, *_xy(10 * i + j))
        predict(state, _xy(99)[0])
    assert compile_count(update) == 1
    assert compile_count(predict) == 1


@pytest.mark.parametrize("make", [sogp.regressor, sogp.oiesgp_regressor, sogp.classifier])
def test_a_python_loop_of_unjitted_calls_compiles_once(make):
    # Called eagerly, the loops and branches inside an update would be compiled anew on every
    # call (about a second each, with memory that grows): the learner's functions are jitted,
    # and however a caller spells the inputs (numpy or JAX, float64 or int, scalar or (1,),
    # a Python, numpy or JAX step), they share one program.
    gp = make(CAP, TAU, D)
    oiesgp = make is sogp.oiesgp_regressor
    update = gp._programs.update if oiesgp else gp.update
    state = gp.init(gp.params(dtype=jnp.float32))
    x0, y0 = _xy(0)
    spellings = [
        (x0, y0, 0),
        (np.asarray(x0, np.float64), float(y0), np.int32(1)),
        (np.asarray(x0).tolist(), np.asarray([y0]), jnp.asarray(2)),
        (np.ones((TAU, D), np.int64), 1, np.int64(3)),
    ]
    for x, y, step in spellings:
        state, _ = gp.update(state, x, y, **({"step": step} if oiesgp else {}))
        gp.predict(state, x)
    predict = gp._programs.predict if oiesgp else gp.predict
    assert update._cache_size() == 1
    assert predict._cache_size() == 1
    steps = [(int, np.int32, jnp.asarray)[j % 3](4 + j) for j in range(CAP + 3)]
    with backend_compiles() as compiles:
        for j in range(CAP + 3):  # through growth, full capacity and deletions
            kw = {"step": steps[j]} if oiesgp else {}
            state, _ = gp.update(state, *_xy(10 + j), **kw)
            gp.predict(state, _xy(50 + j)[0])
    assert compiles == []
    assert int(state.gp.size if oiesgp else state.size) > 0
    # help() shows the call's own arguments, not those of the function with its config
    assert list(inspect.signature(gp.update).parameters)[:3] == ["state", "x", "y"]
    if oiesgp:
        with pytest.raises(ValueError, match="step: 2147483648 does not fit int32"):
            gp.update(state, x0, y0, step=np.int64(2**31))


def test_learners_pickle_and_importing_them_starts_no_backend():
    # jax.distributed.initialize() and XLA_FLAGS must still work after `import ladjax`
    code = (
        "import ladjax, ladjax.sogp, ladjax.mixture, ladjax.policy\n"
        "from jax._src import xla_bridge\n"
        "print(bool(xla_bridge._backends))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    x, y = _xy(0)
    for gp in (sogp.regressor(CAP, TAU, D), sogp.oiesgp_regressor(CAP, TAU, D)):
        state = gp.init(gp.params(dtype=jnp.float32))
        want, _ = gp.update(state, x, y)
        got, _ = pickle.loads(pickle.dumps(gp)).update(state, x, y)
        for a, b in zip(jax.tree.leaves(want), jax.tree.leaves(got), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # ladjax's own entry points pickle by name, like the functions they were
    assert pickle.loads(pickle.dumps(sweeps._sweep)) is sweeps._sweep


def test_hot_path_has_no_python_control_flow_on_values():
    gp = sogp.regressor(CAP, TAU, D)
    state = gp.init(gp.params(dtype=jnp.float32))
    jaxpr = jax.make_jaxpr(gp.update)(state, *_xy(0))
    prims = {e.primitive.name for e in jaxpr.jaxpr.eqns}
    assert "cond" in prims  # deletion and re-factorisation are branches, not Python ifs
    # two different states trace to the same program
    state2, _ = gp.update(state, *_xy(1))
    assert str(jax.make_jaxpr(gp.update)(state2, *_xy(2))) == str(jaxpr)


def test_vmap_over_states_equals_separate_runs():
    gp = sogp.regressor(CAP, TAU, D)
    noises = jnp.array([0.01, 0.05, 0.2], jnp.float64)
    eps = jnp.array([0.0, 1e-3, 0.05], jnp.float64)
    base = gp.params(dtype=jnp.float64)
    params = jax.vmap(lambda n, e: base._replace(log_noise=jnp.log(n), eps=e))(noises, eps)
    xs, ys = _xy(3, n=20)
    xs, ys = xs.astype(jnp.float64), ys.astype(jnp.float64)

    def run(p):
        return jax.lax.scan(lambda s, xy: (gp.update(s, *xy)[0], None), gp.init(p), (xs, ys))[0]

    batched = jax.jit(jax.vmap(run))(params)
    for i in range(3):
        single = jax.jit(run)(jax.tree_util.tree_map(lambda v, i=i: v[i], params))
        for a, b in zip(
            jax.tree_util.tree_leaves(single), jax.tree_util.tree_leaves(batched), strict=True
        ):
            np.testing.assert_allclose(np.asarray(b)[i], np.asarray(a), rtol=1e-10, atol=1e-12)


def test_nonfinite_sample_is_skipped_and_counted():
    gp = sogp.regressor(CAP, TAU, D)
    update = jax.jit(gp.update)
    state = gp.init(gp.params(dtype=jnp.float32))
    for j in range(4):
        state, _ = update(state, *_xy(j))
    x, y = _xy(7)
    for bad_x, bad_y in [
        (x.at[1, 2].set(jnp.nan), y),
        (x, jnp.float32(jnp.inf)),
        (x.at[0, 0].set(-jnp.inf), y),
    ]:
        new, info = update(state, bad_x, bad_y)
        assert bool(info.skipped) and not bool(info.full) and int(info.deleted) == -1
        assert int(new.n_skipped) == int(state.n_skipped) + 1
        for name in ("mean", "cov", "basis", "gram", "inv_sqrt", "active", "size"):
            np.testing.assert_array_equal(getattr(new, name), getattr(state, name), err_msg=name)
        state = new
    assert int(state.n_seen) == 7 and int(state.n_skipped) == 3


def test_nonfinite_class_label_is_skipped_not_read_as_negative():
    gp = sogp.classifier(CAP, TAU, D)
    update = jax.jit(gp.update)
    state = gp.init(gp.params(dtype=jnp.float32))
    x, _ = _xy(3)
    new, info = update(state, x, jnp.float32(jnp.nan))
    assert bool(info.skipped) and int(new.size) == 0 and int(new.n_skipped) == 1


def test_bad_inputs_raise_naming_the_argument():
    gp = sogp.regressor(CAP, TAU, D, n_outputs=2)
    state = gp.init(gp.params(dtype=jnp.float32))
    x, _ = _xy(0)
    with pytest.raises(ValueError, match=r"x: expected shape \(4, 3\)"):
        gp.update(state, jnp.zeros((TAU, D + 1)), jnp.zeros(2))
    with pytest.raises(ValueError, match=r"y: expected shape \(2,\)"):
        gp.update(state, x, jnp.zeros(3))
    with pytest.raises(TypeError, match="x: expected a real floating dtype"):
        gp.update(state, np.full((TAU, D), "a"), jnp.zeros(2))
    with pytest.raises(TypeError, match="x: expected a real floating dtype"):
        gp.update(state, jnp.zeros((TAU, D), jnp.complex64), jnp.zeros(2))
    with pytest.raises(ValueError, match=r"x: expected shape \(4, 3\)"):
        gp.predict(state, jnp.zeros((TAU + 1, D)))
    with pytest.raises(ValueError, match="noise"):
        gp.params(noise=0.0)
    with pytest.raises(ValueError, match="amplitude"):
        gp.params(amplitude=-1.0)
    with pytest.raises(ValueError, match="lengthscale"):
        gp.params(lengthscale=np.ones(D + 1))
    with pytest.raises(ValueError, match="eps"):
        gp.params(eps=-1e-3)
    with pytest.raises(ValueError, match=r"log_lengthscale: expected shape \(3,\)"):
        bad = gp.params()
        gp.init(bad._replace(kernel=bad.kernel._replace(log_lengthscale=jnp.zeros(5))))
    with pytest.raises(ValueError, match="finite"):
        bad = gp.params()
        gp.init(bad._replace(log_noise=jnp.asarray(jnp.nan)))
    with pytest.raises(ValueError, match="eps"):
        gp.init(gp.params()._replace(eps=jnp.asarray(-1.0)))
    # concrete hyper-parameters with a traced eps (e.g. zeroed inside jit) are checked, not
    # concretised
    some = gp.params()
    jax.jit(lambda e: gp.init(some._replace(eps=e)).mean)(jnp.asarray(0.0))
    with pytest.raises(ValueError, match="capacity"):
        sogp.regressor(0, TAU, D)
    with pytest.raises(ValueError, match="n_outputs"):
        sogp.SOGPConfig(5, TAU, D, n_outputs=2, likelihood="probit")
    with pytest.raises(ValueError, match="likelihood"):
        sogp.SOGPConfig(5, TAU, D, likelihood="poisson")


def test_capacity_never_exceeded_and_info_reports_updates():
    gp = sogp.regressor(CAP, TAU, D)
    state = gp.init(gp.params(eps=1e-3, dtype=jnp.float32))
    xs, ys = _xy(5, n=40)
    state, info = jax.jit(lambda s: jax.lax.scan(lambda s, xy: gp.update(s, *xy), s, (xs, ys)))(
        state
    )
    assert int(state.size) == CAP == int(state.active.sum())
    full = np.asarray(info.full)
    deleted = np.asarray(info.deleted)
    assert full[:CAP].all() and (deleted[:CAP] == -1).all()
    assert ((deleted >= 0) == (full & (np.arange(40) >= CAP))).all()
    assert np.all(np.asarray(info.novelty) >= 0) and np.all(np.asarray(info.var) > 0)


def test_first_sample_always_becomes_a_bv_even_with_huge_eps():
    gp = sogp.classifier(CAP, TAU, D)
    state, info = gp.update(gp.init(gp.params(eps=5.0, dtype=jnp.float32)), *_xy(0))
    assert bool(info.full) and int(state.size) == 1
    state, info = gp.update(state, *_xy(1))
    assert not bool(info.full) and int(state.size) == 1
