"""Sparse online GP update latency (CPU) and vmapped throughput (GPU). Writes JSON.

Two streams, d = 19 features, tau = 10, float32:

- ``iid``: independent random windows, so every step is a full update plus a deletion once
  the model is full (the worst case);
- ``mackey_glass``: sliding windows over a 19-lag delay embedding of a Mackey–Glass series
  (mostly projected updates once the model has seen the attractor).

Figures: per step inside ``lax.scan`` (the replay/sweep path), per single jitted call
(the live path; includes dispatch), and with ``--vmap N`` the GP-updates per second of ``N``
independent GPs advanced together (``vmap`` inside ``scan``), meant for one GPU.

On a small multi-core CPU the XLA runtime's hand-offs between cores dominate a step this
small; pinning the process to one core (``--pin-cpu 0``, or ``taskset -c 0``) removes them
and most of the jitter (the JSON records which was used).

Usage::

    python bench/bench_sogp.py --out bench/results/sogp_cpu.json
    python bench/bench_sogp.py --pin-cpu 0 --out bench/results/sogp_cpu_pinned.json
    python bench/bench_sogp.py --vmap 4096 --capacities 50 --out bench/results/sogp_gpu.json
"""

from __future__ import annotations

import argparse
import os
import sys
import time

if "--pin-cpu" in sys.argv:  # must happen before JAX starts its threads
    os.sched_setaffinity(0, {int(sys.argv[sys.argv.index("--pin-cpu") + 1])})

import jax
import jax.numpy as jnp
import numpy as np
from common import machine_info, summarize, time_repeats, write_json

from ladjax import data, sogp

D, TAU = 19, 10


def stream(kind: str, n: int, seed: int = 0):
    """``(windows (n, tau, d), targets (n,))`` float32."""
    rng = np.random.default_rng(seed)
    if kind == "iid":
        x = rng.normal(0.0, 1.0, (n, TAU, D))
        y = np.sin(x[:, -1, 0]) + 0.1 * rng.normal(size=n)
        return jnp.asarray(x, jnp.float32), jnp.asarray(y, jnp.float32)
    s = data.mackey_glass(n + TAU + D + 1, noise_std=0.01, seed=seed)
    lags = np.stack([s[D - 1 - j : len(s) - 1 - j] for j in range(D)], axis=1)  # (., D)
    w, _ = data.windows_of(jnp.asarray(lags), TAU)
    y = s[D:]
    return jnp.asarray(w[TAU:][:n], jnp.float32), jnp.asarray(y[TAU:][:n], jnp.float32)


def make(capacity: int):
    gp = sogp.regressor(capacity=capacity, tau=TAU, dim=D)
    params = gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01, eps=1e-3, dtype=jnp.float32)
    return gp, params


def warm_state(gp, params, x, y):
    """A model filled to capacity on the first part of the stream (a realistic state)."""
    fill = jax.jit(
        lambda s, x, y: jax.lax.scan(lambda s, xy: (gp.update(s, *xy)[0], None), s, (x, y))[0]
    )
    return jax.block_until_ready(fill(gp.init(params), x, y))


def bench_scan(capacity: int, kind: str, steps: int, repeats: int) -> dict:
    gp, params = make(capacity)
    x, y = stream(kind, steps + 2 * capacity + 50)
    state = warm_state(gp, params, x[: 2 * capacity + 50], y[: 2 * capacity + 50])
    xs, ys = x[-steps:], y[-steps:]

    @jax.jit
    def run(s, xs, ys):
        def body(s, xy):
            s, info = gp.update(s, *xy)
            return s, (info.full, info.deleted >= 0)

        return jax.lax.scan(body, s, (xs, ys))

    out = jax.block_until_ready(run(state, xs, ys))
    full_frac = float(jnp.mean(out[1][0]))
    del_frac = float(jnp.mean(out[1][1]))
    times = time_repeats(lambda: jax.block_until_ready(run(state, xs, ys)), repeats)
    per_step_us = [t / steps * 1e6 for t in times]
    return {
        "capacity": capacity,
        "stream": kind,
        "steps": steps,
        "full_update_fraction": full_frac,
        "deletion_fraction": del_frac,
        "scan_us_per_step": summarize(per_step_us),
    }


