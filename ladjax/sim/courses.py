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


def fig3a() -> CourseSpec:
    """Fig. 3a: start/finish, one soft right bend, two hard right turns R1, R2, six lefts.

    A U-shaped corridor loop around a thin U-shaped island, with a block hanging from the top
    wall into the "U": the chair goes down the notch's right side, turns right twice at its
    bottom (R1, R2) and climbs out on the left side.
    """
    w = 6.2
    yb = 1.6  # bottom of the island's bar: the bottom corridor is 1.6 m wide
    hs = 0.45  # rise of the bottom straight's soft bend
    y_r = yb + 2 * _T + 0.6  # centreline at the notch bottom (R1, R2)
    y_top = y_r + 1.6  # centreline of the top corridors
    h = y_top + 0.6
    x_l, x_r = 1.9, 4.3  # centreline of the notch's two sides
    vertices = (
        (0.6, 0.6),
        (3.1, 0.6 + hs),
        (5.6, 0.6),
        (5.6, y_top),
        (x_r, y_top),
        (x_r, y_r),
        (x_l, y_r),
        (x_l, y_top),
        (0.6, y_top),
    )
    radii = (0.5, 4.0, 0.5, 0.5, 0.5, 0.25, 0.25, 0.5, 0.5)
    labels = ("L6", "S1", "L1", "L2", "L3", "R1", "R2", "L4", "L5")
    walls = [
        *_room(w, h),
        _box(1.2, yb, 5.0, yb + 2 * _T),  # island bar
        _box(1.2, yb + 2 * _T, 1.2 + 2 * _T, y_top - 0.6),  # island left arm
        _box(5.0 - 2 * _T, yb + 2 * _T, 5.0, y_top - 0.6),  # island right arm
        _box(x_l + 0.6, y_r + 0.6, x_r - 0.6, h),  # the notch block
    ]
    return CourseSpec(
        name="fig3a",
        description="Paper Fig. 3a: two hard right turns R1, R2, a soft right bend, six lefts",
        vertices=vertices,
        radii=radii,
        labels=labels,
        walls=tuple(walls),
        start_fraction=0.25,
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
