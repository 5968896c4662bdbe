"""LAD model and shared-control policy (paper §3, §4.3, eq. 1; DESIGN §3.5)."""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import backend_compiles, compile_count

from ladjax import data, mixture, policy
from ladjax.data import EnvironmentState, Label, Observation, UserState
from ladjax.data.npzfile import _HEADER

SMALL = dict(capacity=12, k_max=4, tau=5)


def _obs(i=0, dtype=np.float32, laser=None):
    r = np.random.default_rng(i)
    return Observation(
        UserState(r.normal(size=2).astype(dtype), r.normal(size=2).astype(dtype)),
        EnvironmentState(
            (r.uniform(0.5, 4, size=15) if laser is None else np.full(15, laser)).astype(dtype)
        ),
    )


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------
def test_config_defaults_are_table_1():
    c = policy.LADConfig()
    assert (c.capacity, c.tau, c.k_max, c.rho, c.w_h, c.eps) == (50, 10, 50, 1.01, 0.5, 1e-3)
    w, h = c.when, c.how
    assert (w.l_user, w.l_assistant, w.l_environment) == (1.0, 1.0, 2.0)
    assert (h.l_user, h.l_assistant, h.l_environment) == (0.1, 0.1, 2.0)
    assert (w.amplitude, w.noise, w.w_gen) == (0.1, 0.1, 0.4)
    assert (h.amplitude, h.noise, h.w_gen) == (0.05, 0.01, 0.3)
    p = c.params(jnp.float64)
    ls = np.exp(np.asarray(p.when.kernel.log_lengthscale))
    np.testing.assert_allclose(ls, [1.0] * 4 + [2.0] * 15)
    np.testing.assert_allclose(np.exp(np.asarray(p.how.kernel.log_lengthscale))[:4], 0.1)
    assert c.dim == 19 and policy.LADConfig(with_assistant=True).dim == 21


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(k_max=0), "k_max"),
        (dict(w_h=1.5), "w_h"),
        (dict(eps=-1.0), "eps"),
        (dict(when_w_gen=2.0), "w_gen"),
        (dict(how_l_user=-0.1), "l_user"),
        (dict(rebuild="magic"), "rebuild"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        policy.LADConfig().replace(**changes)


@pytest.mark.parametrize("field", ["adapt", "with_assistant"])
def test_config_flags_must_be_bools(field):
    with pytest.raises(TypeError, match=rf"{field}: expected a bool"):
        policy.LADConfig().replace(**{field: "False"})  # a truthy string


def test_only_traced_fields_vary_per_configuration():
    cfg = policy.LADConfig(**SMALL)
    assert {"w_h", "eps", "rho", "when_w_gen", "how_amplitude"} <= set(policy.TRACED_FIELDS)
    for field in ("assist_max_var", "k_max", "rate_hz", "adapt"):
        with pytest.raises(ValueError, match=rf"{field}: not a traced hyper-parameter"):
            policy.grid(cfg, **{field: [0.1, 1.0]})
        with pytest.raises(ValueError, match=field):
            cfg.params(**{field: 1.0})


def test_grid_equals_per_configuration_params_and_compiles_nothing():
    # It stacked C device arrays per leaf with jnp.stack: a C-operand concatenation compiled
    # for every grid size (14 s at C = 4,096 on a CPU), so large sweeps stalled before running.
    cfg = policy.LADConfig(**SMALL)
    # every field the experts' parameters read (and one they do not: w_gen) is varied
    axes = dict(
        when_l_user=[0.5, 2.0],
        how_l_environment=[1.0, 3.0],
        how_amplitude=[0.02, 0.05],
        when_noise=[0.1, 0.3],
        rho=[1.01, 1.5],
        eps=[1e-3, 1e-2],
        when_w_gen=[0.2, 0.6],
    )
    cfg.params(jnp.float32)  # warm the eager ops grid shares with params
    for n in (1, 3):  # grids of new sizes
        with backend_compiles() as compiles:
            params, values = policy.grid(cfg, dtype=jnp.float32, **axes, w_h=[0.5] * n)
        assert compiles == []
    c = 2**7 * 3
    assert params.w_h.shape == (c,) and values["eps"].shape == (c,)
    for i in (0, 5, 11, 77, 200, c - 1):
        one = cfg.params(jnp.float32, **{k: float(v[i]) for k, v in values.items()})
        got = [x[i] for x in jax.tree_util.tree_leaves(params)]
        for a, b in zip(jax.tree_util.tree_leaves(one), got, strict=True):
            assert a.dtype == b.dtype == jnp.float32
            np.testing.assert_array_equal(a, b)
    assert isinstance(params.when.log_noise, jax.Array)


# ---------------------------------------------------------------------------------------------
# The step: decisions, boundary checks, compile counts
# ---------------------------------------------------------------------------------------------
def test_before_any_label_and_far_from_data_the_policy_does_not_assist():
    model = policy.lad(**SMALL)
    state = model.init(model.params(jnp.float32))
    for i in range(3):
        state, out = model.step(state, _obs(i))
        assert not bool(out.assist)
        np.testing.assert_array_equal(out.command, _obs(i).user.command)
        assert float(out.p_help) == 0.5
    # Learn "always help" on a small region, then probe far from it.
    for i in range(40):
        state, out = model.step(state, _obs(i % 4), Label(h=np.True_, a=np.ones(2, np.float32)))
    _, near = model.step(state, _obs(1))
    assert bool(near.assist) and float(near.p_help) > 0.5
    fresh = state._replace(window=model.init(model.params(jnp.float32)).window)
    far = _obs(99, laser=60.0)  # all ranges 60 m, training saw <= 4 m
    _, out = model.step(fresh, far)
    assert float(out.p_help) == 0.5
    assert not bool(out.assist)
    np.testing.assert_array_equal(out.command, far.user.command)


def test_assist_requires_both_mixtures():
    model = policy.lad(**SMALL)
    state = model.init(model.params(jnp.float32))
    for i in range(20):  # h = 0 only: the regressor never gets an expert
        state, _ = model.step(state, _obs(i % 3), Label(h=np.False_, a=np.zeros(2, np.float32)))
    state = state._replace(w_h=jnp.asarray(0.0, jnp.float32))  # any p > 0 would assist
    _, out = model.step(state, _obs(1))
    assert int(out.n_experts_when) >= 1 and int(out.n_experts_how) == 0
    assert not bool(out.assist)


def test_step_compiles_at_most_twice_and_never_after():
    model = policy.lad(**SMALL)
    state = model.init(model.params(jnp.float32))
    for i in range(6):
        label = Label(h=np.bool_(i % 2), a=np.full(2, 0.1 * i, np.float32)) if i % 3 else None
        state, _ = model.step(state, _obs(i), label)
    assert compile_count(model.step) == 2
    state = state._replace(w_h=jnp.asarray(0.7, jnp.float32))  # traced: no recompile
    for i in range(4):
        state, _ = model.step(state, _obs(i), Label(h=np.True_, a=np.ones(2, np.float32)))
        state, _ = model.step(state, _obs(i))
    assert compile_count(model.step) == 2


@pytest.mark.parametrize("donate", [False, True])
def test_assisting_step_equals_step_and_hands_the_experts_back(donate):
    # lad().step without a label runs a program that returns only the window and counters:
    # the new state must equal policy.step's, and its experts must be the input's own arrays
    # (neither copied nor re-created, donated or not).
    model = policy.lad(donate=donate, **SMALL)
    state = model.init(model.params(jnp.float32))
    for i in range(12):
        label = Label(h=np.bool_(i % 2), a=np.ones(2, np.float32))
        state, _ = model.step(state, _obs(i % 5), label)
    ref_state, ref_out = jax.jit(lambda s, o: policy.step(model.config, s, o))(state, _obs(7))
    new, out = model.step(state, _obs(7))
    jax.tree_util.tree_map(np.testing.assert_array_equal, new, ref_state)
    jax.tree_util.tree_map(
        lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7), out, ref_out
    )
    assert int(new.n_steps) == int(state.n_steps) + 1
    kept = [new.when, new.how, new.w_h, new.n_labelled, new.n_help]
    given = [state.when, state.how, state.w_h, state.n_labelled, state.n_help]
    for a, b in zip(jax.tree_util.tree_leaves(kept), jax.tree_util.tree_leaves(given), strict=True):
        assert a is b
    state, _ = model.step(new, _obs(8), Label(h=np.True_, a=np.ones(2, np.float32)))  # learns on
    assert int(state.n_labelled) == 13


