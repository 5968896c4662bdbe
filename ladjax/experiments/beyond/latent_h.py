"""Latent h: learn When- and How-to-Help without the button (paper §7's first question).

1. Record the demonstrations (the reproduction's protocol) and simulate what the paired rig
   observes whatever the mode (:func:`ladjax.sim.observables.rig_observables`). The button
   ``h`` is kept only for scoring.
2. E-step: fit the two-state HMM of :mod:`ladjax.policy.latent` to the rig features of all
   demonstrations, no label used; ``p_hat(h_t)`` is its posterior. Scored by its AUC against
   the held-out ``h`` (and its mean by turn-zone kind).
3. M-step: for each permutation, train a LAD model online over all but the last
   demonstration with labels from one of three sources, then test on the last one against
   the *true* ``h`` and action:

   * ``button``: the true ``h`` and action (the paper; the upper reference);
   * ``latent``: one joint posterior draw of ``h_{1:T}`` per demonstration (stochastic EM:
     each step weighted by ``p_hat`` in expectation), How-to-Help's target the assistant's
     grip command read from the rig;
   * ``latent_map``: ``p_hat > 1/2`` (hard EM), same targets.

4. Closed loop: each permutation's model after its first demonstration drives ``n_laps``
   impaired laps (the reproduction's drivers) with the reproduction's confidence gate, set
   from that source's own labels (the label-free model never sees the button).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from ladjax.experiments.beyond import common
from ladjax.experiments.reproduce import (
    GATE_QUANTILE,
    calibrate_gate,
    default_model,
    permutation_orders,
)
from ladjax.policy import LADConfig, auc, config_to_dict
from ladjax.policy.latent import (
    FEATURE_NAMES,
    fit_hmm,
    latent_labels,
    map_labels,
    posterior,
    rig_features,
    sample_paths,
)
from ladjax.sim.observables import RigConfig, rig_observables

SOURCES = ("button", "latent", "latent_map")


@dataclasses.dataclass(frozen=True)
class LatentConfig:
    """Settings of the latent-h experiment (defaults: the reproduction's sizes).

    Attributes:
        course: ``fig3a`` or ``fig3b``.
        n_demos, n_permutations, n_laps: as in ``ladjax reproduce``.
        model: the LAD model's static config.
        rig: the rig observation model's parameters.
        em_iterations: Baum-Welch iterations of the E-step's HMM.
        seed: seed of everything (demonstrations, rig noise, draws, drivers).
    """

    course: str = "fig3a"
    n_demos: int = 10
    n_permutations: int = 15
    n_laps: int = 20
    model: LADConfig = dataclasses.field(default_factory=default_model)
    rig: RigConfig = dataclasses.field(default_factory=RigConfig)
    em_iterations: int = 50
    seed: int = 0

    def __post_init__(self):
        if self.course not in ("fig3a", "fig3b"):
            raise ValueError(f"course: expected 'fig3a' or 'fig3b', got {self.course!r}")
        for name in ("n_demos", "n_permutations", "n_laps", "em_iterations"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < (2 if name == "n_demos" else 1):
                raise ValueError(f"{name}: expected a positive int, got {v!r}")

    @classmethod
    def quick(cls, **changes) -> LatentConfig:
        """Minutes on a 2-core CPU: 3 demonstrations, 2 permutations, 4 laps, K_max 10."""
        base = cls(n_demos=3, n_permutations=2, n_laps=4, model=default_model(k_max=10))
        return dataclasses.replace(base, **changes)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model"] = config_to_dict(self.model)
        d["rig"] = self.rig._asdict()
        return d


def _zone_means(p, zone, mask, kinds) -> dict:
    names = np.array([*kinds, "none"])
    k = names[np.where(zone < 0, len(names) - 1, zone)]
    return {
        kind: (float(np.mean(p[mask & (k == kind)])) if np.any(mask & (k == kind)) else None)
        for kind in ("hard_right", "soft_right", "left", "none")
    }


def run_latent_h(cfg: LatentConfig | None = None, progress=common.no_progress):
    """Run the experiment; returns ``(summary, arrays)``."""
    cfg = cfg or LatentConfig()
    t0 = time.perf_counter()
    bar = progress(f"{cfg.course}: demonstrations and the rig", 1)
    course = common.record(cfg.course, cfg.n_demos, cfg.seed)
    demos = course.demos
    mask = np.asarray(demos.mask)
    h_true = np.asarray(demos.label.h) & mask
    k_rig, k_draw = jax.random.split(jax.random.key(cfg.seed + 1000))
    rig = rig_observables(
        k_rig, demos.observation.user.command, demos.label.a, demos.label.h, cfg.rig
    )
    z = rig_features(rig)
    bar.update(1)
    bar.close()

    # E-step ---------------------------------------------------------------------------
    fit = fit_hmm(z, demos.mask, n_iter=cfg.em_iterations)
    p_hat, _ = posterior(fit.params, z, demos.mask)
    p_hat = np.asarray(p_hat)
    zone = np.asarray(course.rollout.records.zone)[:, : demos.n_steps]
    kinds = course.env.course.zone_kinds
    estimator = {
        "auc_pooled": float(auc(p_hat.reshape(-1), h_true.reshape(-1), mask.reshape(-1))),
        "auc_by_demo": [float(auc(p_hat[i], h_true[i], mask[i])) for i in range(len(mask))],
        "map_accuracy": float(np.mean((p_hat > 0.5)[mask] == h_true[mask])),
        "map_help_steps": int(((p_hat > 0.5) & mask).sum()),
        "true_help_steps": int(h_true.sum()),
        "mean_p_by_zone": _zone_means(p_hat, zone, mask, kinds),
        "mean_h_by_zone": _zone_means(h_true.astype(float), zone, mask, kinds),
        "hmm": {
            "features": list(FEATURE_NAMES),
            "mean": np.asarray(fit.params.mean).tolist(),
            "sd": np.sqrt(np.asarray(fit.params.var)).tolist(),
            "transition": np.exp(np.asarray(fit.params.log_trans)).tolist(),
            "log_evidence_first_last": [float(fit.log_evidence[0]), float(fit.log_evidence[-1])],
        },
    }

    # M-step per label source ----------------------------------------------------------
    orders = permutation_orders(cfg.n_demos, cfg.n_permutations, cfg.seed)
    draw_keys = jax.random.split(k_draw, cfg.n_permutations)
    sources = {}
    bar = progress("train/test permutations (3 label sources)", 3 * cfg.n_permutations)
    firsts: dict[str, list] = {s: [] for s in SOURCES}
    for src in SOURCES:
        rows = []
        for order, key in zip(orders, draw_keys, strict=True):
            if src == "button":
                train_set = demos
            elif src == "latent":
                h = sample_paths(key, fit.params, z, demos.mask)
                train_set = common.with_labels(demos, latent_labels(h, rig.assistant_command))
            else:
                h = map_labels(p_hat, demos.mask)
                train_set = common.with_labels(demos, latent_labels(h, rig.assistant_command))
            state, first = common.train(cfg.model, [train_set[int(i)] for i in order[:-1]])
            test = common.test_scores(cfg.model, state, demos[int(order[-1])])
            test.pop("outputs")
            rows.append(test)
            firsts[src].append(first)
            bar.update(1)
        sources[src] = {
            "test": {k: common.stats([r[k] for r in rows]) for k in rows[0]},
        }
    bar.close()

    # closed loop ----------------------------------------------------------------------
    bar = progress("closed loop (3 label sources)", 3)
    arrays = {"course": course.env.course}
    map_set = common.with_labels(
        demos, latent_labels(map_labels(p_hat, demos.mask), rig.assistant_command)
    )
    for src in SOURCES:
        # the gate sees only what that source would give: the label-free models' gate is set
        # on the E-step's hard labels, never on the button
        gate_set = demos if src == "button" else map_set
        g = calibrate_gate(cfg.model, gate_set, orders, firsts[src], GATE_QUANTILE)
        gate = g["assist_max_var"]
        mcfg = cfg.model.replace(assist_max_var=gate)
        loop = common.drive(course, mcfg, firsts[src], "switch", cfg.n_laps, cfg.seed)
        sources[src]["gate"] = gate
        sources[src]["closed_loop"] = common.closed_loop_metrics(course, loop)
        arrays[f"{src}/pose"] = loop["pose"]
        arrays[f"{src}/assist"] = loop["assist"]
        arrays[f"{src}/mask"] = loop["mask"]
        bar.update(1)
    bar.close()

    i = 0
    arrays.update(
        time=np.arange(demos.n_steps) * course.env.config.control_dt,
        h=h_true[i].astype(float),
        p_hat=p_hat[i],
        coupling_force=np.asarray(rig.coupling_force)[i],
    )
    summary = {
        "experiment": "latent h: When/How-to-Help without the button (beyond the paper)",
        "course": course.name,
        "config": cfg.as_dict(),
        "demonstrator_lap_time_s": common.stats(course.demo_laps),
        "estimator": estimator,
        "sources": sources,
        "timing_s": time.perf_counter() - t0,
        "machine": common.machine(),
    }
    return summary, arrays


def format_table(summary: dict) -> str:
    f = common.fmt
    e = summary["estimator"]
    lines = [
        f"  estimator: AUC {e['auc_pooled']:.4f} against the held-out button "
        f"(per demo {min(e['auc_by_demo']):.3f}-{max(e['auc_by_demo']):.3f}); "
        f"p > 1/2 on {e['map_help_steps']} steps, the button on {e['true_help_steps']}",
        "  mean p_hat by zone: "
        + ", ".join(f"{k} {f(v, '.3f')}" for k, v in e["mean_p_by_zone"].items()),
        "",
        f"  {'labels':<11} {'test AUC':>16} {'RMSE w':>7} {'experts':>7} {'lap [s]':>12} "
        f"{'/dem.':>6} {'in hard':>8} {'soft/left/none':>15}",
    ]
    for src, s in summary["sources"].items():
        t, c = s["test"], s["closed_loop"]
        lt = c["lap_time_s"]
        lap = common.lap_cell(lt)
        za = c["steps_assisted"]
        lines.append(
            f"  {src:<11} {f(t['auc']['median'], '.4f'):>7} "
            f"[{f(t['auc']['min'], '.3f')}, {f(t['auc']['max'], '.3f')}] "
            f"{f(t['rmse_angular']['median'], '.3f'):>7} "
            f"{f(t['experts_when']['median'], '.0f'):>7} "
            f"{lap:>12} {f(c['over_demonstrator']):>6} {common.assisted_cells(za)}"
        )
    return "\n".join(lines)


def write_figures(summary: dict, arrays: dict, out) -> list:
    from ladjax.experiments.beyond.figures import latent_figures

    return latent_figures(summary, arrays, out)
