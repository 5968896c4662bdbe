"""Synthetic streams for tests, examples, benchmarks and the ``ladjax demo`` job."""

from __future__ import annotations

import numpy as np


def mackey_glass(
    n: int,
    *,
    delay: float = 17.0,
    beta: float = 0.2,
    gamma: float = 0.1,
    power: float = 10.0,
    x0: float = 1.2,
    dt: float = 0.1,
    sample_every: float = 1.0,
    noise_std: float = 0.0,
    discard: int = 500,
    seed: int = 0,
) -> np.ndarray:
    """A Mackey–Glass time series ``dx/dt = beta x(t-delay) / (1 + x(t-delay)^power) - gamma x``.

    Integrated with 4th-order Runge–Kutta (the delayed term held piecewise linear) at step
    ``dt``, sampled every ``sample_every`` time units, with the first ``discard`` samples
    dropped as transient. ``delay = 17`` gives the classic chaotic series.

    Args:
        n: number of samples returned.
        noise_std: standard deviation of i.i.d. Gaussian observation noise added.
        seed: seed of the noise (the series itself is deterministic).

    Returns:
        ``(n,)`` float64 array.
    """
    if n < 1:
        raise ValueError(f"n: expected a positive number of samples, got {n}")
    if dt <= 0 or sample_every <= 0 or delay <= 0:
        raise ValueError("dt, sample_every and delay must be > 0")
    lag = round(delay / dt)
    stride = round(sample_every / dt)
    if stride < 1:
        raise ValueError("sample_every must be >= dt")
    total = (n + discard) * stride + 1
    x = np.empty(total + lag)
    x[: lag + 1] = x0

    def f(xt, xd):
        return beta * xd / (1.0 + xd**power) - gamma * xt

    for i in range(lag, total + lag - 1):
        xd0 = x[i - lag]
        xd1 = x[i - lag + 1]
        xdh = 0.5 * (xd0 + xd1)
        xi = x[i]
        k1 = f(xi, xd0)
        k2 = f(xi + 0.5 * dt * k1, xdh)
        k3 = f(xi + 0.5 * dt * k2, xdh)
        k4 = f(xi + dt * k3, xd1)
        x[i + 1] = xi + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    series = x[lag::stride][discard : discard + n]
    if noise_std > 0:
        series = series + np.random.default_rng(seed).normal(0.0, noise_std, series.shape)
    return series


def delay_embedding(series: np.ndarray, horizon: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """One-step-ahead prediction pairs of a scalar series: inputs ``(T, 1)``, targets ``(T, 1)``.

    ``inputs[t] = series[t]`` and ``targets[t] = series[t + horizon]``; a window buffer over
    the inputs then gives the usual delay embedding.
    """
    series = np.asarray(series, dtype=float)
    return series[:-horizon, None], series[horizon:, None]