def test_assisting_program_refuses_a_step_that_changes_other_fields(monkeypatch):
    # The assisting program trusts that only window and counters change without a label; it
    # checks that while tracing, so a future step that changes more cannot drop the change.
    from ladjax.policy import model as model_mod

    real = model_mod.step

    def drifting(config, state, obs, label=None):
        new, out = real(config, state, obs, label)
        return new._replace(w_h=new.w_h + 1.0), out

    monkeypatch.setattr(model_mod, "step", drifting)
    model = policy.lad(**SMALL)
    state = model.init(model.params(jnp.float32))
    with pytest.raises(RuntimeError, match="other than"):
        model.step(state, _obs(0))


def test_step_without_how_outputs_learns_the_same_state():
    # how_outputs=False (a sweep's training replay) routes the regressor only on h = 1 steps,
    # inside the learning branch: the states must equal step's bit for bit, the When-to-Help
    # outputs too, and the How-to-Help outputs read as "no prediction" (NaN, no assistance).
    cfg = policy.LADConfig(**SMALL)
    state = policy.init(cfg, cfg.params(jnp.float32))
    full = jax.jit(functools.partial(policy.step, cfg))
    lean = jax.jit(
        functools.partial(policy.step, cfg, options=policy.StepOptions(how_outputs=False))
    )
    a, b = state, state
    rng = np.random.default_rng(0)
    for i in range(40):
        h = np.bool_(rng.random() < 0.4 or i == 5)
        label = Label(h=h, a=rng.normal(size=2).astype(np.float32))
        if i == 30:  # a non-finite action label is skipped the same way by both
            label = Label(h=np.True_, a=np.array([np.nan, 0.0], np.float32))
        obs = _obs(i % 7) if i != 20 else _obs(laser=np.nan)  # one held input
        a, oa = full(a, obs, label)
        b, ob = lean(b, obs, label)
        for leaf_a, leaf_b in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            np.testing.assert_array_equal(np.asarray(leaf_a), np.asarray(leaf_b))
        np.testing.assert_array_equal(oa.p_help, ob.p_help)
        assert np.all(np.isnan(ob.action)) and np.isnan(ob.action_var)
        assert not bool(ob.assist)
        np.testing.assert_array_equal(ob.command, np.asarray(obs.user.command, np.float32))
    assert int(a.n_help) > 5 and int(policy.count_experts(a)[1]) >= 1


