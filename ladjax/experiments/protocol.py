"""The §5 train/test protocol (paper §5.4) as one data-parallel program.

In one *run* a fresh LAD model learns the demonstrations of one random order prequentially
(each step predicted, then learned) except the last, which it is then tested on (predict
only). Runs differ only in the order of the data, in traced hyper-parameters and, for the
single-expert comparison, in one static ``K_max``. So every run of every configuration is
one ``vmap``: the order is an ``(P, N)`` index array gathered on the device, demonstrations
shorter than the longest are padded with masked steps (which leave the state as it is), and
the configuration axis is sharded over the devices like :func:`ladjax.policy.sweep`.

**Two layouts of the permutation axis** (``perm_axis``), with the same results:

- ``"vmap"``: every permutation of every configuration in parallel. The models' step
  counters then differ between lanes (each order has its own demonstration lengths and
  labels), so every branch of the step (a padded step, a rebuild of an expert's
  hyper-parameters every 10 samples, a deletion, the How-to-Help update) has a batched
  predicate and would run for the whole batch whenever one lane needs it. The program
  therefore computes them as selects (:func:`ladjax._branch.as_selects`): the step has no
  control flow left, which on a GPU means no predicate travels back to the host and XLA can
  launch a step as one command buffer. Best when there are few configurations (``ladjax
  reproduce`` on a GPU, where a step costs about the same for one lane as for thirty).
- ``"map"``: the permutations one after another inside the same program, the
  configurations in parallel sharing each permutation's counters (so the schedule stays a
  real branch, as in a sweep). Best with many configurations, and on a CPU.

Each run is one scan over its training demonstrations (the model after the first one kept
on the way) and one test-mode pass in which the test demonstration and, for the confidence
gate, the held-out demonstrations run side by side, since only the input window changes
when nothing is learned.

``"auto"`` takes ``"vmap"`` on an accelerator for at most 128 configurations a device and
``"map"`` otherwise. :func:`run_permutation` is the same protocol for one order, step by
step through :func:`ladjax.policy.replay`: the reference the batched program is tested
against.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ladjax._branch import as_selects, gate_or_keep
from ladjax.data import Demonstration
from ladjax.data.window import window_init
from ladjax.policy import LADConfig, LADParams, LADState, auc, count_experts, init, replay, rmse
from ladjax.policy import metrics as _metrics
from ladjax.policy.model import StepOptions, step

PERM_AXES = ("auto", "vmap", "map")


def permutation_orders(n_demos: int, n_permutations: int, seed: int) -> list[np.ndarray]:
    """The protocol's random orders of the demonstrations (``n_permutations`` of ``(N,)``)."""
    rng = np.random.default_rng(seed)
    return [rng.permutation(n_demos) for _ in range(n_permutations)]


class Runs(NamedTuple):
    """Every run's scores, as numpy arrays with leading ``(C, P)`` (configurations,
    permutations); ``N`` demonstrations (the last one of each order is the test one), ``T``
    padded steps, ``K`` experts, ``d`` features.

    Attributes:
        auc_by_demo: ``(C, P, N)`` When-to-Help AUC of ``p(h)`` per demonstration in the
            run's order (training ones prequential, then the test one).
        rmse_by_demo: ``(C, P, N, 2)`` How-to-Help ``(linear m/s, angular rad/s)`` RMSE over
            each demonstration's ``h = 1`` steps.
        auc_train, rmse_train: ``(C, P)`` and ``(C, P, 2)``: the training demonstrations
            pooled into one sample.
        experts_when, experts_how: ``(C, P)`` experts grown by the end of training.
        log_lengthscale_when, log_lengthscale_how: ``(C, P, K, d)`` each expert's
            length-scales (log, input units) after training.
        usage_when, usage_how: ``(C, P, K)`` samples routed to each expert.
        active_when, active_how: ``(C, P, K)`` experts in use.
        test_p_help, test_action_var: ``(C, P, T)``; test_action: ``(C, P, T, 2)``: the
            test phase's outputs (zeros on padded steps).
        held_action_var: ``(C, P, N - 1, T)`` the How-to-Help ``V[f]`` of the model after
            its first demonstration, predicting (test mode) the demonstrations it did not
            learn, ``order[1:]`` (the confidence gate's sample); ``None`` unless asked for.
        first: the models after their first demonstration, one
            :class:`~ladjax.policy.LADState` with leading ``(C, P)`` on every leaf (the
            closed loop's models); ``None`` unless asked for.
    """

    auc_by_demo: np.ndarray
    rmse_by_demo: np.ndarray
    auc_train: np.ndarray
    rmse_train: np.ndarray
    experts_when: np.ndarray
    experts_how: np.ndarray
    log_lengthscale_when: np.ndarray
    log_lengthscale_how: np.ndarray
    usage_when: np.ndarray
    usage_how: np.ndarray
    active_when: np.ndarray
    active_how: np.ndarray
    test_p_help: np.ndarray
    test_action: np.ndarray
    test_action_var: np.ndarray
    held_action_var: np.ndarray | None
    first: LADState | None


