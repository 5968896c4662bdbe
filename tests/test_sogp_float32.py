"""float32 must work where the textbook explicit-inverse recursions fail (DESIGN §3.2)."""

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import data, kernels, sogp

N_STEPS, TAU, CAP = 100_000, 10, 50


def _run(dtype, windows, targets):
    gp = sogp.regressor(CAP, TAU, 1)
    params = gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01, eps=1e-4, dtype=dtype)

    @jax.jit
    def run(state, xs, ys):
        def body(s, xy):
            s, info = gp.update(s, *xy)
            return s, (info.mean[0], info.var)

        return jax.lax.scan(body, state, (xs, ys))

    return run(gp.init(params), windows.astype(dtype), targets.astype(dtype))


def test_float32_recursive_kernel_mackey_glass_100k_steps():
    series = data.mackey_glass(N_STEPS + 1, noise_std=0.01, seed=7)
    u, y = data.delay_embedding(series)
    windows, _ = data.windows_of(jnp.asarray(u), TAU)
    targets = jnp.asarray(y[:, 0])

    s32, (mu32, var32) = _run(jnp.float32, windows, targets)
    _s64, (mu64, _) = _run(jnp.float64, windows, targets)

    for leaf in jax.tree_util.tree_leaves(s32):
        assert np.isfinite(np.asarray(leaf)).all()
    assert np.isfinite(mu32).all() and np.isfinite(var32).all()
    assert float(var32.min()) > 0.0
    a = np.asarray(s32.active)
    assert a.sum() == CAP and int(s32.n_skipped) == 0

    tail = slice(-10_000, None)
    rmse32 = np.sqrt(np.mean((np.asarray(mu32[tail], float) - y[tail, 0]) ** 2))
    rmse64 = np.sqrt(np.mean((np.asarray(mu64[tail]) - y[tail, 0]) ** 2))
    assert abs(rmse32 - rmse64) <= 0.1 * rmse64, (rmse32, rmse64)

    # Q K_B = I on the final BV set (K_B recomputed from the BVs in float64).
    basis = np.asarray(s32.basis, float)[a]
    p64 = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), s32.params.kernel)
    k_b = np.asarray(kernels.gram(kernels.recursive_ard, p64, jnp.asarray(basis)))
    q = np.asarray(sogp.precision(s32), float)[a][:, a]
    assert np.abs(q @ k_b - np.eye(a.sum())).max() <= 1e-2
