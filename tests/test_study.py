"""``ladjax study``: a tiny study end to end (table, checks, figures, best models, refusing to
overwrite, resuming), a study of C configurations against C separate reproductions, and the
batched protocol sharded over forced host devices against one device."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap

import pytest

from ladjax.experiments.checks import CHECKS

TINY = ["--quick", "--demos", "2", "--permutations", "2", "--laps", "2", "--seconds", "30"]
TINY += ["--k-max", "3", "--capacity", "8", "--no-adapt", "--chunk", "2", "--seed", "3"]
GRID = ["--grid", "w_h=0.4:0.6:2", "--grid", "when_w_gen=0.3:0.5:2"]


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    pytest.importorskip("mujoco")
    pytest.importorskip("matplotlib")
    from click.testing import CliRunner

    from ladjax.cli import main

    out = tmp_path_factory.mktemp("study")
    r = CliRunner().invoke(main, ["study", *TINY, *GRID, "--best", "1", "-o", str(out)])
    assert r.exit_code == 0, r.output
    return out, r.output


def test_tiny_study_writes_the_table_with_every_metric_and_check(tiny_study):
    out, text = tiny_study
    with open(out / "study.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    table = json.loads((out / "study.json").read_text())
    assert len(rows) == len(table["rows"]) == 4 and table["n_configurations"] == 4
    assert table["fields"] == ["w_h", "when_w_gen"]
    got = {(float(r["w_h"]), float(r["when_w_gen"])) for r in rows}
    assert got == {(0.4, 0.3), (0.4, 0.5), (0.6, 0.3), (0.6, 0.5)}
    for r in table["rows"]:
        for name in CHECKS:
            assert r[f"check_{name}"] in (True, False, None)
        assert r["checks_passed"] == sum(r[f"check_{n}"] is True for n in CHECKS)
        assert 0.0 <= r["auc_test"] <= 1.0 and r["experts_when"] <= 3
        parts = ("hard_right", "soft_right", "left", "outside_zones")
        assert r["assist_steps"] == sum(r[f"assist_{k}"] for k in parts)
        for c in ("baseline", "impaired", "demonstrator", "model"):
            assert r[f"laps_{c}_completed"] == 0  # 30 s: no lap completes
    # the plain conditions do not depend on the model: one rollout for every configuration
    assert len({r["laps_impaired_completed"] for r in table["rows"]}) == 1
    assert table["timing"]["chunks_run"] == 2 and table["machine"]["backend"]
    assert "all eight checks pass in" in text
    for name in ("study_heatmaps_w_h_when_w_gen.png", "study_pareto.png"):
        assert (out / name).stat().st_size > 5000


def test_tiny_study_saves_the_best_model_for_ladjax_run(tiny_study):
    from ladjax.experiments.study import best_rows
    from ladjax.policy import load_model

    out, _ = tiny_study
    rows = json.loads((out / "study.json").read_text())["rows"]
    (best,) = best_rows(rows, 1)
    cfg, state = load_model(out / "best-1.npz")
    assert cfg.k_max == 3 and cfg.capacity == 8
    assert cfg.w_h == rows[best]["w_h"] and cfg.when.w_gen == rows[best]["when_w_gen"]
    assert cfg.assist_max_var == rows[best]["gate"]
    assert float(state.w_h) == pytest.approx(rows[best]["w_h"])


def test_study_refuses_to_overwrite_and_resumes_from_finished_chunks(tiny_study, tmp_path):
    import shutil

    from click.testing import CliRunner

    from ladjax.cli import main

    out, _ = tiny_study
    before = json.loads((out / "study.json").read_text())["rows"]
    r = CliRunner().invoke(main, ["study", *TINY, *GRID, "--best", "0", "-o", str(out)])
    assert r.exit_code != 0 and "--force" in r.output and "Traceback" not in r.output
    # a study killed after its first chunk: outputs absent, one chunk file on disk
    again = tmp_path / "again"
    again.mkdir()
    chunks = sorted((out / "chunks").glob("chunk-*.json"))
    assert len(chunks) == 2
    (again / "chunks").mkdir()
    shutil.copy(chunks[0], again / "chunks" / chunks[0].name)
    args = ["study", *TINY, *GRID, "--best", "0", "--no-plot", "-o", str(again)]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 0, r.output
    assert "(1 chunks run, 1 resumed)" in r.output
    assert json.loads((again / "study.json").read_text())["rows"] == before


def test_study_rejects_bad_axes_in_one_line(tmp_path):
    from click.testing import CliRunner

    from ladjax.cli import main

    for bad, match in (
        (["--grid", "k_max=1:3:3"], "not a field a study can vary"),
        (["--grid", "w_h=0.3:0.5"], "needs FIELD=A:B:N"),
        (["--grid", "w_h"], "expected FIELD=A:B:N"),
        (["--grid", "w_h=0.3:0.5:0"], "N >= 1"),
    ):
        r = CliRunner().invoke(main, ["study", *bad, "-o", str(tmp_path / "x")])
        assert r.exit_code != 0 and match in r.output and "Traceback" not in r.output


@pytest.mark.slow  # two more reproductions, a couple of minutes on a 2-core CPU
def test_a_study_of_c_configurations_equals_c_separate_reproductions(tiny_study):
    """Row by row: the study's configuration equals `ladjax reproduce` with that model."""
    from ladjax.experiments.reproduce import ReproduceConfig, run_reproduce
    from ladjax.experiments.study import row_of

    out, _ = tiny_study
    rows = json.loads((out / "study.json").read_text())["rows"]
    base = ReproduceConfig.quick(n_demos=2, n_permutations=2, n_laps=2, seconds=30.0, seed=3)
    base = base.replace(model=base.model.replace(k_max=3, capacity=8, adapt=False))
    for row in (rows[0], rows[3]):
        values = {"w_h": row["w_h"], "when_w_gen": row["when_w_gen"]}
        one = run_reproduce(base.replace(model=base.model.replace(**values)))
        ref = row_of(values, one.summary)
        assert set(ref) == set(row)
        for k, v in ref.items():
            if isinstance(v, float):
                assert row[k] == pytest.approx(v, rel=1e-6, abs=1e-9), k
            else:
                assert row[k] == v, k


