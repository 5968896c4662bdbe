"""The reproduction's report: summary statistics of the runs, the JSON-ready summary (our
numbers beside the paper's, with the checks), the arrays the figures need, and the results
table as text."""

from __future__ import annotations

import math
import os
import platform

import jax
import jax.numpy as jnp
import numpy as np

from ladjax._platform import cpu_model
from ladjax.data import feature_names, jsonable
from ladjax.experiments.closed_loop import CONDITIONS
from ladjax.experiments.summary_stats import curve, quiet, stats
from ladjax.policy import rmse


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


def machine_info() -> dict:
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


def _model_summary(runs: list[dict]) -> dict:
    auc_rows = np.stack([r["auc_by_demo"] for r in runs])
    rmse_rows = np.stack([r["rmse_by_demo"] for r in runs])  # (P, N, 2)
    return {
        "when": {
            "auc_test_phase": stats([r["auc_test"] for r in runs]),
            "auc_train_phase": stats([r["auc_train"] for r in runs]),
            "auc_end_of_training": stats(auc_rows[:, -2]),
            "auc_by_demo": curve(auc_rows),
            "experts": stats([r["experts_when"] for r in runs]),
        },
        "how": {
            "rmse_test_phase": {
                "linear": stats([r["rmse_test"][0] for r in runs]),
                "angular": stats([r["rmse_test"][1] for r in runs]),
            },
            "rmse_train_phase": {
                "linear": stats([r["rmse_train"][0] for r in runs]),
                "angular": stats([r["rmse_train"][1] for r in runs]),
            },
            "rmse_by_demo": {
                "linear": curve(rmse_rows[..., 0]),
                "angular": curve(rmse_rows[..., 1]),
            },
            "experts": stats([r["experts_how"] for r in runs]),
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


def summarise(cfg, env, demos, demo_laps, runs, loop, orders, nb, na, dt, paper) -> dict:
    """The JSON-ready summary of one configuration's reproduction (``runs``: per model
    kind, one dict a permutation, see :func:`run_dicts`)."""
    from ladjax.experiments.attribution import onset_attribution, zone_attribution
    from ladjax.experiments.checks import compute_checks, ks_2samp, recovered_share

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
    with quiet():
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
    lap = {c: stats(loop[c]["lap_time_s"]) for c in CONDITIONS}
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
        where[c] = zone_attribution(
            course, r["assist"], r["zone"], r["progress"], r.get("user_turn")
        )
        onsets[c] = onset_attribution(course, r["assist"], r["progress"], r["mask"])
    closed = {
        "lap_time_s": lap,
        "ks_model_vs_demonstrator": {"statistic": ks_d, "p_value": ks_p},
        "speedup_impaired_over_model": ratio("impaired", "model"),
        "impairment_recovered": recovered_share(
            lap["baseline"]["mean"], lap["impaired"]["mean"], lap["model"]["mean"]
        ),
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
            "lap_time_s": stats(demo_laps),
            "steps": np.asarray(demos.mask).sum(axis=1).tolist(),
            "help_steps": h.sum(axis=1).tolist(),
        },
        "when_to_help": {k: v["when"] for k, v in models.items()},
        "how_to_help": {k: v["how"] for k, v in models.items()},
        "anticipation": anticipation,
        "lengthscales": ls,
        "closed_loop": closed,
        "paper": paper,
    }
    summary["checks"] = compute_checks(summary)
    return summary


def figure_arrays(runs, loop, demos, demo_res, nb, na, dt) -> dict:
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
        theirs = p.get("lap_time_note", {}).get(c) or _fmt(p.get("lap_time_s", {}).get(c), ".1f")
        rows.append((f"Lap time: {c} [s]", ours, theirs))
    rows.append(
        (
            "Speed-up impaired / model",
            _fmt(cl["speedup_impaired_over_model"], ".2f"),
            _fmt(p.get("speedup"), ".2f"),
        )
    )
    lt_p = p.get("lap_time_s", {})
    paper_share = None
    if {"baseline", "impaired", "model"} <= set(lt_p):
        paper_share = (lt_p["impaired"] - lt_p["model"]) / (lt_p["impaired"] - lt_p["baseline"])
    rows.append(
        (
            "Impairment's lap-time cost won back",
            _fmt(cl.get("impairment_recovered"), ".0%"),
            _fmt(paper_share, ".0%"),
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
                "— (Fig. 12 is §6.3, the real chair)",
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
    """numpy scalars/arrays made plain Python and non-finite floats ``None`` (strict JSON)."""
    return jsonable.to_jsonable(obj, nonfinite="null")


def _lengthscales(log_ls, usage, active) -> dict[str, np.ndarray]:
    """Post-learning length-scales of one mixture: usage-weighted geometric mean over the
    active experts, and the most-used expert's (per feature, in the features' units)."""
    log_ls = np.asarray(log_ls, float)  # (K, d)
    w = np.asarray(usage, float) * np.asarray(active)
    if w.sum() <= 0:
        w = np.asarray(active, float)
    w = w / max(w.sum(), 1e-12)
    return np.exp(w @ log_ls), np.exp(log_ls[int(np.argmax(w))])


class _Outputs:
    """The test phase's outputs of one run (the fields the report reads)."""

    def __init__(self, p_help, action, action_var):
        self.p_help, self.action, self.action_var = p_help, action, action_var


def run_dicts(runs, c: int, demos, orders, nb: int, na: int) -> list[dict]:
    """Configuration ``c`` of :class:`~ladjax.experiments.protocol.Runs` as one dict a
    permutation (the scores, the length-scales and the test phase's onset windows)."""
    out = []
    for p, order in enumerate(np.asarray(orders)):
        test = demos[int(order[-1])]
        tout = _Outputs(runs.test_p_help[c, p], runs.test_action[c, p], runs.test_action_var[c, p])
        wp, wv = _onset_windows(tout, test, nb, na)
        ls = {}
        for part in ("when", "how"):
            ls[part], ls[part + "_top"] = _lengthscales(
                getattr(runs, f"log_lengthscale_{part}")[c, p],
                getattr(runs, f"usage_{part}")[c, p],
                getattr(runs, f"active_{part}")[c, p],
            )
        out.append(
            {
                "auc_by_demo": runs.auc_by_demo[c, p].astype(float),
                "rmse_by_demo": runs.rmse_by_demo[c, p].astype(float),
                "auc_train": float(runs.auc_train[c, p]),
                "rmse_train": runs.rmse_train[c, p].astype(float),
                "auc_test": float(runs.auc_by_demo[c, p, -1]),
                "rmse_test": runs.rmse_by_demo[c, p, -1].astype(float),
                "experts_when": int(runs.experts_when[c, p]),
                "experts_how": int(runs.experts_how[c, p]),
                "lengthscales": ls,
                "onset_p": wp,
                "onset_var": wv,
                "test_outputs": tout,
                "test_index": int(order[-1]),
            }
        )
    return out
