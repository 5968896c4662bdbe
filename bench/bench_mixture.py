"""Per-step cost of the online mixture of experts (CPU; vmapped on a GPU; float32). Writes JSON.

Stream: ``K_max`` well-separated clusters (centres ``N(0, 10^2)`` per input, the windows
``N(centre, 1)`` around them; d = 19, tau = 10, length-scale 10), a random cluster per step, so
one expert spawns per cluster and every expert fills to capacity (on most steps a full update
plus a deletion: the worst case). An i.i.d. stream would not do: kernel k-means routes most
novel samples to the expert whose BVs are most spread out (its ``S_k / m_k^2`` is smallest),
so one expert would fill and the others stay nearly empty.
Each configuration first runs a warm-up stream (to fill the experts), then the timed stream
from the filled state, both inside one jitted ``lax.scan``; the figure is seconds per step.

- ``grid``: per-step cost against the allocated slots ``K_max x (capacity + 1)``;
- ``paper``: 10 experts x 50 BVs against 1 expert x 500 BVs (paper §4.2: 2.5 s per iteration
  for their single 500-BV model; the authors' C++ about 7.5 ms per step at 500 BVs).

With ``--vmap N`` (meant for one GPU) every case advances ``N`` independent configurations
together (``vmap`` inside ``scan``, the same stream for all, noise levels spread over
``[0.005, 0.05]``; an unbatched step counter drives the re-factorisation schedule, so it stays
a branch): the figures are seconds per vmapped step, per configuration-step and
configuration-steps per second. The mixture is filled once, unbatched, then copied ``N``
times. The JSON is rewritten after every case, so a run cut short keeps what it measured.

Usage::

    python bench/bench_mixture.py --out bench/results/bench_mixture_cpu.json
    python bench/bench_mixture.py --vmap 4096 --out bench/results/bench_mixture_gpu.json
    python bench/bench_mixture.py --quick --out /tmp/bench_mixture.json
    python bench/bench_mixture.py --plot-only bench/results/bench_mixture_cpu.json

With matplotlib installed it also writes the plot (time per step against slots, one line per
capacity) next to the JSON, as ``.png``.
"""

from __future__ import annotations

import argparse
import functools
import os
import time

import jax
import jax.numpy as jnp
import numpy as np
from common import machine_info, summarize, time_repeats, write_json

from ladjax import mixture, sogp

D, TAU = 19, 10


def make_runner(k_max: int, capacity: int, w_gen: float):
    """The jitted scan over a stream and an empty mixture (float32)."""
    gp = sogp.regressor(capacity=capacity, tau=TAU, dim=D)
    ome = mixture.mixture(gp, k_max=k_max)
    params = gp.params(lengthscale=10.0, amplitude=0.1, noise=0.01, dtype=jnp.float32)
    state = ome.init(params, w_gen=w_gen)

    @jax.jit
    def run(state, xs, ys):
        def step(s, xy):
            s, info = ome.update(s, xy[0], xy[1])
            return s, info.expert

        return jax.lax.scan(step, state, (xs, ys))

    return run, state


def stream(n: int, n_clusters: int, seed: int):
    """``(windows (n, tau, d), targets (n,))`` float32 from ``n_clusters`` fixed clusters."""
    centres = np.random.default_rng(12345).normal(0.0, 10.0, (n_clusters, 1, D))
    rng = np.random.default_rng(seed)
    which = rng.integers(0, n_clusters, n)
    xs = (centres[which] + rng.normal(0.0, 1.0, (n, TAU, D))).astype(np.float32)
    ys = np.sin(xs[:, -1, 0]).astype(np.float32)
    return jnp.asarray(xs), jnp.asarray(ys)


def filled_mixture(k_max: int, capacity: int, steps: int, w_gen: float):
    """The jitted unbatched runner, the mixture and its state after the warm-up stream."""
    run, state = make_runner(k_max, capacity, w_gen)
    warm_x, warm_y = stream(max(steps, 5 * k_max * (capacity + 1)), k_max, 0)
    filled, _ = run(state, warm_x, warm_y)
    return run, jax.block_until_ready(filled)


def fill_stats(filled) -> dict:
    return {
        "experts_active": int(filled.active.sum()),
        "mean_bvs_per_expert": float(np.mean(np.asarray(filled.experts.size)[filled.active])),
    }


