"""Learning assistance on simulated hardware: demonstrate, replay bitwise, then assist.

Two simulated Falcons (full frame codec and kinematics), the paired PD controllers with
limited control, a chair on python-can's virtual CAN bus and the LAD model's jitted step:

1. **demonstrate**: the impaired user drives laps (right turns clamped to 0.15 rad/s); the
   demonstrator takes over each hard right turn with the button; the LAD model learns when
   and how to help at 10 Hz while it happens. The session is recorded to MCAP.
2. **replay**: the recording goes through the same jitted step again; every leaf of the
   learned state is bitwise identical to the live one.
3. **assist**: the learned model is saved, loaded, and drives a session without the
   demonstrator: it takes over in the hard turns and lets go on the straights.

The model is Table 1 except the How-to-Help length-scale of the user features (0.5 instead of
0.1): with 0.1 the regressor's action falls to zero as soon as the chair's measured velocity
leaves the demonstrated one, so in closed loop it stops the chair in the turn and the
classifier keeps assisting. ``--table1`` runs the paper's values to see it.

    python examples/io_sim_session.py              # 48 s + 24 s of simulated time
    python examples/io_sim_session.py --realtime   # wall-clock loops with a force-loop thread
"""

from __future__ import annotations

import argparse
import os

import jax
import numpy as np

from ladjax import policy
from ladjax.data.demonstration import save_demonstrations
from ladjax.io.record import compile_demonstration, read_recording, replay
from ladjax.io.runner import lad_model
from ladjax.io.session import SimSessionConfig, run_sim_session

OUT = os.path.join(os.path.dirname(__file__), "output")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--demonstrate", type=float, default=48.0, help="demonstration [s]")
    ap.add_argument("--assist", type=float, default=24.0, help="assistance session [s]")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--table1", action="store_true", help="How-to-Help l_U = 0.1 (Table 1)")
    args = ap.parse_args()
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "io_session.mcap")
    config = policy.LADConfig()
    if not args.table1:
        config = config.replace(how_l_user=0.5)
    model = lad_model(config)  # K_max 50, capacity 50, float32, adaptive experts

    # 1. demonstrate: the model learns while the demonstrator helps
    cfg = SimSessionConfig(
        duration=args.demonstrate, realtime=args.realtime, record=path, overwrite=True
    )
    summary, runner, _ = run_sim_session(cfg, step=model)
    lad = summary["lad"]
    print(
        f"demonstrate: {summary['learner_steps']} steps, the demonstrator helped at "
        f"{summary['demonstrated_help_steps']}; learned from {lad['labelled_samples']} "
        f"labelled samples, grew {lad['experts_when']} when-to-help and {lad['experts_how']} "
        f"how-to-help experts; predicted h (before learning each) agreed "
        f"{100 * lad['agreement_with_demonstrator']:.0f} % of steps"
    )
    lat = summary["latency"]
    print(
        f"  step latency p50 {lat['step']['p50_ms']:.2f} ms, p99 {lat['step']['p99_ms']:.2f} ms"
        + (f"; overruns {lat['overruns']}" if args.realtime else "")
    )

    # 2. replay through the same jitted step: the learned state, bitwise
    rec = read_recording(path)
    res = replay(rec, model.step, model.init())
    for a, b in zip(
        jax.tree_util.tree_leaves(res.state), jax.tree_util.tree_leaves(runner.state), strict=True
    ):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    print(
        f"replay: {res.n_steps} steps, {res.digests_checked} digests, every state leaf "
        "bitwise identical"
    )
    demo = compile_demonstration(rec)
    save_demonstrations(os.path.join(OUT, "io_session.npz"), demo)

    # 3. assist: save, load, drive without the demonstrator
    model_path = os.path.join(OUT, "io_lad_model.npz")
    runner.save_model(model_path)
    loaded_config, state = policy.load_model(model_path)
    cfg = SimSessionConfig(
        duration=args.assist,
        mode="assist",
        realtime=args.realtime,
        record=os.path.join(OUT, "io_assist.mcap"),
        overwrite=True,
    )
    summary, _, _ = run_sim_session(cfg, step=lad_model(loaded_config), state=state)
    rec = read_recording(cfg.record)
    t = np.array([t for t, _ in rec["/learner/step"]])
    assist = np.array([p["assist"] for _, p in rec["/policy/output"]])
    phase = t % cfg.cycle / cfg.cycle
    turn = (phase > 5.5 / 12) & (phase < 8.0 / 12)  # where the demonstrator took over
    straight = (phase < 5.0 / 12) | (phase > 8.5 / 12)
    print(
        f"assist: {summary['assisted_steps']} of {summary['learner_steps']} steps assisted: "
        f"{100 * assist[turn].mean():.0f} % of the hard-turn steps, "
        f"{100 * assist[straight].mean():.0f} % of the straight ones; faults: "
        f"{summary['faults'] or 'none'}"
    )
    print(
        "  timeline (A: the model drives):\n  "
        + "".join("A" if a else "." for a in assist[: int(2 * cfg.cycle * 10)])
    )


if __name__ == "__main__":
    main()
