"""The shipped courses (paper Fig. 3a and Fig. 3b) and the generator of ``sim/mjcf``.

Both courses are loops driven counter-clockwise (so most turning is to the left, which the
impairment leaves alone) through corridors about 1.2 m wide between thin walls, in a room
6.2 m across. Hard right turns are sharp corners (fillet radius 0.05 m, so the driver slows
and turns nearly in place at its 0.5 rad/s) at the bottom of a "notch" of the loop; soft
right turns are gentle bends (radius 2-4 m) that the driver takes close to the impairment's
clamp rate, so that under the impairment they look, from the command alone, like the start
of a hard turn (paper §5.3) but cost little time.

Course arithmetic: each radian of right turning done at the 0.15 rad/s clamp
instead of the driver's 0.5 rad/s costs ``1/0.15 - 1/0.5 = 4.67 s``. On Fig. 3a the two
hard turns R1, R2 are 110 degrees each (the notch's sides lean 20 degrees); the driver does
about 100 degrees of each at its full turn rate (the rest while approaching and leaving),
so the impairment costs about ``2 * 1.75 rad * 4.67 s = 16 s``, close to the paper's 17.6 s
(216 degrees). The soft bend S1 (18 degrees at 4 m, 0.17 rad/s at 0.7 m/s) costs almost
nothing. The demonstrator reacts 0.2-0.8 s after the driver starts turning right in a hard
turn's zone, so its lap pays only for those reaction delays. The lap length (19.3 m) and
the fillet radii of the left turns set the baseline lap. The geometry (lap length, notch
depth and slant, radii) was chosen with this arithmetic and checked in simulation; nothing in
the physics, the driver or the demonstrator reads the paper's lap times, and
``tests/test_sim_calibration.py`` checks what comes out.
"""

from __future__ import annotations

import math
from pathlib import Path

from ladjax.sim.course import CourseSpec, course_mjcf
from ladjax.sim.wheelchair import wheelchair_mjcf

_T = 0.05  # half thickness of the thin walls [m]


