"""Evaluation metrics for the LAD policy: AUC, RMSE, NLPD, precision/recall.

Every metric is a pure function of arrays whose **leading axis indexes samples** (``N``), so
it can be jitted and vmapped over a batch of runs or configurations. Each takes an optional
boolean ``mask`` of shape ``(N,)``: entries where it is ``False`` are ignored, which is how the
padded demonstration arrays of :mod:`ladjax.data` are scored. Masked-out entries may hold any
value (including NaN); they never reach the result.

Undefined results (no valid samples, a class that never occurs, ...) are NaN rather than an
error, so a vmapped sweep never has to branch.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Bool, Float, Shaped

__all__ = ["auc", "nlpd", "precision_recall", "rmse"]

_LOG_2PI = math.log(2.0 * math.pi)


def _valid(mask: ArrayLike | None, n: int) -> Bool[Array, " N"]:
    """The mask as a boolean ``(N,)`` array (all ``True`` when ``None``)."""
    if mask is None:
        return jnp.ones((n,), dtype=bool)
    mask = jnp.asarray(mask, dtype=bool)
    if mask.shape != (n,):
        raise ValueError(f"mask must have shape ({n},), got {mask.shape}")
    return mask


def _expand(x: Array, ndim: int) -> Array:
    """Append unit axes to ``x`` up to ``ndim`` axes (so ``(N,)`` broadcasts on ``(N, p)``)."""
    return jnp.reshape(x, x.shape + (1,) * (ndim - x.ndim))


def _safe_divide(num: Array, den: Array) -> Array:
    """``num / den`` where ``den > 0``, NaN elsewhere (no 0/0 in the traced graph)."""
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1), jnp.nan)


def auc(
    scores: Float[ArrayLike, " N"],
    labels: Shaped[ArrayLike, " N"],
    mask: Bool[ArrayLike, " N"] | None = None,
) -> Float[Array, ""]:
    """Area under the ROC curve by the Mann–Whitney statistic, ties counted one half.

    ``AUC = (1 / (n_+ n_-)) sum_{i in +} sum_{j in -} ([s_i > s_j] + 0.5 [s_i = s_j])``,
    the probability that a random positive outscores a random negative. Computed in
    ``O(N log N)``: the negative scores are sorted once (masked and positive entries pushed to
    ``+inf`` past the ``n_-`` real ones) and each positive is located by binary search.

    Args:
        scores: ``(N,)`` real scores, larger meaning "more positive" (e.g. ``p(h = 1 | x)``);
            any monotone transform gives the same AUC. Valid entries must not be NaN.
        labels: ``(N,)`` classes: bool, ``{0, 1}`` or ``{-1, +1}``; positive means ``> 0``.
        mask: optional ``(N,)`` bool, ``False`` entries ignored.

    Returns:
        Scalar AUC in ``[0, 1]`` (dimensionless); NaN when there is no valid positive or no
        valid negative.
    """
    scores = jnp.asarray(scores)
    scores = scores.astype(jnp.result_type(scores.dtype, float))
    labels = jnp.asarray(labels)
    if scores.ndim != 1:
        raise ValueError(f"scores: expected shape (N,) (one score a sample), got {scores.shape}")
    if labels.shape != scores.shape:
        raise ValueError(
            f"labels: expected shape {scores.shape} (that of scores), got {labels.shape}"
        )
    valid = _valid(mask, scores.shape[0])
    pos = (labels > 0) & valid
    neg = (labels <= 0) & valid
    n_pos = jnp.sum(pos)
    n_neg = jnp.sum(neg)

    negatives = jnp.sort(jnp.where(neg, scores, jnp.inf))
    # Clipping at n_neg keeps +inf padding out of the counts, even for a score of +inf.
    below = jnp.minimum(jnp.searchsorted(negatives, scores, side="left"), n_neg)
    below_or_tied = jnp.minimum(jnp.searchsorted(negatives, scores, side="right"), n_neg)
    wins = 0.5 * (below + below_or_tied).astype(scores.dtype)
    u = jnp.sum(jnp.where(pos, wins, 0))
    return _safe_divide(u, n_pos.astype(scores.dtype) * n_neg.astype(scores.dtype))


def rmse(
    pred: Float[ArrayLike, " N *p"],
    target: Float[ArrayLike, " N *p"],
    mask: Bool[ArrayLike, " N"] | None = None,
) -> Float[Array, " *p"]:
    """Root mean squared error over the valid samples, dividing by their number ``N``.

    ``RMSE_j = sqrt((1 / N) sum_i (pred_ij - target_ij)^2)``, separately for each output
    ``j`` (the paper reports linear and angular velocity separately).

    Args:
        pred: ``(N,)`` or ``(N, p)`` predictions, in the units of ``target``.
        target: same shape as ``pred``, e.g. demonstrated ``(linear m/s, angular rad/s)``.
        mask: optional ``(N,)`` bool, ``False`` samples ignored.

    Returns:
        ``()`` for ``(N,)`` inputs, ``(p,)`` per-output RMSE for ``(N, p)`` inputs, in the units
        of ``target``; NaN when no sample is valid.
    """
    pred = jnp.asarray(pred)
    target = jnp.asarray(target)
    if pred.shape != target.shape:
        raise ValueError(f"pred {pred.shape} and target {target.shape} must have one shape")
    valid = _expand(_valid(mask, target.shape[0]), target.ndim)
    sq = jnp.where(valid, jnp.square(pred - target), 0)
    n = jnp.sum(valid, axis=0).astype(sq.dtype)
    return jnp.sqrt(_safe_divide(jnp.sum(sq, axis=0), n))


def nlpd(
    mean: Float[ArrayLike, " N *p"],
    var: Float[ArrayLike, " N *q"],
    target: Float[ArrayLike, " N *p"],
    mask: Bool[ArrayLike, " N"] | None = None,
) -> Float[Array, " *p"]:
    """Mean negative log predictive density of Gaussian predictions.

    ``NLPD_j = (1 / N) sum_i [0.5 log(2 pi v_ij) + 0.5 (y_ij - m_ij)^2 / v_ij]``, in nats,
    per output ``j`` like :func:`rmse`. Lower is better; unlike RMSE it penalises
    over-confident (too small) variances.

    Args:
        mean: ``(N,)`` or ``(N, p)`` predictive means, in the units of ``target``.
        var: total predictive variance (latent variance plus noise), units ``target^2``:
            ``(N,)`` (``q`` empty: one variance shared by all outputs, as the SOGP predicts)
            or the shape of ``target``. Valid entries must be positive.
        target: observed values, same shape as ``mean``.
        mask: optional ``(N,)`` bool, ``False`` samples ignored.

    Returns:
        ``()`` or ``(p,)`` mean NLPD in nats; NaN when no sample is valid.
    """
    mean = jnp.asarray(mean)
    target = jnp.asarray(target)
    if mean.shape != target.shape:
        raise ValueError(f"mean {mean.shape} and target {target.shape} must have one shape")
    var = _expand(jnp.asarray(var), target.ndim)
    valid = _expand(_valid(mask, target.shape[0]), target.ndim)
    var = jnp.where(valid, var, 1)  # keep log() of masked entries finite
    nlp = 0.5 * (_LOG_2PI + jnp.log(var) + jnp.square(target - mean) / var)
    nlp = jnp.where(valid, nlp, 0)
    n = jnp.sum(jnp.broadcast_to(valid, nlp.shape), axis=0).astype(nlp.dtype)
    return _safe_divide(jnp.sum(nlp, axis=0), n)


def precision_recall(
    predicted: Shaped[ArrayLike, " N"],
    actual: Shaped[ArrayLike, " N"],
    mask: Bool[ArrayLike, " N"] | None = None,
) -> tuple[Float[Array, ""], Float[Array, ""]]:
    """Precision and recall of binary assist decisions against the demonstrated ``h``.

    ``precision = TP / (TP + FP)`` (of the steps the policy assisted, the fraction where the
    demonstrator helped), ``recall = TP / (TP + FN)`` (of the steps the demonstrator helped,
    the fraction the policy caught).

    Args:
        predicted: ``(N,)`` the policy's decisions: bool, ``{0, 1}`` or ``{-1, +1}``
            (positive = assist = ``> 0``).
        actual: ``(N,)`` demonstrated ``h``, same encodings.
        mask: optional ``(N,)`` bool, ``False`` entries ignored.

    Returns:
        ``(precision, recall)``, dimensionless scalars; precision is NaN when nothing valid
        was predicted positive, recall NaN when nothing valid is actually positive.
    """
    predicted = jnp.asarray(predicted) > 0
    actual = jnp.asarray(actual) > 0
    valid = _valid(mask, predicted.shape[0])
    dtype = jnp.result_type(float)
    tp = jnp.sum(predicted & actual & valid).astype(dtype)
    predicted_pos = jnp.sum(predicted & valid).astype(dtype)
    actual_pos = jnp.sum(actual & valid).astype(dtype)
    return _safe_divide(tp, predicted_pos), _safe_divide(tp, actual_pos)
