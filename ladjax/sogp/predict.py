"""Posterior prediction of the sparse online GP."""

from __future__ import annotations

import jax.numpy as jnp

from ladjax.sogp.config import SOGPConfig
from ladjax.sogp.floors import noise_variance
from ladjax.sogp.likelihoods import probit_probability
from ladjax.sogp.state import Prediction, SOGPState
from ladjax.sogp.update import check_window, kernel_vector


def predict(config: SOGPConfig, state: SOGPState, x, *, k=None) -> Prediction:
    """Latent posterior at one window ``x`` (``(tau, dim)``).

    ``mean = k_x^T alpha`` (``(p,)``), ``var = k(x, x) + k_x^T C k_x``, computed in whitened
    form as ``gamma(x) + w^T cov w`` with ``w = W k_x`` (> 0; floored at ``u k*``),
    ``noise = sigma_n^2``. With no BVs this is the prior ``(0, sigma_f^2)``. ``vmap`` it for
    many windows. ``k``: optional ``kernel_vector(config, state, x)`` computed beforehand
    (``(M,)``, 0 on inactive slots), e.g. by a mixture's routing.
    """
    x = check_window(config, x, state.mean.dtype)
    kss = config.amplitude_fn(state.params.kernel)
    k = kernel_vector(config, state, x) if k is None else k
    w = state.inv_sqrt @ k
    gamma = jnp.maximum(kss - w @ w, 0.0)
    var = jnp.maximum(gamma + w @ (state.cov @ w), jnp.finfo(kss.dtype).eps * kss)
    return Prediction(mean=w @ state.mean, var=var, noise=noise_variance(state.params.log_noise))


def probability(pred: Prediction):
    """Classifier output ``P(y = +1 | x) = Phi(mu / sqrt(sigma_n^2 + v))`` (scalar)."""
    return probit_probability(pred.mean[..., 0], pred.var + pred.noise)
