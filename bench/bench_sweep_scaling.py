"""Weak and strong scaling of a sharded LAD sweep over the available devices. Writes JSON.

For each device count ``n`` in ``--devices`` (default: 1, 2, 4, ... up to all of
``jax.devices()``), ``ladjax.policy.sweep`` shards the configuration axis over the first
``n`` devices:

- **weak scaling**: ``--per-device`` configurations per device (the issue: 4096), so the
  work grows with ``n``; efficiency = throughput(n) / (n * throughput(1));
- **strong scaling**: a fixed ``--strong`` configurations (sized to fit one device);
  efficiency = time(1) / (n * time(n)).

Every configuration replays ``--demos`` training demonstrations of ``--steps`` steps each
(prequential) and one test demonstration, at the paper's settings (d = 19, tau = 10,
capacity 50, float32) with ``--k-max`` experts. Throughput is configuration-steps/s, the
median of ``--repeats`` timed calls after a compile call.

``--route-copy on|off`` forces ``Layout.route_copy`` of the model's ``LADConfig.layout``
(default ``auto``: the slot-last routing copy of the bases on a CPU only; off routes from the
experts' own bases, the layout question of ``bench/bench_routing.py``); run both on the same
machine to compare. The JSON records the choice that was made (``route_copy``).
``--pack-experts auto|on|off`` does the same for ``Layout.pack_experts`` (``auto``: packed on
a CPU only); the JSON records ``pack_experts``.

To try it on one machine without GPUs, force host devices (the figures then only show that
the code runs; the forced devices share the same cores)::

    XLA_FLAGS=--xla_force_host_platform_device_count=4 python bench/bench_sweep_scaling.py \\
        --per-device 8 --strong 16 --steps 30 --demos 2 --k-max 4 --out /tmp/scaling.json
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from common import machine_info, summarize, write_json

from ladjax import data, policy
from ladjax.mixture import Layout
from ladjax.policy.experts import mixtures


def _demos(n_demos: int, steps: int):
    train = data.stack_demonstrations(
        [data.assistance_task(steps, seed=s)[0] for s in range(n_demos)]
    )
    test = data.assistance_task(steps, seed=1000)[0]
    return train, test


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _run(cfg, n_configs, devices, train, test, repeats):
    w = np.linspace(0.2, 0.8, n_configs)
    t0 = time.perf_counter()
    params, values = policy.grid(cfg, dtype=jnp.float32, when_w_gen=w)
    _log(
        f"{n_configs} configurations on {len(devices)} device(s): grid {time.perf_counter() - t0:.2f} s"
    )
    t0 = time.perf_counter()
    policy.sweep(cfg, params, train, test, values=values, devices=devices)
    first = time.perf_counter() - t0
    _log(f"  first call (compile + run) {first:.1f} s")
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        res = policy.sweep(cfg, params, train, test, values=values, devices=devices)
        times.append(time.perf_counter() - t0)
        _log(f"  call {i + 1}/{repeats}: {times[-1]:.2f} s")
    s = summarize(times)
    steps = n_configs * (train.n_steps * train.batch_shape[0] + test.n_steps)
    return {
        "devices": len(devices),
        "configs": n_configs,
        "first_call_s": first,
        "seconds": s,
        "config_steps_per_s": steps / s["median"],
        "median_auc_test": float(np.nanmedian(res.metrics["auc_test"])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--devices", type=int, nargs="*", default=None)
    ap.add_argument("--per-device", type=int, default=4096)
    ap.add_argument("--strong", type=int, default=4096)
    ap.add_argument("--demos", type=int, default=10)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--k-max", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument(
        "--route-copy",
        choices=("auto", "on", "off"),
        default="auto",
        help="Layout.route_copy: auto (None: the copy on a CPU only), on (True), off (False)",
    )
    ap.add_argument(
        "--pack-experts",
        choices=("auto", "on", "off"),
        default="auto",
        help="Layout.pack_experts: auto (None: packed on a CPU only), on (True), off (False)",
    )
    ap.add_argument("--out", default="bench/results/sweep_scaling.json")
    args = ap.parse_args()

    all_dev = jax.devices()
    counts = args.devices or [n for n in (1, 2, 4, 8, 16) if n <= len(all_dev)]
    choice = {"auto": None, "on": True, "off": False}
    layout = Layout(route_copy=choice[args.route_copy], pack_experts=choice[args.pack_experts])
    cfg = policy.LADConfig(k_max=args.k_max, layout=layout)
    t0 = time.perf_counter()
    train, test = _demos(args.demos, args.steps)
    _log(f"demonstrations {time.perf_counter() - t0:.1f} s")
    weak, strong = [], []
    for n in counts:
        dev = all_dev[:n]
        weak.append(_run(cfg, args.per_device * n, dev, train, test, args.repeats))
        if args.strong == args.per_device * n:  # the same run
            strong.append(dict(weak[-1]))
        else:
            strong.append(_run(cfg, args.strong, dev, train, test, args.repeats))
        print(
            f"{n} device(s): weak {weak[-1]['config_steps_per_s']:.3g}, "
            f"strong {strong[-1]['config_steps_per_s']:.3g} config-steps/s"
        )
    base_w, base_s = weak[0], strong[0]
    for r in weak:
        r["efficiency"] = r["config_steps_per_s"] / (r["devices"] * base_w["config_steps_per_s"])
    for r in strong:
        r["efficiency"] = base_s["seconds"]["median"] / (r["devices"] * r["seconds"]["median"])
    write_json(
        args.out,
        {
            "machine": machine_info(),
            "settings": vars(args),
            "route_copy": mixtures(cfg)[0].config.layout.route_copy,
            "pack_experts": mixtures(cfg)[0].config.layout.pack_experts,
            "weak": weak,
            "strong": strong,
            "target_weak_efficiency": 0.85,
        },
    )


if __name__ == "__main__":
    main()
