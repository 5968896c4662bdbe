"""Stand-in policies with the LAD ``step`` protocol, until the LAD model lands.

``step(state, obs, label_or_None) -> (state, output)`` with ``output.command`` ``(2,)`` and
``output.assist``. These are for exercising the runner, the recorder and replay - they learn
nothing useful. Replace them with the LAD model's step when it exists.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ladjax.data.types import Label, Observation, feature_dim, features


class StandInOutput(NamedTuple):
    """Output of a stand-in step.

    Attributes:
        command: ``(2,)`` the chair command [m/s, rad/s].
        assist: ``()`` bool, whether the policy takes over.
        p_help: ``()`` the policy's help probability (running fraction for the mean policy).
    """

    command: jax.Array
    assist: jax.Array
    p_help: jax.Array


class MeanState(NamedTuple):
    """Running means: samples seen, mean features, labelled count, help count, mean action."""

    n: jax.Array
    mean_x: jax.Array
    n_labelled: jax.Array
    n_help: jax.Array
    mean_a: jax.Array


def running_mean_init(dtype=jnp.float32) -> MeanState:
    d = feature_dim()
    z = jnp.zeros((), dtype)
    return MeanState(z, jnp.zeros(d, dtype), z, z, jnp.zeros(2, dtype))


@jax.jit
def running_mean_step(
    state: MeanState, obs: Observation, label: Label | None = None
) -> tuple[MeanState, StandInOutput]:
    """Keep running means of the features and of the demonstrated action (when ``h``); pass
    the user's command through. ``assist`` is always false, so it is safe on a real chair."""
    x = features(obs)
    n = state.n + 1
    mean_x = state.mean_x + (x - state.mean_x) / n
    if label is None:
        n_lab, n_help, mean_a = state.n_labelled, state.n_help, state.mean_a
    else:
        h = jnp.asarray(label.h, x.dtype)
        n_lab = state.n_labelled + 1
        n_help = state.n_help + h
        w = h / jnp.maximum(n_help, 1)
        mean_a = state.mean_a + w * (label.a - state.mean_a)
    new = MeanState(n, mean_x, n_lab, n_help, mean_a)
    p = n_help / jnp.maximum(n_lab, 1)
    return new, StandInOutput(obs.user.command, jnp.asarray(False), p)


class KernelState(NamedTuple):
    """A window of the last ``tau`` feature vectors and a fixed-size basis with targets."""

    window: jax.Array
    basis: jax.Array
    targets: jax.Array
    slot: jax.Array


def kernel_init(capacity: int = 2500, tau: int = 10, seed: int = 0) -> KernelState:
    """``capacity`` basis windows (like ``K_max x capacity`` experts' BVs) of ``tau`` steps."""
    d = feature_dim()
    key = jax.random.PRNGKey(seed)
    basis = jax.random.normal(key, (capacity, tau * d), jnp.float32)
    return KernelState(
        jnp.zeros((tau, d), jnp.float32),
        basis,
        jnp.zeros((capacity, 2), jnp.float32),
        jnp.zeros((), jnp.int32),
    )


@jax.jit
def kernel_step(
    state: KernelState, obs: Observation, label: Label | None = None
) -> tuple[KernelState, StandInOutput]:
    """A stand-in with the LAD step's cost profile: one window shift, one kernel row against
    every basis window, a normalised kernel-weighted prediction; a labelled help sample
    overwrites one basis slot. Assists when the weighted help evidence is high."""
    x = features(obs)
    window = jnp.concatenate([state.window[1:], x[None]], axis=0)
    s = window.reshape(-1)
    d2 = jnp.sum((state.basis - s) ** 2, axis=-1)
    k = jnp.exp(-0.5 * d2 / s.size)
    w = k / (jnp.sum(k) + 1e-6)
    pred = w @ state.targets
    p = jnp.clip(jnp.sum(k) / (1.0 + jnp.sum(k)), 0.0, 1.0)
    basis, targets, slot = state.basis, state.targets, state.slot
    if label is not None:
        h = jnp.asarray(label.h, bool)
        basis = jnp.where(h, basis.at[slot].set(s), basis)
        targets = jnp.where(h, targets.at[slot].set(label.a), targets)
        slot = jnp.where(h, (slot + 1) % basis.shape[0], slot)
    assist = p > 0.99
    cmd = jnp.where(assist, pred, obs.user.command)
    return KernelState(window, basis, targets, slot), StandInOutput(cmd, assist, p)


POLICIES = {
    "mean": (running_mean_step, running_mean_init),
    "kernel": (kernel_step, kernel_init),
}
