"""Safety on simulated hardware: isolated bad frames are counted; a gap stops the chair.

Runs three short sessions (simulated time): clean, with isolated dropped/garbage/duplicated
Falcon frames, and with a 200 ms hole in the user's Falcon link. Prints what was discarded,
the fault, and how fast the chair got zero velocity. Recordings go to examples/output/.

    python examples/io_faults.py
"""

from __future__ import annotations

import os

import numpy as np

from ladjax.io.falcon import LinkFaults
from ladjax.io.record import read_recording
from ladjax.io.session import SimSessionConfig, run_sim_session

OUT = os.path.join(os.path.dirname(__file__), "output")


def session(name: str, faults: LinkFaults | None) -> None:
    path = os.path.join(OUT, f"io_faults_{name}.mcap")
    cfg = SimSessionConfig(duration=4.0, record=path, overwrite=True, user_faults=faults, cycle=2.0)
    summary, _, _ = run_sim_session(cfg)
    dev = summary["devices"]["user"]
    print(
        f"{name:>9}: user falcon frames ok {dev['frames_ok']}, bad {dev['frames_bad']}, "
        f"dropped {dev['dropped']}, stale {dev['stale']}, bytes discarded {dev['bytes_discarded']}"
    )
    for f in summary["faults"]:
        rec = read_recording(path)
        zero = next(
            t for t, p in rec["/chair/command"] if t >= f["time"] and not np.any(p["command"])
        )
        print(
            f"{'':>11}fault {f['kind']} at {f['time']:.3f} s ({f['detail']}); "
            f"chair commanded 0 at {zero:.3f} s"
        )


def main() -> None:
    os.makedirs(OUT, exist_ok=True)
    session("clean", None)
    session("isolated", LinkFaults(drop={500, 900}, garbage={700}, duplicate={1300}, late={1500}))
    session("gap", LinkFaults(drop=set(range(1500, 1700))))


if __name__ == "__main__":
    main()
