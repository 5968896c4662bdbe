"""The expert count at Table 1's ``w_gen``: the paper's spawn test against a spread-aware one.

With eq. 7 and ``w_gen = 0.4`` When-to-Help grows ``K_max`` experts; the paper reports 9-11.
The diagnosis measured here: the test spawns when ``d_k > -log w_gen = 0.92`` for every
expert, but an expert's own BVs lie at a mean squared feature-space distance
``r_k = 1 - S_k / m_k^2`` from its centroid, and with the recursive kernel over ten lags that
spread is itself close to (or above) the threshold. So a window as typical of an expert as
its own BVs are already reads as novel, and every few steps a new expert is made.

The change (``LADConfig(spawn_test="spread")``): compare the excess ``d_k - r_k`` with
``-log w_gen``, i.e. a window is novel to an expert when it is less like the expert's BVs than
they are like each other, by the margin ``-log(w_gen) / 2`` in mean kernel value. It keeps
``w_gen``'s meaning for a one-BV expert (no spread) and is scale-free in the kernel, so it is
not tuned to a count. Both runs are the full ``ladjax reproduce`` protocol (same seeds), so the
expert counts, AUC and lap times are the reproduction's own numbers.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ladjax.experiments.beyond import common
from ladjax.experiments.reproduce import ReproduceConfig, run_reproduce

RULES = ("eq7", "spread")


@dataclasses.dataclass(frozen=True)
class ExpertsConfig:
    """Settings: the reproduction's (``ReproduceConfig``) for each spawn test in ``rules``."""

    course: str = "fig3a"
    rules: tuple[str, ...] = RULES
    n_demos: int = 10
    n_permutations: int = 15
    n_laps: int = 20
    model: object = None
    seed: int = 0

    @classmethod
    def quick(cls, **changes) -> ExpertsConfig:
        base = cls(n_demos=3, n_permutations=2, n_laps=4)
        return dataclasses.replace(base, **changes)

    def reproduce(self, rule: str) -> ReproduceConfig:
        base = ReproduceConfig() if self.model is None else ReproduceConfig(model=self.model)
        return base.replace(
            course=self.course,
            n_demos=self.n_demos,
            n_permutations=self.n_permutations,
            n_laps=self.n_laps,
            seed=self.seed,
            single_expert=False,
            model=base.model.replace(spawn_test=rule),
        )


def spreads(cfg, demos, n_train: int) -> dict:
    """The When-to-Help experts' spreads ``r_k = 1 - S_k / m_k^2`` after training on the
    first ``n_train`` demonstrations, against the spawn radius ``-log w_gen``."""
    state, _ = common.train(cfg, [demos[i] for i in range(n_train)])
    return spread_of(cfg, state)


def spread_of(cfg, state) -> dict:
    """:func:`spreads` of a trained LAD state."""
    mix = state.when
    gp = mix.experts.gp if hasattr(mix.experts, "gp") else mix.experts
    m = np.maximum(np.asarray(gp.size, float), 1.0)
    act = np.asarray(mix.active, bool)
    r = (1.0 - np.asarray(mix.bv_sum, float) / m**2)[act & (m > 1)]
    radius = -math.log(cfg.when.w_gen)
    return {
        "spawn_radius": radius,
        "experts": int(act.sum()),
        "spread": common.stats(r) if r.size else None,
        "share_of_experts_with_spread_above_radius": float(np.mean(r > radius)) if r.size else None,
    }


def run_experts(cfg: ExpertsConfig | None = None, progress=common.no_progress):
    """Run the reproduction once per spawn test; returns ``(summary, arrays)``."""
    cfg = cfg or ExpertsConfig()
    t0 = time.perf_counter()
    rules = {}
    course = common.record(cfg.course, cfg.n_demos, cfg.seed)  # the reproduction's demos
    spread = {r: spreads(cfg.reproduce(r).model, course.demos, cfg.n_demos - 1) for r in cfg.rules}
    for rule in cfg.rules:
        rcfg = cfg.reproduce(rule)
        res = run_reproduce(rcfg, progress=progress)
        s = res.summary
        w = s["when_to_help"]["mixture"]
        h = s["how_to_help"]["mixture"]
        cl = s["closed_loop"]
        rules[rule] = {
            "experts_when": w["experts"],
            "experts_how": h["experts"],
            "auc_test": w["auc_test_phase"],
            "rmse_angular_test": h["rmse_test_pooled"]["angular"],
            "lap_time_s": cl["lap_time_s"],
            "model_over_demonstrator": cl["model_over_demonstrator"],
            "model_assistance": cl["model_assistance"],
            "spreads": spread[rule],
        }
    summary = {
        "experiment": "expert count at Table 1's w_gen (beyond the paper)",
        "course": cfg.course,
        "config": {k: v for k, v in dataclasses.asdict(cfg).items() if k != "model"},
        "paper_experts_when": [9, 11],
        "rules": rules,
        "timing_s": time.perf_counter() - t0,
        "machine": common.machine(),
    }
    return summary, {}


def format_table(summary: dict) -> str:
    f = common.fmt
    head = (
        f"  {'spawn test':<10} {'experts W/H':>11} {'test AUC':>9} {'RMSE w':>7} "
        f"{'model lap [s]':>14} {'/dem.':>6} {'in hard':>8} {'spread med (radius)':>20}"
    )
    lines = common.ruled(head)
    for rule, r in summary["rules"].items():
        lt = r["lap_time_s"]["model"]
        lap = common.lap_cell(lt)
        sp = r["spreads"]
        spread = "—" if sp["spread"] is None else f"{sp['spread']['median']:.3f}"
        lines.append(
            f"  {rule:<10} {f(r['experts_when']['median'], '.0f'):>5}/"
            f"{f(r['experts_how']['median'], '.0f'):<5} {f(r['auc_test']['median'], '.4f'):>9} "
            f"{f(r['rmse_angular_test']):>7} {lap:>14} {f(r['model_over_demonstrator']):>6} "
            f"{f(r['model_assistance']['hard_fraction'], '.1%'):>8} "
            f"{spread:>11} ({sp['spawn_radius']:.3f})"
        )
    return "\n".join(lines)


def write_figures(summary: dict, arrays: dict, out) -> list:
    """Experts grown, test AUC and model lap time per spawn test."""
    from ladjax.experiments.beyond.figures import pyplot

    plt = pyplot()
    rules = list(summary["rules"])
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2), dpi=120)
    for ax, key, label in (
        (axes[0], "experts_when", "When-to-Help experts"),
        (axes[1], "auc_test", "test AUC"),
    ):
        vals = [[v for v in summary["rules"][r][key]["values"] if v is not None] for r in rules]
        ax.boxplot(vals, tick_labels=rules)
        ax.set_title(label, fontsize=9)
    axes[0].axhspan(9, 11, color="#2a9d8f", alpha=0.2, label="paper 9-11")
    axes[0].legend(fontsize=7)
    laps = [
        [v for v in summary["rules"][r]["lap_time_s"]["model"]["values"] if v is not None]
        for r in rules
    ]
    axes[2].boxplot(laps, tick_labels=rules)
    axes[2].set_title("model-assisted lap [s]", fontsize=9)
    path = out / f"experts_{summary['course']}.png"
    fig.tight_layout()
    fig.savefig(str(path))
    plt.close(fig)
    return [path]
