"""ladjax.kernels: the recursive ARD kernel (paper eq. 2) and the plain ARD kernel."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ladjax import kernels

TAU, D, N = 4, 3, 6


def direct_loop(lengthscale, amplitude, rho, s1, s2):
    """Eq. 2 written as a plain Python loop, oldest lag first."""
    kappa = 1.0
    for j in range(s1.shape[0]):
        sq = sum(((s1[j, k] - s2[j, k]) / lengthscale[k]) ** 2 for k in range(s1.shape[1]))
        kappa = np.exp(-0.5 * sq) * np.exp((kappa - 1.0) / rho)
    return amplitude * kappa


positive = st.floats(0.2, 3.0)


def _distinct(ls, shape):
    """ARD length-scales of ``shape`` with a different value in every entry (so that a
    permutation of lags or features cannot pass unnoticed), built from ``ls``."""
    size = int(np.prod(shape))
    base = np.asarray(ls)[np.arange(size) % len(ls)]
    return (base * np.linspace(0.8, 1.25, size)).reshape(shape)


windows = st.integers(0, 2**31 - 1).map(
    lambda seed: np.random.default_rng(seed).normal(size=(N, TAU, D))
)


@given(windows, st.lists(positive, min_size=D, max_size=D), positive, st.floats(0.5, 3.0))
def test_recursive_kernel_equals_direct_loop(x, ls, amp, rho):
    p = kernels.recursive_ard_params(np.array(ls), amp, rho, dtype=jnp.float64)
    got = kernels.gram(kernels.recursive_ard, p, jnp.asarray(x))
    want = np.array([[direct_loop(ls, amp, rho, a, b) for b in x] for a in x])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)


@given(windows, st.lists(positive, min_size=D, max_size=D), positive, st.floats(0.5, 3.0))
def test_gram_positive_definite_and_unit_diagonal(x, ls, amp, rho):
    p = kernels.recursive_ard_params(np.array(ls), amp, rho, dtype=jnp.float64)
    k = np.asarray(kernels.gram(kernels.recursive_ard, p, jnp.asarray(x)))
    np.testing.assert_allclose(np.diag(k), amp, rtol=1e-14)  # k(s, s) = sigma_f^2 exactly
    np.testing.assert_allclose(k, k.T, rtol=0, atol=1e-15)
    assert np.linalg.eigvalsh(k).min() > -1e-12 * amp
    # distinct windows: strictly positive definite (Cholesky succeeds with no jitter)
    np.linalg.cholesky(k)


@given(windows, st.lists(positive, min_size=D, max_size=D), positive, st.floats(0.5, 3.0))
def test_slot_last_rows_equal_the_kernel(x, ls, amp, rho):
    """The routing layout ``(..., tau, d, m)`` gives the kernel's own values (float64)."""
    x = jnp.asarray(x)
    slot_last = jnp.moveaxis(x[None, :-1], 1, -1)  # (1, tau, d, N - 1): a batch of one basis
    p = kernels.recursive_ard_params(np.array(ls), amp, rho, dtype=jnp.float64)
    got = kernels.recursive_ard_slot_rows(p, slot_last, x[-1])
    want = kernels.cross(kernels.recursive_ard, p, x[:-1], x[-1])
    np.testing.assert_allclose(got[0], want, rtol=1e-13, atol=1e-300)
    for shape in [(D,), (TAU, D)]:
        pa = kernels.ard_params(_distinct(ls, shape), amp, dtype=jnp.float64)
        got = kernels.ard_slot_rows(pa, slot_last, x[-1])
        want = kernels.cross(kernels.ard, pa, x[:-1], x[-1])
        # The slot-last ARD sums features, then lags (``ard`` sums both at once): the order
        # differs, and exp(-q / 2) turns the round-off eps q of the sum (q ~ 1e3 here) into
        # a relative error of that size.
        np.testing.assert_allclose(got[0], want, rtol=1e-11, atol=1e-300)


@given(windows, st.lists(positive, min_size=D, max_size=D), positive, st.floats(0.5, 3.0))
def test_slot_last_gram_equals_the_kernel_gram(x, ls, amp, rho):
    """The slot-last Gram matrix (rebuilds, BV sums) is the kernel's Gram matrix (float64),
    with the diagonal exactly ``sigma_f^2`` (``kappa = 1``).

    It scales the windows before differencing them, so the scaled squared distance ``q``
    carries a round-off of about ``eps q`` (``q`` reaches ~1e4 here), which ``exp(-q / 2)``
    turns into a relative error of the same size: hence ``rtol = 1e-11``.
    """
    x = jnp.asarray(x)
    slot_last = jnp.moveaxis(x, 0, -1)  # (tau, d, N)
    p = kernels.recursive_ard_params(np.array(ls), amp, rho, dtype=jnp.float64)
    got = np.asarray(kernels.recursive_ard_slot_gram(p, slot_last))
    np.testing.assert_allclose(
        got, kernels.gram(kernels.recursive_ard, p, x), rtol=1e-11, atol=1e-300
    )
    np.testing.assert_array_equal(np.diag(got), np.full(len(x), kernels.amplitude(p)))
    for shape in [(D,), (TAU, D)]:
        pa = kernels.ard_params(_distinct(ls, shape), amp, dtype=jnp.float64)
        got = np.asarray(kernels.ard_slot_gram(pa, slot_last[None]))[0]  # with a batch axis
        np.testing.assert_allclose(got, kernels.gram(kernels.ard, pa, x), rtol=1e-11, atol=1e-300)
        np.testing.assert_array_equal(np.diag(got), np.full(len(x), kernels.amplitude(pa)))


