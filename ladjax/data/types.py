"""Observation and label pytrees shared by the simulator, the I/O layer and the learners.

Units are SI and signs follow REP-103 (x forward, y left, counter-clockwise positive, so
``u_theta < 0`` is a right turn). Inputs are *not* standardised: the paper's length-scales
(Table 1) assume raw m/s, rad/s and metres.

Every type is a :class:`typing.NamedTuple` of arrays, so it is a pytree: it goes through
``jax.jit``, ``jax.vmap`` and ``lax.scan`` unchanged, and a leading batch or time axis on
every leaf is allowed everywhere.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

N_LASER = 15
"""Number of forward laser segments in the environment state (paper §5.3, M = 15)."""

USER_FEATURES = ("v_x", "v_theta", "u_x", "u_theta")
ASSISTANT_FEATURES = ("a_x", "a_theta")
LASER_FEATURES = tuple(f"laser_{i:02d}" for i in range(N_LASER))


class UserState(NamedTuple):
    """The primary user's state ``x_U`` (paper §5.3).

    Attributes:
        velocity: ``(..., 2)`` measured ``(v_x [m/s], v_theta [rad/s])``.
        command: ``(..., 2)`` the user's command ``(u_x [m/s], u_theta [rad/s])`` as the
            chair receives it (after any impairment); a proxy for intent.
    """

    velocity: Float[Array, "... 2"]
    command: Float[Array, "... 2"]


class AssistantState(NamedTuple):
    """The assistant's own state ``x_A`` (optional; dropped in the paper's simulation).

    Attributes:
        command: ``(..., 2)`` the assistant's current command ``(a_x [m/s], a_theta [rad/s])``.
    """

    command: Float[Array, "... 2"]


class EnvironmentState(NamedTuple):
    """The environment state ``x_E``: forward laser ranges.

    Attributes:
        laser: ``(..., 15)`` ranges in metres, right-most segment first. A segment with no
            return reads the sensor's maximum range, never ``inf`` or ``NaN``.
    """

    laser: Float[Array, "... 15"]


class Observation(NamedTuple):
    """One observation ``x_t = (x_U, x_A, x_E)`` at the learner's 10 Hz sample rate.

    ``assistant`` is ``None`` when the assistant's state is not observed (the default, and
    the paper's simulation). A ``None`` leaf is an empty pytree node, so the structure (and
    therefore the compiled code) differs between the two cases; pick one per model.
    """

    user: UserState
    environment: EnvironmentState
    assistant: AssistantState | None = None


class Label(NamedTuple):
    """What the demonstrator did at one step.

    Attributes:
        h: ``(...)`` whether the assistant helped (``True``/``1``: takeover).
        a: ``(..., 2)`` the assistant's action ``(a_x [m/s], a_theta [rad/s])``; meaningful
            only where ``h`` is true.
    """

    h: Bool[Array, ...] | Float[Array, ...]
    a: Float[Array, "... 2"]


def feature_dim(with_assistant: bool = False) -> int:
    """Number of features per time step: 4 user + (2 assistant) + 15 laser = 19 (or 21)."""
    return len(USER_FEATURES) + (len(ASSISTANT_FEATURES) if with_assistant else 0) + N_LASER


def feature_names(with_assistant: bool = False) -> tuple[str, ...]:
    """Names of the entries of :func:`features`, in order."""
    return USER_FEATURES + (ASSISTANT_FEATURES if with_assistant else ()) + LASER_FEATURES


def features(obs: Observation) -> Float[Array, "... d"]:
    """Flatten an observation into the learner's input vector ``u_t``.

    Order: ``(v_x, v_theta, u_x, u_theta[, a_x, a_theta], laser_00..laser_14)``, so
    ``d = 19`` without and ``21`` with the assistant state. Works on any leading axes.
    """
    parts = [obs.user.velocity, obs.user.command]
    if obs.assistant is not None:
        parts.append(obs.assistant.command)
    parts.append(obs.environment.laser)
    return jnp.concatenate(parts, axis=-1)


def group_lengthscales(
    l_user: float, l_assistant: float, l_environment: float, with_assistant: bool = False
) -> Float[Array, " d"]:
    """Expand the paper's grouped length-scales ``l_U, l_A, l_E`` (Table 1) per feature."""
    n_a = len(ASSISTANT_FEATURES) if with_assistant else 0
    return jnp.concatenate(
        [
            jnp.full(len(USER_FEATURES), l_user),
            jnp.full(n_a, l_assistant),
            jnp.full(N_LASER, l_environment),
        ]
    )
