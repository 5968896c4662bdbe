"""Figures of the §5 reproduction (needs the ``[plot]`` extra): Fig. 4 (AUC, RMSE and the
anticipation time course), Fig. 5 (lap-time box plot), Fig. 6 (post-learning length-scales)
and Fig. 12 (where assistance happened on the course).

Every function takes the :class:`~ladjax.experiments.reproduce.ReproduceResult` parts and a
path, and writes one PNG; :func:`write_figures` writes them all.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _band(ax, rows, label, color, style="-"):
    a = np.asarray(rows, float)
    x = np.arange(1, a.shape[1] + 1)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(a, axis=0)
        lo, hi = np.nanpercentile(a, 25, axis=0), np.nanpercentile(a, 75, axis=0)
    ax.plot(x, med, style, color=color, marker="o", ms=3.5, label=label)
    ax.fill_between(x, lo, hi, color=color, alpha=0.18, lw=0)


def _by_demo(ax, n: int, ylabel: str, title: str, legend_loc: str, span_label=None) -> None:
    """Axes of a per-demonstration panel: the test phase (demonstration ``n``) shaded."""
    ax.axvspan(n - 0.5, n + 0.5, color="0.9", zorder=0, label=span_label)
    ax.set_xlabel("demonstration")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.set_xticks(range(1, n + 1))
    ax.legend(fontsize=7, loc=legend_loc)


def fig4_accuracy(summary: dict, arrays: dict, path) -> None:
    """Fig. 4: (a) AUC and (b) RMSE by demonstration (the last one is the test phase),
    (c) mean ``p(h)`` and ``V[f]`` around assistance onsets (test phase)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(13.5, 3.8), dpi=120)
    ax = axes[0]
    _band(ax, arrays["mixture_auc_by_demo"], "mixture (OME)", "C0")
    if "single_auc_by_demo" in arrays:
        _band(ax, arrays["single_auc_by_demo"], "single expert", "C3", "--")
    n = arrays["mixture_auc_by_demo"].shape[1]
    _by_demo(ax, n, "AUC of p(h = 1 | x)", "(a) When-to-Help", "lower right", "test phase")
    ax = axes[1]
    r = arrays["mixture_rmse_by_demo"]
    _band(ax, r[..., 1], "angular [rad/s]", "C1")
    _band(ax, r[..., 0], "linear [m/s]", "C2")
    if "single_rmse_by_demo" in arrays:
        _band(ax, arrays["single_rmse_by_demo"][..., 1], "angular, single expert", "C3", "--")
    ax.axhline(0.07, color="0.4", lw=0.8, ls=":", label="paper, angular (≈0.07)")
    _by_demo(ax, n, "RMSE over h = 1", "(b) How-to-Help", "upper right")
    ax = axes[2]
    t = arrays["onset_t"]
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p = np.nanmean(arrays["onset_p"], axis=0)
        v = np.nanmean(arrays["onset_var"], axis=0)
    ax.plot(t, p, color="C0", label="p(h = 1 | x)")
    ax.set_ylim(0, 1)
    ax.set_xlabel("time from assistance onset [s]")
    ax.set_ylabel("p(h = 1 | x)", color="C0")
    ax.axvline(0, color="k", lw=0.8)
    ax2 = ax.twinx()
    ax2.plot(t, v, color="C1", label="V[f(x)]")
    ax2.set_ylabel("V[f(x)] of the action", color="C1")
    n_on = summary["anticipation"]["n_onsets"]
    ax.set_title(f"(c) before assistance ({n_on} onsets, test phase)")
    fig.tight_layout()
    fig.savefig(os.fspath(path))
    plt.close(fig)


