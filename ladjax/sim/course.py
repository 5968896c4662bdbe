"""Courses: a centreline with named turn zones, walls built from a few large boxes.

A course is described by a :class:`CourseSpec` (the source the shipped MJCF files are
generated from) and, at run time, by a :class:`Course` parsed back from the MJCF model, so
the XML is the single source of truth a user can edit:

* walls: ``box`` geoms of the world body in geom group 0 (the only group the laser sees);
* the centreline: sites ``wp_NN_<label>`` (vertices of a closed polygon, driven in index
  order) whose first user value is the fillet radius [m] at that vertex;
* turn zones: sites ``zone_<label>`` at each turn's apex with user values
  ``(turn angle [deg], extent before the apex [m], extent after the apex [m])``; a negative
  angle is a right turn (REP-103). A right turn sharper than 60 degrees is *hard*;
* the start/finish line: site ``start`` on the first straight, pointing along the course.

The centreline is sampled uniformly in arc length (about 5 cm apart) into fixed-shape arrays
that the driver, the demonstrator and lap timing use inside JAX.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

HARD_TURN_DEG = 60.0
"""A right turn whose desired angle exceeds this (in magnitude) is a hard right turn."""

ZONE_BEFORE_M = 1.0
ZONE_AFTER_M = 1.0
"""Extent of a hard-turn zone along the centreline: 1.0 m before to 1.0 m after the apex.
Soft-right and left zones span their fillet arc (the turn itself)."""

WALL_HEIGHT = 0.6
"""Height of every wall box [m] (the laser plane is at 0.3 m)."""

ZONE_KINDS = ("hard_right", "soft_right", "left")


def zone_kind(angle_deg: float) -> str:
    """Classify a turn by its signed angle [deg]: ``hard_right``, ``soft_right`` or ``left``."""
    if angle_deg <= -HARD_TURN_DEG:
        return "hard_right"
    if angle_deg < 0:
        return "soft_right"
    return "left"


@dataclasses.dataclass(frozen=True)
class CourseSpec:
    """Authoring description of a course (metres, degrees).

    Attributes:
        name: short name, also the model file ``course_<name>.xml``.
        description: one line for the XML comment and ``ladjax simulate --help``.
        vertices: ``(n, 2)`` centreline polygon, closed, in driving order.
        radii: ``(n,)`` fillet radius at each vertex [m].
        labels: ``(n,)`` zone name of each vertex's turn (``R1``, ``S1``, ``L1`` ...).
        walls: boxes ``(cx, cy, half_x, half_y, yaw_deg)`` in the plane [m, deg].
        start_fraction: where the start/finish line sits along the first straight (0..1).
        extent: ``(xmin, ymin, xmax, ymax)`` of the room, for pictures [m].
    """

    name: str
    description: str
    vertices: tuple[tuple[float, float], ...]
    radii: tuple[float, ...]
    labels: tuple[str, ...]
    walls: tuple[tuple[float, float, float, float, float], ...]
    start_fraction: float = 0.5
    extent: tuple[float, float, float, float] = (0.0, 0.0, 6.2, 6.2)

    def __post_init__(self):
        n = len(self.vertices)
        if n < 3:
            raise ValueError(f"vertices: need at least 3 polygon vertices, got {n}")
        if len(self.radii) != n or len(self.labels) != n:
            raise ValueError(
                f"radii, labels: expected one per vertex ({n}), "
                f"got {len(self.radii)} and {len(self.labels)}"
            )
        if len(set(self.labels)) != n:
            raise ValueError(f"labels: must be unique, got {self.labels}")
        if not 0.0 <= self.start_fraction <= 1.0:
            raise ValueError(f"start_fraction: must be in [0, 1], got {self.start_fraction}")


# --------------------------------------------------------------------------- geometry


@dataclasses.dataclass(frozen=True)
class _Piece:
    start: np.ndarray  # (2,) m
    heading: float  # rad
    length: float  # m
    curvature: float  # 1/m, signed (left positive)


def _advance(p: _Piece, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (k, 2) and headings (k,) at distances ``u`` along a piece."""
    h0, k = p.heading, p.curvature
    if abs(k) < 1e-12:
        pos = p.start[None, :] + u[:, None] * np.array([math.cos(h0), math.sin(h0)])[None, :]
        return pos, np.full(u.shape, h0)
    h = h0 + k * u
    pos = np.stack(
        [p.start[0] + (np.sin(h) - math.sin(h0)) / k, p.start[1] - (np.cos(h) - math.cos(h0)) / k],
        -1,
    )
    return pos, h


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


