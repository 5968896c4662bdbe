"""``ladjax reproduce`` (paper §5): the protocol's pieces and the command end to end with tiny
settings. The paper's figures themselves are reported by the full run, not asserted here."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from ladjax.experiments.checks import RECOVERED_SHARE, recovered_share
from ladjax.experiments.reproduce import (
    CHECKS,
    CONDITIONS,
    GATE_QUANTILE,
    HOW_L_USER,
    ReproduceConfig,
    closed_loop,
    compute_checks,
    default_model,
    gate_from_variances,
    ks_2samp,
    onset_attribution,
    permutation_orders,
    to_jsonable,
    zone_attribution,
)
from ladjax.policy import LADConfig


@pytest.mark.parametrize(
    "n, m, seed, shift",
    [(5, 7, 0, 0.0), (10, 10, 1, 0.8), (20, 15, 2, 0.3), (3, 12, 3, 2.0), (15, 15, 4, 0.0)],
)
def test_ks_2samp_exact_matches_scipy(n, m, seed, shift):
    from scipy import stats

    r = np.random.default_rng(seed)
    x, y = r.normal(size=n), r.normal(size=m) + shift
    d, p = ks_2samp(x, y)
    ref = stats.ks_2samp(x, y, method="exact")
    assert d == pytest.approx(ref.statistic, abs=1e-12)
    assert p == pytest.approx(ref.pvalue, rel=1e-6, abs=1e-12)


def test_ks_2samp_ties_identical_and_empty_samples():
    from scipy import stats

    x = np.array([45.3, 45.4, 45.4, 46.1, 45.9])
    y = np.array([45.4, 45.4, 46.5, 46.0, np.nan, 47.0])
    d, p = ks_2samp(x, y)
    ref = stats.ks_2samp(x, y[np.isfinite(y)], method="exact")
    assert d == pytest.approx(ref.statistic) and p == pytest.approx(ref.pvalue, rel=1e-6)
    assert ks_2samp(x, x) == (0.0, 1.0)
    assert all(math.isnan(v) for v in ks_2samp([], x))


def test_zone_attribution_counts_kinds_and_outside():
    course = SimpleNamespace(
        zone_kinds=("soft_right", "hard_right", "left", "hard_right"),
        zone_names=("S1", "R1", "L1", "R2"),
    )
    zone = np.array([[0, 1, 1, 2, -1, 3], [1, 1, 3, 3, -1, 0]])
    assist = np.array([[0, 1, 1, 0, 1, 1], [1, 1, 1, 1, 0, 0]], bool)
    z = zone_attribution(course, assist, zone)
    assert z["steps"] == 8 and z["hard_right"] == 7 and z["none"] == 1
    assert z["soft_right"] == 0 and z["left"] == 0
    assert z["hard_fraction"] == pytest.approx(7 / 8)
    assert z["per_zone"] == {"S1": 0, "R1": 4, "L1": 0, "R2": 3}
    empty = zone_attribution(course, np.zeros_like(assist), zone)
    assert empty["steps"] == 0 and empty["hard_fraction"] is None


def test_zone_attribution_counts_takeovers_while_the_user_still_turns_left():
    course = SimpleNamespace(zone_kinds=("hard_right", "left"), zone_names=("R1", "L1"))
    zone = np.array([1, 1, -1, -1, -1, 0, 0])
    assist = np.array([0, 0, 1, 1, 1, 1, 1], bool)
    # just past L1 the user is still turning left (+0.3, +0.2 rad/s), then goes straight;
    # in R1 the command is a right turn
    user_turn = np.array([0.5, 0.5, 0.3, 0.2, 0.0, -0.15, 0.3])
    z = zone_attribution(course, assist, zone, user_turn=user_turn)
    assert z["left"] == 2 and z["left_turning_user"] == 2 and z["none"] == 1
    assert z["hard_right"] == 2  # a zone's own steps keep their zone whatever the command
    # without the command those two takeovers were "outside any zone"
    assert zone_attribution(course, assist, zone)["none"] == 3


def _loop_course():
    """A 20 m loop: hard zones R1 [4, 6] m and R2 [14, 16] m, a left zone L1 at [8, 9] m."""
    return SimpleNamespace(
        zone_kinds=("hard_right", "left", "hard_right"),
        zone_names=("R1", "L1", "R2"),
        hard=np.array([True, False, True]),
        zone_s=np.array([5.0, 8.5, 15.0]),
        zone_before=np.array([1.0, 0.5, 1.0]),
        zone_after=np.array([1.0, 0.5, 1.0]),
        line=SimpleNamespace(length=20.0),
    )


def test_zone_attribution_distance_of_stray_steps_to_the_nearest_hard_zone():
    course = _loop_course()
    progress = np.array([3.7, 5.0, 8.5, 6.4, 19.0, 21.0])  # 21 m wraps to 1 m
    zone = np.array([-1, 0, 1, -1, -1, -1])
    z = zone_attribution(course, np.ones(6, bool), zone, progress)
    assert z["hard_right"] == 1 and z["left"] == 1 and z["none"] == 4
    # strays: 0.3 m before R1, 2.5 m after R1 (L1), 0.4 m after R1, 3 m after R2, 3 m before R1
    assert z["outside_hard_max_m"] == pytest.approx(3.0)
    z = zone_attribution(course, np.array([1, 1, 0, 1, 0, 0], bool), zone, progress)
    assert z["outside_hard_max_m"] == pytest.approx(0.4)


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(course="moon"), "course"),
        (dict(n_demos=1), "n_demos"),
        (dict(n_permutations=0), "n_permutations"),
        (dict(n_laps=0), "n_laps"),
        (dict(seconds=0.5), "seconds"),
        (dict(before_s=-1.0), "before_s"),
    ],
)
def test_config_rejects_bad_values_naming_the_field(changes, match):
    with pytest.raises(ValueError, match=match):
        ReproduceConfig(**changes)


def test_config_defaults_are_the_papers_protocol():
    c = ReproduceConfig()
    assert (c.n_demos, c.n_permutations, c.course_name) == (10, 15, "fig3a")
    assert (c.model.k_max, c.model.capacity, c.model.tau) == (50, 50, 10)
    assert c.model.how.l_user == HOW_L_USER and c.model.when == LADConfig().when
    assert c.gate_quantile == GATE_QUANTILE and c.model.assist_max_var is None
    assert ReproduceConfig(course="real").course_name == "fig3b"
    q = ReproduceConfig.quick()
    assert q.n_demos < c.n_demos and q.model.k_max < c.model.k_max


def test_reproduce_gate_option_takes_a_fraction_or_off():
    import click

    from ladjax.commands.reproduce import GateParam

    gate = GateParam()
    assert gate.convert("0.5", None, None) == 0.5 and gate.convert("1", None, None) == 1.0
    assert gate.convert("off", None, None) == gate.convert("None", None, None) == GateParam.OFF
    assert gate.convert("AUTO", None, None) == GateParam.AUTO
    for bad in ("0", "1.5", "-0.1", "half", "nan"):
        with pytest.raises(click.BadParameter, match="'auto', 'off' or a fraction in"):
            gate.convert(bad, None, None)


def test_gate_is_set_from_the_demonstrations_or_fixed_not_both():
    for bad in (0, 1.5, True, "0.9"):
        with pytest.raises(ValueError, match="gate_quantile: expected None or a value"):
            ReproduceConfig(gate_quantile=bad)
    with pytest.raises(ValueError, match="gate_quantile=None for a fixed gate"):
        ReproduceConfig(model=default_model(assist_max_var=0.7))
    fixed = ReproduceConfig(model=default_model(assist_max_var=0.7), gate_quantile=None)
    assert fixed.model.assist_max_var == 0.7


@pytest.mark.parametrize(
    "arg, quantile, fixed",
    [
        (None, GATE_QUANTILE, None),
        ("auto", GATE_QUANTILE, None),
        ("off", None, None),
        ("0.7", None, 0.7),
    ],
)
def test_reproduce_command_maps_the_gate_option_onto_the_config(monkeypatch, arg, quantile, fixed):
    from click.testing import CliRunner

    import ladjax.experiments.reproduce as rep
    from ladjax.cli import main

    seen = []

    def fake_run(cfg, progress=None):
        seen.append(cfg)
        raise SystemExit(0)  # stop before any work

    monkeypatch.setattr(rep, "run_reproduce", fake_run)
    args = ["reproduce", "--quick"] + ([] if arg is None else ["--assist-max-var", arg])
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    (cfg,) = seen
    assert cfg.gate_quantile == quantile and cfg.model.assist_max_var == fixed


def test_calibrate_gate_uses_only_held_out_assisted_steps(monkeypatch):
    import dataclasses

    import ladjax.experiments.reproduce as rep
    from ladjax import data

    cfg = default_model(k_max=2, capacity=4)
    amp = cfg.how.amplitude
    demos = data.stack_demonstrations([data.assistance_task(40, seed=i)[0] for i in range(3)])
    a = np.asarray(demos.label.a).copy()
    a[..., 0] = np.arange(3)[:, None]  # each demonstration carries its index
    h = np.asarray(demos.label.h).copy()
    mask = np.asarray(demos.mask).copy()
    h[:, 5:15] = True  # every demonstration has assisted steps
    mask[:, -5:], h[:, -5:] = False, True  # padded steps never count, even with h = 1
    demos = dataclasses.replace(demos, label=demos.label._replace(h=h, a=a), mask=mask)
    calls = []

    def replay(config, model, held, learn=True):
        # V[f] / sigma_f^2 = 0.1 (index + 1) on every step of demonstration `index`
        assert learn is False, "the gate is set in test mode"
        idx = np.asarray(held.label.a)[:, 0, 0]
        calls.append((model, tuple(idx.astype(int))))
        var = amp * 0.1 * (idx[:, None] + 1.0) * np.ones(np.shape(held.mask))
        return None, SimpleNamespace(action_var=var)

    monkeypatch.setattr(rep, "replay", replay)
    orders = [np.array([2, 0, 1]), np.array([1, 0, 2])]
    g = rep.calibrate_gate(cfg, demos, orders, ["m0", "m1"], 1.0)
    assert calls == [("m0", (0, 1)), ("m1", (0, 2))]  # each model predicts what it did not learn
    on = mask & h
    assert g["steps"] == int(on[[0, 1]].sum() + on[[0, 2]].sum())
    assert g["assist_max_var"] == pytest.approx(0.3)  # demonstration 2, held out by order 2
    g1 = rep.calibrate_gate(cfg, demos, orders[:1], ["m0"], 1.0)
    assert g1["assist_max_var"] == pytest.approx(0.2)  # demonstration 2 trained m0: left out
    assert g1["steps"] == int(on[[0, 1]].sum()) and g1["quantile"] == 1.0

    # the batched protocol's version: the same gates from (C, P, N - 1, T) variances
    from ladjax.experiments.closed_loop import calibrate_gates

    held = np.asarray(demos.label.a)[..., 0][np.stack(orders)[:, 1:]]  # (P, N - 1, T) index
    var = amp * 0.1 * (held + 1.0)
    gates = calibrate_gates(np.stack([var, var / 2]), demos, np.stack(orders), [amp, amp], 1.0)
    assert gates[0]["assist_max_var"] == pytest.approx(0.3) and gates[0]["steps"] == g["steps"]
    assert gates[1]["assist_max_var"] == pytest.approx(0.15)


def test_gate_from_variances_is_their_quantile_capped_at_one():
    v = np.arange(101) / 100.0  # 0.00 .. 1.00
    assert gate_from_variances(v, 0.99) == pytest.approx(0.99)
    assert gate_from_variances(v, 0.5) == pytest.approx(0.5)
    assert gate_from_variances(np.r_[v, np.nan], 0.5) == pytest.approx(0.5)  # NaN ignored
    assert gate_from_variances(v + 0.5, 0.99) == 1.0  # a gate above the prior is no gate
    assert gate_from_variances([], 0.99) is None
    assert gate_from_variances([np.nan], 0.99) is None


def test_to_jsonable_turns_nan_into_null():
    out = to_jsonable({"a": np.float32(np.nan), "b": np.arange(3), "c": (np.bool_(True), 2.5)})
    assert json.loads(json.dumps(out)) == {"a": None, "b": [0, 1, 2], "c": [True, 2.5]}


def _between(v, lo, hi):
    return v is None or (lo <= v <= hi)


def test_reproduce_command_tiny_run_writes_results_and_figures(tmp_path):
    """`ladjax reproduce --quick` with tiny settings: the file's structure and sane ranges."""
    pytest.importorskip("mujoco")
    pytest.importorskip("matplotlib")
    from click.testing import CliRunner

    from ladjax.cli import main

    out = tmp_path / "rep"
    args = ["reproduce", "--quick", "--demos", "3", "--permutations", "2", "--laps", "3"]
    args += ["--seconds", "30", "--k-max", "3", "--capacity", "8", "--no-adapt", "-o", str(out)]
    # the default gate, set from the demonstrations (auto)
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    assert "paper" in r.output and "When: AUC, test phase (mixture)" in r.output
    s = json.loads((out / "fig3a_results.json").read_text())

    assert s["course"] == "fig3a" and s["config"]["n_demos"] == 3
    assert s["config"]["model"]["assist_max_var"] is None  # the gate is set per run:
    assert s["config"]["gate_quantile"] == GATE_QUANTILE
    gate = s["closed_loop"]["gate"]
    assert gate["quantile"] == GATE_QUANTILE and gate["steps"] > 0
    assert 0 < gate["assist_max_var"] <= 1
    assert gate["rel_var_at"]["50%"] <= gate["rel_var_at"]["99%"]
    assert "Confidence gate" in r.output
    assert len(s["permutations"]) == 2 and all(sorted(p) == [0, 1, 2] for p in s["permutations"])
    demo = s["demonstrations"]
    assert demo["n"] == 3 and all(h > 0 for h in demo["help_steps"]), "R1 reached in 30 s"

    for model in ("mixture", "single"):
        w = s["when_to_help"][model]
        assert len(w["auc_by_demo"]["median"]) == 3  # 2 training demonstrations + the test
        for key in ("auc_test_phase", "auc_train_phase", "auc_end_of_training"):
            assert len(w[key]["values"]) == 2
            assert all(_between(v, 0.0, 1.0) for v in w[key]["values"])
        assert w["auc_test_phase"]["median"] is not None
        hw = s["how_to_help"][model]
        for part in ("linear", "angular"):
            assert all(_between(v, 0.0, 2.0) for v in hw["rmse_test_phase"][part]["values"])
            assert _between(hw["rmse_test_pooled"][part], 0.0, 2.0)
    assert s["when_to_help"]["single"]["experts"]["max"] == 1
    assert 1 <= s["when_to_help"]["mixture"]["experts"]["max"] <= 3

    an = s["anticipation"]
    assert an["n_onsets"] >= 2 and len(an["t_s"]) == len(an["p_help_mean"]) == 71
    assert all(_between(p, 0.0, 1.0) for p in an["p_help_mean"])
    assert all(_between(v, 0.0, 1.0) for v in an["action_var_mean"])

    ls = s["lengthscales"]
    assert len(ls["features"]) == len(ls["when"]) == len(ls["how"]) == 19
    assert all(v > 0 for v in ls["when"] + ls["how"])

    cl = s["closed_loop"]
    assert set(cl["lap_time_s"]) == set(CONDITIONS)
    for c in CONDITIONS:
        assert len(cl["lap_time_s"][c]["values"]) == 3  # 30 s: no lap completes (null)
    ks = cl["ks_model_vs_demonstrator"]
    assert ks["p_value"] is None or 0.0 <= ks["p_value"] <= 1.0
    mz = cl["model_assistance"]
    assert mz["steps"] == mz["hard_right"] + mz["soft_right"] + mz["left"] + mz["none"]
    for c in ("model_onset", "demonstrator_onset"):
        o = cl[c]
        assert o["laps"] == 3 and set(o["zones"]) == {"R1", "R2"}
        assert all(0 <= z["early_laps"] <= z["laps_with_onset"] <= 3 for z in o["zones"].values())
    assert set(s["checks"]) == set(CHECKS)
    assert all(c["ok"] in (True, False, None) for c in s["checks"].values())
    assert s["machine"]["backend"] and s["timing"]["total_s"] > 0

    for name in ("fig4_accuracy", "fig5_lap_times", "fig6_lengthscales", "fig12_assistance"):
        assert (out / f"fig3a_{name}.png").stat().st_size > 5000
    assert set(s["figures"]) >= {"fig3a_fig5_lap_times.png", "fig3a_fig12_assistance.png"}


