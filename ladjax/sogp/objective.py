"""The per-step objective of hyper-parameter adaptation (DESIGN §3.3).

The log predictive density of the incoming target *before* the update, as a function of the
hyper-parameters: ``log N(y; mu, s2 + sigma_n^2)`` for regression, ``log Phi(y mu /
sqrt(s2 + sigma_n^2))`` for classification, with ``mu = k^T alpha`` and
``s2 = k* + k^T C k``.

- Default (online) mode: ``alpha`` and ``C`` are held fixed (``stop_gradient``), so
  ``d mu = dk^T alpha`` and ``d s2 = dk* + 2 k^T C dk``; O(m^2) per step.
- Exact mode: ``alpha`` and ``C`` are recomputed from the BVs by :func:`rebuild` with the
  given hyper-parameters and differentiated through; O(m^3). For tests and offline use.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.scipy.special import log_ndtr

from ladjax.sogp.config import SOGPConfig, SOGPParams
from ladjax.sogp.floors import noise_variance
from ladjax.sogp.likelihoods import gaussian_log_density
from ladjax.sogp.rebuild import rebuild
from ladjax.sogp.state import SOGPState, active_mask


def _log_density(config, mu, s2, noise, y):
    if config.likelihood == "gaussian":
        return gaussian_log_density(y, mu, s2 + noise)
    return log_ndtr(y[0] * mu[0] / jnp.sqrt(s2 + noise))


def log_predictive(
    config: SOGPConfig, state: SOGPState, params: SOGPParams, x, y, *, exact: bool = False
):
    """Log predictive density of target ``y`` at window ``x`` under ``params`` (scalar).

    ``y`` is ``(p,)`` for a regressor, ``(1,)`` in ``{-1, +1}`` for a classifier (use
    :func:`ladjax.sogp.update.check_target` to normalise user input).
    """
    return log_predictive_and_kernel(config, state, params, x, y, exact=exact)[0]


def log_predictive_and_kernel(
    config: SOGPConfig, state: SOGPState, params: SOGPParams, x, y, *, exact: bool = False
):
    """``(log_predictive(...), k)`` with ``k`` the ``(M,)`` kernel vector of ``x`` against the
    active BVs under ``params``: the GP update needs the same vector, so an OIESGP step
    computes it once (``jax.value_and_grad(..., has_aux=True)``)."""
    sg = jax.lax.stop_gradient
    if exact:
        state = rebuild(config, sg(state), params)
        inv_sqrt, mean, cov = state.inv_sqrt, state.mean, state.cov
    else:
        inv_sqrt, mean, cov = sg(state.inv_sqrt), sg(state.mean), sg(state.cov)
    basis, active = sg(state.basis), sg(active_mask(state))
    k = jnp.where(active, config.kernel_fn(params.kernel, basis, x[None]), 0.0)
    kss = config.amplitude_fn(params.kernel)
    w = inv_sqrt @ k
    # k^T C k with C = W^T (cov - I) W held fixed
    s2 = kss + w @ (cov @ w) - w @ w
    s2 = jnp.maximum(s2, jnp.finfo(s2.dtype).eps * kss)
    return _log_density(config, w @ mean, s2, noise_variance(params.log_noise), y), k
