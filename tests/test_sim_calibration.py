"""Calibration on the Fig. 3a course (paper §5): lap times over 20 randomised laps each."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from ladjax.sim import (
    batched_rollout,
    cached_env,
    finish_time,
    lap_times,
    randomized_params,
    to_demonstration,
)
from ladjax.sim import driver as drv

PAPER = {"baseline": 44.0, "impaired": 61.6, "demonstrator": 46.1}
N_LAPS = 20


@pytest.fixture(scope="module")
def runs():
    env = cached_env(course="fig3a")
    out = {}
    for i, cond in enumerate(PAPER):
        res = batched_rollout(env, randomized_params(100 + i, N_LAPS, cond), 800)
        out[cond] = res
    return env, out


@pytest.mark.parametrize("cond", list(PAPER))
def test_lap_time_within_10_percent_of_the_paper(runs, cond):
    _, out = runs
    lt = np.asarray(lap_times(out[cond].final))[:, 0]
    assert np.isfinite(lt).all(), "every episode completes its lap"
    assert abs(lt.mean() - PAPER[cond]) <= 0.10 * PAPER[cond], lt.mean()
    assert int(np.asarray(out[cond].final.collisions).sum()) == 0
    assert (np.asarray(out[cond].final.checkpoints) >= 4).all()


def test_demonstrator_speedup_and_zones(runs):
    env, out = runs
    mean = {c: float(np.asarray(lap_times(r.final))[:, 0].mean()) for c, r in out.items()}
    assert mean["impaired"] / mean["demonstrator"] >= 1.30
    assert mean["baseline"] < mean["demonstrator"] < mean["impaired"]
    res = out["demonstrator"]
    h = np.asarray(res.records.label.h)
    import jax

    inside, _ = jax.vmap(jax.vmap(lambda p: drv.zones(env, p)))(res.records.progress)
    in_hard = np.asarray(inside)[..., env.course.hard].any(-1)
    assert h.any() and not np.any(h & ~in_hard)
    for cond in ("baseline", "impaired"):
        assert not np.asarray(out[cond].records.label.h).any()


def test_demonstration_mask_ends_at_the_finish(runs):
    env, out = runs
    res = out["baseline"]
    demo = to_demonstration(env, res, "baseline")
    finish = np.asarray(finish_time(res.final))
    n_real = np.asarray(demo.mask).sum(-1)
    np.testing.assert_array_equal(n_real, np.ceil(finish / 0.1 - 1e-4).astype(int))
    # padded steps repeat the last real step
    last = np.asarray(demo.observation.environment.laser)[0, n_real[0] - 1]
    np.testing.assert_array_equal(np.asarray(demo.observation.environment.laser)[0, -1], last)
    assert demo.meta["condition"] == "baseline"
