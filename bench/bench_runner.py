"""Benchmark: a simulated paired-haptic session in real time; loop-latency percentiles.

Runs ``--duration`` seconds (default 60) of wall-clock session: two simulated Falcons at
1 kHz on the force-loop thread (full codec + kinematics), the 100 Hz control loop, the
stand-in step at 10 Hz, the chair on a virtual CAN bus and a threaded MCAP recorder. Writes
``bench/results/bench_runner.json``. Targets (issue 8): zero overruns of the 10 ms period,
p99 step latency <= 5 ms.

    python bench/bench_runner.py [--duration 60] [--policy kernel] [--no-record]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time

import jax


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--policy", choices=["mean", "kernel"], default="kernel")
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="SCHED_FIFO priority for the loops (needs CAP_SYS_NICE)",
    )
    ap.add_argument(
        "--out", default=os.path.join(os.path.dirname(__file__), "results", "bench_runner.json")
    )
    args = ap.parse_args()

    from ladjax.io.runner import RunnerConfig
    from ladjax.io.session import SimSessionConfig, run_sim_session

    with tempfile.TemporaryDirectory() as tmp:
        record = None if args.no_record else os.path.join(tmp, "bench.mcap")
        cfg = SimSessionConfig(
            duration=args.duration,
            realtime=True,
            record=record,
            runner=RunnerConfig(rt_priority=args.rt_priority),
        )
        t0, c0 = time.perf_counter(), time.process_time()
        load0 = os.getloadavg()[0]
        summary, runner, _ = run_sim_session(cfg, policy=args.policy)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        size = os.path.getsize(record) if record else 0
    lat = summary["latency"]
    result = {
        "benchmark": "runner_sim_session",
        "duration_s": args.duration,
        "wall_s": wall,
        "process_cpu_s": cpu,
        "process_cpu_fraction": cpu / wall,
        "policy": args.policy,
        "rt_priority": summary["rt_priority"],
        "recording": record is not None,
        "recording_bytes": size,
        "control_hz": runner.config.control_hz,
        "learner_hz": runner.config.learner_hz,
        "device_hz": runner.haptics.rate_hz,
        "loop_latency_ms": lat["loop"],
        "step_latency_ms": lat["step"],
        "wakeup_lateness_ms": lat["lateness"],
        "overruns": lat["overruns"],
        "force_loop_ticks": summary["force_loop_ticks"],
        "force_loop_rate_hz": summary["force_loop_ticks"] / args.duration,
        "force_loop_overruns": summary["force_loop_overruns"],
        "faults": summary["faults"],
        "targets": {"overruns": 0, "step_p99_ms": 5.0},
        "meets_targets": lat["overruns"] == 0 and lat["step"].get("p99_ms", 1e9) <= 5.0,
        "host": {
            "cpus": os.cpu_count(),
            "loadavg_1min_at_start": load0,
            "loadavg_at_end": os.getloadavg(),
            "python": platform.python_version(),
            "jax": jax.__version__,
            "backend": jax.default_backend(),
        },
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=2)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
