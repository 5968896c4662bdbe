"""ROS 2 interop: record a short simulated demonstration, export it to a ROS 2 bag with
standard message types, read the bag back (as ROS 2 tools would see it) and check that the
training input is the same, then read a bag another tool wrote, with its own topic names.

    python examples/ros2_export_import.py --out /tmp/ros2-demo --duration 6

Needs the ``io`` and ``ros`` extras (``pip install 'ladjax[io,ros]'``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax
import numpy as np

from ladjax.io.compile import compile_demonstration
from ladjax.io.ros2_bag import export_ros2_bag, read_ros
from ladjax.io.session import SimSessionConfig, run_sim_session


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("ros2-demo"), help="output folder")
    ap.add_argument("--duration", type=float, default=6.0, help="session length [s]")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rec = args.out / "demo.mcap"
    bag = args.out / "demo.bag"
    if rec.exists() or bag.exists():
        raise SystemExit(f"{args.out}: holds demo.mcap or demo.bag already; choose another --out")

    # 1. a simulated demonstration (the demonstrator takes over each hard right turn)
    run_sim_session(SimSessionConfig(duration=args.duration, cycle=3.0, record=str(rec)))
    # 2. the ROS 2 bag: LaserScan, TwistStamped, Bool, Odometry, FalconState, ModelStep
    counts = export_ros2_bag(rec, bag)
    print(f"wrote {sum(counts.values())} messages to {bag}:")
    for topic, n in sorted(counts.items()):
        print(f"  {topic:<28} {n}")
    # 3. read back: the training input is the same, array for array
    original = compile_demonstration(rec, source="raw")
    back = compile_demonstration(read_ros(bag), source="raw")
    leaves_a, leaves_b = jax.tree_util.tree_leaves(original), jax.tree_util.tree_leaves(back)
    same = len(leaves_a) == len(leaves_b) and all(
        np.array_equal(a, b) for a, b in zip(leaves_a, leaves_b, strict=True)
    )
    print(f"{original.n_steps} steps, {int(original.label.h.sum())} with help; identical: {same}")
    # 4. another tool's topic names: map them (on the command line: --topic ROLE=TOPIC)
    renamed = read_ros(bag, {"user_cmd": "/lad/user_cmd", "cmd_vel": "/cmd_vel"})
    print(f"with a topic map: {len(renamed['/user/command'])} user commands read")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
