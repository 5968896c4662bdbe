"""Pieces shared by the beyond-the-paper experiments: recording, train/test, closed loop,
and the closed-loop metrics (lap time, user authority, jerk, where assistance went).

They build on the §5 protocol's own pieces (:mod:`ladjax.experiments.reproduce`), so a number
here and the reproduction's are computed the same way.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ladjax.experiments.report import machine_info
from ladjax.experiments.reproduce import (
    horizon_steps,
    record_demonstrations,
    to_jsonable,
    zone_attribution,
)
from ladjax.policy import LADConfig, auc, count_experts, init, replay, rmse
from ladjax.policy.blend import blend_hook, blended_step

MODEL_SEED_OFFSET = 4
"""The closed loop's impaired drivers use ``key(seed + 4)``, the key of the reproduction's
``model`` condition, so every policy here drives the same laps as ``ladjax reproduce``."""


class NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def no_progress(desc: str, total: int) -> NoBar:
    return NoBar()


@dataclasses.dataclass
class Course:
    """One course's environment, horizon and recorded demonstrations."""

    name: str
    env: Any
    n_steps: int
    demos: Any
    rollout: Any
    demo_laps: np.ndarray


def record(course: str, n_demos: int, seed: int, seconds: float | None = None) -> Course:
    """``n_demos`` demonstrator-assisted laps of ``course`` (as ``ladjax reproduce`` does)."""
    from ladjax.sim import cached_env, lap_times

    env = cached_env(course=course)
    n_steps = horizon_steps(env, seconds)
    demos, res = record_demonstrations(env, n_demos, n_steps, seed)
    laps = np.asarray(lap_times(res.final))[:, 0].astype(float)
    return Course(env.course.name, env, n_steps, demos, res, laps)


def fresh(cfg: LADConfig):
    return init(cfg, cfg.params(jnp.float32))


def stack(demos_list):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *demos_list)


def with_labels(demos, label):
    """``demos`` with its labels replaced (same observations, mask and time)."""
    return dataclasses.replace(demos, label=label)


def score(out, demo) -> tuple[float, np.ndarray]:
    """``(AUC of p(h) against the demo's h, (linear, angular) RMSE over its h = 1 steps)``;
    works for one ``(T,)`` or a batch ``(N, T)`` of demonstrations (pooled)."""
    m = np.asarray(demo.mask).reshape(-1)
    h = np.asarray(demo.label.h).reshape(-1) & m
    p = np.asarray(out.p_help).reshape(-1)
    a = float(auc(p, h, m))
    act = np.asarray(out.action).reshape(-1, 2)
    tgt = np.asarray(demo.label.a).reshape(-1, 2)
    r = np.asarray(rmse(act, tgt, h), float)
    return a, r


def train(cfg: LADConfig, train_demos: list, state=None):
    """Prequential training over ``train_demos`` in order; ``(final, after_first)`` states."""
    state = fresh(cfg) if state is None else state
    first = None
    for d in train_demos:
        state, _ = replay(cfg, state, d, learn=True)
        first = state if first is None else first
    return state, first


def test_scores(cfg: LADConfig, state, demo) -> dict:
    """Test-mode AUC and RMSE of ``state`` on ``demo`` (its own labels), and the outputs."""
    _, out = replay(cfg, state, demo, learn=False)
    a, r = score(out, demo)
    n_when, n_how = (int(c) for c in count_experts(state))
    return {
        "auc": a,
        "rmse_linear": float(r[0]),
        "rmse_angular": float(r[1]),
        "experts_when": n_when,
        "experts_how": n_how,
        "outputs": out,
    }


def stack_states(states, n: int, cfg: LADConfig):
    """Episode ``i`` gets ``states[i % len(states)]``, with an empty window (a new drive)."""
    from ladjax.data.window import window_init

    fresh_w = window_init(cfg.tau, cfg.dim, states[0].w_h.dtype)
    states = [s._replace(window=fresh_w) for s in states]
    pick = [states[i % len(states)] for i in range(n)]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *pick)


def drive(course: Course, cfg: LADConfig, models, mapping: str, n_laps: int, seed: int) -> dict:
    """Closed-loop laps of the impaired driver with the learned model blended in by
    ``mapping`` (``"switch"`` is the paper's policy); lap ``i`` uses ``models[i % len]``.

    Returns the rollout's records as numpy arrays with ``lam``: each step's assistance
    weight, recomputed by replaying each lap's observations through its own model in test
    mode (the closed-loop model does not learn, so its outputs depend only on the window).
    """
    from ladjax.sim import batched_rollout, lap_times, randomized_params, to_demonstration

    params = randomized_params(jax.random.key(seed + MODEL_SEED_OFFSET), n_laps, "impaired")
    states = stack_states(models, n_laps, cfg)
    hook = _hook(cfg, mapping)
    res = batched_rollout(
        course.env,
        params,
        course.n_steps,
        assist=hook,
        assist_state=states,
        assist_state_batched=True,
    )
    demo = to_demonstration(course.env, res, "assisted")
    mask = np.asarray(demo.mask)
    lam = np.asarray(_weights(cfg, mapping, states, res.records.observation))
    lam = np.where(mask, lam, 0.0)
    return {
        "lap_time_s": np.asarray(lap_times(res.final))[:, 0].astype(float),
        "collisions": int(np.asarray(res.final.collisions).sum()),
        "pose": np.asarray(res.records.pose),
        "assist": np.asarray(res.records.label.h) & mask,
        "lam": lam,
        "user": np.asarray(res.records.observation.user.command),
        "executed": np.asarray(res.records.executed),
        "zone": np.asarray(res.records.zone),
        "progress": np.asarray(res.records.progress),
        "mask": mask,
    }


