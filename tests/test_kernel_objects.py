"""Kernels as objects: a Matérn-3/2 kernel written here works in the sparse online GP, the
OIESGP and the mixture; the string names are shorthands for the given kernel objects (the
same compiled programs)."""

import dataclasses
import re
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ladjax import kernels, mixture, sogp

N, TAU, D, CAP = 8, 3, 2, 10
SQRT3 = float(np.sqrt(3.0))


class MaternParams(NamedTuple):
    log_lengthscale: jax.Array  # (d,)
    log_amplitude: jax.Array  # ()


@dataclasses.dataclass(frozen=True)
class Matern32(kernels.Kernel):
    """Matérn-3/2 over the flattened window: ``s2 (1 + sqrt3 r) exp(-sqrt3 r)``."""

    def __call__(self, params, s1, s2):
        diff = (s1 - s2) * jnp.exp(-params.log_lengthscale)
        sq = jnp.sum(diff * diff, axis=(-2, -1))
        pos = sq > 0  # r's gradient at r = 0 is finite only through the double where
        r = jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
        return jnp.exp(params.log_amplitude) * (1.0 + SQRT3 * r) * jnp.exp(-SQRT3 * r)

    def init_params(self, *, dim, tau, lengthscale=1.0, amplitude=0.1, rho=1.01, dtype=None):
        dtype = jnp.result_type(float) if dtype is None else dtype
        ls = jnp.broadcast_to(jnp.asarray(lengthscale, dtype), (dim,))
        return MaternParams(jnp.log(ls), jnp.log(jnp.asarray(amplitude, dtype)))


MATERN = Matern32()


def matern_dense(params, a, b):
    """The same kernel written densely in numpy over flattened windows (the reference)."""
    ls = np.exp(np.asarray(params.log_lengthscale))
    da = (a[:, None] - b[None]) / ls
    r = np.sqrt(np.sum(da * da, axis=(-2, -1)))
    return np.exp(float(params.log_amplitude)) * (1 + SQRT3 * r) * np.exp(-SQRT3 * r)


def exact_gp(params, noise, x, y, xs):
    k = matern_dense(params, x, x) + noise * np.eye(len(x))
    ks = matern_dense(params, xs, x)
    mean = ks @ np.linalg.solve(k, y)
    var = np.exp(float(params.log_amplitude)) - np.sum(ks * np.linalg.solve(k, ks.T).T, axis=1)
    return mean, var


def _scan(update):
    return jax.jit(lambda s, xs, ys: jax.lax.scan(lambda c, xy: update(c, *xy), s, (xs, ys)))


REG = sogp.regressor(CAP, TAU, D, kernel=MATERN)
FIT = _scan(REG.update)
PREDICT = jax.jit(jax.vmap(REG.predict, in_axes=(None, 0)))


def test_the_kernel_is_a_valid_covariance():
    r = np.random.default_rng(0)
    x = jnp.asarray(r.normal(size=(12, TAU, D)))
    p = MATERN.init_params(dim=D, tau=TAU, lengthscale=0.7, amplitude=0.3, dtype=jnp.float64)
    k = np.asarray(kernels.gram(MATERN, p, x))
    np.testing.assert_allclose(np.diag(k), 0.3, rtol=1e-14)
    assert np.linalg.eigvalsh(k).min() > 0
    np.testing.assert_allclose(k, matern_dense(p, np.asarray(x), np.asarray(x)), rtol=1e-12)
    # the slot-last defaults agree with the kernel itself
    slot_last = jnp.moveaxis(x, 0, -1)
    np.testing.assert_allclose(MATERN.slot_gram(p, slot_last), k, rtol=1e-12)
    np.testing.assert_allclose(MATERN.slot_rows(p, slot_last, x[3]), k[:, 3], rtol=1e-12)


