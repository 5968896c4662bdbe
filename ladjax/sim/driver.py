"""The autonomous driver ("RD"), the impairment, the safety layer, zones and collisions.

All functions are pure JAX on one episode (``jax.vmap`` them for a batch) and take the
:class:`~ladjax.sim.env.WheelchairEnv` (a :class:`Scene`) only for its constants.

Driver. It localises on the sampled centreline (nearest sample in a short window around
the last one), pursues the point ``lookahead`` metres further along it, turns at
``heading_gain`` times the heading error (at most ``omega_max``) and drives at the speed the
path allows: at most ``v_max``, at most ``omega_max / |curvature|`` in turns with a planned
deceleration ``plan_decel`` before them, reduced linearly to zero as the heading error grows
to ``heading_stop`` (so it turns in place when far off its heading, as it does in hard turns
when the impairment slows its turning), and it slows for walls ahead
(``wall_gain * (clear - wall_margin)``). It always takes the hard right turns because it
follows the course.

Impairment: right-turn commands (``u_theta < 0``) are limited to ``-clamp``; left turns and
the linear command pass unchanged.

Safety layer (a limited dynamic window): the forward speed actually executed is capped at
``safety_gain * (clear - safety_margin)``, where ``clear`` is the free distance ahead of the
laser inside the chair's swept width; turning is never limited.
"""

from __future__ import annotations

from typing import Protocol

import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ladjax.data.types import N_LASER
from ladjax.sim import wheelchair
from ladjax.sim.config import EpisodeParams, SimConfig
from ladjax.sim.course import Course


class Scene(Protocol):
    """What the driver reads of an environment (a :class:`~ladjax.sim.env.WheelchairEnv`):
    its static ``config`` and its ``course``. A protocol, so that this module does not import
    the environment that calls it."""

    config: SimConfig
    course: Course


RIGHT_TURN_NOTICE = 0.05
"""The demonstrator notices a right turn once ``u_theta < -RIGHT_TURN_NOTICE`` [rad/s]."""

__all__ = [
    "N_LASER",
    "RIGHT_TURN_NOTICE",
    "Scene",
    "clear_ahead",
    "driver_command",
    "footprint_hits",
    "impair",
    "localise",
    "safety",
    "zones",
]


def _wrap(a):
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def localise(
    env: Scene, points: Float[Array, "N 2"], xy: Float[Array, 2], index: Int[Array, ""]
) -> Int[Array, ""]:
    """Nearest centreline sample to ``xy`` within ``[index - back, index + ahead]``."""
    cfg = env.config
    n = points.shape[0]
    win = (index + jnp.arange(-cfg.search_back, cfg.search_ahead + 1)) % n
    d2 = jnp.sum((points[win] - xy) ** 2, axis=-1)
    return win[jnp.argmin(d2)].astype(jnp.int32)


def clear_ahead(laser: Float[Array, 15], half_width: float) -> Float[Array, ""]:
    """Free distance ahead of the laser [m] inside a swept band of ``half_width`` [m]."""
    ang = jnp.deg2rad(jnp.asarray(wheelchair.laser_angles_deg(), laser.dtype))
    fwd = laser * jnp.cos(ang)
    lat = jnp.abs(laser * jnp.sin(ang))
    blocked = (lat <= half_width) & (fwd > 0)
    return jnp.min(jnp.where(blocked, fwd, wheelchair.LASER_MAX_RANGE))


