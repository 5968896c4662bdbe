"""Routing's kernel rows for a vmapped sweep, by slot count and layout. Writes JSON.

Eq. 7 routing evaluates the kernel between the current window and every BV window of every
expert: for ``C`` configurations, ``K`` experts and ``M = capacity + 1`` slots that is a
``(C, K, tau, d, M)`` read (the mixture's slot-last routing copy,
``MixtureState.route_basis``) reduced over the ``d`` features and recursed over the ``tau``
lags. This script times exactly that computation
(``ladjax.kernels.recursive_ard_slot_rows`` under two ``vmap``s, the window shared by all
configurations as in a sweep) for several slot counts, plus the feature-minor layout
``(C, K, M, tau, d)`` of the experts' own bases and a plain copy for the memory-bandwidth
scale.

On an H100 (4,096 configurations, K = 10; ``bench/results/routing_rows_gpu_H100.json``) it
measured 2.71 ms with 51 slots, 1.03 to 1.11 ms with 52, 56 or 64, 1.46 ms for the
feature-minor layout and 1.47 ms for the copy. An odd slot count likely keeps XLA from
vectorising the loads. These are the rows alone: padded to 56 inside the whole sweep they
did not make the sweep faster (README, GPU section).

    XLA_FLAGS=--xla_gpu_autotune_level=0 python bench/bench_routing.py --configs 4096
    python bench/bench_routing.py --configs 32          # CPU-sized
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from common import machine_info, summarize, time_repeats, write_json

from ladjax.kernels import recursive_ard, recursive_ard_slot_rows
from ladjax.kernels.params import RecursiveARDParams


def _params(rng, c, k, d):
    ll = jnp.asarray(rng.normal(size=(c, k, d)) * 0.1, jnp.float32)
    zero = jnp.zeros((c, k), jnp.float32)
    return RecursiveARDParams(log_lengthscale=ll, log_amplitude=zero, log_rho=zero)


def _time(fn, args, repeats):
    jax.block_until_ready(fn(*args))  # compile
    return summarize(time_repeats(lambda: jax.block_until_ready(fn(*args)), repeats))


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--configs", type=int, default=4096)
    ap.add_argument("--k-max", type=int, default=10)
    ap.add_argument("--tau", type=int, default=10)
    ap.add_argument("--dim", type=int, default=19)
    ap.add_argument("--slots", type=int, nargs="*", default=[51, 52, 56, 64])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--out", default="bench/results/routing_rows.json")
    args = ap.parse_args()

    c, k, tau, d = args.configs, args.k_max, args.tau, args.dim
    rng = np.random.default_rng(0)
    x = jnp.asarray(rng.normal(size=(tau, d)), jnp.float32)
    params = _params(rng, c, k, d)
    slot_last = jax.jit(jax.vmap(jax.vmap(recursive_ard_slot_rows, (0, 0, None)), (0, 0, None)))
    feature_minor = jax.jit(jax.vmap(jax.vmap(recursive_ard, (0, 0, None)), (0, 0, None)))

    rows = []
    for m in args.slots:
        basis = jnp.asarray(rng.normal(size=(c, k, tau, d, m)), jnp.float32)
        s = _time(slot_last, (params, basis, x), args.repeats)
        rows.append({"layout": "slot-last", "slots": m, "seconds": s})
        print(f"slot-last  (C, K, tau, d, {m}): {s['median'] * 1e3:.3f} ms")
        if m == args.slots[0]:
            copy = _time(jax.jit(lambda b: b * 2.0), (basis,), args.repeats)
            gb = 2 * basis.size * basis.dtype.itemsize / 1e9
            rows.append({"layout": "copy", "slots": m, "seconds": copy, "gb_moved": gb})
            print(f"copy x 2   ({gb:.2f} GB moved): {copy['median'] * 1e3:.3f} ms")
            fm = jnp.moveaxis(basis, -1, 2)  # (C, K, M, tau, d)
            del basis
            s = _time(feature_minor, (params, fm, x[None]), args.repeats)
            rows.append({"layout": "feature-minor", "slots": m, "seconds": s})
            print(f"feature-minor (C, K, {m}, tau, d): {s['median'] * 1e3:.3f} ms")
            del fm
        else:
            del basis
    for r in rows:
        r["bytes_read"] = c * k * tau * d * r["slots"] * 4
    write_json(
        args.out,
        {
            "machine": machine_info(),
            "settings": vars(args),
            "rows": rows,
        },
    )


if __name__ == "__main__":
    main()
