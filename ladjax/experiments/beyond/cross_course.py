"""Cross-course generalisation of When- and How-to-Help.

For each (train, test) pair of courses: ``n_permutations`` models, each trained online on all
but one of the training course's demonstrations (in that permutation's order), are scored in
test mode on one demonstration of the test course (the one at the permutation's last index)
against its true ``h`` and action: the reproduction's test AUC and angular RMSE. The models
after their first training demonstration (with the reproduction's confidence gate, set from
the training course's demonstrations only) then drive ``n_laps`` impaired laps of the test
course, and every step they take over is attributed to the test course's turn zones.

Training sets: ``"fig3a"`` / ``"fig3b"`` (one course), or ``"<course>+variants"``: that
course's demonstrations interleaved with those of ``n_variants`` courses of our own making,
geometric variants of it (:func:`variant_specs`: other notch depths and slants, corner and
bend radii), so that the model sees hard right turns in more than one place — the test
course is never among them.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

from ladjax.experiments.beyond import common
from ladjax.experiments.reproduce import (
    GATE_QUANTILE,
    calibrate_gate,
    default_model,
    permutation_orders,
)
from ladjax.policy import LADConfig, config_to_dict

VARIANTS = {
    "fig3a": (
        dict(notch_depth=1.6, slant_deg=15.0, left_radius=0.7),
        dict(notch_depth=2.0, slant_deg=28.0),
    ),
    "fig3b": (
        dict(notch_depth=1.5, slant_deg=10.0),
        dict(notch_depth=1.9, slant_deg=25.0, roof_deg=25.0),
    ),
}
"""Geometric variants of each shipped course (keyword arguments of its spec factory in
:mod:`ladjax.sim.courses`), chosen to change where and how sharply the chair turns, not
tuned on any result (only checked to be valid geometry: a shallower notch with a gentler
slant, and a deeper one with a steeper slant)."""


def variant_specs(course: str, n: int) -> list:
    """The first ``n`` variant :class:`~ladjax.sim.CourseSpec` of ``course``."""
    from ladjax.sim.courses import SPECS

    if n > len(VARIANTS[course]):
        raise ValueError(f"n_variants: at most {len(VARIANTS[course])} variants of {course}")
    return [SPECS[course](**kw) for kw in VARIANTS[course][:n]]


def write_variants(course: str, n: int, folder: Path) -> list[str]:
    """MJCF files of the variants of ``course`` in ``folder`` (with the chair's model)."""
    from ladjax.sim.course import course_mjcf
    from ladjax.sim.wheelchair import wheelchair_mjcf

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "wheelchair.xml").write_text(wheelchair_mjcf())
    paths = []
    for i, spec in enumerate(variant_specs(course, n)):
        p = folder / f"course_{course}v{i + 1}.xml"
        p.write_text(course_mjcf(spec))
        paths.append(str(p))
    return paths