def bench_call(capacity: int, kind: str, calls: int) -> dict:
    gp, params = make(capacity)
    x, y = stream(kind, calls + 2 * capacity + 50)
    state = warm_state(gp, params, x[: 2 * capacity + 50], y[: 2 * capacity + 50])
    step = jax.jit(gp.update)
    noop = jax.jit(lambda s, x, y: (s, x))
    xs, ys = np.asarray(x[-calls:]), np.asarray(y[-calls:])
    jax.block_until_ready(step(state, xs[0], ys[0]))
    jax.block_until_ready(noop(state, xs[0], ys[0]))
    lat, disp = [], []
    s = state
    for i in range(calls):
        t0 = time.perf_counter()
        s, _ = step(s, xs[i], ys[i])
        jax.block_until_ready(s)
        lat.append((time.perf_counter() - t0) * 1e6)
    for i in range(calls):
        t0 = time.perf_counter()
        jax.block_until_ready(noop(state, xs[i], ys[i]))
        disp.append((time.perf_counter() - t0) * 1e6)
    return {
        "capacity": capacity,
        "stream": kind,
        "calls": calls,
        "call_us": summarize(lat),
        "call_p99_us": float(np.percentile(lat, 99)),
        "dispatch_only_us": summarize(disp),
    }


def bench_vmap(capacity: int, kind: str, n_gps: int, steps: int, repeats: int) -> dict:
    gp, params = make(capacity)
    x, y = stream(kind, steps + 2 * capacity + 50)
    state = warm_state(gp, params, x[: 2 * capacity + 50], y[: 2 * capacity + 50])
    # n_gps independent GPs: same stream, different noise levels (a sweep).
    noise = jnp.linspace(0.005, 0.05, n_gps, dtype=jnp.float32)
    states = jax.vmap(lambda ln: state._replace(params=state.params._replace(log_noise=ln)))(
        jnp.log(noise)
    )
    xs, ys = x[-steps:], y[-steps:]
    period = gp.config.refactor_every

    @jax.jit
    def run(ss, xs, ys):
        def body(carry, xy):
            ss, t = carry
            now = (t + 1) % period == 0  # unbatched schedule: a real branch under vmap
            ss, _ = jax.vmap(lambda s: gp.update(s, *xy, refactor_now=now))(ss)
            return (ss, t + 1), None

        return jax.lax.scan(body, (ss, jnp.int32(0)), (xs, ys))[0][0]

    jax.block_until_ready(run(states, xs, ys))
    times = time_repeats(lambda: jax.block_until_ready(run(states, xs, ys)), repeats)
    rate = [n_gps * steps / t for t in times]
    return {
        "capacity": capacity,
        "stream": kind,
        "n_gps": n_gps,
        "steps": steps,
        "gp_updates_per_s": summarize(rate),
        "us_per_vmapped_step": summarize([t / steps * 1e6 for t in times]),
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--capacities", type=int, nargs="+", default=[10, 50, 200, 500])
    ap.add_argument("--streams", nargs="+", default=["iid", "mackey_glass"])
    ap.add_argument("--steps", type=int, default=2000, help="scan length per timing")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--calls", type=int, default=500, help="single jitted calls per case")
    ap.add_argument("--vmap", type=int, default=0, help="also time N vmapped GPs")
    ap.add_argument("--vmap-steps", type=int, default=200)
    ap.add_argument("--skip-scalar", action="store_true", help="only the vmapped benchmark")
    ap.add_argument("--pin-cpu", type=int, default=None, help="run on this one CPU core")
    ap.add_argument("--out", default="bench/results/sogp.json")
    args = ap.parse_args()

    results = {
        "benchmark": "sogp_update",
        "d": D,
        "tau": TAU,
        "dtype": "float32",
        "machine": machine_info(),
    }
    scan_rows, call_rows, vmap_rows = [], [], []
    for cap in args.capacities:
        for kind in args.streams:
            if not args.skip_scalar:
                steps = args.steps if cap <= 200 else max(args.steps // 4, 200)
                row = bench_scan(cap, kind, steps, args.repeats)
                print(
                    f"scan  cap={cap:4d} {kind:13s} "
                    f"{row['scan_us_per_step']['median']:9.1f} us/step "
                    f"(full {row['full_update_fraction']:.2f}, "
                    f"delete {row['deletion_fraction']:.2f})"
                )
                scan_rows.append(row)
                crow = bench_call(cap, kind, args.calls if cap <= 200 else args.calls // 5)
                print(
                    f"call  cap={cap:4d} {kind:13s} {crow['call_us']['median']:9.1f} us/call "
                    f"(dispatch alone {crow['dispatch_only_us']['median']:.1f} us)"
                )
                call_rows.append(crow)
            if args.vmap:
                vrow = bench_vmap(cap, kind, args.vmap, args.vmap_steps, args.repeats)
                print(
                    f"vmap  cap={cap:4d} {kind:13s} n={args.vmap}: "
                    f"{vrow['gp_updates_per_s']['median'] / 1e6:.2f} M GP-updates/s"
                )
                vmap_rows.append(vrow)
    results.update(scan=scan_rows, call=call_rows, vmap=vmap_rows)
    write_json(args.out, results)


if __name__ == "__main__":
    main()
