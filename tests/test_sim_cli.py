"""``ladjax simulate`` end to end (tiny horizon)."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("mujoco")

from click.testing import CliRunner

from ladjax.cli import main
from ladjax.sim import load_rollout


def test_simulate_command_writes_demonstrations(tmp_path):
    out = tmp_path / "sim"
    r = CliRunner().invoke(
        main,
        ["simulate", "-n", "3", "--batch", "2", "-c", "impaired", "--seconds", "3", "-o", str(out)],
    )
    assert r.exit_code == 0, r.output
    summary = json.loads((out / "fig3a_impaired.json").read_text())
    assert summary["episodes"] == 3 and summary["collisions"] == 0
    demo = load_rollout(out / "fig3a_impaired.npz")
    assert demo.mask.shape == (3, 30)
    assert demo.meta["condition"] == "impaired" and demo.meta["course"] == "fig3a"
    assert (out / "fig3a_impaired.png").stat().st_size > 1000


def test_simulate_rejects_unknown_course(tmp_path):
    r = CliRunner().invoke(main, ["simulate", "--course", "nowhere", "-o", str(tmp_path)])
    assert r.exit_code != 0 and "nowhere" in r.output
