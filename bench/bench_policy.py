"""LAD step latency, replay throughput and sweep throughput. Writes JSON.

Paper settings: d = 19, tau = 10, capacity 50, float32, Table 1 hyper-parameters, adaptive
(OIESGP) experts. Figures:

- ``latency``: wall-clock time of one jitted ``step`` call (dispatch included) with **every
  expert slot filled** (``K_max`` experts of ``capacity`` BVs in both mixtures), while
  learning with ``h = 1`` in every label (``learn``: the worst case, both mixtures update
  and their SNGD/rebuild schedules fire every ``opt_interval`` labelled samples), learning
  with ``h = 1`` on the share of steps a Fig. 3a demonstration has (``learn_demo``, 20.8%:
  the regressor learns only there, the classifier at every step) and while assisting (no
  label); p50/p90/p99/max over ``--calls`` calls. ``live_learn``, ``live_learn_demo`` and
  ``live_assist`` time ``ladjax.policy.live(model).step`` on the same inputs (the packed
  state, numpy in and out, reading ``command`` and ``assist``), alternating with ``step``
  in blocks of 100 calls. Targets (issue): p50 <= 1 ms and p99 <= 3 ms at K_max = 50,
  p50 <= 0.5 ms at K_max = 10.
- ``replay``: steps/s of ``ladjax.policy.replay`` (prequential, inside ``lax.scan``).
- ``overhead`` (``--overhead``): where a call's time goes, in one process with the variants
  interleaved in blocks of 96 steps: ``step`` (as ``latency``'s ``learn``; and
  ``step_device_inputs``, with the observation and label already on the device), a jitted
  ``lax.scan`` of the same learning step over ``n`` steps per call for each ``--lengths``
  (time per call, and the fit ``per_call = fixed + n * per_step`` over the lengths' medians),
  and ``dispatch``: a jitted identity that takes and donates the same state, observation and
  label and returns a state and an output of the step's structure.
- ``sweep``: configuration-steps/s of ``ladjax.policy.sweep`` over ``C`` configurations on
  the default device (target on one GPU: >= 1e6 at K_max = 10).

Usage::

    python bench/bench_policy.py --pin-cpu 0 --out bench/results/policy_cpu.json
    python bench/bench_policy.py --skip-latency --skip-replay --sweep 1024 4096 \\
        --out bench/results/policy_gpu.json

``--sync-dispatch`` runs every CPU computation inline in the calling thread
(``jax.config.update("jax_cpu_enable_async_dispatch", False)`` before the first computation)
instead of handing it to JAX's dispatch thread: what a loop that calls ``step`` and waits for
it can use (ladjax's live runner pipelines the step and needs the default). The JSON records
which was used (``async_dispatch``).
"""

from __future__ import annotations

import argparse
import os
import sys

if "--pin-cpu" in sys.argv:  # must happen before JAX starts its threads
    os.sched_setaffinity(0, {int(sys.argv[sys.argv.index("--pin-cpu") + 1])})

import gc
import time

import jax
import jax.numpy as jnp
import numpy as np
from common import machine_info, summarize, write_json

if "--sync-dispatch" in sys.argv:  # before the first computation creates the CPU client
    jax.config.update("jax_cpu_enable_async_dispatch", False)

from ladjax import data, policy
from ladjax._compat import compiler_options as ladjax_compiler_options
from ladjax.data import EnvironmentState, Label, Observation, UserState
from ladjax.policy.experts import mixtures


def _centres(cfg, seed=0):
    r = np.random.default_rng(seed)
    return r.uniform(0.5, 4.0, size=(cfg.k_max, cfg.dim))


def _fill(cfg, mix, params, w_gen, centres, targets_fn, seed):
    """A mixture with ``K_max`` experts, each holding ``capacity`` BVs near its own centre."""
    r = np.random.default_rng(seed)
    k, m = cfg.k_max, cfg.capacity
    n = m + 10
    xs = centres[:, None, None, :] + 0.3 * r.normal(size=(k, n, cfg.tau, cfg.dim))
    xs = jnp.asarray(xs, jnp.float32)
    ys = jnp.asarray(targets_fn(r, (k, n)), jnp.float32)
    learner = mix.expert  # the public learner (an OIESGP or a SparseOnlineGP)

    def one(x, y):
        def body(s, xy):
            return learner.update(s, xy[0], xy[1])[0], None

        return jax.lax.scan(body, learner.init(params), (x, y))[0]

    experts = jax.jit(jax.vmap(one))(xs, ys)
    size = np.asarray((experts.gp if hasattr(experts, "gp") else experts).size)
    state = mix.init(params, w_gen=w_gen)
    state = state._replace(
        experts=experts,
        active=jnp.ones(k, bool),
        usage=jnp.full(k, n, jnp.int32),
        n_seen=jnp.asarray(k * n, jnp.int32),
    )
    state = mix.sync_routing(state)
    return state._replace(bv_sum=mix.bv_sums(state)), int(size.min())


