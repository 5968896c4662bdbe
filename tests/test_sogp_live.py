"""``ladjax.sogp.live``: the same update on a packed state, one vector in and one out."""

from __future__ import annotations

import jax
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ladjax import sogp

TAU, DIM, CAP = 3, 2, 6
_LIVE: dict = {}


def _learner(kind: str, dtype):
    """One (learner, live learner) pair per setting (one compile each)."""
    key = (kind, np.dtype(dtype).name)
    if key not in _LIVE:
        if kind == "classifier":
            gp = sogp.classifier(capacity=CAP, tau=TAU, dim=DIM)
        else:
            gp = sogp.regressor(capacity=CAP, tau=TAU, dim=DIM, n_outputs=2 if kind == "p2" else 1)
        _LIVE[key] = gp, sogp.live(gp, dtype)
    return _LIVE[key]


def _target(kind, x, rng):
    if kind == "classifier":
        return float(x[-1, 0] > 0)
    if kind == "p2":
        return np.array([np.sin(x[-1, 0]), np.cos(x[-1, 1])])
    return float(np.sin(x[-1, 0]) + 0.1 * rng.normal())


def _leaves_equal(a, b):
    return all(
        np.array_equal(np.asarray(u), np.asarray(v), equal_nan=True)
        for u, v in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True)
    )


@settings(max_examples=6, deadline=None)
@given(
    kind=st.sampled_from(["regressor", "p2", "classifier"]),
    dtype=st.sampled_from([np.float32, np.float64]),
    seed=st.integers(0, 2**16),
    n=st.integers(1, 3 * CAP),
)
def test_live_update_is_bit_identical_to_the_eager_update(kind, dtype, seed, n):
    gp, live = _learner(kind, dtype)
    rng = np.random.default_rng(seed)
    state = gp.init(gp.params(lengthscale=0.8, amplitude=0.5, noise=0.05, dtype=dtype))
    packed = live.pack(state)
    for _ in range(n):  # past capacity: deletions included
        x = rng.normal(size=(TAU, DIM)).astype(dtype)
        y = _target(kind, x, rng)
        state, info = gp.update(state, x, np.asarray(y, dtype))
        packed, live_info = live.update(packed, x, y)
        for field in sogp.UpdateInfo._fields:
            want, got = np.asarray(getattr(info, field)), getattr(live_info, field)
            assert np.dtype(np.asarray(got).dtype) == want.dtype, field
            np.testing.assert_array_equal(got, want, err_msg=field)
    assert _leaves_equal(live.unpack(packed), state)
    x = rng.normal(size=(TAU, DIM)).astype(dtype)
    pred, live_pred = gp.predict(state, x), live.predict(packed, x)
    for field in sogp.Prediction._fields:
        np.testing.assert_array_equal(getattr(live_pred, field), np.asarray(getattr(pred, field)))
    assert isinstance(live_pred.value(), sogp.Prediction)


def test_one_program_whatever_the_target_type_and_no_retrace():
    gp, live = _learner("regressor", np.float32)
    packed = live.pack(gp.init(gp.params(dtype=np.float32)))
    rng = np.random.default_rng(0)
    for y in (0.5, 1, np.float64(0.2), np.float32(0.1), np.array(0.3), True):
        packed, _ = live.update(packed, rng.normal(size=(TAU, DIM)), y)
    assert live.update._cache_size() == 1
    live.predict(packed, rng.normal(size=(TAU, DIM)))
    live.predict(packed, rng.normal(size=(TAU, DIM)).astype(np.float32))
    assert live.predict._cache_size() == 1


