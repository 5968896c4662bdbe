"""The paper's simulation experiment (§5, Figs. 4, 5, 6, 12), end to end in MJX.

Protocol (paper §5.4):

1. **Demonstrations.** ``n_demos`` one-lap episodes of the impaired driver with the scripted
   demonstrator taking over in the hard right turns, batched in one MJX rollout
   (:mod:`ladjax.sim`); each becomes a padded :class:`~ladjax.data.Demonstration`.
2. **Permutations.** ``n_permutations`` random orders of the demonstrations. In each, a fresh
   LAD model is trained and tested online (prequential: every step is predicted, then
   learned) over the first ``n_demos - 1`` demonstrations, then tested only (no learning) on
   the last one. The same is done for the single-expert model (``K_max = 1``, the paper's
   comparison). Per demonstration we score the When-to-Help AUC of ``p(h = 1 | x)`` against
   the demonstrator's ``h`` and the How-to-Help RMSE of the linear and angular commands over
   the steps with ``h = 1``; we also keep the number of experts grown, the post-learning
   length-scales (Fig. 6) and the time course of ``p(h)`` and ``V[f]`` in the seconds before
   each assistance onset of the test phase (Fig. 4c).
3. **Closed loop.** Lap times of four conditions in batched MJX rollouts: the unimpaired
   driver, the impaired driver, the impaired driver with the scripted demonstrator, and the
   impaired driver with the *learned* LAD step as the assist hook (no demonstrator), using
   the model of each permutation after its first demonstration only (episode ``i`` drives
   with permutation ``i mod P``'s model). The model-assisted and demonstrator-assisted lap
   times are compared with a two-sample Kolmogorov–Smirnov test, and every step on which the
   model took over is attributed to the turn zone it happened in (Fig. 12).

:func:`run_reproduce` returns a :class:`ReproduceResult`: a JSON-ready summary (our numbers,
the paper's beside them, the must-show checks) and the arrays the figures need. No
mathematics lives in the command; figures are drawn by :mod:`ladjax.experiments.figures`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladjax._platform import cpu_model
from ladjax.data import feature_names
from ladjax.data.window import window_init
from ladjax.policy import (
    LADConfig,
    auc,
    config_to_dict,
    count_experts,
    init,
    replay,
    rmse,
    step,
)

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


CONDITIONS = ("baseline", "impaired", "demonstrator", "model")
"""Closed-loop conditions of Fig. 5 (``model``: impaired driver, learned LAD assistance)."""

PAPER: dict[str, dict[str, Any]] = {
    "fig3a": {
        "source": "Soh & Demiris 2015, §5.4, Figs. 4-6 (simulated driver, Fig. 3a course)",
        "lap_time_s": {"baseline": 44.0, "impaired": 61.6, "demonstrator": 46.1, "model": 46.4},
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

CHECKS = {
    "experts_grown": "When-to-Help mixture grows >= 2 experts (median over permutations)",
    "auc_test": "median test-phase AUC of the mixture >= 0.97",
    "auc_mixture_vs_single": "median test-phase AUC: mixture >= single expert",
    "rmse_angular": "test-phase angular RMSE over h = 1 samples <= 0.1 rad/s",
    "model_vs_demonstrator": "model-assisted lap within 5% of the demonstrator-assisted lap",
    "speedup": "model-assisted lap >= 1.25 times faster than the impaired lap",
    "assist_in_hard_zones": ">= 90% of the model's assistance steps in hard-turn zones",
    "no_assist_soft_or_left": "no model assistance on soft right turns or left turns",
}
"""The must-show figures of the reproduction, as computed (never asserted) checks."""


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
        if self.course not in COURSES and not str(self.course).endswith(".xml"):
            raise ValueError(
                f"course: expected one of {sorted(COURSES)} or an MJCF path, got {self.course!r}"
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


class _NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


ProgressFactory = Callable[[str, int], Any]
"""``progress(description, total) -> bar`` with ``bar.update(n)`` and ``bar.close()``
(``tqdm`` fits: ``lambda d, n: tqdm(desc=d, total=n)``)."""


# ------------------------------------------------------------------------------ statistics


def ks_2samp(x, y) -> tuple[float, float]:
    """Two-sample Kolmogorov–Smirnov test, two-sided, with the exact p-value.

    ``D = max |F_x - F_y|`` over the pooled sample; ``p = P(D >= d)`` under the null that both
    samples come from one continuous distribution, by counting the lattice paths from
    ``(0, 0)`` to ``(n, m)`` that stay inside ``|i/n - j/m| < d`` (Hodges 1957). NaN entries
    are dropped.

    Returns:
        ``(statistic, p_value)``; NaN for an empty sample.
    """
    x = np.sort(np.asarray(x, float)[np.isfinite(x)])
    y = np.sort(np.asarray(y, float)[np.isfinite(y)])
    n, m = len(x), len(y)
    if n == 0 or m == 0:
        return math.nan, math.nan
    pooled = np.concatenate([x, y])
    fx = np.searchsorted(x, pooled, side="right") / n
    fy = np.searchsorted(y, pooled, side="right") / m
    d = float(np.max(np.abs(fx - fy)))
    # paths that never reach |i/n - j/m| >= d (integers: exact for any n, m)
    tol = 1e-9
    inside = [0] * (m + 1)
    for i in range(n + 1):
        for j in range(m + 1):
            if abs(i / n - j / m) >= d - tol:
                inside[j] = 0
            elif i == 0 and j == 0:
                inside[j] = 1
            else:
                inside[j] = (inside[j] if i > 0 else 0) + (inside[j - 1] if j > 0 else 0)
    total = math.comb(n + m, n)
    p = 1.0 - inside[m] / total
    return d, float(min(max(p, 0.0), 1.0))


def _stats(values) -> dict:
    """Median, quartiles, range and the values themselves (finite ones summarised)."""
    v = np.asarray(values, float).ravel()
    f = v[np.isfinite(v)]
    out = {"values": [None if not np.isfinite(x) else float(x) for x in v]}
    if f.size == 0:
        out.update(median=None, q25=None, q75=None, min=None, max=None, mean=None, std=None)
        return out
    out.update(
        median=float(np.median(f)),
        q25=float(np.percentile(f, 25)),
        q75=float(np.percentile(f, 75)),
        min=float(f.min()),
        max=float(f.max()),
        mean=float(f.mean()),
        std=float(f.std()),
    )
    return out


def _curve(rows) -> dict:
    """Per-column median and quartiles of a ``(runs, points)`` array (NaN-aware)."""
    a = np.asarray(rows, float)
    with np.errstate(all="ignore"), _quiet():
        med = np.nanmedian(a, axis=0)
        q25 = np.nanpercentile(a, 25, axis=0)
        q75 = np.nanpercentile(a, 75, axis=0)
    fix = lambda r: [None if not np.isfinite(x) else float(x) for x in r]
    return {"median": fix(med), "q25": fix(q25), "q75": fix(q75)}


class _quiet:
    def __enter__(self):
        import warnings

        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


# ------------------------------------------------------------------------------ pieces


def horizon_steps(env, seconds: float | None) -> int:
    """Control steps of an episode (default ``4 s/m * course length + 10 s``)."""
    if seconds is None:
        seconds = 4.0 * env.course.line.length + 10.0
    return math.ceil(seconds / env.config.control_dt)


def record_demonstrations(env, n_demos: int, n_steps: int, seed: int):
    """``n_demos`` demonstrator-assisted laps as one ``(N, T)`` demonstration, trimmed to the
    longest real length, with the rollout (for lap times and paths)."""
    from ladjax.sim import batched_rollout, randomized_params, to_demonstration

    params = randomized_params(jax.random.key(seed), n_demos, "demonstrator")
    res = batched_rollout(env, params, n_steps)
    demo = to_demonstration(env, res, "demonstrator", {"seed": seed})
    t = int(np.asarray(demo.mask).sum(axis=1).max())
    t = min(t + 1, demo.n_steps)
    return jax.tree_util.tree_map(lambda x: x[:, :t], demo), res


def _fresh(cfg: LADConfig):
    return init(cfg, cfg.params(jnp.float32))


def permutation_orders(n_demos: int, n_permutations: int, seed: int) -> list[np.ndarray]:
    """The protocol's random orders of the demonstrations (``n_permutations`` of ``(N,)``)."""
    rng = np.random.default_rng(seed)
    return [rng.permutation(n_demos) for _ in range(n_permutations)]