def filled_state(cfg, params):
    when, how = mixtures(cfg)
    c = _centres(cfg)
    s0 = policy.init(cfg, params)
    ws, wmin = _fill(
        cfg, when, params.when, params.w_gen_when, c, lambda r, s: r.choice([-1.0, 1.0], s), 1
    )
    hs, hmin = _fill(
        cfg, how, params.how, params.w_gen_how, c, lambda r, s: r.normal(0, 0.3, (*s, 2)), 2
    )
    state = s0._replace(when=ws, how=hs)
    # own buffers for every leaf (some alias params), so the state can be donated
    return jax.tree_util.tree_map(lambda a: jnp.array(a, copy=True), state), min(wmin, hmin)


HELP_FRACTION_FIG3A = 955 / 4601
"""Share of the steps with ``h = 1`` in the ten Fig. 3a demonstrations of
``docs/results/fig3a_results.json`` (``demonstrations.help_steps`` over ``steps``)."""


def _obs_stream(cfg, n, seed=3, help_fraction=1.0):
    """``n`` observations near the experts' centres and labels with ``h = 1`` on a random
    ``help_fraction`` of them (1: every label, so both mixtures learn at every step)."""
    r = np.random.default_rng(seed)
    c = _centres(cfg)
    which = r.integers(0, cfg.k_max, size=n)
    feats = (c[which] + 0.3 * r.normal(size=(n, cfg.dim))).astype(np.float32)
    obs = [Observation(UserState(f[0:2], f[2:4]), EnvironmentState(f[4:19])) for f in feats]
    helps = r.random(n) < help_fraction if help_fraction < 1 else np.ones(n, bool)
    labels = [Label(h=np.bool_(h), a=r.normal(0, 0.3, 2).astype(np.float32)) for h in helps]
    return obs, labels


def latency(
    k_max: int, calls: int, donate: bool = True, help_fraction: float = HELP_FRACTION_FIG3A
) -> dict:
    cfg = policy.LADConfig(k_max=k_max)
    model = policy.lad(cfg, donate=donate)
    params = model.params(jnp.float32)
    state, min_size = filled_state(cfg, params)
    obs, labels = _obs_stream(cfg, calls + 50)
    _, demo_labels = _obs_stream(cfg, calls + 50, seed=4, help_fraction=help_fraction)
    live = policy.live(model) if donate else None
    packed = live.pack(state) if live else None  # a copy; both then see the same inputs
    # compile both programs of each
    for i in range(5):
        for lab in (labels[i], None):
            state, out = model.step(state, obs[i], lab)
            if live:
                packed, _ = live.step(packed, obs[i], lab)
    jax.block_until_ready(out)
    result = {
        "k_max": k_max,
        "capacity": cfg.capacity,
        "min_expert_size": min_size,
        "donate": donate,
        "help_fraction_demo": help_fraction,
    }
    gc.collect()
    streams = {"learn": labels, "learn_demo": demo_labels, "assist": [None] * calls}
    block = 100  # the two ways alternate in blocks of this many calls (this VM drifts)
    for mode, mode_labels in streams.items():
        times: dict[str, list[float]] = {mode: [], f"live_{mode}": []}
        for start in range(0, calls, block):
            for i in range(start, min(start + block, calls)):
                lab = mode_labels[i]
                t0 = time.perf_counter()
                new, out = model.step(state, obs[i], lab)
                jax.block_until_ready(out)
                jax.block_until_ready(new)
                times[mode].append(time.perf_counter() - t0)
                state = new
            if live is None:
                continue
            for i in range(start, min(start + block, calls)):
                lab = mode_labels[i]
                t0 = time.perf_counter()
                packed, out = live.step(packed, obs[i], lab)  # out is on the host
                _ = out.command, out.assist  # what a live loop reads
                jax.block_until_ready(packed)
                times[f"live_{mode}"].append(time.perf_counter() - t0)
        for key, ts in times.items():
            if not ts:
                continue
            t = np.asarray(ts) * 1e3
            result[key] = {
                "calls": len(ts),
                "p50_ms": float(np.percentile(t, 50)),
                "p90_ms": float(np.percentile(t, 90)),
                "p99_ms": float(np.percentile(t, 99)),
                "max_ms": float(t.max()),
                "mean_ms": float(t.mean()),
            }
            print(
                f"K_max={k_max} {key}: "
                + ", ".join(f"{k} {v:.3f}" for k, v in result[key].items() if k != "calls")
            )
    n_when, n_how = policy.count_experts(state)
    result["experts_after"] = [int(n_when), int(n_how)]
    return result


