"""Online == batch: with eps = 0 and capacity >= n the sparse online GP is the exact GP."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sogp_reference import dense_adf_probit, exact_gp, probit_qr

from ladjax import sogp

N, TAU, D, CAP = 8, 3, 2, 10


def _fit(gp):
    def run(state, xs, ys):
        return jax.lax.scan(lambda s, xy: gp.update(s, *xy), state, (xs, ys))

    return jax.jit(run)


REG2 = sogp.regressor(CAP, TAU, D, n_outputs=2)
FIT_REG2 = _fit(REG2)
CLS = sogp.classifier(CAP, TAU, D)
FIT_CLS = _fit(CLS)
PRED_REG2 = jax.jit(jax.vmap(REG2.predict, in_axes=(None, 0)))
PRED_CLS = jax.jit(jax.vmap(CLS.predict, in_axes=(None, 0)))


def _in_insertion_order(state, a):
    """Rows/cols of an (M, ...) array for the active slots, in the order the BVs arrived."""
    return np.asarray(a)[np.asarray(state.active)]


data_seeds = st.integers(0, 2**31 - 1)


@given(data_seeds, st.floats(0.3, 2.0), st.floats(0.05, 1.0), st.floats(0.01, 0.5))
def test_online_regression_equals_batch_gp(seed, ls, amp, noise):
    r = np.random.default_rng(seed)
    x = r.normal(size=(N, TAU, D))
    y = r.normal(size=(N, 2))
    xs = r.normal(size=(5, TAU, D))
    order = r.permutation(N)
    x, y = x[order], y[order]
    params = REG2.params(lengthscale=ls, amplitude=amp, noise=noise, eps=0.0, dtype=jnp.float64)
    state, info = FIT_REG2(REG2.init(params), jnp.asarray(x), jnp.asarray(y))
    assert int(state.size) == N and bool(info.full.all())
    alpha, c, q, mean, var = exact_gp(params.kernel, noise, x, y, xs)
    # Slots are filled in arrival order while nothing is deleted.
    rel = lambda got, want: np.max(np.abs(got - want)) / np.max(np.abs(want))
    assert rel(_in_insertion_order(state, sogp.alpha(state)), alpha) < 1e-9
    a = np.asarray(state.active)
    assert rel(np.asarray(sogp.covariance_correction(state))[a][:, a], c) < 1e-9
    assert rel(np.asarray(sogp.precision(state))[a][:, a], q) < 1e-9
    pred = PRED_REG2(state, jnp.asarray(xs))
    assert rel(np.asarray(pred.mean), mean) < 1e-9
    assert rel(np.asarray(pred.var), var) < 1e-9
    np.testing.assert_allclose(pred.noise, noise)


@given(data_seeds)
def test_online_regression_order_invariant(seed):
    r = np.random.default_rng(seed)
    x, y = r.normal(size=(N, TAU, D)), r.normal(size=(N, 2))
    xs = jnp.asarray(r.normal(size=(4, TAU, D)))
    params = REG2.params(lengthscale=1.0, amplitude=0.5, noise=0.1, eps=0.0, dtype=jnp.float64)
    s1, _ = FIT_REG2(REG2.init(params), jnp.asarray(x), jnp.asarray(y))
    p = r.permutation(N)
    s2, _ = FIT_REG2(REG2.init(params), jnp.asarray(x[p]), jnp.asarray(y[p]))
    a, b = PRED_REG2(s1, xs), PRED_REG2(s2, xs)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.var, b.var, rtol=1e-9, atol=1e-12)


@given(
    st.floats(-4.0, 4.0), st.floats(0.05, 3.0), st.floats(0.01, 1.0), st.sampled_from([-1.0, 1.0])
)
def test_probit_coefficients_are_derivatives_of_log_phi(mu, s2, noise, y):
    """q and r are the first and second derivatives in mu of log Phi(y mu / sqrt(s2 + noise))."""
    from scipy.special import log_ndtr

    f = lambda m: log_ndtr(y * m / np.sqrt(s2 + noise))
    h = 1e-4
    d1 = (f(mu + h) - f(mu - h)) / (2 * h)
    d2 = (f(mu + h) - 2 * f(mu) + f(mu - h)) / h**2
    q, r = sogp.probit_coefficients(
        jnp.array([y]), jnp.array([mu]), jnp.asarray(s2), jnp.asarray(noise)
    )
    np.testing.assert_allclose(q[0], d1, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(r, d2, rtol=1e-4, atol=1e-6)
    qr, rr = probit_qr(y, mu, s2, noise)
    np.testing.assert_allclose([q[0], r], [qr, rr], rtol=1e-12)
    # not the reference code's r = (-z - c^2) / s2 (DESIGN §3.3): check that r < 0 and |r| < 1/v
    assert -1.0 / (s2 + noise) < float(r) < 0.0


def test_probit_coefficients_stay_finite_in_the_tail():
    q, r = sogp.probit_coefficients(
        jnp.array([-1.0]), jnp.array([40.0]), jnp.asarray(0.01), jnp.asarray(0.01)
    )
    assert np.isfinite(q).all() and np.isfinite(r)
    q32, r32 = sogp.probit_coefficients(
        jnp.array([-1.0], jnp.float32),
        jnp.array([40.0], jnp.float32),
        jnp.float32(0.01),
        jnp.float32(0.01),
    )
    assert np.isfinite(q32).all() and np.isfinite(r32)


@given(data_seeds, st.floats(0.5, 2.0), st.floats(0.05, 1.0), st.floats(0.01, 0.5))
def test_online_probit_equals_dense_adf(seed, ls, amp, noise):
    r = np.random.default_rng(seed)
    x = r.normal(size=(N, TAU, D))
    y = np.where(r.uniform(size=N) > 0.5, 1.0, -1.0)
    xs = r.normal(size=(5, TAU, D))
    params = CLS.params(lengthscale=ls, amplitude=amp, noise=noise, eps=0.0, dtype=jnp.float64)
    state, _ = FIT_CLS(CLS.init(params), jnp.asarray(x), jnp.asarray(y))
    alpha, c, mean, var = dense_adf_probit(params.kernel, noise, x, y, xs)
    a = np.asarray(state.active)
    np.testing.assert_allclose(np.asarray(sogp.alpha(state))[a][:, 0], alpha, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(
        np.asarray(sogp.covariance_correction(state))[a][:, a], c, rtol=1e-8, atol=1e-9
    )
    pred = PRED_CLS(state, jnp.asarray(xs))
    np.testing.assert_allclose(pred.mean[:, 0], mean, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(pred.var, var, rtol=1e-8, atol=1e-10)
    p = sogp.probability(pred)
    assert np.all((p > 0) & (p < 1))


def test_labels_accept_bool_and_pm1():
    params = CLS.params(eps=0.0, dtype=jnp.float64)
    x = jnp.asarray(np.random.default_rng(0).normal(size=(N, TAU, D)))
    y_pm = jnp.asarray(np.where(np.arange(N) % 2, 1.0, -1.0))
    a, _ = FIT_CLS(CLS.init(params), x, y_pm)
    b, _ = FIT_CLS(CLS.init(params), x, y_pm > 0)
    np.testing.assert_array_equal(a.mean, b.mean)


def test_first_sample_case():
    gp = sogp.regressor(CAP, TAU, D)
    params = gp.params(lengthscale=1.0, amplitude=0.3, noise=0.1, eps=0.5, dtype=jnp.float64)
    x = jnp.ones((TAU, D))
    state, info = gp.update(gp.init(params), x, 2.0)
    # alpha = q = y / (k* + noise), C = r = -1/(k* + noise), Q = 1/k*
    a = np.asarray(state.active)
    assert bool(info.full) and a.sum() == 1
    np.testing.assert_allclose(np.asarray(sogp.alpha(state))[a], [[2.0 / 0.4]])
    np.testing.assert_allclose(np.asarray(sogp.covariance_correction(state))[a][:, a], [[-1 / 0.4]])
    np.testing.assert_allclose(np.asarray(sogp.precision(state))[a][:, a], [[1 / 0.3]])


@pytest.mark.parametrize("kernel", ["ard"])
def test_plain_ard_regressor_equals_batch(kernel):
    from ladjax import kernels

    gp = sogp.regressor(CAP, TAU, D, kernel=kernel)
    r = np.random.default_rng(5)
    x, y = r.normal(size=(N, TAU, D)), r.normal(size=N)
    params = gp.params(lengthscale=2.0, amplitude=0.4, noise=0.1, eps=0.0, dtype=jnp.float64)
    state, _ = jax.lax.scan(
        lambda s, xy: gp.update(s, *xy), gp.init(params), (jnp.asarray(x), jnp.asarray(y))
    )
    k = np.asarray(kernels.gram(kernels.ard, params.kernel, jnp.asarray(x)))
    alpha = np.linalg.solve(k + 0.1 * np.eye(N), y)
    np.testing.assert_allclose(
        np.asarray(sogp.alpha(state))[np.asarray(state.active), 0], alpha, rtol=1e-9
    )