def first_demonstration_models(cfg: LADConfig, demos, orders) -> list:
    """The closed loop's models: for each order, a fresh float32 model after learning its
    first demonstration (what :func:`run_permutation` hands back as ``first_state``)."""
    return [replay(cfg, _fresh(cfg), demos[int(order[0])], learn=True)[0] for order in orders]


def _score_demo(out, demo) -> tuple[float, np.ndarray]:
    """``(AUC of p(h), (linear, angular) RMSE over h = 1)`` of one demonstration's outputs."""
    m = np.asarray(demo.mask)
    h = np.asarray(demo.label.h) & m
    a = float(auc(out.p_help, h, m))
    r = np.asarray(rmse(out.action, demo.label.a, h), float)
    return a, r


def _pooled(outs, demos) -> tuple[float, np.ndarray]:
    """Scores over several demonstrations' outputs pooled into one sample."""
    p = np.concatenate([np.asarray(o.p_help) for o in outs])
    act = np.concatenate([np.asarray(o.action) for o in outs])
    m = np.concatenate([np.asarray(d.mask) for d in demos])
    h = np.concatenate([np.asarray(d.label.h) for d in demos]) & m
    a = np.concatenate([np.asarray(d.label.a) for d in demos])
    return float(auc(p, h, m)), np.asarray(rmse(act, a, h), float)


def _lengthscales(state) -> dict:
    """Post-learning length-scales of both mixtures: usage-weighted geometric mean over the
    active experts, and the most-used expert's (per feature, in the features' units)."""
    out = {}
    for name, mix in (("when", state.when), ("how", state.how)):
        experts = mix.experts
        gp = experts.gp if hasattr(experts, "gp") else experts
        log_ls = np.asarray(gp.params.kernel.log_lengthscale, float)  # (K, d)
        w = np.asarray(mix.usage, float) * np.asarray(mix.active)
        if w.sum() <= 0:
            w = np.asarray(mix.active, float)
        w = w / max(w.sum(), 1e-12)
        out[name] = np.exp(w @ log_ls)
        out[name + "_top"] = np.exp(log_ls[int(np.argmax(w))])
    return out


