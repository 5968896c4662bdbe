"""Dense reference formulas the sparse online GP is checked against (float64)."""

import numpy as np
from scipy.special import log_ndtr

from ladjax import kernels


def gram_np(params, a, b=None):
    return np.asarray(kernels.gram(kernels.recursive_ard, params, a, a if b is None else b))


def exact_gp(params, noise, x, y, xs):
    """Batch GP regression: alpha, C, Q in insertion order and predictions at xs."""
    k = gram_np(params, x)
    a = k + noise * np.eye(len(x))
    alpha = np.linalg.solve(a, y)
    c = -np.linalg.inv(a)
    q = np.linalg.inv(k)
    ks = gram_np(params, x, xs)
    amp = float(np.exp(params.log_amplitude))
    mean = ks.T @ alpha
    var = amp + np.einsum("ij,ik,kj->j", ks, c, ks)
    return alpha, c, q, mean, var


def probit_qr(y, mu, s2, noise):
    v = s2 + noise
    z = y * mu / np.sqrt(v)
    c = np.exp(-0.5 * z * z - 0.5 * np.log(2 * np.pi) - log_ndtr(z))
    return y * c / np.sqrt(v), -c * (z + c) / v


def dense_adf_probit(params, noise, x, y, xs):
    """Assumed-density filtering with the full GP prior over all training points."""
    k = gram_np(params, x)
    n = len(x)
    mu = np.zeros(n)
    sig = k.copy()
    for t in range(n):
        q, r = probit_qr(y[t], mu[t], sig[t, t], noise)
        col = sig[:, t].copy()
        mu = mu + q * col
        sig = sig + r * np.outer(col, col)
    kinv = np.linalg.inv(k)
    alpha = kinv @ mu
    c = kinv @ (sig - k) @ kinv
    ks = gram_np(params, x, xs)
    amp = float(np.exp(params.log_amplitude))
    mean = ks.T @ alpha
    var = amp + np.einsum("ij,ik,kj->j", ks, c, ks)
    return alpha, c, mean, var
