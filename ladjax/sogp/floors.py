"""Dtype-dependent floors that keep the GP's algebra finite in float32.

A noise variance far below the dtype's resolution makes the rank-one updates subtract
nearly equal numbers (the posterior covariance loses its positive definiteness within a
few updates in float32), and a Cholesky factorisation of a nearly singular Gram matrix
fails the same way. The floors are relative to nothing the user chose: they depend only on
the dtype, so float64 keeps the exact algebra the tests compare against.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

_NOISE = {4: 1e-6, 8: 1e-12}  # by itemsize: float32 (and below), float64
_JITTER = {4: 1e-6, 8: 0.0}


def _size(dtype) -> int:
    return 8 if np.dtype(dtype).itemsize >= 8 else 4


def noise_floor(dtype) -> float:
    """Smallest noise variance ``sigma_n^2`` used in ``dtype`` (target units^2)."""
    return _NOISE[_size(dtype)]


def jitter(dtype) -> float:
    """Relative diagonal added to a Gram matrix before factorising it in ``dtype``
    (times the kernel amplitude)."""
    return _JITTER[_size(dtype)]


def noise_variance(log_noise: Float[Array, ""]) -> Float[Array, ""]:
    """``sigma_n^2 = exp(log_noise)``, at least :func:`noise_floor` of its dtype."""
    log_noise = jnp.asarray(log_noise)
    return jnp.maximum(
        jnp.exp(log_noise), jnp.asarray(noise_floor(log_noise.dtype), log_noise.dtype)
    )