def test_donated_learning_step_updates_the_experts_in_place():
    # A learning step writes one expert per mixture; with donation XLA must not copy the
    # (K_max, capacity + 1, ...) expert arrays to do it (that doubled the step's cost).
    import re

    model = policy.lad(donate=True, **SMALL)
    state = model.init(model.params(jnp.float32))
    label = Label(h=np.True_, a=np.ones(2, np.float32))
    hlo = model.step.jitted.lower(state, _obs(0), label).compile().as_text()
    entry = hlo[hlo.index("ENTRY") :]
    lead = f"{SMALL['k_max']},{SMALL['capacity'] + 1}"
    copies = re.findall(rf"= \w+\[{lead}[\d,]*\]\{{[^}}]*\}} copy\(", entry)
    assert copies == []


def test_step_compiles_with_ladjax_xla_options():
    # lad() compiles with ladjax.compiler_options(): on this jaxlib, no YNNPACK fusions (they
    # made routing about 1.5 x slower on CPU).
    from ladjax._compat import compiler_options

    if not compiler_options():
        pytest.skip("the installed jaxlib has no such option (or LADJAX_XLA_DEFAULTS is set)")
    model = policy.lad(**SMALL)
    state = model.init(model.params(jnp.float32))
    label = Label(h=np.True_, a=np.ones(2, np.float32))  # the learning step has reductions
    hlo = model.step.jitted.lower(state, _obs(0), label).compile().as_text()
    assert "__ynn_fusion" not in hlo
    # So that the check above can fail: on this jaxlib a batched product (the kind the
    # step holds) does get a YNNPACK fusion by default, and none with the options. A small
    # program shows it; the whole step compiled a second time would cost about 20 s.
    x = jnp.ones((3, 12, 19), jnp.float32)
    plain = jax.jit(lambda x: jnp.einsum("kij,kmj->kim", x, x).sum(-1)).lower(x)
    assert "__ynn_fusion" in plain.compile().as_text()
    assert "__ynn_fusion" not in plain.compile(compiler_options()).as_text()


@pytest.mark.parametrize(
    "bad, match",
    [
        (lambda o: o._replace(user=o.user._replace(velocity=np.zeros(3))), "user.velocity"),
        (lambda o: o._replace(user=o.user._replace(command=None)), "user.command"),
        (lambda o: o._replace(environment=EnvironmentState(np.zeros(14))), "environment.laser"),
        (lambda o: o._replace(environment=None), "observation.environment"),
        (lambda o: {"user": o.user}, "observation"),
        (lambda o: o._replace(user=o.user._replace(velocity=np.zeros((2, 2)))), "user.velocity"),
    ],
)
def test_bad_observations_are_rejected_naming_the_field(bad, match):
    model = policy.lad(**SMALL)
    state = model.init()
    with pytest.raises((ValueError, TypeError), match=match):
        model.step(state, bad(_obs()))


def test_bad_labels_and_assistant_mismatch_are_rejected():
    model = policy.lad(**SMALL)
    state = model.init()
    with pytest.raises(ValueError, match="label.a"):
        model.step(state, _obs(), Label(h=np.True_, a=np.zeros(3)))
    o = _obs()
    with pytest.raises(ValueError, match="observation.assistant"):
        model.step(state, o._replace(assistant=data.AssistantState(np.zeros(2, np.float32))))