# ------------------------------------------------------------------------ the sequential path


def _fresh(cfg: LADConfig, dtype=jnp.float32) -> LADState:
    return init(cfg, cfg.params(dtype))


def _score_demo(out, demo) -> tuple[float, np.ndarray]:
    """``(AUC of p(h), (linear, angular) RMSE over h = 1)`` of one demonstration's outputs."""
    m = np.asarray(demo.mask)
    h = np.asarray(demo.label.h) & m
    a = float(auc(out.p_help, h, m))
    r = np.asarray(rmse(out.action, demo.label.a, h), float)
    return a, r


def _pooled(outs, demos) -> tuple[float, np.ndarray]:
    """Scores over several demonstrations' outputs pooled into one sample."""
    p = np.concatenate([np.asarray(o.p_help) for o in outs])
    act = np.concatenate([np.asarray(o.action) for o in outs])
    m = np.concatenate([np.asarray(d.mask) for d in demos])
    h = np.concatenate([np.asarray(d.label.h) for d in demos]) & m
    a = np.concatenate([np.asarray(d.label.a) for d in demos])
    return float(auc(p, h, m)), np.asarray(rmse(act, a, h), float)


def run_permutation(
    cfg: LADConfig, demos: Demonstration, order, dtype=jnp.float32, params: LADParams | None = None
) -> dict:
    """One run for one order, demonstration by demonstration through
    :func:`~ladjax.policy.replay` (the reference of :func:`run_protocol`; one host round trip
    per demonstration). ``params``: the traced values (default ``cfg``'s own, in ``dtype``);
    configurations that differ only in them share ``cfg``'s compiled programs.

    Returns a dict with the entries of one ``(c, p)`` of :class:`Runs` (``first`` the model
    after its first demonstration, ``test_outputs`` the test phase's
    :class:`~ladjax.policy.PolicyOutput`).
    """
    state = _fresh(cfg, dtype) if params is None else init(cfg, params)
    first_state = None
    aucs, rmses, outs, train_demos = [], [], [], []
    for k, i in enumerate(order[:-1]):
        d = demos[int(i)]
        state, out = replay(cfg, state, d, learn=True)
        if k == 0:
            first_state = state
        a, r = _score_demo(out, d)
        aucs.append(a)
        rmses.append(r)
        outs.append(out)
        train_demos.append(d)
    test = demos[int(order[-1])]
    _, tout = replay(cfg, state, test, learn=False)
    a, r = _score_demo(tout, test)
    aucs.append(a)
    rmses.append(r)
    auc_train, rmse_train = _pooled(outs, train_demos)
    n_when, n_how = (int(c) for c in count_experts(state))
    return {
        "auc_by_demo": np.asarray(aucs),
        "rmse_by_demo": np.asarray(rmses),
        "auc_train": auc_train,
        "rmse_train": rmse_train,
        "experts_when": n_when,
        "experts_how": n_how,
        "state": state,
        "first": first_state,
        "test_outputs": tout,
    }


