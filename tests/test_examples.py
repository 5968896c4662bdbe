"""Every script under ``examples/`` runs to completion (with small settings where it has them).

The examples are what users copy, so they must not rot. These runs take about four minutes
on a 2-core CPU, so they are marked ``slow``: ``python3 -m pytest -m slow``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import run_script

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

# script -> extra arguments that keep the run short (the script's own defaults otherwise)
SMALL = {
    "blended_policy.py": ["--demos", "1", "--laps", "2", "--k-max", "4"],
    "ros2_export_import.py": ["--out", "{tmp}/ros2", "--duration", "4"],
    "confidence_gate_closed_loop.py": [
        "--gates",
        "none",
        "auto",
        "0.7",
        "--held-out-w-h",
        "--demos",
        "2",
        "--permutations",
        "2",
        "--laps",
        "2",
        "--out",
        "{tmp}/gate",
    ],
    "custom_kernel.py": ["--steps", "400"],
    "expert_threshold_sweep.py": [
        "--demos",
        "2",
        "--w-gen",
        "0.3",
        "0.4",
        "--k-max",
        "8",
        "--out",
        "{tmp}/et",
    ],
    "io_faults.py": [],
    "io_recovery.py": [],
    "io_sim_session.py": ["--demonstrate", "12", "--assist", "6"],
    "lad_assistance_2d.py": [],
    "lad_live_loop.py": ["--steps", "300"],
    "mixture_fig2.py": [],
    "oiesgp_feature_relevance.py": ["--steps", "300"],
    "reproduce_quick.py": ["--out", "{tmp}/reproduce"],
    "simulate_fig3a.py": ["--episodes", "2", "--seconds", "10", "--out", "{tmp}/sim"],
    "sogp_classifier.py": [],
    "study_w_h_w_gen.py": ["--tiny", "--out", "{tmp}/study"],
    "sogp_mackey_glass.py": [],
    "sogp_one_sample_at_a_time.py": ["--steps", "120"],
    "train_from_recordings.py": ["--out", "{tmp}/train"],
}


def test_every_example_has_a_smoke_run():
    scripts = sorted(p.name for p in EXAMPLES.glob("*.py"))
    assert scripts == sorted(SMALL), "add new examples to SMALL in tests/test_examples.py"


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMALL))
def test_example_runs(script, tmp_path):
    run_script(EXAMPLES / script, [a.format(tmp=tmp_path) for a in SMALL[script]], tmp_path)
