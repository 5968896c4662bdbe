"""The paper's simulation experiment (§5, Figs. 4, 5, 6, 12), end to end in MJX.

Protocol (paper §5.4), stage by stage:

1. **Demonstrations** (:func:`record_demonstrations`). ``n_demos`` one-lap episodes of the
   impaired driver with the scripted demonstrator taking over in the hard right turns, in one
   batched MJX rollout; they become one padded ``(N, T)``
   :class:`~ladjax.data.Demonstration`.
2. **Train and test** (:mod:`ladjax.experiments.protocol`). ``n_permutations`` random orders
   of the demonstrations; in each, a fresh LAD model is trained and tested online
   (prequential) over the first ``n_demos - 1`` demonstrations, then tested only on the last
   one, and so is the single-expert model (``K_max = 1``, the paper's comparison). Every
   run is one vmapped program.
3. **Closed loop** (:mod:`ladjax.experiments.closed_loop`). Lap times of four conditions:
   the unimpaired driver, the impaired driver, the impaired driver with the scripted
   demonstrator, and the impaired driver with the *learned* LAD step as the assist hook,
   using each permutation's model after its first demonstration only (episode ``i`` drives
   with permutation ``i mod P``'s model), behind a confidence gate set from the
   demonstrations.
4. **Attribution** (:mod:`ladjax.experiments.attribution`): every step on which the model
   took over, by the turn zone it happened in, and each lap's onset (Fig. 12).
5. **Report and checks** (:mod:`ladjax.experiments.report`,
   :mod:`ladjax.experiments.checks`): our numbers beside the paper's, a two-sample
   Kolmogorov–Smirnov test of the model's against the demonstrator's lap times, and the
   must-show checks.

:func:`run_reproduce` returns a :class:`ReproduceResult`: a JSON-ready summary and the arrays
the figures need (drawn by :mod:`ladjax.experiments.figures`). It is the one-configuration
case of :func:`ladjax.experiments.study.run_study`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladjax.experiments.attribution import onset_attribution, zone_attribution
from ladjax.experiments.checks import CHECKS, compute_checks, ks_2samp
from ladjax.experiments.closed_loop import (
    CONDITIONS,
    NoBar,
    calibrate_gates,
    closed_loop,
    gate_from_variances,
)
from ladjax.experiments.protocol import (
    permutation_orders,
    run_permutation,
    run_protocol,
    stack_params,
)
from ladjax.experiments.report import (
    figure_arrays,
    format_table,
    machine_info,
    run_dicts,
    summarise,
    table_rows,
    to_jsonable,
)
from ladjax.policy import LADConfig, config_to_dict, replay

__all__ = [
    "CHECKS",
    "CONDITIONS",
    "COURSES",
    "GATE_QUANTILE",
    "HOW_L_USER",
    "PAPER",
    "ReproduceConfig",
    "ReproduceResult",
    "calibrate_gate",
    "closed_loop",
    "compute_checks",
    "default_model",
    "first_demonstration_models",
    "format_table",
    "gate_from_variances",
    "held_out_predictions",
    "horizon_steps",
    "ks_2samp",
    "onset_attribution",
    "permutation_orders",
    "record_demonstrations",
    "run_permutation",
    "run_reproduce",
    "table_rows",
    "to_jsonable",
    "zone_attribution",
]

COURSES = {"sim": "fig3a", "real": "fig3b", "fig3a": "fig3a", "fig3b": "fig3b"}
"""Course aliases: ``sim`` is the Fig. 3a simulation course, ``real`` the Fig. 3b course of
the paper's haptic experiment (§6)."""

HOW_L_USER = 1.0
"""The How-to-Help regressor's initial length-scale of the user features used here, against
Table 1's 0.1 (m/s, rad/s). With 0.1 the regressor is so local in velocity that its mean
shrinks towards the zero prior as soon as the chair's velocity leaves the demonstrated
values by a tenth of a rad/s: in closed loop that feeds back (the chair turns slower, the
state moves further from the data, the command shrinks further) and the chair stops in the
first hard turn, and the regressor grows several experts. With 1.0 (the When-to-Help
column's value) one expert is grown, as in the paper, and RMSE and lap times match the
paper's (the docs' *Reproducing the paper* page has both runs' figures).
``ladjax reproduce --how-l-user 0.1 --assist-max-var off`` runs Table 1 and the paper's rule
verbatim."""