# ------------------------------------------------------------------------ the batched program


def _bound(active, axes: tuple[str, ...]):
    """One past the highest active expert slot over every lane of the named ``vmap`` axes
    (experts fill their slots in order): the unbatched ``route_bound`` of
    :func:`ladjax.policy.model.step`."""
    slots = jnp.arange(1, active.shape[-1] + 1, dtype=jnp.int32)
    return jax.lax.pmax(jnp.max(jnp.where(active, slots, 0)), axes)


def _where(pred, new, old):
    return jax.tree_util.tree_map(lambda a, b: jnp.where(pred, a, b), new, old)


def _like(lane, tree):
    """``tree`` batched like ``lane`` (a zero that every ``vmap`` axis batches; ``None``:
    ``tree`` as it is). A scan whose initial carry is batched only in part re-traces its
    body under ``vmap`` until the carry's batching settles; batched from the start, it is
    traced once."""
    if lane is None:
        return tree
    return jax.tree_util.tree_map(lambda x: jnp.where(lane == 0, x, x), tree)


def _train(config: LADConfig, state: LADState, demos: Demonstration, bounded, axes, lane):
    """Learn ``(M, T)`` demonstrations in order (prequential). Returns ``(final, first,
    outputs)``: ``first`` the model after the first demonstration (``(M, T)`` outputs)."""

    def one_step(s, t):
        obs, label, m = t

        def go(s, active):
            bound = (_bound(s.when.active, axes), _bound(s.how.active, axes)) if bounded else None
            opts = StepOptions(route_bound=bound)
            return step(config, s, obs, label, options=opts, active=active)

        # padded steps: a real branch, or traced as selects the step's own gated writes
        return gate_or_keep(m, go, s)

    def one_demo(carry, xs):
        s, first = carry
        d, k = xs
        w0 = window_init(config.tau, config.dim, s.window.buffer.dtype)
        s = s._replace(window=_like(lane, w0))
        s, out = jax.lax.scan(one_step, s, (d.observation, d.label, d.mask))
        # k is the scan's own (unbatched) index: one select of the state per demonstration
        return (s, _where(k == 0, s, first)), out

    n = demos.mask.shape[0]
    state = _like(lane, state)
    (state, first), outs = jax.lax.scan(one_demo, (state, state), (demos, jnp.arange(n)))
    return state, first, outs


def _predict(config: LADConfig, state: LADState, demos: Demonstration, bounded, axes, lane):
    """Test-mode outputs (leading ``(M, T)``, zeros on padded steps) of one model on ``(M,
    T)`` demonstrations, each from an empty window. Nothing but the window changes, so the
    demonstrations run side by side (``vmap``) with the model shared, not copied."""
    bound = (_bound(state.when.active, axes), _bound(state.how.active, axes)) if bounded else None
    opts = StepOptions(route_bound=bound)
    dtype = state.window.buffer.dtype

    def one_demo(d):
        def one_step(w, t):
            obs, m = t
            # a fresh copy of the model's pytree: a Stacked caches its unpacked view on
            # itself, which must not outlive this trace
            s = jax.tree_util.tree_map(lambda a: a, state)._replace(window=w)
            new, out = step(config, s, obs, None, options=opts)
            zeros = jax.tree_util.tree_map(jnp.zeros_like, out)
            return _where(m, new.window, w), _where(m, out, zeros)

        w0 = _like(lane, window_init(config.tau, config.dim, dtype))
        return jax.lax.scan(one_step, w0, (d.observation, d.mask))[1]

    return jax.vmap(one_demo)(demos)


