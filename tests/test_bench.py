"""Every benchmark under ``bench/`` runs with tiny settings and writes its JSON.

The README's figures come from these scripts, so they must keep running. These tests check
only that each script finishes and that its JSON records the machine and the sections it
is for; the figures themselves are never compared. Marked ``slow`` (about three minutes
on a 2-core CPU): ``python3 -m pytest -m slow``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from conftest import run_script

BENCH = Path(__file__).resolve().parent.parent / "bench"

# script -> (tiny arguments, the JSON file it writes under {tmp}, keys that JSON must hold)
SMALL = {
    "bench_live.py": (
        ["--rounds", "1", "--calls", "20", "--fill-500", "505", "--out", "{tmp}/out.json"],
        "out.json",
        ["machine", "rounds", "summary"],
    ),
    "bench_mixture.py": (
        ["--quick", "--steps", "40", "--repeats", "1", "--out", "{tmp}/out.json"],
        "out.json",
        ["machine"],
    ),
    "bench_oiesgp.py": (
        ["--steps", "40", "--repeats", "1", "--vmap", "2", "--out", "{tmp}/out.json"],
        "out.json",
        ["machine"],
    ),
    "bench_policy.py": (
        [
            "--k-max", "2", "--calls", "30", "--replay-steps", "20", "--repeats", "1",
            "--sweep", "4", "--sweep-steps", "20", "--sweep-demos", "1", "--sync-dispatch",
            "--overhead", "--overhead-blocks", "1", "--lengths", "1", "2",
            "--out", "{tmp}/out.json",
        ],
        "out.json",
        ["machine", "latency", "replay", "sweep", "async_dispatch", "overhead"],
    ),
    "bench_protocol.py": (
        ["--n-demos", "2", "--n-permutations", "2", "--k-max", "2", "--capacity", "6",
         "--seconds", "8", "--no-single", "--repeats", "1", "--variants", "base",
         "--out", "{tmp}/out.json"],
        "out.json",
        ["machine", "variants"],
    ),
    "bench_reproduce.py": (
        ["reproduce", "--out", "{tmp}/out.json", "--", "--quick", "--demos", "2",
         "--permutations", "2", "--laps", "2", "--seconds", "30", "--k-max", "3",
         "--capacity", "8", "--no-adapt"],
        "out.json",
        ["machine", "cold_s", "warm_s", "cold_vs_warm_numbers"],
    ),
    "bench_recorder_standard.py": (
        ["--repeats", "1", "--out", "{tmp}/out.json"],
        "out.json",
        ["machine", "record_one_second_s", "falcon_state"],
    ),
    "bench_routing.py": (
        ["--configs", "4", "--k-max", "2", "--slots", "8", "--repeats", "1",
         "--out", "{tmp}/out.json"],
        "out.json",
        ["machine"],
    ),
    "bench_runner.py": (
        ["--duration", "2", "--k-max", "2", "--capacity", "10", "--warmup-steps", "5",
         "--out", "{tmp}/out.json"],
        "out.json",
        ["machine"],
    ),
    "bench_sim.py": (
        ["--batches", "2", "--steps", "10", "--repeats", "1", "--out", "{tmp}"],
        None,
        ["machine"],
    ),
    "bench_sogp.py": (
        ["--capacities", "10", "--streams", "iid", "--steps", "40", "--repeats", "1",
         "--calls", "20", "--vmap", "2", "--vmap-steps", "20", "--out", "{tmp}/out.json"],
        "out.json",
        ["machine"],
    ),
    "bench_sweep_profile.py": (
        ["--configs", "4", "--demos", "1", "--steps", "20", "--k-max", "2", "--top", "5",
         "--out", "{tmp}/out.json"],
        "out.json",
        ["machine", "summary", "by_file", "by_source_line", "top_operations"],
    ),
    "bench_sweep_scaling.py": (
        ["--per-device", "4", "--strong", "4", "--demos", "1", "--steps", "20", "--k-max", "2",
         "--repeats", "1", "--out", "{tmp}/out.json"],
        "out.json",
        ["machine"],
    ),
}  # fmt: skip


def test_every_benchmark_has_a_smoke_run():
    scripts = sorted(p.name for p in BENCH.glob("bench_*.py"))
    assert scripts == sorted(SMALL), "add new benchmarks to SMALL in tests/test_bench.py"


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(SMALL))
def test_benchmark_runs_and_writes_json(script, tmp_path):
    args, out, keys = SMALL[script]
    run_script(BENCH / script, [a.format(tmp=tmp_path) for a in args], tmp_path)
    files = [tmp_path / out] if out else sorted(tmp_path.glob("*.json"))
    assert files and all(f.is_file() for f in files), f"{script} wrote no JSON: {files}"
    for f in files:
        result = json.loads(f.read_text())
        missing = [k for k in keys if k not in result]
        assert not missing, f"{f.name}: no {missing} in {sorted(result)}"
