"""Online hyper-parameter adaptation (OIESGP): which of 12 inputs matter?

    python examples/oiesgp_feature_relevance.py [--plot examples/output/lengthscales.png]

The target depends on inputs 0 and 1 only. An OIESGP regressor learns online, adapting its
log hyper-parameters by stochastic natural gradient; the learned length-scales of the ten
irrelevant inputs grow far beyond those of the two relevant ones (the paper's Fig. 6 idea).
"""

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import sogp

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=3000)
ap.add_argument("--plot", default=None, help="write a bar chart of the length-scales here")
args = ap.parse_args()

rng = np.random.default_rng(0)
x = rng.uniform(-2, 2, size=(args.steps, 1, 12))  # windows of length tau = 1
y = np.sin(1.5 * x[:, 0, 0]) + 0.25 * x[:, 0, 1] ** 2 + 0.1 * rng.normal(size=args.steps)

model = sogp.oiesgp_regressor(capacity=50, tau=1, dim=12)
state = model.init(model.params(lengthscale=1.0, amplitude=0.5, noise=0.1, eps=1e-3))


@jax.jit
def learn(state, xs, ys):
    return jax.lax.scan(lambda s, xy: model.update(s, *xy), state, (xs, ys))


state, info = learn(state, jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32))
ls = np.asarray(model.lengthscales(state))
print("learned length-scales:", np.array2string(ls, precision=2))
print(
    f"SNGD steps taken: {int(state.opt.n_steps)}, noise variance now "
    f"{float(jnp.exp(state.gp.params.log_noise)):.4f} (true 0.01)"
)
print(f"mean log predictive density, last 500 steps: {float(info.objective[-500:].mean()):.3f}")

if args.plot:
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(os.path.dirname(os.path.abspath(args.plot)), exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3))
    ax.bar(range(12), ls, color=["C3"] * 2 + ["C0"] * 10)
    ax.set_xlabel("input")
    ax.set_ylabel("learned length-scale")
    ax.set_title("OIESGP: relevant inputs (red) keep short length-scales")
    fig.tight_layout()
    fig.savefig(args.plot, dpi=120)
    print("wrote", args.plot)