def _one_run(config: LADConfig, axes, bounded, want_held, want_first, params, order, demos):
    """One configuration, one order (``vmap`` over both gives :func:`run_protocol`)."""
    d = jax.tree_util.tree_map(lambda x: jnp.take(x, order, axis=0), demos)

    def part(lo, hi):
        return jax.tree_util.tree_map(lambda x: x[lo:hi], d)

    n = order.shape[0]
    # In the "vmap" layout every leaf ends up batched anyway, and batching the carries from
    # the start spares the scans their re-tracing. In the "map" layout (``bounded``) leaves
    # the configurations share stay unbatched: batched, their slices would become gathers.
    lane = None if bounded else order[0] * 0 + (params.w_h * 0).astype(order.dtype)
    state, first, outs = _train(config, init(config, params), part(0, n - 1), bounded, axes, lane)
    tout = _predict(config, state, part(n - 1, n), bounded, axes, lane)
    outs = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), outs, tout)

    mask = d.mask
    h = d.label.h & mask
    auc_k = jax.vmap(_metrics.auc)(outs.p_help, h, mask)
    rmse_k = jax.vmap(_metrics.rmse)(outs.action, d.label.a, h)
    tr = slice(0, n - 1)
    auc_train = _metrics.auc(outs.p_help[tr].reshape(-1), h[tr].reshape(-1), mask[tr].reshape(-1))
    rmse_train = _metrics.rmse(
        outs.action[tr].reshape(-1, 2), d.label.a[tr].reshape(-1, 2), h[tr].reshape(-1)
    )
    n_when, n_how = count_experts(state)

    def gp(mix):
        return mix.experts.gp if hasattr(mix.experts, "gp") else mix.experts

    result = {
        "auc_by_demo": auc_k,
        "rmse_by_demo": rmse_k,
        "auc_train": auc_train,
        "rmse_train": rmse_train,
        "experts_when": n_when,
        "experts_how": n_how,
        "log_lengthscale_when": gp(state.when).params.kernel.log_lengthscale,
        "log_lengthscale_how": gp(state.how).params.kernel.log_lengthscale,
        "usage_when": state.when.usage,
        "usage_how": state.how.usage,
        "active_when": state.when.active,
        "active_how": state.how.active,
        "test_p_help": tout.p_help[0],
        "test_action": tout.action[0],
        "test_action_var": tout.action_var[0],
    }
    if want_held:
        held = _predict(config, first, part(1, n), bounded, axes, lane)
        result["held_action_var"] = held.action_var
    return result, (first if want_first else None)


@functools.partial(jax.jit, static_argnames=("config", "perm_axis", "want_held", "want_first"))
def _protocol(config, params, orders, demos, perm_axis, want_held, want_first):
    """``(C,)`` params x ``(P, N)`` orders -> results with leading ``(C, P)``."""
    if perm_axis == "vmap":
        # Every predicate is batched here (each order has its own counters and masks), so
        # branches would run for the whole batch anyway: as selects the step has no
        # control flow left (and on a GPU no predicate comes back to the host). Routing
        # reads every expert, without the bound's branch. One vmap over the C x P runs
        # (not one over C of one over P) traces the step's scans once.
        c, p = params.w_h.shape[0], orders.shape[0]
        one = functools.partial(_one_run, config, (), False, want_held, want_first)
        runs = jax.tree_util.tree_map(lambda x: jnp.repeat(x, p, axis=0), params)
        with as_selects():
            res, first = jax.vmap(one, in_axes=(0, 0, None))(runs, jnp.tile(orders, (c, 1)), demos)
        res, first = jax.tree_util.tree_map(lambda x: x.reshape(c, p, *x.shape[1:]), (res, first))
    else:
        one = functools.partial(_one_run, config, ("config",), True, want_held, want_first)
        over_c = jax.vmap(one, in_axes=(0, None, None), axis_name="config")
        res, first = jax.lax.map(lambda o: over_c(params, o, demos), orders)
        # (P, C, ...) -> (C, P, ...) (vmap gives every output the C axis)
        res, first = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, 1), (res, first))
    return res, (first if want_first else None)


def default_perm_axis(n_configs: int, n_devices: int) -> str:
    """``"vmap"`` on an accelerator for at most 128 configurations a device, else ``"map"``."""
    if jax.default_backend() != "cpu" and n_configs <= 128 * n_devices:
        return "vmap"
    return "map"


