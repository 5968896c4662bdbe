"""What a paired-haptic rig observes without the demonstrator's button (paper §6, §7).

The paper's first open question is learning *when* to help without the assistant pressing a
button. On the rig (:mod:`ladjax.io.haptics`) the button switches the paired controllers
between *standard* mode (the user's Falcon centred, the assistant's Falcon following the
user's grip) and *assistance* mode (the assistant's Falcon centred, the user's following the
assistant's). This module turns a simulated drive into the three signals such a rig records
whatever the mode, so that ``h`` can be held out and estimated
(:mod:`ladjax.policy.latent`):

* the assistant's grip read as a command, against the user's command;
* the assistant's Falcon's displacement from its rest (centre) position;
* the coupling force: the Table 2 standard-mode spring between the two grips,
  ``|Kp_D^S (c_U - c_D)|`` [N] (a fixed spring, so that it does not depend on the mode,
  which is what is being estimated).

The model is quasi-static at the 10 Hz control rate, with the Table 2 gains:

* grips map to commands by the rig's :class:`~ladjax.io.haptics.CommandMap` scale (full
  speed at 0.05 m of travel: 0.7 m/s on ``x``, 0.5 rad/s on ``y``);
* the user's hand holds its grip where its command ``u`` puts it (``u`` after the
  impairment: it is the user's own command the hand expresses);
* standard mode: the assistant's unit follows the user's grip through its PD loop, which
  lags as a first-order system with ``follow_time`` (0.1 s: the PD loop with the hand's
  damping on the unit), and the assistant's resting hand pushes it by a random force of
  ``rest_force`` [N] per axis (a light touch; with Kp 30 and 10 N/m a 0.1 N force moves
  the grip 3-10 mm, a few percent of full speed);
* assistance mode: the assistant's hand holds its grip at the command it gives (``a``);
  the user's unit follows it with ``Kp_U^A`` against the user's hand, modelled as a spring
  of ``hand_stiffness`` [N/m] to the user's own grip, so the user's grip sits between the
  two (``c_U = (Kp c_D + k g_U) / (Kp + k)``).

Every parameter is physical and stated; none is fitted to a result. The observables are what
the estimator may read; ``h`` and the mode never enter them except through the physics.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

GRIP_TRAVEL = 0.05
"""Grip travel for full speed [m] (the rig's ``CommandMap``)."""
FULL_SCALE = (0.7, 0.5)
"""Command at full travel: ``(v [m/s], omega [rad/s])``."""
KP_DEMONSTRATOR_STANDARD = (30.0, 10.0)
"""Table 2 ``Kp`` of the assistant's unit in standard mode, grip ``(x, y)`` [N/m]."""
KP_USER_ASSISTANCE = (50.0, 50.0)
"""Table 2 ``Kp`` of the user's unit in assistance mode, grip ``(x, y)`` [N/m]."""


class RigConfig(NamedTuple):
    """The observation model's physical parameters (see the module docstring).

    Attributes:
        follow_time: time constant of the following unit's tracking [s].
        rest_force: standard deviation of the resting hand's force per axis [N].
        hand_stiffness: the user's hand stiffness against the coupling in assistance [N/m].
        dt: control period [s].
    """

    follow_time: float = 0.1
    rest_force: float = 0.1
    hand_stiffness: float = 100.0
    dt: float = 0.1


class RigObservables(NamedTuple):
    """The button-free observables of one or more drives (leaves ``(..., T[, 2])``).

    Attributes:
        assistant_command: ``(..., T, 2)`` the assistant's grip read as a command
            ``(a_x [m/s], a_theta [rad/s])``.
        user_command: ``(..., T, 2)`` the user's grip read as a command (same units).
        displacement: ``(..., T)`` the assistant's grip distance from its centre [m].
        coupling_force: ``(..., T)`` ``|Kp_D^S (c_U - c_D)|`` [N].
    """

    assistant_command: Float[Array, "... T 2"]
    user_command: Float[Array, "... T 2"]
    displacement: Float[Array, "... T"]
    coupling_force: Float[Array, "... T"]


def _grip(command):
    return command / jnp.asarray(FULL_SCALE, command.dtype) * GRIP_TRAVEL


def _command(grip):
    return grip / GRIP_TRAVEL * jnp.asarray(FULL_SCALE, grip.dtype)


def rig_observables(
    key: Array,
    user: Float[Array, "... T 2"],
    action: Float[Array, "... T 2"],
    h: Bool[Array, "... T"],
    config: RigConfig | None = None,
) -> RigObservables:
    """Simulate the rig's button-free observables of drives with known takeovers.

    Args:
        key: PRNG key of the resting hand's force.
        user: ``(..., T, 2)`` the user's command (after the impairment) [m/s, rad/s].
        action: ``(..., T, 2)`` the assistant's command where ``h`` (ignored elsewhere).
        h: ``(..., T)`` the takeover flag (the button) that sets the controllers' mode.
        config: the physical parameters (default :class:`RigConfig`).
    """
    config = RigConfig() if config is None else config
    user = jnp.asarray(user, jnp.float32)
    action = jnp.asarray(action, jnp.float32)
    h = jnp.asarray(h, bool)
    if user.shape[-1:] != (2,) or action.shape != user.shape or h.shape != user.shape[:-1]:
        raise ValueError(
            "user, action, h: expected (..., T, 2), (..., T, 2) and (..., T), got "
            f"{user.shape}, {action.shape} and {h.shape}"
        )
    g_user = _grip(user)
    g_act = _grip(action)
    kp_d = jnp.asarray(KP_DEMONSTRATOR_STANDARD, jnp.float32)
    kp_u = jnp.asarray(KP_USER_ASSISTANCE, jnp.float32)
    k_hand = jnp.float32(config.hand_stiffness)
    push = config.rest_force * jax.random.normal(key, user.shape, jnp.float32) / kp_d
    alpha = jnp.float32(1.0 - jnp.exp(-config.dt / config.follow_time))

    # time on the leading axis for the scan
    t_first = lambda x: jnp.moveaxis(x, -2 if x.ndim == user.ndim else -1, 0)
    gu, ga, hh, pu = t_first(g_user), t_first(g_act), t_first(h), t_first(push)

    def body(c_d_prev, inputs):
        g_u, g_a, on, p = inputs
        follow = c_d_prev + alpha * (g_u - c_d_prev)  # standard: the unit tracks the user
        c_d = jnp.where(on[..., None], g_a, follow + p)
        c_u = jnp.where(on[..., None], (kp_u * c_d + k_hand * g_u) / (kp_u + k_hand), g_u)
        return jnp.where(on[..., None], c_d, follow), (c_d, c_u)

    _, (c_d, c_u) = jax.lax.scan(body, gu[0], (gu, ga, hh, pu))
    back = lambda x: jnp.moveaxis(x, 0, -2)
    c_d, c_u = back(c_d), back(c_u)
    return RigObservables(
        assistant_command=_command(c_d),
        user_command=_command(c_u),
        displacement=jnp.linalg.norm(c_d, axis=-1),
        coupling_force=jnp.linalg.norm(kp_d * (c_u - c_d), axis=-1),
    )
