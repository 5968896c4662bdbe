"""Falcon kinematics: encoder counts -> arm angles -> grip position, and force -> torques.

The Falcon is a rotary delta robot: three motors on a base, 120 degrees apart, each turning an
upper arm of length ``a``; a parallelogram of length ``b`` joins each elbow to the grip's
carriage. The carriage only translates, so three angles fix its position.

Frames and units. The *delta frame* has its origin at the centre of the base, ``z`` along the
base normal towards the grip, and motor ``i`` at azimuth ``phi_i`` about ``z``. The *grip
frame* is the delta frame shifted to the workspace centre (``centre_z`` along ``z``), so the
centred grip reads ``(0, 0, 0)``. Lengths are metres, angles radians, forces newtons, torques
newton-metres.

Inverse kinematics is closed form (one arm at a time). Forward kinematics solves
``ik(p) = theta`` by Newton iterations with the Jacobian of the inverse kinematics. The force
map is the Jacobian transpose: with ``J = dp/dtheta = (dtheta/dp)^-1``, a grip force ``F``
needs motor torques ``tau = J^T F``, computed as the solution of ``(dtheta/dp)^T tau = F``.

The default geometry and scales are nominal values of the right order for a Falcon, not a
calibration of any unit: pass a :class:`FalconGeometry` measured on yours.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


class FalconGeometry(NamedTuple):
    """Geometry and scales of one Falcon (static configuration; all floats).

    Attributes:
        base_radius: motor axis distance from the base centre ``R`` [m].
        effector_radius: parallelogram attachment distance from the grip centre ``r`` [m].
        upper_arm: motor arm length ``a`` [m].
        lower_arm: parallelogram length ``b`` [m].
        centre_z: the workspace centre's distance from the base along ``z`` [m].
        azimuth0: azimuth of motor 0 about ``z`` [rad]; motors 1, 2 follow at +120, +240 deg.
        counts_per_radian: encoder counts per radian of arm rotation (gearing included).
        angle_at_zero: arm angle [rad] when the encoder reads 0 (``None``: the angle at the
            workspace centre, so a homed, centred grip reads zero counts).
        torque_per_command: motor torque [N m] per unit of motor command.
        max_command: largest motor command magnitude the firmware accepts.
        workspace: half-width of the usable cube around the centre [m].
    """

    base_radius: float = 0.040
    effector_radius: float = 0.020
    upper_arm: float = 0.100
    lower_arm: float = 0.150
    centre_z: float = 0.120
    azimuth0: float = 0.0
    counts_per_radian: float = 2000.0
    angle_at_zero: float | None = None
    torque_per_command: float = 1.5e-4
    max_command: int = 4096
    workspace: float = 0.06


DEFAULT_GEOMETRY = FalconGeometry()


def _azimuths(g: FalconGeometry) -> Float[Array, " 3"]:
    return g.azimuth0 + jnp.array([0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0])


def inverse_kinematics(g: FalconGeometry, p: Float[Array, "... 3"]) -> Float[Array, "... 3"]:
    """Arm angles ``theta`` [rad] ``(..., 3)`` that put the grip at ``p`` (grip frame, [m]).

    Each arm's angle is measured in its own vertical plane from the outward radial direction
    towards ``+z``; the branch is the elbow-out one. Outside the reachable set the result is
    NaN.
    """
    p = jnp.asarray(p)
    if not jnp.issubdtype(p.dtype, jnp.floating):
        p = p.astype(jnp.result_type(float))
    phi = _azimuths(g).astype(p.dtype)  # keep the caller's precision (float32 stays float32)
    c, s = jnp.cos(phi), jnp.sin(phi)
    x, y, z = p[..., 0:1], p[..., 1:2], p[..., 2:3] + g.centre_z
    # the grip point in each arm's frame (rotate by -phi_i), moved to its joint
    xa = c * x + s * y + g.effector_radius - g.base_radius
    ya = -s * x + c * y
    rho2 = xa * xa + z * z
    k = (rho2 + ya * ya + g.upper_arm**2 - g.lower_arm**2) / (2.0 * g.upper_arm)
    return jnp.arctan2(z, xa) - jnp.arccos(k / jnp.sqrt(rho2))


def centre_angle(g: FalconGeometry) -> float:
    """Arm angle [rad] (the same for all three arms) with the grip at the workspace centre."""
    return float(inverse_kinematics(g, jnp.zeros(3))[0])


def angle_offset(g: FalconGeometry) -> float:
    """Arm angle [rad] at zero encoder counts (see :attr:`FalconGeometry.angle_at_zero`)."""
    return centre_angle(g) if g.angle_at_zero is None else float(g.angle_at_zero)


def counts_to_angles(g: FalconGeometry, counts, offset: float | None = None):
    """Encoder counts ``(..., 3)`` -> arm angles [rad] ``(..., 3)``."""
    off = angle_offset(g) if offset is None else offset
    return off + jnp.asarray(counts, jnp.result_type(float)) / g.counts_per_radian


def angles_to_counts(g: FalconGeometry, theta, offset: float | None = None):
    """Arm angles [rad] ``(..., 3)`` -> nearest integer encoder counts ``(..., 3)`` (int32)."""
    off = angle_offset(g) if offset is None else offset
    return jnp.round((jnp.asarray(theta) - off) * g.counts_per_radian).astype(jnp.int32)


def ik_jacobian(g: FalconGeometry, p: Float[Array, " 3"]) -> Float[Array, "3 3"]:
    """``dtheta/dp`` at grip position ``p`` [rad/m] (rows: motors, columns: x, y, z)."""
    return jax.jacfwd(lambda q: inverse_kinematics(g, q))(p)


class FKResult(NamedTuple):
    """Forward kinematics result.

    Attributes:
        position: ``(3,)`` grip position [m] in the grip frame.
        residual: ``()`` max |ik(position) - theta| [rad] after the last iteration.
        converged: ``()`` bool, residual below ``tol`` and finite.
    """

    position: Float[Array, " 3"]
    residual: Float[Array, ""]
    converged: Array


def forward_kinematics(
    g: FalconGeometry,
    theta: Float[Array, " 3"],
    p0: Float[Array, " 3"] | None = None,
    iterations: int = 8,
    tol: float = 1e-5,
) -> FKResult:
    """Grip position [m] for arm angles ``theta`` [rad] by Newton iterations on the IK.

    Args:
        g: geometry.
        theta: ``(3,)`` arm angles [rad].
        p0: ``(3,)`` starting guess [m] (the last position gives 1-2 iteration convergence);
            default the workspace centre.
        iterations: fixed number of Newton steps (a static loop, so it jits once).
        tol: convergence tolerance on the angle residual [rad].
    """
    theta = jnp.asarray(theta)
    p = jnp.zeros(3, theta.dtype) if p0 is None else jnp.asarray(p0, theta.dtype)

    def body(_, q):
        r = inverse_kinematics(g, q) - theta
        dq = jnp.linalg.solve(ik_jacobian(g, q), r)
        # a step from outside the reachable set (NaN) is dropped; the iterate stays put
        dq = jnp.where(jnp.all(jnp.isfinite(dq)), dq, 0.0)
        return q - dq

    p = jax.lax.fori_loop(0, iterations, body, p)
    res = jnp.max(jnp.abs(inverse_kinematics(g, p) - theta))
    return FKResult(p, res, jnp.isfinite(res) & (res < tol))


class TorqueResult(NamedTuple):
    """Force-to-torque result.

    Attributes:
        torque: ``(3,)`` motor torques [N m] after saturation.
        commands: ``(3,)`` motor commands (float, already within ``max_command``).
        scale: ``()`` the common factor (<= 1) applied to all three to stay in range.
    """

    torque: Float[Array, " 3"]
    commands: Float[Array, " 3"]
    scale: Float[Array, ""]


def force_to_torque(
    g: FalconGeometry, p: Float[Array, " 3"], force: Float[Array, " 3"]
) -> TorqueResult:
    """Motor torques for grip force ``force`` [N] at grip position ``p`` [m].

    ``tau = J^T F`` with ``J = dp/dtheta``. When any motor would exceed ``max_command`` all
    three are scaled down by the same factor, which keeps the force's direction (clipping
    each motor separately would bend it).
    """
    jik = ik_jacobian(g, jnp.asarray(p))
    tau = jnp.linalg.solve(jik.T, jnp.asarray(force, jik.dtype))
    tau = jnp.where(jnp.all(jnp.isfinite(tau)), tau, 0.0)
    cmd = tau / g.torque_per_command
    peak = jnp.max(jnp.abs(cmd))
    scale = jnp.where(peak > g.max_command, g.max_command / jnp.maximum(peak, 1e-30), 1.0)
    return TorqueResult(tau * scale, cmd * scale, scale)


def torque_to_force(
    g: FalconGeometry, p: Float[Array, " 3"], torque: Float[Array, " 3"]
) -> Float[Array, " 3"]:
    """Grip force [N] produced by motor torques [N m] at ``p``: ``F = J^-T tau`` (simulator)."""
    return ik_jacobian(g, jnp.asarray(p)).T @ jnp.asarray(torque)


class Kinematics:
    """Jitted kinematics for one geometry (batch and offline use; the 1 kHz device loop uses
    the scalar :class:`~ladjax.io.falcon.fast.FastKinematics`, which computes the same maps)."""

    def __init__(self, geometry: FalconGeometry = DEFAULT_GEOMETRY) -> None:
        self.geometry = g = geometry
        self.offset = angle_offset(g)
        off = self.offset

        @jax.jit
        def _fk(counts, p0):
            theta = counts_to_angles(g, counts, off)
            return forward_kinematics(g, theta, p0)

        @jax.jit
        def _torque(p, force):
            return force_to_torque(g, p, force)

        @jax.jit
        def _ik_counts(p):
            theta = inverse_kinematics(g, p)
            return theta, angles_to_counts(g, theta, off)

        self._fk, self._torque, self._ik_counts = _fk, _torque, _ik_counts

    def position(self, counts, p0=None) -> FKResult:
        """Encoder counts ``(3,)`` -> :class:`FKResult` (optionally warm-started at ``p0``)."""
        p0 = jnp.zeros(3) if p0 is None else p0
        return self._fk(jnp.asarray(counts, jnp.int32), jnp.asarray(p0, jnp.result_type(float)))

    def commands(self, p, force) -> TorqueResult:
        """Grip force [N] at position ``p`` [m] -> saturated :class:`TorqueResult`."""
        dt = jnp.result_type(float)
        return self._torque(jnp.asarray(p, dt), jnp.asarray(force, dt))

    def angles_and_counts(self, p):
        """Grip position [m] -> (arm angles [rad], encoder counts int32) (simulator)."""
        return self._ik_counts(jnp.asarray(p, jnp.result_type(float)))