def _onset_windows(out, demo, nb: int, na: int) -> tuple[np.ndarray, np.ndarray]:
    """``(p_help, action_var)`` rows ``(onsets, nb + na + 1)`` around each rising edge of
    ``h`` (NaN outside the demonstration and up to the end of any earlier assistance, so the
    part before the onset is assistance-free)."""
    m = np.asarray(demo.mask)
    h = np.asarray(demo.label.h) & m
    p = np.asarray(out.p_help, float)
    v = np.asarray(out.action_var, float)
    onsets = np.flatnonzero(h & ~np.concatenate([[False], h[:-1]]))
    rows_p, rows_v = [], []
    for t0 in onsets:
        idx = np.arange(t0 - nb, t0 + na + 1)
        ok = (idx >= 0) & (idx < len(m))
        ok[ok] &= m[idx[ok]]
        # "before assistance": drop the part of the window up to the previous assistance
        earlier = np.flatnonzero(h[:t0])
        if earlier.size:
            ok &= idx > earlier[-1]
        rp = np.full(idx.shape, np.nan)
        rv = np.full(idx.shape, np.nan)
        rp[ok], rv[ok] = p[idx[ok]], v[idx[ok]]
        rows_p.append(rp)
        rows_v.append(rv)
    width = nb + na + 1
    return np.reshape(rows_p, (-1, width)), np.reshape(rows_v, (-1, width))


def run_permutation(cfg: LADConfig, demos, order, nb: int = 50, na: int = 20) -> dict:
    """One run of the protocol: prequential over ``order[:-1]``, test only on ``order[-1]``.

    Returns per-demonstration AUC and RMSE (training demonstrations in order, then the test
    one), pooled training-phase scores, experts, length-scales, the onset windows of the test
    phase, and the model after its first demonstration (for the closed loop).
    """
    state = _fresh(cfg)
    first_state = None
    aucs, rmses, outs, train_demos = [], [], [], []
    for k, i in enumerate(order[:-1]):
        d = demos[int(i)]
        state, out = replay(cfg, state, d, learn=True)
        if k == 0:
            first_state = state
        a, r = _score_demo(out, d)
        aucs.append(a)
        rmses.append(r)
        outs.append(out)
        train_demos.append(d)
    test = demos[int(order[-1])]
    _, tout = replay(cfg, state, test, learn=False)
    a, r = _score_demo(tout, test)
    aucs.append(a)
    rmses.append(r)
    auc_train, rmse_train = _pooled(outs, train_demos)
    n_when, n_how = (int(c) for c in count_experts(state))
    wp, wv = _onset_windows(tout, test, nb, na)
    return {
        "auc_by_demo": np.asarray(aucs),
        "rmse_by_demo": np.asarray(rmses),
        "auc_train": auc_train,
        "rmse_train": rmse_train,
        "auc_test": aucs[-1],
        "rmse_test": rmses[-1],
        "experts_when": n_when,
        "experts_how": n_how,
        "lengthscales": _lengthscales(state),
        "onset_p": wp,
        "onset_var": wv,
        "first_state": first_state,
        "test_outputs": tout,
        "test_index": int(order[-1]),
    }


def gate_from_variances(rel_var, quantile: float) -> float | None:
    """The gate for relative variances ``V[f] / sigma_f^2`` of assisted steps: their
    ``quantile``, capped at 1; ``None`` (no gate) when there is none to place it on."""
    v = np.asarray(rel_var, float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return float(min(np.quantile(v, quantile), 1.0))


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
    """The closed loop's confidence gate, from the demonstrations alone.

    Each model predicts the demonstrations it did not learn (:func:`held_out_predictions`);
    the gate is the ``quantile`` of the
    How-to-Help ``V[f] / sigma_f^2`` over their steps where the demonstrator helped
    (:func:`gate_from_variances`).

    Returns:
        ``{"assist_max_var": gate or None, "quantile", "steps": assisted steps used,
        "rel_var_at": {"50%", "90%", "99%"}: their quantiles}``.
    """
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


def _assist_hook(cfg: LADConfig):
    """The learned LAD step as the simulator's assist hook (predict only, no learning)."""

    def hook(policy_state, obs):
        policy_state, out = step(cfg, policy_state, obs)
        return policy_state, out.assist, out.action

    return hook


def _stack_states(states, n: int, cfg: LADConfig):
    """Episode ``i`` gets ``states[i % len(states)]``, with an empty window (a new drive)."""
    dtype = states[0].w_h.dtype
    fresh = window_init(cfg.tau, cfg.dim, dtype)
    states = [s._replace(window=fresh) for s in states]
    pick = [states[i % len(states)] for i in range(n)]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *pick)


