"""Beyond the paper: blended control, the latent-h estimator, the rig observables (CPU, small)."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ladjax.policy import auc
from ladjax.policy.blend import MAPPINGS, blend, blend_weight, check_mapping
from ladjax.policy.latent import (
    HMMParams,
    fit_hmm,
    map_labels,
    posterior,
    sample_paths,
)

finite = st.floats(-1e3, 1e3, allow_nan=False, width=32)
prob = st.floats(0.0, 1.0, allow_nan=False, width=32)


# ------------------------------------------------------------------------------ blend


@settings(max_examples=60, deadline=None)
@given(
    mapping=st.sampled_from(MAPPINGS),
    p=st.one_of(prob, st.just(float("nan"))),
    var=st.one_of(st.floats(0.0, 1e3, width=32), st.just(float("nan")), st.just(float("inf"))),
    w_h=st.floats(0.0, 0.875, width=32),
    available=st.booleans(),
    gate=st.one_of(st.none(), st.floats(0.01, 1.0)),
)
def test_lambda_is_in_unit_interval(mapping, p, var, w_h, available, gate):
    lam = float(blend_weight(mapping, jnp.float32(p), jnp.float32(var), 0.05, w_h, available, gate))
    assert 0.0 <= lam <= 1.0
    if not available or not np.isfinite(p) or p <= w_h:
        assert lam == 0.0  # never blends in below the switch's threshold or without a model


@settings(max_examples=60, deadline=None)
@given(
    u=st.tuples(finite, finite),
    a=st.tuples(st.one_of(finite, st.just(float("nan")), st.just(float("inf"))), finite),
    lam=prob,
)
def test_blend_passes_user_through_and_stays_finite(u, a, lam):
    u = jnp.asarray(u, jnp.float32)
    a = jnp.asarray(a, jnp.float32)
    out0 = blend(u, a, jnp.float32(0.0))
    assert np.asarray(out0).tobytes() == np.asarray(u).tobytes()  # bit for bit
    out = np.asarray(blend(u, a, jnp.float32(lam)))
    assert np.all(np.isfinite(out))
    if np.all(np.isfinite(np.asarray(a))):
        if lam == 1.0:
            assert out.tobytes() == np.asarray(a).tobytes()
        lo = np.minimum(u, a) - 1e-3 * (1 + np.abs(a) + np.abs(u))
        hi = np.maximum(u, a) + 1e-3 * (1 + np.abs(a) + np.abs(u))
        assert np.all((out >= lo) & (out <= hi))  # a convex combination


def test_blend_float64_exact():
    if True:  # the suite runs with jax_enable_x64 (conftest)
        u = jnp.array([0.3, -0.15])
        a = jnp.array([0.5, -0.5])
        got = blend(u, a, jnp.array(0.25))
        np.testing.assert_allclose(got, 0.75 * u + 0.25 * a, rtol=0, atol=1e-15)


def test_switch_mapping_matches_policy_rule():
    p = jnp.array([0.2, 0.5, 0.50001, 0.9, 0.9])
    var = jnp.array([0.01, 0.01, 0.01, 0.01, 0.049])
    lam = blend_weight("switch", p, var, 0.05, 0.5, True, max_var=0.9)
    np.testing.assert_array_equal(lam, [0, 0, 1, 1, 0])
    lam_p = blend_weight("probability", p, var, 0.05, 0.5)
    np.testing.assert_allclose(lam_p, np.clip((np.asarray(p) - 0.5) / 0.5, 0, 1), atol=1e-6)
    lam_c = blend_weight("confidence", p, var, 0.05, 0.5)
    np.testing.assert_allclose(lam_c, lam_p * (1 - np.asarray(var) / 0.05), atol=1e-6)


def test_unknown_mapping_is_a_clear_error():
    with pytest.raises(ValueError, match="mapping: expected one of"):
        check_mapping("average")


def test_blended_step_lambda_zero_is_the_user_and_switch_is_step():
    from ladjax.data import Label, observation
    from ladjax.policy import LADConfig, init, step
    from ladjax.policy.blend import blended_step

    cfg = LADConfig(capacity=5, k_max=2)
    state = init(cfg, cfg.params(jnp.float32))
    rng = np.random.default_rng(0)

    def obs(i):
        return observation(
            velocity=rng.normal(size=2).astype(np.float32) * 0.1,
            command=np.array([0.4, -0.1 * i], np.float32),
            laser=np.full(15, 2.0, np.float32),
        )

    # an untrained model has no experts: lambda = 0, the user's command bit for bit
    o = obs(1)
    _, b = blended_step(cfg, "confidence", state, o)
    assert float(b.lam) == 0.0
    assert np.asarray(b.command).tobytes() == np.asarray(o.user.command).tobytes()
    for i in range(20):
        h = i % 3 == 0
        state, _ = step(cfg, state, obs(i), Label(h=jnp.asarray(h), a=jnp.array([0.5, -0.5])))
    for i in range(5):
        o = obs(i)
        _, s = step(cfg, state, o)
        _, b = blended_step(cfg, "switch", state, o)
        np.testing.assert_array_equal(b.command, s.command)
        assert bool(b.lam > 0) == bool(s.assist)


# ------------------------------------------------------------------------------ latent h


def _hmm_case(seed, n=4, t=300, d=3, sep=2.0):
    """Sequences from a known sticky two-state chain with Gaussian emissions."""
    trans = np.array([[0.97, 0.03], [0.08, 0.92]])
    rng = np.random.default_rng(seed)
    h = np.zeros((n, t), bool)
    for i in range(n):
        s = 0
        for j in range(t):
            s = int(rng.random() < trans[s, 1])
            h[i, j] = s
    mean = np.array([[0.0] * d, [sep] * d])
    z = mean[h.astype(int)] + rng.normal(size=(n, t, d))
    return jnp.asarray(z, jnp.float32), jnp.asarray(h), trans, mean


def test_estimator_recovers_a_known_h():
    z, h, trans, mean = _hmm_case(0, sep=1.5)
    mask = jnp.ones(h.shape, bool)
    fit = fit_hmm(z, mask, n_iter=40, assist_column=0)
    p, _ = posterior(fit.params, z, mask)
    a = float(auc(p.reshape(-1), h.reshape(-1)))
    assert a > 0.97, a
    np.testing.assert_allclose(fit.params.mean, mean, atol=0.25)
    np.testing.assert_allclose(np.exp(fit.params.log_trans), trans, atol=0.05)
    ev = np.asarray(fit.log_evidence)
    assert np.all(np.diff(ev) > -1e-3 * np.abs(ev[1:]))  # EM never loses evidence
    # the hard labels agree with the truth on most steps, and draws average to the posterior
    assert float(jnp.mean(map_labels(p, mask) == h)) > 0.9
    draws = jnp.stack(
        [sample_paths(k, fit.params, z, mask) for k in jax.random.split(jax.random.key(1), 64)]
    )
    np.testing.assert_allclose(draws.mean(0), p, atol=0.2)
    assert abs(float(draws.mean()) - float(p.mean())) < 0.02


def test_forward_backward_equals_enumeration_float64():
    if True:  # the suite runs with jax_enable_x64 (conftest)
        rng = np.random.default_rng(3)
        t, d = 6, 2
        params = HMMParams(
            log_init=jnp.log(jnp.array([0.7, 0.3])),
            log_trans=jnp.log(jnp.array([[0.8, 0.2], [0.35, 0.65]])),
            mean=jnp.array([[0.0, 0.5], [1.0, -0.5]]),
            var=jnp.array([[1.0, 0.5], [0.7, 2.0]]),
        )
        z = jnp.asarray(rng.normal(size=(1, t, d)))
        mask = jnp.ones((1, t), bool)
        p, log_z = posterior(params, z, mask)
        init = np.exp(np.asarray(params.log_init))
        tr = np.exp(np.asarray(params.log_trans))
        m, v = np.asarray(params.mean), np.asarray(params.var)

        def dens(x, k):
            return np.prod(np.exp(-0.5 * (x - m[k]) ** 2 / v[k]) / np.sqrt(2 * np.pi * v[k]))

        total, marg = 0.0, np.zeros(t)
        for path in itertools.product((0, 1), repeat=t):
            w = init[path[0]] * dens(np.asarray(z[0, 0]), path[0])
            for j in range(1, t):
                w *= tr[path[j - 1], path[j]] * dens(np.asarray(z[0, j]), path[j])
            total += w
            marg += w * np.asarray(path)
        np.testing.assert_allclose(np.asarray(p[0]), marg / total, rtol=1e-10)
        np.testing.assert_allclose(float(log_z[0]), np.log(total), rtol=1e-12)


def test_padding_changes_nothing():
    z, h, _, _ = _hmm_case(2, n=2, t=120)
    mask = jnp.ones(h.shape, bool)
    fit = fit_hmm(z, mask, n_iter=10, assist_column=0)
    p, ev = posterior(fit.params, z, mask)
    zp = jnp.concatenate([z, jnp.full((2, 30, z.shape[-1]), 7.0)], axis=1)
    mp = jnp.concatenate([mask, jnp.zeros((2, 30), bool)], axis=1)
    pp, evp = posterior(fit.params, zp, mp)
    np.testing.assert_allclose(pp[:, :120], p, atol=1e-5)
    np.testing.assert_allclose(evp, ev, rtol=1e-5)
    assert not bool(jnp.any(sample_paths(jax.random.key(0), fit.params, zp, mp)[:, 120:]))


def test_fit_hmm_bad_shapes():
    with pytest.raises(ValueError, match="z, mask: expected"):
        fit_hmm(jnp.zeros((3, 4)), jnp.ones((3,), bool))


# ------------------------------------------------------------------------------ rig observables


def test_rig_observables_follow_the_mode():
    from ladjax.sim.observables import RigConfig, rig_observables

    t = 60
    u = jnp.tile(jnp.array([0.5, -0.15]), (t, 1))
    a = jnp.tile(jnp.array([0.5, -0.5]), (t, 1))
    h = jnp.arange(t) >= 30
    quiet = RigConfig(rest_force=0.0)
    o = rig_observables(jax.random.key(0), u, a, h, quiet)
    # standard mode, steady command: the assistant's unit has caught up with the user's
    np.testing.assert_allclose(o.assistant_command[20:30], u[20:30], atol=1e-4)
    assert float(jnp.max(o.coupling_force[20:30])) < 1e-3
    # assistance: the assistant's grip gives its command; the user's grip is pulled towards it
    np.testing.assert_allclose(o.assistant_command[30:], a[30:], atol=1e-6)
    uc = np.asarray(o.user_command[30:, 1])
    assert np.all((uc < -0.15) & (uc > -0.5))
    assert float(jnp.min(o.coupling_force[30:])) > 0.1  # [N]
    # a resting hand adds force noise in standard mode; batched inputs work
    o2 = rig_observables(jax.random.key(1), jnp.stack([u, u]), jnp.stack([a, a]), jnp.stack([h, h]))
    assert o2.coupling_force.shape == (2, t)
    assert float(jnp.std(o2.coupling_force[0, 5:30])) > 0.0
    with pytest.raises(ValueError, match="user, action, h"):
        rig_observables(jax.random.key(0), u, a, h[:-1])


# ------------------------------------------------------------------------------ expert spawn test


def _stream(n=150, tau=3, seed=0):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(scale=0.3, size=(n + tau, 2)), axis=0)
    windows = np.stack([x[i : i + tau] for i in range(n)])
    return jnp.asarray(windows, jnp.float32), jnp.asarray(np.sin(windows[:, -1, :1]), jnp.float32)


def _grow(spawn_test, w_gen=0.4):
    from ladjax import mixture, sogp

    learner = sogp.regressor(capacity=8, tau=3, dim=2)
    params = learner.params(lengthscale=1.0, amplitude=0.1, noise=0.01)
    ome = mixture.mixture(learner, k_max=30, spawn_test=spawn_test)
    state = ome.init(params, w_gen=w_gen)
    xs, ys = _stream()
    firsts = []
    for x, y in zip(xs, ys, strict=True):
        state, info = ome.update(state, x, y)
        firsts.append(np.asarray(info.distances))
    return int(np.sum(np.asarray(state.active))), state, firsts


def test_spread_spawn_test_is_eq7_for_one_bv_and_grows_fewer_experts():
    from ladjax import mixture, sogp
    from ladjax.mixture.ome import MixtureConfig, _adapt, _novelty

    learner = sogp.regressor(capacity=8, tau=3, dim=2)
    params = learner.params(lengthscale=1.0, amplitude=0.1, noise=0.01)
    ome = mixture.mixture(learner, k_max=30)
    xs, ys = _stream(n=12)
    state, _ = ome.update(ome.init(params, w_gen=0.4), xs[0], ys[0])  # one expert, one BV
    _, d = ome.kernel_rows(state, xs[5])
    spread = dataclasses.replace(ome.config, spawn_test="spread")
    eq7 = dataclasses.replace(ome.config, spawn_test="eq7")
    expert = _adapt(learner)
    assert (
        np.asarray(_novelty(spread, expert, state, d)).tobytes()
        == np.asarray(_novelty(eq7, expert, state, d)).tobytes()
    )  # no spread with one BV: the paper's test exactly
    for x, y in zip(xs[1:], ys[1:], strict=True):
        state, _ = ome.update(state, x, y)
    _, d = ome.kernel_rows(state, xs[-1])
    gp = expert.gp(state.experts)
    m = np.maximum(np.asarray(gp.size, float), 1)
    r = 1 - np.asarray(state.bv_sum) / m**2
    act = np.asarray(state.active)
    np.testing.assert_allclose(
        np.asarray(_novelty(spread, expert, state, d))[act],
        np.asarray(d)[act] - r[act],
        rtol=1e-6,
    )
    n_eq7, _, _ = _grow("eq7")
    n_spread, _, _ = _grow("spread")
    assert 1 <= n_spread < n_eq7
    with pytest.raises(ValueError, match="spawn_test: expected"):
        MixtureConfig(k_max=3, spawn_test="loose")


def test_ladconfig_spawn_test_validated():
    from ladjax.policy import LADConfig

    assert LADConfig().spawn_test == "eq7"  # the paper's test stays the default
    with pytest.raises(ValueError, match="spawn_test"):
        LADConfig(spawn_test="loose")


# ------------------------------------------------------------------------------ the command


def test_experiment_refuses_to_overwrite(tmp_path):
    from click.testing import CliRunner

    from ladjax.cli import main

    (tmp_path / "blend.json").write_text("{}")
    res = CliRunner().invoke(main, ["experiment", "blend", "--quick", "-o", str(tmp_path)])
    assert res.exit_code != 0
    assert "blend.json" in res.output and "--overwrite" in res.output
    assert "Traceback" not in res.output
    assert (tmp_path / "blend.json").read_text() == "{}"
    res = CliRunner().invoke(main, ["experiment", "--help"])
    assert res.exit_code == 0
    for name in ("latent-h", "blend", "cross-course", "experts"):
        assert name in res.output