def test_non_finite_inputs_are_held_not_learned_and_never_corrupt_the_model():
    model = policy.lad(**SMALL)
    state = model.init(model.params(jnp.float32))
    lab = Label(h=np.True_, a=np.ones(2, np.float32))
    for i in range(8):
        state, _ = model.step(state, _obs(i % 2), lab)
    bad = _obs(0)._replace(environment=EnvironmentState(np.full(15, np.nan, np.float32)))
    nan_cmd = _obs(0)._replace(user=UserState(np.zeros(2, np.float32), np.full(2, np.nan)))
    s1, out = model.step(state, bad, lab)
    assert not bool(out.valid) and not bool(out.assist)
    assert int(s1.n_invalid) == 1 and int(s1.n_labelled) == int(state.n_labelled)
    # Nothing was learned: same BVs, same predictions; the skip is counted by the expert.
    np.testing.assert_array_equal(s1.when.experts.gp.size, state.when.experts.gp.size)
    assert int(s1.when.experts.gp.n_skipped.sum()) == int(state.when.experts.gp.n_skipped.sum()) + 1
    for probe in range(3):
        w = np.random.default_rng(probe).normal(size=(SMALL["tau"], 19)).astype(np.float32)
        a, b = model.predict(s1, w), model.predict(state, w)
        np.testing.assert_array_equal(a.p_help, b.p_help)
        np.testing.assert_array_equal(a.action, b.action)
    s2, out = model.step(s1, nan_cmd)
    assert np.all(np.isfinite(np.asarray(out.command))), "a NaN command must become a stop"
    s3, _ = model.step(s2, _obs(1), Label(h=np.True_, a=np.full(2, np.nan, np.float32)))
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(s3.how.experts))
    assert int(s3.how.experts.gp.n_skipped.sum()) >= 1
    assert int(s3.n_help) == int(s2.n_help)  # the regressor's schedule counts what it learned
    # A NaN assist flag is no label: not learned as "no help", not counted.
    s4, _ = model.step(s3, _obs(0), Label(h=np.float32(np.nan), a=np.ones(2, np.float32)))
    assert int(s4.n_labelled) == int(s3.n_labelled) and int(s4.n_help) == int(s3.n_help)
    np.testing.assert_array_equal(s4.when.experts.gp.mean, s3.when.experts.gp.mean)
    np.testing.assert_array_equal(s4.when.experts.gp.size, s3.when.experts.gp.size)
    fresh, _ = model.step(model.init(), _obs(0), Label(h=np.float32(np.nan), a=np.ones(2)))
    assert policy.count_experts(fresh) == (0, 0)


def test_log_likelihood_is_equation_1():
    out = policy.PolicyOutput(
        p_help=None,
        help_score=jnp.asarray([0.3, -1.2]),
        assist=None,
        action=jnp.asarray([[0.1, -0.2], [0.0, 0.5]]),
        action_var=jnp.asarray([0.02, 0.03]),
        action_noise=jnp.asarray([0.01, 0.01]),
        command=None,
        n_experts_when=None,
        n_experts_how=None,
        valid=None,
    )
    lab = Label(h=jnp.asarray([True, False]), a=jnp.asarray([[0.2, -0.1], [9.0, 9.0]]))
    from scipy.stats import norm

    p = norm.cdf(0.3)
    want0 = (
        np.log(p) + norm.logpdf(0.2, 0.1, np.sqrt(0.03)) + norm.logpdf(-0.1, -0.2, np.sqrt(0.03))
    )
    want1 = np.log(1 - norm.cdf(-1.2))
    np.testing.assert_allclose(policy.log_likelihood(out, lab), [want0, want1], rtol=1e-10)


# ---------------------------------------------------------------------------------------------
# The synthetic assistance task
# ---------------------------------------------------------------------------------------------
def test_synthetic_assistance_task_auc_and_rmse_after_one_pass():
    """Train on one pass (prequential), then test on a fresh pass of the same task. The action
    noise std 0.1 is the one Table 1's How-to-Help noise variance (0.01) assumes."""
    noise = 0.1
    train, _ = data.assistance_task(2500, action_noise_std=noise, seed=0)
    test, _ = data.assistance_task(1000, action_noise_std=noise, seed=1)
    cfg = policy.LADConfig()  # Table 1, adaptive experts, float32
    state = policy.init(cfg, cfg.params(jnp.float32))
    state, pre = policy.replay(cfg, state, train)
    _, out = policy.replay(cfg, state, test, learn=False)
    h = np.asarray(test.label.h)
    a_uc = float(policy.auc(out.p_help, h))
    rmse = np.asarray(policy.rmse(out.action, test.label.a, h))
    pre_auc = float(policy.auc(pre.p_help, train.label.h))
    n_when, n_how = (int(v) for v in policy.count_experts(state))
    print(f"test AUC {a_uc:.4f} (prequential {pre_auc:.4f}); RMSE {rmse}; experts {n_when}/{n_how}")
    assert a_uc >= 0.95
    assert np.all(rmse <= 1.5 * noise), rmse
    assert n_when >= 2
    prec, rec = policy.precision_recall(out.assist, h)
    assert float(prec) > 0.9 and float(rec) > 0.9
    assert all(np.isfinite(np.asarray(v)).all() for v in jax.tree.leaves(state))


# ---------------------------------------------------------------------------------------------
# Sweeps
# ---------------------------------------------------------------------------------------------
N_SWEEP = 64  # the count; the sharded test also runs 62 (padding to 64 on 4 devices)