def closed_loop(
    env,
    cfg: LADConfig,
    models,
    n_laps: int,
    n_steps: int,
    seed: int,
    bar=None,
    conditions: Sequence[str] = CONDITIONS,
):
    """Lap times of the four conditions; the ``model`` condition drives with the learned step.

    Returns ``{condition: rollout info}`` with lap times [s], collisions, assistance steps
    and, for the figures, poses, the assistance flag, the zone and the mask of every step.
    ``conditions`` picks some of :data:`CONDITIONS`; each keeps its own random drivers.
    """
    unknown = set(conditions) - set(CONDITIONS)
    if unknown:
        raise ValueError(f"conditions: expected some of {CONDITIONS}, got {sorted(unknown)}")
    from ladjax.sim import batched_rollout, lap_times, randomized_params, to_demonstration

    bar = bar or _NoBar()
    out = {}
    hook = _assist_hook(cfg)
    for cond in conditions:
        c = CONDITIONS.index(cond)
        sim_cond = "impaired" if cond == "model" else cond
        params = randomized_params(jax.random.key(seed + 1 + c), n_laps, sim_cond)
        if cond == "model":
            states = _stack_states(models, n_laps, cfg)
            res = batched_rollout(
                env, params, n_steps, assist=hook, assist_state=states, assist_state_batched=True
            )
        else:
            res = batched_rollout(env, params, n_steps)
        demo = to_demonstration(env, res, "assisted" if cond == "model" else sim_cond)
        mask = np.asarray(demo.mask)
        out[cond] = {
            "lap_time_s": np.asarray(lap_times(res.final))[:, 0].astype(float),
            "collisions": int(np.asarray(res.final.collisions).sum()),
            "pose": np.asarray(res.records.pose),
            "assist": np.asarray(res.records.label.h) & mask,
            "zone": np.asarray(res.records.zone),
            "progress": np.asarray(res.records.progress),
            "mask": mask,
        }
        bar.update(1)
    return out


def zone_attribution(course, assist, zone, progress=None) -> dict:
    """Where assistance steps happened: counts per zone kind (``none``: outside every zone),
    the fraction inside hard-right-turn zones and, given the arc length ``progress`` [m] of
    each step, how far outside the nearest hard-turn zone the others were."""
    kinds = np.array([*course.zone_kinds, "none"])
    on = np.asarray(assist, bool)
    z = np.asarray(zone)[on]
    k = kinds[np.where(z < 0, len(kinds) - 1, z)]
    counts = {kind: int(np.sum(k == kind)) for kind in ("hard_right", "soft_right", "left", "none")}
    total = int(z.size)
    per_zone = {name: int(np.sum(z == i)) for i, name in enumerate(course.zone_names)}
    out = {
        "steps": total,
        **counts,
        "hard_fraction": counts["hard_right"] / total if total else None,
        "per_zone": per_zone,
    }
    if progress is not None:
        s = np.asarray(progress, float)[on][k != "hard_right"]
        out["outside_hard_max_m"] = _gap_to_hard(course, s) if s.size else None
    return out


def onset_attribution(course, assist, progress, mask=None) -> dict:
    """When assistance starts at each hard-turn zone, lap by lap.

    A lap's onset at zone ``z`` is the first step on the stretch from the end of the previous
    hard-turn zone (cyclically) to the end of ``z`` where assistance switches on (a run that
    began earlier and spills over the previous zone's end is not an onset); its offset is
    that step's arc length [m] from the start of ``z`` (negative: before the zone).

    Args:
        course: the course (``zone_names``, ``hard``, ``zone_s``, ``zone_before``,
            ``zone_after``, ``line.length``).
        assist: ``(laps, T)`` bool, the assistance flag of every step.
        progress: ``(laps, T)`` arc length along the centreline [m] of every step.
        mask: optional ``(laps, T)`` bool, the steps that count (default: all).

    Returns:
        ``{"laps", "early_laps", "onset_m": stats over every zone and lap, "zones": {name:
        {"laps_with_onset", "early_laps", "onset_m"}}}``; ``early_laps`` counts lap-zone
        pairs whose onset lies before the zone.
    """
    length = course.line.length
    assist = np.atleast_2d(np.asarray(assist, bool))
    s = np.mod(np.atleast_2d(np.asarray(progress, float)), length)
    if mask is not None:
        assist = assist & np.atleast_2d(np.asarray(mask, bool))
    rises = assist & ~np.pad(assist, ((0, 0), (1, 0)))[:, :-1]
    hard = np.flatnonzero(np.asarray(course.hard))
    start, end = _zone_bounds(course)
    zones, pooled = {}, []
    for n, z in enumerate(hard):
        prev_end = end[hard[n - 1]]  # the zone itself when it is the only hard one
        span = np.mod(end[z] - prev_end, length) or length
        on = rises & (np.mod(s - prev_end, length) <= span)
        offsets = np.full(assist.shape[0], np.nan)
        for lap in np.flatnonzero(on.any(axis=1)):
            into = np.mod(s[lap, np.argmax(on[lap])] - start[z], length)
            offsets[lap] = into if into <= end[z] - start[z] else into - length
        pooled.append(offsets)
        zones[course.zone_names[z]] = {
            "laps_with_onset": int(np.isfinite(offsets).sum()),
            "early_laps": int(np.sum(offsets < 0)),
            "onset_m": _stats(offsets),
        }
    pooled = np.concatenate(pooled) if pooled else np.zeros(0)
    return {
        "laps": int(assist.shape[0]),
        "early_laps": int(np.sum(pooled < 0)),
        "onset_m": {k: v for k, v in _stats(pooled).items() if k != "values"},
        "zones": zones,
    }


