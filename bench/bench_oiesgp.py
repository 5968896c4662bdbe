"""OIESGP (sparse online GP + SNGD) step cost, rebuild cost, vmapped throughput. Writes JSON.

Capacity 50, d = 19, tau = 10, float32, i.i.d. windows. Figures:

- per step inside ``lax.scan`` with adaptation on (amortised over the SNGD schedule) and off;
- the rebuild on its own (``"bvs"`` and ``"sites"``), per call inside a scan;
- with ``--vmap N``: N configurations advanced together with an unbatched step counter; the
  cost of a step without a scheduled rebuild against a step with SNGD off.

Usage::

    python bench/bench_oiesgp.py --out bench/results/oiesgp_cpu.json
    python bench/bench_oiesgp.py --vmap 8 4096 --out bench/results/oiesgp_gpu.json
"""

from __future__ import annotations

import argparse
import os
import sys

if "--pin-cpu" in sys.argv:  # must happen before JAX starts its threads
    os.sched_setaffinity(0, {int(sys.argv[sys.argv.index("--pin-cpu") + 1])})

import jax
import jax.numpy as jnp
import numpy as np
from common import machine_info, summarize, time_repeats, write_json

from ladjax import sogp

D, TAU, CAP = 19, 10, 50


def stream(n, seed=0):
    r = np.random.default_rng(seed)
    x = r.normal(0.0, 1.0, (n, TAU, D))
    return jnp.asarray(x, jnp.float32), jnp.asarray(np.sin(x[:, -1, 0]), jnp.float32)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--vmap", type=int, nargs="*", default=[8])
    ap.add_argument("--skip-scalar", action="store_true")
    ap.add_argument("--pin-cpu", type=int, default=None, help="run on this one CPU core")
    ap.add_argument("--out", default="bench/results/oiesgp.json")
    args = ap.parse_args()

    model = sogp.oiesgp_regressor(CAP, TAU, D)
    plain = sogp.regressor(CAP, TAU, D)
    params = model.params(lengthscale=1.0, amplitude=0.05, noise=0.01, eps=1e-3, dtype=jnp.float32)
    xs, ys = stream(args.steps + 200)
    warm = jax.jit(
        lambda s, x, y: jax.lax.scan(lambda c, xy: (model.update(c, *xy)[0], None), s, (x, y))[0]
    )
    state = jax.block_until_ready(warm(model.init(params), xs[:200], ys[:200]))
    xs, ys = xs[200:], ys[200:]
    out = {
        "benchmark": "oiesgp",
        "capacity": CAP,
        "d": D,
        "tau": TAU,
        "dtype": "float32",
        "sngd": {"opt_interval": model.sngd.opt_interval},
        "machine": machine_info(),
    }

    if not args.skip_scalar:
        adapt = jax.jit(
            lambda s: jax.lax.scan(lambda c, xy: (model.update(c, *xy)[0], None), s, (xs, ys))[0]
        )
        off = jax.jit(
            lambda s: jax.lax.scan(lambda c, xy: (plain.update(c, *xy)[0], None), s, (xs, ys))[0]
        )
        jax.block_until_ready(adapt(state))
        jax.block_until_ready(off(state.gp))
        t_on = time_repeats(lambda: jax.block_until_ready(adapt(state)), args.repeats)
        t_off = time_repeats(lambda: jax.block_until_ready(off(state.gp)), args.repeats)
        out["scan_us_per_step_adaptive"] = summarize([t / args.steps * 1e6 for t in t_on])
        out["scan_us_per_step_sngd_off"] = summarize([t / args.steps * 1e6 for t in t_off])
        reps = 200
        for method in ("bvs", "sites"):

            def body(i, s, method=method):
                # a slightly different noise each time, so nothing is loop-invariant
                p = s.params._replace(log_noise=s.params.log_noise + 1e-6 * i.astype(jnp.float32))
                return sogp.rebuild(model.config, s, p, method=method)

            rb = jax.jit(lambda g, body=body: jax.lax.fori_loop(0, reps, body, g))
            jax.block_until_ready(rb(state.gp))
            t = time_repeats(lambda rb=rb: jax.block_until_ready(rb(state.gp)), args.repeats)
            out[f"rebuild_{method}_us"] = summarize([v / reps * 1e6 for v in t])
        print(
            f"adaptive {out['scan_us_per_step_adaptive']['median']:.1f} us/step, "
            f"SNGD off {out['scan_us_per_step_sngd_off']['median']:.1f} us/step, "
            f"rebuild bvs {out['rebuild_bvs_us']['median']:.0f} us, "
            f"sites {out['rebuild_sites_us']['median']:.0f} us"
        )

    rows = []
    for n in args.vmap:
        noise = jnp.linspace(0.005, 0.05, n, dtype=jnp.float32)
        states = jax.vmap(
            lambda ln: jax.tree_util.tree_map(lambda a: a, state)._replace(
                gp=state.gp._replace(params=state.gp.params._replace(log_noise=ln))
            )
        )(jnp.log(noise))
        period = model.sngd.opt_interval
        # steps whose counter never hits the SNGD schedule: no rebuild inside the timed scan
        t0 = 200 + 1

        def run_adapt(ss, xs, ys, t0):
            def body(c, xy):
                ss, t = c
                ss, _ = jax.vmap(lambda s: model.update(s, *xy, step=t))(ss)
                return (ss, t + 1), None

            return jax.lax.scan(body, (ss, t0), (xs, ys))[0][0]

        def run_off(gs, xs, ys, t0):
            def body(c, xy):
                gs, t = c
                now = (t + 1) % plain.config.refactor_every == 0
                gs, _ = jax.vmap(lambda s: plain.update(s, *xy, refactor_now=now))(gs)
                return (gs, t + 1), None

            return jax.lax.scan(body, (gs, t0), (xs, ys))[0][0]

        k = period - 2  # a run of steps strictly between two SNGD steps
        fa, fo = jax.jit(run_adapt), jax.jit(run_off)
        start = jnp.int32(t0 - (t0 % period))  # counter just after a step
        jax.block_until_ready(fa(states, xs[:k], ys[:k], start))
        jax.block_until_ready(fo(states.gp, xs[:k], ys[:k], start))
        ta = time_repeats(
            lambda: jax.block_until_ready(fa(states, xs[:k], ys[:k], start)), args.repeats
        )
        to = time_repeats(
            lambda: jax.block_until_ready(fo(states.gp, xs[:k], ys[:k], start)), args.repeats
        )
        full_len = min(len(ys), 20 * period)
        jax.block_until_ready(fa(states, xs[:full_len], ys[:full_len], start))
        tf = time_repeats(
            lambda: jax.block_until_ready(fa(states, xs[:full_len], ys[:full_len], start)),
            args.repeats,
        )
        row = {
            "n_configs": n,
            "us_per_step_no_rebuild": summarize([t / k * 1e6 for t in ta]),
            "us_per_step_sngd_off": summarize([t / k * 1e6 for t in to]),
            "us_per_step_amortised": summarize([t / full_len * 1e6 for t in tf]),
            "config_steps_per_s_amortised": summarize([n * full_len / t for t in tf]),
        }
        row["ratio_no_rebuild_over_off"] = (
            row["us_per_step_no_rebuild"]["median"] / row["us_per_step_sngd_off"]["median"]
        )
        print(
            f"vmap {n}: no-rebuild step {row['us_per_step_no_rebuild']['median']:.1f} us, "
            f"SNGD off {row['us_per_step_sngd_off']['median']:.1f} us "
            f"(ratio {row['ratio_no_rebuild_over_off']:.2f}), amortised "
            f"{row['config_steps_per_s_amortised']['median'] / 1e6:.2f} M config-steps/s"
        )
        rows.append(row)
    out["vmap"] = rows
    write_json(args.out, out)


if __name__ == "__main__":
    main()
