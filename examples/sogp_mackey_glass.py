"""One-step-ahead prediction of a chaotic series with a sparse online GP (float32).

    python examples/sogp_mackey_glass.py

Shows the library pattern: a window buffer turns the stream into ``tau x d`` windows, the
learner's pure ``update`` runs inside ``lax.scan``, ``predict`` gives mean and variance.
"""

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import data, sogp

TAU, CAPACITY, STEPS = 10, 50, 5000

series = data.mackey_glass(STEPS + 1, noise_std=0.01, seed=0)
inputs, targets = data.delay_embedding(series)  # (T, 1) each: x(t) -> x(t + 1)

gp = sogp.regressor(capacity=CAPACITY, tau=TAU, dim=1)
params = gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01, eps=1e-4)
state = (gp.init(params), data.window_init(TAU, 1))


@jax.jit
def learn(state, us, ys):
    def step(carry, uy):
        gp_state, window = carry
        window, w = data.window_push(window, uy[0])
        gp_state, info = gp.update(
            gp_state, w.window, uy[1]
        )  # info.mean: predicted before learning
        return (gp_state, window), info.mean[0]

    return jax.lax.scan(step, state, (us, ys))


state, predicted = learn(
    state, jnp.asarray(inputs, jnp.float32), jnp.asarray(targets[:, 0], jnp.float32)
)
gp_state, window = state
err = np.asarray(predicted[STEPS // 2 :]) - targets[STEPS // 2 :, 0]
print(f"basis vectors: {int(gp_state.size)} / {CAPACITY}")
print(f"one-step RMSE over the second half: {np.sqrt(np.mean(err**2)):.4f}")

# Predict the step after the stream ends (mean and latent variance).
window, w = data.window_push(window, jnp.asarray(targets[-1], jnp.float32))
pred = gp.predict(gp_state, w.window)
print(f"next value: {float(pred.mean[0]):.4f} +- {float(jnp.sqrt(pred.var + pred.noise)):.4f}")