@dataclasses.dataclass(frozen=True)
class Centreline:
    """The sampled centreline of a course (numpy; every array has the static length ``N``).

    Attributes:
        points: ``(N, 2)`` positions [m], ``points[0]`` on the start/finish line.
        heading: ``(N,)`` tangent direction [rad].
        curvature: ``(N,)`` signed curvature [1/m] (left turns positive).
        s: ``(N,)`` arc length from the start/finish line [m]; ``ds = length / N``.
        length: lap length [m].
        turn_s: ``(n,)`` arc length of each vertex's apex (the middle of its fillet) [m].
        turn_angle: ``(n,)`` signed turn angle of each vertex [rad].
    """

    points: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    s: np.ndarray
    length: float
    turn_s: np.ndarray
    turn_angle: np.ndarray

    @property
    def ds(self) -> float:
        return self.length / len(self.s)


def centreline(
    vertices: Sequence[Sequence[float]],
    radii: Sequence[float],
    start_fraction: float = 0.5,
    spacing: float = 0.05,
) -> Centreline:
    """Fillet a closed polygon and sample it uniformly in arc length.

    Args:
        vertices: ``(n, 2)`` polygon [m], closed, in driving order.
        radii: ``(n,)`` fillet radius at each vertex [m] (> 0).
        start_fraction: position of ``s = 0`` along the first straight (0..1).
        spacing: target sample spacing [m].

    Raises:
        ValueError: if a fillet does not fit between its neighbours.
    """
    v = np.asarray(vertices, float)
    r = np.asarray(radii, float)
    n = len(v)
    if v.shape != (n, 2) or r.shape != (n,):
        raise ValueError(
            f"vertices, radii: expected shapes (n, 2) and (n,), got {v.shape}, {r.shape}"
        )
    if np.any(r <= 0):
        raise ValueError(f"radii: must be > 0 [m], got {r}")
    d = np.roll(v, -1, axis=0) - v  # segment i: v[i] -> v[i+1]
    seg_len = np.linalg.norm(d, axis=1)
    if np.any(seg_len < 1e-9):
        raise ValueError("vertices: consecutive vertices must differ")
    u = d / seg_len[:, None]
    head = np.arctan2(u[:, 1], u[:, 0])
    turn = _wrap(head - np.roll(head, 1))  # at vertex i: from segment i-1 to segment i
    tan_len = r * np.tan(np.abs(turn) / 2)
    straight = seg_len - tan_len - np.roll(tan_len, -1)
    if np.any(straight < -1e-9):
        bad = int(np.argmin(straight))
        raise ValueError(
            f"radii: the fillets at vertices {bad} and {(bad + 1) % n} overlap on segment {bad} "
            f"(straight length {straight[bad]:.3f} m); reduce their radii"
        )
    straight = np.maximum(straight, 0.0)

    pieces: list[_Piece] = []
    apex_offset = []  # index into pieces of each vertex's arc (+ half length)
    f = start_fraction
    # first: the rest of straight 0 from the start line
    p0 = v[0] + u[0] * (tan_len[0] + f * straight[0])
    pieces.append(_Piece(p0, float(head[0]), float((1 - f) * straight[0]), 0.0))
    order = [*range(1, n), 0]
    for i in order:
        prev = (i - 1) % n
        arc_start = v[i] - u[prev] * tan_len[i]
        kappa = float(np.sign(turn[i]) / r[i]) if abs(turn[i]) > 1e-12 else 0.0
        arc_len = float(r[i] * abs(turn[i]))
        apex_offset.append((i, len(pieces), arc_len / 2))
        pieces.append(_Piece(arc_start, float(head[prev]), arc_len, kappa))
        if i != 0:
            pieces.append(_Piece(v[i] + u[i] * tan_len[i], float(head[i]), float(straight[i]), 0.0))
    pieces.append(_Piece(v[0] + u[0] * tan_len[0], float(head[0]), float(f * straight[0]), 0.0))

    starts = np.concatenate([[0.0], np.cumsum([p.length for p in pieces])])
    length = float(starts[-1])
    n_samples = max(math.ceil(length / spacing), 8)
    s = np.arange(n_samples) * (length / n_samples)
    points = np.zeros((n_samples, 2))
    heading = np.zeros(n_samples)
    curvature = np.zeros(n_samples)
    which = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(pieces) - 1)
    for k, p in enumerate(pieces):
        sel = which == k
        if not np.any(sel):
            continue
        pos, h = _advance(p, s[sel] - starts[k])
        points[sel], heading[sel], curvature[sel] = pos, h, p.curvature
    turn_s = np.zeros(n)
    for i, k, half in apex_offset:
        turn_s[i] = starts[k] + half
    return Centreline(
        points=points,
        heading=_wrap(heading),
        curvature=curvature,
        s=s,
        length=length,
        turn_s=turn_s,
        turn_angle=turn,
    )