@given(st.integers(0, 2**31 - 1), st.floats(0.3, 2.0), st.floats(0.05, 1.0), st.floats(0.01, 0.5))
def test_online_regression_with_a_user_kernel_equals_the_batch_gp(seed, ls, amp, noise):
    r = np.random.default_rng(seed)
    x, y, xs = r.normal(size=(N, TAU, D)), r.normal(size=(N, 1)), r.normal(size=(5, TAU, D))
    params = REG.params(lengthscale=ls, amplitude=amp, noise=noise, eps=0.0, dtype=jnp.float64)
    state, info = FIT(REG.init(params), jnp.asarray(x), jnp.asarray(y))
    assert int(state.size) == N and bool(info.full.all())
    mean, var = exact_gp(params.kernel, noise, x, y, xs)
    pred = PREDICT(state, jnp.asarray(xs))
    np.testing.assert_allclose(pred.mean, mean, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(pred.var, var, rtol=1e-9, atol=1e-10)


def test_oiesgp_adapts_a_user_kernel_and_stays_exact_between_rebuilds():
    """eps = 0 and capacity >= n: every sample is a BV, so after the adaptation (SNGD steps,
    rebuilds) the posterior is the batch GP under the adapted hyper-parameters."""
    model = sogp.oiesgp_regressor(
        40, TAU, D, kernel=MATERN, sngd=sogp.SNGD(warmup=5, opt_interval=5)
    )
    r = np.random.default_rng(3)
    x = r.normal(size=(30, TAU, D))
    y = np.sin(x[:, -1, 0]) + 0.05 * r.normal(size=30)
    p = model.params(lengthscale=3.0, amplitude=0.2, noise=0.3, eps=0.0, dtype=jnp.float64)
    state, info = _scan(model.update)(model.init(p), jnp.asarray(x), jnp.asarray(y))
    assert int(state.opt.n_steps) >= 4 and np.all(np.isfinite(info.objective))
    moved = np.abs(np.asarray(state.gp.params.kernel.log_lengthscale) - np.log(3.0))
    assert moved.max() > 1e-3  # the length-scales did adapt
    xs = r.normal(size=(4, TAU, D))
    gp = state.gp
    mean, var = exact_gp(gp.params.kernel, float(jnp.exp(gp.params.log_noise)), x, y[:, None], xs)
    pred = jax.vmap(lambda s, q: model.predict(s, q), in_axes=(None, 0))(state, jnp.asarray(xs))
    np.testing.assert_allclose(pred.mean[:, 0], mean[:, 0], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(pred.var, var, rtol=1e-8, atol=1e-9)


@pytest.mark.parametrize("learner", ["sogp", "oiesgp", "classifier"])
def test_mixture_of_user_kernel_experts(learner):
    if learner == "sogp":
        gp = sogp.regressor(6, TAU, D, kernel=MATERN)
    elif learner == "oiesgp":
        gp = sogp.oiesgp_regressor(
            6, TAU, D, kernel=MATERN, sngd=sogp.SNGD(warmup=5, opt_interval=5)
        )
    else:
        gp = sogp.classifier(6, TAU, D, kernel=MATERN)
    r = np.random.default_rng(1)
    centres = np.array([[-3.0, 0.0], [3.0, 0.0], [0.0, 4.0]])
    which = r.integers(0, 3, size=60)
    xs = centres[which][:, None, :] + 0.3 * r.normal(size=(60, TAU, D))
    ys = np.sign(r.normal(size=60)) if learner == "classifier" else r.normal(size=60)
    ome = mixture.mixture(gp, k_max=5)  # on a CPU, routing uses the kernel's slot_rows
    params = gp.params(lengthscale=0.5, amplitude=0.2, noise=0.1, dtype=jnp.float64)
    state, _ = _scan(ome.update)(ome.init(params, w_gen=0.3), jnp.asarray(xs), jnp.asarray(ys))
    assert int(jnp.sum(state.active)) >= 3  # distant clusters got their own experts
    # the incremental kernel sums equal the ones recomputed with the user kernel
    np.testing.assert_allclose(state.bv_sum, ome.bv_sums(state), rtol=1e-9, atol=1e-12)
    _, d = ome.route(state, jnp.asarray(xs[0]))
    assert np.isfinite(np.asarray(d)[np.asarray(state.active)]).all()
    pred = ome.predict(state, jnp.asarray(xs[0]))
    assert np.isfinite(np.asarray(pred.mean)).all() and float(pred.var) > 0


def _stablehlo(f, *args):
    text = jax.jit(f).lower(*args).as_text()
    text = "\n".join(line for line in text.splitlines() if not line.startswith("#loc"))
    return re.sub(r" loc\([^()]*(\([^()]*\)[^()]*)*\)", "", text)


@pytest.mark.parametrize(
    "name,obj", [("recursive_ard", kernels.RECURSIVE_ARD), ("ard", kernels.ARD())]
)
def test_a_string_names_the_same_kernel_and_the_same_program(name, obj):
    by_name = sogp.SOGPConfig(CAP, TAU, D, kernel=name)
    by_obj = sogp.SOGPConfig(CAP, TAU, D, kernel=obj)
    assert kernels.as_kernel(name) == obj and by_obj.kernel_fn is not None
    p = sogp.make_params(by_name, lengthscale=0.8, dtype=jnp.float32)
    assert jax.tree.structure(p) == jax.tree.structure(sogp.make_params(by_obj, dtype=jnp.float32))
    s = sogp.init(by_name, p)
    x, y = jnp.ones((TAU, D), jnp.float32), jnp.ones((1,), jnp.float32)
    for fn in (sogp.update, lambda c, s, x, y: sogp.predict(c, s, x)):
        a = _stablehlo(lambda s, x, y, c=by_name, f=fn: f(c, s, x, y), s, x, y)
        b = _stablehlo(lambda s, x, y, c=by_obj, f=fn: f(c, s, x, y), s, x, y)
        assert a == b


def test_bad_kernels_are_one_line_errors():
    with pytest.raises(ValueError, match=r"kernel: expected one of \['ard', 'recursive_ard'\]"):
        sogp.SOGPConfig(CAP, TAU, D, kernel="matern")
    with pytest.raises(ValueError, match="kernel: expected .* got int"):
        sogp.SOGPConfig(CAP, TAU, D, kernel=42)

    class NoParams(kernels.Kernel):  # implements nothing; still hashable (the base is)
        pass

    cfg = sogp.SOGPConfig(CAP, TAU, D, kernel=NoParams())
    with pytest.raises(
        NotImplementedError, match="init_params, or give make_params kernel_params="
    ):
        sogp.make_params(cfg)
    with pytest.raises(ValueError, match=r"params.kernel.log_lengthscale: expected shape \(2,\)"):
        sogp.make_params(
            sogp.SOGPConfig(CAP, TAU, D),
            kernel_params=kernels.recursive_ard_params(1.0, dim=3),
        )
    given_params = MATERN.init_params(dim=D, tau=TAU, lengthscale=0.5, dtype=jnp.float64)
    p = sogp.make_params(REG.config, kernel_params=given_params, dtype=jnp.float64)
    assert p.kernel is given_params
