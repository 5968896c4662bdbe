"""A paired-haptic demonstration session on simulated devices, recorded and replayed.

Two simulated Falcons (full frame codec and kinematics), the paired PD controllers with
limited control, a chair on python-can's virtual CAN bus, a stand-in policy with the LAD
``step`` protocol. The session is recorded to MCAP, replayed through the same jitted step
(bitwise), and compiled into demonstration arrays.

    python examples/io_sim_session.py            # 30 s of simulated time, as fast as possible
    python examples/io_sim_session.py --realtime # wall-clock loops with a force-loop thread
"""

from __future__ import annotations

import argparse
import json
import os

from ladjax.data.demonstration import save_demonstrations
from ladjax.io.record import compile_demonstration, read_recording, replay
from ladjax.io.session import SimSessionConfig, run_sim_session
from ladjax.io.standin import running_mean_init, running_mean_step

OUT = os.path.join(os.path.dirname(__file__), "output")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--realtime", action="store_true")
    args = ap.parse_args()
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "io_session.mcap")

    cfg = SimSessionConfig(duration=args.duration, realtime=args.realtime, record=path)
    summary, _, _ = run_sim_session(cfg, step=running_mean_step, state=running_mean_init())
    print(
        json.dumps(
            {
                k: summary[k]
                for k in ("learner_steps", "demonstrated_help_steps", "faults", "latency")
            },
            indent=1,
        )
    )

    rec = read_recording(path)
    res = replay(rec, running_mean_step, running_mean_init())
    print(
        f"replayed {res.n_steps} steps: "
        + (
            "bitwise identical"
            if res.first_mismatch is None
            else f"differs at {res.first_mismatch}"
        )
    )

    demo = compile_demonstration(rec)
    save_demonstrations(os.path.join(OUT, "io_session.npz"), demo)
    print(
        f"demonstration: {demo.n_steps} steps at 10 Hz, "
        f"{int(demo.label.h.sum())} with the demonstrator helping"
    )


if __name__ == "__main__":
    main()
