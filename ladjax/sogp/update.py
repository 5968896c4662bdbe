"""The sparse online GP update (Csato & Opper 2002) on fixed-shape state.

Numerics (float32 is the default for speed):

- ``Q = K_B^{-1}`` is never propagated by its rank-one recursion. The state keeps ``K_B`` and
  an inverse square root ``W`` of it; novelty is ``gamma = k* - |W k|^2``, a full update
  appends ``W``'s new row in O(m^2), and a deletion is an orthogonal (Householder) change of
  the whitened coordinates, also O(m^2).
- Every step re-orthonormalises one row of ``W`` against ``K_B`` (cycling through the slots,
  O(m^2)), which keeps the round-off of the deletions from accumulating without an O(m^3)
  re-factorisation, so no step costs more than another (``SOGPConfig.refactor_every`` still
  offers the periodic re-factorisation).
- ``gamma`` is clamped at zero and a sample is added only if ``gamma > max(eps, 100 u) k*``
  (``u`` the dtype's unit round-off), so a round-off-sized pivot never enters ``W``.
- Variances are ``gamma + w^T cov w`` (both terms >= 0), floored at ``u k*``.
- Inside jit a non-finite sample is given zero weight: the posterior and the BV set are
  untouched, ``n_seen`` and ``n_skipped`` count it (no ``NaN`` ever reaches the state).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jaxtyping import Array, Float

from ladjax._branch import run_if
from ladjax._compat import Tracer
from ladjax.data.validate import check_array
from ladjax.sogp import skinny
from ladjax.sogp.config import SOGPConfig
from ladjax.sogp.floors import noise_variance
from ladjax.sogp.likelihoods import gaussian_coefficients, probit_coefficients
from ladjax.sogp.state import SOGPState, UpdateInfo, active_mask


def validate_window(config: SOGPConfig, x, name: str = "x", dtype=None):
    """Check one input window ``(tau, dim)`` (shape and dtype only) and return it as an array;
    with ``dtype`` (eager calls), in that dtype."""
    return check_array(
        name,
        x,
        (config.tau, config.dim),
        units=f"(one window: tau={config.tau} samples x dim={config.dim} features)",
        leading=(),
        dtype=dtype,
    )


def check_window(config: SOGPConfig, x, dtype, name: str = "x") -> Float[Array, "tau d"]:
    """Static check of one input window ``(tau, dim)``; cast to the state's dtype."""
    return validate_window(config, x, name).astype(dtype)


def validate_target(config: SOGPConfig, y, dtype=None):
    """Check one target (shape and dtype only): ``(p,)`` or scalar for a regressor, a scalar
    or ``(1,)`` label; returned as an array, not yet reshaped or cast. With ``dtype`` (eager
    calls), returned in that dtype with a scalar as ``(1,)``, so that both spellings share one
    program (labels not yet mapped to +-1)."""
    p = config.n_outputs
    what = (
        "(regression target)" if config.likelihood == "gaussian" else "(class label, > 0 positive)"
    )
    kind = "float" if config.likelihood == "gaussian" else "bool"
    host = y is not None and not isinstance(y, jax.Array | Tracer)
    if dtype is not None and p == 1 and host and np.ndim(y) == 0:
        y = np.reshape(y, (1,))  # on the host, before it goes to the device
    arr = check_array("y", y, (), units=what, kind=kind, dtype=dtype)
    if arr.shape not in ((p,),) + (((),) if p == 1 else ()):
        shape = f"({p},)" + (" or ()" if p == 1 else "")
        raise ValueError(f"y: expected shape {shape} {what}, got {arr.shape}")
    if dtype is not None and arr.shape != (p,):
        arr = arr.reshape(p)  # a JAX scalar
    return arr


def validate_sample(config: SOGPConfig, x, y, dtype):
    """``(x, y)`` checked as :func:`validate_window` and :func:`validate_target` do, in
    ``dtype``: what an eager call hands to its compiled update.

    The common spellings (a numpy window of the state's dtype and a float target: a Python
    or numpy scalar, or a ``(p,)`` array) take a numpy path of a few microseconds; the
    result is what the full check would give, left on the host (a compiled program takes
    numpy arrays as they are)."""
    fast = _host_sample(config, x, y, dtype)
    if fast is not None:
        return fast
    return validate_window(config, x, dtype=dtype), validate_target(config, y, dtype=dtype)