def test_cross_matches_gram_and_ard_shapes():
    x = jnp.asarray(np.random.default_rng(0).normal(size=(N, TAU, D)))
    p = kernels.recursive_ard_params(1.3, 0.1, 1.01, dim=D, dtype=jnp.float64)
    np.testing.assert_allclose(
        kernels.cross(kernels.recursive_ard, p, x, x[2]),
        kernels.gram(kernels.recursive_ard, p, x)[:, 2],
    )
    pa = kernels.ard_params(np.full((TAU, D), 0.7), 0.3, dtype=jnp.float64)
    ka = kernels.gram(kernels.ard, pa, x)
    flat = np.asarray(x).reshape(N, -1) / 0.7
    sq = ((flat[:, None] - flat[None]) ** 2).sum(-1)
    np.testing.assert_allclose(ka, 0.3 * np.exp(-0.5 * sq), rtol=1e-12)
    np.linalg.cholesky(np.asarray(ka))


@given(st.integers(0, 10_000))
def test_kernel_gradients_match_finite_differences(seed):
    r = np.random.default_rng(seed)
    s1, s2 = jnp.asarray(r.normal(size=(TAU, D))), jnp.asarray(r.normal(size=(TAU, D)) * 0.5)
    p = kernels.RecursiveARDParams(
        log_lengthscale=jnp.asarray(r.normal(0.3, 0.3, D)),
        log_amplitude=jnp.asarray(r.normal(-1, 0.5)),
        log_rho=jnp.asarray(r.normal(0.0, 0.3)),
    )
    f = lambda q: kernels.recursive_ard(q, s1, s2)
    g = jax.grad(f)(p)
    flat, unravel = jax.flatten_util.ravel_pytree(p)
    gflat = jax.flatten_util.ravel_pytree(g)[0]
    h = 1e-6
    for i in range(flat.size):
        e = jnp.zeros_like(flat).at[i].set(h)
        fd = (f(unravel(flat + e)) - f(unravel(flat - e))) / (2 * h)
        np.testing.assert_allclose(gflat[i], fd, rtol=1e-6, atol=1e-10)
    # gradient with respect to the inputs too (SNGD differentiates k(B, x) in x only via params,
    # but users differentiate predictions with respect to inputs)
    gx = jax.grad(lambda a: kernels.recursive_ard(p, a, s2))(s1)
    e = jnp.zeros_like(s1).at[1, 2].set(h)
    fd = (kernels.recursive_ard(p, s1 + e, s2) - kernels.recursive_ard(p, s1 - e, s2)) / (2 * h)
    np.testing.assert_allclose(gx[1, 2], fd, rtol=1e-6, atol=1e-10)


def test_gradient_at_identical_windows_is_finite():
    s = jnp.ones((TAU, D))
    p = kernels.recursive_ard_params(1.0, 0.1, 1.01, dim=D, dtype=jnp.float64)
    g = jax.grad(lambda q: kernels.recursive_ard(q, s, s))(p)
    assert all(np.isfinite(leaf).all() for leaf in jax.tree_util.tree_leaves(g))
    np.testing.assert_allclose(g.log_lengthscale, 0.0)
    np.testing.assert_allclose(g.log_amplitude, 0.1)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_params_reject_nonpositive(bad):
    with pytest.raises(ValueError, match="lengthscale"):
        kernels.recursive_ard_params(np.array([1.0, bad]))
    with pytest.raises(ValueError, match="amplitude"):
        kernels.recursive_ard_params(1.0, bad, dim=2)
    with pytest.raises(ValueError, match="rho"):
        kernels.recursive_ard_params(1.0, 0.1, bad, dim=2)
    with pytest.raises(ValueError, match="dim"):
        kernels.recursive_ard_params(1.0)


def test_float32_kernel_stays_in_range():
    x = jnp.asarray(np.random.default_rng(1).normal(size=(N, TAU, D)), jnp.float32)
    p = kernels.recursive_ard_params(1.0, 0.05, 1.01, dim=D, dtype=jnp.float32)
    k = kernels.gram(kernels.recursive_ard, p, x)
    assert k.dtype == jnp.float32
    assert np.all(np.diag(k) == np.float32(0.05)) or np.allclose(np.diag(k), 0.05, rtol=1e-6)
    assert np.all((k >= 0) & (k <= 0.05 * (1 + 1e-6)))
