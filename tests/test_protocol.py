"""The batched §5 protocol (:mod:`ladjax.experiments.protocol`) against the sequential one,
run by run, in float64 on small synthetic demonstrations of unequal lengths."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ladjax import data
from ladjax.data import Label
from ladjax.experiments.protocol import (
    permutation_orders,
    pick,
    run_permutation,
    run_protocol,
    stack_params,
)
from ladjax.policy import LADConfig, replay


def synthetic_demos(lengths, seed=0) -> data.Demonstration:
    """Demonstrations whose help flag follows a turn-like feature (so AUC is informative)
    and whose actions are a smooth function of the state; padded to the longest."""
    out = []
    for i, t in enumerate(lengths):
        r = np.random.default_rng(seed + i)
        phase = np.cumsum(r.uniform(0.05, 0.15, size=t))
        turn = np.sin(phase)
        vel = np.stack([0.5 + 0.1 * np.cos(phase), 0.4 * turn], -1) + 0.02 * r.normal(size=(t, 2))
        cmd = np.stack([0.6 + 0 * turn, np.clip(turn, -0.15, 0.5)], -1)
        laser = 2.0 + np.outer(turn, np.linspace(-1, 1, 15)) + 0.05 * r.normal(size=(t, 15))
        obs = data.observation(velocity=vel, command=cmd, laser=laser)
        h = turn > 0.6
        a = np.stack([0.4 + 0.1 * turn, 0.5 * turn], -1)
        out.append(data.demonstration(obs, Label(h=h, a=a), metadata={"seed": seed + i}))
    return data.stack_demonstrations(out)


SMALL = LADConfig(k_max=3, capacity=6, tau=3).replace(how_l_user=1.0)


def _check_run(ref, runs, c, p):
    np.testing.assert_allclose(runs.auc_by_demo[c, p], ref["auc_by_demo"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(runs.rmse_by_demo[c, p], ref["rmse_by_demo"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(runs.auc_train[c, p], ref["auc_train"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(runs.rmse_train[c, p], ref["rmse_train"], rtol=1e-9, atol=1e-12)
    assert runs.experts_when[c, p] == ref["experts_when"]
    assert runs.experts_how[c, p] == ref["experts_how"]
    t = ref["test_outputs"]
    n = len(t.p_help)
    np.testing.assert_allclose(runs.test_p_help[c, p, :n], t.p_help, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(runs.test_action_var[c, p, :n], t.action_var, rtol=1e-9, atol=1e-12)
    # the models after one demonstration (the closed loop's) are the same models
    got = pick(runs.first, c, p)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(ref["first"]), strict=True):
        np.testing.assert_allclose(
            np.asarray(a, float), np.asarray(b, float), rtol=1e-9, atol=1e-11
        )


@pytest.mark.parametrize(
    "perm_axis, adapt",
    [
        ("vmap", True),
        ("map", False),
        # the other two pairings (each layout with and without adaptation) are slow extras
        pytest.param("vmap", False, marks=pytest.mark.slow),
        pytest.param("map", True, marks=pytest.mark.slow),
    ],
)
def test_batched_protocol_equals_the_sequential_one_run_by_run(perm_axis, adapt):
    demos = synthetic_demos([37, 30, 41, 26])
    base = SMALL.replace(adapt=adapt)
    configs = [base.replace(w_h=0.5, when_w_gen=0.4), base.replace(w_h=0.6, when_w_gen=0.7)]
    orders = np.stack(permutation_orders(4, 3, seed=1))
    params = stack_params(configs, jnp.float64)
    runs = run_protocol(base, params, demos, orders, perm_axis=perm_axis)
    assert runs.auc_by_demo.shape == (2, 3, 4) and runs.rmse_by_demo.shape == (2, 3, 4, 2)
    assert np.isfinite(runs.auc_by_demo).all()
    for c in range(len(configs)):
        for p, order in enumerate(orders):
            one = jax.tree.map(lambda x, c=c: jnp.asarray(x[c]), params)
            ref = run_permutation(base, demos, order, params=one)
            _check_run(ref, runs, c, p)
            # held-out predictions of the first model: test mode over order[1:]
            held = demos[np.asarray(order[1:])]
            _, out = replay(base, ref["first"], held, learn=False)
            np.testing.assert_allclose(
                runs.held_action_var[c, p], out.action_var, rtol=1e-9, atol=1e-12
            )
    # more than one expert grew somewhere, so routing and spawning were exercised
    assert runs.experts_when.max() >= 2
    # other traced values, the same shapes: no new compile
    from ladjax.experiments.protocol import _protocol

    compiled = _protocol._cache_size()
    other = stack_params([base.replace(w_h=0.7), base.replace(how_l_user=0.5)], jnp.float64)
    again = run_protocol(base, other, demos, orders[::-1], perm_axis=perm_axis)
    assert _protocol._cache_size() == compiled and again.auc_by_demo.shape == (2, 3, 4)


def test_protocol_rejects_orders_that_are_not_permutations():
    demos = synthetic_demos([12, 10])
    params = stack_params([SMALL], jnp.float64)
    with pytest.raises(ValueError, match="orders: expected"):
        run_protocol(SMALL, params, demos, np.zeros((2, 3), int))
    with pytest.raises(ValueError, match="permutation of range"):
        run_protocol(SMALL, params, demos, np.zeros((2, 2), int))
    with pytest.raises(ValueError, match="perm_axis"):
        run_protocol(SMALL, params, demos, [[0, 1]], perm_axis="pmap")