def _sweep_case():
    train, _ = data.assistance_task(150, seed=3)
    test, _ = data.assistance_task(80, seed=4)
    train2, _ = data.assistance_task(150, seed=5)
    trains = data.stack_demonstrations([train, train2])
    cfg = policy.LADConfig(**SMALL)
    params, values = policy.grid(
        cfg,
        dtype=jnp.float64,
        w_h=[0.3, 0.5, 0.7, 0.9],
        when_w_gen=[0.2, 0.4, 0.6, 0.8],
        how_amplitude=[0.02, 0.05],
        eps=[1e-3, 1e-2],
    )
    params = jax.tree_util.tree_map(lambda x: x[:N_SWEEP], params)
    values = {k: v[:N_SWEEP] for k, v in values.items()}
    return cfg, params, values, trains, test


@functools.cache
def _one_device_sweep():
    """The single-device sweep both sweep tests check (run once per process)."""
    cfg, params, values, trains, test = _sweep_case()
    res = policy.sweep(cfg, params, trains, test, values=values, keep_states=True)
    return cfg, params, trains, test, res


def test_vmapped_sweep_equals_separate_runs():
    cfg, params, trains, test, res = _one_device_sweep()
    assert params.w_h.shape == (N_SWEEP,)
    # the trained states of the sweep equal those of the single replays
    batched = res.states
    assert batched.n_labelled.shape == ()  # the schedule counter stays unbatched
    assert batched.when.active.shape == (N_SWEEP, cfg.k_max)
    for i in range(N_SWEEP):
        p = jax.tree_util.tree_map(lambda x, i=i: x[i], params)
        s, out = policy.replay(cfg, policy.init(cfg, p), trains)
        _, o2 = policy.replay(cfg, s, test, learn=False)
        for a, b in zip(jax.tree.leaves(s), jax.tree.leaves(res.state(i)), strict=True):
            assert np.shape(a) == np.shape(b)
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)
        h_tr = trains.label.h.reshape(-1)
        want = {
            "auc_train": policy.auc(out.p_help.reshape(-1), h_tr),
            "auc_test": policy.auc(o2.p_help, test.label.h),
            "rmse_test": policy.rmse(o2.action, test.label.a, test.label.h),
        }
        for k, v in want.items():
            np.testing.assert_allclose(res.metrics[k][i], np.asarray(v), rtol=1e-9, err_msg=k)
    assert res.n_configs == N_SWEEP
    with pytest.raises(IndexError, match=f"configuration {N_SWEEP} out of range"):
        res.state(N_SWEEP)
    with pytest.raises(ValueError, match="keep_states=True"):
        policy.SweepResult(values={}, metrics=res.metrics).state(0)
    table = res.table(top=5)
    assert "auc_test" in table and len(table.splitlines()) == 6


def test_sweep_with_the_gpu_layouts_equals_the_cpu_layouts():
    # A GPU sweep stores the experts per leaf and routes from their own bases; its vmapped
    # writes (batched expert index, skipped updates dropped) must train the same models.
    from ladjax.mixture import unstacked

    cfg, params, trains, test, ref = _one_device_sweep()
    gpu = cfg.replace(layout=mixture.Layout(route_copy=False, pack_experts=False))
    res = policy.sweep(gpu, params, trains, test, keep_states=True)
    for k in ref.metrics:
        np.testing.assert_allclose(res.metrics[k], ref.metrics[k], rtol=1e-9, err_msg=k)
    for i in (0, N_SWEEP - 1):
        a, b = unstacked(res.state(i)), unstacked(ref.state(i))
        b = b._replace(when=b.when._replace(route_basis=a.when.route_basis))
        b = b._replace(how=b.how._replace(route_basis=a.how.route_basis))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-9, atol=1e-12)


def test_sweep_in_chunks_equals_one_call_and_compiles_once():
    from ladjax.policy import sweeps

    cfg, params, trains, test, ref = _one_device_sweep()
    done = []
    before = compile_count(sweeps._sweep.jitted())
    # 64 configurations in calls of at most 24: three of 22 (the last padded), one program
    res = policy.sweep(
        cfg, params, trains, test, keep_states=True, chunk=np.int64(24), progress=done.append
    )
    assert compile_count(sweeps._sweep.jitted()) == before + 1
    assert done == [22, 22, 20]
    for k in ref.metrics:
        assert res.metrics[k].shape == ref.metrics[k].shape
        np.testing.assert_allclose(res.metrics[k], ref.metrics[k], rtol=1e-9, err_msg=k)
    assert res.states.when.active.shape == (N_SWEEP, cfg.k_max)
    for i in (0, 21, 22, 43, 44, N_SWEEP - 1):  # both sides of each call's boundary
        for a, b in zip(jax.tree.leaves(res.state(i)), jax.tree.leaves(ref.state(i)), strict=True):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-9, atol=1e-12)
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="chunk: expected a positive number"):
            policy.sweep(cfg, params, trains, test, chunk=bad)


