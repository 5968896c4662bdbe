"""A study: the whole §5 experiment over many configurations.

Each configuration is a :class:`~ladjax.experiments.reproduce.ReproduceConfig` whose model
differs from the study's base in traced :class:`~ladjax.policy.LADConfig` fields (``w_h``,
``when_w_gen``, ``how_l_user`` ... :data:`ladjax.policy.TRACED_FIELDS`) and whose simulated
driver and demonstrator may differ in :data:`SIM_FIELDS`. For every configuration the study
runs what ``ladjax reproduce`` runs (demonstrations, train/test over the permutations, the
confidence gate, closed-loop laps, attribution and the eight checks) and writes one row of
every metric and check: ``ladjax reproduce`` is the one-configuration study.

**One program per shape.** Configurations that share the simulator settings share the
demonstrations; their train/test runs are one :func:`~ladjax.experiments.protocol.run_protocol`
call a chunk (every permutation of every configuration in the chunk at once) and their
``model`` laps one batched rollout; the three conditions without a model are one rollout a
simulator setting. Chunks are of one size (the last padded), so they share their compiles.

**Resuming.** Each finished chunk is written to ``chunks/`` in the output folder with the
study's signature (everything that sets its numbers); a study started again with the same
settings loads those chunks and runs only the rest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ladjax.experiments.closed_loop import CONDITIONS, calibrate_gates, closed_loop
from ladjax.experiments.protocol import permutation_orders, pick, run_protocol, stack_params
from ladjax.experiments.report import machine_info, run_dicts, summarise, to_jsonable
from ladjax.experiments.reproduce import (
    PAPER,
    ReproduceConfig,
    horizon_steps,
    record_demonstrations,
)
from ladjax.policy import TRACED_FIELDS, LADConfig

SIM_FIELDS = {
    "clamp": "the impairment's right-turn limit [rad/s] (paper: 0.15)",
    "omega_max": "the driver's top turn rate [rad/s] (0.5)",
    "onset_low": "the demonstrator's shortest reaction delay [s] (0.2)",
    "onset_high": "the demonstrator's longest reaction delay [s] (0.8)",
}
"""The simulated driver's and demonstrator's settings a study can vary."""

_SIM_DEFAULTS = {"clamp": 0.15, "omega_max": 0.5, "onset_low": 0.2, "onset_high": 0.8}


def check_fields(names) -> None:
    """A ``ValueError`` naming any field that is neither traced nor a simulator setting."""
    bad = sorted(set(names) - set(TRACED_FIELDS) - set(SIM_FIELDS))
    if bad:
        raise ValueError(
            f"{', '.join(bad)}: not a field a study can vary; expected a traced LADConfig "
            f"field ({', '.join(TRACED_FIELDS)}) or a simulator setting "
            f"({', '.join(SIM_FIELDS)})"
        )


def grid_values(axes: Mapping[str, Sequence[float]]) -> list[dict[str, float]]:
    """The Cartesian product of ``{field: values}`` as one dict a configuration."""
    check_fields(axes)
    names = list(axes)
    for n in names:
        if len(axes[n]) == 0:
            raise ValueError(f"{n}: expected at least one value")
    return [
        dict(zip(names, map(float, combo), strict=True))
        for combo in itertools.product(*(axes[n] for n in names))
    ]


def random_values(
    ranges: Mapping[str, tuple[float, float]], n: int, seed: int
) -> list[dict[str, float]]:
    """``n`` configurations drawn uniformly from ``{field: (low, high)}`` (seeded)."""
    check_fields(ranges)
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n: expected a number of configurations >= 1, got {n!r}")
    rng = np.random.default_rng(seed)
    cols = {k: rng.uniform(lo, hi, size=n) for k, (lo, hi) in ranges.items()}
    return [{k: float(v[i]) for k, v in cols.items()} for i in range(n)]


def _sim_of(values: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
    """The simulator settings of a configuration (defaults filled in), hashable."""
    return tuple((k, float(values.get(k, _SIM_DEFAULTS[k]))) for k in SIM_FIELDS)


def _driver_kwargs(sim: tuple[tuple[str, float], ...]) -> dict:
    s = dict(sim)
    if s["onset_low"] > s["onset_high"]:
        raise ValueError(
            f"onset_low, onset_high: expected low <= high [s], got {s['onset_low']} > "
            f"{s['onset_high']}"
        )
    return {
        "clamp": s["clamp"],
        "omega_max": s["omega_max"],
        "onset": (s["onset_low"], s["onset_high"]),
    }


def model_of(base: LADConfig, values: Mapping[str, float]) -> LADConfig:
    """The model config of one configuration: ``base`` with its traced fields changed."""
    return base.replace(**{k: v for k, v in values.items() if k in TRACED_FIELDS})


@dataclasses.dataclass(frozen=True)
class StudyResult:
    """What :func:`run_study` returns.

    Attributes:
        rows: one JSON-ready dict a configuration (its swept values, every metric and
            every check; see :func:`row_of`).
        fields: the swept fields, in order.
        summaries: the full reproduction summary of each configuration (``None`` for rows
            loaded from a finished chunk).
        timing: seconds per stage and in total; ``chunks_run`` and ``chunks_loaded``.
    """

    rows: list[dict]
    fields: list[str]
    summaries: list[dict | None]
    timing: dict


def row_of(values: Mapping[str, float], summary: dict) -> dict:
    """One table row from a configuration's reproduction summary."""
    w = summary["when_to_help"]
    hw = summary["how_to_help"]
    cl = summary["closed_loop"]
    lap = cl["lap_time_s"]
    mz = cl["model_assistance"]
    row: dict[str, Any] = dict(values)
    row.update(
        auc_test=w["mixture"]["auc_test_phase"]["median"],
        auc_test_single=w.get("single", {}).get("auc_test_phase", {}).get("median"),
        auc_train=w["mixture"]["auc_train_phase"]["median"],
        experts_when=w["mixture"]["experts"]["median"],
        experts_how=hw["mixture"]["experts"]["median"],
        rmse_angular=hw["mixture"]["rmse_test_pooled"]["angular"],
        rmse_linear=hw["mixture"]["rmse_test_pooled"]["linear"],
        gate=cl["gate"]["assist_max_var"],
    )
    for c in CONDITIONS:
        row[f"lap_{c}_s"] = lap[c]["mean"]
        row[f"lap_{c}_std_s"] = lap[c]["std"]
        row[f"laps_{c}_completed"] = lap[c]["completed"]
    row.update(
        speedup=cl["speedup_impaired_over_model"],
        impairment_recovered=cl["impairment_recovered"],
        model_over_demonstrator=cl["model_over_demonstrator"],
        ks_statistic=cl["ks_model_vs_demonstrator"]["statistic"],
        ks_p_value=cl["ks_model_vs_demonstrator"]["p_value"],
        assist_steps=mz["steps"],
        assist_hard_fraction=mz["hard_fraction"],
        assist_hard_right=mz["hard_right"],
        assist_soft_right=mz["soft_right"],
        assist_left=mz["left"],
        assist_left_turning_user=mz["left_turning_user"],
        assist_outside_zones=mz["none"],
        onset_median_m=cl["model_onset"]["onset_m"]["median"],
        early_onsets=cl["model_onset"]["early_laps"],
    )
    checks = summary["checks"]
    for name, c in checks.items():
        row[f"check_{name}"] = c["ok"]
    row["checks_passed"] = sum(c["ok"] is True for c in checks.values())
    return to_jsonable(row)


