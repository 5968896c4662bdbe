"""Benchmark: what the standard ROS 2 view costs the recorder.

Writes one second of a session's heaviest stream (two Falcons at 1 kHz, batched ten samples
per message as the force loop records them) synchronously, with and without the standard
view (one ``FalconState`` per sample, packed by the direct CDR packer), and times the
packer against rosbags' own serialiser. The recorder runs on its own thread in a live
session, but it shares the GIL with the control loops, so its cost per second of session
is the number to watch.

    python bench/bench_recorder_standard.py [--repeats 7] [--out FILE]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import machine_info, summarize, time_repeats, write_json

from ladjax.io import ros2_messages as rm
from ladjax.io.mcap_write import Recorder

HERE = os.path.dirname(os.path.abspath(__file__))


def _batches(seconds: float = 1.0, rate: int = 1000, batch: int = 10):
    rng = np.random.default_rng(0)
    out = []
    for name in ("user", "demonstrator"):
        for k in range(0, int(seconds * rate), batch):
            t = [(k + i) / rate for i in range(batch)]
            out.append(
                (
                    f"/falcon/{name}",
                    t[0],
                    {
                        "t": t,
                        "position": rng.uniform(-0.05, 0.05, (batch, 3)).tolist(),
                        "encoders": rng.integers(-3000, 3000, (batch, 3)).tolist(),
                        "buttons": [0] * batch,
                        "homed": [True] * batch,
                        "fresh": [True] * batch,
                        "force": rng.uniform(-5, 5, (batch, 3)).tolist(),
                    },
                )
            )
    return out


def _one_second(standard: bool, batches) -> None:
    with tempfile.TemporaryDirectory() as d:
        rec = Recorder(os.path.join(d, "b.mcap"), {}, standard=standard)
        for topic, t, payload in batches:
            rec.write(topic, t, payload)
        rec.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "bench_recorder_standard.json"))
    args = ap.parse_args()
    if os.path.exists(args.out):
        raise SystemExit(f"{args.out}: exists; remove it or pass another --out")
    batches = _batches()
    results = {}
    for standard in (False, True):
        _one_second(standard, batches)  # warm-up
        results["with_standard" if standard else "json_only"] = summarize(
            time_repeats(lambda s=standard: _one_second(s, batches), args.repeats)
        )
    args_ = (0.1, [0.01, -0.02, 0.03], [100, -200, 300], 1, True, True, [0.5, 0.0, -0.5])
    n = 2000

    def packer():
        for _ in range(n):
            rm.falcon_state_cdr(*args_, "falcon_user")

    def rosbags():
        for _ in range(n):
            rm.serialize(rm.falcon_state(*args_, "falcon_user"), rm.FALCON_TYPE)

    per = {}
    for name, fn in (("direct_packer", packer), ("rosbags_serialize", rosbags)):
        fn()
        per[name + "_us_per_message"] = summarize(
            [s / n * 1e6 for s in time_repeats(fn, args.repeats)]
        )
    t = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    payload = {
        "benchmark": "recorder_standard_view",
        "what": "seconds to record 1 s of two 1 kHz Falcon streams (2000 samples)",
        "when": t,
        "machine": machine_info(),
        "record_one_second_s": results,
        "falcon_state": per,
    }
    write_json(args.out, payload)
    for k, v in results.items():
        print(
            f"{k}: median {v['median'] * 1e3:.1f} ms per session second (iqr {v['iqr'] * 1e3:.1f})"
        )
    for k, v in per.items():
        print(f"{k}: median {v['median']:.1f} us")


if __name__ == "__main__":
    main()