def test_sweep_sharded_over_four_host_devices_equals_unsharded(tmp_path):
    # The single-device reference comes from this process (the previous test's sweep), so
    # the subprocess compiles only the sharded program.
    *_, ref = _one_device_sweep()
    expected = tmp_path / "expected.npz"
    leaves = {f"s{i}": np.asarray(x) for i, x in enumerate(jax.tree.leaves(ref.states))}
    np.savez(expected, **leaves, **{f"m_{k}": np.asarray(v) for k, v in ref.metrics.items()})
    script = textwrap.dedent(
        f"""
        import jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        import sys; sys.path.insert(0, "tests")
        from test_policy import _sweep_case
        from ladjax import policy
        from ladjax.policy.sweeps import _map_configs
        assert len(jax.devices()) == 4, jax.devices()
        cfg, params, values, trains, test = _sweep_case()
        a = policy.sweep(cfg, params, trains, test, devices=jax.devices(), keep_states=True)
        b = np.load({str(expected)!r})
        assert set(a.metrics) == {{k[2:] for k in b.files if k.startswith("m_")}}
        for k in a.metrics:
            np.testing.assert_allclose(a.metrics[k], b["m_" + k], rtol=1e-9, err_msg=k)
        assert a.states.when.active.shape[0] == {N_SWEEP}
        leaves = jax.tree.leaves(a.states)
        assert len(leaves) == len([k for k in b.files if k.startswith("s")])
        for i, x in enumerate(leaves):
            y = b[f"s{{i}}"]
            assert np.shape(x) == y.shape, (i, np.shape(x), y.shape)
            np.testing.assert_allclose(np.asarray(x), y, rtol=1e-9, atol=1e-12)
        # 62 configurations on 4 devices: padded to 64, the padding rows dropped
        p62 = jax.tree.map(lambda x: x[:62], params)
        c = policy.sweep(cfg, p62, trains, test, devices=jax.devices(), keep_states=True)
        assert c.n_configs == 62 and c.states.when.active.shape[0] == 62
        for k in c.metrics:
            np.testing.assert_allclose(c.metrics[k], b["m_" + k][:62], rtol=1e-9, err_msg=k)
        # the configurations' leaves keep their first 62 rows, the shared ones (STATE_AXES) match
        first62 = _map_configs(lambda x: x[:62], a.states)
        for x, y in zip(jax.tree.leaves(c.states), jax.tree.leaves(first62), strict=True):
            assert np.shape(x) == np.shape(y)
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-9, atol=1e-12)
        print("OK", a.n_configs, c.n_configs)
        """
    )
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4")
    env["JAX_PLATFORMS"] = "cpu"
    r = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=900
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"OK {N_SWEEP} 62" in r.stdout


def test_sweep_rejects_unbatched_params():
    cfg = policy.LADConfig(**SMALL)
    demo, _ = data.assistance_task(20)
    with pytest.raises(ValueError, match="leading configuration axis"):
        policy.sweep(cfg, cfg.params(), demo)


# ---------------------------------------------------------------------------------------------
# Save / load
# ---------------------------------------------------------------------------------------------
def _trained():
    cfg = policy.LADConfig(**SMALL)
    demo, _ = data.assistance_task(120, seed=2)
    state, _ = policy.replay(cfg, policy.init(cfg, cfg.params(jnp.float32)), demo)
    return cfg, state


def test_save_load_round_trip_in_a_fresh_process(tmp_path):
    cfg, state = _trained()
    path = tmp_path / "model.npz"
    policy.save_model(path, cfg, state)
    probe, _ = data.assistance_task(40, seed=9)
    _, out = policy.replay(cfg, state, probe, learn=False)
    np.save(tmp_path / "expected.npy", np.asarray(out.p_help))
    np.save(tmp_path / "expected_action.npy", np.asarray(out.action))
    script = textwrap.dedent(
        f"""
        import numpy as np
        from ladjax import data, policy
        cfg, state = policy.load_model({str(path)!r})
        probe, _ = data.assistance_task(40, seed=9)
        _, out = policy.replay(cfg, state, probe, learn=False)
        want = np.load({str(tmp_path / "expected.npy")!r})
        want_a = np.load({str(tmp_path / "expected_action.npy")!r})
        np.testing.assert_array_equal(np.asarray(out.p_help), want)
        np.testing.assert_array_equal(np.asarray(out.action), want_a)
        print("OK")
        """
    )
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    cfg2, state2 = policy.load_model(path)
    assert cfg2 == cfg
    # the routing copy of the bases is derived data: not stored, re-derived on load
    with np.load(path) as z:
        assert not [k for k in z.files if "route_basis" in k]
    for a, b in zip(jax.tree.leaves(state), jax.tree.leaves(state2), strict=True):
        np.testing.assert_array_equal(a, b)


