"""Blended shared control: ``u = (1 - lambda) u_user + lambda a`` instead of a switch.

The paper's policy (§4.3) hands the chair to the model when ``p(h = 1 | x) > W_h`` and back
to the user otherwise: ``lambda`` is 0 or 1. The paper leaves policies that use the action's
variance to future work; blending by confidence (as in shared-control arbitration, where the
assistance weight grows with how sure the assistant is) makes the hand-over gradual, so the
user keeps part of the command where the model is unsure, and the executed command has no
step at the switch.

Mappings from the model's prediction to ``lambda`` (all in ``[0, 1]``, all zero where the
model cannot assist: no expert in a mixture, a held input, or a non-finite action):

* ``"switch"``: ``lambda = [p > W_h]`` (and ``V[f] < gate * sigma_f^2`` when the config has a
  confidence gate): today's policy, written as a weight. Its command equals
  :func:`ladjax.policy.step`'s.
* ``"probability"``: ``lambda = clip((p - W_h) / (1 - W_h), 0, 1)``: zero up to the switch's
  threshold (far from all data ``p = 0.5``, so an unexplored state is never blended into),
  then linear in ``p`` up to full assistance at ``p = 1``.
* ``"confidence"``: the probability ramp times the How-to-Help confidence
  ``c = clip(1 - V[f] / sigma_f^2, 0, 1)``: ``V[f] / sigma_f^2`` is 1 far from the
  demonstrated actions and falls towards 0 where they are dense, so the model takes over only
  as far as it both expects to be needed and knows what to command. The config's gate, if
  any, is not applied on top (the variance already weights the command).

``lambda = 0`` passes the user's command through bit for bit (not ``1 * u + 0 * a``, which
would turn a non-finite ``a`` into NaN); ``lambda = 1`` gives the model's action bit for bit.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ladjax.data.types import Observation
from ladjax.policy.config import LADConfig
from ladjax.policy.model import LADState, PolicyOutput, step

MAPPINGS = ("switch", "probability", "confidence")
"""The ``lambda`` mappings :func:`blend_weight` knows (see the module docstring)."""


def check_mapping(mapping: str) -> str:
    """``mapping`` if it is one of :data:`MAPPINGS`; else a ``ValueError`` naming them."""
    if mapping not in MAPPINGS:
        raise ValueError(f"mapping: expected one of {MAPPINGS}, got {mapping!r}")
    return mapping


def blend_weight(
    mapping: str,
    p_help: Float[Array, ...],
    action_var: Float[Array, ...],
    amplitude: float | Float[Array, ""],
    w_h: float | Float[Array, ""],
    available: Bool[Array, ...] | bool = True,
    max_var: float | None = None,
) -> Float[Array, ...]:
    """The assistance weight ``lambda`` in ``[0, 1]`` (dimensionless).

    Args:
        mapping: one of :data:`MAPPINGS` (static).
        p_help: ``p(h = 1 | x)`` from the When-to-Help mixture.
        action_var: the How-to-Help latent variance ``V[f]`` [(m/s)^2, (rad/s)^2].
        amplitude: the How-to-Help prior variance ``sigma_f^2`` (same units), so that
            ``V[f] / sigma_f^2`` is 1 far from the data.
        w_h: the switch's threshold ``W_h`` in ``[0, 1)``.
        available: where the model can assist at all (experts exist, finite input and
            action); ``lambda`` is 0 elsewhere.
        max_var: the ``"switch"`` mapping's confidence gate as a fraction of ``sigma_f^2``
            (``None``: no gate); ignored by the other mappings.
    """
    check_mapping(mapping)
    p = jnp.asarray(p_help)
    var = jnp.asarray(action_var, p.dtype)
    w_h = jnp.asarray(w_h, p.dtype)
    ok = jnp.asarray(available, bool) & jnp.isfinite(p)
    if mapping == "switch":
        on = p > w_h
        if max_var is not None:
            on = on & (var < max_var * amplitude)
        lam = on.astype(p.dtype)
    else:
        lam = jnp.clip((p - w_h) / (1.0 - w_h), 0.0, 1.0)
        if mapping == "confidence":
            rel = var / jnp.asarray(amplitude, p.dtype)
            conf = jnp.clip(1.0 - rel, 0.0, 1.0)
            lam = lam * jnp.where(jnp.isfinite(conf), conf, 0.0)
    return jnp.where(ok, lam, jnp.zeros_like(lam))


def blend(
    user: Float[Array, "... 2"], action: Float[Array, "... 2"], lam: Float[Array, ...]
) -> Float[Array, "... 2"]:
    """``(1 - lambda) user + lambda action``; the user's command exactly where
    ``lambda = 0`` or the action is not finite, the action exactly where ``lambda = 1``.

    Args:
        user: ``(..., 2)`` the user's command ``(u_x [m/s], u_theta [rad/s])``.
        action: ``(..., 2)`` the model's assistive command, same units.
        lam: ``(...)`` weights in ``[0, 1]``.
    """
    user = jnp.asarray(user)
    action = jnp.asarray(action, user.dtype)
    lam = jnp.asarray(lam, user.dtype)[..., None]
    mixed = (1.0 - lam) * user + lam * action
    mixed = jnp.where(lam == 1.0, action, mixed)
    finite = jnp.all(jnp.isfinite(action), axis=-1, keepdims=True)
    return jnp.where((lam == 0.0) | ~finite, user, mixed)


class BlendOutput(NamedTuple):
    """One blended step.

    Attributes:
        lam: ``()`` the assistance weight in ``[0, 1]``.
        command: ``(2,)`` the blended command for the actuators [m/s, rad/s] (zero velocity if
            it is not finite, as in :func:`ladjax.policy.step`).
        policy: the :class:`~ladjax.policy.PolicyOutput` of the underlying step.
    """

    lam: Float[Array, ""]
    command: Float[Array, " 2"]
    policy: PolicyOutput


def blended_step(
    config: LADConfig, mapping: str, state: LADState, obs: Observation
) -> tuple[LADState, BlendOutput]:
    """Predict with the LAD model (no learning) and blend its action into the user's command.

    The model's availability is what :func:`ladjax.policy.step` requires to assist (both
    mixtures have an expert, the input was finite) without its threshold and gate, which the
    mapping replaces.
    """
    state, out = step(config, state, obs)
    user = jnp.asarray(obs.user.command, state.w_h.dtype)
    available = (out.n_experts_when > 0) & (out.n_experts_how > 0) & out.valid
    available = available & jnp.all(jnp.isfinite(out.action))
    lam = blend_weight(
        mapping,
        out.p_help,
        out.action_var,
        config.how.amplitude,
        state.w_h,
        available,
        config.assist_max_var,
    )
    command = blend(user, out.action, lam)
    command = jnp.where(jnp.all(jnp.isfinite(command)), command, 0.0)
    return state, BlendOutput(lam=lam, command=command, policy=out)


def blend_hook(config: LADConfig, mapping: str):
    """:func:`blended_step` as the simulator's assist hook
    (``hook(state, obs) -> (state, lambda > 0, command)``, see ``ladjax.sim.AssistFn``)."""
    check_mapping(mapping)

    def hook(state, obs):
        state, out = blended_step(config, mapping, state, obs)
        return state, out.lam > 0, out.command

    return hook