def test_a_non_finite_sample_is_skipped_and_counted_and_leaves_the_model():
    gp, live = _learner("regressor", np.float32)
    rng = np.random.default_rng(1)
    packed = live.pack(gp.init(gp.params(dtype=np.float32)))
    for _ in range(4):
        packed, _ = live.update(packed, rng.normal(size=(TAU, DIM)), 0.3)
    before = live.unpack(packed)
    x = rng.normal(size=(TAU, DIM))
    x[1, 0] = np.nan
    packed, info = live.update(packed, x, 0.1)
    assert bool(info.skipped) and not bool(info.full)
    after = live.unpack(packed)
    assert int(after.n_skipped) == int(before.n_skipped) + 1
    for field in ("mean", "cov", "inv_sqrt", "basis", "active"):
        np.testing.assert_array_equal(getattr(after, field), getattr(before, field))


def test_bad_inputs_get_one_line_errors_that_name_the_field():
    gp, live = _learner("regressor", np.float32)
    packed = live.pack(gp.init(gp.params(dtype=np.float32)))
    with pytest.raises(ValueError, match=r"x: expected a window of shape \(3, 2\)"):
        live.update(packed, np.zeros((2, 3)), 0.0)
    with pytest.raises(ValueError, match="y: expected a scalar target"):
        live.update(packed, np.zeros((TAU, DIM)), [0.0, 1.0])
    with pytest.raises(ValueError, match="state: expected an unbatched float32 SOGPState"):
        live.pack(jax.tree_util.tree_map(lambda a: a[None], gp.init(gp.params(dtype=np.float32))))
    with pytest.raises(ValueError, match="got float64"):
        live.pack(gp.init(gp.params(dtype=np.float64)))
    with pytest.raises(TypeError, match="gp: expected ladjax.sogp.SparseOnlineGP"):
        sogp.live("regressor")


def test_the_update_donates_the_state_and_pack_copies_it():
    gp, live = _learner("regressor", np.float32)
    state = gp.init(gp.params(dtype=np.float32))
    packed = live.pack(state)
    new, _ = live.update(packed, np.zeros((TAU, DIM)), 0.0)
    assert all(a.is_deleted() for a in packed.small)
    assert not any(a.is_deleted() for a in jax.tree_util.tree_leaves(state))
    assert len(new.small) + len(new.large) <= 4


def test_without_the_periodic_refactorisation_w_stays_exact_in_float32():
    """``refactor_every=0`` (the live setting) relies on the per-step re-orthonormalisation
    alone: after thousands of float32 deletions ``Q K_B`` is still the identity to round-off,
    and predictions match those of the periodic re-factorisation."""
    rng = np.random.default_rng(5)
    n = 3000
    xs = rng.normal(size=(n, TAU, DIM)).astype(np.float32)  # every window novel
    ys = (np.sin(xs[:, -1, 0]) + 0.1 * rng.normal(size=n)).astype(np.float32)
    states = {}
    for every in (0, 64):
        gp = sogp.regressor(capacity=10, tau=TAU, dim=DIM, refactor_every=every)
        state = gp.init(gp.params(lengthscale=1.0, amplitude=0.5, noise=0.01, dtype=np.float32))
        states[every], _ = jax.lax.scan(lambda s, xy, gp=gp: gp.update(s, *xy), state, (xs, ys))
    s0 = states[0]
    assert int(s0.n_deleted) > 2000 and int(s0.n_skipped) == 0
    a = np.asarray(s0.active)
    q = np.asarray(sogp.precision(s0), np.float64)[np.ix_(a, a)]
    k = np.asarray(s0.gram, np.float64)[np.ix_(a, a)]
    np.testing.assert_allclose(q @ k, np.eye(int(a.sum())), atol=1e-4)
    x = rng.normal(size=(TAU, DIM)).astype(np.float32)
    gp = sogp.regressor(capacity=10, tau=TAU, dim=DIM)
    p0, p64 = gp.predict(s0, x), gp.predict(states[64], x)
    np.testing.assert_allclose(np.asarray(p0.mean), np.asarray(p64.mean), atol=1e-4)
    np.testing.assert_allclose(float(p0.var), float(p64.var), rtol=1e-3, atol=1e-6)