def driver_command(
    env: Scene,
    index: Int[Array, ""],
    pose: Float[Array, 3],
    velocity: Float[Array, 2],
    laser: Float[Array, 15],
    params: EpisodeParams,
) -> Float[Array, 2]:
    """The driver's desired ``(u_x [m/s], u_theta [rad/s])`` before any impairment."""
    del velocity  # the driver plans on the path, not on its measured velocity
    cfg, line = env.config, env.course.line
    n = len(line.s)
    ds = line.ds
    pts = jnp.asarray(line.points, jnp.float32)
    kappa = jnp.abs(jnp.asarray(line.curvature, jnp.float32))
    head = jnp.asarray(line.heading, jnp.float32)
    la = max(round(cfg.lookahead / ds), 0)
    # desired heading: the path's heading a little ahead, corrected for the lateral offset
    here = pts[index]
    h0 = head[index]
    lateral = -jnp.sin(h0) * (pose[0] - here[0]) + jnp.cos(h0) * (pose[1] - here[1])
    want = head[(index + la) % n] - jnp.arctan(cfg.crosstrack_gain * lateral)
    err = _wrap(want - pose[2])
    omega = jnp.clip(cfg.heading_gain * err, -params.omega_max, params.omega_max)
    # speed the path allows: corner speed omega_max / |kappa|, planned deceleration before it
    horizon = round((0.7**2 / (2 * cfg.plan_decel) + 0.3) / ds) + 1
    ahead = (index + jnp.arange(horizon)) % n
    v_corner = params.omega_max / jnp.maximum(kappa[ahead], 1e-6)
    dist = jnp.arange(horizon, dtype=jnp.float32) * ds
    v_path = jnp.min(jnp.sqrt(v_corner**2 + 2 * cfg.plan_decel * dist))
    v = jnp.minimum(params.v_max, v_path)
    v = v * jnp.clip(1.0 - jnp.abs(err) / cfg.heading_stop, 0.0, 1.0)
    clear = clear_ahead(laser, wheelchair.WIDTH / 2 + 0.05)
    v = jnp.minimum(v, jnp.maximum(cfg.wall_gain * (clear - cfg.wall_margin), 0.0))
    return jnp.stack([v, omega])


def impair(
    command: Float[Array, 2], clamp: Float[Array, ""], impaired: Bool[Array, ""]
) -> Float[Array, 2]:
    """Limit right turns (``u_theta < 0``) to ``-clamp`` [rad/s] when ``impaired``."""
    limited = jnp.stack([command[0], jnp.maximum(command[1], -clamp)])
    return jnp.where(impaired, limited, command)


def safety(env: Scene, command: Float[Array, 2], laser: Float[Array, 15]):
    """Cap the forward speed near walls ahead; never limit turning or reversing."""
    cfg = env.config
    clear = clear_ahead(laser, wheelchair.WIDTH / 2 + 0.02)
    cap = jnp.maximum(cfg.safety_gain * (clear - cfg.safety_margin), 0.0)
    return jnp.stack([jnp.minimum(command[0], cap), command[1]])


def zones(env: Scene, progress: Float[Array, ""]) -> tuple[Bool[Array, " Z"], Int[Array, ""]]:
    """Which turn zones contain arc length ``progress`` (``(Z,)``) and the first one (or -1)."""
    c = env.course
    length = c.line.length
    s = jnp.mod(progress, length)
    d = jnp.mod(s - jnp.asarray(c.zone_s, jnp.float32) + length / 2, length) - length / 2
    inside = (d >= -jnp.asarray(c.zone_before, jnp.float32)) & (
        d <= jnp.asarray(c.zone_after, jnp.float32)
    )
    first = jnp.where(jnp.any(inside), jnp.argmax(inside), -1).astype(jnp.int32)
    return inside, first


def footprint_hits(env: Scene, pose: Float[Array, 3]) -> Bool[Array, ""]:
    """Whether the chair's rectangular footprint overlaps any wall box (separating axes)."""
    w = jnp.asarray(env.course.walls, jnp.float32)  # (n, 5)
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    ax_c = jnp.stack([jnp.stack([c, s]), jnp.stack([-s, c])])  # (2, 2) chair axes
    hc = jnp.array([wheelchair.LENGTH / 2, wheelchair.WIDTH / 2], jnp.float32)
    cw, sw = jnp.cos(w[:, 4]), jnp.sin(w[:, 4])
    ax_w = jnp.stack([jnp.stack([cw, sw], -1), jnp.stack([-sw, cw], -1)], 1)  # (n, 2, 2)
    hw = w[:, 2:4]  # (n, 2)
    axes = jnp.concatenate([jnp.broadcast_to(ax_c, ax_w.shape), ax_w], axis=1)  # (n, 4, 2)
    delta = w[:, None, :2] - pose[None, None, :2]  # (n, 1, 2)
    dist = jnp.abs(jnp.sum(delta * axes, -1))  # (n, 4)
    r_c = jnp.sum(hc * jnp.abs(jnp.einsum("nad,kd->nak", axes, ax_c)), -1)
    r_w = jnp.sum(hw[:, None, :] * jnp.abs(jnp.einsum("nad,nkd->nak", axes, ax_w)), -1)
    overlap = jnp.all(dist < r_c + r_w, axis=1)
    return jnp.any(overlap)