def measure(k_max: int, capacity: int, steps: int, repeats: int, w_gen: float = 0.5) -> dict:
    run, filled = filled_mixture(k_max, capacity, steps, w_gen)
    xs, ys = stream(steps, k_max, 1)
    fn = functools.partial(lambda: jax.block_until_ready(run(filled, xs, ys)))
    fn()  # same shapes: no recompilation
    secs = time_repeats(fn, repeats)
    per_step = summarize([s / steps for s in secs])
    return {
        "k_max": k_max,
        "capacity": capacity,
        "slots": k_max * (capacity + 1),
        "steps": steps,
        **fill_stats(filled),
        "seconds_per_step": per_step,
    }


def measure_vmap(
    k_max: int, capacity: int, n: int, steps: int, repeats: int, w_gen: float = 0.5
) -> dict:
    """``n`` configurations (noise levels) of one filled mixture, advanced together."""
    _, filled = filled_mixture(k_max, capacity, steps, w_gen)
    ome = mixture.mixture(sogp.regressor(capacity=capacity, tau=TAU, dim=D), k_max=k_max)

    def with_noise(one, ln):
        e = one.experts
        p = e.params._replace(log_noise=jnp.full_like(e.params.log_noise, ln))
        return one._replace(experts=e._replace(params=p))

    log_noise = jnp.log(jnp.linspace(0.005, 0.05, n, dtype=jnp.float32))
    states = jax.block_until_ready(jax.vmap(with_noise, in_axes=(None, 0))(filled, log_noise))
    del filled

    @jax.jit
    def run(ss, xs, ys):
        def body(carry, xy):
            ss, t = carry
            ss, _ = jax.vmap(lambda s: ome.update(s, xy[0], xy[1], step=t))(ss)
            return (ss, t + 1), None

        return jax.lax.scan(body, (ss, jnp.int32(0)), (xs, ys))[0][0]

    xs, ys = stream(steps, k_max, 1)
    t0 = time.perf_counter()
    out = jax.block_until_ready(run(states, xs, ys))
    first_call_s = time.perf_counter() - t0
    stats = fill_stats(jax.tree_util.tree_map(lambda a: a[0], out))
    del out
    secs = time_repeats(lambda: jax.block_until_ready(run(states, xs, ys)), repeats)
    state_bytes = sum(a.nbytes for a in jax.tree_util.tree_leaves(states))
    return {
        "k_max": k_max,
        "capacity": capacity,
        "slots": k_max * (capacity + 1),
        "n_configs": n,
        "steps": steps,
        "state_bytes": state_bytes,
        "first_call_s": first_call_s,
        **stats,
        "seconds_per_vmapped_step": summarize([s / steps for s in secs]),
        "seconds_per_config_step": summarize([s / (steps * n) for s in secs]),
        "config_steps_per_s": summarize([steps * n / s for s in secs]),
    }


def main_vmap(args) -> None:
    """The vmapped cases: a slot grid at capacity 50, then 10 x 50 against 1 x 500."""
    n = args.vmap
    if args.quick:
        grid_cases, paper_cases, steps, repeats = ((1, 10), (4, 10)), ((2, 25),), 20, 2
    else:
        grid_cases = tuple((k, 50) for k in (1, 5, 10, 20))
        paper_cases, steps, repeats = ((10, 50), (1, 500)), args.steps, args.repeats
    payload = {
        "benchmark": "mixture_vmap",
        "dtype": "float32",
        "dim": D,
        "tau": TAU,
        "n_configs": n,
        "machine": machine_info(),
        "grid": [],
        "paper_comparison": [],
        "failed": [],
    }
    for key, cases in (("grid", grid_cases), ("paper_comparison", paper_cases)):
        for k, cap in cases:
            done = [r for r in payload["grid"] if (r["k_max"], r["capacity"]) == (k, cap)]
            try:
                r = done[0] if done else measure_vmap(k, cap, n, steps, repeats)
            except Exception as e:  # e.g. out of GPU memory: keep the other cases
                payload["failed"].append({"k_max": k, "capacity": cap, "error": repr(e)[:500]})
                print(f"vmap {n}: K_max={k} capacity={cap} FAILED: {e!r}"[:600], flush=True)
                continue
            payload[key].append(r)
            print(
                f"vmap {n}: K_max={k:3d} capacity={cap:3d} slots={r['slots']:5d} "
                f"{1e3 * r['seconds_per_vmapped_step']['median']:.3f} ms/vmapped step, "
                f"{1e9 * r['seconds_per_config_step']['median']:.1f} ns/config-step, "
                f"{r['config_steps_per_s']['median'] / 1e6:.3f} M config-steps/s "
                f"(first call {r['first_call_s']:.1f} s)",
                flush=True,
            )
            write_json(args.out, payload)
    write_json(args.out, payload)