SHARDED = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    from tests.test_protocol import SMALL, synthetic_demos
    from ladjax.experiments.protocol import run_protocol, stack_params
    assert jax.device_count() == 4, jax.devices()
    demos = synthetic_demos([21, 17, 24])
    configs = [SMALL.replace(w_h=0.3 + 0.1 * i, when_w_gen=0.3 + 0.05 * i) for i in range(6)]
    params = stack_params(configs, jnp.float64)
    orders = np.array([[0, 1, 2], [2, 0, 1]])
    for axis in ("vmap", "map"):
        many = run_protocol(SMALL, params, demos, orders, perm_axis=axis)
        one = run_protocol(SMALL, params, demos, orders, perm_axis=axis, devices=jax.devices()[:1])
        assert len(many.first.w_h.sharding.device_set) == 4
        for name in many._fields:
            a, b = getattr(many, name), getattr(one, name)
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
                # float64: the per-device batch changes the order of some reductions
                np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-9, atol=1e-12)
    print("sharded ok")
    """
)


@pytest.mark.slow  # a fresh process that compiles the protocol for four host devices
def test_protocol_sharded_over_four_host_devices_equals_one_device():
    import os

    env = dict(os.environ)
    env["XLA_FLAGS"] = env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
    env["JAX_PLATFORMS"] = "cpu"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run(
        [sys.executable, "-c", SHARDED], cwd=root, env=env, capture_output=True, text=True
    )
    assert r.returncode == 0 and "sharded ok" in r.stdout, r.stderr[-3000:]
