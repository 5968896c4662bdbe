"""Your own kernel in the sparse online GP, and SNGD as an optax transformation.

    python examples/custom_kernel.py [--steps 1500]

A Matérn-3/2 kernel over windows, written in a few lines as a ``ladjax.kernels.Kernel``,
learns the Mackey–Glass series online next to the built-in recursive ARD kernel (same
capacity, same hyper-parameters), both predicting one step ahead before each update.

Then ``ladjax.sogp.sngd`` is used as an ordinary optax transformation: chained with
``optax.clip``, it fits the log length-scale and log amplitude of a small exact GP by
minimising the negative log marginal likelihood, one natural-gradient step every
``opt_interval`` gradients.
"""

import argparse
import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ladjax import data, kernels, sogp

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=1500)
args = ap.parse_args()


class MaternParams(NamedTuple):
    log_lengthscale: jax.Array  # (d,), in the input's units
    log_amplitude: jax.Array  # (), log sigma_f^2


@dataclasses.dataclass(frozen=True)
class Matern32(kernels.Kernel):
    """``sigma_f^2 (1 + sqrt(3) r) exp(-sqrt(3) r)``, ``r`` the scaled distance between two
    whole windows (stationary: ``k(s, s) = sigma_f^2``, the default ``amplitude``)."""

    def __call__(self, params, s1, s2):
        diff = (s1 - s2) * jnp.exp(-params.log_lengthscale)
        sq = jnp.sum(diff * diff, axis=(-2, -1))
        pos = sq > 0  # keeps the gradient finite at r = 0
        r = jnp.sqrt(3.0) * jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)
        return jnp.exp(params.log_amplitude) * (1.0 + r) * jnp.exp(-r)

    def init_params(self, *, dim, tau, lengthscale=1.0, amplitude=0.1, rho=1.01, dtype=None):
        dtype = jnp.result_type(float) if dtype is None else dtype
        ls = jnp.broadcast_to(jnp.asarray(lengthscale, dtype), (dim,))
        return MaternParams(jnp.log(ls), jnp.log(jnp.asarray(amplitude, dtype)))


# -- 1. the kernel in the online GP ---------------------------------------------------------
series = data.mackey_glass(args.steps + 20, seed=0).reshape(-1)
tau = 5
windows = np.stack([series[i : i + tau] for i in range(len(series) - tau)])[:, :, None]
targets = series[tau:]

for kernel in ("recursive_ard", Matern32()):
    gp = sogp.regressor(capacity=40, tau=tau, dim=1, kernel=kernel)
    state = gp.init(gp.params(lengthscale=0.3, amplitude=0.1, noise=1e-4, eps=1e-3))

    def step(s, xy, gp=gp):
        x, y = xy
        pred = gp.predict(s, x)  # before learning the sample: a true one-step forecast
        s, _ = gp.update(s, x, y)
        return s, pred.mean[0]

    run = jax.jit(lambda s, xs, ys, step=step: jax.lax.scan(step, s, (xs, ys)))
    state, mean = run(state, jnp.asarray(windows, jnp.float32), jnp.asarray(targets, jnp.float32))
    err = np.asarray(mean)[200:] - targets[200:]
    name = kernel if isinstance(kernel, str) else type(kernel).__name__
    print(f"{name:>14}: one-step RMSE {np.sqrt(np.mean(err**2)):.4f}, {int(state.size)} BVs")

# -- 2. SNGD as an optax transformation ------------------------------------------------------
rng = np.random.default_rng(1)
x = rng.uniform(-3, 3, size=(40, 1, 1))
y = np.sin(x[:, 0, 0]) + 0.1 * rng.normal(size=40)
kernel = Matern32()
noise = 0.01


def loss(params):
    """Negative log marginal likelihood of the exact GP (nats)."""
    k = kernels.gram(kernel, params, jnp.asarray(x)) + noise * jnp.eye(len(x))
    chol = jnp.linalg.cholesky(k)
    a = jax.scipy.linalg.cho_solve((chol, True), jnp.asarray(y))
    return 0.5 * y @ a + jnp.sum(jnp.log(jnp.diag(chol))) + 0.5 * len(y) * jnp.log(2 * jnp.pi)


params = kernel.init_params(dim=1, tau=1, lengthscale=5.0, amplitude=0.1, dtype=jnp.float32)
tx = optax.chain(sogp.sngd(learning_rate=0.5, opt_interval=4, warmup=0), optax.clip(0.25))
opt_state = tx.init(params)


@jax.jit
def fit(params, opt_state):
    def body(carry, _):
        p, s = carry
        value, grad = jax.value_and_grad(loss)(p)
        updates, s = tx.update(grad, s, p)
        return (optax.apply_updates(p, updates), s), value

    return jax.lax.scan(body, (params, opt_state), None, length=200)


(params, opt_state), values = fit(params, opt_state)
print(
    f"sngd + clip: loss {float(values[0]):.2f} -> {float(values[-1]):.2f} nats, length-scale "
    f"{float(jnp.exp(params.log_lengthscale[0])):.2f}, amplitude "
    f"{float(jnp.exp(params.log_amplitude)):.3f}"
)
