"""Scalar float64 kinematics for the 1 kHz device loop.

The JAX functions in :mod:`ladjax.io.falcon.kinematics` are the reference (jittable,
vmappable); dispatching them costs 50-200 microseconds per call on a CPU, too much for two
devices at 1 kHz in Python. This module computes the same maps with plain floats, using the
implicit-function form of the IK Jacobian: arm ``i``'s closure constraint is
``g_i = |d_i|^2 - b^2 = 0`` with ``d_i`` the elbow-to-carriage vector, so
``dtheta_i/dp = -(dg_i/dp) / (dg_i/dtheta_i)``. Tests check both against each other.
"""

from __future__ import annotations

import math

from ladjax.io.falcon.kinematics import DEFAULT_GEOMETRY, FalconGeometry, angle_offset

Vec = tuple[float, float, float]
Mat = tuple[Vec, Vec, Vec]


def _solve(m: Mat, v: Vec) -> Vec | None:
    """Solve ``m x = v`` for 3x3 ``m`` (rows) by cofactors; ``None`` if singular."""
    (a, b, c), (d, e, f), (g, h, i) = m
    co0, co1, co2 = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * co0 + b * co1 + c * co2
    if not math.isfinite(det) or abs(det) < 1e-300:
        return None
    x, y, z = v
    return (
        (x * co0 + y * (c * h - b * i) + z * (b * f - c * e)) / det,
        (x * co1 + y * (a * i - c * g) + z * (c * d - a * f)) / det,
        (x * co2 + y * (b * g - a * h) + z * (a * e - b * d)) / det,
    )


def _transpose(m: Mat) -> Mat:
    return (
        (m[0][0], m[1][0], m[2][0]),
        (m[0][1], m[1][1], m[2][1]),
        (m[0][2], m[1][2], m[2][2]),
    )


class FastKinematics:
    """Float64 scalar kinematics of one geometry (see :mod:`ladjax.io.falcon.kinematics`)."""

    def __init__(self, geometry: FalconGeometry = DEFAULT_GEOMETRY) -> None:
        g = self.geometry = geometry
        phi = [g.azimuth0 + k * 2.0 * math.pi / 3.0 for k in range(3)]
        self._cs = [(math.cos(p), math.sin(p)) for p in phi]
        self._dr = g.effector_radius - g.base_radius
        self._a, self._b, self._cz = g.upper_arm, g.lower_arm, g.centre_z
        self.offset = angle_offset(g)
        self._cpr = g.counts_per_radian
        self._memo_key: Vec | None = None
        self._memo: tuple[Vec, Mat | None] | None = None

    def ik(self, p: Vec) -> Vec | None:
        """Arm angles [rad] for grip position ``p`` [m]; ``None`` if unreachable."""
        out = self.ik_jacobian(p, jacobian=False)
        return None if out is None else out[0]

    def ik_jacobian(self, p: Vec, jacobian: bool = True) -> tuple[Vec, Mat | None] | None:
        """``(theta, dtheta/dp)`` at ``p``; ``None`` outside the reachable set.

        The last result with the Jacobian is memoised: the device loop asks for the same
        point twice in a row (forward kinematics ends where the next force map starts).
        """
        key = (p[0], p[1], p[2])
        if jacobian and key == self._memo_key:
            return self._memo
        out = self._ik_jacobian(key, jacobian)
        if jacobian:
            self._memo_key, self._memo = key, out
        return out

    def _ik_jacobian(self, p: Vec, jacobian: bool) -> tuple[Vec, Mat | None] | None:
        x, y, z = p
        za = z + self._cz
        a, b = self._a, self._b
        th, rows = [], []
        for c, s in self._cs:
            xa = c * x + s * y + self._dr
            ya = -s * x + c * y
            rho2 = xa * xa + za * za
            k = (rho2 + ya * ya + a * a - b * b) / (2.0 * a)
            ratio = k / math.sqrt(rho2)
            if not -1.0 <= ratio <= 1.0:
                return None
            t = math.atan2(za, xa) - math.acos(ratio)
            th.append(t)
            if jacobian:
                ct, st = math.cos(t), math.sin(t)
                dx, dy, dz = xa - a * ct, ya, za - a * st
                den = a * (dx * st - dz * ct)
                if den == 0.0:
                    return None
                rows.append(((dx * c - dy * s) / -den, (dx * s + dy * c) / -den, dz / -den))
        return (th[0], th[1], th[2]), (tuple(rows) if jacobian else None)  # type: ignore[return-value]

    def counts_to_angles(self, counts) -> Vec:
        off, cpr = self.offset, self._cpr
        return (off + counts[0] / cpr, off + counts[1] / cpr, off + counts[2] / cpr)

    def angles_to_counts(self, theta: Vec) -> tuple[int, int, int]:
        off, cpr = self.offset, self._cpr
        return tuple(round((t - off) * cpr) for t in theta)  # type: ignore[return-value]

    def fk(
        self, theta: Vec, p0: Vec = (0.0, 0.0, 0.0), iterations: int = 12, tol: float = 1e-10
    ) -> tuple[Vec, float, bool]:
        """Grip position for arm angles by Newton iterations on the IK.

        Returns:
            ``(position [m], residual [rad], converged)``.
        """
        p = tuple(p0)
        res = math.inf
        for _ in range(iterations):
            out = self.ik_jacobian(p)  # type: ignore[arg-type]
            if out is None:
                # outside the reachable set: pull back towards the centre and retry
                p = (0.5 * p[0], 0.5 * p[1], 0.5 * p[2])
                continue
            th, jac = out
            r = (th[0] - theta[0], th[1] - theta[1], th[2] - theta[2])
            res = max(abs(r[0]), abs(r[1]), abs(r[2]))
            if res < tol:
                return p, res, True  # type: ignore[return-value]
            dp = _solve(jac, r)  # type: ignore[arg-type]
            if dp is None:
                break
            p = (p[0] - dp[0], p[1] - dp[1], p[2] - dp[2])
        th = self.ik(p)  # type: ignore[arg-type]
        if th is not None:
            res = max(abs(th[i] - theta[i]) for i in range(3))
        return p, res, bool(res < max(tol, 1e-8))  # type: ignore[return-value]

    def force_to_commands(self, p: Vec, force: Vec) -> tuple[Vec, float]:
        """Motor commands for grip force ``force`` [N] at ``p`` [m], all three scaled together.

        Returns:
            ``(commands, scale)``; zeros when ``p`` is unreachable or singular.
        """
        out = self.ik_jacobian(p)
        if out is None:
            return (0.0, 0.0, 0.0), 0.0
        tau = _solve(_transpose(out[1]), force)  # type: ignore[arg-type]
        if tau is None:
            return (0.0, 0.0, 0.0), 0.0
        tpc, cmax = self.geometry.torque_per_command, self.geometry.max_command
        cmd = (tau[0] / tpc, tau[1] / tpc, tau[2] / tpc)
        peak = max(abs(cmd[0]), abs(cmd[1]), abs(cmd[2]))
        scale = cmax / peak if peak > cmax else 1.0
        return (cmd[0] * scale, cmd[1] * scale, cmd[2] * scale), scale

    def torque_to_force(self, p: Vec, torque: Vec) -> Vec:
        """Grip force [N] from motor torques [N m] at ``p``: ``F = (dtheta/dp)^T tau``."""
        out = self.ik_jacobian(p)
        if out is None:
            return (0.0, 0.0, 0.0)
        j = out[1]
        return tuple(  # type: ignore[return-value]
            j[0][k] * torque[0] + j[1][k] * torque[1] + j[2][k] * torque[2] for k in range(3)
        )