def box_corners(walls: np.ndarray) -> np.ndarray:
    """Corners ``(n, 4, 2)`` of planar boxes ``(cx, cy, hx, hy, yaw[rad])`` ``(n, 5)``."""
    w = np.asarray(walls, float).reshape(-1, 5)
    sx = np.array([1, -1, -1, 1])
    sy = np.array([1, 1, -1, -1])
    c, s = np.cos(w[:, 4]), np.sin(w[:, 4])
    lx = w[:, 2:3] * sx
    ly = w[:, 3:4] * sy
    x = w[:, 0:1] + c[:, None] * lx - s[:, None] * ly
    y = w[:, 1:2] + s[:, None] * lx + c[:, None] * ly
    return np.stack([x, y], -1)


def clearance(points: np.ndarray, walls: np.ndarray) -> np.ndarray:
    """Distance ``(k,)`` [m] from planar points ``(k, 2)`` to the nearest box (0 inside)."""
    p = np.asarray(points, float).reshape(-1, 2)
    w = np.asarray(walls, float).reshape(-1, 5)
    dx = p[:, None, 0] - w[None, :, 0]
    dy = p[:, None, 1] - w[None, :, 1]
    c, s = np.cos(w[:, 4]), np.sin(w[:, 4])
    lx = c * dx + s * dy
    ly = -s * dx + c * dy
    ex = np.maximum(np.abs(lx) - w[:, 2], 0)
    ey = np.maximum(np.abs(ly) - w[:, 3], 0)
    return np.hypot(ex, ey).min(axis=1)


# --------------------------------------------------------------------------- MJCF


def _fmt(*xs: float) -> str:
    return " ".join(f"{x:.6g}" for x in xs)