def _zone_bounds(course) -> tuple[np.ndarray, np.ndarray]:
    """``(start, end)``: every zone's extent along the centreline [m], ``(Z,)`` each."""
    apex = np.asarray(course.zone_s, float)
    return apex - np.asarray(course.zone_before, float), apex + np.asarray(course.zone_after, float)


def _gap_to_hard(course, s) -> float:
    """Largest distance [m] along the centreline from the points ``s`` to a hard-turn zone."""
    length = course.line.length
    hard = np.flatnonzero(np.asarray(course.hard))
    if hard.size == 0:
        return math.inf
    s = np.mod(s, length)[:, None]
    start, end = _zone_bounds(course)
    lo, hi = start[hard], end[hard]
    d_lo = np.mod(lo - s, length)  # ahead of the point to the zone's start
    d_hi = np.mod(s - hi, length)  # behind the point from the zone's end
    return float(np.max(np.min(np.minimum(d_lo, d_hi), axis=1)))


def _machine() -> dict:
    dev = jax.devices()[0]
    return {
        "backend": jax.default_backend(),
        "device": getattr(dev, "device_kind", str(dev)),
        "n_devices": jax.device_count(),
        "cpu": cpu_model(),
        "cpu_count": os.cpu_count(),
        "jax": jax.__version__,
        "python": platform.python_version(),
    }


# ------------------------------------------------------------------------------ the experiment


def run_reproduce(
    config: ReproduceConfig | None = None, progress: ProgressFactory | None = None
) -> ReproduceResult:
    """Run the paper's §5 experiment (see the module docstring); ``progress`` draws bars."""
    from ladjax.sim import cached_env

    cfg = config or ReproduceConfig()
    progress = progress or (lambda desc, total: _NoBar())
    t_start = time.perf_counter()
    timing = {}

    env = cached_env(course=cfg.course_name)
    n_steps = horizon_steps(env, cfg.seconds)
    dt = env.config.control_dt

    # 1. demonstrations ------------------------------------------------------------------
    bar = progress(f"demonstrations ({env.course.name})", 1)
    t0 = time.perf_counter()
    demos, demo_res = record_demonstrations(env, cfg.n_demos, n_steps, cfg.seed)
    from ladjax.sim import lap_times

    demo_laps = np.asarray(lap_times(demo_res.final))[:, 0].astype(float)
    bar.update(1)
    bar.close()
    timing["demonstrations_s"] = time.perf_counter() - t0

    # 2. permutations ----------------------------------------------------------------------
    orders = permutation_orders(cfg.n_demos, cfg.n_permutations, cfg.seed)
    models = {"mixture": cfg.model}
    if cfg.single_expert:
        models["single"] = cfg.model.replace(k_max=1)
    nb = round(cfg.before_s / dt)
    na = round(cfg.after_s / dt)
    runs: dict[str, list[dict]] = {k: [] for k in models}
    t0 = time.perf_counter()
    bar = progress("train/test permutations", len(models) * cfg.n_permutations)
    for name, mcfg in models.items():
        for order in orders:
            runs[name].append(run_permutation(mcfg, demos, order, nb, na))
            bar.update(1)
    bar.close()
    timing["permutations_s"] = time.perf_counter() - t0

    # 3. closed loop ----------------------------------------------------------------------
    t0 = time.perf_counter()
    single_demo_models = [r["first_state"] for r in runs["mixture"]]
    loop_model = cfg.model
    gate = {"assist_max_var": cfg.model.assist_max_var, "quantile": None}
    if cfg.gate_quantile is not None:
        bar = progress("confidence gate from the demonstrations", 1)
        gate = calibrate_gate(cfg.model, demos, orders, single_demo_models, cfg.gate_quantile)
        loop_model = cfg.model.replace(assist_max_var=gate["assist_max_var"])
        bar.update(1)
        bar.close()
    bar = progress("closed-loop laps (4 conditions)", len(CONDITIONS))
    loop = closed_loop(env, loop_model, single_demo_models, cfg.n_laps, n_steps, cfg.seed, bar)
    bar.close()
    timing["closed_loop_s"] = time.perf_counter() - t0
    timing["total_s"] = time.perf_counter() - t_start

    summary = _summarise(cfg, env, demos, demo_laps, runs, loop, orders, nb, na, dt)
    summary["closed_loop"]["gate"] = gate
    summary["timing"] = timing
    summary["machine"] = _machine()
    arrays = _arrays(runs, loop, demos, demo_res, nb, na, dt)
    return ReproduceResult(summary, arrays, env.course)


def _model_summary(runs: list[dict]) -> dict:
    auc_rows = np.stack([r["auc_by_demo"] for r in runs])
    rmse_rows = np.stack([r["rmse_by_demo"] for r in runs])  # (P, N, 2)
    return {
        "when": {
            "auc_test_phase": _stats([r["auc_test"] for r in runs]),
            "auc_train_phase": _stats([r["auc_train"] for r in runs]),
            "auc_end_of_training": _stats(auc_rows[:, -2]),
            "auc_by_demo": _curve(auc_rows),
            "experts": _stats([r["experts_when"] for r in runs]),
        },
        "how": {
            "rmse_test_phase": {
                "linear": _stats([r["rmse_test"][0] for r in runs]),
                "angular": _stats([r["rmse_test"][1] for r in runs]),
            },
            "rmse_train_phase": {
                "linear": _stats([r["rmse_train"][0] for r in runs]),
                "angular": _stats([r["rmse_train"][1] for r in runs]),
            },
            "rmse_by_demo": {
                "linear": _curve(rmse_rows[..., 0]),
                "angular": _curve(rmse_rows[..., 1]),
            },
            "experts": _stats([r["experts_how"] for r in runs]),
        },
    }