def signature(base: ReproduceConfig, values: Sequence[Mapping[str, float]], chunk: int) -> str:
    """A hash of everything that sets a study's numbers (its chunk files carry it)."""
    text = json.dumps(
        {"base": to_jsonable(base.as_dict()), "values": list(values), "chunk": chunk},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def default_chunk(base: ReproduceConfig, n_configs: int, device=None) -> int:
    """Configurations a train/test call holds at once: as many as fit in a third of the
    device's memory (a quarter of the host's on a CPU, 4 GiB where it cannot be read), at
    about four model states per run (the model, the one after the first demonstration that
    the closed loop drives, and the step's temporaries) and ``n_permutations`` runs a
    configuration."""
    from ladjax.policy import init

    device = device or jax.devices()[0]
    params = base.model.params(jnp.float32)
    state = jax.eval_shape(lambda p: init(base.model, p), params)
    per_run = sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(state))
    per_config = 4 * per_run * base.n_permutations
    stats = device.memory_stats() if hasattr(device, "memory_stats") else None
    if stats and stats.get("bytes_limit"):
        budget = stats["bytes_limit"] / 3
    else:
        try:
            budget = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 4
        except (ValueError, OSError, AttributeError):
            budget = 4 * 2**30
    return int(max(1, min(n_configs, budget // per_config)))


def _chunk_path(folder: Path, sig: str, group: int, part: int) -> Path:
    return folder / f"chunk-{sig}-g{group:03d}-{part:05d}.json"


def run_study(
    base: ReproduceConfig,
    values: Sequence[Mapping[str, float]],
    *,
    chunk: int | None = None,
    folder: str | os.PathLike | None = None,
    progress: Callable[[str, int], Any] | None = None,
    perm_axis: str = "auto",
    keep_summaries: bool = True,
    on_chunk: Callable[[list[int], list[dict]], None] | None = None,
) -> StudyResult:
    """Run the experiment of ``base`` for every configuration of ``values``.

    Args:
        base: the study's settings (course, sizes, seed, the base model, the gate).
        values: one ``{field: value}`` a configuration (:func:`grid_values`,
            :func:`random_values`); fields as :func:`check_fields` allows.
        chunk: configurations a train/test call (default: :func:`default_chunk`, from the
            device's memory); every call of a setting has this size, the last padded.
        folder: where finished chunks are kept (``chunks/`` inside it) and resumed from;
            ``None``: nowhere.
        progress: ``progress(description, total) -> bar`` (``update``/``close``), e.g. tqdm.
        perm_axis: the permutations' layout (:mod:`ladjax.experiments.protocol`).
        keep_summaries: keep each configuration's full summary (the report of
            ``ladjax reproduce``) in the result.
        on_chunk: called with the indices and rows of every chunk as it finishes.

    Returns:
        A :class:`StudyResult`, rows in the order of ``values``.
    """
    from ladjax.sim import cached_env, lap_times

    values = [dict(v) for v in values]
    if not values:
        raise ValueError("values: expected at least one configuration")
    fields = list(dict.fromkeys(k for v in values for k in v))
    check_fields(fields)
    if chunk is not None and (not isinstance(chunk, int) or chunk < 1):
        raise ValueError(f"chunk: expected a number of configurations >= 1, got {chunk!r}")
    if base.model.assist_max_var is not None and base.gate_quantile is not None:
        raise ValueError("base: a fixed gate needs gate_quantile=None")
    progress = progress or (lambda desc, total: _Quiet())
    # the chunk size is part of the signature: it changes the float reductions' batching
    chunk = chunk or default_chunk(base, len(values))
    sig = signature(base, values, chunk)
    chunk_dir = None if folder is None else Path(folder) / "chunks"
    if chunk_dir is not None:
        chunk_dir.mkdir(parents=True, exist_ok=True)

    t_start = time.perf_counter()
    timing = {"demonstrations_s": 0.0, "protocol_s": 0.0, "closed_loop_s": 0.0, "report_s": 0.0}
    env = cached_env(course=base.course_name)
    n_steps = horizon_steps(env, base.seconds)
    dt = env.config.control_dt
    nb, na = round(base.before_s / dt), round(base.after_s / dt)
    orders = permutation_orders(base.n_demos, base.n_permutations, base.seed)
    order_arr = np.stack(orders)
    paper = PAPER.get(env.course.name, {})

    groups: dict[tuple, list[int]] = {}
    for i, v in enumerate(values):
        groups.setdefault(_sim_of(v), []).append(i)

    rows: list[dict | None] = [None] * len(values)
    summaries: list[dict | None] = [None] * len(values)
    run_chunks = loaded = 0
    for g, (sim, idx) in enumerate(groups.items()):
        size = min(chunk or len(idx), len(idx))
        parts = [idx[lo : lo + size] for lo in range(0, len(idx), size)]
        todo = []
        for k, part in enumerate(parts):
            path = None if chunk_dir is None else _chunk_path(chunk_dir, sig, g, k)
            if path is not None and path.exists():
                got = json.loads(path.read_text())
                if got.get("signature") == sig and got.get("indices") == part:
                    for i, r in zip(part, got["rows"], strict=True):
                        rows[i] = r
                    loaded += 1
                    continue
            todo.append((k, part, path))
        if not todo:
            continue
        driver = _driver_kwargs(sim)
        t0 = time.perf_counter()
        demos, demo_res = record_demonstrations(env, base.n_demos, n_steps, base.seed, **driver)
        demo_laps = np.asarray(lap_times(demo_res.final))[:, 0].astype(float)
        plain = closed_loop(
            env,
            base.model,
            None,
            base.n_laps,
            n_steps,
            base.seed,
            conditions=[c for c in CONDITIONS if c != "model"],
            driver=driver,
        )
        timing["demonstrations_s"] += time.perf_counter() - t0
        bar = progress(f"study: {len(idx)} configurations, {len(parts)} chunks", len(todo))
        for _k, part, path in todo:
            pad = part + [part[-1]] * (size - len(part))
            models = [model_of(base.model, values[i]) for i in pad]
            t0 = time.perf_counter()
            result = _chunk(base, models, demos, order_arr, perm_axis)
            timing["protocol_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            gates = [g["assist_max_var"] for g in result["gates"]]
            loop = closed_loop(
                env,
                base.model,
                result["mixture"].first,
                base.n_laps,
                n_steps,
                base.seed,
                conditions=("model",),
                gates=gates,
                driver=driver,
            )["model"]
            timing["closed_loop_s"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            chunk_rows = []
            for j, i in enumerate(part):
                cfg_i = base.replace(model=models[j])
                summary = _summary_of(
                    cfg_i, env, demos, demo_laps, result, j, plain, loop, orders, nb, na, dt, paper
                )
                rows[i] = row_of(values[i], summary)
                chunk_rows.append(rows[i])
                if keep_summaries:
                    summaries[i] = summary
            timing["report_s"] += time.perf_counter() - t0
            if path is not None:
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps({"signature": sig, "indices": part, "rows": chunk_rows}))
                os.replace(tmp, path)
            if on_chunk is not None:
                on_chunk(part, chunk_rows)
            run_chunks += 1
            bar.update(1)
        bar.close()
    timing["total_s"] = time.perf_counter() - t_start
    timing["chunk"] = chunk
    timing["chunks_run"] = run_chunks
    timing["chunks_loaded"] = loaded
    return StudyResult(rows=rows, fields=fields, summaries=summaries, timing=timing)


class _Quiet:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def _chunk(base: ReproduceConfig, models: list[LADConfig], demos, orders, perm_axis) -> dict:
    """Train/test runs of one chunk (both model kinds) and its configurations' gates."""
    mixture = base.model
    params = stack_params(models, jnp.float32)
    out = {
        "mixture": run_protocol(
            mixture,
            params,
            demos,
            orders,
            perm_axis=perm_axis,
            held_out=base.gate_quantile is not None,
            keep_first=True,
        )
    }
    if base.single_expert:
        single = mixture.replace(k_max=1)
        out["single"] = run_protocol(
            single, params, demos, orders, perm_axis=perm_axis, held_out=False, keep_first=False
        )
    if base.gate_quantile is not None:
        amp = [m.how.amplitude for m in models]
        out["gates"] = calibrate_gates(
            out["mixture"].held_action_var, demos, orders, amp, base.gate_quantile
        )
    else:
        g = base.model.assist_max_var
        out["gates"] = [{"assist_max_var": g, "quantile": None} for _ in models]
    return out


def _summary_of(cfg, env, demos, demo_laps, result, j, plain, loop, orders, nb, na, dt, paper):
    """Configuration ``j`` of a chunk as the summary ``ladjax reproduce`` writes."""
    kinds = [name for name in result if name != "gates"]
    runs = {name: run_dicts(result[name], j, demos, orders, nb, na) for name in kinds}
    one = {k: v if np.ndim(v) == 0 else v[j] for k, v in loop.items()}
    one["collisions"] = int(np.asarray(loop["collisions"])[j])
    full = dict(plain)
    full["model"] = one
    summary = summarise(cfg, env, demos, demo_laps, runs, full, orders, nb, na, dt, paper)
    summary["closed_loop"]["gate"] = result["gates"][j]
    return summary


# ------------------------------------------------------------------------------ outputs


def write_table(rows: Sequence[dict], fields: Sequence[str], folder: Path) -> list[Path]:
    """``study.csv`` and ``study.json``: one row a configuration (``csv``/``json``)."""
    import csv

    folder = Path(folder)
    keys = list(fields) + [k for k in (rows[0] if rows else {}) if k not in fields]
    csv_path, json_path = folder / "study.csv", folder / "study.json"
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        for r in rows:
            w.writerow({k: "" if r.get(k) is None else r.get(k) for k in keys})
    json_path.write_text(json.dumps({"fields": list(fields), "rows": list(rows)}, indent=1))
    return [csv_path, json_path]


RANKING = ("checks_passed", "impairment_recovered", "auc_test")
"""How :func:`best_rows` ranks configurations: most checks passed, then the largest share of
the impairment's lap-time cost won back, then the highest test AUC."""


def best_rows(rows: Sequence[dict], n: int) -> list[int]:
    """Indices of the ``n`` best rows by :data:`RANKING` (missing values rank last)."""

    def key(i):
        r = rows[i]
        return tuple(-(r.get(k) if r.get(k) is not None else -math.inf) for k in RANKING)

    return sorted(range(len(rows)), key=key)[:n]


def save_best_models(
    base: ReproduceConfig,
    values: Sequence[Mapping[str, float]],
    rows,
    n: int,
    folder: Path,
    chunk: int | None = None,
) -> list[Path]:
    """Save the ``n`` best configurations' closed-loop models (``best-<rank>.npz``, loadable
    by ``ladjax run --model``): the model of permutation 0 after its first demonstration,
    with the configuration's gate as its ``assist_max_var``. Their train/test runs are run
    again (one call, padded to ``chunk`` configurations so that it reuses the study's
    compiled program), as finished chunks keep no models."""
    from ladjax.policy import save_model
    from ladjax.sim import cached_env

    picks = best_rows(rows, n)
    if not picks:
        return []
    env = cached_env(course=base.course_name)
    n_steps = horizon_steps(env, base.seconds)
    paths = []
    by_sim: dict[tuple, list[int]] = {}
    for i in picks:
        by_sim.setdefault(_sim_of(values[i]), []).append(i)
    orders = np.stack(permutation_orders(base.n_demos, base.n_permutations, base.seed))
    for sim, idx in by_sim.items():
        demos, _ = record_demonstrations(
            env, base.n_demos, n_steps, base.seed, **_driver_kwargs(sim)
        )
        models = [model_of(base.model, values[i]) for i in idx]
        pad = models + [models[-1]] * max(0, (chunk or 0) - len(models))
        runs = run_protocol(
            base.model,
            stack_params(pad, jnp.float32),
            demos,
            orders,
            held_out=base.gate_quantile is not None,
        )
        for j, i in enumerate(idx):
            gate = rows[i].get("gate")
            cfg = models[j].replace(assist_max_var=gate)
            state = pick(runs.first, j, 0)
            state = jax.tree_util.tree_map(np.asarray, state)
            path = Path(folder) / f"best-{picks.index(i) + 1}.npz"
            save_model(path, cfg, jax.tree_util.tree_map(jnp.asarray, state))
            paths.append(path)
    return sorted(paths)


def write_figures(rows: Sequence[dict], fields: Sequence[str], folder: Path) -> list[Path]:
    """Heat maps over the first two swept fields (lap time, test AUC, share of assistance
    in hard-turn zones, assistance steps on soft or left turns) and a Pareto plot of the
    model's lap time against its assistance steps (needs matplotlib)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    paths = []
    metrics = [
        ("lap_model_s", "model-assisted lap [s]"),
        ("auc_test", "test AUC (mixture)"),
        ("assist_hard_fraction", "share of assistance in hard turns"),
        ("soft_or_left", "assistance steps on soft or left turns"),
    ]
    for r in rows:
        s, lft = r.get("assist_soft_right"), r.get("assist_left")
        r.setdefault("soft_or_left", None if s is None or lft is None else s + lft)
    num = [f for f in fields if len({r.get(f) for r in rows}) > 1]
    if len(num) >= 2:
        fx, fy = num[0], num[1]
        xs = sorted({r[fx] for r in rows})
        ys = sorted({r[fy] for r in rows})
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.8))
        for ax, (m, label) in zip(axes, metrics, strict=True):
            grid = np.full((len(ys), len(xs)), np.nan)
            count = np.zeros_like(grid)
            for r in rows:
                v = r.get(m)
                if v is None:
                    continue
                iy, ix = ys.index(r[fy]), xs.index(r[fx])
                grid[iy, ix] = np.nansum([grid[iy, ix] * count[iy, ix], v]) / (count[iy, ix] + 1)
                count[iy, ix] += 1
            im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{x:.3g}" for x in xs], rotation=60, fontsize=7)
            ax.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys], fontsize=7)
            ax.set_xlabel(fx)
            ax.set_ylabel(fy)
            ax.set_title(label, fontsize=9)
            fig.colorbar(im, ax=ax, shrink=0.8)
        fig.tight_layout()
        path = folder / f"study_heatmaps_{fx}_{fy}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    elif len(num) == 1:
        fx = num[0]
        fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4))
        order = sorted(range(len(rows)), key=lambda i: rows[i][fx])
        for ax, (m, label) in zip(axes, metrics, strict=True):
            ax.plot(
                [rows[i][fx] for i in order],
                [np.nan if rows[i].get(m) is None else rows[i][m] for i in order],
                "o-",
            )
            ax.set_xlabel(fx)
            ax.set_title(label, fontsize=9)
        fig.tight_layout()
        path = folder / f"study_{fx}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    # Pareto: lap time against assistance steps (fewer takeovers, faster laps)
    pts = [
        (r["assist_steps"], r["lap_model_s"], i)
        for i, r in enumerate(rows)
        if r.get("assist_steps") is not None and r.get("lap_model_s") is not None
    ]
    fig, ax = plt.subplots(figsize=(5.2, 4.2))
    if pts:
        a = np.asarray([(x, y) for x, y, _ in pts], float)
        ok = np.asarray([rows[i].get("checks_passed", 0) == 8 for _, _, i in pts])
        ax.scatter(a[~ok, 0], a[~ok, 1], s=12, c="0.6", label="some check fails")
        ax.scatter(a[ok, 0], a[ok, 1], s=14, c="C0", label="all eight checks pass")
        front = pareto_front(a)
        f = a[front][np.argsort(a[front, 0])]
        ax.plot(f[:, 0], f[:, 1], "C3-", lw=1.2, label="Pareto front")
        ax.legend(fontsize=8)
    ax.set_xlabel("model assistance steps, all laps")
    ax.set_ylabel("model-assisted lap [s]")
    ax.set_title("Lap time against assistance", fontsize=10)
    fig.tight_layout()
    path = folder / "study_pareto.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    paths.append(path)
    return paths


def pareto_front(points) -> np.ndarray:
    """Indices of the points ``(n, 2)`` not dominated when both coordinates are minimised."""
    p = np.asarray(points, float)
    keep = []
    for i in range(len(p)):
        dominated = np.any(np.all(p <= p[i], axis=1) & np.any(p < p[i], axis=1))
        if not dominated:
            keep.append(i)
    return np.asarray(keep, int)


def machine() -> dict:
    """The machine the study ran on (for its JSON)."""
    return machine_info()


__all__ = [
    "SIM_FIELDS",
    "StudyResult",
    "best_rows",
    "check_fields",
    "grid_values",
    "machine",
    "pareto_front",
    "random_values",
    "row_of",
    "run_study",
    "save_best_models",
    "signature",
    "write_figures",
    "write_table",
]