def course_mjcf(spec: CourseSpec, chair_file: str = "wheelchair.xml") -> str:
    """The MJCF text of a course: walls, floor, centreline and zone sites, the chair included."""
    line = centreline(spec.vertices, spec.radii, spec.start_fraction)
    x0, y0, x1, y1 = spec.extent
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    out = [
        f'<mujoco model="course_{spec.name}">',
        f"  <!-- {spec.description} -->",
        "  <!-- Generated by ladjax.sim.course.write_models(); edit the CourseSpec, not this file.",
        "       Walls: world-body boxes in geom group 0 (the laser's group).",
        "       wp_NN_<label>: centreline vertices in driving order, user = fillet radius [m].",
        "       zone_<label>: turn apex, user = (turn angle [deg], before [m], after [m]).",
        "       start: the start/finish line on the first straight. -->",
        f'  <include file="{chair_file}"/>',
        '  <size nuser_site="3"/>',
        "  <statistic " + f'center="{_fmt(cx, cy, 0.3)}" extent="{_fmt(max(x1 - x0, y1 - y0))}"/>',
        "  <asset>",
        '    <texture name="floor" type="2d" builtin="checker" rgb1=".82 .82 .78" '
        'rgb2=".74 .74 .70" width="256" height="256"/>',
        '    <material name="floor" texture="floor" texrepeat="6 6"/>',
        '    <material name="wall" rgba=".55 .42 .32 1"/>',
        '    <material name="marker" rgba=".1 .6 .2 .8"/>',
        "  </asset>",
        "  <worldbody>",
        '    <light name="top" pos="' + _fmt(cx, cy, 6) + '" dir="0 0 -1" directional="true"/>',
        f'    <geom name="floor" type="plane" group="2" material="floor" '
        f'size="{_fmt((x1 - x0) / 2 + 1, (y1 - y0) / 2 + 1, 0.1)}" pos="{_fmt(cx, cy, 0)}"/>',
    ]
    for i, (wx, wy, hx, hy, yaw) in enumerate(spec.walls):
        out.append(
            f'    <geom name="wall_{i:02d}" type="box" group="0" material="wall" '
            f'size="{_fmt(hx, hy, WALL_HEIGHT / 2)}" pos="{_fmt(wx, wy, WALL_HEIGHT / 2)}" '
            f'euler="0 0 {yaw:.6g}"/>'
        )
    for i, ((vx, vy), r, lab) in enumerate(
        zip(spec.vertices, spec.radii, spec.labels, strict=True)
    ):
        out.append(
            f'    <site name="wp_{i:02d}_{lab}" group="4" size="0.03" pos="{_fmt(vx, vy, 0.01)}" '
            f'rgba="0 0 0 0" user="{_fmt(r, 0, 0)}"/>'
        )
    idx = np.argmin(np.abs(line.s[:, None] - line.turn_s[None, :]), axis=0)
    for i, lab in enumerate(spec.labels):
        ang = math.degrees(line.turn_angle[i])
        px, py = line.points[idx[i]]
        if zone_kind(ang) == "hard_right":
            before, after = ZONE_BEFORE_M, ZONE_AFTER_M
        else:  # soft and left zones span their fillet arc
            before = after = spec.radii[i] * abs(line.turn_angle[i]) / 2
        out.append(
            f'    <site name="zone_{lab}" group="3" type="sphere" size="0.08" '
            f'pos="{_fmt(px, py, 0.02)}" material="marker" '
            f'user="{_fmt(ang, before, after)}"/>'
        )
    sx, sy = line.points[0]
    h = math.degrees(line.heading[0])
    out.append(
        f'    <site name="start" group="3" type="box" size="0.05 0.6 0.01" '
        f'pos="{_fmt(sx, sy, 0.01)}" euler="0 0 {h:.6g}" rgba="1 1 1 .8"/>'
    )
    out += ["  </worldbody>", "</mujoco>", ""]
    return "\n".join(out)


# --------------------------------------------------------------------------- parsed course