def _test_phase_rmse(runs, demos) -> np.ndarray:
    """Test-phase ``(linear, angular)`` RMSE over every ``h = 1`` sample of all permutations."""
    act, tgt, sel = [], [], []
    for r in runs:
        d = demos[r["test_index"]]
        m = np.asarray(d.mask)
        act.append(np.asarray(r["test_outputs"].action))
        tgt.append(np.asarray(d.label.a))
        sel.append(np.asarray(d.label.h) & m)
    return np.asarray(rmse(np.concatenate(act), np.concatenate(tgt), np.concatenate(sel)), float)


def _summarise(cfg, env, demos, demo_laps, runs, loop, orders, nb, na, dt) -> dict:
    course = env.course
    mix = runs["mixture"]
    models = {name: _model_summary(r) for name, r in runs.items()}
    for name, r in runs.items():
        models[name]["how"]["rmse_test_pooled"] = dict(
            zip(("linear", "angular"), _test_phase_rmse(r, demos).tolist(), strict=True)
        )

    # anticipation (Fig. 4c): test phase of the mixture, all onsets of all permutations
    wp = np.concatenate([r["onset_p"] for r in mix])
    wv = np.concatenate([r["onset_var"] for r in mix])
    t = (np.arange(-nb, na + 1) * dt).round(6)
    with _quiet():
        p_mean, v_mean = np.nanmean(wp, axis=0), np.nanmean(wv, axis=0)

    def at(curve, sec):
        i = round(sec / dt) + nb
        return float(curve[i]) if 0 <= i < len(curve) and np.isfinite(curve[i]) else None

    anticipation = {
        "t_s": t.tolist(),
        "p_help_mean": [None if not np.isfinite(x) else float(x) for x in p_mean],
        "action_var_mean": [None if not np.isfinite(x) else float(x) for x in v_mean],
        "n_onsets": int(wp.shape[0]),
        "p_help_at": {f"{s:g}s": at(p_mean, s) for s in (-3.0, -2.0, -1.0, -0.5, 0.0, 1.0)},
        "action_var_at": {f"{s:g}s": at(v_mean, s) for s in (-3.0, -2.0, -1.0, -0.5, 0.0, 1.0)},
    }

    # length-scales (Fig. 6): median over permutations of the usage-weighted means
    names = list(feature_names())
    init_p = cfg.model.params(jnp.float32)
    ls = {
        "features": names,
        "initial": {
            "when": np.exp(np.asarray(init_p.when.kernel.log_lengthscale, float)).tolist(),
            "how": np.exp(np.asarray(init_p.how.kernel.log_lengthscale, float)).tolist(),
        },
    }
    for part in ("when", "how"):
        rows = np.stack([r["lengthscales"][part] for r in mix])
        ls[part] = np.median(rows, axis=0).tolist()
        ls[part + "_ratio"] = (np.median(rows, axis=0) / np.asarray(ls["initial"][part])).tolist()
        order = np.argsort(ls[part + "_ratio"])
        ls[part + "_most_relevant"] = [names[i] for i in order[:4]]

    # closed loop (Fig. 5, Fig. 12)
    lap = {c: _stats(loop[c]["lap_time_s"]) for c in CONDITIONS}
    for c in CONDITIONS:
        lap[c]["completed"] = int(np.isfinite(loop[c]["lap_time_s"]).sum())
        lap[c]["collisions"] = loop[c]["collisions"]
    ks_d, ks_p = ks_2samp(loop["model"]["lap_time_s"], loop["demonstrator"]["lap_time_s"])

    def ratio(a, b):
        x, y = lap[a]["mean"], lap[b]["mean"]
        return x / y if x is not None and y not in (None, 0) else None

    where, onsets = {}, {}
    for c in ("model", "demonstrator"):
        r = loop[c]
        where[c] = zone_attribution(course, r["assist"], r["zone"], r["progress"])
        onsets[c] = onset_attribution(course, r["assist"], r["progress"], r["mask"])
    closed = {
        "lap_time_s": lap,
        "ks_model_vs_demonstrator": {"statistic": ks_d, "p_value": ks_p},
        "speedup_impaired_over_model": ratio("impaired", "model"),
        "model_over_demonstrator": ratio("model", "demonstrator"),
        "model_assistance": where["model"],
        "demonstrator_assistance": where["demonstrator"],
        "model_onset": onsets["model"],
        "demonstrator_onset": onsets["demonstrator"],
        "single_demonstration_models": len(mix),
    }

    h = np.asarray(demos.label.h) & np.asarray(demos.mask)
    summary = {
        "experiment": "Soh & Demiris 2015, §5 simulation (Figs. 4, 5, 6, 12)",
        "course": course.name,
        "config": cfg.as_dict(),
        "n_steps": int(demos.n_steps),
        "permutations": [o.tolist() for o in orders],
        "demonstrations": {
            "n": int(demos.batch_shape[0]),
            "lap_time_s": _stats(demo_laps),
            "steps": np.asarray(demos.mask).sum(axis=1).tolist(),
            "help_steps": h.sum(axis=1).tolist(),
        },
        "when_to_help": {k: v["when"] for k, v in models.items()},
        "how_to_help": {k: v["how"] for k, v in models.items()},
        "anticipation": anticipation,
        "lengthscales": ls,
        "closed_loop": closed,
        "paper": PAPER.get(course.name, {}),
    }
    summary["checks"] = compute_checks(summary)
    return summary


