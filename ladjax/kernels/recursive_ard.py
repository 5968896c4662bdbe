"""The recursive ARD kernel over windows (paper eq. 2) and the plain ARD kernel, as
functions and as :class:`~ladjax.kernels.Kernel` objects.

A kernel here is a pure function ``k(params, s1, s2)`` over windows ``(..., tau, d)`` that
broadcasts over leading axes, so one definition serves a single pair, a cross-covariance
vector against the basis vectors and a full Gram matrix.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import ClassVar

import jax.numpy as jnp
from jaxtyping import Array, Float

from ladjax.kernels.kernel import Kernel
from ladjax.kernels.params import ARDParams, RecursiveARDParams, ard_params, recursive_ard_params


def _scaled_sq_dist(log_lengthscale, s1, s2):
    diff = (s1 - s2) * jnp.exp(-log_lengthscale)
    return jnp.sum(diff * diff, axis=-1)


def recursive_ard(
    params: RecursiveARDParams,
    s1: Float[Array, "... tau d"],
    s2: Float[Array, "... tau d"],
) -> Float[Array, ...]:
    """``k(s1, s2) = sigma_f^2 kappa_tau`` with the recursion run from oldest to newest lag.

    ``kappa_0 = 1``; ``kappa_j = exp(-|(u_j - u'_j) / l|^2 / 2) exp((kappa_{j-1} - 1) / rho)``.
    Row 0 of a window is its oldest input. ``k(s, s) = sigma_f^2`` exactly. ``tau`` is a
    static shape, so the recursion unrolls into one fused elementwise loop.

    Args:
        params: log length-scales ``(d,)``, log ``sigma_f^2``, log ``sigma_rho^2``.
        s1, s2: windows, broadcast against each other over leading axes.

    Returns:
        The covariance, of the broadcast leading shape.
    """
    sq = _scaled_sq_dist(params.log_lengthscale, s1, s2)  # (..., tau)
    kappa = jnp.ones(sq.shape[:-1], sq.dtype)
    # Broadcast once: the gradient then sums over the leading axes once, not once per lag.
    inv_rho = jnp.broadcast_to(jnp.exp(-params.log_rho), kappa.shape)
    for j in range(sq.shape[-1]):
        kappa = jnp.exp(-0.5 * sq[..., j] + (kappa - 1.0) * inv_rho)
    return jnp.exp(params.log_amplitude) * kappa


def ard(
    params: ARDParams,
    s1: Float[Array, "... tau d"],
    s2: Float[Array, "... tau d"],
) -> Float[Array, ...]:
    """Plain ARD squared exponential over the flattened window.

    ``k = sigma_f^2 exp(-sum_{j,k} ((u_jk - u'_jk) / l_jk)^2 / 2)`` with ``l`` of shape
    ``(d,)`` (shared by all lags) or ``(tau, d)``.
    """
    diff = (s1 - s2) * jnp.exp(-params.log_lengthscale)
    sq = jnp.sum(diff * diff, axis=(-2, -1))
    return jnp.exp(params.log_amplitude) * jnp.exp(-0.5 * sq)


# Slot-last layout ``(..., tau, d, m)``: the sums over the ``d`` features are written out as
# ``d`` elementwise terms. XLA's CPU backend vectorises a reduction over a non-minor axis
# poorly; the unrolled sum runs across contiguous slots (about 2x faster for a Gram matrix at
# ``m = 51, tau = 10, d = 19``).
def _slot_sq_dist(log_lengthscale, basis, x):
    """``sum_k ((basis[..., k, :] - x[:, k, None]) / l_k)^2``: ``(..., tau, m)`` for a slot-last
    ``basis (..., tau, d, m)`` and a window ``x (tau, d)``; ``l`` is ``(d,)`` or ``(tau, d)``."""
    inv_l = jnp.exp(-log_lengthscale)
    sq = 0.0
    for k in range(basis.shape[-2]):
        diff = (basis[..., k, :] - x[..., k, None]) * inv_l[..., k, None]
        sq = sq + diff * diff
    return sq


def _slot_sq_gram(log_lengthscale, basis):
    """``(..., tau, m, m)`` scaled squared distances between the slots of ``basis``
    ``(..., tau, d, m)`` at every lag."""
    inv_l = jnp.exp(-log_lengthscale)
    sq = 0.0
    for k in range(basis.shape[-2]):
        col = basis[..., k, :] * inv_l[..., k, None]  # (..., tau, m)
        diff = col[..., :, None] - col[..., None, :]
        sq = sq + diff * diff
    return sq


def _recursion(params: RecursiveARDParams, sq, axis: int):
    """``sigma_f^2 kappa_tau`` from the per-lag distances ``sq``, the lag on ``axis``."""
    lags = jnp.moveaxis(sq, axis, 0)
    kappa = jnp.ones(lags.shape[1:], sq.dtype)
    inv_rho = jnp.broadcast_to(jnp.exp(-params.log_rho), kappa.shape)
    for j in range(lags.shape[0]):
        kappa = jnp.exp(-0.5 * lags[j] + (kappa - 1.0) * inv_rho)
    return jnp.exp(params.log_amplitude) * kappa


def recursive_ard_slot_rows(
    params: RecursiveARDParams,
    basis: Float[Array, "... tau d m"],
    x: Float[Array, "tau d"],
) -> Float[Array, "... m"]:
    """``recursive_ard(params, basis[..., j], x)`` for every slot ``j`` of a basis stored
    slot-last, ``(..., tau, d, m)``.

    The same arithmetic as :func:`recursive_ard` over a ``(m, tau, d)`` basis (equal up to
    the order of the sum over ``d``), laid out so that the sum over the ``d`` features runs
    across contiguous slots: on a CPU this vectorises where the feature-minor layout does
    not (about 3x faster at ``m = 51, tau = 10, d = 19``).
    """
    return _recursion(params, _slot_sq_dist(params.log_lengthscale, basis, x), axis=-2)


def recursive_ard_slot_gram(
    params: RecursiveARDParams, basis: Float[Array, "... tau d m"]
) -> Float[Array, "... m m"]:
    """The Gram matrix ``recursive_ard(params, b_i, b_j)`` of the slots of a slot-last basis
    ``(..., tau, d, m)`` (equal to :func:`ladjax.kernels.gram` up to round-off; the diagonal
    is ``sigma_f^2`` exactly)."""
    return _recursion(params, _slot_sq_gram(params.log_lengthscale, basis), axis=-3)


def ard_slot_rows(
    params: ARDParams,
    basis: Float[Array, "... tau d m"],
    x: Float[Array, "tau d"],
) -> Float[Array, "... m"]:
    """``ard(params, basis[..., j], x)`` for every slot ``j`` of a slot-last basis
    ``(..., tau, d, m)`` (see :func:`recursive_ard_slot_rows`)."""
    sq = jnp.sum(_slot_sq_dist(params.log_lengthscale, basis, x), axis=-2)
    return jnp.exp(params.log_amplitude) * jnp.exp(-0.5 * sq)


def ard_slot_gram(params: ARDParams, basis: Float[Array, "... tau d m"]) -> Float[Array, "... m m"]:
    """The Gram matrix ``ard(params, b_i, b_j)`` of the slots of a slot-last basis."""
    sq = jnp.sum(_slot_sq_gram(params.log_lengthscale, basis), axis=-3)
    return jnp.exp(params.log_amplitude) * jnp.exp(-0.5 * sq)


def amplitude(params: RecursiveARDParams | ARDParams) -> Float[Array, ""]:
    """``k(s, s) = sigma_f^2`` for both kernels (they are stationary with unit correlation)."""
    return jnp.exp(params.log_amplitude)


# ---------------------------------------------------------------------------------------------
# The two kernels as objects (what ``ladjax.sogp`` and the mixture take).
# ---------------------------------------------------------------------------------------------
def _check_lengthscale(params, dim: int, tau: int, per_lag: bool) -> None:
    ls = jnp.shape(params.log_lengthscale)
    if ls != (dim,) and not (per_lag and ls == (tau, dim)):
        raise ValueError(
            f"params.kernel.log_lengthscale: expected shape ({dim},) "
            f"(one per input dimension), got {tuple(ls)}"
        )


@dataclass(frozen=True)
class _Given(Kernel):
    """A kernel of this module: its functions on a pair, on slot-last rows and Gram
    matrices, and whether its length-scales may also be ``(tau, d)``."""

    fn: ClassVar[Callable]
    rows: ClassVar[Callable]
    grams: ClassVar[Callable]
    per_lag: ClassVar[bool]

    def __call__(self, params, s1, s2):
        return type(self).fn(params, s1, s2)

    def amplitude(self, params):
        return amplitude(params)

    def check_params(self, params, *, dim, tau):
        _check_lengthscale(params, dim, tau, type(self).per_lag)

    def slot_rows(self, params, basis, x):
        return type(self).rows(params, basis, x)

    def slot_gram(self, params, basis):
        return type(self).grams(params, basis)


@dataclass(frozen=True)
class RecursiveARD(_Given):
    """The recursive ARD kernel over windows (paper eq. 2) as an object; parameters
    :class:`RecursiveARDParams` (see :func:`recursive_ard`)."""

    fn = recursive_ard
    rows = recursive_ard_slot_rows
    grams = recursive_ard_slot_gram
    per_lag = False

    def init_params(self, *, dim, tau, lengthscale=1.0, amplitude=0.1, rho=1.01, dtype=None):
        return recursive_ard_params(lengthscale, amplitude, rho, dim=dim, dtype=dtype)


@dataclass(frozen=True)
class ARD(_Given):
    """The plain ARD squared exponential over the flattened window as an object; parameters
    :class:`ARDParams`, length-scales ``(d,)`` or ``(tau, d)`` (see :func:`ard`)."""

    fn = ard
    rows = ard_slot_rows
    grams = ard_slot_gram
    per_lag = True

    def init_params(self, *, dim, tau, lengthscale=1.0, amplitude=0.1, rho=1.01, dtype=None):
        del rho  # no temporal scale
        return ard_params(lengthscale, amplitude, dim=dim, dtype=dtype)