def test_checks_follow_the_must_show_thresholds():
    def summary(auc_mix, auc_one, experts, ang, model, demo, impaired, zones):
        lap = {"model": model, "demonstrator": demo, "impaired": impaired}
        return {
            "when_to_help": {
                "mixture": {"auc_test_phase": {"median": auc_mix}, "experts": {"median": experts}},
                "single": {"auc_test_phase": {"median": auc_one}},
            },
            "how_to_help": {"mixture": {"rmse_test_pooled": {"angular": ang}}},
            "closed_loop": {
                "model_over_demonstrator": lap["model"] / lap["demonstrator"],
                "impairment_recovered": recovered_share(44.0, lap["impaired"], lap["model"]),
                "model_assistance": zones,
            },
        }

    good_z = {"steps": 100, "hard_fraction": 0.95, "soft_right": 0, "left": 0}
    c = compute_checks(summary(0.99, 0.98, 10, 0.08, 46.4, 46.1, 61.6, good_z))
    assert all(v["ok"] for v in c.values())
    bad_z = {"steps": 100, "hard_fraction": 0.85, "soft_right": 2, "left": 0}
    c = compute_checks(summary(0.96, 0.97, 1, 0.12, 50.0, 46.1, 61.6, bad_z))
    assert not any(v["ok"] for v in c.values())