def compute_checks(summary: dict) -> dict:
    """The must-show figures as ``{name: {"ok": bool | None, "value": ..., "what": ...}}``."""
    w = summary["when_to_help"]
    hw = summary["how_to_help"]["mixture"]
    cl = summary["closed_loop"]
    mz = cl["model_assistance"]

    def chk(name, value, ok):
        return {"what": CHECKS[name], "value": value, "ok": None if ok is None else bool(ok)}

    auc_mix = w["mixture"]["auc_test_phase"]["median"]
    auc_one = w.get("single", {}).get("auc_test_phase", {}).get("median")
    experts = w["mixture"]["experts"]["median"]
    ang = hw["rmse_test_pooled"]["angular"]
    mod_dem = cl["model_over_demonstrator"]
    speed = cl["speedup_impaired_over_model"]
    hard = mz["hard_fraction"]

    def ok(v, f):
        return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else f(v)

    return {
        "experts_grown": chk("experts_grown", experts, ok(experts, lambda v: v >= 2)),
        "auc_test": chk("auc_test", auc_mix, ok(auc_mix, lambda v: v >= 0.97)),
        "auc_mixture_vs_single": chk(
            "auc_mixture_vs_single",
            [auc_mix, auc_one],
            None if auc_mix is None or auc_one is None else auc_mix >= auc_one,
        ),
        "rmse_angular": chk("rmse_angular", ang, ok(ang, lambda v: v <= 0.1)),
        "model_vs_demonstrator": chk(
            "model_vs_demonstrator", mod_dem, ok(mod_dem, lambda v: abs(v - 1) <= 0.05)
        ),
        "speedup": chk("speedup", speed, ok(speed, lambda v: v >= 1.25)),
        "assist_in_hard_zones": chk("assist_in_hard_zones", hard, ok(hard, lambda v: v >= 0.9)),
        "no_assist_soft_or_left": chk(
            "no_assist_soft_or_left",
            {"soft_right": mz["soft_right"], "left": mz["left"]},
            mz["soft_right"] == 0 and mz["left"] == 0 if mz["steps"] else None,
        ),
    }


def _arrays(runs, loop, demos, demo_res, nb, na, dt) -> dict:
    mix = runs["mixture"]
    arrays = {
        "onset_t": np.arange(-nb, na + 1) * dt,
        "onset_p": np.concatenate([r["onset_p"] for r in mix]),
        "onset_var": np.concatenate([r["onset_var"] for r in mix]),
        "demo_pose": np.asarray(demo_res.records.pose)[:, : demos.n_steps],
        "demo_assist": np.asarray(demos.label.h) & np.asarray(demos.mask),
        "demo_mask": np.asarray(demos.mask),
    }
    for name, r in runs.items():
        arrays[f"{name}_auc_by_demo"] = np.stack([x["auc_by_demo"] for x in r])
        arrays[f"{name}_rmse_by_demo"] = np.stack([x["rmse_by_demo"] for x in r])
    for c in CONDITIONS:
        for k in ("lap_time_s", "pose", "assist", "mask"):
            arrays[f"{c}_{k}"] = loop[c][k]
    return arrays


# ------------------------------------------------------------------------------ the table


def _fmt(v, spec=".3f", unit=""):
    if v is None:
        return "—"
    if isinstance(v, (list, tuple)):
        return "–".join(_fmt(x, spec) for x in v) + unit
    if isinstance(v, float) and not math.isfinite(v):
        return "—"
    return f"{v:{spec}}{unit}"