def _box(x0: float, y0: float, x1: float, y1: float) -> tuple[float, float, float, float, float]:
    """An axis-aligned wall box from its corners [m]."""
    return ((x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2, 0.0)


def _room(w: float, h: float) -> list[tuple[float, float, float, float, float]]:
    return [
        _box(-2 * _T, -2 * _T, w + 2 * _T, 0.0),  # bottom
        _box(-2 * _T, h, w + 2 * _T, h + 2 * _T),  # top
        _box(-2 * _T, 0.0, 0.0, h),  # left
        _box(w, 0.0, w + 2 * _T, h),  # right
    ]


def _wall(
    a: tuple[float, float], b: tuple[float, float]
) -> tuple[float, float, float, float, float]:
    """A thin wall box along the segment ``a -> b`` [m]."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    return (
        (a[0] + b[0]) / 2,
        (a[1] + b[1]) / 2,
        math.hypot(dx, dy) / 2,
        _T,
        math.degrees(math.atan2(dy, dx)),
    )


def _x_at(p: tuple[float, float], q: tuple[float, float], offset: float, y: float) -> float:
    """x where the line ``p -> q`` shifted ``offset`` to its left crosses height ``y``."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    n = math.hypot(dx, dy)
    ox, oy = -dy / n * offset, dx / n * offset
    t = (y - (p[1] + oy)) / dy
    return p[0] + ox + t * dx


def _dovetail(p_in, p_out, q_in, q_out, y_nb: float, h: float, w: float) -> list:
    """Walls of the block hanging into a notch: its two slanted sides (to where they meet, or
    the top wall), its bottom and, where the sides meet below the top wall, a stem up to it.

    ``p_in -> p_out`` is the centreline down the notch's right side, ``q_in -> q_out`` up its
    left side; the block lies on the driver's right of both.
    """
    off = 0.6 + _T
    xr0, xr1 = _x_at(p_in, p_out, -off, y_nb), _x_at(p_in, p_out, -off, h)
    xl0, xl1 = _x_at(q_in, q_out, -off, y_nb), _x_at(q_in, q_out, -off, h)
    mid = w / 2
    walls = [_wall((xl0, y_nb), (xr0, y_nb))]
    if xr1 > mid + _T:  # the sides reach the top wall
        walls += [_wall((xr0, y_nb), (xr1, h)), _wall((xl0, y_nb), (xl1, h))]
        return walls
    y_meet = y_nb + (h - y_nb) * (xr0 - mid) / (xr0 - xr1)
    walls += [
        _wall((xr0, y_nb), (mid, y_meet)),
        _wall((xl0, y_nb), (mid, y_meet)),
        _box(mid - _T, y_meet - _T, mid + _T, h),  # stem
    ]
    return walls


def _notch_x(w: float, c: float, off: float, depth: float, slant_deg: float):
    """x of the dovetail notch's corners: right bottom (R1), right top, left bottom, left top."""
    x_rb = w - c - off - off / math.cos(math.radians(slant_deg))
    x_rt = x_rb - depth * math.tan(math.radians(slant_deg))
    return x_rb, x_rt, w - x_rb, w - x_rt


def fig3a(
    *,
    bottom_width: float = 1.7,
    soft_rise: float = 0.4,
    notch_depth: float = 1.8,
    slant_deg: float = 20.0,
    left_radius: float = 0.9,
    notch_radius: float = 0.6,
    hard_radius: float = 0.05,
    soft_radius: float = 4.0,
) -> CourseSpec:
    """Fig. 3a: start/finish, a soft right bend, two hard right turns R1, R2, six lefts.

    A corridor loop (driven counter-clockwise) around a thin U-shaped island, with a
    dovetail block hanging from the top wall into the "U": the chair goes down the notch's
    right side, turns right twice at its bottom (R1, R2: 90 + ``slant_deg`` degrees each)
    and climbs out on the left side. The bottom straight has one soft right bend.

    Args (metres, degrees): ``bottom_width`` of the bottom corridor, ``soft_rise`` of the
    bottom straight's bend, ``notch_depth`` of the notch sides, ``slant_deg`` of the notch
    sides from vertical, and the fillet radii of the left turns (``notch_radius`` at the top
    of the notch), the hard and the soft turns.
    """
    w = 6.2
    c = 0.6  # centreline to wall [m] (1.2 m corridors)
    off = c + _T  # centreline to a thin wall's centre
    yb = bottom_width
    y_r = yb + 2 * _T + c  # centreline at the notch bottom (R1, R2)
    y_top = y_r + notch_depth  # centreline of the top corridors
    h = y_top + c
    x_rb, x_rt, x_lb, x_lt = _notch_x(w, c, off, notch_depth, slant_deg)
    vertices = (
        (c, c),
        (w / 2, c + soft_rise),
        (w - c, c),
        (w - c, y_top),
        (x_rt, y_top),
        (x_rb, y_r),
        (x_lb, y_r),
        (x_lt, y_top),
        (c, y_top),
    )
    r_l, r_h = left_radius, hard_radius
    r_n = notch_radius
    radii = (r_l, soft_radius, r_l, r_l, r_n, r_h, r_h, r_n, r_l)
    labels = ("L6", "S1", "L1", "L2", "L3", "R1", "R2", "L4", "L5")
    p3, p4, p5, p6 = vertices[4], vertices[5], vertices[6], vertices[7]
    y_bar = yb + 2 * _T  # top of the island bar
    y_arm = y_top - off  # top end of the island arms
    y_nb = y_r + off  # centre of the notch's bottom wall
    walls = [
        *_room(w, h),
        _box(2 * c, yb, w - 2 * c, yb + 2 * _T),  # island bar
        # island arms: parallel to the notch sides, on the driver's left
        _wall((_x_at(p3, p4, off, y_bar), y_bar), (_x_at(p3, p4, off, y_arm), y_arm)),
        _wall((_x_at(p5, p6, off, y_bar), y_bar), (_x_at(p5, p6, off, y_arm), y_arm)),
        # the block hanging into the notch, on the driver's right
        *_dovetail(p3, p4, p5, p6, y_nb, h, w),
    ]
    return CourseSpec(
        name="fig3a",
        description="Paper Fig. 3a: hard right turns R1, R2, a soft right bend, six lefts",
        vertices=vertices,
        radii=radii,
        labels=labels,
        walls=tuple(walls),
        start_fraction=0.2,
        extent=(0.0, 0.0, w, h),
    )


def fig3b(
    *,
    bump_height: float = 1.55,
    bump_x: tuple[float, float] = (1.6, 4.6),
    roof_deg: float = 15.0,
    notch_depth: float = 1.75,
    slant_deg: float = 20.0,
    left_radius: float = 0.5,
    hard_radius: float = 0.05,
    soft_radius: float = 2.0,
) -> CourseSpec:
    """Fig. 3b: four hard right turns R1-R4, with a soft right bend between R3 and R4.

    The Fig. 3a loop (dovetail notch from the top wall: R1, R2) plus a block rising from
    the bottom wall with a pitched roof: the chair climbs its left side, turns right onto
    the roof (R3), crosses the ridge with a soft right bend (S1, ``2 * roof_deg``) that must
    not be assisted, turns right down its far side (R4) and continues along the bottom.
    """
    w = 6.2
    c = 0.6
    off = c + _T
    x1, x2 = bump_x
    y_bump = c + bump_height  # centreline where the roof starts
    rise = (x2 - x1) / 2 * math.tan(math.radians(roof_deg))
    y_ridge = y_bump + rise
    yb = y_ridge + off - _T  # bottom of the island bar (above the ridge)
    y_r = yb + 2 * _T + c
    y_top = y_r + notch_depth
    h = y_top + c
    x_rb, x_rt, x_lb, x_lt = _notch_x(w, c, off, notch_depth, slant_deg)
    vertices = (
        (c, c),
        (x1, c),
        (x1, y_bump),
        ((x1 + x2) / 2, y_ridge),
        (x2, y_bump),
        (x2, c),
        (w - c, c),
        (w - c, y_top),
        (x_rt, y_top),
        (x_rb, y_r),
        (x_lb, y_r),
        (x_lt, y_top),
        (c, y_top),
    )
    r_l, r_h = left_radius, hard_radius
    radii = (r_l, 0.45, r_h, soft_radius, r_h, 0.45, r_l, r_l, r_l, r_h, r_h, r_l, r_l)
    labels = ("L5", "L6", "R3", "S1", "R4", "L7", "L8", "L1", "L2", "R1", "R2", "L3", "L4")
    p8, p9, p10, p11 = vertices[8], vertices[9], vertices[10], vertices[11]
    # drive order starts on the right side, so the notch (R1, R2) comes before the bump
    vertices = vertices[6:] + vertices[:6]
    radii = radii[6:] + radii[:6]
    labels = labels[6:] + labels[:6]
    y_bar = yb + 2 * _T
    y_arm = y_top - off
    y_nb = y_r + off
    # the bump: two vertical sides and a pitched roof, on the driver's right
    bl, br = x1 + off, x2 - off
    yl = (
        y_bump
        - off / math.cos(math.radians(roof_deg))
        + (bl - x1) * math.tan(math.radians(roof_deg))
    )
    y_peak = y_ridge - off / math.cos(math.radians(roof_deg))
    walls = [
        *_room(w, h),
        _box(2 * c, yb, w - 2 * c, yb + 2 * _T),  # island bar
        _wall((_x_at(p8, p9, off, y_bar), y_bar), (_x_at(p8, p9, off, y_arm), y_arm)),
        _wall((_x_at(p10, p11, off, y_bar), y_bar), (_x_at(p10, p11, off, y_arm), y_arm)),
        *_dovetail(p8, p9, p10, p11, y_nb, h, w),
        _box(bl - 2 * _T, 0.0, bl, yl),  # bump, left side
        _box(br, 0.0, br + 2 * _T, yl),  # bump, right side
        _wall((bl - _T, yl), ((x1 + x2) / 2, y_peak)),  # roof
        _wall(((x1 + x2) / 2, y_peak), (br + _T, yl)),
    ]
    return CourseSpec(
        name="fig3b",
        description="Paper Fig. 3b: hard right turns R1-R4, a soft right bend between R3 and R4",
        vertices=vertices,
        radii=radii,
        labels=labels,
        walls=tuple(walls),
        start_fraction=0.2,
        extent=(0.0, 0.0, w, h),
    )


SPECS = {"fig3a": fig3a, "fig3b": fig3b}
"""Course name -> spec factory."""


def write_models(folder: str | Path) -> list[Path]:
    """(Re)generate ``wheelchair.xml`` and ``course_<name>.xml`` for every course in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = [folder / "wheelchair.xml"]
    out[0].write_text(wheelchair_mjcf())
    for name, make in SPECS.items():
        path = folder / f"course_{name}.xml"
        path.write_text(course_mjcf(make()))
        out.append(path)
    return out


if __name__ == "__main__":  # python -m ladjax.sim.courses [folder]
    import sys

    for p in write_models(sys.argv[1] if len(sys.argv) > 1 else "sim/mjcf"):
        print(p)