def test_lap_time_check_is_the_share_of_the_impairments_cost_won_back():
    # the paper's Fig. 3a: 44.0 s unimpaired, 61.6 s impaired, 46.4 s with the model
    assert recovered_share(44.0, 61.6, 46.4) == pytest.approx(15.2 / 17.6)
    # the bar is the share that a 1.25 times speed-up wins back on that course
    assert recovered_share(44.0, 61.6, 61.6 / 1.25) == pytest.approx(RECOVERED_SHARE, abs=0.005)
    # a course where the impaired lap is only 1.1 times the baseline: a perfect model passes
    assert recovered_share(40.0, 44.0, 40.0) == 1.0 and 44.0 / 40.0 < 1.25
    assert recovered_share(40.0, 40.0, 40.0) is None  # no cost to win back
    assert recovered_share(None, 44.0, 40.0) is None


def test_onset_attribution_measures_where_each_lap_starts_helping():
    course = _loop_course()
    progress = np.tile(np.arange(0.0, 20.0, 0.5), (4, 1))  # 40 steps of 0.5 m, every lap
    assist = np.zeros_like(progress, bool)
    assist[0, [9, 10, 29, 30]] = True  # R1 from 4.5 m, R2 from 14.5 m
    assist[1, [7, 11, 27]] = True  # R1 from 3.5 m (0.5 m early), R2 from 13.5 m (early)
    assist[2, [1, 10]] = True  # at 0.5 m, after R2's end (cyclically): R1's onset, 3.5 m early
    assist[3, [*range(10, 14), 29]] = True  # a run from R1 past its end is not R2's onset
    mask = np.ones_like(assist)
    mask[2, 0:5] = False  # ... unless those steps do not count
    o = onset_attribution(course, assist, progress)
    assert o["laps"] == 4 and o["early_laps"] == 3
    r1, r2 = o["zones"]["R1"], o["zones"]["R2"]
    assert r1["onset_m"]["values"] == pytest.approx([0.5, -0.5, -3.5, 1.0])
    assert [r2["onset_m"]["values"][i] for i in (0, 1, 3)] == pytest.approx([0.5, -0.5, 0.5])
    assert r2["onset_m"]["values"][2] is None and r2["laps_with_onset"] == 3
    assert r1["early_laps"] == 2 and r2["early_laps"] == 1
    o = onset_attribution(course, assist, progress, mask)
    assert o["zones"]["R1"]["onset_m"]["values"] == pytest.approx([0.5, -0.5, 1.0, 1.0])
    assert o["onset_m"]["median"] == pytest.approx(0.5) and o["early_laps"] == 2


def test_closed_loop_rejects_unknown_conditions_and_orders_are_the_protocols():
    with pytest.raises(ValueError, match=r"conditions: expected some of .*'replay'"):
        closed_loop(None, default_model(), [], 1, 1, 0, conditions=("model", "replay"))
    a, b = permutation_orders(5, 3, 7), permutation_orders(5, 3, 7)
    assert len(a) == 3 and all(sorted(o) == list(range(5)) for o in a)
    assert all((x == y).all() for x, y in zip(a, b, strict=True))
    assert any((x != y).any() for x, y in zip(a, permutation_orders(5, 3, 8), strict=True))