def _host_sample(config: SOGPConfig, x, y, dtype):
    if type(x) is not np.ndarray or x.shape != (config.tau, config.dim) or x.dtype != dtype:
        return None
    p = config.n_outputs
    if type(y) is float or isinstance(y, np.floating):
        if p != 1:
            return None
        return x, np.full((1,), y, dtype)
    if type(y) is np.ndarray and y.shape == (p,) and y.dtype.kind == "f":
        if config.likelihood == "probit" and y.dtype != dtype:
            return None
        return x, y.astype(dtype, copy=False)
    return None


def check_target(config: SOGPConfig, y, dtype) -> Float[Array, " p"]:
    """Static check of one target: ``(p,)`` or scalar for a regressor, scalar/(1,) label."""
    p = config.n_outputs
    arr = jnp.reshape(validate_target(config, y), (p,)).astype(dtype)
    if config.likelihood == "probit":
        # a non-finite label stays NaN, so the update skips it (NaN > 0 would read as -1)
        arr = jnp.where(jnp.isfinite(arr), jnp.where(arr > 0, 1.0, -1.0), jnp.nan).astype(dtype)
    return arr


def kernel_vector(config: SOGPConfig, state: SOGPState, x) -> Float[Array, " M"]:
    """``k(B, x)`` masked to the active slots."""
    k = config.kernel_fn(state.params.kernel, state.basis, x[None])
    return jnp.where(active_mask(state), k, 0.0)


def _coefficients(config: SOGPConfig, y, mu, s2, noise):
    if config.likelihood == "gaussian":
        return gaussian_coefficients(y, mu, s2, noise)
    return probit_coefficients(y, mu, s2, noise)


def _householder(h, hh, a):
    """``H a`` with ``H = I - 2 h h^T / hh`` (applied to the rows of ``a``)."""
    return a - (2.0 / hh) * jnp.outer(h, h @ a)


_ROW_TOL = 1e-3


class Posterior(NamedTuple):
    """The parts of the state that deletions and re-factorisations rewrite."""

    inv_sqrt: Array
    mean: Array
    cov: Array
    qc_diag: Array


def posterior(state: SOGPState) -> Posterior:
    """The :class:`Posterior` fields of ``state`` (shared with the rebuild)."""
    return Posterior(state.inv_sqrt, state.mean, state.cov, state.qc_diag)


def qc_diagonal(inv_sqrt, cov, active) -> Array:
    """``diag(Q + C) = diag(W^T cov W)`` on the active slots (0 elsewhere), in O(m^3): what
    :func:`update` tracks incrementally, recomputed from a fresh ``W`` and ``cov``."""
    return jnp.where(active, jnp.sum(inv_sqrt * (cov @ inv_sqrt), axis=0), 0.0)


def _pad_slot(a, slot, dtype):
    """Identity row/column at ``slot`` of a square matrix (the inactive-slot convention)."""
    cross = slot[:, None] | slot[None, :]
    return jnp.where(cross, jnp.where(slot[:, None] & slot[None, :], 1.0, 0.0).astype(dtype), a)