def test_model_without_routing_copy_replays_alike_and_round_trips(tmp_path):
    cfg_d, state_d = _trained()  # the default: decided by the backend
    has_copy = bool(mixture.default_route_copy())
    cfg_o = dataclasses.replace(cfg_d, layout=mixture.Layout(route_copy=not has_copy))  # other
    demo, _ = data.assistance_task(120, seed=2)
    # the default layout's replay is _trained's own program (no second compile)
    run_d = policy.replay(cfg_d, policy.init(cfg_d, cfg_d.params(jnp.float32)), demo)
    run_o = policy.replay(cfg_o, policy.init(cfg_o, cfg_o.params(jnp.float32)), demo)
    (state, out), (state_n, out_n) = (run_d, run_o) if has_copy else (run_o, run_d)
    cfg_n = cfg_o if has_copy else cfg_d
    assert state_n.when.route_basis.shape[-1] == 0 and state.when.route_basis.shape[-1] > 0
    np.testing.assert_array_equal(out_n.assist, out.assist)
    np.testing.assert_allclose(out_n.p_help, out.p_help, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out_n.action, out.action, rtol=1e-5, atol=1e-6)
    path = tmp_path / "model.npz"
    policy.save_model(path, cfg_n, state_n)
    cfg2, state2 = policy.load_model(path)
    assert cfg2 == cfg_n and state2.how.route_basis.shape == state_n.how.route_basis.shape
    with pytest.raises(ValueError, match="route_copy"):
        policy.LADConfig(layout=mixture.Layout(route_copy=1))
    # the default (None) is decided where the model is built: with the copy on a CPU
    assert policy.LADConfig().layout is None
    assert (state_d.when.route_basis.shape[-1] > 0) is mixture.default_route_copy()


def test_truncated_foreign_and_mismatched_model_files_give_clear_errors(tmp_path):
    cfg, state = _trained()
    path = tmp_path / "model.npz"
    policy.save_model(path, cfg, state)
    blob = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ValueError, match="truncated or foreign"):
        policy.load_model(tmp_path / "cut.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="not a ladjax model"):
        policy.load_model(tmp_path / "other.npz")
    demo_file = tmp_path / "demo.npz"
    data.save_demonstrations(demo_file, data.assistance_task(10)[0])
    with pytest.raises(ValueError, match="not a ladjax model"):
        policy.load_model(demo_file)
    with pytest.raises(FileNotFoundError):
        policy.load_model(tmp_path / "missing.npz")
    with np.load(path) as z:
        arrays = dict(z)
    key = next(k for k in arrays if "bv_sum" in k)
    arrays[key] = np.zeros(7, np.float32)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="bv_sum"):
        policy.load_model(tmp_path / "bad.npz")
    # right shapes, inconsistent contents: an expert claiming more BVs than it holds
    with np.load(path) as z:
        arrays = dict(z)
    key = next(k for k in arrays if k.startswith(".when.experts") and k.endswith(".size"))
    arrays[key] = arrays[key] + 1
    np.savez(tmp_path / "counts.npz", **arrays)
    with pytest.raises(ValueError, match=r"when\.experts: BV counts"):
        policy.load_model(tmp_path / "counts.npz")
    # a corrupt header: every defect named, with the path
    for name, edit in [
        ("nodtype", lambda h: {k: v for k, v in h.items() if k != "dtype"}),
        ("dtype", lambda h: {**h, "dtype": "int32"}),
        ("version", lambda h: {**h, "version": "1a"}),
        ("list", lambda h: [h]),
    ]:
        with np.load(path) as z:
            arrays = dict(z)
        header = json.loads(bytes(arrays[_HEADER]).decode())
        arrays[_HEADER] = np.frombuffer(json.dumps(edit(header)).encode(), np.uint8)
        np.savez(tmp_path / f"{name}.npz", **arrays)
        with pytest.raises(ValueError, match=rf"{name}\.npz: (the model's dtype|corrupt header)"):
            policy.load_model(tmp_path / f"{name}.npz")
    # a state of another config is refused when saving, not when loading
    with pytest.raises(ValueError, match=r"state: leaf \.how\.active: expected bool\(5,\)"):
        policy.save_model(tmp_path / "other_config.npz", cfg.replace(k_max=5), state)
    assert not (tmp_path / "other_config.npz").exists()


def test_confidence_gate_stops_takeovers_at_the_edge_of_the_data():
    """Just outside the demonstrated states p is a hair above 0.5 while the action has shrunk
    to zero: the paper's rule takes over with a stop; the optional variance gate does not."""
    lab = Label(h=np.True_, a=np.ones(2, np.float32))
    edge = _obs(99, laser=4.0)
    outs = {}
    for gate in (None, 0.5):
        model = policy.lad(assist_max_var=gate, **SMALL)
        state = model.init(model.params(jnp.float32))
        for i in range(40):
            state, _ = model.step(state, _obs(i % 4), lab)
        near_state = state
        fresh = state._replace(window=model.init(model.params(jnp.float32)).window)
        _, outs[gate] = model.step(fresh, edge)
        _, near = model.step(near_state, _obs(40 % 4))  # continues the demonstrated cycle
        assert bool(near.assist), "well inside the data both rules assist"
    assert float(outs[None].p_help) > 0.5 and np.abs(np.asarray(outs[None].action)).max() < 1e-6
    assert bool(outs[None].assist)  # the paper's rule: a takeover that stops the chair
    assert not bool(outs[0.5].assist)
    np.testing.assert_array_equal(outs[0.5].command, edge.user.command)
    with pytest.raises(ValueError, match="assist_max_var"):
        policy.LADConfig(assist_max_var=2.0)


