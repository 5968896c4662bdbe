"""A sparse online GP fed one sample at a time from Python, as a live loop feeds it.

Two ways to call it, both compiled once and both giving the numbers of ``lax.scan``:

- ``gp.update(state, x, y)`` called eagerly runs a program compiled ahead of time for the
  arguments' signature: the first call checks the arguments and compiles, later calls with
  the same signature go straight to it, numpy inputs included. It passes the state's 18
  arrays in and out on every call.
- ``sogp.live(gp)`` runs the same update on a packed state (a few buffers, donated) and
  returns the step's ``UpdateInfo`` as one host vector: the cheapest call from Python.

The learner is built with ``refactor_every=0``, so that no step pays for a periodic O(C^3)
re-factorisation (the default, every 64 deletions, is a latency spike at large capacities).
The script prints the median and 99th percentile of each path's calls and checks both
against the same samples in ``lax.scan``.

    python examples/sogp_one_sample_at_a_time.py --capacity 50 --steps 2000
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ladjax import sogp


def percentiles(times) -> str:
    us = np.asarray(times[10:]) * 1e6  # the first calls compile
    return f"median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--capacity", type=int, default=50, help="basis vectors")
    ap.add_argument("--steps", type=int, default=2000, help="samples fed one at a time")
    args = ap.parse_args()

    tau, dim = 10, 19
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(args.steps, tau, dim)).astype(np.float32)  # (T, tau, d) windows
    ys = np.sin(xs[:, -1, 0]) + 0.1 * rng.normal(size=args.steps).astype(np.float32)

    gp = sogp.regressor(capacity=args.capacity, tau=tau, dim=dim, refactor_every=0)
    start = gp.init(gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01, dtype=np.float32))

    state, times = start, []
    for x, y in zip(xs, ys, strict=True):
        t0 = time.perf_counter()
        state, _ = gp.update(state, x, float(y))  # numpy window, float target
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    print(f"capacity {args.capacity}: {int(state.size)} BVs, {int(state.n_deleted)} deletions")
    print(f"gp.update, eager:  {percentiles(times)}")

    live = sogp.live(gp)
    packed, times = live.pack(start), []
    for x, y in zip(xs, ys, strict=True):
        t0 = time.perf_counter()
        packed, info = live.update(packed, x, y)  # donates packed: carry on with the new one
        float(info.var)  # the step's diagnostics, read on the host
        times.append(time.perf_counter() - t0)
    print(f"sogp.live(gp):     {percentiles(times)}")

    scanned, _ = jax.lax.scan(lambda s, xy: gp.update(s, *xy), start, (xs, ys))
    for name, got in (("eager", state), ("live", live.unpack(packed))):
        err = float(np.max(np.abs(np.asarray(scanned.mean) - np.asarray(got.mean))))
        print(f"{name} vs lax.scan: max |mean difference| {err:.1e}")
        assert err < 1e-4


if __name__ == "__main__":
    main()
