"""Rollouts: ``lax.scan`` over control steps, ``vmap`` over episodes, demonstrations out.

:func:`rollout` runs one episode, :func:`batched_rollout` runs ``B`` episodes at once (one
compile per ``(env, B, n_steps, assist)``: every parameter is traced). :func:`to_demonstration`
turns the records into the padded :class:`~ladjax.data.Demonstration` arrays of
``ladjax.data`` (the mask ends when the episode finishes its laps), and
:func:`save_rollout` / :func:`load_rollout` store them with their metadata.
"""

from __future__ import annotations

import dataclasses
import os
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ladjax._compat import Tracer
from ladjax.data.demonstration import (
    Demonstration,
    demonstration,
    load_demonstrations,
    save_demonstrations,
)
from ladjax.sim.config import CONDITIONS, EpisodeParams
from ladjax.sim.env import AssistFn, SimState, StepRecord, WheelchairEnv


class Rollout(NamedTuple):
    """The result of a rollout.

    Attributes:
        final: the :class:`~ladjax.sim.env.SimState` after the last step (leaves ``(B, ...)``
            for a batch).
        records: :class:`~ladjax.sim.env.StepRecord` with leaves ``(..., T, ...)``.
        assist_state: the assist hook's final state (``None`` without a hook).
    """

    final: SimState
    records: StepRecord
    assist_state: Any


def _run(env: WheelchairEnv, params: EpisodeParams, n_steps: int, assist, assist_state):
    state = env.reset(params)

    def body(carry, _):
        st, ast = carry
        st, ast, rec = env.step(st, assist, ast)
        return (st, ast), rec

    (final, ast), recs = jax.lax.scan(body, (state, assist_state), None, length=n_steps)
    return Rollout(final, recs, ast)


@partial(jax.jit, static_argnames=("env", "n_steps", "assist"))
def _single(env, params, n_steps, assist, assist_state):
    return _run(env, params, n_steps, assist, assist_state)


@partial(jax.jit, static_argnames=("env", "n_steps", "assist"))
def _batched(env, params, n_steps, assist, assist_state):
    return jax.vmap(lambda p, a: _run(env, p, n_steps, assist, a))(params, assist_state)


def _check_steps(n_steps):
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps: must be an int >= 1 (control steps of 0.1 s), got {n_steps!r}")
    return int(n_steps)


def _check_laps(env: WheelchairEnv, params: EpisodeParams) -> None:
    """``n_laps`` must fit the lap record: beyond ``max_laps`` an episode could never end."""
    if isinstance(params.n_laps, Tracer):
        return
    most = int(np.max(np.asarray(params.n_laps)))
    if most > env.config.max_laps:
        raise ValueError(
            f"params.n_laps: at most SimConfig.max_laps = {env.config.max_laps} laps are "
            f"recorded, got {most}; build the environment with a larger max_laps"
        )


def rollout(
    env: WheelchairEnv,
    params: EpisodeParams,
    n_steps: int,
    assist: AssistFn | None = None,
    assist_state: Any = None,
) -> Rollout:
    """Run one episode for ``n_steps`` control steps (jitted; ``params`` unbatched)."""
    n_steps = _check_steps(n_steps)
    if np.ndim(params.v_max) != 0:
        raise ValueError(
            f"params: expected unbatched EpisodeParams (v_max of shape ()), got shape "
            f"{np.shape(params.v_max)}; use batched_rollout for a batch"
        )
    _check_laps(env, params)
    return _single(env, params, n_steps, assist, assist_state)


