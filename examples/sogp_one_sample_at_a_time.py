"""A sparse online GP fed one sample at a time from Python, as a live loop feeds it.

``gp.update(state, x, y)`` called eagerly runs a program compiled ahead of time for the
arguments' signature (structure, shapes and dtypes): the first call checks the arguments and
compiles; every later call with the same signature goes straight to that program, numpy
inputs included. The update costs the same on every step (no periodic O(C^3)
re-factorisation), so a large capacity has no latency spikes either. The script prints the
median and 99th percentile of the calls and checks the result against the same samples in
``lax.scan``.

    python examples/sogp_one_sample_at_a_time.py --capacity 50 --steps 2000
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as np

from ladjax import sogp


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--capacity", type=int, default=50, help="basis vectors")
    ap.add_argument("--steps", type=int, default=2000, help="samples fed one at a time")
    args = ap.parse_args()

    tau, dim = 10, 19
    rng = np.random.default_rng(0)
    xs = rng.normal(size=(args.steps, tau, dim)).astype(np.float32)  # (T, tau, d) windows
    ys = np.sin(xs[:, -1, 0]) + 0.1 * rng.normal(size=args.steps).astype(np.float32)

    gp = sogp.regressor(capacity=args.capacity, tau=tau, dim=dim)
    state = gp.init(gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01))
    start = state
    times = []
    for x, y in zip(xs, ys, strict=True):
        t0 = time.perf_counter()
        state, _ = gp.update(state, x, float(y))  # numpy window, float target
        jax.block_until_ready(state)
        times.append(time.perf_counter() - t0)
    us = np.asarray(times[10:]) * 1e6  # the first call compiles
    print(f"capacity {args.capacity}: {int(state.size)} BVs, {int(state.n_deleted)} deletions")
    print(f"per call: median {np.median(us):.0f} us, p99 {np.percentile(us, 99):.0f} us")

    scanned, _ = jax.lax.scan(lambda s, xy: gp.update(s, *xy), start, (xs, ys))
    err = float(np.max(np.abs(np.asarray(scanned.mean) - np.asarray(state.mean))))
    print(f"one call a sample vs lax.scan: max |mean difference| {err:.1e}")
    assert err < 1e-4


if __name__ == "__main__":
    main()