def table_rows(summary: dict) -> list[tuple[str, str, str]]:
    """``(quantity, ours, paper)`` rows of the results table."""
    p = summary["paper"]
    w, hw, cl = summary["when_to_help"], summary["how_to_help"], summary["closed_loop"]
    wm = w["mixture"]
    rows = []

    def rng(s, spec=".3f"):
        if s["median"] is None:
            return "—"
        return f"{s['median']:{spec}} [{s['min']:{spec}}, {s['max']:{spec}}]"

    rows.append(
        (
            "When: AUC, test phase (mixture)",
            rng(wm["auc_test_phase"]),
            _fmt(p.get("auc_mixture_test")),
        )
    )
    rows.append(
        (
            "When: AUC, end of training (mixture)",
            rng(wm["auc_end_of_training"]),
            _fmt(p.get("auc_mixture_end_of_training")),
        )
    )
    rows.append(
        (
            "When: AUC, training phase (mixture)",
            rng(wm["auc_train_phase"]),
            _fmt(p.get("auc_mixture_range")),
        )
    )
    if "single" in w:
        rows.append(
            (
                "When: AUC, test phase (single expert)",
                rng(w["single"]["auc_test_phase"]),
                _fmt(p.get("auc_single_test")),
            )
        )
    rows.append(
        ("When: experts grown", rng(wm["experts"], ".0f"), _fmt(p.get("experts_when"), ".0f"))
    )
    rows.append(
        (
            "How: experts grown",
            rng(hw["mixture"]["experts"], ".0f"),
            _fmt(p.get("experts_how"), ".0f"),
        )
    )
    pooled = hw["mixture"]["rmse_test_pooled"]
    rows.append(
        (
            "How: RMSE angular, test, h=1 [rad/s]",
            _fmt(pooled["angular"]),
            "≈" + _fmt(p.get("rmse_angular"), ".2f") if "rmse_angular" in p else "—",
        )
    )
    rows.append(("How: RMSE linear, test, h=1 [m/s]", _fmt(pooled["linear"]), "—"))
    if "single" in hw:
        rows.append(
            (
                "How: RMSE angular, single expert",
                _fmt(hw["single"]["rmse_test_pooled"]["angular"]),
                "—",
            )
        )
    an = summary["anticipation"]
    rows.append(
        (
            "p(h) at -2 s / -0.5 s / onset",
            " / ".join(_fmt(an["p_help_at"].get(k), ".2f") for k in ("-2s", "-0.5s", "0s")),
            "rises",
        )
    )
    rows.append(
        (
            "V[f] at -2 s / -0.5 s / onset",
            " / ".join(_fmt(an["action_var_at"].get(k), ".3f") for k in ("-2s", "-0.5s", "0s")),
            "falls",
        )
    )
    lt = cl["lap_time_s"]
    for c in CONDITIONS:
        s = lt[c]
        ours = "—"
        if s["mean"] is not None:
            ours = f"{s['mean']:.1f} ± {s['std']:.1f} ({s['completed']} laps)"
        rows.append((f"Lap time: {c} [s]", ours, _fmt(p.get("lap_time_s", {}).get(c), ".1f")))
    rows.append(
        (
            "Speed-up impaired / model",
            _fmt(cl["speedup_impaired_over_model"], ".2f"),
            _fmt(p.get("speedup"), ".2f"),
        )
    )
    ks = cl["ks_model_vs_demonstrator"]
    pks = p.get("ks")
    rows.append(
        (
            "KS model vs demonstrator (D, p)",
            f"{_fmt(ks['statistic'], '.2f')}, p = {_fmt(ks['p_value'], '.2f')}",
            f"{pks['statistic']:.2f}, p = {pks['p_value']:.2f}" if pks else "—",
        )
    )
    mz = cl["model_assistance"]
    gap = _fmt(mz.get("outside_hard_max_m"), ".2f")
    if "gate" in cl:
        g = cl["gate"]
        if g["assist_max_var"] is None:
            text = "off (the paper's rule)"
            if g.get("quantile") is not None:
                text = "off (no demonstrated assistance to set it on)"
        elif g.get("quantile") is not None:
            text = (
                f"{g['assist_max_var']:.3f} (the {g['quantile']:.0%} quantile over "
                f"{g['steps']} held-out assisted steps)"
            )
        else:
            text = f"{g['assist_max_var']:.3f} (fixed)"
        rows.append(("Confidence gate, V[f] / sigma_f^2 <", text, "— (not in the paper)"))
    rows.append(
        (
            "Model assistance in hard turns",
            f"{_fmt(mz['hard_fraction'], '.1%')} of {mz['steps']} (soft {mz['soft_right']}, "
            f"left {mz['left']}, none {mz['none']}: <= {gap} m out)",
            "hard turns only",
        )
    )
    if "model_onset" in cl:

        def onset(o):
            st = o["onset_m"]
            if st["median"] is None:
                return "—"
            return f"{st['median']:.2f} [{st['min']:.2f}, {st['max']:.2f}]"

        mo, do = cl["model_onset"], cl["demonstrator_onset"]
        rows.append(
            (
                "Onset into hard zones [m]: model / dem.",
                f"{onset(mo)} ({mo['early_laps']} early) / {onset(do)}",
                "alike (Fig. 12)",
            )
        )
    ls = summary["lengthscales"]
    rows.append(
        (
            "Most relevant (When), Fig. 6",
            ", ".join(ls["when_most_relevant"]),
            "velocities, front-right laser",
        )
    )
    return rows


def format_table(summary: dict) -> str:
    """The results table as text (ours beside the paper's), with the checks below it."""
    rows = [("quantity", "ours", "paper"), *table_rows(summary)]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [f"  {a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
    lines.insert(1, "  " + "-" * (w0 + w1 + 12))
    if summary["paper"].get("source"):
        lines.append(f"  paper: {summary['paper']['source']}")
    lines.append("")
    for _name, c in summary["checks"].items():
        mark = {True: "PASS", False: "FAIL", None: "n/a "}[c["ok"]]
        lines.append(f"  [{mark}] {c['what']}")
    return "\n".join(lines)


def to_jsonable(obj):
    """numpy scalars/arrays and non-finite floats made JSON-safe (NaN -> null)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj
