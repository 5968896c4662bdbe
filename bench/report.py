"""Render the documentation's Performance page from ``bench/results/*.json``.

The MkDocs build calls :func:`render` (``docs/hooks.py``), so the page and its plots are made
from the JSON files at every build and cannot drift from them. Run it by hand to look at the
page without building the site::

    python bench/report.py --out /tmp/performance      # writes index.md and the PNGs there

Which file holds today's figure for each benchmark is chosen in :data:`CURRENT` (the results
folder also keeps earlier runs, named by what they measured). When a newer run replaces one,
point its entry at the new file: the tables, plots and machine lines follow.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

CURRENT = {
    "sogp_cpu": "sogp_cpu_pinned.json",
    "sogp_gpu": "sogp_gpu_H100.json",
    "oiesgp_cpu": "oiesgp_cpu_pinned.json",
    "oiesgp_gpu": "oiesgp_gpu_H100.json",
    "mixture_cpu": "bench_mixture_cpu.json",
    "policy_cpu": "policy_cpu_pinned_ab_17a83e5_1.json",
    "replay_cpu": "policy_cpu_replay_pinned_2a6fe38.json",
    "sweep_gpu": [
        "sweep_scaling_gpu_H100_9c12861_8192.json",
        "sweep_scaling_gpu_H100_9c12861_16384.json",
        "sweep_scaling_gpu_H100_9c12861_32768.json",
        "sweep_scaling_gpu_H200_9e46541_16384.json",
        "sweep_scaling_gpu_H100_k50_9c12861.json",
    ],
    "sim": ["bench_sim_cpu_cpu.json", "bench_sim_gpu_NVIDIA_H100_80GB_HBM3.json"],
    "runner": "bench_runner_lad_variants.json",
    # `ladjax reproduce` (cold and warm compilation cache) and its protocol stage
    "reproduce": ["bench_reproduce_gpu_H100.json", "reproduce_gpu_H200_9851c34.json"],
    "reproduce_ab": "reproduce_ab_cpu_quick.json",
    "live": "live_ab_cpu_943980b.json",
    "protocol": [
        "protocol_gpu_H200_ae60ac2.json",
        "protocol_gpu_H200_c1_9851c34.json",
        "protocol_gpu_H200_c16_9851c34.json",
        "protocol_gpu_H200_c64_9851c34.json",
    ],
    "study": [],
    # the variants' summary keeps no machine record; one of its runs' own files does
    "runner_machine": "bench_runner_lad_rt_pipeline.json",
}
"""Benchmark -> the file (or files) in ``bench/results/`` that the page reports."""

RUNNER_ROWS = {
    "normal_sync": "normal scheduling, step waited for in its tick",
    "rt_sync": "`SCHED_FIFO`, waited for",
    "rt_pipeline": "`SCHED_FIFO`, pipelined (the default)",
    "rt_pipeline_gc_disable": 'same, `gc="disable"`',
    "rt_pipeline_pin1": "same, pinned to one core",
    "rt_pipeline_no_exercise": "same, no warm-up stream",
}


def _load(results: Path, name: str) -> dict:
    path = results / name
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: named in bench/report.py CURRENT but missing") from None


def _machine_of(data: dict) -> dict:
    if "machine" in data:
        return data["machine"]
    for value in data.values():  # a file of several runs, each with its machine
        if isinstance(value, dict) and "machine" in value:
            return value["machine"]
    return {}


def machine_line(data: dict, name: str) -> str:
    """One line naming the machine, device and versions a result was measured on."""
    m = _machine_of(data)
    versions = m.get("versions", {})
    jax_version = versions.get("jax") or data.get("jax") or "?"
    gpu = m.get("gpu") or (data.get("device") if data.get("platform") == "gpu" else None)
    cpu = m.get("cpu") or "CPU"
    cores = m.get("cpu_count") or data.get("cpu_count")
    parts = [f"GPU {gpu.split(',')[0]}" if gpu else f"{cpu}, {cores} cores" if cores else cpu]
    if data.get("pinned_cpu") is not None and not gpu:
        parts.append("pinned to one core")
    parts.append(f"JAX {jax_version}")
    if m.get("x64") is False or data.get("dtype") == "float32":
        parts.append("float32")
    return f"*Measured on {'; '.join(parts)}; `bench/results/{name}`.*"


def _fmt(x: float, digits: int = 3) -> str:
    if x >= 1e6:
        return f"{x / 1e6:.2f} million"
    if x >= 1000:
        return f"{x:,.0f}"
    return f"{x:.{digits}g}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return [*out, ""]


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _spread(s: dict, scale: float = 1.0, digits: int = 3) -> str:
    return (
        f"{_fmt(s['median'] * scale, digits)} "
        f"[{_fmt(s['min'] * scale, digits)}, {_fmt(s['max'] * scale, digits)}]"
    )


def _sogp(results: Path, plt) -> tuple[list[str], dict[str, object]]:
    cpu = _load(results, CURRENT["sogp_cpu"])
    gpu = _load(results, CURRENT["sogp_gpu"])
    lines = [
        "## Sparse online GP",
        "",
        f"One update (a full update plus a deletion, the worst case) in `lax.scan`, d = "
        f"{cpu['d']} inputs, τ = {cpu['tau']}; median [min, max] over repeats "
        "(`python bench/bench_sogp.py --pin-cpu 0`). Target at capacity 50: at most 40 µs.",
        "",
    ]
    rows = [[str(s["capacity"]), s["stream"], _spread(s["scan_us_per_step"])] for s in cpu["scan"]]
    lines += _table(["capacity", "stream", "µs per update"], rows)
    lines += [machine_line(cpu, CURRENT["sogp_cpu"]), ""]
    for v in gpu.get("vmap", []):
        lines += [
            f"vmapped over {v['n_gps']:,} GPs of capacity {v['capacity']}: "
            f"**{_fmt(v['gp_updates_per_s']['median'])} updates/s**.",
            "",
            machine_line(gpu, CURRENT["sogp_gpu"]),
            "",
        ]
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for stream in sorted({s["stream"] for s in cpu["scan"]}):
        pts = [
            (s["capacity"], s["scan_us_per_step"]["median"])
            for s in cpu["scan"]
            if s["stream"] == stream
        ]
        ax.loglog(*zip(*pts, strict=True), "o-", label=stream)
    ax.axhline(40, color="grey", ls=":", label="target at capacity 50")
    ax.set_xlabel("capacity (basis vectors)")
    ax.set_ylabel("µs per update")
    ax.set_title(f"SOGP update in lax.scan ({_machine_of(cpu).get('cpu', 'CPU')})", fontsize=9)
    ax.legend(fontsize=8)
    lines += ["![SOGP update time against capacity](performance/sogp.png)", ""]
    return lines, {"performance/sogp.png": _png(fig)}


def _oiesgp(results: Path) -> list[str]:
    cpu = _load(results, CURRENT["oiesgp_cpu"])
    gpu = _load(results, CURRENT["oiesgp_gpu"])
    lines = [
        "## OIESGP (hyper-parameter adaptation)",
        "",
        f"Capacity {cpu['capacity']}, SNGD every {cpu['sngd']['opt_interval']} samples "
        "(`python bench/bench_oiesgp.py`). Target: a vmapped step without a rebuild under "
        "2 × the step with SNGD off.",
        "",
    ]
    rows = [
        ["µs per step in `lax.scan`, adapting", _spread(cpu["scan_us_per_step_adaptive"])],
        ["µs per step in `lax.scan`, SNGD off", _spread(cpu["scan_us_per_step_sngd_off"])],
        ['one rebuild from the BVs (`rebuild="bvs"`), µs', _spread(cpu["rebuild_bvs_us"])],
        ['one rebuild keeping the sites (`"sites"`), µs', _spread(cpu["rebuild_sites_us"])],
    ]
    for v in cpu["vmap"]:
        rows.append(
            [
                f"vmapped over {v['n_configs']}: step without a rebuild / SNGD off",
                f"{v['ratio_no_rebuild_over_off']:.2f} ×",
            ]
        )
    lines += _table(["what", "figure"], rows)
    lines += [machine_line(cpu, CURRENT["oiesgp_cpu"]), ""]
    rows = [
        [
            f"{v['n_configs']:,}",
            _fmt(v["config_steps_per_s_amortised"]["median"]),
            f"{v['ratio_no_rebuild_over_off']:.2f} ×",
        ]
        for v in gpu["vmap"]
    ]
    lines += _table(["configurations", "configuration-steps/s", "no rebuild / SNGD off"], rows)
    return [*lines, machine_line(gpu, CURRENT["oiesgp_gpu"]), ""]


def _mixture(results: Path, plt) -> tuple[list[str], dict[str, object]]:
    data = _load(results, CURRENT["mixture_cpu"])
    lines = [
        "## Online mixture of experts",
        "",
        "One mixture update against the allocated slots `K_max × (capacity + 1)`, every expert "
        "full (`python bench/bench_mixture.py`); cost grows linearly in the slots.",
        "",
    ]
    rows = [
        [str(p["k_max"]), str(p["capacity"]), _spread(p["seconds_per_step"], 1e3)]
        for p in data["paper_comparison"]
    ]
    lines += _table(["K_max", "capacity", "ms per step"], rows)
    lines += [machine_line(data, CURRENT["mixture_cpu"]), ""]
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for cap in sorted({p["capacity"] for p in data["grid"]}):
        pts = sorted(
            (p["slots"], p["seconds_per_step"]["median"] * 1e3)
            for p in data["grid"]
            if p["capacity"] == cap
        )
        ax.plot(*zip(*pts, strict=True), "o-", label=f"capacity {cap}")
    ax.set_xlabel("allocated slots K_max × (capacity + 1)")
    ax.set_ylabel("ms per update")
    ax.set_title(f"Mixture update ({_machine_of(data).get('cpu', 'CPU')})", fontsize=9)
    ax.legend(fontsize=8)
    lines += ["![Mixture update time against slots](performance/mixture.png)", ""]
    return lines, {"performance/mixture.png": _png(fig)}


def _policy(results: Path, plt) -> tuple[list[str], dict[str, object]]:
    data = _load(results, CURRENT["policy_cpu"])
    replay = _load(results, CURRENT["replay_cpu"])
    runs = [r for r in data["latency"] if r.get("donate", True)]
    lines = [
        "## The LAD step on a CPU",
        "",
        "One `model.step` call with dispatch, Table 1 settings, every expert slot of both "
        "mixtures filled, `lad(donate=True)` (`python bench/bench_policy.py --k-max 50 10 "
        "--calls 2000 --skip-replay --pin-cpu 1`). *Learning* gives `h = 1` at every step "
        "(both mixtures learn: the worst case); the *demonstration mix* labels steps as a "
        "recorded demonstration does; *assisting* has no label. Targets: at K_max = 50, "
        "p50 ≤ 1 ms and p99 ≤ 3 ms learning; at K_max = 10, p50 ≤ 0.5 ms.",
        "",
    ]
    rows = []
    for r in runs:
        for key, label in (
            ("learn", "learning, every h = 1"),
            ("learn_demo", "learning, demonstration mix"),
            ("assist", "assisting"),
        ):
            s = r[key]
            rows.append(
                [
                    str(r["k_max"]),
                    label,
                    f"{s['p50_ms']:.2f}",
                    f"{s['p99_ms']:.2f}",
                    str(s["calls"]),
                ]
            )
    lines += _table(["K_max", "step", "p50 ms", "p99 ms", "calls"], rows)
    lines += [machine_line(data, CURRENT["policy_cpu"]), ""]
    rows = [
        [str(r["k_max"]), f"{r['n_steps']:,}", _fmt(r["steps_per_s"])] for r in replay["replay"]
    ]
    lines += ["A whole recording replayed in one `lax.scan` (`policy.replay`):", ""]
    lines += _table(["K_max", "steps", "steps/s"], rows)
    lines += [machine_line(replay, CURRENT["replay_cpu"]), ""]

    fig, ax = plt.subplots(figsize=(6.0, 3.4))
    keys = [("learn", "learn, h = 1"), ("learn_demo", "demo mix"), ("assist", "assist")]
    width = 0.13
    for i, r in enumerate(sorted(runs, key=lambda r: r["k_max"])):
        for j, (key, label) in enumerate(keys):
            x = i + (j - 1) * 2.2 * width
            ax.bar(
                x - width / 2,
                r[key]["p50_ms"],
                width,
                color=f"C{j}",
                label=f"{label} p50" if i == 0 else None,
            )
            ax.bar(
                x + width / 2,
                r[key]["p99_ms"],
                width,
                color=f"C{j}",
                alpha=0.45,
                label=f"{label} p99" if i == 0 else None,
            )
    ax.set_xticks(
        range(len(runs)), [f"K_max = {r['k_max']}" for r in sorted(runs, key=lambda r: r["k_max"])]
    )
    ax.set_ylabel("ms per call")
    ax.set_title(f"LAD step latency ({_machine_of(data).get('cpu', 'CPU')}, one core)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    lines += ["![LAD step latency](performance/lad_step.png)", ""]
    return lines, {"performance/lad_step.png": _png(fig)}


def _sweep(results: Path, plt) -> tuple[list[str], dict[str, object]]:
    lines = [
        "## Hyper-parameter sweeps on a GPU",
        "",
        "`policy.sweep`: every configuration trains on 5 demonstrations and is tested on a 6th "
        "(200 steps each), vmapped on one device, `XLA_FLAGS=--xla_gpu_autotune_level=0` "
        "(`python bench/bench_sweep_scaling.py --per-device N --strong N --demos 5 "
        "--steps 200`). Target at K_max = 10: 1 million configuration-steps/s.",
        "",
    ]
    rows, points = [], {}
    for name in CURRENT["sweep_gpu"]:
        data = _load(results, name)
        gpu = (_machine_of(data).get("gpu") or "?").split(",")[0]
        k_max = data["settings"]["k_max"]
        for s in data["strong"]:
            rows.append(
                [
                    gpu,
                    str(k_max),
                    f"{s['configs']:,}",
                    _fmt(s["config_steps_per_s"]),
                    f"{s['median_auc_test']:.4f}",
                ]
            )
            points.setdefault((gpu, k_max), []).append((s["configs"], s["config_steps_per_s"]))
    lines += _table(
        ["GPU", "K_max", "configurations", "configuration-steps/s", "median test AUC"], rows
    )
    first = _load(results, CURRENT["sweep_gpu"][0])
    versions = _machine_of(first).get("versions", {})
    files = ", ".join(f"`bench/results/{name}`" for name in CURRENT["sweep_gpu"])
    lines += [
        f"*Measured on one GPU each, as named; JAX {versions.get('jax', '?')}; float32; {files}.*",
        "",
    ]
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for (gpu, k_max), pts in sorted(points.items()):
        ax.semilogx(*zip(*sorted(pts), strict=True), "o-", label=f"{gpu}, K_max = {k_max}")
    ax.axhline(1e6, color="grey", ls=":", label="target (K_max = 10)")
    ax.set_xlabel("configurations in one call")
    ax.set_ylabel("configuration-steps/s")
    ax.set_title("LAD sweep throughput, one GPU", fontsize=9)
    ax.legend(fontsize=7)
    lines += ["![Sweep throughput against configurations](performance/sweep.png)", ""]
    return lines, {"performance/sweep.png": _png(fig)}


def _sim(results: Path, plt) -> tuple[list[str], dict[str, object]]:
    lines = [
        "## The MJX simulator",
        "",
        "Batched rollouts on the Fig. 3a course, demonstrator condition, 15 laser rays, 4 "
        "physics substeps per 10 Hz control step (`python bench/bench_sim.py --batches ...`). "
        "Target on a GPU: 5 million control steps/s.",
        "",
    ]
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for name in CURRENT["sim"]:
        data = _load(results, name)
        device = data.get("device", "?")
        label = "CPU" if device == "cpu" else device
        rows = [
            [
                f"{r['batch']:,}",
                _fmt(r["control_steps_per_s_median"]),
                _fmt(r["physics_steps_per_s"]),
            ]
            for r in data["mjx"]
        ]
        lines += [f"**{label}**", ""]
        lines += _table(["episodes B", "control steps/s (median)", "physics steps/s"], rows)
        if "mujoco_c" in data:
            lines += [
                f"MuJoCo's C library driven from Python, one episode: "
                f"{_fmt(data['mujoco_c']['control_steps_per_s'])} control steps/s.",
                "",
            ]
        lines += [machine_line(data, name) + f" MuJoCo {data.get('mujoco', '?')}.", ""]
        pts = [(r["batch"], r["control_steps_per_s_median"]) for r in data["mjx"]]
        ax.loglog(*zip(*pts, strict=True), "o-", label=label)
    ax.axhline(5e6, color="grey", ls=":", label="GPU target")
    ax.set_xlabel("episodes in one batch")
    ax.set_ylabel("control steps/s")
    ax.set_title("MJX simulator throughput", fontsize=9)
    ax.legend(fontsize=8)
    lines += ["![Simulator throughput against batch size](performance/sim.png)", ""]
    return lines, {"performance/sim.png": _png(fig)}


def _runner(results: Path) -> list[str]:
    data = _load(results, CURRENT["runner"])
    lines = [
        "## The real-time runner",
        "",
        "60 s simulated sessions of 6,000 control ticks of 10 ms, Table 1 model learning, MCAP "
        "recording on (`python bench/bench_runner.py --variants`). *Others* is the CPU that "
        "other processes used during the run: the machine was shared. Targets: no overrun, "
        "step p99 ≤ 5 ms.",
        "",
    ]
    rows = []
    for key, label in RUNNER_ROWS.items():
        if key not in data:
            continue
        r = data[key]
        causes = ", ".join(f"{v} {k}" for k, v in r["overrun_causes"].items() if v)
        rows.append(
            [
                label,
                f"{r['overruns']}" + (f" ({causes})" if causes else ""),
                f"{r['step_p50_ms']:.1f} / {r['step_p99_ms']:.1f} / {r['step_max_ms']:.1f}",
                f"{r['loop_p99_ms']:.1f} / {r['loop_max_ms']:.1f}",
                f"{r['other_processes_cpu_cores']:.1f} cores",
                "yes" if r["replay_bitwise"] else "**no**",
            ]
        )
    lines += _table(
        [
            "session",
            "overruns",
            "step p50 / p99 / max ms",
            "tick p99 / max ms",
            "others",
            "replay bitwise",
        ],
        rows,
    )
    machine = _load(results, CURRENT["runner_machine"])
    line = machine_line(machine, CURRENT["runner_machine"])
    return [*lines, f"{line} The table is `bench/results/{CURRENT['runner']}`.", ""]


LIVE_ROWS = {
    "sogp_scan.per_step_us": "SOGP C = 50, per step in `lax.scan`",
    "sogp_jit_call.p50_us": "SOGP C = 50, own `jax.jit`, one call a sample: p50",
    "sogp_eager.p50_us": "SOGP C = 50, `gp.update` from Python: p50",
    "sogp_eager.p99_us": "— p99",
    "sogp_eager_c500.p50_us": "SOGP C = 500, `gp.update` from Python: p50",
    "sogp_eager_c500.p99_us": "— p99",
    "sogp_live.p50_us": "SOGP C = 50, `sogp.live` from Python: p50",
    "sogp_live.p99_us": "— p99",
    "sogp_live_c500.p50_us": "SOGP C = 500, `sogp.live`, `refactor_every=0`: p50",
    "sogp_live_c500.p99_us": "— p99",
    "lad_k10.p50_us": "LAD step K_max = 10, learning, `policy.live`: p50",
    "lad_k50.p50_us": "LAD step K_max = 50, learning, `policy.live`: p50",
    "lad_k50.p99_us": "— p99",
}


def _live(results: Path) -> list[str]:
    """One sample at a time from Python, beside the C++ reference (``bench_live.py``)."""
    name = CURRENT["live"]
    data = _load(results, name)
    commits = data.get("checkout_commits", {})
    sides = [(c, commits.get(c, c)) for c in data["checkouts"]]
    cpp = data["summary"]["cpp_per_sample_us"]["median"]
    lines = [
        "## The live path",
        "",
        "One sample at a time from Python (`python bench/bench_live.py`): d = 19, tau = 10, "
        "every step a full update and a deletion, float32, each figure from its own process "
        f"pinned to one core, {len(data['rounds'])} rounds alternating the checkouts with the "
        f"clean-room C++ (Eigen) reference, which took {cpp:.1f} µs a sample. Medians over the "
        "rounds, µs.",
        "",
    ]
    rows = []
    for key, label in LIVE_ROWS.items():
        cells = [data["summary"][c].get(key) for c, _ in sides]
        rows.append([label, *("—" if v is None else f"{v['median']:.0f}" for v in cells)])
    lines += _table(["µs", *(label for _, label in sides)], rows)
    if data.get("note"):
        lines += [data["note"], ""]
    return [*lines, machine_line(data, name), ""]


def _experiment(results: Path) -> list[str]:
    """``ladjax reproduce`` end to end, its train/test stage alone, and ``ladjax study``."""
    lines = [
        "## The §5 experiment: `ladjax reproduce` and `ladjax study`",
        "",
        "`python bench/bench_reproduce.py reproduce`: the command in a fresh process, first "
        "with an empty compilation cache (cold), then with the cache it filled (warm). "
        "Targets on one GPU: cold ≤ 60 s, warm ≤ 20 s.",
        "",
    ]
    rows = []
    for name in CURRENT["reproduce"]:
        data = _load(results, name)
        stages = {t["kind"]: t for t in data.get("stage_timing", [])}
        for kind in ("cold", "warm"):
            t = stages.get(kind, {})
            busy = (data["runs"][kind][0].get("gpu_busy") or {}).get("mean_utilization_pct")
            rows.append(
                [
                    name,
                    kind,
                    f"{data[f'{kind}_s']['median']:.0f}",
                    " / ".join(
                        f"{t.get(k, float('nan')):.0f}"
                        for k in ("demonstrations_s", "permutations_s", "closed_loop_s")
                    ),
                    "—" if busy is None else f"{busy:.0f} %",
                ]
            )
    lines += _table(
        ["file", "cache", "wall s", "demonstrations / train-test / laps s", "GPU busy"], rows
    )
    for name in CURRENT["reproduce"]:
        lines.append(machine_line(_load(results, name), name))
    lines.append("")
    ab = _load(results, CURRENT["reproduce_ab"])
    lines += [
        f"On the CPU, `ladjax reproduce {' '.join(ab['args'])}` against "
        f"{ab.get('base_commit', 'an earlier checkout')} (`bench_reproduce.py ab`: alternating runs, warm caches): "
        f"{_spread(ab['wall_s']['new'], digits=3)} s against "
        f"{_spread(ab['wall_s']['base'], digits=3)} s (median [min, max] of "
        f"{ab['wall_s']['new']['repeats']} rounds).",
        "",
        machine_line(ab, CURRENT["reproduce_ab"]),
        "",
    ]
    if CURRENT["protocol"]:
        lines += [
            "The train/test stage alone (`python bench/bench_protocol.py`): every permutation "
            "of the mixture and the single-expert model, first call (compilation included) and "
            "a second call, under `XLA_FLAGS` variants.",
            "",
        ]
        rows = []
        for name in CURRENT["protocol"]:
            data = _load(results, name)
            for variant, r in data["variants"].items():
                for model in ("mixture", "single"):
                    if model in r:
                        m = r[model]
                        rows.append(
                            [
                                name,
                                variant,
                                str(r.get("configs", 1)),
                                model,
                                f"{m['first_call_s']:.1f}",
                                f"{m['seconds']['median']:.1f}",
                            ]
                        )
        lines += _table(["file", "flags", "configs", "model", "first call s", "again s"], rows)
        for name in CURRENT["protocol"]:
            lines.append(machine_line(_load(results, name), name))
        lines.append("")
    for name in CURRENT["study"]:
        data = _load(results, name)
        sz = data["sizes"]
        lines += [
            f"`ladjax study` of {data['n_configurations']} configurations (K_max {sz['k_max']}, "
            f"{sz['n_permutations']} permutations, {sz['n_demos']} demonstrations, "
            f"{sz['n_laps']} laps per condition): {data['wall_s']:.0f} s, "
            f"{_fmt(data['configuration_experiments_per_hour'])} configuration-experiments per "
            "hour, compilation included.",
            "",
            machine_line(data, name),
            "",
        ]
    return lines


def render(results: Path, image_dir: str = "performance") -> tuple[str, dict[str, bytes]]:
    """The page's Markdown and its PNGs (``{path relative to the page: bytes}``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    results = Path(results)
    lines = [
        "# Performance",
        "",
        "Today's figures, generated at every build of this site from the JSON files that the "
        "scripts under `bench/` write to `bench/results/` (machine, device, versions, median "
        "and spread). Each table names the machine it was measured on: compare figures only "
        "within one machine. The project's CPU figures come from a shared 2-core VM, so runs "
        "of the same program can differ by tens of percent; the spreads say how much. How the "
        "figures got here is in the [changelog](changelog.md).",
        "",
    ]
    images: dict[str, bytes] = {}
    for section in (_sogp, _mixture, _policy, _sweep, _sim):
        more, imgs = section(results, plt)
        lines += more
        images.update(imgs)
    lines += _oiesgp(results)
    lines += _experiment(results)
    lines += _live(results)
    lines += _runner(results)
    if image_dir != "performance":
        lines = [line.replace("](performance/", f"]({image_dir}/") for line in lines]
        images = {k.replace("performance/", f"{image_dir}/", 1): v for k, v in images.items()}
    return "\n".join(lines), images


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path(__file__).parent / "results")
    parser.add_argument("--out", type=Path, required=True, help="folder for index.md and PNGs")
    parser.add_argument("--force", action="store_true", help="overwrite existing files")
    args = parser.parse_args(argv)
    try:
        page, images = render(args.results)
    except (FileNotFoundError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    targets = {args.out / "index.md": page.encode(), **{args.out / k: v for k, v in images.items()}}
    existing = [str(p) for p in targets if p.exists()]
    if existing and not args.force:
        print(f"error: {existing[0]} exists (pass --force to overwrite)", file=sys.stderr)
        return 1
    for path, content in targets.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content)
    print(f"wrote {args.out / 'index.md'} and {len(images)} plots")
    return 0


if __name__ == "__main__":
    sys.exit(main())