@dataclasses.dataclass(frozen=True, eq=False)
class Course:
    """A course as read from its MJCF model (numpy arrays; static under ``jax.jit``).

    Attributes:
        name: model name without the ``course_`` prefix.
        line: the sampled :class:`Centreline`.
        walls: ``(n_walls, 5)`` planar boxes ``(cx, cy, hx, hy, yaw [rad])``.
        wall_geom_ids: ``(n_walls,)`` MuJoCo geom ids of the walls.
        zone_names: ``(Z,)`` e.g. ``("L1", "R1", ...)``, in driving order from the start.
        zone_angle: ``(Z,)`` signed turn angle [deg] (negative: right).
        zone_s: ``(Z,)`` arc length of each apex from the start/finish line [m].
        zone_before, zone_after: ``(Z,)`` zone extents along the centreline [m].
        extent: ``(xmin, ymin, xmax, ymax)`` of the walls [m].
    """

    name: str
    line: Centreline
    walls: np.ndarray
    wall_geom_ids: np.ndarray
    zone_names: tuple[str, ...]
    zone_angle: np.ndarray
    zone_s: np.ndarray
    zone_before: np.ndarray
    zone_after: np.ndarray
    extent: tuple[float, float, float, float]

    @property
    def zone_kinds(self) -> tuple[str, ...]:
        return tuple(zone_kind(a) for a in self.zone_angle)

    @property
    def hard(self) -> np.ndarray:
        """``(Z,)`` bool: hard right turns (angle beyond -60 degrees)."""
        return np.array([k == "hard_right" for k in self.zone_kinds])

    @property
    def n_zones(self) -> int:
        return len(self.zone_names)

    def zone_index(self, name: str) -> int:
        return self.zone_names.index(name)

    @classmethod
    def from_model(cls, model, name: str | None = None) -> Course:
        """Parse walls, centreline and zones from a ``mujoco.MjModel`` (see module doc)."""
        import mujoco

        sites = [model.site(i) for i in range(model.nsite)]
        wps = sorted(
            (s for s in sites if s.name.startswith("wp_")), key=lambda s: int(s.name.split("_")[1])
        )
        if len(wps) < 3:
            raise ValueError(
                f"model: a course needs >= 3 'wp_NN_<label>' centreline sites, found {len(wps)}"
            )
        labels = tuple(s.name.split("_", 2)[2] for s in wps)
        vertices = np.array([model.site_pos[s.id][:2] for s in wps])
        radii = np.array([model.site_user[s.id][0] for s in wps])
        start = [s for s in sites if s.name == "start"]
        if not start:
            raise ValueError("model: a course needs a 'start' site on its first straight")
        sp = model.site_pos[start[0].id][:2]
        # the start fraction along the first straight (after vertex 0's fillet)
        probe = centreline(vertices, radii, 0.0)
        seg = vertices[1] - vertices[0]
        seg_len = float(np.linalg.norm(seg))
        t0 = float(np.dot(probe.points[0] - vertices[0], seg) / seg_len)
        line0 = centreline(vertices, radii, 1.0)
        t1 = float(np.dot(line0.points[0] - vertices[0], seg) / seg_len)
        ts = float(np.dot(sp - vertices[0], seg) / seg_len)
        frac = float(np.clip((ts - t0) / max(t1 - t0, 1e-9), 0.0, 1.0))
        line = centreline(vertices, radii, frac)
        zones = {s.name[5:]: s for s in sites if s.name.startswith("zone_")}
        missing = [lab for lab in labels if lab not in zones]
        if missing:
            raise ValueError(f"model: no 'zone_<label>' site for vertices {missing}")
        order = np.argsort(line.turn_s)
        zone_names = tuple(labels[i] for i in order)
        user = np.array([model.site_user[zones[lab].id][:3] for lab in zone_names])
        walls, ids = [], []
        for g in range(model.ngeom):
            if (
                model.geom_bodyid[g] == 0
                and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
                and model.geom_group[g] == 0
            ):
                q = model.geom_quat[g]
                yaw = math.atan2(2 * (q[0] * q[3] + q[1] * q[2]), 1 - 2 * (q[2] ** 2 + q[3] ** 2))
                p, sz = model.geom_pos[g], model.geom_size[g]
                walls.append((p[0], p[1], sz[0], sz[1], yaw))
                ids.append(g)
        if not walls:
            raise ValueError("model: a course needs wall boxes (world-body box geoms in group 0)")
        walls = np.array(walls)
        corners = box_corners(walls).reshape(-1, 2)
        extent = (*corners.min(0).tolist(), *corners.max(0).tolist())
        mname = name or str(model.names[: model.names.index(b"\0")].decode())
        return cls(
            name=mname.removeprefix("course_"),
            line=line,
            walls=walls,
            wall_geom_ids=np.array(ids),
            zone_names=zone_names,
            zone_angle=user[:, 0],
            zone_s=line.turn_s[order],
            zone_before=user[:, 1],
            zone_after=user[:, 2],
            extent=tuple(float(e) for e in extent),
        )
