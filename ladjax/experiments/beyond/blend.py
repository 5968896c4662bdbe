"""Blend against switch: the paper's switching policy and two blended ones, closed loop.

On each course: record the demonstrations, train one model per permutation on its first
demonstration (as ``ladjax reproduce`` does for its closed loop), set the switch's confidence
gate from the demonstrations (the reproduction's gate), then drive ``n_laps`` impaired laps
with the same drivers (same seeds) under each policy:

* ``switch``: ``lambda = [p > W_h][V[f] < gate]``, today's policy;
* ``probability``: ``lambda`` ramps from 0 at ``W_h`` to 1 at ``p = 1``;
* ``confidence``: that ramp times ``1 - V[f] / sigma_f^2``.

Reported per policy: lap time (and against the demonstrator's), user authority (the mean
share ``1 - lambda`` of the user's command kept), RMS jerk of the executed command, and the
share of the assistance weight ``sum lambda`` spent outside the hard right turns.
"""

from __future__ import annotations

import dataclasses
import time

from ladjax.experiments.beyond import common
from ladjax.experiments.reproduce import (
    GATE_QUANTILE,
    calibrate_gate,
    default_model,
    first_demonstration_models,
    permutation_orders,
)
from ladjax.policy import LADConfig, config_to_dict
from ladjax.policy.blend import MAPPINGS


@dataclasses.dataclass(frozen=True)
class BlendConfig:
    """Settings of the blend experiment (defaults: the reproduction's sizes).

    Attributes:
        courses: courses to drive (``fig3a``, ``fig3b``).
        mappings: the policies (a subset of :data:`ladjax.policy.blend.MAPPINGS`).
        n_demos, n_permutations: demonstrations and permutations (models: one per
            permutation, trained on its first demonstration).
        n_laps: closed-loop laps per policy (the same drivers for every policy).
        model: the LAD model's static config.
        seed: seed of the demonstrations, permutations and drivers.
    """

    courses: tuple[str, ...] = ("fig3a", "fig3b")
    mappings: tuple[str, ...] = MAPPINGS
    n_demos: int = 10
    n_permutations: int = 15
    n_laps: int = 20
    model: LADConfig = dataclasses.field(default_factory=default_model)
    seed: int = 0

    def __post_init__(self):
        bad = set(self.mappings) - set(MAPPINGS)
        if bad or not self.mappings:
            raise ValueError(f"mappings: expected some of {MAPPINGS}, got {self.mappings!r}")
        bad = set(self.courses) - {"fig3a", "fig3b"}
        if bad or not self.courses:
            raise ValueError(f"courses: expected some of ('fig3a', 'fig3b'), got {self.courses}")
        for name in ("n_demos", "n_permutations", "n_laps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < (2 if name == "n_demos" else 1):
                raise ValueError(f"{name}: expected a positive int, got {v!r}")

    @classmethod
    def quick(cls, **changes) -> BlendConfig:
        """Minutes on a 2-core CPU: 3 demonstrations, 2 permutations, 4 laps, K_max 10."""
        base = cls(n_demos=3, n_permutations=2, n_laps=4, model=default_model(k_max=10))
        return dataclasses.replace(base, **changes)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model"] = config_to_dict(self.model)
        return d


def run_blend(cfg: BlendConfig | None = None, progress=common.no_progress):
    """Run the experiment; returns ``(summary, arrays)`` (arrays keyed ``course/policy/...``)."""
    cfg = cfg or BlendConfig()
    t0 = time.perf_counter()
    summary = {
        "experiment": "blend against switch (beyond the paper)",
        "config": cfg.as_dict(),
        "courses": {},
    }
    arrays = {}
    for name in cfg.courses:
        bar = progress(f"{name}: demonstrations and models", 1)
        course = common.record(name, cfg.n_demos, cfg.seed)
        orders = permutation_orders(cfg.n_demos, cfg.n_permutations, cfg.seed)
        models = first_demonstration_models(cfg.model, course.demos, orders)
        gate = calibrate_gate(cfg.model, course.demos, orders, models, GATE_QUANTILE)
        bar.update(1)
        bar.close()
        gated = cfg.model.replace(assist_max_var=gate["assist_max_var"])
        policies = {}
        bar = progress(f"{name}: closed loop ({len(cfg.mappings)} policies)", len(cfg.mappings))
        for mapping in cfg.mappings:
            mcfg = gated if mapping == "switch" else cfg.model
            loop = common.drive(course, mcfg, models, mapping, cfg.n_laps, cfg.seed)
            policies[mapping] = common.closed_loop_metrics(course, loop)
            for k in ("lam", "pose", "mask", "lap_time_s"):
                arrays[f"{name}/{mapping}/{k}"] = loop[k]
            bar.update(1)
        bar.close()
        arrays[f"{name}/course"] = course.env.course
        summary["courses"][name] = {
            "demonstrator_lap_time_s": common.stats(course.demo_laps),
            "gate": gate,
            "policies": policies,
        }
    summary["timing_s"] = time.perf_counter() - t0
    summary["machine"] = common.machine()
    return summary, arrays


def format_table(summary: dict) -> str:
    f = common.fmt
    lines = []
    head = (
        f"  {'course':<6} {'policy':<12} {'lap [s]':>12} {'/dem.':>6} {'authority':>9} "
        f"{'jerk v, w':>17} {'outside hard':>12} {'coll.':>5}"
    )
    lines.append(head)
    lines.append("  " + "-" * (len(head) - 2))
    for name, c in summary["courses"].items():
        for pol, m in c["policies"].items():
            lt = m["lap_time_s"]
            lap = "—" if lt["mean"] is None else f"{lt['mean']:.1f} ± {lt['std']:.1f}"
            j = m["rms_jerk"]
            lines.append(
                f"  {name:<6} {pol:<12} {lap:>12} {f(m['over_demonstrator']):>6} "
                f"{f(m['user_authority']):>9} "
                f"{f(j['linear'], '.2f'):>8},{f(j['angular'], '.2f'):>8} "
                f"{f(m['assistance_outside_hard'], '.1%'):>12} {m['collisions']:>5}"
            )
        d = c["demonstrator_lap_time_s"]
        lines.append(f"  {name:<6} {'demonstrator':<12} {d['mean']:.1f} ± {d['std']:.1f}")
    return "\n".join(lines)


def write_figures(summary: dict, arrays: dict, out) -> list:
    """Lap times per policy and the assistance weight along the course, per course."""
    from ladjax.experiments.beyond.figures import blend_figures

    return blend_figures(summary, arrays, out)


__all__ = ["BlendConfig", "format_table", "run_blend", "write_figures"]