def _delete_posterior(
    config: SOGPConfig, post: Posterior, active, index=None
) -> tuple[Posterior, Array]:
    n = post.mean.shape[0]
    dtype = post.mean.dtype
    tiny = jnp.finfo(dtype).tiny
    w = post.inv_sqrt

    # Scores |alpha_i|^2 / (Q_ii + C_ii) (or / Q_ii), with Q + C = W^T cov W.
    alpha = skinny.tmatmul(w, post.mean)
    denom = post.qc_diag if config.deletion == "kl" else jnp.sum(w * w, axis=0)
    score = jnp.sum(alpha * alpha, axis=1) / jnp.maximum(denom, tiny)
    i = jnp.argmin(jnp.where(active, score, jnp.inf)) if index is None else index
    i = jnp.asarray(i, jnp.int32)
    slot = jnp.arange(n) == i

    # diag(Q + C) after deleting i: P' = P_{-i} - P_{:,i} P_{:,i}^T / P_ii, P = W^T cov W.
    col = w[:, i]
    p_col = w.T @ (post.cov @ col)
    qc_diag = post.qc_diag - p_col * p_col / jnp.maximum(p_col[i], tiny)

    # Reflect c = W[:, i] / |W[:, i]| onto -+e_i (h = c + sign(c_i) e_i, so |h|^2 >= 1).
    c = col / jnp.sqrt(jnp.maximum(col @ col, tiny))
    h = c + jnp.where(slot, jnp.where(c[i] < 0, -1.0, 1.0), 0.0).astype(dtype)
    hh = h @ h
    w = _householder(h, hh, w)
    mean = _householder(h, hh, post.mean)
    # H S H in one symmetric rank-2 update: S - b (h u^T + u h^T) + b^2 (h^T u) h h^T.
    b = 2.0 / hh
    u = post.cov @ h
    cov = post.cov - b * (jnp.outer(h, u) + jnp.outer(u, h)) + (b * b * (h @ u)) * jnp.outer(h, h)
    # Condition on the innovation coordinate i being 0, then drop it.
    c_i = cov[:, i]
    c_ii = jnp.maximum(c_i[i], tiny)
    mean = mean - jnp.outer(c_i, mean[i]) / c_ii
    cov = cov - jnp.outer(c_i, c_i) / c_ii
    new = Posterior(
        inv_sqrt=_pad_slot(w, slot, dtype),
        mean=mean.at[i].set(0.0),
        cov=_pad_slot(cov, slot, dtype),
        qc_diag=qc_diag.at[i].set(0.0),
    )
    return new, i


def _free_slot(state: SOGPState, i, do) -> SOGPState:
    """Mark slot ``i`` free where ``do`` (the posterior parts are already done).

    The slot's window, target, stamp and ``K_B`` row keep stale values: every consumer masks
    by ``active`` (and the next BV overwrites them), which saves work on every step.
    """
    slot = (jnp.arange(state.mean.shape[0]) == i) & do
    return state._replace(active=state.active & ~slot, size=state.size - do.astype(jnp.int32))


def delete(config: SOGPConfig, state: SOGPState, index=None) -> tuple[SOGPState, Array]:
    """Remove one BV: slot ``index``, or by default the active BV with the lowest score.

    :func:`update` calls this whenever a full update leaves ``capacity + 1`` BVs. Returns the
    new state and the freed slot.

    In whitened coordinates, Csato & Opper's deletion of BV ``i`` is: rotate the whitened
    basis so that coordinate ``i`` becomes BV ``i``'s innovation (its value given all other
    BVs, ``c^T v`` with ``c`` the normalised column ``i`` of ``W``), condition the whitened
    posterior on that coordinate being at its prior value 0, and drop it. The rotation is a
    Householder reflection, so the deletion is O(m^2), orthogonal (exact to round-off) and
    needs no compaction: slot ``i`` is simply freed. Expanding ``W^T (.) W`` recovers the
    textbook ``alpha``/``C``/``Q`` formulas.
    """
    post, i = _delete_posterior(config, posterior(state), state.active, index)
    new = state._replace(**post._asdict())
    return _free_slot(new, i, jnp.asarray(True)), i


def _refactor_posterior(post: Posterior, gram, active) -> Posterior:
    both = active[:, None] & active[None, :]
    chol = jnp.linalg.cholesky(jnp.where(both, gram, jnp.eye(gram.shape[0], dtype=gram.dtype)))
    eye = jnp.eye(chol.shape[0], dtype=chol.dtype)
    rot = (post.inv_sqrt @ chol).T
    cov = rot @ post.cov @ rot.T
    cov = 0.5 * (cov + cov.T)
    inv_sqrt = solve_triangular(chol, eye, lower=True)
    return Posterior(
        inv_sqrt=inv_sqrt,
        mean=skinny.matmul(rot, post.mean),
        cov=cov,
        qc_diag=qc_diagonal(inv_sqrt, cov, active),
    )