def test_replay_pads_lengths_to_a_bucket_and_gives_the_unpadded_results():
    """Recordings of 37 and 50 steps with different metadata run one compiled program (both
    pad to 64 steps), and states and outputs equal those of a replay compiled for the exact
    length, bit for bit; a masked gap mid-drive stays masked."""
    from ladjax.policy.replay import _replay

    assert [policy.bucket_length(n) for n in (0, 1, 64, 65, 300, 1024, 1025)] == [
        64,
        64,
        64,
        128,
        512,
        1024,
        2048,
    ]
    with pytest.raises(TypeError):
        policy.bucket_length(3.7)
    cfg = policy.LADConfig(**SMALL)
    fresh = policy.init(cfg, cfg.params(jnp.float32))
    long_demo, _ = data.assistance_task(50, seed=4)
    other, _ = data.assistance_task(37, seed=6)  # another recording: other metadata
    assert other.metadata != long_demo.metadata
    gap = jnp.asarray(other.mask).at[10:14].set(False)
    short = dataclasses.replace(other, mask=gap, label=other.label._replace(h=other.label.h & gap))
    padded = [policy.replay(cfg, fresh, short)]
    n_compiled = compile_count(_replay.jitted())
    padded.append(policy.replay(cfg, fresh, long_demo))
    assert compile_count(_replay.jitted()) == n_compiled  # the 50-step one reused it
    exact = policy.replay(cfg, fresh, short, bucket=False)
    assert padded[0][1].p_help.shape == (37,)
    assert not np.asarray(padded[0][1].valid[10:14]).any()
    for a, b in zip(jax.tree.leaves(padded[0]), jax.tree.leaves(exact), strict=True):
        np.testing.assert_array_equal(a, b)
    # a batch (N, T) is padded along T only, and test mode too
    tail = dataclasses.replace(jax.tree.map(lambda x: x[13:], long_demo), metadata=())
    both = jax.tree.map(lambda *xs: jnp.stack(xs), dataclasses.replace(short, metadata=()), tail)
    run_b = policy.replay(cfg, padded[1][0], both, learn=False)
    run_e = policy.replay(cfg, padded[1][0], both, learn=False, bucket=False)
    assert run_b[1].action.shape == (2, 37, 2)
    for a, b in zip(jax.tree.leaves(run_b), jax.tree.leaves(run_e), strict=True):
        np.testing.assert_array_equal(a, b)
    # an empty demonstration is not padded (there is no step to repeat)
    _, out0 = policy.replay(cfg, fresh, jax.tree.map(lambda x: x[:0], short), learn=False)
    assert out0.p_help.shape == (0,)
    # inside a caller's jit replay traces inline (the padding in jnp) and agrees
    in_jit = jax.jit(lambda s, d: policy.replay(cfg, s, d, learn=False))(padded[1][0], short)
    np.testing.assert_allclose(
        in_jit[1].p_help,
        exact_p := policy.replay(cfg, padded[1][0], short, learn=False)[1].p_help,
        rtol=1e-6,
        atol=1e-7,
    )
    assert exact_p.shape == (37,)


@pytest.mark.parametrize("as_selects", [False, True])
def test_an_inactive_step_returns_the_state_exactly_and_an_active_one_is_the_plain_step(
    as_selects,
):
    """``step(..., active=)``: ``False`` leaves every leaf as it came in (a padded step), as a
    real branch and traced as selects (where the mixtures gate their writes instead);
    ``True`` gives the plain step's state and outputs."""
    import contextlib

    from ladjax._branch import as_selects as selects

    config = policy.LADConfig(**SMALL)
    model = policy.lad(config)
    state = model.init(model.params(np.float32))
    rng = np.random.default_rng(3)
    for i in range(12):  # experts in use, both mixtures
        label = Label(h=np.bool_(i % 3 != 0), a=rng.normal(0, 0.2, 2).astype(np.float32))
        state, _ = model.step(state, _obs(i), label)
    obs, label = _obs(20), Label(h=np.True_, a=np.array([0.1, -0.2], np.float32))

    def run(active):
        with selects() if as_selects else contextlib.nullcontext():
            return jax.jit(lambda s, o, lab, a: policy.step(config, s, o, lab, active=a))(
                state, obs, label, jnp.asarray(active)
            )

    off, _ = run(False)
    for a, b in zip(jax.tree.leaves(off), jax.tree.leaves(state), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    on, out_on = run(True)
    plain, out_plain = jax.jit(lambda s, o, lab: policy.step(config, s, o, lab))(state, obs, label)
    for a, b in zip(
        jax.tree.leaves((on, out_on)), jax.tree.leaves((plain, out_plain)), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert int(on.n_steps) == int(state.n_steps) + 1
