"""The ``ladjax`` command: help, the demo job, clear errors."""

import json

from click.testing import CliRunner

from ladjax.cli import SUBCOMMANDS, main


def test_help_lists_subcommands():
    res = CliRunner().invoke(main, ["--help"])
    assert res.exit_code == 0
    for name in SUBCOMMANDS:
        assert name in res.output


def test_demo_runs_and_writes_summary(tmp_path):
    res = CliRunner().invoke(
        main, ["demo", "--steps", "300", "--capacity", "10", "--out", str(tmp_path)]
    )
    assert res.exit_code == 0, res.output
    assert "one-step RMSE" in res.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["steps"] == 300 and summary["basis_vectors"] == 10
    assert summary["finite"] and summary["min_variance"] > 0
    # learning works: beats the persistence forecast on the second half
    assert summary["rmse_second_half"] < summary["rmse_persistence_second_half"]


def test_demo_rejects_bad_settings():
    res = CliRunner().invoke(main, ["demo", "--steps", "3"])
    assert res.exit_code != 0 and "steps" in res.output


def test_unknown_command():
    res = CliRunner().invoke(main, ["nope"])
    assert res.exit_code != 0 and "No such command" in res.output


def test_train_on_recordings_of_different_lengths_saves_a_model(tmp_path):
    """``ladjax train`` on two demonstration files of different lengths (and metadata):
    one compiled learning program, prequential and test scores, a model that loads and
    predicts what the trained one predicts, and clear errors for bad files."""
    import dataclasses

    import jax
    import jax.numpy as jnp
    import numpy as np
    from conftest import compile_count

    from ladjax import data, policy
    from ladjax.policy.replay import _replay

    for name, n, seed in (("a", 300, 0), ("b", 420, 1), ("t", 250, 2)):
        demo, _ = data.assistance_task(n, seed=seed)
        data.save_demonstrations(tmp_path / f"{name}.npz", demo)
    quiet, _ = data.assistance_task(200, seed=3)  # nobody helped: AUC and RMSE undefined
    quiet = dataclasses.replace(quiet, label=quiet.label._replace(h=jnp.zeros(200, bool)))
    data.save_demonstrations(tmp_path / "q.npz", quiet)
    model = tmp_path / "m.npz"
    args = ["train", str(tmp_path / "a.npz"), str(tmp_path / "b.npz")]
    args += ["--test", str(tmp_path / "t.npz"), "--test", str(tmp_path / "q.npz")]
    args += ["--k-max", "4", "--capacity", "12"]
    before = compile_count(_replay.jitted())
    res = CliRunner().invoke(main, [*args, "-o", str(model), "--json", str(tmp_path / "r.json")])
    assert res.exit_code == 0, res.output
    # 300 and 420 steps share the 512-step learning program, 250 and 200 the test one
    assert compile_count(_replay.jitted()) - before <= 2

    def strict(c):
        raise ValueError(f"not JSON: {c}")

    report = json.loads((tmp_path / "r.json").read_text(), parse_constant=strict)
    assert report["test"][1]["auc"] is None and report["test"][1]["rmse"] == [None, None]
    assert [s["steps"] for s in report["train"]] == [300, 420]
    assert report["config"]["k_max"] == 4 and report["experts"][0] >= 1
    assert report["test"][0]["auc"] > 0.9  # the synthetic task is easy after 720 samples
    assert "a.npz" in res.output and "test (predict only)" in res.output
    cfg, state = policy.load_model(model)
    assert cfg.k_max == 4 and cfg.capacity == 12
    fresh = policy.init(cfg, cfg.params(jnp.float32))
    for f in ("a", "b"):
        fresh, _ = policy.replay(cfg, fresh, data.load_demonstrations(tmp_path / f"{f}.npz"))
    for x, y in zip(jax.tree.leaves(state), jax.tree.leaves(fresh), strict=True):
        np.testing.assert_array_equal(x, y)
    # errors name the file
    (tmp_path / "x.txt").write_text("not a demonstration")
    bad = CliRunner().invoke(main, ["train", str(tmp_path / "x.txt")])
    assert bad.exit_code != 0 and "x.txt" in bad.output and ".npz" in bad.output
    (tmp_path / "cut.npz").write_bytes((tmp_path / "a.npz").read_bytes()[:200])
    bad = CliRunner().invoke(main, ["train", str(tmp_path / "cut.npz")])
    assert bad.exit_code != 0 and "cut.npz" in bad.output
    clash = CliRunner().invoke(main, [*args[:3], "--model", str(model), "--k-max", "3"])
    assert clash.exit_code != 0 and "fresh model" in clash.output
    nowhere = CliRunner().invoke(main, [*args[:3], "-o", str(tmp_path / "no" / "m.npz")])
    assert (
        nowhere.exit_code != 0
        and "--output" in nowhere.output
        and "no such folder" in nowhere.output
    )


def test_train_library_takes_a_batched_demonstration_and_checks_features():
    import jax.numpy as jnp
    import pytest

    from ladjax import data, policy
    from ladjax.experiments.train import train

    a, _ = data.assistance_task(60, seed=0)
    b, _ = data.assistance_task(40, seed=1)
    both = data.stack_demonstrations([a, b])
    cfg = policy.LADConfig(k_max=2, capacity=8)
    fresh = policy.init(cfg, cfg.params(jnp.float32))
    _, report = train(cfg, fresh, both)  # one batched Demonstration: each of its two
    assert [s["steps"] for s in report["train"]] == [60, 40]
    with pytest.raises(ValueError, match="at least one demonstration"):
        train(cfg, fresh, [])
    cfg21 = policy.LADConfig(k_max=2, capacity=8, with_assistant=True)
    with pytest.raises(ValueError, match="demonstration 0: the demonstration lacks the assistant"):
        train(cfg21, policy.init(cfg21, cfg21.params(jnp.float32)), a)