def refactor(state: SOGPState) -> SOGPState:
    """Re-derive ``W = L^{-1}`` from a fresh Cholesky factor of ``K_B``; O(m^3).

    The whitened posterior is carried into the new coordinates by ``R = (W_old L)^T`` so that
    predictions are unchanged (exactly, up to round-off; ``R`` is orthogonal when ``W_old``
    is exact). Called by :func:`update` every ``config.refactor_every`` samples.
    """
    post = _refactor_posterior(posterior(state), state.gram, state.active)
    return state._replace(**post._asdict())


def _reorthonormalise_row(post: Posterior, gram, active, j) -> Posterior:
    """One row of ``W`` made ``K_B``-orthonormal to the others again; O(m^2).

    The Householder deletions keep ``W K_B W^T = I`` only up to a round-off that accumulates.
    Instead of an O(m^3) re-factorisation now and then (a stall of one step in many), every
    step corrects one row ``j`` (cycling through the slots): with ``c = W K_B w_j``,
    ``w_j <- (w_j - sum_{i != j} c_i w_i) / n``, ``n^2 = c_j - sum_{i != j} c_i^2``, which makes
    row ``j``'s error second order in the others'; a cycle through all rows squares the
    error. ``W' = T W`` with ``T = I + e_j t^T``, and the whitened posterior goes along as
    ``mean' = T^{-T} mean``, ``cov' = T^{-T} cov T^{-1}`` (both O(m^2): ``T^{-1}`` is
    rank-one too), so ``alpha = W^T mean`` and ``Q + C = W^T cov W`` are unchanged: the
    predictions move only as ``Q = W^T W`` becomes a better ``K_B^{-1}``, as after a
    re-factorisation. An inactive row, or one so far off that ``n^2`` is not positive, is
    left as it is.
    """
    dtype = post.mean.dtype
    w = post.inv_sqrt
    slot = jnp.arange(w.shape[0]) == j
    w_j = jnp.where(active, w[j], 0.0)
    g = jnp.where(active, gram @ w_j, 0.0)  # K_B w_j on the active block
    c = w @ g  # c_i = w_i^T K_B w_j (0 on inactive rows)
    off = jnp.where(slot | ~active, 0.0, c)
    n2 = c[j] - off @ off
    drift = jnp.maximum(jnp.max(jnp.abs(off)), jnp.abs(c[j] - 1.0))
    ok = active[j] & (n2 > 0.25) & (drift > _ROW_TOL)
    n = jnp.sqrt(jnp.where(ok, n2, 1.0))
    t = jnp.where(ok, jnp.where(slot, 1.0 / n - 1.0, -off / n), 0.0).astype(dtype)
    s = n  # 1 / (1 + t_j)
    inv_sqrt = w.at[j].add(t @ w)
    mean = post.mean - s * jnp.outer(t, post.mean[j])
    u = post.cov[j]
    cov = post.cov - s * (jnp.outer(t, u) + jnp.outer(u, t)) + (s * s * u[j]) * jnp.outer(t, t)
    return post._replace(inv_sqrt=inv_sqrt, mean=mean, cov=cov)


class _Assimilated(NamedTuple):
    """One sample's effect on the whitened posterior (shared by :func:`grow` and the
    classifier rebuild's replay, which keeps its own books of the BV windows)."""

    inv_sqrt: Array  # W with the new BV's row where ``full``
    mean: Array
    cov: Array
    full: Array  # the sample entered slot ``free`` as a BV
    free: Array  # the first free slot
    t: Array  # the update direction: mean += scale t q^T, cov += scale r t t^T
    scale_r: Array  # scale * r
    w_row: Array  # W's new row (used where ``full``)
    info: UpdateInfo  # ``deleted`` is -1


