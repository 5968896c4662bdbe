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