def batched_rollout(
    env: WheelchairEnv,
    params: EpisodeParams,
    n_steps: int,
    assist: AssistFn | None = None,
    assist_state: Any = None,
    *,
    assist_state_batched: bool = False,
) -> Rollout:
    """Run ``B`` episodes at once: ``vmap`` over the leading axis of ``params``.

    Args:
        env: the environment.
        params: :class:`EpisodeParams` with a leading ``(B,)`` axis on every leaf.
        n_steps: control steps per episode.
        assist: optional policy hook (see :data:`~ladjax.sim.env.AssistFn`).
        assist_state: the hook's initial state; copied to every episode unless
            ``assist_state_batched`` (then its leaves already carry the ``B`` axis).
    """
    n_steps = _check_steps(n_steps)
    if np.ndim(params.v_max) != 1:
        raise ValueError(
            f"params: expected batched EpisodeParams (v_max of shape (B,)), got shape "
            f"{np.shape(params.v_max)}"
        )
    _check_laps(env, params)
    b = int(np.shape(params.v_max)[0])
    if assist_state is not None and not assist_state_batched:
        assist_state = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(x, (b, *jnp.shape(x))), assist_state
        )
    return _batched(env, params, n_steps, assist, assist_state)


def lap_times(final: SimState) -> Float[Array, "... K"]:
    """Lap times [s] ``(..., max_laps)`` of the completed laps (NaN where not completed)."""
    return jnp.diff(final.lap_cross, axis=-1)


def finish_time(final: SimState) -> Float[Array, ...]:
    """Time [s] at which each episode completed its ``n_laps`` (NaN if it did not)."""
    k = final.params.n_laps
    return jnp.take_along_axis(final.lap_cross, k[..., None], axis=-1)[..., 0]


def to_demonstration(
    env: WheelchairEnv,
    result: Rollout,
    condition: str | None = None,
    metadata: dict | None = None,
) -> Demonstration:
    """The rollout's records as padded demonstration arrays (``ladjax.data``).

    The mask is true up to the step at which the episode completed ``params.n_laps`` laps
    (all steps if it did not); padded steps repeat the last real step's values.
    """
    if condition is not None and condition not in CONDITIONS:
        raise ValueError(f"condition: expected one of {CONDITIONS}, got {condition!r}")
    rec = result.records
    t_axis = rec.progress.ndim - 1
    n_steps = rec.progress.shape[-1]
    dt = env.config.control_dt
    time = jnp.arange(n_steps, dtype=jnp.float32) * dt
    finish = finish_time(result.final)
    done_steps = jnp.where(
        jnp.isnan(finish), n_steps, jnp.ceil(finish / dt - 1e-4).astype(jnp.int32)
    )
    n_real = jnp.clip(done_steps, 1, n_steps)
    idx = jnp.minimum(jnp.arange(n_steps), n_real[..., None] - 1)  # (..., T)
    mask = jnp.arange(n_steps) < n_real[..., None]

    def take(x):
        x = jnp.asarray(x)
        ix = idx.reshape(idx.shape + (1,) * (x.ndim - idx.ndim))
        return jnp.take_along_axis(x, ix, axis=t_axis)

    obs = jax.tree_util.tree_map(take, rec.observation)
    lab = jax.tree_util.tree_map(take, rec.label)
    lab = lab._replace(h=lab.h & mask)
    meta = {
        "source": "ladjax.sim",
        "course": env.course.name,
        "n_substeps": env.config.n_substeps,
        "control_dt": dt,
    }
    if condition is not None:
        meta["condition"] = condition
    meta.update(metadata or {})
    return demonstration(
        obs,
        lab,
        time=jnp.broadcast_to(time, mask.shape),
        mask=mask,
        rate_hz=1.0 / dt,
        metadata=meta,
    )


def save_rollout(path: str | os.PathLike, demo: Demonstration) -> None:
    """Save simulated demonstrations (``.npz`` with metadata); see ``ladjax.data``."""
    save_demonstrations(path, demo)


def load_rollout(path: str | os.PathLike) -> Demonstration:
    """Load demonstrations written by :func:`save_rollout` (metadata included)."""
    demo = load_demonstrations(path)
    if demo.meta.get("source") != "ladjax.sim":
        raise ValueError(
            f"{os.fspath(path)}: not a ladjax.sim rollout (source {demo.meta.get('source')!r})"
        )
    return dataclasses.replace(demo)
