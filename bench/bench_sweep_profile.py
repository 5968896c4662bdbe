"""Where a sweep's device time goes: a profile of one ``policy.sweep`` call. Writes JSON.

``bench_sweep_scaling.py`` says how fast a sweep runs; this script says which parts of the
LAD step take the time. It compiles the sweep once, runs it once to warm up, runs it again
under ``jax.profiler`` and sums the device time of every XLA operation (a GPU kernel, or a
CPU thunk) of that call. Each operation is named by the JAX source line it was built from
(the HLO metadata of the optimised program), so the table reads as ``ome.py:372`` rather
than ``loop_fusion.123``.

The JSON holds the totals (device time, operations, per replayed step), the time per source
file and per source line, and the ``--top`` operations. Run it on the machine whose figures
you want to explain, for example on one GPU::

    XLA_FLAGS=--xla_gpu_autotune_level=0 python bench/bench_sweep_profile.py \\
        --configs 4096 --demos 1 --steps 100 --out bench/results/sweep_profile_gpu.json

On a CPU the operations run on several threads, so their summed time can exceed the wall
time. The profiled call is not a timing benchmark (the profiler slows it); compare its
shares, not its seconds, with other runs.

On a GPU, XLA runs most kernels inside CUDA command buffers (graphs), whose profile events
name the buffer (``command_buffer_85``) and not the kernels in it. ``--command-buffers off``
(the default) adds ``--xla_gpu_enable_command_buffer=`` to ``XLA_FLAGS`` so that every
kernel shows, at the cost of one launch per kernel; ``keep`` profiles the program as it
normally runs, and the summary's ``unattributed_share`` then says how much time only a
buffer's name covers.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import glob
import os
import re
import sys
import tempfile
import time


def _command_buffers_off(argv: list[str]) -> bool:
    """``--command-buffers off`` (the default), read before ``argparse`` runs (which takes no
    abbreviations, so that both read the same flag; the last one given counts)."""
    off = True
    for i, a in enumerate(argv):
        if a.startswith("--command-buffers="):
            off = a.split("=", 1)[1] != "keep"
        elif a == "--command-buffers" and i + 1 < len(argv):
            off = argv[i + 1] != "keep"
    return off


# Set inside main() the flag was ignored on a GPU (XLA had read its flags by then), so it goes
# into the environment before JAX is imported.
if _command_buffers_off(sys.argv) and "xla_gpu_enable_command_buffer" not in os.environ.get(
    "XLA_FLAGS", ""
):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + " --xla_gpu_enable_command_buffer="
    ).strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from common import machine_info, write_json  # noqa: E402

from ladjax import data, policy  # noqa: E402
from ladjax.mixture import Layout  # noqa: E402
from ladjax.policy import sweeps  # noqa: E402

_INSTR = re.compile(r"^\s*(?:ROOT\s+)?%?([\w.\-]+)\s*=")
_CALLS = re.compile(r"calls=%?([\w.\-]+)")
_OP_NAME = re.compile(r'op_name="([^"]*)"')
_FILE = re.compile(r'source_file="([^"]*)"')
_LINE = re.compile(r"source_line=(\d+)")
_FRAME = re.compile(r"stack_frame_id=(\d+)")
# control flow: on a CPU its thunk's time contains the thunks of its body, counted already
_CONTROL = re.compile(r"=\s.*?\b(conditional|while|call)\(")


def _log(msg: str) -> None:
    print(f"[{time.strftime('%H:%M:%S')}] {msg}", flush=True)


def _frames(hlo_text: str) -> dict[int, str]:
    """``stack_frame_id -> "file.py:line"`` from the module's stack-frame tables (newer XLA
    writes locations there rather than as ``source_file``/``source_line`` on each op).
    Where a frame lies outside ladjax, its nearest ladjax caller is named instead."""
    tables: dict[str, dict[int, str]] = collections.defaultdict(dict)
    section = None
    for line in hlo_text.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = line
            continue
        if section and (m := re.match(r"^(\d+) (.*)$", line)):
            tables[section][int(m.group(1))] = m.group(2)
        elif section and line.strip() == "":
            section = None if tables[section] else section
    files = {k: v.strip('"') for k, v in tables["FileNames"].items()}
    locs = {}
    for k, v in tables["FileLocations"].items():
        f, n = re.search(r"file_name_id=(\d+)", v), re.search(r"\bline=(\d+)", v)
        if f and n:
            locs[k] = (files.get(int(f.group(1)), "?"), int(n.group(1)))
    frames = {}
    for k, v in tables["StackFrames"].items():
        loc, parent = (
            re.search(r"file_location_id=(\d+)", v),
            re.search(r"parent_frame_id=(\d+)", v),
        )
        frames[k] = (int(loc.group(1)) if loc else 0, int(parent.group(1)) if parent else 0)
    out = {}
    for k in frames:
        seen, f = set(), k
        first = None
        while f in frames and f not in seen:
            seen.add(f)
            path, line = locs.get(frames[f][0], ("?", 0))
            first = first or (path, line)
            if f"{os.sep}ladjax{os.sep}" in path:
                first = (path, line)
                break
            f = frames[f][1]
        if first:
            out[k] = f"{os.path.basename(first[0])}:{first[1]}"
    return out


def hlo_sources(hlo_text: str) -> dict[str, dict]:
    """``instruction name -> {"op_name", "source"}`` for an optimised HLO module's text.

    A fusion without metadata of its own takes that of its fused computation's root (or,
    failing that, of the first instruction there that has any)."""
    frames = _frames(hlo_text)
    comps: dict[str, list[tuple[str, str]]] = {}
    current = None
    for line in hlo_text.splitlines():
        if line.startswith(("%", "ENTRY")) and line.rstrip().endswith("{"):
            head = line.split()[1] if line.startswith("ENTRY") else line.split()[0]
            current = head.lstrip("%")
            comps[current] = []
        elif current is not None and (m := _INSTR.match(line)):
            comps[current].append((m.group(1), line))

    def meta(line: str) -> dict | None:
        op = _OP_NAME.search(line)
        if not op:
            return None
        f, n, sf = _FILE.search(line), _LINE.search(line), _FRAME.search(line)
        if f and n:
            src = f"{os.path.basename(f.group(1))}:{n.group(1)}"
        else:
            src = frames.get(int(sf.group(1)), "?") if sf else "?"
        return {"op_name": op.group(1), "source": src}

    def of_comp(name: str, depth: int = 0) -> dict | None:
        body = comps.get(name, [])
        roots = [ln for _, ln in body if ln.lstrip().startswith("ROOT")]
        for ln in roots + [ln for _, ln in body]:
            if (m := meta(ln)) is not None and m["source"] != "?":
                return m
            if depth < 3 and (c := _CALLS.search(ln)):
                if (m := of_comp(c.group(1), depth + 1)) is not None:
                    return m
        return None

    out = {}
    for body in comps.values():
        for name, line in body:
            if _CONTROL.search(line):
                out[name] = {"op_name": "control flow", "source": "control", "control": True}
                continue
            m = meta(line)
            if (m is None or m["source"] == "?") and (c := _CALLS.search(line)):
                m = of_comp(c.group(1)) or m
            if m is not None:
                out[name] = m
    return out


def op_times(xplane_path: str) -> tuple[str, dict[str, list[float]]]:
    """``(plane, hlo_op -> [durations in µs])`` from a profile: the GPU's operations where
    there is a GPU plane, else the CPU thunks of every host thread."""
    prof = jax.profiler.ProfileData.from_file(xplane_path)
    planes = list(prof.planes)
    devices = [p for p in planes if p.name.startswith("/device:GPU")]
    chosen = devices[:1] or [p for p in planes if p.name.startswith("/host:CPU")]
    times: dict[str, list[float]] = collections.defaultdict(list)
    for plane in chosen:
        lines = list(plane.lines)
        ops = [ln for ln in lines if ln.name == "XLA Ops"]
        for line in ops or lines:
            if line.name in ("XLA Modules", "Steps", "python"):
                continue
            for ev in line.events:
                stats = dict(ev.stats)
                op = stats.get("hlo_op")
                if op and stats.get("hlo_module", "").startswith("jit__sweep"):
                    times[str(op)].append(ev.duration_ns / 1e3)
    return (chosen[0].name if chosen else "none"), times


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        allow_abbrev=False,
    )
    ap.add_argument("--configs", type=int, default=4096)
    ap.add_argument("--demos", type=int, default=1)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--k-max", type=int, default=10)
    ap.add_argument("--top", type=int, default=40)
    for flag in ("--route-copy", "--pack-experts"):
        ap.add_argument(
            flag,
            choices=("auto", "on", "off"),
            default="auto",
            help=f"Layout.{flag[2:].replace('-', '_')} as in bench_sweep_scaling.py",
        )
    ap.add_argument(
        "--command-buffers",
        choices=("off", "keep"),
        default="off",
        help="GPU only: off shows every kernel in the profile (see above); keep leaves XLA's",
    )
    ap.add_argument("--out", default="bench/results/sweep_profile.json")
    args = ap.parse_args()  # --command-buffers was applied at import (above)

    choice = {"auto": None, "on": True, "off": False}
    layout = Layout(route_copy=choice[args.route_copy], pack_experts=choice[args.pack_experts])
    cfg = policy.LADConfig(k_max=args.k_max, layout=layout)
    train = data.stack_demonstrations(
        [data.assistance_task(args.steps, seed=s)[0] for s in range(args.demos)]
    )
    test = data.stack_demonstrations([data.assistance_task(args.steps, seed=1000)[0]])
    params, _ = policy.grid(cfg, dtype=jnp.float32, when_w_gen=np.linspace(0.2, 0.8, args.configs))
    # the arguments exactly as policy.sweep passes them (one device, no padding)
    train = dataclasses.replace(train, metadata=())
    test = dataclasses.replace(test, metadata=())
    t0 = time.perf_counter()
    compiled = sweeps._sweep.jitted().lower(cfg, params, train, test).compile()
    _log(f"{args.configs} configurations: compiled in {time.perf_counter() - t0:.1f} s")
    sources = hlo_sources(compiled.as_text())

    def call():
        out, _ = compiled(params, train, test)
        jax.block_until_ready(out)

    t0 = time.perf_counter()
    call()
    warm = time.perf_counter() - t0
    _log(f"  warm-up call {warm:.2f} s")
    with tempfile.TemporaryDirectory() as log_dir:
        t0 = time.perf_counter()
        jax.profiler.start_trace(log_dir)
        call()
        jax.profiler.stop_trace()
        traced = time.perf_counter() - t0
        _log(f"  profiled call {traced:.2f} s")
        files = glob.glob(os.path.join(log_dir, "**", "*.xplane.pb"), recursive=True)
        if not files:
            raise RuntimeError("the profiler wrote no .xplane.pb file")
        plane, times = op_times(files[0])

    n_steps = args.demos * args.steps + args.steps
    control = {op: times.pop(op) for op in list(times) if sources.get(op, {}).get("control")}
    total = sum(sum(v) for v in times.values())
    rows = []
    for op, d in times.items():
        src = sources.get(op, {"op_name": "?", "source": "?"})
        rows.append(
            {
                "hlo_op": op,
                "source": src["source"],
                "op_name": src["op_name"][-160:],
                "calls": len(d),
                "total_ms": sum(d) / 1e3,
                "share": sum(d) / total if total else 0.0,
                "us_per_step": sum(d) / n_steps,
            }
        )
    rows.sort(key=lambda r: -r["total_ms"])

    def grouped(key):
        acc = collections.defaultdict(lambda: [0.0, 0])
        for r in rows:
            acc[key(r)][0] += r["total_ms"]
            acc[key(r)][1] += r["calls"]
        return [
            {"key": k, "total_ms": v[0], "share": v[0] / (total / 1e3), "calls": v[1]}
            for k, v in sorted(acc.items(), key=lambda kv: -kv[1][0])
        ]

    by_line = grouped(lambda r: r["source"])
    by_file = grouped(lambda r: r["source"].split(":")[0])
    n_calls = sum(r["calls"] for r in rows)
    summary = {
        "plane": plane,
        "configs": args.configs,
        "replayed_steps": n_steps,
        "warm_call_s": warm,
        "profiled_call_s": traced,
        "device_time_s": total / 1e6,
        "device_us_per_step": total / n_steps,
        "operations": n_calls,
        "operations_per_step": n_calls / n_steps,
        "distinct_operations": len(rows),
        "unattributed_share": sum(r["share"] for r in rows if r["source"] == "?"),
        # not in the totals: a CPU's loop and branch thunks span their bodies' thunks
        "control_flow_s": sum(sum(v) for v in control.values()) / 1e6,
        "control_flow_operations": sum(len(v) for v in control.values()),
    }
    buffered = sum(r["share"] for r in rows if r["hlo_op"].startswith("command_buffer"))
    if buffered > 0:
        summary["note"] = (
            f"{buffered:.0%} of the time ran in CUDA command buffers, which the profile names "
            "but does not open: rerun with --command-buffers off to see their kernels"
        )
    for k, v in summary.items():
        print(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")
    print("\nby file:")
    for g in by_file[:12]:
        print(f"  {g['share']:6.1%}  {g['total_ms']:9.1f} ms  {g['calls']:8d}  {g['key']}")
    print("\nby source line:")
    for g in by_line[:25]:
        print(f"  {g['share']:6.1%}  {g['total_ms']:9.1f} ms  {g['calls']:8d}  {g['key']}")
    write_json(
        args.out,
        {
            "machine": machine_info(),
            "settings": vars(args),
            "summary": summary,
            "by_file": by_file,
            "by_source_line": by_line[: max(args.top, 60)],
            "top_operations": rows[: args.top],
        },
    )


if __name__ == "__main__":
    main()