GATE_QUANTILE = 0.99
"""The reproduction's confidence gate (``LADConfig.assist_max_var``; not in the paper, which
leaves policies that use the action's variance to future work, §4.3) is set from the
demonstrations, never from the closed loop: each closed-loop model (trained on one
demonstration) predicts the demonstrations it did not learn, and the gate is this quantile of
the How-to-Help relative variance ``V[f] / sigma_f^2`` over their steps where the demonstrator
helped. So the gate lets through that share of the demonstrator's assistance states, as a
model trained on one demonstration sees them. With the paper's rule alone, in a few of the
Fig. 3a laps the model switches on at the end of the left turn L3, just before R1, with
``p(h)`` barely past 0.5 and ``V[f]`` close to the prior (the docs' *Reproducing the paper*
page; the quantile was chosen on seed 0 and checked on seeds 1 and 2).
``ladjax reproduce --assist-max-var off`` runs the paper's rule, ``--assist-max-var 0.7`` a
fixed gate."""


def default_model(**changes) -> LADConfig:
    """The model of the reproduction: Table 1, except How-to-Help ``l_U`` = :data:`HOW_L_USER`
    (the closed loop's confidence gate is set by :attr:`ReproduceConfig.gate_quantile`)."""
    return LADConfig().replace(how_l_user=HOW_L_USER).replace(**changes)


PAPER: dict[str, dict[str, Any]] = {
    "fig3a": {
        "source": "Soh & Demiris 2015, §5.4, Figs. 4-6 (simulated driver, Fig. 3a course)",
        "lap_time_s": {"baseline": 44.0, "impaired": 61.6, "demonstrator": 46.1, "model": 46.4},
        "lap_time_note": {"model": "46.4 (Fig. 5; 46.5 in §5.4)"},
        "speedup": 61.6 / 46.4,
        "ks": {"statistic": 0.30, "p_value": 0.67},
        "auc_mixture_range": [0.97, 0.99],
        "auc_single_range": [0.95, 0.98],
        "auc_mixture_end_of_training": 0.990,
        "auc_mixture_test": 0.993,
        "auc_single_test": 0.985,
        "experts_when": [9, 11],
        "experts_how": 1,
        "rmse_angular": 0.07,
    },
    "fig3b": {
        "source": "Soh & Demiris 2015, §6.3, Fig. 11 (15 human drivers, haptic, Fig. 3b course)",
        "lap_time_s": {"baseline": 43.04, "impaired": 90.97, "demonstrator": 43.43, "model": 47.49},
        "speedup": 90.97 / 47.49,
    },
}
"""The paper's figures that our numbers are set beside (the Fig. 3b course was driven by
people in §6, so only its lap times are comparable, and only loosely)."""


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """Sizes and settings of a reproduction (defaults: the paper's protocol and model).

    Attributes:
        course: ``"fig3a"`` / ``"sim"`` (the simulation course) or ``"fig3b"`` / ``"real"``.
        n_demos: demonstrations recorded (paper: 10); the last of each permutation is the
            test demonstration.
        n_permutations: random orders of the demonstrations (paper: 15).
        n_laps: closed-loop episodes (one lap each) per condition for the lap times.
        seconds: episode horizon [s] (default ``4 * course length [m] + 10``: enough for an
            impaired lap); demonstrations are trimmed to their longest real length.
        model: the LAD model's static config (default :func:`default_model`: Table 1 with
            the How-to-Help user length-scale :data:`HOW_L_USER`). A fixed
            ``model.assist_max_var`` needs ``gate_quantile=None``.
        single_expert: also run the single-expert comparison (``K_max = 1``).
        before_s, after_s: the window of the anticipation time course around each
            assistance onset [s] (Fig. 4c).
        seed: seed of the episodes and the permutations.
        gate_quantile: the closed loop's confidence gate from the demonstrations (see
            :data:`GATE_QUANTILE` and :func:`calibrate_gate`), in ``(0, 1]``; ``None`` keeps
            ``model.assist_max_var`` (``None`` there: the paper's rule).
    """

    course: str = "fig3a"
    n_demos: int = 10
    n_permutations: int = 15
    n_laps: int = 20
    seconds: float | None = None
    model: LADConfig = dataclasses.field(default_factory=default_model)
    single_expert: bool = True
    before_s: float = 5.0
    after_s: float = 2.0
    seed: int = 0
    gate_quantile: float | None = GATE_QUANTILE

    def __post_init__(self):
        c = str(self.course)
        if c not in COURSES and not (c.endswith(".xml") or os.path.isfile(c)):
            raise ValueError(
                f"course: expected one of {sorted(COURSES)} or the path of a course's MJCF "
                f"file, got {self.course!r}"
            )
        if not isinstance(self.n_demos, int) or self.n_demos < 2:
            raise ValueError(f"n_demos: expected an int >= 2 (train + test), got {self.n_demos!r}")
        for name in ("n_permutations", "n_laps"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: expected an int >= 1, got {v!r}")
        if self.seconds is not None and not (math.isfinite(self.seconds) and self.seconds >= 1):
            raise ValueError(f"seconds: expected a horizon >= 1 [s], got {self.seconds!r}")
        if not isinstance(self.model, LADConfig):
            raise TypeError(f"model: expected a ladjax.policy.LADConfig, got {type(self.model)}")
        if self.model.with_assistant:
            raise ValueError("model.with_assistant: the simulation experiment drops x_A (§5.3)")
        if self.before_s < 0 or self.after_s < 0:
            raise ValueError("before_s, after_s: expected >= 0 [s]")
        q = self.gate_quantile
        if q is not None:
            if isinstance(q, bool) or not isinstance(q, int | float) or not 0 < q <= 1:
                raise ValueError(f"gate_quantile: expected None or a value in (0, 1], got {q!r}")
            if self.model.assist_max_var is not None:
                raise ValueError(
                    "gate_quantile: the gate is either set from the demonstrations "
                    f"(gate_quantile) or fixed (model.assist_max_var={self.model.assist_max_var})"
                    "; pass gate_quantile=None for a fixed gate"
                )

    @property
    def course_name(self) -> str:
        return COURSES.get(self.course, self.course)

    def replace(self, **changes) -> ReproduceConfig:
        return dataclasses.replace(self, **changes)

    @classmethod
    def quick(cls, **changes) -> ReproduceConfig:
        """A few minutes on a 2-core CPU: 4 demonstrations, 3 permutations, 6 laps per
        condition, at most 10 experts per mixture (the default model otherwise)."""
        base = cls(
            n_demos=4,
            n_permutations=3,
            n_laps=6,
            model=default_model(k_max=10),
        )
        return base.replace(**changes)

    def as_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "model"}
        d["model"] = config_to_dict(self.model)
        d["course"] = self.course_name
        return d


