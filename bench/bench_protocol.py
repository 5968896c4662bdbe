"""Cost of the §5 train/test protocol alone (:func:`ladjax.experiments.protocol.run_protocol`)
on the reproduction's demonstrations, under several ``XLA_FLAGS`` and permutation layouts.

Each variant runs in a fresh process (``XLA_FLAGS`` is read once, when JAX starts) with no
persistent compilation cache, and reports the first call (compilation included) and the
median of ``--repeats`` further calls, for the mixture and the single-expert model. This is
the stage that dominates ``ladjax reproduce`` on a GPU; ``bench_reproduce.py`` times the whole
command.

Example (a GPU machine)::

    python bench/bench_protocol.py --variants base,cmdbuf --perm-axis vmap \\
        --out bench/results/protocol_gpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import machine_info, summarize, write_json

VARIANTS = {
    "base": "--xla_gpu_autotune_level=0",
    # XLA command buffers (CUDA graphs) that also capture while loops and conditionals, so
    # a loop's predicate need not come back to the host on every trip.
    "cmdbuf": "--xla_gpu_autotune_level=0 --xla_gpu_enable_command_buffer="
    "FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL",
    "nocmdbuf": "--xla_gpu_autotune_level=0 --xla_gpu_enable_command_buffer=",
    # LLVM code generation split over threads
    "par": "--xla_gpu_autotune_level=0 --xla_gpu_enable_llvm_module_compilation_parallelism=true"
    " --xla_gpu_force_compilation_parallelism=16",
}


def _child(args) -> dict:
    import pickle

    import jax
    import jax.numpy as jnp
    import numpy as np

    from ladjax.experiments.protocol import permutation_orders, run_protocol, stack_params
    from ladjax.experiments.reproduce import default_model

    if args.demos:
        with open(args.demos, "rb") as f:
            demos = pickle.load(f)
    else:
        from ladjax.experiments.reproduce import horizon_steps, record_demonstrations
        from ladjax.sim import cached_env

        env = cached_env(course=args.course)
        n_steps = horizon_steps(env, args.seconds)
        demos, _ = record_demonstrations(env, args.n_demos, n_steps, 0)
    demos = jax.tree_util.tree_map(lambda x: x[: args.n_demos], demos)
    orders = np.stack(permutation_orders(args.n_demos, args.n_permutations, 0))
    out = {
        "configs": args.configs,
        "n_demos": args.n_demos,
        "n_permutations": args.n_permutations,
        "T": demos.n_steps,
    }
    models = {"mixture": default_model(k_max=args.k_max, capacity=args.capacity)}
    if not args.no_single:
        models["single"] = models["mixture"].replace(k_max=1)
    for name, cfg in models.items():
        # configurations that differ in traced values only (W_h spread over a range)
        w_h = np.linspace(0.4, 0.6, args.configs) if args.configs > 1 else [cfg.w_h]
        params = stack_params([cfg.replace(w_h=float(w)) for w in w_h], jnp.float32)
        kw = dict(
            perm_axis=args.perm_axis, held_out=name == "mixture", keep_first=name == "mixture"
        )
        t0 = time.perf_counter()
        runs = run_protocol(cfg, params, demos, orders, **kw)
        first = time.perf_counter() - t0
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            again = run_protocol(cfg, params, demos, orders, **kw)
            times.append(time.perf_counter() - t0)
        out[name] = {
            "first_call_s": first,
            "seconds": summarize(times),
            "median_test_auc": float(np.median(runs.auc_by_demo[..., -1])),
            "same_as_first": bool(np.array_equal(runs.auc_by_demo, again.auc_by_demo)),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--variants", default="base", help=f"comma-separated, of {sorted(VARIANTS)}")
    ap.add_argument("--perm-axis", default="vmap", choices=["auto", "vmap", "map"])
    ap.add_argument("--demos", help="a pickled Demonstration (default: record them in MJX)")
    ap.add_argument("--course", default="fig3a")
    ap.add_argument("--n-demos", type=int, default=10)
    ap.add_argument("--n-permutations", type=int, default=15)
    ap.add_argument("--k-max", type=int, default=50)
    ap.add_argument("--capacity", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=None, help="episode horizon [s]")
    ap.add_argument("--configs", type=int, default=1, help="configurations at once")
    ap.add_argument("--no-single", action="store_true")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(args)))
        return
    results = {}
    for v in args.variants.split(","):
        env = dict(os.environ, XLA_FLAGS=VARIANTS[v], JAX_ENABLE_COMPILATION_CACHE="false")
        cmd = [sys.executable, os.path.abspath(__file__), "--child", *sys.argv[1:]]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if proc.returncode != 0:
            results[v] = {"error": proc.stderr[-2000:]}
        else:
            results[v] = json.loads(proc.stdout.strip().splitlines()[-1])
        results[v]["process_s"] = time.perf_counter() - t0
        results[v]["xla_flags"] = VARIANTS[v]
        print(v, json.dumps(results[v])[:600], flush=True)
    payload = {
        "what": "run_protocol on the reproduction's demonstrations",
        "settings": vars(args),
        "machine": machine_info(),
        "variants": results,
    }
    if args.out:
        write_json(args.out, payload)
    failed = [v for v, r in results.items() if "error" in r]
    if failed:
        raise SystemExit(f"variants {failed} failed: {results[failed[0]]['error'][-500:]}")


if __name__ == "__main__":
    main()
