"""Online mixture of experts routed by online kernel k-means (paper §4.2, DESIGN §3.4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import backend_compiles, compile_count, count_branches
from hypothesis import given
from hypothesis import strategies as st

from ladjax import mixture, sogp


def scan_updates(ome, state, xs, ys):
    """Run ``ome.update`` over a stream in one jitted ``lax.scan``; returns (state, infos)."""

    def step(s, xy):
        return ome.update(s, xy[0], xy[1])

    return jax.jit(lambda s, x, y: jax.lax.scan(step, s, (x, y)))(state, xs, ys)


def switching_system(n, tau, radii=(1.0, 3.0), period=50, omega=0.2, noise=0.02, seed=0):
    """Two-mode switching rotation (the paper's Fig. 2): the state moves on a circle of radius
    ``radii[mode]`` at ``omega`` rad/step and the mode flips every ``period`` steps.

    Returns ``(windows (n, tau, 2), mode (n,) of each window's newest point)``.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n + tau - 1)
    mode = (t // period) % 2
    r = np.asarray(radii)[mode]
    pts = np.stack([r * np.cos(omega * t), r * np.sin(omega * t)], -1)
    pts = pts + noise * rng.normal(size=pts.shape)
    windows = np.stack([pts[i : i + tau] for i in range(n)])
    return windows, mode[tau - 1 :]


# ------------------------------------------------------------------------------------------
# K_max = 1 is the single learner.
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["sogp", "oiesgp"])
def test_kmax_one_equals_the_single_learner(kind, rng):
    tau, dim, n = 3, 2, 160
    if kind == "sogp":
        learner = sogp.regressor(capacity=12, tau=tau, dim=dim)
    else:
        learner = sogp.oiesgp_regressor(capacity=12, tau=tau, dim=dim)
    params = learner.params(lengthscale=0.7, amplitude=0.3, noise=0.05, dtype=jnp.float64)
    xs = jnp.asarray(rng.normal(size=(n, tau, dim)))
    ys = jnp.asarray(np.sin(np.asarray(xs[:, -1, 0])) + 0.1 * rng.normal(size=n))
    xq = jnp.asarray(rng.normal(size=(40, tau, dim)))

    ome = mixture.mixture(learner, k_max=1)
    mstate, infos = scan_updates(ome, ome.init(params, w_gen=0.4), xs, ys)

    def single_step(s, xy):
        s, _ = learner.update(s, xy[0], xy[1])
        return s, None

    single, _ = jax.jit(lambda s: jax.lax.scan(single_step, s, (xs, ys)))(learner.init(params))
    assert bool(infos.spawned[0]) and int(infos.spawned.sum()) == 1
    assert np.all(np.asarray(infos.expert) == 0)
    if kind == "oiesgp":  # the hyper-parameters did adapt, so the rebuild path was exercised
        assert int(single.opt.n_steps) > 0

    p_mix = jax.jit(jax.vmap(ome.predict, in_axes=(None, 0)))(mstate, xq)
    p_one = jax.jit(jax.vmap(learner.predict, in_axes=(None, 0)))(single, xq)
    np.testing.assert_allclose(p_mix.mean, p_one.mean, rtol=0, atol=1e-12)
    np.testing.assert_allclose(p_mix.var, p_one.var, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------------
# Table 1 defaults spawn experts on separated regimes.
# ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["when", "how"])
def test_table1_defaults_spawn_on_two_separated_regimes(which, rng):
    tau, dim, n = 10, 4, 200
    # Regime A near the origin, regime B offset by 3 in every input (raw units).
    base = np.where(np.arange(n)[:, None, None] < n // 2, 0.0, 3.0)
    xs = jnp.asarray(base + 0.05 * rng.normal(size=(n, tau, dim)))
    if which == "when":  # When-to-Help classifier: l 1.0, sigma_f^2 0.1, sigma_n^2 0.1, 0.4
        learner = sogp.classifier(capacity=50, tau=tau, dim=dim)
        params = learner.params(lengthscale=1.0, amplitude=0.1, noise=0.1, rho=1.01)
        ys = jnp.asarray(np.where(base[:, 0, 0] > 0, 1.0, -1.0))
        w_gen = 0.4
    else:  # How-to-Help regressor: l 0.1 (l_U, l_A), sigma_f^2 0.05, sigma_n^2 0.01, 0.3
        learner = sogp.regressor(capacity=50, tau=tau, dim=dim, n_outputs=2)
        params = learner.params(lengthscale=0.1, amplitude=0.05, noise=0.01, rho=1.01)
        ys = jnp.asarray(rng.normal(size=(n, 2)) * 0.1)
        w_gen = 0.3
    ome = mixture.mixture(learner, k_max=50)
    state, infos = scan_updates(ome, ome.init(params, w_gen=w_gen), xs, ys)
    experts = np.asarray(infos.expert)
    assert int(state.active.sum()) >= 2
    # No expert is shared by the two regimes.
    assert set(experts[: n // 2]).isdisjoint(set(experts[n // 2 :]))
    assert int(state.usage.sum()) == n


def test_distance_uses_the_unit_variance_kernel():
    """DESIGN §3.4: eq. 7 with kappa = k / sigma_f^2 (with the raw kernel d_k <= 2 sigma_f^2 =
    0.1 here, so exp(-d_k) > w_gen always and no second expert could ever be spawned)."""
    tau, dim, ell, rho = 2, 1, 0.5, 1.01
    learner = sogp.regressor(capacity=5, tau=tau, dim=dim)
    params = learner.params(lengthscale=ell, amplitude=0.05, noise=0.01, rho=rho)
    ome = mixture.mixture(learner, k_max=4)
    route = jax.jit(ome.route)  # one compile, instead of the update op by op
    s = ome.init(params, w_gen=0.3)
    s, _ = jax.jit(ome.update)(s, jnp.zeros((tau, dim)), 0.0)
    _, d = route(s, jnp.full((tau, dim), 10.0))
    # Far away: kappa ~ 0, one BV: d = 1 - 0 + 1/1 = 2.
    np.testing.assert_allclose(d[0], 2.0, atol=1e-12)
    assert np.all(np.isinf(np.asarray(d[1:])))
    # Near: eq. 2 by hand with unit amplitude, d = 2 - 2 kappa.
    u = 0.3
    kappa = 1.0
    for _ in range(tau):
        kappa = np.exp(-0.5 * (u / ell) ** 2 + (kappa - 1.0) / rho)
    _, d = route(s, jnp.full((tau, dim), u))
    np.testing.assert_allclose(d[0], 2.0 - 2.0 * kappa, rtol=1e-12)


# ------------------------------------------------------------------------------------------
# Fig. 2: kernel routing vs Euclidean-centre routing on a switching system.
# ------------------------------------------------------------------------------------------
def euclidean_centre_routing(flat_windows, seed_index):
    """The baseline the paper criticises: online k-means with Euclidean centres (running means
    of the assigned inputs), seeded by an oracle with one sample of each mode."""
    centres = [flat_windows[i].copy() for i in seed_index]
    counts = [1] * len(centres)
    out = np.empty(len(flat_windows), int)
    for t, x in enumerate(flat_windows):
        k = int(np.argmin([np.sum((x - c) ** 2) for c in centres]))
        counts[k] += 1
        centres[k] += (x - centres[k]) / counts[k]
        out[t] = k
    return out


def purity(assign, mode):
    """Per mode: the fraction of its samples that went to its most common expert, and
    which expert that was."""
    res = []
    for m in (0, 1):
        c = np.bincount(assign[mode == m])
        res.append((c.max() / c.sum(), int(c.argmax())))
    return res


def test_fig2_kernel_routing_separates_modes_euclidean_does_not():
    tau, n = 3, 400
    windows, mode = switching_system(n, tau)
    learner = sogp.regressor(capacity=20, tau=tau, dim=2)
    params = learner.params(lengthscale=1.5, amplitude=0.1, noise=0.01)
    ome = mixture.mixture(learner, k_max=10)
    ys = jnp.asarray(np.sin(windows[:, -1, 0]))
    _, infos = scan_updates(ome, ome.init(params, w_gen=0.3), jnp.asarray(windows), ys)
    kern = purity(np.asarray(infos.expert), mode)
    assert all(p >= 0.95 for p, _ in kern), kern
    assert kern[0][1] != kern[1][1]  # one expert per mode

    flat = windows.reshape(n, -1)
    seeds = [int(np.argmax(mode == 0)), int(np.argmax(mode == 1))]
    eucl = purity(euclidean_centre_routing(flat, seeds), mode)
    assert min(p for p, _ in eucl) < 0.95 or eucl[0][1] == eucl[1][1], eucl


# ------------------------------------------------------------------------------------------
# S_k bookkeeping, bounds, compile once.
# ------------------------------------------------------------------------------------------
_TAU, _DIM, _CAP, _KMAX, _N = 2, 2, 4, 3, 60
_LEARNER = sogp.regressor(capacity=_CAP, tau=_TAU, dim=_DIM)
_OME = mixture.mixture(_LEARNER, k_max=_KMAX)


def assert_routing_in_step(ome, state):
    """The routing copy of the bases equals the experts' bases, slot axis last (exactly);
    without a copy (the default off a CPU) it stays empty."""
    gp = getattr(state.experts, "gp", state.experts)  # OIESGPState or SOGPState
    want = np.moveaxis(np.asarray(gp.basis), -3, -1)
    if not ome.config.layout.route_copy:
        want = want[..., :0]
    np.testing.assert_array_equal(np.asarray(state.route_basis), want)


@jax.jit
def _run_small(params, w_gen, xs, ys):
    state = _OME.init(params, w_gen=w_gen)
    return jax.lax.scan(lambda s, xy: _OME.update(s, xy[0], xy[1]), state, (xs, ys))


@given(
    seed=st.integers(0, 2**31 - 1),
    w_gen=st.floats(0.05, 0.95),
    lengthscale=st.floats(0.3, 3.0),
    eps=st.sampled_from([0.0, 1e-3, 0.1]),
    spread=st.floats(0.2, 4.0),
)
def test_bv_sum_incremental_equals_recomputed(seed, w_gen, lengthscale, eps, spread):
    r = np.random.default_rng(seed)
    xs = jnp.asarray(spread * r.normal(size=(_N, _TAU, _DIM)))
    ys = jnp.asarray(r.normal(size=_N))
    params = _LEARNER.params(lengthscale=lengthscale, amplitude=0.2, noise=0.05, eps=eps)
    state, infos = _run_small(params, jnp.asarray(w_gen), xs, ys)
    np.testing.assert_allclose(state.bv_sum, _OME.bv_sums(state), rtol=1e-10, atol=1e-10)
    assert_routing_in_step(_OME, state)
    # Bounds: experts <= K_max, BVs <= capacity, every sample routed once.
    assert int(state.active.sum()) <= _KMAX
    assert int(jnp.max(state.experts.size)) <= _CAP
    assert np.all(np.asarray(state.experts.active.sum(axis=1)) == np.asarray(state.experts.size))
    assert int(state.usage.sum()) == _N
    assert np.all(np.asarray(infos.n_experts) <= _KMAX)


def test_bv_sum_covers_add_then_delete_of_the_new_bv():
    """Capacity 1: every full update adds into the spare slot and deletes one of the two,
    often the one just added. The incremental S must stay at 1 (one BV, kappa(b, b) = 1)."""
    learner = sogp.regressor(capacity=1, tau=1, dim=1)
    ome = mixture.mixture(learner, k_max=1)
    params = learner.params(lengthscale=0.5, amplitude=1.0, noise=0.1, eps=0.0)
    xs = jnp.asarray(np.linspace(-3, 3, 40)[:, None, None])
    state, infos = scan_updates(ome, ome.init(params), xs, jnp.sin(xs[:, 0, 0]))
    deleted = np.asarray(infos.expert_info.deleted)
    assert np.sum(deleted >= 0) > 10
    np.testing.assert_allclose(state.bv_sum, [1.0], atol=1e-12)


def test_bv_sum_recomputed_after_oiesgp_rebuilds(rng):
    learner = sogp.oiesgp_regressor(capacity=6, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=3)
    params = learner.params(lengthscale=1.0, amplitude=0.3, noise=0.05)
    xs = jnp.asarray(rng.normal(size=(150, 2, 2)) * 2.0)
    ys = jnp.asarray(rng.normal(size=150))
    state, infos = scan_updates(ome, ome.init(params, w_gen=0.3), xs, ys)
    assert int(np.sum(infos.expert_info.stepped)) > 0
    # The kernel parameters moved, so a stale S would differ from the recomputed one.
    ls = np.asarray(state.experts.gp.params.kernel.log_lengthscale)
    assert np.any(np.abs(ls[np.asarray(state.active)] - np.log(1.0)) > 1e-6)
    np.testing.assert_allclose(state.bv_sum, jax.jit(ome.bv_sums)(state), rtol=1e-10, atol=1e-10)
    assert_routing_in_step(ome, state)


def test_routing_copy_follows_classifier_rebuilds_skips_and_hand_edits(rng):
    # A classifier's rebuild re-runs the online update over its BVs; non-finite samples and
    # learn=False must leave the copy as it was; a hand edit is re-synced by sync_routing.
    learner = sogp.oiesgp_classifier(capacity=5, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=3, layout=mixture.Layout(route_copy=True))
    params = learner.params(lengthscale=1.0, amplitude=1.0, noise=0.1)
    xs = rng.normal(size=(160, 2, 2)) * 2.0
    xs[::17] = np.nan
    ys = np.where(xs[:, -1, 0] > 0, 1.0, -1.0)
    learn = jnp.asarray(np.arange(160) % 5 != 0)

    def body(s, txyl):
        t, x, y, lr = txyl
        s, info = ome.update(s, x, y, step=t, learn=lr)
        return s, info.expert_info.stepped

    state = ome.init(params, w_gen=0.3)
    state, stepped = jax.jit(lambda s: jax.lax.scan(body, s, (jnp.arange(160), xs, ys, learn)))(
        state
    )
    assert int(np.sum(stepped)) > 0 and int(state.active.sum()) >= 2
    assert_routing_in_step(ome, state)
    edited = state._replace(experts=jax.tree_util.tree_map(lambda a: a[::-1], state.experts))
    with pytest.raises(AssertionError):
        assert_routing_in_step(ome, edited)
    assert_routing_in_step(ome, ome.sync_routing(edited))


def test_routing_without_the_copy_equals_routing_with_it(rng):
    # The copy is a speed choice (CPU: slot-last rows; GPU: the experts' own bases), so both
    # must route, learn and predict alike, through rebuilds, skipped samples and learn=False.
    learner = sogp.oiesgp_classifier(capacity=5, tau=2, dim=2)
    params = learner.params(lengthscale=1.0, amplitude=1.0, noise=0.1)
    xs = rng.normal(size=(160, 2, 2)) * 2.0
    xs[::17] = np.nan
    ys = np.where(xs[:, -1, 0] > 0, 1.0, -1.0)
    learn = jnp.asarray(np.arange(160) % 5 != 0)
    runs = []
    for keep in (True, False):
        ome = mixture.mixture(learner, k_max=3, layout=mixture.Layout(route_copy=keep))

        def body(s, txyl, ome=ome):
            t, x, y, lr = txyl
            s, info = ome.update(s, x, y, step=t, learn=lr)
            return s, (info.expert, info.distances, ome.predict(s, x).mean)

        state = ome.init(params, w_gen=0.3)
        assert state.route_basis.shape[-1] == (6 if keep else 0)
        runs.append(
            jax.jit(lambda s, b=body: jax.lax.scan(b, s, (jnp.arange(160), xs, ys, learn)))(state)
        )
    (s_copy, (k_copy, d_copy, m_copy)), (s_none, (k_none, d_none, m_none)) = runs
    assert int(s_copy.active.sum()) >= 2
    np.testing.assert_array_equal(k_copy, k_none)
    np.testing.assert_allclose(d_copy, d_none, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(m_copy, m_none, rtol=1e-10, atol=1e-12)
    for a, b in zip(
        jax.tree_util.tree_leaves(s_copy.experts),
        jax.tree_util.tree_leaves(s_none.experts),
        strict=True,
    ):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(s_copy.usage, s_none.usage)
    synced = mixture.mixture(
        learner, k_max=3, layout=mixture.Layout(route_copy=False)
    ).sync_routing(s_none)
    assert synced.route_basis.shape == s_none.route_basis.shape
    with pytest.raises(ValueError, match="route_copy"):
        mixture.mixture(learner, k_max=3, layout=mixture.Layout(route_copy="yes"))


@pytest.mark.parametrize("keep", [True, False])
def test_bounded_routing_equals_full_routing_and_reads_a_prefix(rng, keep):
    # kernel_rows(bound=b) reads only the first route_prefixes(K) experts that cover b, in a
    # real branch (also under vmap with a shared bound); rows and distances must be those of
    # full routing for every bound that covers the active experts.
    assert mixture.route_prefixes(10) == (3, 5, 10) and mixture.route_prefixes(1) == (1,)
    learner = sogp.classifier(capacity=4, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=12, layout=mixture.Layout(route_copy=keep))
    params = learner.params(lengthscale=2.0)
    xs = jnp.asarray(rng.normal(size=(3, 40, 2, 2)) * 3.0)
    ys = jnp.where(xs[..., -1, 0] > 0, 1.0, -1.0)
    w_gens = jnp.asarray([0.1, 0.16, 0.18])  # one to a few experts
    states = jax.vmap(lambda x, y, w: scan_updates(ome, ome.init(params, w_gen=w), x, y)[0])(
        xs, ys, w_gens
    )
    n = np.asarray(states.active.sum(-1))
    assert 1 <= n.min() < n.max() <= 6, n  # the prefixes of K = 12: 3, 6, 12
    x = jnp.asarray(rng.normal(size=(2, 2)))
    full = jax.vmap(ome.kernel_rows, in_axes=(0, None))(states, x)
    shared = jax.jit(jax.vmap(lambda s, x, b: ome.kernel_rows(s, x, bound=b), (0, None, None)))
    for b in (int(n.max()), 6, 12):
        got = shared(states, x, b)
        for a, c in zip(got, full, strict=True):  # equal up to the order of a sum (jit vs not)
            np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-12, atol=1e-15)
    for i in range(3):  # one state with its own count
        one = jax.tree_util.tree_map(lambda a, i=i: a[i], states)
        got = ome.kernel_rows(one, x, bound=int(n[i]))
        np.testing.assert_allclose(np.asarray(got[1]), np.asarray(full[1][i]), rtol=1e-12)
    jaxpr = jax.make_jaxpr(jax.vmap(lambda s, b: ome.kernel_rows(s, x, bound=b), (0, None)))(
        states, 3
    )
    assert count_branches(jaxpr) == 1  # the switch stayed a branch under vmap


@pytest.mark.parametrize(("backend", "keep"), [("cpu", True), ("gpu", False), ("tpu", False)])
def test_routing_copy_by_default_only_where_the_backend_is_a_cpu(monkeypatch, backend, keep):
    monkeypatch.setattr(jax, "default_backend", lambda: backend)
    learner = sogp.classifier(capacity=4, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=2)
    assert ome.config.layout.route_copy is keep
    assert mixture.MixtureConfig(2).layout.route_copy is keep
    state = ome.init(learner.params(lengthscale=1.0))
    assert state.route_basis.shape == ((2, 2, 2, 5) if keep else (2, 2, 2, 0))
    other = mixture.mixture(learner, k_max=2, layout=mixture.Layout(route_copy=not keep))
    assert other.config.layout.route_copy is not keep


def test_vmapped_bv_sum_recompute_follows_the_shared_schedule(rng):
    # Under vmap with a shared step counter the O(capacity^2) recompute of S after a rebuild
    # must stay a real branch (a select would run it on every step of every configuration),
    # and S must still equal the recomputed sum in every configuration.
    learner = sogp.oiesgp_regressor(capacity=6, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=3)
    base = learner.params(lengthscale=1.0, amplitude=0.3, noise=0.05)
    params = jax.vmap(lambda ln: base._replace(log_noise=ln))(jnp.log(jnp.linspace(0.02, 0.1, 4)))
    states = jax.vmap(lambda p: ome.init(p, w_gen=0.3))(params)
    x0 = jnp.zeros((2, 2))
    mix = jax.vmap(lambda s, t: ome.update(s, x0, 0.5, step=t), in_axes=(0, None))
    expert = jax.vmap(lambda s, t: learner.update(s, x0, 0.5, step=t), in_axes=(0, None))
    one = jax.tree_util.tree_map(lambda a: a[:, 0], states.experts)
    n_mix = count_branches(jax.make_jaxpr(mix)(states, jnp.int32(0)))
    n_expert = count_branches(jax.make_jaxpr(expert)(one, jnp.int32(0)))
    assert n_mix == n_expert + 1

    xs = jnp.asarray(rng.normal(size=(150, 2, 2)) * 2.0)
    ys = jnp.asarray(rng.normal(size=150))

    def body(s, txy):
        t, x, y = txy
        s, info = jax.vmap(lambda s: ome.update(s, x, y, step=t))(s)
        return s, info.expert_info.stepped

    states, stepped = jax.jit(lambda s: jax.lax.scan(body, s, (jnp.arange(150), xs, ys)))(states)
    assert int(np.sum(stepped)) > 0
    np.testing.assert_allclose(states.bv_sum, jax.vmap(ome.bv_sums)(states), rtol=1e-10, atol=1e-10)
    assert_routing_in_step(ome, states)


def test_routing_and_update_compile_once(rng):
    learner = sogp.regressor(capacity=5, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=4)
    upd, pred = jax.jit(ome.update), jax.jit(ome.predict)
    for w_gen in (0.2, 0.5, 0.9):  # traced: sweeping it must not recompile
        state = ome.init(learner.params(lengthscale=0.8, amplitude=0.2, noise=0.05), w_gen)
        for _ in range(15):
            state, _ = upd(state, rng.normal(size=(2, 2)) * 2.0, rng.normal())
            pred(state, rng.normal(size=(2, 2)))
    assert compile_count(upd) == 1
    assert compile_count(pred) == 1


def test_a_python_loop_of_unjitted_mixture_calls_compiles_once(rng):
    learner = sogp.regressor(capacity=5, tau=2, dim=2)
    ome = mixture.mixture(learner, k_max=4)
    state = ome.init(learner.params(lengthscale=0.8, amplitude=0.2, noise=0.05), 0.5)
    x = lambda: jnp.asarray(rng.normal(size=(2, 2)) * 2.0)
    state, _ = ome.update(state, x(), jnp.asarray(rng.normal()))
    ome.predict(state, x())
    ome.route(state, x())
    with backend_compiles() as compiles:
        for _ in range(15):
            state, _ = ome.update(state, x(), jnp.asarray(rng.normal()))
            ome.predict(state, x())
            ome.route(state, x())
    assert compiles == []
    assert int(state.n_seen) == 16


def test_non_finite_sample_is_skipped_and_spawns_nothing():
    learner = sogp.regressor(capacity=5, tau=2, dim=1)
    ome = mixture.mixture(learner, k_max=3)
    update = jax.jit(ome.update)
    s = ome.init(learner.params(lengthscale=1.0, amplitude=0.2, noise=0.05))
    s, info = update(s, jnp.full((2, 1), jnp.nan), 0.0)
    assert int(info.expert) == -1 and not bool(info.spawned) and int(s.active.sum()) == 0
    s, info = update(s, jnp.zeros((2, 1)), 1.0)
    assert bool(info.spawned)
    s, info = update(s, jnp.full((2, 1), 50.0), jnp.inf)  # far, but non-finite target
    assert not bool(info.spawned) and int(s.active.sum()) == 1
    assert int(s.experts.n_skipped[0]) == 1
    assert np.all(np.isfinite(np.asarray(s.bv_sum)))


def test_bad_arguments_raise():
    learner = sogp.regressor(capacity=5, tau=2, dim=1)
    with pytest.raises(ValueError, match="k_max"):
        mixture.mixture(learner, k_max=0)
    with pytest.raises(ValueError, match="combine"):
        mixture.mixture(learner, k_max=2, combine="mean")
    with pytest.raises(TypeError, match="expert"):
        mixture.mixture(object(), k_max=2)
    ome = mixture.mixture(learner, k_max=2)
    with pytest.raises(ValueError, match="w_gen"):
        ome.init(learner.params(), w_gen=1.5)
    s = ome.init(learner.params())
    with pytest.raises(ValueError, match="x"):
        ome.update(s, jnp.zeros((3, 1)), 0.0)


# ------------------------------------------------------------------------------------------
# Prediction.
# ------------------------------------------------------------------------------------------
def test_wta_uses_the_nearest_expert_and_precision_combines(rng):
    learner = sogp.regressor(capacity=10, tau=1, dim=1)
    params = learner.params(lengthscale=0.3, amplitude=1.0, noise=0.01)
    xs = jnp.asarray(np.concatenate([rng.uniform(-1, 0, 40), rng.uniform(4, 5, 40)]))[:, None, None]
    ys = jnp.where(xs[:, 0, 0] < 2, 1.0, -1.0)
    wta = mixture.mixture(learner, k_max=5)
    state, _ = scan_updates(wta, wta.init(params, w_gen=0.3), xs, ys)
    assert int(state.active.sum()) >= 2
    xq = jnp.asarray([[[-0.5]], [[4.5]]])
    route, predict, wta_predict = jax.jit(wta.route), jax.jit(learner.predict), jax.jit(wta.predict)
    for x in xq:
        k, _ = route(state, x)
        winner = jax.tree_util.tree_map(lambda a, k=k: a[k], state.experts)
        expected = predict(winner, x)
        got = wta_predict(state, x)
        np.testing.assert_allclose(got.mean, expected.mean, atol=1e-14)
    np.testing.assert_allclose(wta_predict(state, xq[0]).mean, [1.0], atol=0.05)
    np.testing.assert_allclose(wta_predict(state, xq[1]).mean, [-1.0], atol=0.05)

    prec = mixture.mixture(learner, k_max=5, combine="precision")
    preds = jax.jit(jax.vmap(learner.predict, in_axes=(0, None)))(state.experts, xq[0])
    act = np.asarray(state.active)
    w = 1.0 / np.asarray(preds.var)[act]
    want = np.sum(w * np.asarray(preds.mean)[act, 0]) / np.sum(w)
    got = jax.jit(prec.predict)(state, xq[0])
    np.testing.assert_allclose(got.mean, [want], rtol=1e-12)
    np.testing.assert_allclose(got.var, 1.0 / np.sum(w), rtol=1e-12)
    # Combining confident experts is at least as certain as the best one.
    assert float(got.var) <= float(np.min(np.asarray(preds.var)[act])) + 1e-15


def test_empty_mixture_predicts_the_prior():
    learner = sogp.classifier(capacity=5, tau=2, dim=1)
    for combine in ("wta", "precision"):
        ome = mixture.mixture(learner, k_max=3, combine=combine)
        s = ome.init(learner.params(lengthscale=1.0, amplitude=0.1, noise=0.1))
        p = ome.predict(s, jnp.zeros((2, 1)))
        np.testing.assert_allclose(p.mean, [0.0])
        np.testing.assert_allclose(p.var, 0.1, rtol=1e-12)
        np.testing.assert_allclose(sogp.probability(p), 0.5)


# ------------------------------------------------------------------------------------------
# Mixture vs one large expert on a piecewise function.
# ------------------------------------------------------------------------------------------
def piecewise(x):
    """Fast wiggle (length-scale ~0.1) left of 0, a slow trend (~1) right of it."""
    return np.where(x < 0, np.sin(10.0 * x), 0.5 * np.tanh(x))


def test_mixture_beats_one_expert_with_the_same_total_bvs():
    rng = np.random.default_rng(0)
    n, k_max, cap = 1500, 4, 10
    xtr = rng.uniform(-2, 2, n)
    ytr = piecewise(xtr) + 0.05 * rng.normal(size=n)
    xte = np.linspace(-2, 2, 401)

    def as_windows(x):
        return jnp.asarray(x)[:, None, None]

    def held_out_rmse(learner, k):
        ome = mixture.mixture(learner, k_max=k)
        params = learner.params(lengthscale=0.5, amplitude=0.5, noise=0.01)
        state, _ = scan_updates(ome, ome.init(params, w_gen=0.4), as_windows(xtr), ytr)
        pred = jax.jit(jax.vmap(ome.predict, in_axes=(None, 0)))(state, as_windows(xte))
        return float(np.sqrt(np.mean((np.asarray(pred.mean[:, 0]) - piecewise(xte)) ** 2)))

    mix = held_out_rmse(sogp.regressor(capacity=cap, tau=1, dim=1), k_max)
    one = held_out_rmse(sogp.regressor(capacity=k_max * cap, tau=1, dim=1), 1)
    assert mix < 0.75 * one, (mix, one)


# ------------------------------------------------------------------------------------------
# Sweeps and float32.
# ------------------------------------------------------------------------------------------
def test_vmap_over_w_gen_equals_separate_runs(rng):
    xs = jnp.asarray(rng.normal(size=(_N, _TAU, _DIM)) * 2.0)
    ys = jnp.asarray(rng.normal(size=_N))
    params = _LEARNER.params(lengthscale=1.0, amplitude=0.2, noise=0.05)
    w_gens = jnp.asarray([0.1, 0.4, 0.8])
    batched, binfo = jax.vmap(_run_small, in_axes=(None, 0, None, None))(params, w_gens, xs, ys)
    counts = np.asarray(batched.active.sum(axis=1))
    assert counts[0] <= counts[1] <= counts[2] and counts[0] < counts[2]  # higher: more experts
    for i, w in enumerate(w_gens):
        one, info = _run_small(params, w, xs, ys)
        np.testing.assert_array_equal(binfo.expert[i], info.expert)
        np.testing.assert_allclose(batched.bv_sum[i], one.bv_sum, rtol=1e-12)


def test_float32_stream_stays_finite_and_consistent(rng):
    learner = sogp.regressor(capacity=8, tau=4, dim=3)
    ome = mixture.mixture(learner, k_max=4)
    params = learner.params(lengthscale=1.0, amplitude=0.1, noise=0.01, dtype=jnp.float32)
    xs = jnp.asarray(rng.normal(size=(300, 4, 3)) * 1.5, jnp.float32)
    ys = jnp.asarray(np.sin(np.asarray(xs[:, -1, 0])), jnp.float32)
    state, infos = scan_updates(ome, ome.init(params, w_gen=0.3), xs, ys)
    assert state.bv_sum.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(infos.distances)[np.asarray(infos.distances) < np.inf]))
    np.testing.assert_allclose(state.bv_sum, jax.jit(ome.bv_sums)(state), rtol=1e-4, atol=1e-4)
    pred = jax.jit(jax.vmap(ome.predict, in_axes=(None, 0)))(state, xs[:20])
    assert np.all(np.isfinite(np.asarray(pred.mean))) and np.all(np.asarray(pred.var) > 0)


def test_update_with_learn_false_changes_nothing(rng):
    gp = sogp.regressor(capacity=6, tau=_TAU, dim=_DIM)
    ome = mixture.mixture(gp, k_max=3)
    xs = jnp.asarray(rng.normal(size=(12, _TAU, _DIM)) * 2.0)
    state, _ = scan_updates(
        ome, ome.init(gp.params(), w_gen=0.5), xs, jnp.asarray(rng.normal(size=12))
    )
    upd = jax.jit(ome.update)
    same, info = upd(state, xs[0] + 1.0, 0.3, learn=False)
    for a, b in zip(jax.tree.leaves(same), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(a, b)
    assert int(info.expert) == -1 and not bool(info.spawned)
    moved, _ = upd(state, xs[0] + 1.0, 0.3, learn=True)
    assert int(moved.n_seen) == int(state.n_seen) + 1
