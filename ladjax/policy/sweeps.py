"""Hyper-parameter sweeps: ``vmap`` over configurations, sharded across devices.

A sweep replays the same demonstrations through ``C`` models that differ only in traced
hyper-parameters (:class:`~ladjax.policy.LADParams` with a leading ``C`` axis): prequentially
over the training demonstrations, then in test mode over the test demonstrations, and scores
every configuration inside the same program (only the metrics leave the device).

**Devices.** The configuration axis is sharded over ``devices`` (default: all of
``jax.devices()``; one CPU, one GPU or many) with a 1-D :class:`jax.sharding.Mesh`; ``C`` is
padded up to a multiple of the device count. On several hosts, call
``jax.distributed.initialize()`` in every process first: ``jax.devices()`` then lists every
host's devices and the same call shards over all of them (each process must pass the same
arguments). To test sharding on one machine, force host devices before JAX starts:
``XLA_FLAGS=--xla_force_host_platform_device_count=4``.

**Schedules.** The models' counters and window buffer depend only on the (shared)
demonstrations, so they stay unbatched inside the ``vmap``; the experts' SNGD/rebuild
predicate is then a real branch rather than a select that would run every rebuild on every
step.

**Compilation on a GPU.** With XLA's default GPU autotuning the first call of a sweep can
compile for minutes (XLA warns of very slow compiles of loop fusions); set
``XLA_FLAGS=--xla_gpu_autotune_level=0`` before JAX starts to bring it down to seconds.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import itertools
import json
import operator
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ladjax._jit import lazy_jit
from ladjax.data.demonstration import Demonstration
from ladjax.data.jsonable import json_default
from ladjax.policy import metrics
from ladjax.policy.config import LADConfig, LADParams, check_traced
from ladjax.policy.model import (
    LADState,
    PolicyOutput,
    StepOptions,
    count_experts,
    init,
    log_likelihood,
    step,
)
from ladjax.policy.replay import as_batch, scan_demos

# Which parts of a LADState carry the configuration axis (the rest depends only on the data).
STATE_AXES = LADState(
    window=None, when=0, how=0, w_h=0, n_steps=None, n_labelled=None, n_help=None, n_invalid=None
)

METRICS = (
    "auc_train",
    "auc_test",
    "rmse_test",
    "nlpd_test",
    "loglik_test",
    "precision_test",
    "recall_test",
    "experts_when",
    "experts_how",
)


def grid(
    config: LADConfig, *, dtype=None, **axes: Iterable[float]
) -> tuple[LADParams, dict[str, np.ndarray]]:
    """The Cartesian product of value lists as batched :class:`LADParams`.

    Args:
        config: the base config (values not swept come from it).
        dtype: float dtype of the parameters.
        **axes: ``name=[values...]`` with names as in :meth:`LADConfig.replace`
            (``w_h``, ``eps``, ``rho``, ``when_w_gen``, ``how_l_user``, ``when_amplitude`` ...).

    Returns:
        ``(params, values)``: ``params`` with a leading ``C = prod(len(v))`` axis, and
        ``values[name]`` the ``(C,)`` setting of each configuration (the table's columns).
    """
    names = list(axes)
    check_traced(names)
    lists = [np.atleast_1d(np.asarray(axes[n], dtype=float)).tolist() for n in names]
    for n, v in zip(names, lists, strict=True):
        if not v:
            raise ValueError(f"{n}: expected at least one value to sweep")
    combos = list(itertools.product(*lists)) if names else [()]
    # Stacked on the host and put on the device once: a jnp.stack of C device arrays per
    # leaf compiled a C-operand concatenation whose compile time grows with C (at many
    # thousands of configurations it dominated the sweep).
    experts: dict = {}
    rows = [
        config.replace(**dict(zip(names, c, strict=True))).host_params(dtype, experts)
        for c in combos
    ]
    params = jax.device_put(jax.tree_util.tree_map(lambda *leaves: np.stack(leaves), *rows))
    values = {n: np.asarray([c[i] for c in combos]) for i, n in enumerate(names)}
    return params, values


def _batched_init(config: LADConfig, params: LADParams) -> LADState:
    """``C`` untrained models for batched ``params`` (window and counters unbatched).

    ``batched_init`` is this function under a plain ``jax.jit`` (one program per config and
    shape; op by op it would dispatch a few hundred small computations), so it also works
    inside a user's own ``jit``; a sweep traces it into its own program."""
    states = jax.vmap(functools.partial(init, config))(params)
    one = init(config, jax.tree_util.tree_map(lambda x: x[0], params))
    return states._replace(
        window=one.window,
        n_steps=one.n_steps,
        n_labelled=one.n_labelled,
        n_help=one.n_help,
        n_invalid=one.n_invalid,
    )


batched_init = functools.wraps(_batched_init)(jax.jit(_batched_init, static_argnames=("config",)))


def batched_step(config: LADConfig, *, how_outputs: bool = True):
    """``step`` vmapped over configurations sharing one observation stream:
    ``(states, obs, label) -> (states, outputs)`` with states laid out as :data:`STATE_AXES`.
    ``how_outputs`` as in :class:`~ladjax.policy.model.StepOptions`.

    Each mixture routes over the experts that some configuration uses: one past the
    highest active slot over all configurations (the largest expert count, as slots fill in
    order) is passed to ``step`` as its unbatched ``route_bound``. With few experts in use,
    as in a regressor that most configurations fill with two of ten, routing skips the
    bases of the rest."""

    def one(state, obs, label, bound):
        options = StepOptions(how_outputs=how_outputs, route_bound=bound)
        return step(config, state, obs, label, options=options)

    vstep = jax.vmap(one, in_axes=(STATE_AXES, None, None, None), out_axes=(STATE_AXES, 0))

    def extent(active):  # (C, K) -> () int32
        slots = jnp.arange(1, active.shape[-1] + 1, dtype=jnp.int32)
        return jnp.max(jnp.where(active, slots, 0))

    def batched(states, obs, label):
        bound = (extent(states.when.active), extent(states.how.active))
        return vstep(states, obs, label, bound)

    return batched


def _flat(x, n_lead=2):
    """``(N, T, C, ...)`` -> ``(C, N*T, ...)``."""
    x = jnp.moveaxis(x, 2, 0)
    return x.reshape(x.shape[0], -1, *x.shape[n_lead + 1 :])


def _auc(out: PolicyOutput, demo: Demonstration):
    """``(C,)`` When-to-Help AUC of every configuration over ``demo``'s real steps."""
    return jax.vmap(metrics.auc, in_axes=(0, None, None))(
        _flat(out.p_help), demo.label.h.reshape(-1), demo.mask.reshape(-1)
    )


def _score(out: PolicyOutput, demo: Demonstration) -> dict:
    p = _flat(out.p_help)
    mask = demo.mask.reshape(-1)
    h = demo.label.h.reshape(-1)
    a = demo.label.a.reshape(-1, 2)
    help_mask = mask & h
    var = _flat(out.action_var) + _flat(out.action_noise)
    action = _flat(out.action)
    scored = PolicyOutput(
        p_help=p,
        help_score=_flat(out.help_score),
        assist=None,
        action=action,
        action_var=_flat(out.action_var),
        action_noise=_flat(out.action_noise),
        command=None,
        n_experts_when=None,
        n_experts_how=None,
        valid=None,
    )
    ll = jax.vmap(log_likelihood, in_axes=(0, None))(scored, type(demo.label)(h=h, a=a))
    prec, rec = jax.vmap(metrics.precision_recall, in_axes=(0, None, None))(
        _flat(out.assist), h, mask
    )
    return {
        "auc": _auc(out, demo),
        "rmse": jax.vmap(metrics.rmse, in_axes=(0, None, None))(action, a, help_mask),
        "nlpd": jax.vmap(metrics.nlpd, in_axes=(0, 0, None, None))(action, var, a, help_mask),
        "loglik": jnp.sum(jnp.where(mask, ll, 0.0), axis=1) / jnp.maximum(jnp.sum(mask), 1),
        "precision": prec,
        "recall": rec,
    }


def _keep(out: PolicyOutput) -> PolicyOutput:
    """Drop the outputs a sweep does not score (they would only cost memory)."""
    zero = jnp.zeros((), jnp.int32)
    return out._replace(command=zero, n_experts_when=zero, n_experts_how=zero, valid=zero)


@lazy_jit(static_argnames=("config", "keep_states"))
def _sweep(
    config: LADConfig,
    params: LADParams,
    train: Demonstration,
    test: Demonstration,
    keep_states: bool = False,
):
    def scored(vstep):
        def fn(s, obs, label):
            s, out = vstep(s, obs, label)
            return s, _keep(out)

        return fn

    # Training is scored on When-to-Help alone (auc_train), so its steps leave out the
    # How-to-Help prediction and route the regressor only where it learns (h = 1). Routing
    # reads every basis vector of both mixtures on every step, and in a typical
    # demonstration most training steps have h = 0.
    learn = scored(batched_step(config, how_outputs=False))
    states = _batched_init(config, params)
    states, out_train = scan_demos(learn, states, train, True, config.tau, config.dim)
    result = {"auc_train": _auc(out_train, train)}
    if test is not None:
        fn = scored(batched_step(config))
        _, out_test = scan_demos(fn, states, test, False, config.tau, config.dim)
        te = _score(out_test, test)
        result.update({f"{k}_test": v for k, v in te.items()})
    n_when, n_how = count_experts(states)
    result.update(experts_when=n_when, experts_how=n_how)
    return result, (states if keep_states else None)


class SweepResult(NamedTuple):
    """A sweep's table: one row per configuration.

    Attributes:
        values: ``name -> (C,)`` the swept settings.
        metrics: ``name -> (C,)`` or ``(C, 2)`` (per output ``(a_x, a_theta)``): ``auc_train``
            (prequential over the training demonstrations), ``auc_test``, ``rmse_test`` and
            ``nlpd_test`` (How-to-Help over test steps with ``h = 1``), ``loglik_test``
            (mean eq. 1 log-likelihood, nats/step), ``precision_test``/``recall_test`` of the
            assist decision against ``h``, ``experts_when``/``experts_how`` after training.
        states: with ``sweep(..., keep_states=True)``, the ``C`` trained models as one
            :class:`~ladjax.policy.LADState` laid out as :data:`STATE_AXES` (the
            configuration axis leads the experts and ``w_h``; the window and counters are
            shared); ``None`` otherwise. :meth:`state` takes one configuration's model out.
    """

    values: dict[str, np.ndarray]
    metrics: dict[str, np.ndarray]
    states: LADState | None = None

    def state(self, i: int) -> LADState:
        """The trained model of configuration ``i``: an unbatched :class:`LADState` that
        ``model.step``, :func:`~ladjax.policy.replay` and :func:`~ladjax.policy.save_model`
        take (with the sweep's ``config``). Needs ``sweep(..., keep_states=True)``."""
        if self.states is None:
            raise ValueError("state: this sweep kept no states; run it with keep_states=True")
        n = self.n_configs
        if not -n <= i < n:
            raise IndexError(f"state: configuration {i} out of range for {n} configurations")
        return _map_configs(lambda a: a[i], self.states)

    @property
    def n_configs(self) -> int:
        return len(next(iter(self.metrics.values())))

    def rows(self) -> list[dict[str, float | list[float]]]:
        """One dict per configuration (JSON-ready)."""
        out = []
        for i in range(self.n_configs):
            row = {k: float(v[i]) for k, v in self.values.items()}
            for k, v in self.metrics.items():
                x = np.asarray(v[i])
                row[k] = x.tolist() if x.ndim else float(x)
            out.append(row)
        return out

    def table(self, sort_by: str | None = "auc_test", top: int | None = 10) -> str:
        """A plain-text table, best ``top`` rows by ``sort_by`` (descending) first."""
        rows = self.rows()
        if sort_by is not None and sort_by in self.metrics:
            rows.sort(key=lambda r: -np.nan_to_num(np.mean(r[sort_by]), nan=-np.inf))
        rows = rows[:top] if top else rows
        cols = list(self.values) + [k for k in METRICS if k in self.metrics]

        def fmt(v):
            if isinstance(v, list):
                return "/".join(f"{x:.3g}" for x in v)
            return f"{v:.4g}"

        cells = [[fmt(r[c]) for c in cols] for r in rows]
        widths = [max(len(c), *(len(x[i]) for x in cells)) for i, c in enumerate(cols)]
        lines = ["  ".join(c.rjust(w) for c, w in zip(cols, widths, strict=True))]
        lines += ["  ".join(x.rjust(w) for x, w in zip(r, widths, strict=True)) for r in cells]
        return "\n".join(lines)

    def save(self, path: str | os.PathLike, *, overwrite: bool = False) -> None:
        """Write the rows as JSON (``.json``) or CSV (any other suffix; a cell that holds one
        value per mixture is its JSON list, quoted). An existing file is an error unless
        ``overwrite``."""
        path = os.fspath(path)
        mode = "w" if overwrite else "x"
        if not overwrite and os.path.exists(path):
            raise FileExistsError(f"{path}: exists; pass overwrite=True to replace it")
        rows = self.rows()
        if path.endswith(".json"):
            with open(path, mode) as f:
                json.dump(rows, f, indent=1, default=json_default)
            return
        keys = list(rows[0]) if rows else []
        with open(path, mode, newline="") as f:
            writer = csv.writer(f)
            writer.writerow(keys)
            for r in rows:  # a list cell (one value per mixture) as its JSON text
                cells = [json.dumps(r[k]) if isinstance(r[k], list) else r[k] for k in keys]
                writer.writerow(cells)


def _map_configs(fn, states: LADState) -> LADState:
    """``fn`` applied to the leaves of ``states`` that carry the configuration axis
    (:data:`STATE_AXES`); the shared leaves are kept as they are."""
    return LADState(
        *(
            sub if axis is None else jax.tree_util.tree_map(fn, sub)
            for axis, sub in zip(STATE_AXES, states, strict=True)
        )
    )


def _mesh(devices: Sequence[jax.Device] | None) -> Mesh:
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("devices: expected at least one jax.Device")
    return Mesh(np.asarray(devices), ("config",))


def sweep(
    config: LADConfig,
    params: LADParams,
    train: Demonstration,
    test: Demonstration | None = None,
    *,
    values: Mapping[str, np.ndarray] | None = None,
    devices: Sequence[jax.Device] | None = None,
    keep_states: bool = False,
    chunk: int | None = None,
    progress: Callable[[int], object] | None = None,
) -> SweepResult:
    """Replay ``train`` (prequential) then ``test`` (predict only) through ``C`` models.

    Args:
        config: the static config shared by every configuration.
        params: :class:`LADParams` with a leading ``C`` axis (see :func:`grid`).
        train: training demonstrations, ``(T,)`` or ``(N, T)`` (replayed in order).
        test: optional test demonstrations, scored with the trained models.
        values: the swept settings for the table (from :func:`grid`).
        devices: devices to shard the ``C`` axis over (default all).
        keep_states: also return the ``C`` trained models (``SweepResult.states``; pick one
            with ``result.state(i)`` to save or run it). They stay on the devices, sharded
            like the sweep, each the size of one model's state (more with a CPU's routing
            copy), so leave this off for sweeps of many thousands of
            configurations unless they fit.
        chunk: at most this many configurations a call (but at least one a device); a
            larger sweep runs as the fewest successive calls this allows, all of one size
            (rounded up to a multiple of the device count, the last call padded), so that
            they share one compile. The results are those of one call. Use it for sweeps
            whose models do not fit the devices at once, or to run at a
            device's best size (the docs' *Performance* page has measured sizes). With
            ``keep_states`` every call's models stay on the devices, so chunks then save no
            memory. ``None``: every configuration in one call.
        progress: called with the number of configurations finished after each call (for
            example ``tqdm(total=C).update``).

    Returns:
        A :class:`SweepResult` with one row per configuration.
    """
    if not isinstance(params, LADParams):
        raise TypeError(f"params: expected batched ladjax.policy.LADParams, got {type(params)}")
    c = int(np.shape(params.w_h)[0]) if np.ndim(params.w_h) == 1 else -1
    if c < 1:
        raise ValueError(
            f"params: expected a leading configuration axis (C,) on every leaf, e.g. from "
            f"ladjax.policy.grid; w_h has shape {np.shape(params.w_h)}"
        )
    if chunk is not None:
        given = chunk
        try:
            chunk = None if isinstance(chunk, bool | np.bool_) else operator.index(chunk)
        except TypeError:
            chunk = None
        if chunk is None or chunk < 1:
            raise ValueError(f"chunk: expected a positive number of configurations, got {given!r}")
    # the metadata is static and unread: left on, every recording would be its own compile
    train = dataclasses.replace(as_batch(train), metadata=())
    test = None if test is None else dataclasses.replace(as_batch(test), metadata=())
    mesh = _mesh(devices)
    n_dev = mesh.devices.size
    per_call = c
    if chunk is not None and c > chunk:
        calls = -(-c // chunk)  # as few calls as chunk allows, of equal size
        per_call = -(-c // calls)
    size = -(-per_call // n_dev) * n_dev
    return _sweep_in_calls(config, params, train, test, values, mesh, keep_states, size, progress)


def _padded_rows(x: np.ndarray, lo: int, n: int, size: int) -> np.ndarray:
    """Rows ``lo .. lo + n`` of ``x``, padded to ``size`` rows with copies of the last."""
    rows = x[lo : lo + n]
    return rows if n == size else np.concatenate([rows, np.repeat(rows[-1:], size - n, 0)])


def _concat_configs(parts: list[LADState]) -> LADState:
    """States joined along the configuration axis; the shared leaves (window, counters, the
    same in every part) from the first."""
    return LADState(
        *(
            subs[0]
            if axis is None
            else jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *subs)
            for axis, *subs in zip(STATE_AXES, *parts, strict=True)
        )
    )


def _sweep_in_calls(config, params, train, test, values, mesh, keep_states, size, progress):
    """:func:`sweep` as successive calls of ``size`` configurations (a multiple of the
    device count; one call where ``size`` covers them all), the last padded with copies of
    the final configuration."""
    host = jax.tree_util.tree_map(np.asarray, params)  # slicing on the host compiles nothing
    c = int(host.w_h.shape[0])
    shard = NamedSharding(mesh, PartitionSpec("config"))
    rep = NamedSharding(mesh, PartitionSpec())
    train = jax.device_put(train, rep)
    test = None if test is None else jax.device_put(test, rep)
    metric_parts, state_parts, pending = [], [], None

    def collect(out, n):  # waits for that call; the next one is already queued
        metric_parts.append({k: np.asarray(v)[:n] for k, v in out.items()})
        if progress is not None:
            progress(n)

    for lo in range(0, c, size):
        n = min(size, c - lo)
        part = jax.tree_util.tree_map(lambda x, lo=lo, n=n: _padded_rows(x, lo, n, size), host)
        out, states = _sweep(
            config, jax.device_put(part, shard), train, test, keep_states=bool(keep_states)
        )
        if states is not None:
            state_parts.append(states if n == size else _map_configs(lambda a, n=n: a[:n], states))
        if pending is not None:
            collect(*pending)
        pending = (out, n)
    collect(*pending)
    got = {k: np.concatenate([m[k] for m in metric_parts]) for k in metric_parts[0]}
    states = None
    if state_parts:
        states = state_parts[0] if len(state_parts) == 1 else _concat_configs(state_parts)
    return SweepResult(values=dict(values or {}), metrics=got, states=states)
