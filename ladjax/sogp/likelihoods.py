"""Scalar update coefficients of the sparse online GP (docs: *How it works › Sparse online GP*).

For a new target ``y`` with prior predictive latent ``N(mu, s2)``, ``q`` and ``r`` are the
first and second derivatives in ``mu`` of the log averaged likelihood
``log E_{f ~ N(mu, s2)} p(y | f)``.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jax.scipy.special import log_ndtr, ndtr
from jaxtyping import Array, Float

_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


def gaussian_coefficients(
    y: Float[Array, " p"], mu: Float[Array, " p"], s2: Float[Array, ""], noise: Float[Array, ""]
) -> tuple[Float[Array, " p"], Float[Array, ""]]:
    """Gaussian likelihood: ``q = (y - mu) / (s2 + sigma_n^2)``, ``r = -1 / (s2 + sigma_n^2)``."""
    v = s2 + noise
    return (y - mu) / v, -1.0 / v


def probit_coefficients(
    y: Float[Array, " 1"], mu: Float[Array, " 1"], s2: Float[Array, ""], noise: Float[Array, ""]
) -> tuple[Float[Array, " 1"], Float[Array, ""]]:
    """Probit likelihood ``P(y | f) = Phi(y f / sigma_n)``, ``y in {-1, +1}``.

    ``z = y mu / sqrt(s2 + sigma_n^2)``, ``c = phi(z) / Phi(z)`` (computed in log space so it
    stays finite far into the tail), ``q = y c / sqrt(s2 + sigma_n^2)``,
    ``r = -c (z + c) / (s2 + sigma_n^2)``.
    """
    v = s2 + noise
    sd = jnp.sqrt(v)
    z = y * mu / sd
    c = jnp.exp(-0.5 * z * z - _LOG_SQRT_2PI - log_ndtr(z))
    q = y * c / sd
    r = -c * (z + c) / v
    return q, r[0]


def gaussian_log_density(
    y: Float[Array, " p"], mean: Float[Array, " p"], var: Float[Array, ""]
) -> Float[Array, ""]:
    """``sum_j log N(y_j; mean_j, var)`` (``var`` includes the noise)."""
    r = y - mean
    return jnp.sum(-0.5 * r * r / var - 0.5 * jnp.log(var) - _LOG_SQRT_2PI)


def probit_log_density(y, mean, var) -> Float[Array, ""]:
    """``log Phi(y mean / sqrt(var))`` for ``y in {-1, +1}`` (``var`` includes the noise)."""
    return log_ndtr(jnp.sum(y * mean) / jnp.sqrt(var))


def probit_probability(mean, var) -> Float[Array, ...]:
    """``P(y = +1) = Phi(mean / sqrt(var))`` (``var`` includes the noise)."""
    return ndtr(mean / jnp.sqrt(var))
