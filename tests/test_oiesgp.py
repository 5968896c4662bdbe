"""OIESGP: SNGD hyper-parameter adaptation on top of the sparse online GP (DESIGN §3.3)."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import count_branches
from hypothesis import example, given
from hypothesis import strategies as st
from scipy.stats import rankdata

from ladjax import data, kernels, sogp

TAU, D = 3, 2


# Behaviour in float32 (where users run) in the default suite; the float64 repeats are slow.
_DTYPES = [pytest.param(jnp.float64, marks=pytest.mark.slow), jnp.float32]


def _scan(update):
    return jax.jit(lambda s, xs, ys: jax.lax.scan(lambda c, xy: update(c, *xy), s, (xs, ys)))


def auc(scores, labels):
    """Mann–Whitney AUC, ties counted one half."""
    ranks = rankdata(scores)
    pos = labels > 0
    n1, n0 = pos.sum(), (~pos).sum()
    return (ranks[pos].sum() - n1 * (n1 + 1) / 2) / (n1 * n0)


REG = sogp.oiesgp_regressor(12, TAU, D)
CLS = sogp.oiesgp_classifier(12, TAU, D)
FIT = {"reg": _scan(REG.update), "cls": _scan(CLS.update)}


def _state(kind, seed, n=10, eps=1e-3):
    model = REG if kind == "reg" else CLS
    r = np.random.default_rng(seed)
    xs, ys = r.normal(size=(n, TAU, D)), r.normal(size=n)
    if kind == "cls":
        ys = np.sign(ys)
    params = model.params(
        lengthscale=1.2, amplitude=0.4, noise=0.1, rho=1.3, eps=eps, dtype=jnp.float64
    )
    state, _ = FIT[kind](model.init(params), jnp.asarray(xs), jnp.asarray(ys))
    return model, state, r


def dense_objective(model, state, theta, x, y):
    """The per-step objective written densely: alpha and C as constants, k and k* from theta."""
    gp = state.gp
    alpha = jax.lax.stop_gradient(sogp.alpha(gp))
    c = jax.lax.stop_gradient(sogp.covariance_correction(gp))
    kernel, log_noise = jax.flatten_util.ravel_pytree((gp.params.kernel, gp.params.log_noise))[1](
        theta
    )
    k = jnp.where(gp.active, kernels.recursive_ard(kernel, gp.basis, x[None]), 0.0)
    mu = k @ alpha
    s2 = jnp.exp(kernel.log_amplitude) + k @ c @ k + jnp.exp(log_noise)
    if model.config.likelihood == "gaussian":
        return jnp.sum(-0.5 * (y - mu) ** 2 / s2 - 0.5 * jnp.log(2 * jnp.pi * s2))
    return jax.scipy.special.log_ndtr(y[0] * mu[0] / jnp.sqrt(s2))


def _fd(f, theta, h=1e-6):
    """Central differences of ``f`` along every axis of ``theta``, all in one ``vmap``."""
    e = h * jnp.eye(theta.size, dtype=theta.dtype)
    return (jax.vmap(f)(theta + e) - jax.vmap(f)(theta - e)) / (2 * h)


_GRADIENTS = {}


def _gradients(kind):
    """Jitted ``(ours, dense, finite differences)`` of one model's objective (one compile per
    kind for all the examples: op by op they cost about 1 s an example)."""
    if kind not in _GRADIENTS:
        model = REG if kind == "reg" else CLS

        def ours(state, th, x, y):
            return jax.grad(lambda t: model.objective(state, t, x, y))(th)

        def dense(state, th, x, y):
            return jax.grad(lambda t: dense_objective(model, state, t, x, y))(th)

        def fd(state, th, x, y):
            return _fd(lambda t: model.objective(state, t, x, y), th)

        _GRADIENTS[kind] = (jax.jit(ours), jax.jit(dense), jax.jit(fd))
    return _GRADIENTS[kind]


@given(st.integers(0, 2**31 - 1), st.sampled_from(["reg", "cls"]))
def test_gradient_equals_dense_formula_and_finite_differences(seed, kind):
    _, state, r = _state(kind, seed)
    x = jnp.asarray(r.normal(size=(TAU, D)))
    y = jnp.array([1.0]) if kind == "cls" else jnp.array([float(r.normal())])
    theta = jax.flatten_util.ravel_pytree((state.gp.params.kernel, state.gp.params.log_noise))[0]
    grad_ours, grad_dense, fd = _gradients(kind)
    ours = grad_ours(state, theta, x, y)
    np.testing.assert_allclose(ours, grad_dense(state, theta, x, y), rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(ours, fd(state, theta, x, y), rtol=1e-5, atol=1e-8)


def test_variance_gradient_has_the_plus_sign():
    """d s2 / d theta = d k* + 2 k^T C dk (the reference code flips the second term's sign)."""
    _, state, r = _state("reg", 3)
    gp = state.gp
    x = jnp.asarray(r.normal(size=(TAU, D)) * 0.3)
    c = sogp.covariance_correction(gp)

    def kvec(log_ls):
        p = gp.params.kernel._replace(log_lengthscale=log_ls)
        return jnp.where(gp.active, kernels.recursive_ard(p, gp.basis, x[None]), 0.0)

    ls = gp.params.kernel.log_lengthscale
    dk = jax.jacfwd(kvec)(ls)  # (M, d)
    k = kvec(ls)
    analytic = 2 * k @ c @ dk  # d k*/d log_ls = 0
    s2 = lambda log_ls: kvec(log_ls) @ c @ kvec(log_ls)
    np.testing.assert_allclose(jax.grad(s2)(ls), analytic, rtol=1e-10)
    assert np.abs(analytic).max() > 1e-6  # the term matters here


def test_sngd_step_solves_fisher_system_on_a_hand_case():
    sn = sogp.SNGD(
        learning_rate=1.0,
        opt_interval=3,
        fisher_reg=0.5,
        clip=100.0,
        warmup=0,
        lower=None,
        upper=None,
    )
    theta0 = jnp.array([0.1, -0.2], jnp.float64)
    state = sn.init(theta0)
    grads = [jnp.array([1.0, 0.0]), jnp.array([0.5, 2.0]), jnp.array([-1.0, 1.0])]
    for i, g in enumerate(grads):
        state, info = sn.update(g, state)
        assert bool(info.stepped) == (i == 2)
    g = np.array(grads)
    fisher = (0.5 * np.eye(2) + g.T @ g) / (1 + 3)
    delta = np.linalg.solve(fisher, g.mean(0))
    np.testing.assert_allclose(state.theta, theta0 + delta, rtol=1e-12)
    np.testing.assert_allclose(state.average, theta0 + delta, rtol=1e-12)  # one iterate so far
    assert int(state.count) == 0 and float(jnp.abs(state.fisher_sum).max()) == 0.0
    # a second step: Polyak average of the two iterates
    first = state.theta
    for gg in grads:
        state, _ = sn.update(gg, state)
    np.testing.assert_allclose(state.average, (first + state.theta) / 2, rtol=1e-12)


def test_sngd_clip_bounds_mask_warmup_and_stop():
    sn = sogp.SNGD(
        learning_rate=10.0,
        opt_interval=1,
        clip=0.25,
        warmup=2,
        lower=-0.1,
        upper=0.3,
        mask=(True, False),
        stop_tol=1e-3,
        stop_patience=2,
    )
    state = sn.init(jnp.zeros(2))
    state, info = sn.update(jnp.array([1.0, 1.0]), state)
    assert not bool(info.stepped)  # warm-up
    state, info = sn.update(jnp.array([1.0, 1.0]), state)
    assert bool(info.stepped)
    np.testing.assert_allclose(state.theta, [0.25, 0.0])  # clipped; masked entry frozen
    state, _ = sn.update(jnp.array([1.0, 1.0]), state)
    np.testing.assert_allclose(state.theta, [0.3, 0.0])  # box bound
    for _ in range(3):
        state, _ = sn.update(jnp.array([1.0, 1.0]), state)  # pinned at the bound: small steps
    assert bool(state.stopped)
    state, info = sn.update(jnp.array([-5.0, 0.0]), state)
    assert not bool(info.stepped)
    state, info = sn.update(jnp.array([jnp.nan, 0.0]), state)
    assert int(state.seen) == 7  # the non-finite gradient was not counted


@pytest.mark.parametrize("kind", ["reg", "cls"])
def test_exact_mode_matches_its_finite_differences(kind):
    model, state, r = _state(kind, 11)
    exact = sogp.OIESGP(model.config, model.sngd, exact=True)
    x = jnp.asarray(r.normal(size=(TAU, D)))
    y = jnp.array([1.0]) if kind == "cls" else jnp.array([0.3])
    theta = jax.flatten_util.ravel_pytree((state.gp.params.kernel, state.gp.params.log_noise))[0]
    f = jax.jit(lambda th: exact.objective(state, th, x, y))
    g = jax.grad(lambda th: exact.objective(state, th, x, y))(theta)
    np.testing.assert_allclose(g, _fd(f, theta, 1e-5), rtol=1e-5, atol=1e-7)
    # and it differs from the online-mode gradient (alpha, C now depend on theta)
    online = jax.grad(lambda th: model.objective(state, th, x, y))(theta)
    assert np.abs(np.asarray(g) - np.asarray(online)).max() > 1e-6


@pytest.mark.parametrize("kind", ["reg", "cls"])
def test_rebuild_with_unchanged_params_keeps_predictions_when_all_samples_are_bvs(kind):
    model, state, r = _state(kind, 5, n=10, eps=0.0)  # capacity 12 >= 10 samples, eps = 0
    assert int(state.gp.size) == 10
    rebuilt = jax.jit(lambda s: sogp.rebuild(model.config, s))(state.gp)
    xs = jnp.asarray(r.normal(size=(6, TAU, D)))
    pred = jax.jit(jax.vmap(lambda s, x: sogp.predict(model.config, s, x), (None, 0)))
    a, b = pred(state.gp, xs), pred(rebuilt, xs)
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(b.var, a.var, rtol=1e-10, atol=1e-12)


def test_rebuild_reports_the_change_when_samples_were_projected():
    model = sogp.oiesgp_regressor(12, TAU, D, sngd=sogp.SNGD(opt_interval=5, warmup=0))
    r = np.random.default_rng(2)
    params = model.params(lengthscale=1.0, amplitude=0.4, noise=0.1, eps=0.3, dtype=jnp.float64)
    xs, ys = r.normal(size=(40, TAU, D)) * 0.5, r.normal(size=40)
    _, info = _scan(model.update)(model.init(params), jnp.asarray(xs), jnp.asarray(ys))
    stepped = np.asarray(info.stepped)
    assert stepped.sum() >= 5 and (np.asarray(info.gp.full) == 0).sum() > 0
    shift = np.asarray(info.rebuild_shift)
    assert (shift[stepped] > 0).all() and (shift[~stepped] == 0).all()


def _relevance_stream(seed=0, n=3500):
    r = np.random.default_rng(seed)
    x = r.uniform(-2, 2, size=(n, 1, 12))
    y = np.sin(1.5 * x[:, 0, 0]) + 0.25 * x[:, 0, 1] ** 2 + 0.1 * r.normal(size=n)
    return x, y


def _nlpd(config, gp_state, xs, ys):
    pr = jax.jit(jax.vmap(lambda x: sogp.predict(config, gp_state, x)))(xs)
    v = np.asarray(pr.var + pr.noise, float)
    e = np.asarray(pr.mean[:, 0], float) - np.asarray(ys, float)
    return float(np.mean(0.5 * e**2 / v + 0.5 * np.log(2 * np.pi * v)))


@pytest.mark.parametrize("dtype", _DTYPES)
def test_feature_relevance_two_of_twelve_inputs(dtype):
    x, y = _relevance_stream()
    train, test = slice(0, 3000), slice(3000, None)
    model = sogp.oiesgp_regressor(50, 1, 12)
    p0 = model.params(lengthscale=1.0, amplitude=0.5, noise=0.1, eps=1e-3, dtype=dtype)
    xs, ys = jnp.asarray(x, dtype), jnp.asarray(y, dtype)
    state, info = _scan(model.update)(model.init(p0), xs[train], ys[train])
    assert np.isfinite(np.asarray(info.objective)).all()
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree_util.tree_leaves(state))
    ls = np.asarray(model.lengthscales(state))
    assert ls[2:].min() > ls[:2].max(), ls
    fixed = sogp.regressor(50, 1, 12)
    fstate, _ = _scan(fixed.update)(fixed.init(p0), xs[train], ys[train])
    assert _nlpd(model.config, state.gp, xs[test], ys[test]) < _nlpd(
        fixed.config, fstate, xs[test], ys[test]
    )


