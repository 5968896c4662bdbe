"""State, per-step info and prediction types of the sparse online GP, and ``init``.

The BV set is stored in ``M = capacity + 1`` fixed slots; ``active`` marks the ones in use
(in no particular order: a deleted BV's slot is reused by the next one).

**Whitened parametrisation.** The textbook state ``(alpha, C, Q)`` is not propagated: ``Q``
loses accuracy like ``cond(K_B)^2`` and the deletion's ``C`` update subtracts two terms of the
size of ``Q`` (``~1/lambda_min(K_B)``), so in float32 on recursive-kernel streams it turns
``C`` indefinite and variances negative within a few hundred steps. Instead the state keeps

- ``K_B`` and an inverse square root ``W`` of it (``W K_B W^T = I``; after a re-factorisation
  ``W = L^{-1}`` for the Cholesky factor ``L``, in between it need not be triangular),
- the posterior of the *whitened* BV values ``v = W f_B``: ``v ~ N(mean, cov)``, whose
  covariance has eigenvalues in ``(0, 1]`` (prior ``N(0, I)``) whatever ``cond(K_B)``.

Then ``alpha = W^T mean``, ``C = W^T (cov - I) W`` and ``Q = W^T W`` (available as
:func:`alpha`, :func:`covariance_correction`, :func:`precision`), and the predictive variance
is ``gamma(x) + w^T cov w`` with ``w = W k_x``: a sum of two non-negative terms. Inactive
slots hold the identity in ``K_B``, ``W`` and ``cov`` and zero in ``mean``, so every product
runs on the full fixed-shape matrix and leaves them untouched.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ladjax._compat import is_tracer
from ladjax.sogp import skinny
from ladjax.sogp.config import SOGPConfig, SOGPParams


class SOGPState(NamedTuple):
    """Fixed-shape state (``M = capacity + 1`` slots, ``p`` outputs).

    Attributes:
        params: traced hyper-parameters.
        basis: ``(M, tau, d)`` BV windows (inactive slots hold stale values; every
            consumer masks by ``active``, as for ``targets``, ``stamp`` and ``gram``).
        targets: ``(M, p)`` the target each BV arrived with (for rebuilds).
        stamp: ``(M,)`` int32, ``n_seen`` when each BV arrived (rebuilds replay in order).
        mean: ``(M, p)`` posterior mean of the whitened BV values ``L^{-1} f_B``.
        cov: ``(M, M)`` posterior covariance of the whitened BV values (PSD, <= I).
        gram: ``(M, M)`` ``K_B`` on the active block (rows/columns of inactive slots are
            stale; mask by ``active``).
        inv_sqrt: ``(M, M)`` ``W`` with ``W gram W^T = I`` (rows: whitened coordinates,
            columns: BV slots).
        qc_diag: ``(M,)`` ``diag(Q + C) = diag(W^T cov W)``, the KL deletion score's
            denominator, kept up to date in O(m^2) per step (recomputed on re-factorisation).
        active: ``(M,)`` bool, slots holding a BV.
        size: ``()`` int32, number of active BVs ``m`` (``active.sum()``).
        n_seen: ``()`` int32, samples processed (including skipped ones).
        n_skipped: ``()`` int32, non-finite samples skipped.
        n_deleted: ``()`` int32, BVs deleted so far (drives the re-factorisation schedule).
    """

    params: SOGPParams
    basis: Float[Array, "M tau d"]
    targets: Float[Array, "M p"]
    stamp: Int[Array, " M"]
    mean: Float[Array, "M p"]
    cov: Float[Array, "M M"]
    gram: Float[Array, "M M"]
    inv_sqrt: Float[Array, "M M"]
    qc_diag: Float[Array, " M"]
    active: Bool[Array, " M"]
    size: Int[Array, ""]
    n_seen: Int[Array, ""]
    n_skipped: Int[Array, ""]
    n_deleted: Int[Array, ""]


class UpdateInfo(NamedTuple):
    """Per-step diagnostics, returned beside (not inside) the state.

    Attributes:
        mean: ``(p,)`` predictive latent mean of the sample *before* the update.
        var: ``()`` predictive latent variance before the update.
        gamma: ``()`` novelty ``k* - k^T Q k`` (absolute).
        novelty: ``()`` relative novelty ``gamma / k*``.
        full: ``()`` bool, the sample became a BV.
        deleted: ``()`` int32, slot of the deleted BV (freed for the next one), -1 if none.
        skipped: ``()`` bool, the sample was non-finite and ignored.
    """

    mean: Float[Array, " p"]
    var: Float[Array, ""]
    gamma: Float[Array, ""]
    novelty: Float[Array, ""]
    full: Bool[Array, ""]
    deleted: Int[Array, ""]
    skipped: Bool[Array, ""]


class Prediction(NamedTuple):
    """Posterior predictive at one window.

    Attributes:
        mean: ``(p,)`` latent mean ``k_x^T alpha``.
        var: ``()`` latent variance ``k(x, x) + k_x^T C k_x`` (> 0).
        noise: ``()`` ``sigma_n^2``; a regressor's target variance is ``var + noise``.
    """

    mean: Float[Array, " p"]
    var: Float[Array, ""]
    noise: Float[Array, ""]


def _check_params(config: SOGPConfig, params: SOGPParams) -> None:
    if not isinstance(params, SOGPParams):
        raise TypeError(f"params: expected SOGPParams, got {type(params).__name__}")
    config.kernel_fn.check_params(params.kernel, dim=config.dim, tau=config.tau)
    for name, leaf in (("log_noise", params.log_noise), ("eps", params.eps)):
        if jnp.shape(leaf) != ():
            raise ValueError(f"params.{name}: expected a scalar, got shape {jnp.shape(leaf)}")
    leaves = jax.tree_util.tree_leaves(params)
    if not all(is_tracer(x) for x in leaves):
        concrete = [x for x in leaves if not is_tracer(x)]
        if not all(np.all(np.isfinite(np.asarray(x))) for x in concrete):  # numpy: no staging
            raise ValueError("params: every log hyper-parameter and eps must be finite")
        if not is_tracer(params.eps) and float(params.eps) < 0:
            raise ValueError(f"params.eps: must be >= 0, got {float(params.eps)}")


def init(config: SOGPConfig, params: SOGPParams) -> SOGPState:
    """An empty model (no BVs) with hyper-parameters ``params``.

    The dtype of the state is that of ``params.log_noise``.
    """
    _check_params(config, params)
    dtype = jnp.asarray(params.log_noise).dtype
    m, p = config.slots, config.n_outputs
    eye = jnp.eye(m, dtype=dtype)
    return SOGPState(
        params=params,
        basis=jnp.zeros((m, config.tau, config.dim), dtype),
        targets=jnp.zeros((m, p), dtype),
        stamp=jnp.zeros((m,), jnp.int32),
        mean=jnp.zeros((m, p), dtype),
        cov=eye,
        gram=eye,
        inv_sqrt=eye,
        qc_diag=jnp.zeros((m,), dtype),
        active=jnp.zeros((m,), bool),
        size=jnp.zeros((), jnp.int32),
        n_seen=jnp.zeros((), jnp.int32),
        n_skipped=jnp.zeros((), jnp.int32),
        n_deleted=jnp.zeros((), jnp.int32),
    )


def active_mask(state: SOGPState) -> Bool[Array, " M"]:
    """``(M,)`` true on active BV slots."""
    return state.active


def _active_block(state: SOGPState, a):
    mask = active_mask(state)
    return jnp.where(mask[:, None] & mask[None, :], a, 0.0)


def precision(state: SOGPState) -> Float[Array, "M M"]:
    """``Q = K_B^{-1} = W^T W`` on the active block (zero elsewhere). For inspection."""
    w = state.inv_sqrt
    return _active_block(state, w.T @ w)


def alpha(state: SOGPState) -> Float[Array, "M p"]:
    """Csato–Opper ``alpha = W^T mean`` (``(M, p)``, zero on inactive slots)."""
    return jnp.where(active_mask(state)[:, None], skinny.tmatmul(state.inv_sqrt, state.mean), 0.0)


def covariance_correction(state: SOGPState) -> Float[Array, "M M"]:
    """Csato–Opper ``C = W^T (cov - I) W`` (NSD; zero off the active block)."""
    w = state.inv_sqrt
    eye = jnp.eye(w.shape[0], dtype=w.dtype)
    return _active_block(state, w.T @ (state.cov - eye) @ w)