def fig5_lap_times(summary: dict, arrays: dict, path) -> None:
    """Fig. 5: box plot of lap times per condition, the paper's means marked."""
    from ladjax.experiments.reproduce import CONDITIONS

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.2, 4.0), dpi=120)
    data = [arrays[f"{c}_lap_time_s"] for c in CONDITIONS]
    data = [d[np.isfinite(d)] for d in data]
    ax.boxplot(data, tick_labels=["baseline", "impaired", "impaired +\ndemonstrator",
                                  "impaired +\nlearned model"])  # fmt: skip
    paper = summary.get("paper", {}).get("lap_time_s", {})
    if paper:
        ys = [paper.get(c, np.nan) for c in CONDITIONS]
        ax.scatter(range(1, 5), ys, marker="D", color="C3", zorder=3, label="paper (mean)")
        ax.legend(fontsize=8, loc="upper right")
    ks = summary["closed_loop"]["ks_model_vs_demonstrator"]
    p_ks = "—" if ks["p_value"] is None else f"{ks['p_value']:.2f}"
    ax.set_ylabel("lap time [s]")
    ax.set_title(f"Lap times, {summary['course']} (KS model vs demonstrator: p = {p_ks})")
    fig.tight_layout()
    fig.savefig(os.fspath(path))
    plt.close(fig)


def fig6_lengthscales(summary: dict, path) -> None:
    """Fig. 6: post-learning length-scales per feature (median over permutations of the
    usage-weighted mean over experts) against their Table 1 starting values."""
    plt = _plt()
    ls = summary["lengthscales"]
    names = ls["features"]
    x = np.arange(len(names))
    fig, axes = plt.subplots(1, 2, figsize=(13, 3.6), dpi=120, sharey=False)
    for ax, part, title in zip(axes, ("when", "how"), ("When-to-Help", "How-to-Help"), strict=True):
        ax.bar(x, ls[part], color="C0" if part == "when" else "C1", label="after learning")
        ax.plot(x, ls["initial"][part], "k_", ms=14, mew=2, label="initial (Table 1)")
        ax.set_xticks(x, names, rotation=70, fontsize=7)
        ax.set_ylabel("length-scale [feature units]")
        ax.set_title(f"{title}: post-learning length-scales")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(os.fspath(path))
    plt.close(fig)


def fig12_assistance(course, arrays: dict, folder, prefix: str) -> list[Path]:
    """Fig. 12: the paths driven and where assistance happened, demonstrator and model.

    Writes ``<prefix>_fig12_demonstrator.png``, ``<prefix>_fig12_model.png`` and the two side
    by side in ``<prefix>_fig12_assistance.png``; returns the paths.
    """
    from ladjax.sim.plot import plot_course

    folder = Path(folder)
    out = []
    for cond, title in (
        ("demonstrator", "assistance by the scripted demonstrator"),
        ("model", "assistance by the learned LAD model (1 demonstration)"),
    ):
        p = folder / f"{prefix}_fig12_{cond}.png"
        plot_course(
            course,
            p,
            arrays[f"{cond}_pose"],
            arrays[f"{cond}_assist"],
            arrays[f"{cond}_mask"],
            title=f"{course.name}: {title}",
        )
        out.append(p)
    plt = _plt()
    imgs = [plt.imread(os.fspath(p)) for p in out]
    h = imgs[0].shape[0] / imgs[0].shape[1]
    fig, axes = plt.subplots(1, 2, figsize=(12, 6 * h), dpi=120)
    for ax, img in zip(axes, imgs, strict=True):
        ax.imshow(img)
        ax.axis("off")
    fig.tight_layout()
    both = folder / f"{prefix}_fig12_assistance.png"
    fig.savefig(os.fspath(both))
    plt.close(fig)
    return [both, *out]


def write_figures(result, folder) -> list[Path]:
    """All figures of a :class:`~ladjax.experiments.reproduce.ReproduceResult` into
    ``folder``; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    s, a, course = result.summary, result.arrays, result.course
    prefix = s["course"]
    paths = [
        folder / f"{prefix}_fig4_accuracy.png",
        folder / f"{prefix}_fig5_lap_times.png",
        folder / f"{prefix}_fig6_lengthscales.png",
    ]
    fig4_accuracy(s, a, paths[0])
    fig5_lap_times(s, a, paths[1])
    fig6_lengthscales(s, paths[2])
    paths += fig12_assistance(course, a, folder, prefix)
    return paths
