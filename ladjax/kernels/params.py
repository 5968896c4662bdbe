"""Kernel hyper-parameters as explicit pytrees of unconstrained log-values.

Log-values make every hyper-parameter positive by construction, keep gradient steps
well-scaled (SNGD adapts them), and let a sweep ``vmap`` over them without recompiling.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ladjax.data.validate import require_positive


class RecursiveARDParams(NamedTuple):
    """Hyper-parameters of the recursive ARD kernel (paper eq. 2).

    Attributes:
        log_lengthscale: ``(d,)`` log length-scale per input dimension, shared by all lags
            (in the units of that input: m/s, rad/s, m).
        log_amplitude: ``()`` log signal variance ``sigma_f^2``.
        log_rho: ``()`` log temporal scale ``sigma_rho^2`` (Table 1: 1.01).
    """

    log_lengthscale: Float[Array, " d"]
    log_amplitude: Float[Array, ""]
    log_rho: Float[Array, ""]


class ARDParams(NamedTuple):
    """Hyper-parameters of the plain ARD squared-exponential kernel.

    Attributes:
        log_lengthscale: log length-scales, ``(d,)`` (shared by all lags of a window) or
            ``(tau, d)`` (one per entry of the flattened window).
        log_amplitude: ``()`` log signal variance ``sigma_f^2``.
    """

    log_lengthscale: Float[Array, "*shape"]
    log_amplitude: Float[Array, ""]


def _lengthscale_vector(lengthscale, dim: int | None) -> np.ndarray:
    ls = require_positive("lengthscale", lengthscale, "input units")
    if ls.ndim == 0:
        if dim is None:
            raise ValueError("dim: required when lengthscale is a scalar")
        ls = np.full((dim,), float(ls))
    elif dim is not None and ls.shape[-1] != dim:
        raise ValueError(f"lengthscale: expected shape ({dim},), got {ls.shape}")
    return ls


def recursive_ard_params(
    lengthscale,
    amplitude: float = 0.1,
    rho: float = 1.01,
    *,
    dim: int | None = None,
    dtype=None,
) -> RecursiveARDParams:
    """Validated :class:`RecursiveARDParams` from positive values (not logs).

    Args:
        lengthscale: scalar (needs ``dim``) or ``(d,)`` length-scales (> 0).
        amplitude: ``sigma_f^2`` (> 0).
        rho: ``sigma_rho^2`` (> 0).
        dim: input dimension when ``lengthscale`` is a scalar.
        dtype: float dtype of the leaves (default JAX's float: float32 unless x64 is on).
    """
    ls = _lengthscale_vector(lengthscale, dim)
    if ls.ndim != 1:
        raise ValueError(f"lengthscale: expected shape (d,), got {ls.shape}")
    require_positive("amplitude", amplitude, "sigma_f^2")
    require_positive("rho", rho, "sigma_rho^2")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return RecursiveARDParams(
        log_lengthscale=jnp.log(jnp.asarray(ls, dtype)),
        log_amplitude=jnp.log(jnp.asarray(amplitude, dtype)),
        log_rho=jnp.log(jnp.asarray(rho, dtype)),
    )


def ard_params(
    lengthscale, amplitude: float = 0.1, *, dim: int | None = None, dtype=None
) -> ARDParams:
    """Validated :class:`ARDParams` from positive values (see :func:`recursive_ard_params`)."""
    ls = _lengthscale_vector(lengthscale, dim)
    require_positive("amplitude", amplitude, "sigma_f^2")
    dtype = jnp.result_type(float) if dtype is None else dtype
    return ARDParams(
        log_lengthscale=jnp.log(jnp.asarray(ls, dtype)),
        log_amplitude=jnp.log(jnp.asarray(amplitude, dtype)),
    )
