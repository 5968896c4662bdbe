"""A host loop that calls the LAD step once a sample, as a live robot does (ladjax.policy.live).

The synthetic 2-D assistance task (``ladjax.data.assistance_task``) is fed one sample at a
time, with numpy arrays, the way a driver loop at 10 Hz feeds sensor readings: first a
demonstration (every sample labelled: predict, then learn), then a fresh drive with no labels,
where the model's ``command`` goes to the actuators. The loop runs on
``ladjax.policy.live(model)``: the same step on a packed state, taking one vector and
returning one, which costs fewer arrays a call than ``model.step``. It prints the per-call
latency of both ways, checks that they computed the same thing, and saves the model.

Run:  python examples/lad_live_loop.py [--k-max 10] [--steps 1500]
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from ladjax import data, policy
from ladjax.data import EnvironmentState, Label, Observation, UserState

OUT = os.path.join(os.path.dirname(__file__), "output")


def samples(demo, labelled: bool):
    """One (observation, label) pair of numpy arrays a step, as a sensor loop would make."""
    o, lab = jax.tree_util.tree_map(np.asarray, (demo.observation, demo.label))
    for t in range(o.user.velocity.shape[0]):
        obs = Observation(
            UserState(o.user.velocity[t], o.user.command[t]),
            EnvironmentState(o.environment.laser[t]),
        )
        yield obs, (Label(h=lab.h[t], a=lab.a[t]) if labelled else None)


def percentiles(times) -> str:
    t = np.asarray(times) * 1e3
    return f"p50 {np.percentile(t, 50):.3f} ms, p99 {np.percentile(t, 99):.3f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k-max", type=int, default=10, help="experts per mixture")
    ap.add_argument("--steps", type=int, default=1500, help="samples in each drive")
    args = ap.parse_args()

    train, _ = data.assistance_task(args.steps, seed=0)
    test, _ = data.assistance_task(args.steps, seed=1)
    model = policy.lad(k_max=args.k_max, donate=True)
    live = policy.live(model)  # float32, the dtype users run
    state = model.init(model.params(jnp.float32))
    packed = live.pack(state)  # a copy: ``state`` stays usable

    # Compile both programs of each way before the loop (as ladjax.io's runner does).
    first = next(samples(train, True))
    for label in (first[1], None):
        packed, _ = live.step(packed, first[0], label)
        state, out = model.step(state, first[0], label)
    jax.block_until_ready(out)

    timings = {"live demonstrate": [], "tree demonstrate": [], "live assist": [], "tree assist": []}
    commands = []
    for phase, demo, labelled in (("demonstrate", train, True), ("assist", test, False)):
        for obs, label in samples(demo, labelled):
            t0 = time.perf_counter()
            packed, out = live.step(packed, obs, label)
            command, assist = out.command, bool(out.assist)  # what goes to the actuators
            timings[f"live {phase}"].append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            state, ref = model.step(state, obs, label)
            ref_command = np.asarray(ref.command)
            timings[f"tree {phase}"].append(time.perf_counter() - t0)
            if not np.array_equal(command, ref_command):
                raise SystemExit(
                    f"the two ways disagree at a {phase} step: {command} {ref_command}"
                )
            if phase == "assist":
                commands.append((assist, command))

    print(f"K_max = {args.k_max}, {args.steps} samples a drive, one call a sample:")
    for name, times in timings.items():
        print(f"  {name:17s} {percentiles(times)}")
    assisted = sum(a for a, _ in commands)
    h = np.asarray(test.label.h)
    print(
        f"fresh drive: the model took over on {assisted} of {len(commands)} steps "
        f"(the assistant helped on {int(h.sum())})"
    )

    same = all(
        np.array_equal(a, b)
        for a, b in zip(
            jax.tree_util.tree_leaves(live.unpack(packed)),
            jax.tree_util.tree_leaves(state),
            strict=True,
        )
    )
    print(f"final states bit-identical: {same}")
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "lad_live_model.npz")
    policy.save_model(path, model.config, live.unpack(packed))
    print(f"saved {path}")
    if not same:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
