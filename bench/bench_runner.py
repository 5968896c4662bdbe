"""Benchmark: a simulated paired-haptic session in real time around the LAD step.

Runs ``--duration`` seconds (default 60) of wall-clock session: two simulated Falcons at
1 kHz on the force-loop thread (full codec + kinematics), the 100 Hz control loop, the LAD
step at 10 Hz learning from the demonstrator (Table 1: K_max = 50, capacity 50, float32,
adaptive experts), the chair on a virtual CAN bus and a threaded MCAP recorder. Afterwards
the recording is replayed through the same jitted step and compared bitwise.

Reports loop latency, LAD-step latency (dispatch to completion), wake-up lateness, overruns
of the 10 ms period with their causes (the step, a garbage collection, a late wake-up),
collector pauses, and the load the *other* processes put on the machine during the run
(from ``/proc/stat``), since the CPU may be shared. Targets (issue 8): zero overruns, p99
step latency <= 5 ms.

    python bench/bench_runner.py [--duration 60] [--rt-priority 10] [--pin-cpu 0]
        [--no-pipeline] [--gc freeze|disable|default] [--k-max 50] [--out FILE]
    python bench/bench_runner.py --variants   # the ablation below, one process each; its
                                              # rt_pipeline run is bench_runner_lad.json
"""

from __future__ import annotations

import os
import sys

if "--pin-cpu" in sys.argv:  # before JAX starts its threads: they inherit the affinity
    os.sched_setaffinity(0, {int(c) for c in sys.argv[sys.argv.index("--pin-cpu") + 1].split(",")})

import argparse
import json
import subprocess
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")

# name -> extra arguments; run by --variants, each in a fresh process
VARIANTS = {
    "normal_sync": ["--no-pipeline"],
    "rt_sync": ["--rt-priority", "10", "--no-pipeline"],
    "rt_pipeline": ["--rt-priority", "10"],
    "rt_pipeline_gc_disable": ["--rt-priority", "10", "--gc", "disable"],
    "rt_pipeline_pin1": ["--rt-priority", "10", "--pin-cpu", "0"],
    "rt_pipeline_no_exercise": ["--rt-priority", "10", "--warmup-steps", "0"],
}


def _cpu_times() -> tuple[float, float]:
    """``(busy, total)`` jiffies of the whole machine."""
    with open("/proc/stat") as f:
        vals = [float(v) for v in f.readline().split()[1:]]
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0.0)
    return sum(vals) - idle, sum(vals)


