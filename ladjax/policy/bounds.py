"""Physical bounds on what the LAD model learns from (:class:`~ladjax.policy.LADConfig`'s
``max_speed``, ``max_turn_rate`` and ``max_range``).

A reading that is finite but impossible (a velocity of 1e10 m/s from a corrupted frame or a
unit mix-up) would still overflow the GPs' algebra in float32 and poison the model; the
step holds such an observation as it holds a non-finite one, and skips such an action.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ladjax.data.types import N_LASER
from ladjax.policy.config import LADConfig


def feature_bounds(config: LADConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)``, each ``(d,)``, of the feature vector ``u_t`` (the order of
    :func:`ladjax.data.types.features`): velocities within ``+-max_speed`` [m/s] and
    ``+-max_turn_rate`` [rad/s], laser ranges in ``[0, max_range]`` [m]."""
    pair = [config.max_speed, config.max_turn_rate]
    n_pairs = 3 if config.with_assistant else 2
    high = np.array(pair * n_pairs + [config.max_range] * N_LASER, float)
    low = np.concatenate([-high[: 2 * n_pairs], np.zeros(N_LASER)])
    return low, high


def action_bound(config: LADConfig) -> np.ndarray:
    """``(2,)`` largest ``|a|`` of a demonstrated action ``(a_x [m/s], a_theta [rad/s])``."""
    return np.array([config.max_speed, config.max_turn_rate], float)


def features_in_bounds(config: LADConfig, u: Float[Array, "... d"]) -> Bool[Array, ...]:
    """Whether each feature vector is finite and within :func:`feature_bounds`."""
    low, high = feature_bounds(config)
    u = jnp.asarray(u)
    return jnp.all((u >= low.astype(u.dtype)) & (u <= high.astype(u.dtype)), axis=-1)


def action_in_bounds(config: LADConfig, a: Float[Array, "... 2"]) -> Bool[Array, ...]:
    """Whether each action is finite and within :func:`action_bound`."""
    a = jnp.asarray(a)
    return jnp.all(jnp.abs(a) <= action_bound(config).astype(a.dtype), axis=-1)