class ReproduceResult(NamedTuple):
    """What :func:`run_reproduce` returns.

    Attributes:
        summary: JSON-ready dict (numbers, the paper's, checks, timings, machine).
        arrays: numpy arrays for the figures (paths, assistance, curves).
        course: the :class:`~ladjax.sim.Course` driven (for the maps).
    """

    summary: dict
    arrays: dict
    course: Any


ProgressFactory = Callable[[str, int], Any]
"""``progress(description, total) -> bar`` with ``bar.update(n)`` and ``bar.close()``
(``tqdm`` fits: ``lambda d, n: tqdm(desc=d, total=n)``)."""


# ------------------------------------------------------------------------------ stages


def horizon_steps(env, seconds: float | None) -> int:
    """Control steps of an episode (default ``4 s/m * course length + 10 s``)."""
    if seconds is None:
        seconds = 4.0 * env.course.line.length + 10.0
    return math.ceil(seconds / env.config.control_dt)


def record_demonstrations(env, n_demos: int, n_steps: int, seed: int, **driver):
    """``n_demos`` demonstrator-assisted laps as one ``(N, T)`` demonstration, trimmed to the
    longest real length, with the rollout (for lap times and paths). ``driver``: fixed
    episode settings for :func:`ladjax.sim.randomized_params` (``clamp``, ``onset`` ...)."""
    from ladjax.sim import batched_rollout, randomized_params, to_demonstration

    params = randomized_params(jax.random.key(seed), n_demos, "demonstrator", **driver)
    res = batched_rollout(env, params, n_steps)
    demo = to_demonstration(env, res, "demonstrator", {"seed": seed})
    t = int(np.asarray(demo.mask).sum(axis=1).max())
    t = min(t + 1, demo.n_steps)
    return jax.tree_util.tree_map(lambda x: x[:, :t], demo), res


def _one(cfg: LADConfig, demos, orders, **kw):
    """:func:`run_protocol` for one configuration (``cfg``'s own values)."""
    params = stack_params([cfg], jnp.float32)
    return run_protocol(cfg, params, demos, np.stack(orders), **kw)


def first_demonstration_models(cfg: LADConfig, demos, orders) -> list:
    """The closed loop's models: for each order, a fresh float32 model after learning its
    first demonstration."""
    runs = _one(cfg, demos, orders, held_out=False)
    return [jax.tree_util.tree_map(lambda x, p=p: x[0, p], runs.first) for p in range(len(orders))]


def held_out_predictions(cfg: LADConfig, demos, orders, models):
    """Each model's test-mode prediction of the demonstrations it did not learn.

    ``models[i]`` was trained on the first demonstration of ``orders[i]`` (as
    :func:`first_demonstration_models` makes them); yields ``(held, outputs)`` per order, with
    ``held`` the ``(N - 1, T)`` demonstrations ``orders[i][1:]``.
    """
    for order, model in zip(orders, models, strict=True):
        rest = np.asarray(order[1:])
        held = jax.tree_util.tree_map(lambda x, rest=rest: x[rest], demos)
        yield held, replay(cfg, model, held, learn=False)[1]