def _run_variants(args) -> None:
    out = {}
    for name, extra in VARIANTS.items():
        path = os.path.join(RESULTS, f"bench_runner_lad_{name}.json")
        cmd = [sys.executable, __file__, "--duration", str(args.duration), "--out", path, *extra]
        print("running", name, flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        with open(path) as f:
            r = json.load(f)
        out[name] = {
            "args": extra,
            "overruns": r["overruns"],
            "overrun_causes": r["overrun_causes"],
            "step_p50_ms": r["step_latency_ms"].get("p50_ms"),
            "step_p99_ms": r["step_latency_ms"].get("p99_ms"),
            "step_max_ms": r["step_latency_ms"].get("max_ms"),
            "dispatch_p99_ms": r["step_dispatch_ms"].get("p99_ms"),
            "loop_p99_ms": r["loop_latency_ms"].get("p99_ms"),
            "loop_max_ms": r["loop_latency_ms"].get("max_ms"),
            "late_outputs": r["late_outputs"],
            "gc": r["gc"],
            "other_processes_cpu_cores": r["load"]["other_processes_cpu_cores"],
            "meets_targets": r["meets_targets"],
            "replay_bitwise": r["replay"]["bitwise"],
        }
        print(name, json.dumps(out[name]), flush=True)
    with open(os.path.join(RESULTS, "bench_runner_lad_variants.json"), "w") as f:
        json.dump(out, f, indent=2)
    # the recommended configuration is the headline result
    with open(os.path.join(RESULTS, "bench_runner_lad_rt_pipeline.json")) as f:
        main_result = json.load(f)
    with open(os.path.join(RESULTS, "bench_runner_lad.json"), "w") as f:
        json.dump(main_result, f, indent=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--k-max", type=int, default=50)
    ap.add_argument("--capacity", type=int, default=50)
    ap.add_argument("--no-adapt", action="store_true")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="SCHED_FIFO priority for the loops and XLA's threads (needs CAP_SYS_NICE)",
    )
    ap.add_argument("--pin-cpu", default=None, help="CPU(s) for the whole process, e.g. 0 or 0,1")
    ap.add_argument("--no-pipeline", action="store_true", help="wait for the step in its tick")
    ap.add_argument("--gc", choices=["freeze", "disable", "default"], default="freeze")
    ap.add_argument(
        "--warmup-steps", type=int, default=300, help="exercise the step first (0: compile only)"
    )
    ap.add_argument("--variants", action="store_true", help="run the ablation, one process each")
    ap.add_argument("--out", default=os.path.join(RESULTS, "bench_runner_lad.json"))
    args = ap.parse_args()
    if args.variants:
        _run_variants(args)
        return

    import jax
    import numpy as np
    from common import machine_info

    from ladjax.io.record import read_recording, replay
    from ladjax.io.runner import RunnerConfig, lad_model
    from ladjax.io.session import SimSessionConfig, run_sim_session
    from ladjax.policy import LADConfig

    config = LADConfig(k_max=args.k_max, capacity=args.capacity, adapt=not args.no_adapt)
    model = lad_model(config)
    with tempfile.TemporaryDirectory() as tmp:
        record = None if args.no_record else os.path.join(tmp, "bench.mcap")
        cfg = SimSessionConfig(
            duration=args.duration,
            realtime=True,
            record=record,
            runner=RunnerConfig(
                rt_priority=args.rt_priority,
                pipeline=not args.no_pipeline,
                gc=args.gc,
                warmup_steps=args.warmup_steps,
            ),
        )
        load0 = os.getloadavg()
        busy0, total0 = _cpu_times()
        t0, c0 = time.perf_counter(), time.process_time()
        summary, runner, _ = run_sim_session(cfg, step=model)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        busy1, total1 = _cpu_times()
        load1 = os.getloadavg()
        size = os.path.getsize(record) if record else 0
        rep = {"bitwise": None}
        if record:
            t_r = time.perf_counter()
            res = replay(read_recording(record), model.step, model.init())
            same = all(
                np.array_equal(np.asarray(a), np.asarray(b))
                for a, b in zip(
                    jax.tree_util.tree_leaves(res.state),
                    jax.tree_util.tree_leaves(runner.state),
                    strict=True,
                )
            )
            rep = {
                "bitwise": bool(same and res.first_mismatch is None),
                "steps": res.n_steps,
                "digests_checked": res.digests_checked,
                "first_mismatch": res.first_mismatch,
                "wall_s": time.perf_counter() - t_r,
            }
    ncpu = os.cpu_count() or 1
    machine_busy = (busy1 - busy0) / max(total1 - total0, 1.0) * ncpu  # cores in use
    lat = summary["latency"]
    step_p99 = lat["step"].get("p99_ms", float("inf"))
    result = {
        "benchmark": "runner_sim_session_lad",
        "duration_s": args.duration,
        "wall_s": wall,
        "lad": {**summary["lad"], "adapt": config.adapt, "dtype": "float32"},
        "rt_priority": summary["rt_priority"],
        "pinned_cpus": sorted(os.sched_getaffinity(0)) if args.pin_cpu else None,
        "pipeline": summary["pipeline"],
        "warmup_steps": args.warmup_steps,
        "gc": summary["gc"],
        "recording": record is not None,
        "recording_bytes": size,
        "control_hz": runner.config.control_hz,
        "learner_hz": runner.config.learner_hz,
        "device_hz": runner.haptics.rate_hz,
        "loop_latency_ms": lat["loop"],
        "step_latency_ms": lat["step"],
        "step_dispatch_ms": lat["dispatch"],
        "wakeup_lateness_ms": lat["lateness"],
        "overruns": lat["overruns"],
        "overrun_causes": lat["overrun_causes"],
        "overrun_ticks_ms": [
            {k: (v if k == "tick" else 1e3 * v) for k, v in t.items()}
            for t in runner.stats.overrun_ticks[:50]
        ],
        "late_outputs": lat["late_outputs"],
        "force_loop_ticks": summary["force_loop_ticks"],
        "force_loop_rate_hz": summary["force_loop_ticks"] / args.duration,
        "force_loop_overruns": summary["force_loop_overruns"],
        "faults": summary["faults"],
        "replay": rep,
        "targets": {"overruns": 0, "step_p99_ms": 5.0},
        "meets_targets": lat["overruns"] == 0 and step_p99 <= 5.0,
        "load": {
            "loadavg_at_start": load0,
            "loadavg_at_end": load1,
            "machine_cpu_cores_busy": machine_busy,
            "this_process_cpu_cores": cpu / wall,
            "other_processes_cpu_cores": max(machine_busy - cpu / wall, 0.0),
        },
        "machine": machine_info(),
        "command": " ".join(sys.argv),
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
