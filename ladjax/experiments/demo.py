"""The ``ladjax demo`` job: one-step-ahead online learning on a noisy Mackey–Glass stream.

A recursive-kernel sparse online GP regressor reads the series one sample at a time through
the window buffer and predicts the next value *before* learning it (prequential
evaluation). The stream is processed in chunks of ``lax.scan`` so a progress callback can
report between chunks; the jitted chunk compiles once.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import data, sogp


@dataclass(frozen=True)
class DemoConfig:
    """Settings of the demo (defaults: the float32 stress setting of the foundation issue)."""

    steps: int = 20_000
    capacity: int = 50
    tau: int = 10
    lengthscale: float = 1.0
    amplitude: float = 0.05
    noise: float = 0.01
    eps: float = 1e-4
    noise_std: float = 0.01
    chunk: int = 1000
    dtype: str = "float32"
    seed: int = 0

    def __post_init__(self):
        if self.steps < 10:
            raise ValueError(f"steps: expected >= 10, got {self.steps}")
        if self.chunk < 1:
            raise ValueError(f"chunk: expected >= 1, got {self.chunk}")
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype: expected 'float32' or 'float64', got {self.dtype!r}")


def run_demo(cfg: DemoConfig, progress: Callable[[int], None] | None = None) -> dict:
    """Run the demo; ``progress(n)`` is called after each chunk of ``n`` steps.

    Returns a dict with the summary figures and the per-step arrays ``target``, ``mean``,
    ``std`` (float64 numpy).
    """
    dtype = jnp.dtype(cfg.dtype)
    if dtype == jnp.float64 and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)
    series = data.mackey_glass(cfg.steps + 1, noise_std=cfg.noise_std, seed=cfg.seed)
    u, y = data.delay_embedding(series)
    gp = sogp.regressor(cfg.capacity, cfg.tau, 1)
    params = gp.params(
        lengthscale=cfg.lengthscale,
        amplitude=cfg.amplitude,
        noise=cfg.noise,
        eps=cfg.eps,
        dtype=dtype,
    )

    @jax.jit
    def chunk(carry, us, ys):
        def body(c, uy):
            gp_state, win = c
            win, out = data.window_push(win, uy[0])
            gp_state, info = gp.update(gp_state, out.window, uy[1])
            return (gp_state, win), (info.mean[0], info.var, info.full, info.deleted >= 0)

        return jax.lax.scan(body, carry, (us, ys))

    carry = (gp.init(params), data.window_init(cfg.tau, 1, dtype))
    outs = []
    n = cfg.steps
    u_all, y_all = u.astype(dtype), y[:, 0].astype(dtype)
    bounds = [*list(range(0, n, cfg.chunk)), n]
    t0 = time.perf_counter()
    compile_s, t_steady = None, t0
    for lo, hi in itertools.pairwise(bounds):
        # every chunk but a shorter last one has the same shape: one compile (two at most)
        carry, out = chunk(carry, u_all[lo:hi], y_all[lo:hi])
        outs.append(jax.tree_util.tree_map(np.asarray, out))
        if compile_s is None:
            compile_s = time.perf_counter() - t0
            t_steady = time.perf_counter()
        if progress is not None:
            progress(hi - lo)
    wall = time.perf_counter() - t0
    steady = time.perf_counter() - t_steady
    mean = np.concatenate([o[0] for o in outs]).astype(float)
    var = np.concatenate([o[1] for o in outs]).astype(float)
    full = np.concatenate([o[2] for o in outs])
    deleted = np.concatenate([o[3] for o in outs])
    target = y[:n, 0]
    state = carry[0]
    half = slice(n // 2, n)
    err = mean[half] - target[half]
    pred_var = var[half] + cfg.noise
    nlpd = float(np.mean(0.5 * err**2 / pred_var + 0.5 * np.log(2 * np.pi * pred_var)))
    persistence = target[half] - u[half, 0]
    steady_steps = n - bounds[1]
    return {
        "steps": n,
        "capacity": cfg.capacity,
        "dtype": cfg.dtype,
        "basis_vectors": int(state.size),
        "full_updates": int(full.sum()),
        "deletions": int(deleted.sum()),
        "skipped": int(state.n_skipped),
        "rmse_second_half": float(np.sqrt(np.mean(err**2))),
        "rmse_persistence_second_half": float(np.sqrt(np.mean(persistence**2))),
        "nlpd_second_half": nlpd,
        "finite": bool(np.isfinite(mean).all() and np.isfinite(var).all()),
        "min_variance": float(var.min()),
        "wall_s": wall,
        "compile_and_first_chunk_s": compile_s,
        "us_per_step_steady": steady / steady_steps * 1e6 if steady_steps > 0 else None,
        "backend": jax.default_backend(),
        "target": target,
        "mean": mean,
        "std": np.sqrt(var + cfg.noise),
    }
