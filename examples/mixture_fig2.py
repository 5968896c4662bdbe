"""Online kernel k-means routing vs Euclidean centres on a switching system (paper Fig. 2).

    python examples/mixture_fig2.py          # writes examples/output/mixture_fig2.png

A point moves on a circle of radius 1 or 3 (0.2 rad per step) and the mode flips every 50
steps. The mixture routes each ``tau = 3`` window by the feature-space distance of paper
eq. 7 (unit-variance recursive ARD kernel) and spawns experts by ``w_gen``; the baseline
assigns each window to the nearest Euclidean running-mean centre (oracle-seeded with one
sample of each mode), the partition the paper criticises: concentric modes share a centre,
so Euclidean cells cut across both rings.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import mixture, sogp

TAU, N, PERIOD, RADII, OMEGA = 3, 400, 50, (1.0, 3.0), 0.2
OUT = os.path.join(os.path.dirname(__file__), "output", "mixture_fig2.png")


def switching_system(seed: int = 0):
    """Windows ``(N, TAU, 2)`` (metres) and the mode ``(N,)`` of each window's newest point."""
    rng = np.random.default_rng(seed)
    t = np.arange(N + TAU - 1)
    mode = (t // PERIOD) % 2
    r = np.asarray(RADII)[mode]
    pts = np.stack([r * np.cos(OMEGA * t), r * np.sin(OMEGA * t)], -1)
    pts = pts + 0.02 * rng.normal(size=pts.shape)
    return np.stack([pts[i : i + TAU] for i in range(N)]), mode[TAU - 1 :]


def euclidean_routing(flat: np.ndarray, seeds: list[int]) -> np.ndarray:
    """Nearest running-mean centre (online k-means in input space)."""
    centres = [flat[i].copy() for i in seeds]
    counts = [1] * len(seeds)
    out = np.empty(len(flat), int)
    for t, x in enumerate(flat):
        k = int(np.argmin([np.sum((x - c) ** 2) for c in centres]))
        counts[k] += 1
        centres[k] += (x - centres[k]) / counts[k]
        out[t] = k
    return out


def main() -> None:
    jax.config.update("jax_enable_x64", True)
    windows, mode = switching_system()
    gp = sogp.regressor(capacity=20, tau=TAU, dim=2)
    ome = mixture.mixture(gp, k_max=10)
    state = ome.init(gp.params(lengthscale=1.5, amplitude=0.1, noise=0.01), w_gen=0.3)
    ys = jnp.sin(jnp.asarray(windows[:, -1, 0]))

    @jax.jit
    def run(state, xs, ys):
        return jax.lax.scan(lambda s, xy: ome.update(s, xy[0], xy[1]), state, (xs, ys))

    state, info = run(state, jnp.asarray(windows), ys)
    kernel = np.asarray(info.expert)
    seeds = [int(np.argmax(mode == 0)), int(np.argmax(mode == 1))]
    eucl = euclidean_routing(windows.reshape(N, -1), seeds)
    for name, a in (("kernel", kernel), ("euclidean", eucl)):
        for m in (0, 1):
            c = np.bincount(a[mode == m])
            print(f"{name:9s} mode r={RADII[m]}: {c.max() / c.sum():.1%} to expert {c.argmax()}")
    print("experts:", int(state.active.sum()), "usage:", np.asarray(state.usage)[state.active])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5), sharex=True, sharey=True)
    last = windows[:, -1]
    for ax, a, title in (
        (axes[0], eucl, "Euclidean centres"),
        (axes[1], kernel, "kernel centres (eq. 7)"),
    ):
        ax.scatter(last[:, 0], last[:, 1], c=a, cmap="coolwarm", s=12)
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
    axes[0].set_ylabel("y (m)")
    fig.suptitle("Online clustering of a two-mode switching system (paper Fig. 2)")
    os.makedirs(os.path.dirname(OUT), exist_ok=True)
    fig.savefig(OUT, dpi=120, bbox_inches="tight")
    print("wrote", OUT)


if __name__ == "__main__":
    main()
