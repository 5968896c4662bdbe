"""The shipped courses (paper Fig. 3a and Fig. 3b) and the generator of ``sim/mjcf``.

Both courses are loops driven counter-clockwise (so most turning is to the left, which the
impairment leaves alone) through corridors about 1.2 m wide between thin walls, in a room
6.2 m across. Hard right turns are tight 90 degree corners (fillet radius 0.25 m) inside
"notches" of the loop; soft right turns are gentle bends (radius 4 m, about 20-25 degrees)
driven close to the impairment's clamp rate, so under the impairment they cost little and
look, from the command alone, like the start of a hard turn (paper §5.3).

Course arithmetic (DESIGN §4): each radian of right turning done at the 0.15 rad/s clamp
instead of the driver's 0.5 rad/s costs ``1/0.15 - 1/0.5 = 4.67 s``; the two 90 degree hard
turns of Fig. 3a account for about 14.7 s of the impaired lap's extra time, and the rest
comes from the chair stopping in front of the wall while it rotates slowly.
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


def _wall(a: tuple[float, float], b: tuple[float, float]) -> tuple[float, float, float, float, float]:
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


def fig3a(
    *,
    bottom_width: float = 1.5,
    soft_rise: float = 0.4,
    notch_depth: float = 1.5,
    slant_deg: float = 15.0,
    left_radius: float = 0.9,
    notch_radius: float = 0.6,
    hard_radius: float = 0.2,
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
    tan_a = math.tan(math.radians(slant_deg))
    x_rb = w - c - off - off / math.cos(math.radians(slant_deg))  # R1, bottom of right side
    x_rt = x_rb - notch_depth * tan_a
    x_lb, x_lt = w - x_rb, w - x_rt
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
        # the dovetail block: two slanted sides and its bottom, on the driver's right
        _wall((_x_at(p3, p4, -off, y_nb), y_nb), (_x_at(p3, p4, -off, h), h)),
        _wall((_x_at(p5, p6, -off, y_nb), y_nb), (_x_at(p5, p6, -off, h), h)),
        _wall((_x_at(p5, p6, -off, y_nb), y_nb), (_x_at(p3, p4, -off, y_nb), y_nb)),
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


SPECS = {"fig3a": fig3a}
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
