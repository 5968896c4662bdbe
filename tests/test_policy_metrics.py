"""Policy metrics (DESIGN §3.5): hand-computed cases, scikit-learn / scipy references, masks,
vmap, jit and the NaN conventions."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.stats import norm
from sklearn.metrics import mean_squared_error, roc_auc_score

from ladjax.policy.metrics import auc, nlpd, precision_recall, rmse

N_MAX = 12  # every hypothesis example is padded to this length, so each jit compiles once

auc_jit = jax.jit(auc)
rmse_jit = jax.jit(rmse)
nlpd_jit = jax.jit(nlpd)


# ---------------------------------------------------------------- AUC, by hand


def test_auc_ties_count_one_half():
    # positives 0.4, 0.8; negatives 0.1, 0.4. Pairs (pos, neg):
    # (0.4, 0.1) = 1, (0.4, 0.4) = 1/2, (0.8, 0.1) = 1, (0.8, 0.4) = 1  ->  3.5 / 4.
    scores = jnp.array([0.1, 0.4, 0.4, 0.8])
    assert float(auc(scores, jnp.array([0, 1, 0, 1]))) == pytest.approx(0.875)


@pytest.mark.parametrize(
    ("scores", "labels", "expected"),
    [
        ([0.1, 0.2, 0.3, 0.4], [0, 0, 1, 1], 1.0),  # perfect ranking
        ([0.1, 0.2, 0.3, 0.4], [1, 1, 0, 0], 0.0),  # reversed
        ([0.5, 0.5, 0.5, 0.5], [0, 1, 0, 1], 0.5),  # all tied
        ([0.3, 0.1, 0.2], [1, 0, 1], 1.0),  # order of entries is irrelevant
        # pos {0.2, 0.9}, neg {0.2, 0.2, 0.5}: 0.2 -> 1/2 + 1/2 + 0, 0.9 -> 3  => 4 / 6
        ([0.2, 0.2, 0.2, 0.5, 0.9], [1, 0, 0, 0, 1], 2 / 3),
    ],
)
def test_auc_hand_cases(scores, labels, expected):
    assert float(auc(jnp.array(scores), jnp.array(labels))) == pytest.approx(expected)


def test_auc_label_encodings_agree():
    scores = jnp.array([0.1, 0.4, 0.4, 0.8, 0.3])
    as_bool = jnp.array([False, True, False, True, True])
    ref = float(auc(scores, as_bool))
    assert float(auc(scores, as_bool.astype(int))) == ref
    assert float(auc(scores, jnp.where(as_bool, 1.0, -1.0))) == ref


@pytest.mark.parametrize("labels", [np.ones(1), np.ones((4, 1)), np.ones(3)])
def test_auc_refuses_labels_of_another_shape(labels):
    with pytest.raises(ValueError, match=r"labels: expected shape \(4,\)"):
        auc(np.arange(4.0), labels)


def test_auc_infinite_scores_are_counted():
    # a +inf negative must not be confused with the +inf padding of the sorted negatives
    scores = jnp.array([jnp.inf, jnp.inf, 0.0, -jnp.inf])
    labels = jnp.array([1, 0, 1, 0])
    # pos {inf, 0}, neg {inf, -inf}: inf -> 1/2 + 1, 0 -> 1  => 2.5 / 4
    assert float(auc(scores, labels)) == pytest.approx(0.625)


@pytest.mark.parametrize(
    ("labels", "mask"),
    [
        ([1, 1, 1], None),  # no negatives
        ([0, 0, 0], None),  # no positives
        ([1, 0, 0], [False, True, True]),  # the only positive is masked out
        ([1, 0, 0], [False, False, False]),  # nothing valid
    ],
)
def test_auc_undefined_is_nan(labels, mask):
    assert math.isnan(float(auc(jnp.array([0.1, 0.2, 0.3]), jnp.array(labels), mask)))


# ---------------------------------------------------------------- AUC vs scikit-learn


@st.composite
def padded_scores(draw):
    """Scores with many ties, labels and a mask of length ``N_MAX``; masked scores are NaN."""
    scores = np.array(draw(st.lists(st.integers(0, 5), min_size=N_MAX, max_size=N_MAX))) / 5.0
    labels = np.array(draw(st.lists(st.booleans(), min_size=N_MAX, max_size=N_MAX)))
    mask = np.array(draw(st.lists(st.booleans(), min_size=N_MAX, max_size=N_MAX)))
    assume(labels[mask].any() and not labels[mask].all())
    return np.where(mask, scores, np.nan), labels, mask


@given(padded_scores())
def test_auc_matches_sklearn_on_masked_subarray(example):
    scores, labels, mask = example
    expected = roc_auc_score(labels[mask], scores[mask])
    assert float(auc_jit(scores, labels, mask)) == pytest.approx(expected, abs=1e-12)
    # the unpadded sub-array gives the same answer without a mask
    assert float(auc(scores[mask], labels[mask])) == pytest.approx(expected, abs=1e-12)


@given(padded_scores())
def test_auc_is_symmetric_under_negation(example):
    scores, labels, mask = example
    total = auc_jit(scores, labels, mask) + auc_jit(-scores, labels, mask)
    assert float(total) == pytest.approx(1.0)


def test_auc_continuous_scores_match_sklearn(rng):
    scores = rng.normal(size=500)
    labels = rng.random(500) < 1 / (1 + np.exp(-2 * scores))
    assert float(auc(scores, labels)) == pytest.approx(roc_auc_score(labels, scores), abs=1e-12)


# ---------------------------------------------------------------- RMSE


def test_rmse_by_hand_divides_by_n():
    assert float(rmse(jnp.array([1.0, 2.0, 3.0]), jnp.ones(3))) == pytest.approx(math.sqrt(5 / 3))


def test_rmse_per_output():
    pred = jnp.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.5]])
    target = jnp.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    out = rmse(pred, target)
    assert out.shape == (2,)
    np.testing.assert_allclose(out, [math.sqrt(5 / 3), math.sqrt(0.25 / 3)])


@given(
    st.lists(st.booleans(), min_size=N_MAX, max_size=N_MAX),
    st.integers(0, 2**31 - 1),
)
def test_rmse_matches_sklearn_on_masked_subarray(mask, seed):
    mask = np.array(mask)
    assume(mask.any())
    rng = np.random.default_rng(seed)
    pred, target = rng.normal(size=(2, N_MAX, 2))
    pred[~mask] = np.nan  # padding never reaches the result
    expected = np.sqrt(mean_squared_error(target[mask], pred[mask], multioutput="raw_values"))
    np.testing.assert_allclose(rmse_jit(pred, target, mask), expected, rtol=1e-12)
    np.testing.assert_allclose(rmse(pred[mask], target[mask]), expected, rtol=1e-12)


def test_rmse_no_valid_sample_is_nan():
    assert math.isnan(float(rmse(jnp.ones(3), jnp.zeros(3), jnp.zeros(3, bool))))
    assert np.isnan(rmse(jnp.ones((0, 2)), jnp.zeros((0, 2)))).all()


# ---------------------------------------------------------------- NLPD


def test_nlpd_by_hand():
    # one sample at the mean with unit variance: 0.5 log(2 pi)
    assert float(nlpd(jnp.zeros(1), jnp.ones(1), jnp.zeros(1))) == pytest.approx(
        0.5 * math.log(2 * math.pi)
    )


@pytest.mark.parametrize("shared_var", [True, False])
def test_nlpd_matches_scipy(rng, shared_var):
    mean, target = rng.normal(size=(2, N_MAX, 2))
    var = rng.uniform(0.05, 2.0, size=(N_MAX,) if shared_var else (N_MAX, 2))
    mask = rng.random(N_MAX) < 0.6
    mask[0] = True
    var_full = np.broadcast_to(var[:, None] if shared_var else var, target.shape)
    expected = -norm.logpdf(target[mask], mean[mask], np.sqrt(var_full[mask])).mean(axis=0)
    mean[~mask] = np.nan
    padded_var = np.where(mask if shared_var else mask[:, None], var, 0.0)  # log(0) if used
    out = nlpd_jit(mean, padded_var, target, mask)
    assert out.shape == (2,)
    np.testing.assert_allclose(out, expected, rtol=1e-12)


def test_nlpd_scalar_output_and_nan():
    mean, var, target = jnp.array([0.0, 1.0]), jnp.array([1.0, 4.0]), jnp.array([0.5, -1.0])
    expected = -norm.logpdf(np.asarray(target), np.asarray(mean), np.sqrt(var)).mean()
    assert float(nlpd(mean, var, target)) == pytest.approx(expected)
    assert math.isnan(float(nlpd(mean, var, target, jnp.zeros(2, bool))))


# ---------------------------------------------------------------- precision / recall


def test_precision_recall_by_hand():
    predicted = jnp.array([1, 1, 1, 0, 0, 1])
    actual = jnp.array([True, False, True, True, False, False])
    # TP = 2 (0, 2), FP = 2 (1, 5), FN = 1 (3)
    p, r = precision_recall(predicted, actual)
    assert (float(p), float(r)) == pytest.approx((0.5, 2 / 3))
    # masking out the two false positives
    p, r = precision_recall(predicted, actual, jnp.array([1, 0, 1, 1, 1, 0], bool))
    assert (float(p), float(r)) == pytest.approx((1.0, 2 / 3))
    # {-1, +1} encoding
    p2, r2 = precision_recall(2 * predicted - 1, jnp.where(actual, 1, -1))
    assert (float(p2), float(r2)) == pytest.approx((0.5, 2 / 3))


def test_precision_recall_undefined_is_nan():
    p, r = precision_recall(jnp.zeros(3, bool), jnp.array([True, False, False]))
    assert math.isnan(float(p)) and float(r) == 0.0
    p, r = precision_recall(jnp.array([True, False, False]), jnp.zeros(3, bool))
    assert float(p) == 0.0 and math.isnan(float(r))


# ---------------------------------------------------------------- masks, vmap, jit


def test_masked_entries_do_not_change_results(rng):
    n = 10
    mask = np.arange(n) < 7
    scores, pred, target = rng.normal(size=(3, n))
    labels = np.arange(n) % 2 == 0
    var = rng.uniform(0.1, 1.0, n)
    garbage = np.where(mask, 1.0, np.nan)
    junk_labels = np.where(mask, labels, ~labels)
    assert float(auc(scores * garbage, junk_labels, mask)) == float(auc(scores[:7], labels[:7]))
    assert float(rmse(pred * garbage, target, mask)) == float(rmse(pred[:7], target[:7]))
    assert float(nlpd(pred, var * garbage, target, mask)) == pytest.approx(
        float(nlpd(pred[:7], var[:7], target[:7]))
    )
    assert precision_recall(junk_labels, labels, mask) == precision_recall(labels[:7], labels[:7])


def test_vmap_over_batch_equals_loop(rng):
    b, n = 4, N_MAX
    scores, pred, target = rng.normal(size=(3, b, n))
    labels = rng.random((b, n)) < 0.5
    var = rng.uniform(0.1, 1.0, (b, n))
    mask = rng.random((b, n)) < 0.8
    mask[1] = False  # one fully padded run: NaN in the batch, no error
    batched = {
        "auc": jax.vmap(auc)(scores, labels, mask),
        "rmse": jax.vmap(rmse)(pred, target, mask),
        "nlpd": jax.vmap(nlpd)(pred, var, target, mask),
        "pr": jnp.stack(jax.vmap(precision_recall)(pred > 0, labels, mask), axis=-1),
    }
    looped = {
        "auc": [auc(scores[i], labels[i], mask[i]) for i in range(b)],
        "rmse": [rmse(pred[i], target[i], mask[i]) for i in range(b)],
        "nlpd": [nlpd(pred[i], var[i], target[i], mask[i]) for i in range(b)],
        "pr": [jnp.stack(precision_recall(pred[i] > 0, labels[i], mask[i])) for i in range(b)],
    }
    for name, value in batched.items():
        np.testing.assert_allclose(value, np.stack(looped[name]), rtol=1e-12, err_msg=name)
    assert np.isnan(batched["auc"][1]) and np.isnan(batched["rmse"][1])


def test_jit_float32():
    scores = jnp.array([0.1, 0.4, 0.4, 0.8], jnp.float32)
    labels = jnp.array([0, 1, 0, 1])
    out = jax.jit(auc)(scores, labels)
    assert out.dtype == jnp.float32 and float(out) == pytest.approx(0.875)
    out = jax.jit(rmse)(scores, jnp.zeros(4, jnp.float32), labels > 0)
    assert out.dtype == jnp.float32 and float(out) == pytest.approx(math.sqrt(0.4))


def test_bad_mask_shape_raises():
    with pytest.raises(ValueError, match="mask"):
        auc(jnp.zeros(3), jnp.zeros(3), jnp.ones(4, bool))
