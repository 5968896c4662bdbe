"""Deletion keeps the model consistent: capacity, Q = inv(K_B), C + Q PSD, KL identities."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from ladjax import kernels, sogp

TAU, D, CAP, T = 3, 2, 5, 30


def _checks(gp, state):
    """Per-state invariants, inside jit: m, |Q K_B - I|, min eig(C + Q), |K_B - k(B, B)|."""
    a = state.active
    both = a[:, None] & a[None, :]
    k_true = kernels.gram(gp.config.kernel_fn, state.params.kernel, state.basis)
    k_true = jnp.where(both, k_true, jnp.eye(a.size))
    q = sogp.precision(state)
    eye_a = jnp.where(both, jnp.eye(a.size), 0.0)
    qk = jnp.max(jnp.abs(q @ k_true - eye_a))
    cq = sogp.covariance_correction(state) + q
    eig = jnp.linalg.eigvalsh(jnp.where(both, cq, jnp.eye(a.size)))[0]
    return state.size, qk, eig, jnp.max(jnp.where(both, jnp.abs(state.gram - k_true), 0.0))


def _run(gp):
    def run(state, xs, ys):
        def body(s, xy):
            s, info = gp.update(s, *xy)
            return s, (info.deleted, *_checks(gp, s))

        return jax.lax.scan(body, state, (xs, ys))

    return jax.jit(run)


REG = sogp.regressor(CAP, TAU, D)
CLS = sogp.classifier(CAP, TAU, D)
REG_ALPHA = sogp.regressor(CAP, TAU, D, deletion="alpha")
RUNS = {id(g): _run(g) for g in (REG, CLS, REG_ALPHA)}


@given(st.integers(0, 2**31 - 1), st.sampled_from([0.0, 1e-3, 0.05]), st.sampled_from([0, 1, 2]))
def test_deletion_invariants(seed, eps, which):
    gp = (REG, CLS, REG_ALPHA)[which]
    r = np.random.default_rng(seed)
    x = r.normal(size=(T, TAU, D))
    y = np.sign(r.normal(size=T)) if which == 1 else r.normal(size=T)
    params = gp.params(lengthscale=1.0, amplitude=0.5, noise=0.1, eps=eps, dtype=jnp.float64)
    _, (deleted, size, qk, eig, gram_err) = RUNS[id(gp)](
        gp.init(params), jnp.asarray(x), jnp.asarray(y)
    )
    assert int(size.max()) <= CAP
    assert (np.asarray(deleted) >= 0).sum() > 0  # deletions did happen
    assert float(qk.max()) < 1e-8
    assert float(eig.min()) > -1e-10
    assert float(gram_err.max()) < 1e-12


_FITS = {}


def _filled(gp, seed, n=CAP + 1, eps=0.0):
    """A state after n random samples (one jitted scan per learner and length)."""
    r = np.random.default_rng(seed)
    params = gp.params(lengthscale=1.0, amplitude=0.5, noise=0.1, eps=eps, dtype=jnp.float64)
    key = (gp.config, n)
    if key not in _FITS:
        _FITS[key] = jax.jit(
            lambda s, xs, ys: jax.lax.scan(lambda s, xy: (gp.update(s, *xy)[0], None), s, (xs, ys))[
                0
            ]
        )
    xs, ys = r.normal(size=(n, TAU, D)), r.normal(size=n)
    if gp.config.likelihood == "probit":
        ys = np.sign(ys)
    return _FITS[key](gp.init(params), jnp.asarray(xs), jnp.asarray(ys)), r


BIG = sogp.regressor(CAP + 3, TAU, D)
BIG_REG = sogp.regressor(CAP + 2, TAU, D)
BIG_CLS = sogp.classifier(CAP + 2, TAU, D)
PRED = {id(g): jax.jit(jax.vmap(g.predict, (None, 0))) for g in (BIG, BIG_REG, BIG_CLS, REG)}
DELETE = {
    id(g): jax.jit(lambda s, i, g=g: sogp.delete(g.config, s, i)) for g in (BIG, BIG_REG, BIG_CLS)
}
UPDATE = {id(g): jax.jit(g.update) for g in (BIG_REG, BIG_CLS)}


@given(st.integers(0, 2**31 - 1))
def test_deleting_a_bv_with_zero_alpha_keeps_the_mean(seed):
    big = BIG
    state, r = _filled(big, seed, n=CAP)
    # Make BV j irrelevant to the mean: zero its alpha row (mean = W^{-T} alpha).
    j = int(r.integers(CAP))
    alpha = np.array(sogp.alpha(state))
    alpha[j] = 0.0
    mean = np.linalg.solve(np.asarray(state.inv_sqrt).T, alpha)
    state = state._replace(mean=jnp.asarray(mean))
    xs = jnp.asarray(r.normal(size=(6, TAU, D)))
    before = PRED[id(big)](state, xs)
    after_state, slot = DELETE[id(big)](state, None)  # score 0: it is the one deleted
    assert int(slot) == j
    after = PRED[id(big)](after_state, xs)
    np.testing.assert_allclose(after.mean, before.mean, rtol=1e-10, atol=1e-12)


@given(st.integers(0, 2**31 - 1), st.sampled_from(["gaussian", "probit"]))
def test_deleting_the_last_added_bv_equals_the_projected_update(seed, likelihood):
    gp = BIG_REG if likelihood == "gaussian" else BIG_CLS
    state, r = _filled(gp, seed, n=4)
    x = jnp.asarray(r.normal(size=(TAU, D)) * 0.7)
    y = 1.0 if likelihood == "probit" else float(r.normal())
    full_state, info = UPDATE[id(gp)](state, x, y)  # eps = 0: becomes a BV
    assert bool(info.full)
    slot = int(np.flatnonzero(np.asarray(full_state.active) & ~np.asarray(state.active))[0])
    deleted, _ = DELETE[id(gp)](full_state, slot)
    no_add = state._replace(params=state.params._replace(eps=jnp.asarray(10.0)))
    projected, pinfo = UPDATE[id(gp)](no_add, x, y)
    assert not bool(pinfo.full)
    np.testing.assert_allclose(sogp.alpha(deleted), sogp.alpha(projected), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(
        sogp.covariance_correction(deleted),
        sogp.covariance_correction(projected),
        rtol=1e-10,
        atol=1e-11,
    )
    xs = jnp.asarray(r.normal(size=(5, TAU, D)))
    a = PRED[id(gp)](deleted, xs)
    b = PRED[id(gp)](projected, xs)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.var, b.var, rtol=1e-10, atol=1e-12)


def test_refactor_leaves_predictions_unchanged():
    state, r = _filled(REG, 3, n=20, eps=1e-3)
    xs = jnp.asarray(r.normal(size=(6, TAU, D)))
    a = PRED[id(REG)](state, xs)
    b = PRED[id(REG)](jax.jit(sogp.refactor)(state), xs)
    np.testing.assert_allclose(a.mean, b.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.var, b.var, rtol=1e-10, atol=1e-12)