def calibrate_gate(cfg: LADConfig, demos, orders, models, quantile: float) -> dict:
    """The closed loop's confidence gate of one configuration's ``models`` (one per order),
    from the demonstrations alone: the ``quantile`` of the How-to-Help ``V[f] / sigma_f^2``
    over their predictions of the demonstrations they did not learn, on the steps where the
    demonstrator helped (see :func:`ladjax.experiments.closed_loop.calibrate_gates`)."""
    rel = []
    for held, out in held_out_predictions(cfg, demos, orders, models):
        on = np.asarray(held.mask) & np.asarray(held.label.h).astype(bool)
        rel.append(np.asarray(out.action_var, float)[on] / cfg.how.amplitude)
    rel = np.concatenate(rel) if rel else np.zeros(0)
    rel = rel[np.isfinite(rel)]
    at = {f"{q:g}%": float(np.quantile(rel, q / 100)) for q in (50, 90, 99)} if rel.size else {}
    return {
        "assist_max_var": gate_from_variances(rel, quantile),
        "quantile": quantile,
        "steps": int(rel.size),
        "rel_var_at": at,
    }


# ------------------------------------------------------------------------------ the experiment


def run_reproduce(
    config: ReproduceConfig | None = None,
    progress: ProgressFactory | None = None,
    perm_axis: str = "auto",
) -> ReproduceResult:
    """Run the paper's §5 experiment (see the module docstring); ``progress`` draws bars;
    ``perm_axis`` lays out the permutations (:mod:`ladjax.experiments.protocol`)."""
    from ladjax.sim import cached_env, lap_times

    cfg = config or ReproduceConfig()
    progress = progress or (lambda desc, total: NoBar())
    t_start = time.perf_counter()
    timing = {}

    env = cached_env(course=cfg.course_name)
    n_steps = horizon_steps(env, cfg.seconds)
    dt = env.config.control_dt

    # 1. demonstrations ------------------------------------------------------------------
    bar = progress(f"demonstrations ({env.course.name})", 1)
    t0 = time.perf_counter()
    demos, demo_res = record_demonstrations(env, cfg.n_demos, n_steps, cfg.seed)
    demo_laps = np.asarray(lap_times(demo_res.final))[:, 0].astype(float)
    bar.update(1)
    bar.close()
    timing["demonstrations_s"] = time.perf_counter() - t0

    # 2. train/test over the permutations (one program per model kind) --------------------
    orders = permutation_orders(cfg.n_demos, cfg.n_permutations, cfg.seed)
    models = {"mixture": cfg.model}
    if cfg.single_expert:
        models["single"] = cfg.model.replace(k_max=1)
    nb = round(cfg.before_s / dt)
    na = round(cfg.after_s / dt)
    t0 = time.perf_counter()
    bar = progress("train/test permutations", len(models))
    batched = {}
    for name, mcfg in models.items():
        mixture = name == "mixture"
        batched[name] = _one(
            mcfg,
            demos,
            orders,
            perm_axis=perm_axis,
            held_out=mixture and cfg.gate_quantile is not None,
            keep_first=mixture,
        )
        bar.update(1)
    bar.close()
    runs = {name: run_dicts(r, 0, demos, orders, nb, na) for name, r in batched.items()}
    timing["permutations_s"] = time.perf_counter() - t0

    # 3. closed loop ----------------------------------------------------------------------
    t0 = time.perf_counter()
    mix = batched["mixture"]
    gate = {"assist_max_var": cfg.model.assist_max_var, "quantile": None}
    if cfg.gate_quantile is not None:
        gate = calibrate_gates(
            mix.held_action_var,
            demos,
            np.stack(orders),
            cfg.model.how.amplitude,
            cfg.gate_quantile,
        )[0]
    bar = progress("closed-loop laps (4 conditions)", 2)
    loop = closed_loop(
        env,
        cfg.model,
        mix.first,
        cfg.n_laps,
        n_steps,
        cfg.seed,
        bar,
        gates=[gate["assist_max_var"]],
    )
    loop["model"] = {k: v if np.ndim(v) == 0 else v[0] for k, v in loop["model"].items()}
    loop["model"]["collisions"] = int(np.sum(loop["model"]["collisions"]))
    bar.close()
    timing["closed_loop_s"] = time.perf_counter() - t0
    timing["total_s"] = time.perf_counter() - t_start

    paper = PAPER.get(env.course.name, {})
    summary = summarise(cfg, env, demos, demo_laps, runs, loop, orders, nb, na, dt, paper)
    summary["closed_loop"]["gate"] = gate
    summary["timing"] = timing
    summary["machine"] = machine_info()
    arrays = figure_arrays(runs, loop, demos, demo_res, nb, na, dt)
    return ReproduceResult(summary, arrays, env.course)
