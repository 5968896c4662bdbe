"""Rebuild a sparse online GP on its current basis vectors with (new) hyper-parameters.

This is the only O(capacity^3) operation of the OIESGP: after a hyper-parameter step the
posterior is recomputed from the BVs alone.

- Regression: the exact GP on the BVs with the targets stored when each BV arrived:
  ``alpha = (K_B + sigma_n^2 I)^{-1} y_B``, ``C = -(K_B + sigma_n^2 I)^{-1}``, computed in the
  whitened form ``mean = (L^T L + s I)^{-1} L^T y_B``, ``cov = s (L^T L + s I)^{-1}`` (push-
  through and Woodbury identities; ``s = sigma_n^2``), which is as well conditioned as
  ``(K_B + s I)`` rather than ``K_B``.
- Classification: the online (ADF) update re-run over the stored BVs in arrival order.

**A rebuild discards what non-BV samples contributed** (the projected updates of samples that
did not become BVs): predictions change unless every sample so far became a BV. The OIESGP
reports the size of that change in its per-step info.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve, solve_triangular

from ladjax.kernels import amplitude
from ladjax.sogp import skinny
from ladjax.sogp.config import SOGPConfig, SOGPParams
from ladjax.sogp.floors import jitter, noise_variance
from ladjax.sogp.state import SOGPState, active_mask, init
from ladjax.sogp.update import assimilate, posterior, qc_diagonal


def bv_gram(config: SOGPConfig, state: SOGPState, params: SOGPParams | None = None):
    """``K_B`` recomputed from the BVs (identity on inactive slots)."""
    p = state.params if params is None else params
    a = active_mask(state)
    both = a[:, None] & a[None, :]
    k = config.slot_gram_fn(p.kernel, jnp.moveaxis(state.basis, -3, -1))
    return jnp.where(both, k, jnp.eye(a.shape[0], dtype=k.dtype))


def _new_prior(config: SOGPConfig, state: SOGPState, params: SOGPParams):
    """Active-block mask, identity, ``K_B`` under ``params`` and its Cholesky factor."""
    a = active_mask(state)
    gram = bv_gram(config, state, params)
    eye = jnp.eye(a.shape[0], dtype=state.mean.dtype)
    # float32: a relative jitter on the active diagonal keeps the factorisation finite
    rel = jitter(eye.dtype)
    lift = jnp.where(a, rel * amplitude(params.kernel), 0.0) * eye if rel else 0.0
    chol = jnp.linalg.cholesky(gram + lift)
    return a[:, None] & a[None, :], eye, gram, chol


def _rebuild_regression(config: SOGPConfig, state: SOGPState, params: SOGPParams) -> SOGPState:
    both, eye, gram, chol = _new_prior(config, state, params)
    l0 = jnp.where(both, chol, 0.0)
    noise = noise_variance(params.log_noise)
    system = jnp.linalg.cholesky(l0.T @ l0 + noise * eye)
    mean = cho_solve((system, True), skinny.tmatmul(l0, state.targets))
    cov = noise * cho_solve((system, True), eye)
    return _whitened_state(state, params, gram, chol, mean, cov)


def _whitened_state(state: SOGPState, params, gram, chol, mean, cov) -> SOGPState:
    """Assemble a state from ``K_B``, its Cholesky factor and a whitened posterior."""
    a = active_mask(state)
    both = a[:, None] & a[None, :]
    eye = jnp.eye(a.shape[0], dtype=state.mean.dtype)
    cov = 0.5 * (cov + cov.T)
    inv_sqrt = solve_triangular(chol, eye, lower=True)
    return state._replace(
        params=params,
        mean=jnp.where(a[:, None], mean, 0.0),
        cov=jnp.where(both, cov, eye),
        gram=gram,
        inv_sqrt=inv_sqrt,
        qc_diag=qc_diagonal(inv_sqrt, cov, a),
    )


def _rebuild_replay(config: SOGPConfig, state: SOGPState, params: SOGPParams) -> SOGPState:
    a = active_mask(state)
    n = a.shape[0]
    order = jnp.argsort(jnp.where(a, state.stamp, jnp.iinfo(jnp.int32).max)).astype(jnp.int32)
    # Every kernel value the replay needs, in one batched evaluation under the new
    # hyper-parameters; the replay gathers its kernel vectors from it instead of evaluating
    # them one BV at a time (51 sequential kernel rows at the paper's capacity).
    gram = bv_gram(config, state, params)
    fresh = init(config, params._replace(eps=jnp.zeros_like(params.eps)))  # every BV re-enters
    # A slot replays only if it is active and its window and target are finite (a skipped
    # sample: zero target, zero kernel vector), decided once for all slots.
    ok_all = a & jnp.all(jnp.isfinite(state.basis), axis=(1, 2))
    ok_all = ok_all & jnp.all(jnp.isfinite(state.targets), axis=1)
    ys = jnp.where(ok_all[:, None], state.targets, 0.0)  # (M, p)

    def body(carry, i):
        # ``src[j]``: the slot of ``state`` whose BV sits in replayed slot ``j`` (a BV that
        # is no longer novel under the new hyper-parameters is projected and takes no slot).
        # The loop carries the posterior, the replayed slots' mask and count, and ``src``: the
        # windows, targets, stamps and ``K_B`` of the replayed slots are gathered through
        # ``src`` afterwards (``post.qc_diag`` stays as it is; it is recomputed at the end).
        post, active, size, src = carry
        ok = ok_all[i]
        k = jnp.where(active & ok, gram[src, i], 0.0)
        step = assimilate(config, fresh.params, post, active, size, k, ys[i], ok)
        full, free = step.full, step.free
        post = post._replace(inv_sqrt=step.inv_sqrt, mean=step.mean, cov=step.cov)
        active = active.at[free].set(active[free] | full)
        src = src.at[free].set(jnp.where(full, i, src[free]))
        return (post, active, size + full.astype(jnp.int32), src), None

    start = (posterior(fresh), fresh.active, fresh.size, jnp.zeros((n,), jnp.int32))
    # On an accelerator every trip of a loop waits for the host to read its predicate, and a
    # rebuild is a loop over all ``capacity`` slots: unrolled by ten it makes a tenth of the
    # trips, with the same arithmetic in the same order. A CPU loops at no such cost, and
    # the unrolled body would only lengthen its compile.
    unroll = 1 if jax.default_backend() == "cpu" else min(n, 10)
    (post, active, size, src), _ = jax.lax.scan(body, start, order, unroll=unroll)
    both = active[:, None] & active[None, :]
    return state._replace(
        params=params,
        basis=jnp.where(active[:, None, None], state.basis[src], fresh.basis),
        targets=jnp.where(active[:, None], state.targets[src], fresh.targets),
        stamp=jnp.where(active, state.stamp[src], 0),
        mean=post.mean,
        cov=post.cov,
        gram=jnp.where(both, gram[src][:, src], fresh.gram),
        inv_sqrt=post.inv_sqrt,
        qc_diag=qc_diagonal(post.inv_sqrt, post.cov, active),
        active=active,
        size=size,
        n_deleted=fresh.n_deleted,
    )


def reprior(config: SOGPConfig, state: SOGPState, params: SOGPParams) -> SOGPState:
    """Carry the posterior over to new hyper-parameters keeping *all* it has learned.

    The current posterior over the BV values, ``q(f_B) = N(mu, Sigma)``, is the prior
    ``N(0, K_B)`` times a Gaussian *site* ``N(f_B; y~, Sigma~)`` that summarises every sample
    absorbed so far (BVs and projected samples alike). The site does not depend on the
    kernel, so under new hyper-parameters the posterior is the new prior ``K_B'`` times the
    same site. In whitened coordinates (old ``v = W f_B ~ N(m, S)``, new
    ``v' = L'^{-1} f_B``, ``R = W L'``): ``S' = (I + R^T (S^{-1} - I) R)^{-1}``,
    ``m' = S' R^T S^{-1} m``. With unchanged hyper-parameters ``R`` is orthogonal and the
    predictions are exactly unchanged. O(m^3).

    The noise variance of a Gaussian likelihood enters only through the site (it is not
    re-weighted); a likelihood-noise change acts on new samples.
    """
    both, eye, gram, chol = _new_prior(config, state, params)
    rot = state.inv_sqrt @ chol
    s_chol = jnp.linalg.cholesky(state.cov)
    s_inv = cho_solve((s_chol, True), eye)
    site_prec = jnp.where(both, s_inv - eye, 0.0)
    site_prec = 0.5 * (site_prec + site_prec.T)
    site_mean = cho_solve((s_chol, True), state.mean)
    system = jnp.linalg.cholesky(eye + rot.T @ site_prec @ rot)
    cov = cho_solve((system, True), eye)
    mean = cho_solve((system, True), skinny.tmatmul(rot, site_mean))
    return _whitened_state(state, params, gram, chol, mean, cov)


def rebuild(
    config: SOGPConfig,
    state: SOGPState,
    params: SOGPParams | None = None,
    *,
    method: str = "bvs",
) -> SOGPState:
    """The state recomputed for hyper-parameters ``params`` (default: its own).

    Args:
        state: a model as :func:`ladjax.sogp.update` leaves it (at most ``capacity`` BVs;
            the classifier's replay relies on it and carries no deletion).
        method: ``"bvs"``: from the BVs alone (regression: exact GP on the BVs with their
            stored targets; classification: the online update re-run over the BVs in
            arrival order) — **discards what non-BV samples contributed**. ``"sites"``: keep
            everything learned and change only the prior (:func:`reprior`).

    Differentiable in ``params`` (the OIESGP's exact mode differentiates through it).
    """
    p = state.params if params is None else params
    if method == "sites":
        return reprior(config, state, p)
    if method != "bvs":
        raise ValueError(f"method: expected 'bvs' or 'sites', got {method!r}")
    if config.likelihood == "gaussian":
        return _rebuild_regression(config, state, p)
    return _rebuild_replay(config, state, p)