@functools.partial(jax.jit, static_argnums=(0, 1))
def _weights(cfg, mapping, states, observations):
    """``(B, T)`` assistance weights of each lap's observations under its own model, in test
    mode: what the closed-loop hook computed (the model does not learn in closed loop)."""

    def one(state, obs):
        def body(s, o):
            s, out = blended_step(cfg, mapping, s, o)
            return s, out.lam

        return jax.lax.scan(body, state, obs)[1]

    return jax.vmap(one)(states, observations)


_HOOKS: dict = {}


def _hook(cfg, mapping):
    """One hook object per ``(config, mapping)``, so the jitted rollout compiles once."""
    key = (cfg, mapping)
    if key not in _HOOKS:
        _HOOKS[key] = blend_hook(cfg, mapping)
    return _HOOKS[key]


def rms_jerk(executed, mask, dt: float) -> dict:
    """RMS of the second difference of the executed command over ``dt^2``: the jerk of the
    commanded motion, ``(linear [m/s^3], angular [rad/s^3])``, over interior real steps."""
    e = np.asarray(executed, float)
    m = np.asarray(mask, bool)
    j = (e[:, 2:] - 2 * e[:, 1:-1] + e[:, :-2]) / dt**2
    ok = m[:, 2:] & m[:, 1:-1] & m[:, :-2]
    jj = j[ok]
    if jj.size == 0:
        return {"linear": None, "angular": None}
    r = np.sqrt(np.mean(jj**2, axis=0))
    return {"linear": float(r[0]), "angular": float(r[1])}


def closed_loop_metrics(course: Course, loop: dict) -> dict:
    """Lap time, user authority, RMS jerk and where assistance went, for one policy."""
    lam, mask = loop["lam"], loop["mask"]
    kinds = np.array([*course.env.course.zone_kinds, "none"])
    z = loop["zone"]
    k = kinds[np.where(z < 0, len(kinds) - 1, z)]
    total = float(lam[mask].sum())
    by_kind = {
        kind: float(lam[mask & (k == kind)].sum())
        for kind in ("hard_right", "soft_right", "left", "none")
    }
    laps = loop["lap_time_s"]
    dem = float(np.nanmean(course.demo_laps))
    mean_lap = float(np.nanmean(laps)) if np.isfinite(laps).any() else None
    return {
        "lap_time_s": {**stats(laps), "completed": int(np.isfinite(laps).sum())},
        "over_demonstrator": None if mean_lap is None else mean_lap / dem,
        "collisions": loop["collisions"],
        "user_authority": float(np.mean(1.0 - lam[mask])),
        "rms_jerk": rms_jerk(loop["executed"], mask, course.env.config.control_dt),
        "assistance_mass": total,
        "assistance_by_zone": by_kind,
        "assistance_outside_hard": None if total == 0 else 1.0 - by_kind["hard_right"] / total,
        "steps_assisted": zone_attribution(
            course.env.course, loop["assist"], loop["zone"], loop["progress"]
        ),
    }


def machine() -> dict:
    """Where a run ran: backend, device, CPU and versions."""
    return machine_info()


def stats(values) -> dict:
    """Median, quartiles, range, mean and spread of the finite values, and the values."""
    v = np.asarray(values, float).ravel()
    ok = v[np.isfinite(v)]
    out = {"values": [float(x) if np.isfinite(x) else None for x in v]}
    keys = ("median", "q25", "q75", "min", "max", "mean", "std")
    if ok.size == 0:
        return {**out, **dict.fromkeys(keys)}
    got = (np.median(ok), *np.percentile(ok, [25, 75]), ok.min(), ok.max(), ok.mean(), ok.std())
    return {**out, **{k: float(x) for k, x in zip(keys, got, strict=True)}}


def write_json(path: Path, summary: dict, overwrite: bool) -> Path:
    """Write ``summary`` as JSON; an existing file is an error unless ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path}: exists; pass --overwrite to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_jsonable(summary), indent=2))
    return path


def fmt(v, spec=".3f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f"{v:{spec}}"


def ruled(head: str) -> list[str]:
    """A table's first lines: ``head`` and a rule under it (both indented two spaces)."""
    return [head, "  " + "-" * (len(head) - 2)]


def lap_cell(lap_time: dict) -> str:
    """A lap-time cell, ``mean ± std`` [s], from :func:`stats` of lap times (``—``: no lap)."""
    if lap_time["mean"] is None:
        return "—"
    return f"{lap_time['mean']:.1f} ± {lap_time['std']:.1f}"


def assisted_cells(steps_assisted: dict) -> str:
    """The ``in hard`` and ``soft/left/none`` cells of :func:`closed_loop_metrics`'s
    ``steps_assisted``: the fraction of assisted steps in hard right turns, then the counts
    of assisted steps elsewhere."""
    za = steps_assisted
    return f"{fmt(za['hard_fraction'], '.1%'):>8} {za['soft_right']:>5}/{za['left']}/{za['none']}"
