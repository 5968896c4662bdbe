"""Pictures: a top-down view of a course with driven paths and where assistance happened
(the paper's Fig. 12), and an optional MuJoCo offscreen render of the chair on the course.

Needs the ``[plot]`` extra (matplotlib) for :func:`plot_course`; :func:`render_course`
needs a working MuJoCo OpenGL context (``MUJOCO_GL=egl`` or ``osmesa`` headless).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from ladjax.sim.course import Course, box_corners

ZONE_COLORS = {"hard_right": "#d62728", "soft_right": "#ff9f1c", "left": "#2a9d8f"}
"""The colour of each turn-zone kind in the course figures."""


def draw_zones(ax, course: Course, alpha: float = 0.25, fontsize: float = 8) -> None:
    """The turn zones of ``course`` on matplotlib axes ``ax``: each zone's stretch of the
    centreline in its kind's colour (:data:`ZONE_COLORS`), its name at the apex."""
    line = course.line
    for name, kind, s0, b, a in zip(
        course.zone_names,
        course.zone_kinds,
        course.zone_s,
        course.zone_before,
        course.zone_after,
        strict=True,
    ):
        s = np.mod(np.linspace(s0 - b, s0 + a, 30), line.length)
        idx = np.minimum((s / line.ds).astype(int), len(line.s) - 1)
        color = ZONE_COLORS[kind]
        ax.plot(line.points[idx, 0], line.points[idx, 1], lw=6, alpha=alpha, color=color)
        apex = line.points[min(int(s0 / line.ds), len(line.s) - 1)]
        ax.annotate(name, apex, fontsize=fontsize, ha="center", va="center", weight="bold")


def plot_course(
    course: Course,
    path: str | os.PathLike,
    poses: Any = None,
    assist: Any = None,
    mask: Any = None,
    title: str | None = None,
) -> None:
    """Write a top-down PNG of ``course`` with driven paths and assistance.

    Args:
        course: the :class:`~ladjax.sim.course.Course`.
        path: output ``.png`` file.
        poses: optional ``(T, 3)`` or ``(B, T, 3)`` poses ``(x [m], y [m], yaw [rad])``.
        assist: optional ``(T,)`` / ``(B, T)`` bool, steps on which someone took over
            (drawn in red on the path).
        mask: optional ``(T,)`` / ``(B, T)`` bool, real steps (others are not drawn).
        title: figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    fig, ax = plt.subplots(figsize=(6.4, 6.4 * _aspect(course)), dpi=120)
    for corners in box_corners(course.walls):
        ax.add_patch(Polygon(corners, closed=True, color="#8a6a52"))
    line = course.line
    pts = np.concatenate([line.points, line.points[:1]])
    ax.plot(pts[:, 0], pts[:, 1], ls="--", lw=0.8, color="0.55", label="centreline")
    draw_zones(ax, course)
    sf = line.points[0]
    h = line.heading[0]
    n = np.array([-np.sin(h), np.cos(h)]) * 0.6
    ax.plot([sf[0] - n[0], sf[0] + n[0]], [sf[1] - n[1], sf[1] + n[1]], color="k", lw=2)
    ax.annotate("S/F", sf + n * 1.15, fontsize=8, ha="center")
    if poses is not None:
        p = np.asarray(poses)
        if p.ndim == 2:
            p = p[None]
        m = np.ones(p.shape[:2], bool) if mask is None else np.asarray(mask).reshape(p.shape[:2])
        h_ = None if assist is None else np.asarray(assist).reshape(p.shape[:2])
        for b in range(p.shape[0]):
            sel = m[b]
            ax.plot(p[b, sel, 0], p[b, sel, 1], lw=0.8, color="#1f4e9c", alpha=0.6)
            if h_ is not None:
                on = sel & h_[b]
                ax.scatter(p[b, on, 0], p[b, on, 1], s=3, color="#d62728", zorder=3)
        if h_ is not None:
            ax.scatter([], [], s=9, color="#d62728", label="assistance (h = 1)")
        ax.plot([], [], color="#1f4e9c", label="driven path")
    x0, y0, x1, y1 = course.extent
    ax.set_xlim(x0 - 0.2, x1 + 0.2)
    ax.set_ylim(y0 - 0.2, y1 + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"course {course.name}")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    fig.savefig(os.fspath(path))
    plt.close(fig)


def _aspect(course: Course) -> float:
    x0, y0, x1, y1 = course.extent
    return float(np.clip((y1 - y0) / max(x1 - x0, 1e-6), 0.4, 1.6))


def render_course(
    course: str,
    path: str | os.PathLike,
    pose: tuple[float, float, float] | None = None,
    width: int = 640,
    height: int = 480,
) -> None:
    """Render the chair on a course with MuJoCo's offscreen renderer into a PNG.

    Args:
        course: a shipped course name or an MJCF path.
        path: output ``.png``.
        pose: ``(x, y, yaw)`` of the chair (default: on the start line).
        width, height: image size in pixels.

    Raises:
        RuntimeError: if no OpenGL context can be made (set ``MUJOCO_GL``).
    """
    import mujoco

    from ladjax.sim.env import load_course_model

    model, c = load_course_model(course)
    data = mujoco.MjData(model)
    if pose is None:
        pose = (*c.line.points[0], c.line.heading[0])
    data.qpos[:3] = pose
    mujoco.mj_forward(model, data)
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # no GL context in this environment
        raise RuntimeError(
            f"MuJoCo offscreen rendering unavailable ({err}); set MUJOCO_GL"
        ) from err
    cam = mujoco.MjvCamera()
    x0, y0, x1, y1 = c.extent
    cam.lookat[:] = ((x0 + x1) / 2, (y0 + y1) / 2, 0.0)
    cam.distance = 1.3 * max(x1 - x0, y1 - y0)
    cam.elevation = -60
    cam.azimuth = 90
    renderer.update_scene(data, camera=cam)
    img = renderer.render()
    renderer.close()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plt.imsave(os.fspath(path), img)