def _mg_rmse(model_update, state, windows, targets):
    _, info = _scan(model_update)(state, windows, targets)
    mean = info.gp.mean if hasattr(info, "gp") else info.mean
    err = np.asarray(mean[:, 0], float)[1500:] - np.asarray(targets, float)[1500:]
    return float(np.sqrt(np.mean(err**2))), info


@pytest.mark.parametrize("dtype", _DTYPES)
def test_mackey_glass_adaptation_recovers_from_mis_set_hyperparameters(dtype):
    """From mis-set initial values (sigma_f^2 and sigma_n^2 ten times too large), adaptation
    with the information-keeping rebuild beats the same values held fixed. (From Table 1's
    values neither rebuild beats fixed ones on this stream: see the OIESGP issue's note.)"""
    series = data.mackey_glass(3001, noise_std=0.01, seed=1)
    u, y = data.delay_embedding(series)
    windows, _ = data.windows_of(jnp.asarray(u, dtype), 10)
    targets = jnp.asarray(y[:, 0], dtype)
    kw = dict(lengthscale=3.0, amplitude=0.5, noise=0.1, eps=1e-3, dtype=dtype)
    fixed = sogp.regressor(30, 10, 1)
    adaptive = sogp.OIESGP(fixed.config, sogp.SNGD(), rebuild="sites")
    rmse_adapt, info = _mg_rmse(
        adaptive.update, adaptive.init(adaptive.params(**kw)), windows, targets
    )
    rmse_fixed, _ = _mg_rmse(fixed.update, fixed.init(fixed.params(**kw)), windows, targets)
    ard = sogp.regressor(30, 10, 1, kernel="ard")
    rmse_ard, _ = _mg_rmse(ard.update, ard.init(ard.params(**kw)), windows, targets)
    print(
        f"MG one-step RMSE: adaptive {rmse_adapt:.4f}, fixed {rmse_fixed:.4f}, "
        f"plain ARD {rmse_ard:.4f}"
    )
    assert np.isfinite(np.asarray(info.objective)).all()
    assert rmse_adapt < rmse_fixed


