"""Cross-covariance and Gram matrices for any kernel function ``k(params, s1, s2)``."""

from __future__ import annotations

from collections.abc import Callable

from jaxtyping import Array, Float

KernelFn = Callable[..., Float[Array, "..."]]


def cross(
    kernel: KernelFn,
    params,
    basis: Float[Array, "m tau d"],
    s: Float[Array, "tau d"],
) -> Float[Array, " m"]:
    """``k(B, s)``: covariance of one window against ``m`` windows."""
    return kernel(params, basis, s[None])


def gram(
    kernel: KernelFn,
    params,
    x: Float[Array, "n tau d"],
    y: Float[Array, "m tau d"] | None = None,
) -> Float[Array, "n m"]:
    """``K[i, j] = k(x_i, y_j)`` (``y`` defaults to ``x``)."""
    y = x if y is None else y
    return kernel(params, x[:, None], y[None, :])