def plot(path: str) -> None:
    """``<path>.png``: median seconds per step against ``K_max x (capacity + 1)``."""
    import json

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: no plot")
        return
    with open(path) as f:
        res = json.load(f)
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for cap in sorted({r["capacity"] for r in res["grid"]}):
        rows = sorted((r for r in res["grid"] if r["capacity"] == cap), key=lambda r: r["slots"])
        ax.plot(
            [r["slots"] for r in rows],
            [1e3 * r["seconds_per_step"]["median"] for r in rows],
            "o-",
            label=f"capacity {cap}",
        )
    for r in res["paper_comparison"]:
        ax.plot(r["slots"], 1e3 * r["seconds_per_step"]["median"], "k^")
        ax.annotate(
            f"{r['k_max']} x {r['capacity']}", (r["slots"], 1e3 * r["seconds_per_step"]["median"])
        )
    ax.set_xlabel("allocated slots K_max x (capacity + 1)")
    ax.set_ylabel("ms per step (median)")
    ax.set_title(f"mixture update, {res['machine']['cpu_count']} CPU cores, float32")
    ax.legend()
    out = os.path.splitext(path)[0] + ".png"
    fig.savefig(out, dpi=120, bbox_inches="tight")
    print(f"wrote {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bench/results/bench_mixture_cpu.json")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="small grid, few steps")
    ap.add_argument("--plot-only", metavar="JSON", help="only plot an existing result")
    ap.add_argument(
        "--vmap", type=int, default=0, metavar="N", help="vmap over N configurations (GPU)"
    )
    args = ap.parse_args()
    if args.plot_only:
        plot(args.plot_only)
        return
    if args.vmap:
        main_vmap(args)
        return
    if args.quick:
        k_maxes, capacities, steps, repeats = (1, 4), (10, 25), 100, 3
    else:
        k_maxes, capacities, steps, repeats = (
            (1, 2, 5, 10, 20),
            (10, 25, 50),
            args.steps,
            args.repeats,
        )
    grid = []
    for cap in capacities:
        for k in k_maxes:
            r = measure(k, cap, steps, repeats)
            grid.append(r)
            print(
                f"K_max={k:3d} capacity={cap:3d} slots={r['slots']:5d} "
                f"{1e3 * r['seconds_per_step']['median']:.3f} ms/step"
            )
    # Linearity: per capacity, a least-squares line of time against slots (the per-expert
    # update is O(capacity^2) and over, so lines of different capacities differ in slope).
    fit = {}
    for cap in capacities:
        rows = [r for r in grid if r["capacity"] == cap]
        slots = np.array([r["slots"] for r in rows], float)
        t = np.array([r["seconds_per_step"]["median"] for r in rows])
        a = np.stack([slots, np.ones_like(slots)], 1)
        coef, *_ = np.linalg.lstsq(a, t, rcond=None)
        fit[str(cap)] = {
            "seconds_per_slot": float(coef[0]),
            "intercept_seconds": float(coef[1]),
            "max_relative_residual": float(np.max(np.abs(a @ coef - t) / t)),
        }
    paper = []
    for k, cap in ((10, 50), (1, 500)):
        if args.quick:
            break
        r = measure(k, cap, min(steps, 200), repeats)
        paper.append(r)
        print(f"paper: {k} x {cap} BVs: {1e3 * r['seconds_per_step']['median']:.3f} ms/step")
    write_json(
        args.out,
        {
            "benchmark": "mixture",
            "dtype": "float32",
            "dim": D,
            "tau": TAU,
            "machine": machine_info(),
            "grid": grid,
            "linear_fit_by_capacity": fit,
            "paper_comparison": paper,
        },
    )
    plot(args.out)


if __name__ == "__main__":
    main()