def overhead(k_max: int, blocks: int, lengths: list[int]) -> dict:
    """Per-call time of ``step`` against a jitted ``lax.scan`` of ``n`` steps and dispatch alone."""
    cfg = policy.LADConfig(k_max=k_max)
    model = policy.lad(cfg, donate=True)
    params = model.params(jnp.float32)
    state, _ = filled_state(cfg, params)
    block = 96  # a multiple of every usual length
    obs, labels = _obs_stream(cfg, block)
    obs_all, labels_all = (
        jax.tree_util.tree_map(lambda *a: np.stack(a), *xs) for xs in (obs, labels)
    )

    scan = jax.jit(
        lambda s, o, lab: jax.lax.scan(lambda s, xs: policy.step(cfg, s, *xs), s, (o, lab)),
        donate_argnums=0,
        compiler_options=ladjax_compiler_options(),
    )
    state, out0 = model.step(state, obs[0], labels[0])
    ident = jax.jit(
        lambda s, o, lab: (s, jax.tree_util.tree_map(jnp.zeros_like, out0)), donate_argnums=0
    )

    on_device = jax.device_put((obs, labels))
    variants = {
        "step": (1, lambda s, i: model.step(s, obs[i], labels[i])),
        "step_device_inputs": (1, lambda s, i: model.step(s, on_device[0][i], on_device[1][i])),
        "dispatch": (1, lambda s, i: ident(s, obs[i], labels[i])),
    }
    chunks = {}
    for n in lengths:
        chunks[n] = [
            jax.device_put(jax.tree_util.tree_map(lambda a: a[i : i + n], (obs_all, labels_all)))
            for i in range(0, block - n + 1, n)
        ]
        variants[f"scan_{n}"] = (n, lambda s, i, n=n: scan(s, *chunks[n][i]))
    times = {k: [] for k in variants}
    for _, f in variants.values():  # compile and warm every program
        for i in range(3):
            state, out = f(state, i)
    jax.block_until_ready(state)
    gc.collect()
    for _ in range(blocks):
        for k, (n, f) in variants.items():
            for i in range(block // n):
                t0 = time.perf_counter()
                state, out = f(state, i)
                jax.block_until_ready((state, out))
                times[k].append(time.perf_counter() - t0)
    result = {"k_max": k_max, "capacity": cfg.capacity, "block_steps": block, "blocks": blocks}
    for k, (n, _) in variants.items():
        t = np.asarray(times[k]) * 1e3
        p50 = float(np.percentile(t, 50))
        result[k] = {
            "steps_per_call": n,
            "calls": len(t),
            "p50_ms": p50,
            "p90_ms": float(np.percentile(t, 90)),
            "mean_ms": float(t.mean()),
            "p50_per_step_ms": p50 / n,
        }
    line = ", ".join(f"{k} {result[k]['p50_per_step_ms']:.3f}" for k in variants)
    if len(lengths) >= 2:
        med = [result[f"scan_{n}"]["p50_ms"] for n in lengths]
        per_step, fixed = np.polyfit(np.asarray(lengths, float), med, 1)
        result["scan_fit"] = {"fixed_ms": float(fixed), "per_step_ms": float(per_step)}
        line += f"; fit fixed {fixed:.3f} + {per_step:.3f}/step"
    print(f"overhead K_max={k_max}: {line}")
    return result


def replay_throughput(k_max: int, n_steps: int, repeats: int) -> dict:
    cfg = policy.LADConfig(k_max=k_max)
    demo, _ = data.assistance_task(n_steps, seed=0)
    params = cfg.params(jnp.float32)
    state, _ = filled_state(cfg, params)
    jax.block_until_ready(policy.replay(cfg, state, demo))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(policy.replay(cfg, state, demo))
        times.append(time.perf_counter() - t0)
    s = summarize(times)
    out = {"k_max": k_max, "n_steps": n_steps, "seconds": s, "steps_per_s": n_steps / s["median"]}
    print(f"replay K_max={k_max}: {out['steps_per_s']:.0f} steps/s")
    return out


def sweep_throughput(k_max: int, n_configs: int, n_steps: int, n_demos: int, repeats: int):
    cfg = policy.LADConfig(k_max=k_max)
    demos = data.stack_demonstrations(
        [data.assistance_task(n_steps, seed=s)[0] for s in range(n_demos)]
    )
    test = data.assistance_task(n_steps, seed=99)[0]
    w = np.linspace(0.2, 0.8, n_configs)
    params, values = policy.grid(cfg, dtype=jnp.float32, when_w_gen=w)
    t0 = time.perf_counter()
    policy.sweep(cfg, params, demos, test, values=values)
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = policy.sweep(cfg, params, demos, test, values=values)
        times.append(time.perf_counter() - t0)
    s = summarize(times)
    steps = n_configs * n_steps * (n_demos + 1)
    out = {
        "k_max": k_max,
        "configs": n_configs,
        "steps_per_config": n_steps * (n_demos + 1),
        "first_call_s": compile_s,
        "seconds": s,
        "config_steps_per_s": steps / s["median"],
        "median_auc_test": float(np.nanmedian(res.metrics["auc_test"])),
        "devices": [str(d) for d in jax.devices()],
        "route_copy": mixtures(cfg)[0].config.layout.route_copy,
    }
    print(f"sweep K_max={k_max} C={n_configs}: {out['config_steps_per_s']:.3g} config-steps/s")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--k-max", type=int, nargs="*", default=[10, 50])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument(
        "--help-fraction",
        type=float,
        default=HELP_FRACTION_FIG3A,
        help="share of labels with h = 1 in the learn_demo stream (default: Fig. 3a's)",
    )
    ap.add_argument("--replay-steps", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sweep", type=int, nargs="*", default=[], help="configuration counts")
    ap.add_argument("--sweep-steps", type=int, default=300, help="steps per demonstration")
    ap.add_argument("--sweep-demos", type=int, default=3, help="training demonstrations")
    ap.add_argument("--skip-latency", action="store_true")
    ap.add_argument("--skip-replay", action="store_true")
    ap.add_argument(
        "--overhead",
        action="store_true",
        help="also time step against lax.scan of n steps and dispatch alone (see above)",
    )
    ap.add_argument("--lengths", type=int, nargs="*", default=[1, 2, 4, 8, 16])
    ap.add_argument("--overhead-blocks", type=int, default=8)
    ap.add_argument("--pin-cpu", type=int, default=None, help="run on this one CPU core")
    ap.add_argument(
        "--sync-dispatch",
        action="store_true",
        help="run CPU computations inline (jax_cpu_enable_async_dispatch = False)",
    )
    ap.add_argument("--out", default="bench/results/policy.json")
    args = ap.parse_args()

    result = {
        "machine": machine_info(),
        "pinned_cpu": args.pin_cpu,
        "dtype": "float32",
        "async_dispatch": not args.sync_dispatch,
    }
    if not args.skip_latency:
        result["latency"] = [
            latency(k, args.calls, donate, args.help_fraction)
            for k in args.k_max
            for donate in (True, False)
        ]
    if not args.skip_replay:
        result["replay"] = [
            replay_throughput(k, args.replay_steps, args.repeats) for k in args.k_max
        ]
    if args.overhead:
        result["overhead"] = [overhead(k, args.overhead_blocks, args.lengths) for k in args.k_max]
    if args.sweep:
        result["sweep"] = [
            sweep_throughput(k, c, args.sweep_steps, args.sweep_demos, args.repeats)
            for k in args.k_max
            for c in args.sweep
        ]
    write_json(args.out, result)


if __name__ == "__main__":
    main()
