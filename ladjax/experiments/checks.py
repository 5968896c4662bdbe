"""The reproduction's must-show figures as computed (never asserted) checks, and the
two-sample test of the lap times.

The checks carry over to any course: the lap-time check asks what share of the impairment's
cost (impaired lap minus unimpaired lap) the model wins back, rather than a fixed speed-up,
which a course with a small impairment cost could not show even with a perfect model.
"""

from __future__ import annotations

import math

import numpy as np

RECOVERED_SHARE = 0.7
"""The lap-time check's bar: the model wins back at least this share of the impairment's
lap-time cost. On the paper's Fig. 3a course (44.0 s unimpaired, 61.6 s impaired) it is the
share a 1.25 times speed-up over the impaired lap wins back; the paper's own model (46.4 s)
won back 86 %."""

CHECKS = {
    "experts_grown": "When-to-Help mixture grows >= 2 experts (median over permutations)",
    "auc_test": "median test-phase AUC of the mixture >= 0.97",
    "auc_mixture_vs_single": "median test-phase AUC: mixture >= single expert",
    "rmse_angular": "test-phase angular RMSE over h = 1 samples <= 0.1 rad/s",
    "model_vs_demonstrator": "model-assisted lap within 5% of the demonstrator-assisted lap",
    "impairment_recovered": (
        f"model wins back >= {RECOVERED_SHARE:.0%} of the impairment's lap-time cost"
    ),
    "assist_in_hard_zones": ">= 90% of the model's assistance steps in hard-turn zones",
    "no_assist_soft_or_left": (
        "no model assistance on soft right turns, on left turns or while the user turns left"
    ),
}
"""What each check asks (the names are the keys of :func:`compute_checks`)."""


def ks_2samp(x, y) -> tuple[float, float]:
    """Two-sample Kolmogorov–Smirnov test, two-sided, exact p-value
    (:func:`scipy.stats.ks_2samp`); NaN entries (laps not completed) are dropped.

    Returns:
        ``(statistic, p_value)``; NaN for an empty sample.
    """
    from scipy import stats

    x = np.asarray(x, float).ravel()
    y = np.asarray(y, float).ravel()
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    if x.size == 0 or y.size == 0:
        return math.nan, math.nan
    res = stats.ks_2samp(x, y, method="exact")
    return float(res.statistic), float(min(max(res.pvalue, 0.0), 1.0))


def recovered_share(baseline, impaired, model) -> float | None:
    """``(impaired - model) / (impaired - baseline)`` of mean lap times [s]: the share of the
    impairment's cost the model wins back (1: as fast as the unimpaired driver); ``None``
    where a lap time is missing or the impairment costs nothing."""
    if None in (baseline, impaired, model):
        return None
    cost = impaired - baseline
    if not math.isfinite(cost) or cost <= 0:
        return None
    return (impaired - model) / cost


def compute_checks(summary: dict) -> dict:
    """The must-show figures as ``{name: {"ok": bool | None, "value": ..., "what": ...}}``
    (``ok`` is ``None`` where the figure could not be computed)."""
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
    share = cl["impairment_recovered"]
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
        "impairment_recovered": chk(
            "impairment_recovered", share, ok(share, lambda v: v >= RECOVERED_SHARE)
        ),
        "assist_in_hard_zones": chk("assist_in_hard_zones", hard, ok(hard, lambda v: v >= 0.9)),
        "no_assist_soft_or_left": chk(
            "no_assist_soft_or_left",
            {"soft_right": mz["soft_right"], "left": mz["left"]},
            mz["soft_right"] == 0 and mz["left"] == 0 if mz["steps"] else None,
        ),
    }