def assimilate(config: SOGPConfig, params, post: Posterior, active, size, k, y, ok) -> _Assimilated:
    """The posterior after one sample with kernel vector ``k`` (0 on inactive slots) and
    target ``y``. Where not ``ok``, ``y`` must be finite (zeros) and ``k`` finite; then
    ``q = r = 0`` and nothing changes."""
    dtype = post.mean.dtype
    u = jnp.finfo(dtype).eps
    noise = noise_variance(params.log_noise)
    kss = config.amplitude_fn(params.kernel)
    w = post.inv_sqrt @ k
    gamma = jnp.maximum(kss - w @ w, 0.0)
    sw = post.cov @ w
    mu = w @ post.mean
    s2 = jnp.maximum(gamma + w @ sw, u * kss)
    q, r = _coefficients(config, y, mu, s2, noise)
    q = jnp.where(ok, q, 0.0)
    r = jnp.where(ok, r, 0.0)

    full = ok & ((gamma > jnp.maximum(params.eps, 100.0 * u) * kss) | (size == 0))
    free = jnp.argmin(active)  # first free slot (one always exists: M = capacity + 1)
    slot = jnp.arange(post.mean.shape[0]) == free
    g = jnp.sqrt(jnp.maximum(gamma, u * kss))
    # Full: the new whitened coordinate (prior N(0, 1)) enters with W's new row
    # [-w^T W / g, 1 / g] (the inverse of L's new row [w, g]).
    # Projected: the sample acts through its projection w on the current basis, scaled by
    # eta = 1 / (1 + gamma r) (Csato & Opper).
    t = jnp.where(full & slot, g, sw)
    scale = jnp.where(full, 1.0, 1.0 / (1.0 + gamma * r))
    mean = post.mean + scale * jnp.outer(t, q)
    cov = post.cov + (scale * r) * jnp.outer(t, t)
    w_row = jnp.where(slot, 1.0 / g, -(w @ post.inv_sqrt) / g)
    inv_sqrt = post.inv_sqrt.at[free].set(jnp.where(full, w_row, post.inv_sqrt[free]))
    info = UpdateInfo(
        mean=mu,
        var=s2,
        gamma=gamma,
        novelty=gamma / kss,
        full=full,
        deleted=jnp.asarray(-1, jnp.int32),
        skipped=~ok,
    )
    return _Assimilated(inv_sqrt, mean, cov, full, free, t, scale * r, w_row, info)


def grow(config: SOGPConfig, state: SOGPState, x, y, k=None) -> tuple[SOGPState, UpdateInfo]:
    """:func:`update` up to, not including, the deletion that restores ``capacity``.

    A full update puts ``x`` into the first free slot, so the result may hold
    ``capacity + 1`` BVs; the counters ``n_seen``, ``n_skipped`` and ``n_deleted`` are left
    as they are and ``info.deleted`` is -1. ``k``: optional ``kernel_vector(config, state,
    x)`` computed beforehand.
    """
    dtype = state.mean.dtype
    x = check_window(config, x, dtype)
    y = check_target(config, y, dtype)
    # A non-finite sample is replaced by zeros and given zero weight (q = r = 0, no new BV),
    # which leaves mean, cov and the BV set exactly as they were.
    ok = jnp.all(jnp.isfinite(x)) & jnp.all(jnp.isfinite(y))
    x = jnp.where(ok, x, 0.0)
    y = jnp.where(ok, y, 0.0)
    k = kernel_vector(config, state, x) if k is None else jnp.where(ok, k, 0.0)
    a = assimilate(config, state.params, posterior(state), state.active, state.size, k, y, ok)
    full, free = a.full, a.free
    slot = jnp.arange(state.mean.shape[0]) == free

    # New row/column of K_B; in place.
    k_row = jnp.where(slot, config.amplitude_fn(state.params.kernel), k)
    gram = state.gram.at[free].set(jnp.where(full, k_row, state.gram[free]))
    gram = gram.at[:, free].set(jnp.where(full, k_row, state.gram[:, free]))
    # diag(Q + C) = diag(W^T cov W) gains scale r (W^T t)^2, and w_row^2 from the new row.
    wt = a.inv_sqrt.T @ a.t
    qc_diag = state.qc_diag + a.scale_r * wt * wt + jnp.where(full, a.w_row * a.w_row, 0.0)
    grown = state._replace(
        basis=state.basis.at[free].set(jnp.where(full, x, state.basis[free])),
        targets=state.targets.at[free].set(jnp.where(full, y, state.targets[free])),
        stamp=state.stamp.at[free].set(jnp.where(full, state.n_seen, state.stamp[free])),
        mean=a.mean,
        cov=a.cov,
        gram=gram,
        inv_sqrt=a.inv_sqrt,
        qc_diag=qc_diag,
        active=state.active | (full & slot),
        size=state.size + full.astype(jnp.int32),
    )
    return grown, a.info