@pytest.mark.parametrize("dtype", _DTYPES)
def test_classification_adapts_to_a_shifted_boundary(dtype):
    r = np.random.default_rng(4)
    n = 2000
    x = r.uniform(-3, 3, size=(n, 1, 2))
    shift = np.where(np.arange(n) < n // 2, 0.0, 1.5)
    labels = np.where(x[:, 0, 0] > shift, 1.0, -1.0)
    kw = dict(lengthscale=4.0, amplitude=1.0, noise=0.05, eps=1e-3, dtype=dtype)
    xs, ys = jnp.asarray(x, dtype), jnp.asarray(labels, dtype)

    def online_auc(update, state, get):
        _, info = _scan(update)(state, xs, ys)
        mean, var = get(info)
        p = np.asarray(mean, float)[:, 0] / np.sqrt(np.asarray(var, float) + 0.05)
        return auc(p[n // 2 :], labels[n // 2 :]), info

    fixed = sogp.classifier(40, 1, 2)
    adaptive = sogp.OIESGP(fixed.config, sogp.SNGD(learning_rate=0.1), rebuild="sites")
    a_adapt, info = online_auc(
        adaptive.update, adaptive.init(adaptive.params(**kw)), lambda i: (i.gp.mean, i.gp.var)
    )
    a_fixed, _ = online_auc(fixed.update, fixed.init(fixed.params(**kw)), lambda i: (i.mean, i.var))
    print(f"shifted boundary, online AUC 2nd half: adaptive {a_adapt:.4f}, fixed {a_fixed:.4f}")
    assert np.isfinite(np.asarray(info.objective)).all()
    assert a_adapt > a_fixed


@pytest.mark.parametrize("kind", ["reg", "cls"])
def test_sites_rebuild_with_unchanged_params_is_exact_even_after_projections(kind):
    model, state, r = _state(kind, 8, n=30, eps=0.2)  # deletions and projections happened
    assert int(state.gp.n_seen) > int(state.gp.size)
    again = jax.jit(lambda s: sogp.rebuild(model.config, s, method="sites"))(state.gp)
    xs = jnp.asarray(r.normal(size=(6, TAU, D)))
    pred = jax.jit(jax.vmap(lambda s, x: sogp.predict(model.config, s, x), (None, 0)))
    a, b = pred(state.gp, xs), pred(again, xs)
    np.testing.assert_allclose(b.mean, a.mean, rtol=1e-9, atol=1e-11)
    np.testing.assert_allclose(b.var, a.var, rtol=1e-9, atol=1e-11)


def test_vmapped_schedule_is_unbatched():
    """With an unbatched step counter the SNGD step, the rebuild and the re-factorisation
    stay real branches under vmap."""
    model = sogp.oiesgp_regressor(8, TAU, D)
    base = model.params(dtype=jnp.float32)
    params = jax.vmap(lambda ln: base._replace(log_noise=ln))(jnp.log(jnp.linspace(0.01, 0.1, 8)))
    states = jax.vmap(model.init)(params)
    x, y = jnp.zeros((TAU, D)), jnp.float32(0.5)
    f = jax.vmap(lambda s, t: model.update(s, x, y, step=t), in_axes=(0, None))
    jaxpr = jax.make_jaxpr(f)(states, jnp.int32(0))
    # deletion (batched size) may become a select; the SNGD step, rebuild, refactor must not
    assert count_branches(jaxpr) >= 3
    batched = jax.vmap(lambda s: model.update(s, x, y), in_axes=0)
    assert count_branches(jax.make_jaxpr(batched)(states)) < count_branches(jaxpr)
    # and the result equals separate runs
    out, _ = jax.jit(f)(states, jnp.int32(0))
    one, _ = model.update(jax.tree_util.tree_map(lambda a: a[3], states), x, y, step=jnp.int32(0))
    np.testing.assert_allclose(out.gp.mean[3], one.gp.mean, rtol=1e-6)


_REBUILT_CLS = sogp.classifier(6, TAU, D)
_FILL_CLS = _scan(_REBUILT_CLS.update)
_REBUILD_CLS = jax.jit(lambda s, p: sogp.rebuild(_REBUILT_CLS.config, s, p))
_STEP_CLS = jax.jit(
    lambda s, x, y: sogp.update(_REBUILT_CLS.config, s, x, y, refactor_now=False)[0]
)


def _replay_by_definition(state, params):
    """The classifier's ``"bvs"`` rebuild by its definition: the public online update re-run,
    one BV at a time in arrival order, into an empty model with ``eps = 0``; the arrival
    stamps carried over by window."""
    active = np.asarray(state.active)
    order = np.argsort(np.where(active, np.asarray(state.stamp), np.iinfo(np.int32).max))
    s = sogp.init(_REBUILT_CLS.config, params._replace(eps=jnp.zeros_like(params.eps)))
    for j in order:
        x = state.basis[j] if active[j] else jnp.full_like(state.basis[j], jnp.nan)
        s = _STEP_CLS(s, x, state.targets[j])
    same = np.all(np.asarray(s.basis)[:, None] == np.asarray(state.basis)[None], axis=(-2, -1))
    stamp = np.asarray(state.stamp)[np.argmax(same & active[None], axis=1)]
    return s._replace(
        params=params,
        stamp=jnp.where(s.active, stamp, 0),
        n_seen=state.n_seen,
        n_skipped=state.n_skipped,
    )


@given(
    seed=st.integers(0, 2**16),
    n=st.integers(1, 20),
    scale=st.sampled_from([0.3, 1.0, 3.0, 1e9]),
)
@example(seed=2, n=12, scale=1e9)  # streams where a BV after a projected one enters
@example(seed=7, n=20, scale=1e9)
def test_classifier_rebuild_equals_the_update_replayed_over_the_bvs(seed, n, scale):
    # The rebuild gathers its kernel vectors from one batched Gram matrix and carries no
    # deletion branch; it must equal the plain online update re-run over the BVs, also after
    # deletions (capacity 6 < n) and when some BVs are no longer novel under the new
    # hyper-parameters: some samples differ from the one before only in feature 1, and a
    # length-scale of 1e9 there makes such a pair one point, so the second is projected,
    # takes no slot, and the BVs after it land in other slots than they had.
    r = np.random.default_rng(seed)
    xs = r.normal(size=(20, TAU, D))
    twin = np.flatnonzero(r.random(20) < 0.4)
    twin = twin[twin > 0]
    xs[twin, :, 0] = xs[twin - 1, :, 0]
    xs[r.random(20) < 0.15] = np.nan  # skipped samples leave no trace
    xs[n:] = np.nan  # a stream of n samples (one shape, one compile)
    ys = np.sign(r.normal(size=20))
    params = _REBUILT_CLS.params(lengthscale=0.8, amplitude=0.5, eps=1e-3, dtype=jnp.float64)
    state, _ = _FILL_CLS(_REBUILT_CLS.init(params), jnp.asarray(xs), jnp.asarray(ys))
    log_l = params.kernel.log_lengthscale + np.log(np.array([0.7, scale]))
    new = params._replace(kernel=params.kernel._replace(log_lengthscale=log_l))
    got = _REBUILD_CLS(state, new)
    want = _replay_by_definition(state, new)
    np.testing.assert_array_equal(got.active, want.active)
    np.testing.assert_array_equal(got.size, want.size)
    np.testing.assert_array_equal(got.stamp, want.stamp)
    for name in ("basis", "targets", "mean", "cov", "gram", "inv_sqrt", "qc_diag"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=name)
    assert int(got.n_seen) == int(state.n_seen) and int(got.n_skipped) == int(state.n_skipped)
    assert int(got.n_deleted) == 0


def test_classifier_rebuild_skips_a_bv_whose_window_is_not_finite():
    # Not reachable through the API (a BV's window is finite), but a hand-edited state must
    # not poison the rebuilt posterior: the BV is skipped as the online update would skip it.
    r = np.random.default_rng(5)
    params = _REBUILT_CLS.params(lengthscale=0.8, amplitude=0.5, eps=1e-3, dtype=jnp.float64)
    xs, ys = r.normal(size=(20, TAU, D)), np.sign(r.normal(size=20))
    xs[5:] = np.nan
    state, _ = _FILL_CLS(_REBUILT_CLS.init(params), jnp.asarray(xs), jnp.asarray(ys))
    slot = int(np.flatnonzero(np.asarray(state.active))[2])
    broken = state._replace(basis=state.basis.at[slot, 0, 0].set(jnp.nan))
    got = _REBUILD_CLS(broken, params)
    want = _replay_by_definition(broken, params)
    assert int(got.size) == int(state.size) - 1
    for name in ("mean", "cov", "inv_sqrt", "qc_diag"):
        a, b = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        assert np.all(np.isfinite(a)), name
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=name)
