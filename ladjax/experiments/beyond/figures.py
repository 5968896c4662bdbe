"""Figures of the beyond-the-paper experiments (needs the ``[plot]`` extra)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _course_axes(ax, course) -> None:
    """Walls, centreline and the turn zones of ``course`` on ``ax``."""
    from matplotlib.patches import Polygon

    from ladjax.sim.course import box_corners
    from ladjax.sim.plot import draw_zones

    for corners in box_corners(course.walls):
        ax.add_patch(Polygon(corners, closed=True, color="#8a6a52"))
    draw_zones(ax, course, alpha=0.2, fontsize=7)
    x0, y0, x1, y1 = course.extent
    ax.set_xlim(x0 - 0.2, x1 + 0.2)
    ax.set_ylim(y0 - 0.2, y1 + 0.2)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def weight_map(ax, course, pose, weight, mask, title: str):
    """The driven paths coloured by a per-step weight in ``[0, 1]`` (grey where 0)."""
    _course_axes(ax, course)
    p = np.asarray(pose)
    w = np.asarray(weight, float)
    m = np.asarray(mask, bool)
    ax.plot(p[m][:, 0], p[m][:, 1], ".", ms=0.6, color="0.6")
    on = m & (w > 0)
    sc = ax.scatter(p[on][:, 0], p[on][:, 1], c=w[on], s=3, cmap="plasma", vmin=0, vmax=1)
    ax.set_title(title, fontsize=9)
    return sc


def blend_figures(summary: dict, arrays: dict, out) -> list[Path]:
    """Per course: lap times per policy (box plot) and the assistance weight on the course."""
    plt = pyplot()
    out = Path(out)
    files = []
    for name, c in summary["courses"].items():
        pols = list(c["policies"])
        course = arrays[f"{name}/course"]
        fig = plt.figure(figsize=(4 + 3.2 * len(pols), 4.2), dpi=120)
        ax0 = fig.add_subplot(1, len(pols) + 1, 1)
        laps = [arrays[f"{name}/{p}/lap_time_s"] for p in pols]
        ax0.boxplot([x[np.isfinite(x)] for x in laps], tick_labels=pols)
        ax0.tick_params(axis="x", labelrotation=30, labelsize=7)
        dem = c["demonstrator_lap_time_s"]["mean"]
        ax0.axhline(dem, ls="--", color="k", lw=0.8, label="demonstrator")
        ax0.set_ylabel("lap time [s]")
        ax0.legend(fontsize=7)
        ax0.set_title(f"{name}: laps", fontsize=9)
        sc = None
        for i, p in enumerate(pols):
            ax = fig.add_subplot(1, len(pols) + 1, i + 2)
            m = c["policies"][p]
            sc = weight_map(
                ax,
                course,
                arrays[f"{name}/{p}/pose"],
                arrays[f"{name}/{p}/lam"],
                arrays[f"{name}/{p}/mask"],
                f"{p}\nauthority {m['user_authority']:.2f}, "
                f"outside hard {m['assistance_outside_hard'] or 0:.0%}",
            )
        if sc is not None:
            fig.colorbar(sc, ax=fig.axes[1:], shrink=0.7, label="assistance weight λ")
        path = out / f"blend_{name}.png"
        fig.savefig(os.fspath(path), bbox_inches="tight")
        plt.close(fig)
        files.append(path)
    return files


def latent_figures(summary: dict, arrays: dict, out) -> list[Path]:
    """The estimated ``p(h)`` against the button over one demonstration, and the ROC-like
    comparison of the three label sources' test AUC."""
    plt = pyplot()
    out = Path(out)
    t = arrays["time"]
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), dpi=120, sharex=True)
    axes[0].fill_between(
        t, 0, arrays["h"], step="mid", color="#d62728", alpha=0.25, label="button h (held out)"
    )
    axes[0].plot(t, arrays["p_hat"], color="#1f4e9c", lw=1, label="estimated p(h | rig)")
    axes[0].set_ylabel("p(h)")
    axes[0].legend(fontsize=7, loc="upper left")
    axes[0].set_title(
        f"{summary['course']}: estimator AUC {summary['estimator']['auc_pooled']:.3f}", fontsize=9
    )
    axes[1].plot(t, arrays["coupling_force"], color="0.3", lw=0.8)
    axes[1].set_ylabel("coupling force [N]")
    axes[1].set_xlabel("time [s]")
    p1 = out / f"latent_h_{summary['course']}_estimate.png"
    fig.tight_layout()
    fig.savefig(os.fspath(p1))
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6), dpi=120)
    srcs = list(summary["sources"])
    vals = [summary["sources"][s]["test"]["auc"]["values"] for s in srcs]
    ax.boxplot([[v for v in x if v is not None] for x in vals], tick_labels=srcs)
    ax.set_ylabel("test AUC vs the true h")
    ax.set_title("When-to-Help trained with the button vs from the rig alone", fontsize=9)
    p2 = out / f"latent_h_{summary['course']}_auc.png"
    fig.tight_layout()
    fig.savefig(os.fspath(p2))
    plt.close(fig)
    return [p1, p2]


def cross_figures(summary: dict, arrays: dict, out) -> list[Path]:
    """Where a model trained on one course assists on the other (assistance steps on the map)."""
    plt = pyplot()
    out = Path(out)
    keys = list(summary["runs"])
    fig, axes = plt.subplots(1, len(keys), figsize=(4.2 * len(keys), 4.4), dpi=120)
    axes = np.atleast_1d(axes)
    for ax, k in zip(axes, keys, strict=True):
        r = summary["runs"][k]
        weight_map(
            ax,
            arrays[f"{k}/course"],
            arrays[f"{k}/pose"],
            arrays[f"{k}/assist"].astype(float),
            arrays[f"{k}/mask"],
            f"{k}\nAUC {r['test']['auc']['median']:.3f}, in hard "
            f"{r['closed_loop']['steps_assisted']['hard_fraction'] or 0:.0%}",
        )
    path = out / "cross_course.png"
    fig.tight_layout()
    fig.savefig(os.fspath(path))
    plt.close(fig)
    return [path]