def update(
    config: SOGPConfig, state: SOGPState, x, y, *, refactor_now=None, k=None
) -> tuple[SOGPState, UpdateInfo]:
    """Assimilate one sample ``(x, y)``; returns ``(new_state, info)``.

    Args:
        config: static configuration.
        state: current state.
        x: ``(tau, dim)`` input window.
        y: regression: ``(p,)`` (or ``()`` when ``p == 1``) target; classification: a label,
            ``y > 0`` the positive class (``+1``/``True``), else negative (``-1``/``0``).
        refactor_now: optional bool scalar overriding the re-factorisation schedule
            (default: on every ``config.refactor_every``-th deletion, inside the deletion
            branch). Under ``vmap`` pass a flag computed from an *unbatched* step counter,
            so that the re-factorisation stays a branch instead of becoming a select that
            runs on every step.
        k: optional ``kernel_vector(config, state, x)`` computed beforehand (same state and
            window), e.g. by the OIESGP objective's forward pass.
    """
    grown, info = grow(config, state, x, y, k)
    ok = ~info.skipped

    # Only the posterior parts go through the branches (smaller operands, cheaper branches);
    # the freed slot is marked outside.
    over = grown.size > config.capacity
    post = posterior(grown)
    keep = lambda p: (p, jnp.asarray(0, jnp.int32))
    remove = lambda p: _delete_posterior(config, p, grown.active)

    def remove_and_refactor(p):
        p, i = _delete_posterior(config, p, grown.active)
        still = grown.active & (jnp.arange(p.mean.shape[0]) != i)
        return _refactor_posterior(p, grown.gram, still), i

    if refactor_now is None:
        # Own schedule: W drifts only through deletions, so re-factorise on every
        # `refactor_every`-th deletion, inside the same branch (one conditional per step).
        if config.refactor_every > 0:
            due = (state.n_deleted + 1) % config.refactor_every == 0
            index = jnp.where(over, jnp.where(due, 2, 1), 0)
            post, freed = jax.lax.switch(index, [keep, remove, remove_and_refactor], post)
        else:
            post, freed = jax.lax.cond(over, remove, keep, post)
        new = _free_slot(grown._replace(**post._asdict()), freed, over)
    else:
        # External (typically unbatched) schedule: a separate branch that stays a branch
        # under vmap even when the deletion predicate is batched.
        post, freed = jax.lax.cond(over, remove, keep, post)
        new = _free_slot(grown._replace(**post._asdict()), freed, over)
        post = run_if(
            refactor_now, lambda p: _refactor_posterior(p, new.gram, new.active), posterior(new)
        )
        new = new._replace(**post._asdict())
    # W's round-off, corrected a row a step (O(m^2), no branch; see _reorthonormalise_row)
    post = _reorthonormalise_row(posterior(new), new.gram, new.active, state.n_seen % config.slots)
    new = new._replace(**post._asdict())
    deleted = jnp.where(over, freed, -1)
    new = new._replace(n_deleted=state.n_deleted + over.astype(jnp.int32))
    # A finite sample whose update would still leave a non-finite posterior (an absurd
    # target, a float32 overflow) is skipped and counted like a non-finite one: the model
    # is never poisoned.
    finite = (
        jnp.all(jnp.isfinite(new.mean))
        & jnp.all(jnp.isfinite(new.cov))
        & jnp.all(jnp.isfinite(new.inv_sqrt))
        & jnp.all(jnp.isfinite(new.qc_diag))
    )
    new = jax.tree_util.tree_map(lambda n, o: jnp.where(finite, n, o), new, state)
    skipped = ~ok | ~finite
    new = new._replace(
        n_seen=state.n_seen + 1,
        n_skipped=state.n_skipped + skipped.astype(jnp.int32),
    )
    return new, info._replace(deleted=jnp.where(finite, deleted, -1), skipped=skipped)