@dataclasses.dataclass(frozen=True)
class CrossConfig:
    """Settings of the cross-course experiment.

    Attributes:
        pairs: ``(train, test)`` pairs; ``train`` is a course or ``"<course>+variants"``.
        n_demos, n_permutations, n_laps: as in ``ladjax reproduce``.
        n_variants: variant courses added by a ``+variants`` training set.
        model: the LAD model's static config.
        seed: seed of everything.
    """

    pairs: tuple[tuple[str, str], ...] = (
        ("fig3a", "fig3a"),
        ("fig3a", "fig3b"),
        ("fig3b", "fig3b"),
        ("fig3b", "fig3a"),
        ("fig3a+variants", "fig3b"),
        ("fig3b+variants", "fig3a"),
    )
    n_demos: int = 10
    n_permutations: int = 15
    n_laps: int = 20
    n_variants: int = 2
    model: LADConfig = dataclasses.field(default_factory=default_model)
    seed: int = 0

    def __post_init__(self):
        for train, test in self.pairs:
            base = train.removesuffix("+variants")
            if base not in ("fig3a", "fig3b") or test not in ("fig3a", "fig3b"):
                raise ValueError(
                    "pairs: expected (train, test) with train fig3a, fig3b or "
                    f"<course>+variants and test fig3a or fig3b, got {(train, test)!r}"
                )
        for name in ("n_demos", "n_permutations", "n_laps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < (2 if name == "n_demos" else 1):
                raise ValueError(f"{name}: expected a positive int, got {v!r}")

    @classmethod
    def quick(cls, **changes) -> CrossConfig:
        """Minutes on a 2-core CPU: 3 demonstrations, 2 permutations, 4 laps, K_max 10,
        one direction each way."""
        base = cls(
            pairs=(("fig3a", "fig3b"), ("fig3b", "fig3a")),
            n_demos=3,
            n_permutations=2,
            n_laps=4,
            model=default_model(k_max=10),
        )
        return dataclasses.replace(base, **changes)

    def as_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model"] = config_to_dict(self.model)
        return d


def _interleave(sets: list, order) -> list:
    """Demonstration ``order[k]`` of every training course in turn: the model meets each
    course's hard turns from the first demonstrations on."""
    return [s.demos[int(i)] for i in order for s in sets]


def run_cross_course(cfg: CrossConfig | None = None, progress=common.no_progress):
    """Run the experiment; returns ``(summary, arrays)``."""
    cfg = cfg or CrossConfig()
    t0 = time.perf_counter()
    recorded: dict[str, common.Course] = {}
    tmp = tempfile.TemporaryDirectory(prefix="ladjax-variants-")

    def course(name):
        if name not in recorded:
            recorded[name] = common.record(name, cfg.n_demos, cfg.seed)
        return recorded[name]

    orders = permutation_orders(cfg.n_demos, cfg.n_permutations, cfg.seed)
    runs, arrays = {}, {}
    bar = progress("train/test pairs", len(cfg.pairs))
    for train, test in cfg.pairs:
        base = train.removesuffix("+variants")
        sets = [course(base)]
        if train.endswith("+variants"):
            for path in write_variants(base, cfg.n_variants, Path(tmp.name) / base):
                sets.append(course(path))
        target = course(test)
        rows, firsts = [], []
        for order in orders:
            state, _ = common.train(cfg.model, _interleave(sets, order[:-1]))
            first, _ = common.train(cfg.model, _interleave(sets, order[:1]))
            t = common.test_scores(cfg.model, state, target.demos[int(order[-1])])
            t.pop("outputs")
            rows.append(t)
            firsts.append(first)
        # the gate from the training course(s) only, as the reproduction sets it
        g = calibrate_gate(cfg.model, sets[0].demos, orders, firsts, GATE_QUANTILE)
        mcfg = cfg.model.replace(assist_max_var=g["assist_max_var"])
        loop = common.drive(target, mcfg, firsts, "switch", cfg.n_laps, cfg.seed)
        key = f"{train}->{test}"
        test_stats = {k: common.stats([r[k] for r in rows]) for k in rows[0]}
        runs[key] = {
            "train": [s.name for s in sets],
            "test_course": test,
            "test": test_stats,
            "gate": g["assist_max_var"],
            "closed_loop": common.closed_loop_metrics(target, loop),
            "demonstrator_lap_time_s": common.stats(target.demo_laps),
        }
        arrays[f"{key}/course"] = target.env.course
        for k in ("pose", "assist", "mask"):
            arrays[f"{key}/{k}"] = loop[k]
        bar.update(1)
    bar.close()
    tmp.cleanup()
    summary = {
        "experiment": "cross-course generalisation (beyond the paper)",
        "config": cfg.as_dict(),
        "goal": {
            "auc": ">= 0.97 on an unseen course",
            "hard_fraction": ">= 95% of assistance steps in hard right turns",
            "lap": "within 5% of the demonstrator's",
        },
        "runs": runs,
        "timing_s": time.perf_counter() - t0,
        "machine": common.machine(),
    }
    return summary, arrays


def format_table(summary: dict) -> str:
    f = common.fmt
    head = (
        f"  {'train -> test':<24} {'test AUC (median, min)':>23} {'RMSE w':>7} "
        f"{'lap [s]':>12} {'/dem.':>6} {'in hard':>8} {'soft/left/none':>15}"
    )
    lines = common.ruled(head)
    for key, r in summary["runs"].items():
        t, c = r["test"], r["closed_loop"]
        a = t["auc"]["median"]
        lt = c["lap_time_s"]
        lap = common.lap_cell(lt)
        za = c["steps_assisted"]
        rng = f"(min {f(t['auc']['min'], '.3f')})"
        lines.append(
            f"  {key:<24} {f(a, '.4f'):>8} {rng:>14} {f(t['rmse_angular']['median'], '.3f'):>7} "
            f"{lap:>12} {f(c['over_demonstrator']):>6} {common.assisted_cells(za)}"
        )
    return "\n".join(lines)


def write_figures(summary: dict, arrays: dict, out) -> list:
    from ladjax.experiments.beyond.figures import cross_figures

    return cross_figures(summary, arrays, out)


__all__ = ["CrossConfig", "format_table", "run_cross_course", "variant_specs"]
