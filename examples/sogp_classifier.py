"""Online probit classification with a sparse online GP: when is a point inside a region?

    python examples/sogp_classifier.py

A 2-D point wanders on a random walk; the label is +1 inside a disc. The classifier sees
each (window, label) pair once, predicting before it learns; the script reports the online
accuracy and the probability map's calibration on a grid.
"""

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import data, sogp

TAU, CAPACITY, STEPS = 3, 60, 4000
rng = np.random.default_rng(0)
walk = np.cumsum(rng.normal(0, 0.15, (STEPS, 2)), axis=0)
walk = 2.0 * np.tanh(walk / 2.0)  # stay within [-2, 2]^2
labels = (np.linalg.norm(walk - [0.5, 0.0], axis=1) < 1.0).astype(np.float32)
windows, _ = data.windows_of(jnp.asarray(walk, jnp.float32), TAU)

clf = sogp.classifier(capacity=CAPACITY, tau=TAU, dim=2)
params = clf.params(lengthscale=0.5, amplitude=1.0, noise=0.1, eps=1e-3)


@jax.jit
def learn(state, xs, ys):
    def step(s, xy):
        s, info = clf.update(s, *xy)
        p = sogp.probit_probability(info.mean[0], info.var + jnp.exp(s.params.log_noise))
        return s, p

    return jax.lax.scan(step, state, (xs, ys))


state, p_before = learn(clf.init(params), windows, jnp.asarray(labels))
acc = np.mean((np.asarray(p_before) > 0.5) == (labels > 0.5))
print(f"online accuracy (predict, then learn): {acc:.3f} with {int(state.size)} BVs")

grid = np.stack(np.meshgrid(np.linspace(-1.5, 2.5, 9), np.linspace(-2, 2, 9)), -1).reshape(-1, 2)
grid_w = jnp.asarray(np.repeat(grid[:, None, :], TAU, axis=1), jnp.float32)  # a point at rest
probs = sogp.probability(jax.vmap(clf.predict, (None, 0))(state, grid_w))
inside = np.linalg.norm(grid - [0.5, 0.0], axis=1) < 1.0
print(
    f"mean P(inside) on grid points inside: {float(probs[inside].mean()):.2f}, "
    f"outside: {float(probs[~inside].mean()):.2f}"
)
