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


def _smooth_noise(rng: np.random.Generator, n: int, std: float, corr_steps: float) -> np.ndarray:
    """An AR(1) process with stationary ``std`` and correlation time ``corr_steps`` samples."""
    phi = np.exp(-1.0 / corr_steps)
    e = rng.normal(scale=std * np.sqrt(1 - phi**2), size=n)
    out = np.empty(n)
    acc = rng.normal(scale=std)
    for i in range(n):
        acc = phi * acc + e[i]
        out[i] = acc
    return out


def assistance_task(
    n_steps: int = 3000,
    *,
    action_noise_std: float = 0.1,
    radius: float = 4.0,
    speed: float = 0.5,
    regions_deg: tuple[tuple[float, float], ...] = ((30.0, 80.0), (200.0, 250.0)),
    rate_hz: float = 10.0,
    max_range: float = 8.0,
    seed: int = 0,
):
    """A synthetic 2-D assistance task with known ground truth, as a ``Demonstration``.

    A point robot drives laps around a circle of ``radius`` metres (with a slowly wandering
    radius and speed) at about ``speed`` m/s, sampled at ``rate_hz``. Its 15 "laser" ranges are
    the distances to 15 beacons evenly spaced on a ring of radius ``1.5 * radius`` (clipped at
    ``max_range``), so they encode where it is. The user's command is its velocity plus small
    smooth noise. The assistant helps (``h = 1``) exactly while the robot is inside one of the
    angular ``regions_deg`` (polar angle, degrees), with the action
    ``a = (0.3 + 0.1 sin(phi), -0.4 + 0.5 u_theta) + N(0, action_noise_std^2 I)`` (m/s, rad/s),
    a smooth function of position and the user's command. The default noise std, 0.1,
    matches Table 1's How-to-Help noise variance ``sigma_n^2 = 0.01``.

    Returns:
        ``(demo, truth)``: the :class:`~ladjax.data.Demonstration` (T = ``n_steps``) and a
        dict with ``position`` ``(T, 2)`` [m], ``angle`` ``(T,)`` [rad], the noise-free action
        ``action_mean`` ``(T, 2)`` and ``action_noise_std``.
    """
    from ladjax.data.demonstration import demonstration
    from ladjax.data.types import EnvironmentState, Label, Observation, UserState

    if n_steps < 2:
        raise ValueError(f"n_steps: expected an int >= 2 (samples), got {n_steps!r}")
    if action_noise_std < 0:
        raise ValueError(f"action_noise_std: expected >= 0 [m/s, rad/s], got {action_noise_std}")
    rng = np.random.default_rng(seed)
    dt = 1.0 / rate_hz
    r = radius + _smooth_noise(rng, n_steps, 0.3, 50.0)
    v = speed * (1.0 + _smooth_noise(rng, n_steps, 0.1, 30.0))
    phi = np.cumsum(v / r) * dt + rng.uniform(0, 2 * np.pi)
    pos = np.stack([r * np.cos(phi), r * np.sin(phi)], axis=-1)
    omega = np.gradient(np.unwrap(phi), dt)  # heading rate of a circle = angular rate
    velocity = np.stack([v, omega], axis=-1)
    command = velocity + np.stack(
        [_smooth_noise(rng, n_steps, 0.02, 5.0), _smooth_noise(rng, n_steps, 0.02, 5.0)], -1
    )
    beacon = np.linspace(0, 2 * np.pi, 15, endpoint=False)
    b = 1.5 * radius * np.stack([np.cos(beacon), np.sin(beacon)], axis=-1)
    laser = np.minimum(np.linalg.norm(pos[:, None, :] - b[None], axis=-1), max_range)
    ang = np.degrees(np.mod(phi, 2 * np.pi))
    h = np.zeros(n_steps, bool)
    for lo, hi in regions_deg:
        h |= (ang >= lo) & (ang < hi)
    mean = np.stack([0.3 + 0.1 * np.sin(phi), -0.4 + 0.5 * command[:, 1]], axis=-1)
    a = mean + rng.normal(scale=action_noise_std, size=mean.shape)
    obs = Observation(UserState(velocity, command), EnvironmentState(laser))
    demo = demonstration(
        obs,
        Label(h=h, a=a),
        rate_hz=rate_hz,
        metadata={"source": "assistance_task", "seed": int(seed)},
    )
    truth = {
        "position": pos,
        "angle": np.mod(phi, 2 * np.pi),
        "action_mean": mean,
        "action_noise_std": float(action_noise_std),
    }
    return demo, truth