def run_protocol(
    config: LADConfig,
    params: LADParams,
    demos: Demonstration,
    orders,
    *,
    perm_axis: str = "auto",
    held_out: bool = True,
    keep_first: bool = True,
    devices=None,
) -> Runs:
    """Every run of the protocol for ``C`` configurations and ``P`` orders, in one program.

    Args:
        config: the static config (the single-expert comparison is another call with
            ``config.replace(k_max=1)``).
        params: :class:`~ladjax.policy.LADParams` with a leading ``C`` axis
            (:func:`ladjax.policy.grid`, or ``stack_params``).
        demos: ``(N, T)`` demonstrations (padded, with a mask).
        orders: ``(P, N)`` ints, each row a permutation of ``range(N)``; the last entry of a
            row is that run's test demonstration.
        perm_axis: ``"vmap"``, ``"map"`` or ``"auto"`` (see the module docstring).
        held_out: also predict, with each model after its first demonstration, the
            demonstrations it did not learn (:attr:`Runs.held_action_var`).
        keep_first: also return the models after their first demonstration.
        devices: devices to shard the configuration axis over (default all).

    Returns:
        :class:`Runs`. One compile per (config, ``C`` rounded up to the device count, ``P``,
        ``N``, ``T``, the flags).
    """
    if perm_axis not in PERM_AXES:
        raise ValueError(f"perm_axis: expected one of {PERM_AXES}, got {perm_axis!r}")
    orders = np.asarray(orders)
    n = demos.batch_shape[0] if demos.batch_shape else 0
    if orders.ndim != 2 or orders.shape[1] != n or n < 2:
        raise ValueError(
            f"orders: expected (P, N) permutations of the N = {n} >= 2 demonstrations, "
            f"got shape {orders.shape}"
        )
    if any(sorted(row) != list(range(n)) for row in orders.tolist()):
        raise ValueError(f"orders: every row must be a permutation of range({n})")
    c = int(np.shape(params.w_h)[0]) if np.ndim(params.w_h) == 1 else -1
    if c < 1:
        raise ValueError(
            f"params: expected a leading configuration axis (C,); w_h has shape "
            f"{np.shape(params.w_h)}"
        )
    devices = list(jax.devices() if devices is None else devices)
    mesh = Mesh(np.asarray(devices), ("config",))
    if perm_axis == "auto":
        perm_axis = default_perm_axis(c, len(devices))
    size = -(-c // len(devices)) * len(devices)
    host = jax.tree_util.tree_map(np.asarray, params)
    if size != c:
        host = jax.tree_util.tree_map(
            lambda x: np.concatenate([x, np.repeat(x[-1:], size - c, 0)]), host
        )
    shard = NamedSharding(mesh, PartitionSpec("config"))
    rep = NamedSharding(mesh, PartitionSpec())
    demos = jax.device_put(dataclasses.replace(demos, metadata=()), rep)
    res, first = _protocol(
        config,
        jax.device_put(host, shard),
        jax.device_put(orders.astype(np.int32), rep),
        demos,
        perm_axis,
        bool(held_out),
        bool(keep_first),
    )
    got = {k: np.asarray(v)[:c] for k, v in res.items()}
    if first is not None and size != c:
        first = jax.tree_util.tree_map(lambda x: x[:c], first)
    return Runs(
        **{k: got[k] for k in Runs._fields if k not in ("held_action_var", "first")},
        held_action_var=got.get("held_action_var"),
        first=first,
    )


def stack_params(configs, dtype=None) -> LADParams:
    """The traced parameters of several :class:`LADConfig` (same static fields) stacked
    along a leading configuration axis, on the host."""
    experts: dict = {}
    rows = [c.host_params(dtype, experts) for c in configs]
    return jax.tree_util.tree_map(lambda *leaves: np.stack(leaves), *rows)


def pick(tree, c: int, p: int):
    """Run ``(c, p)`` of a tree with leading ``(C, P)`` axes (a model of :attr:`Runs.first`)."""
    return jax.tree_util.tree_map(lambda x: x[c, p], tree)
