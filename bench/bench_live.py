"""The live path beside a C++ reference: one sample at a time, from Python. Writes JSON.

The case is the one a live loop runs: a sparse online GP over windows of d = 19 features,
tau = 10, capacity C = 50, where every step is a full update plus a deletion (independent
random windows, so each one is novel), float32. Timed, each in its own pinned process:

- ``sogp_scan``: per step inside ``lax.scan`` (the replay path: no per-call cost);
- ``sogp_jit_call``: the user's own ``jax.jit(gp.update)``, one call per sample;
- ``sogp_eager``: ``gp.update(state, x, y)`` with a numpy window and a float target, as the
  README's one-sample-at-a-time usage calls it;
- ``sogp_eager_c500``: the same at capacity 500 (its p99 shows any step that costs more than
  the others, such as a periodic O(C^3) re-factorisation);
- ``sogp_live``: :func:`ladjax.sogp.live` (packed, donated), one call per sample;
- ``sogp_live_c500``: the same at capacity 500 with ``refactor_every=0`` (no periodic
  re-factorisation: the live setting the docs recommend);
- ``lad_k10`` / ``lad_k50``: the LAD step learning from ``h = 1`` through
  :func:`ladjax.policy.live` (packed, donated), Table 1 otherwise.

The C++ reference (``live_reference.cpp``, next to this file: the textbook Csato–Opper
recursions in Eigen, double precision, written for this benchmark) is built with ``g++ -O3``
in a temporary folder and runs the same data and parameters. Runs alternate: each round runs
every ``--checkout`` (for an A/B against another commit: a folder holding that commit's
``ladjax/``) and then the C++, so a host that gets slower or faster shows on both sides. The
JSON has every round's figures and their medians, and ladjax / C++ per call and in scan.

Usage::

    python bench/bench_live.py --rounds 5 --out bench/results/live_cpu.json
    git archive 6d4797a | tar -x -C /tmp/base
    python bench/bench_live.py --checkout /tmp/base --checkout . --out bench/results/live_ab.json
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

D, TAU = 19, 10
HERE = os.path.dirname(os.path.abspath(__file__))


def stream(n: int, seed: int = 0):
    """``(windows (n, tau, d), targets (n,))`` float64: every window novel."""
    import numpy as np

    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 1.0, (n, TAU, D))
    y = np.sin(x[:, -1, 0]) + 0.1 * rng.normal(size=n)
    return x, y


def _quantiles(seconds) -> dict:
    import numpy as np

    us = np.asarray(seconds) * 1e6
    return {"p50_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99))}


def _per_call(fn, n: int) -> dict:
    ts = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        ts.append(time.perf_counter() - t0)
    return _quantiles(ts)


def worker(args) -> dict:
    """Measure one checkout in this (pinned) process; returns the figures."""
    if args.checkout:
        sys.path.insert(0, os.path.abspath(args.checkout))
    import jax
    import jax.numpy as jnp
    import numpy as np

    import ladjax
    from ladjax import data, policy, sogp

    out = {"ladjax": os.path.dirname(os.path.abspath(ladjax.__file__))}
    n = args.calls
    xs, ys = stream(args.fill_500 + n + 1)
    x32, y32 = xs.astype(np.float32), ys.astype(np.float32)

    def params(gp):
        return gp.params(lengthscale=1.0, amplitude=0.05, noise=0.01, eps=1e-3)

    def fresh(state):  # own buffers (an init shares its zeros and identities)
        return jax.tree_util.tree_map(lambda a: jnp.array(a, copy=True), state)

    gp = sogp.regressor(capacity=50, tau=TAU, dim=D)
    body = jax.jit(
        lambda s, x, y: jax.lax.scan(lambda s, xy: (gp.update(s, *xy)[0], None), s, (x, y))[0]
    )
    full = body(fresh(gp.init(params(gp))), x32[:100], y32[:100])  # at capacity
    xd, yd = jnp.asarray(x32[100 : 100 + n]), jnp.asarray(y32[100 : 100 + n])
    jax.block_until_ready(body(full, xd, yd))
    t0 = time.perf_counter()
    jax.block_until_ready(body(full, xd, yd))
    out["sogp_scan"] = {"per_step_us": (time.perf_counter() - t0) / n * 1e6}

    jitted = jax.jit(gp.update)
    rows = [(jnp.asarray(x32[100 + i]), jnp.asarray(y32[100 + i])) for i in range(n)]
    state = [jitted(full, *rows[0])[0]]

    def user_jit(i):
        s, _ = jitted(state[0], *rows[i])
        state[0] = jax.block_until_ready(s)

    out["sogp_jit_call"] = _per_call(user_jit, n)

    state = [gp.update(full, x32[100], float(y32[100]))[0]]

    def eager(i):
        s, _ = gp.update(state[0], x32[100 + i], float(y32[100 + i]))
        state[0] = jax.block_until_ready(s)

    out["sogp_eager"] = _per_call(eager, n)

    gp5 = sogp.regressor(capacity=500, tau=TAU, dim=D)
    body5 = jax.jit(
        lambda s, x, y: jax.lax.scan(lambda s, xy: (gp5.update(s, *xy)[0], None), s, (x, y))[0]
    )
    fill = args.fill_500
    state = [body5(fresh(gp5.init(params(gp5))), x32[:fill], y32[:fill])]

    def eager5(i):
        s, _ = gp5.update(state[0], x32[fill + i], float(y32[fill + i]))
        state[0] = jax.block_until_ready(s)

    eager5(0)
    out["sogp_eager_c500"] = _per_call(eager5, n)

    if hasattr(sogp, "live"):  # the packed live path (absent from older checkouts)
        lv = sogp.live(gp)
        packed = [lv.pack(full)]

        def live_call(i):
            packed[0], info = lv.update(packed[0], x32[100 + i], y32[100 + i])
            return info.var  # read on the host, as a live loop does

        live_call(0)
        out["sogp_live"] = _per_call(live_call, n)

        # refactor_every=0: no periodic O(m^3) re-factorisation on a live step
        gp0 = sogp.regressor(capacity=500, tau=TAU, dim=D, refactor_every=0)
        lv0 = sogp.live(gp0)
        body0 = jax.jit(
            lambda s, x, y: jax.lax.scan(lambda s, xy: (gp0.update(s, *xy)[0], None), s, (x, y))[0]
        )
        packed = [lv0.pack(body0(fresh(gp0.init(params(gp0))), x32[:fill], y32[:fill]))]

        def live500(i):
            packed[0], info = lv0.update(packed[0], x32[fill + i], y32[fill + i])
            return info.var

        live500(0)
        out["sogp_live_c500"] = _per_call(live500, n)

    for k_max in (10, 50):
        model = policy.lad(k_max=k_max)
        live = policy.live(model)
        task, _ = data.assistance_task(n + 200, seed=1)
        obs = [
            jax.tree_util.tree_map(lambda a, i=i: np.asarray(a[i]), task.observation)
            for i in range(n + 200)
        ]
        rng = np.random.default_rng(2)
        acts = rng.normal(0.0, 0.2, (n + 200, 2)).astype(np.float32)
        labels = [data.Label(h=np.True_, a=acts[i]) for i in range(n + 200)]
        packed = [live.pack(model.init())]
        for i in range(200):  # experts in use, programs compiled
            packed[0], _ = live.step(packed[0], obs[i], labels[i])

        def lad(i, live=live, obs=obs, labels=labels, packed=packed):
            packed[0], _ = live.step(packed[0], obs[200 + i], labels[200 + i])

        out[f"lad_k{k_max}"] = _per_call(lad, n)
    return out


def build_reference(folder: str) -> str:
    src = os.path.join(folder, "live_reference.cpp")
    shutil.copy(os.path.join(HERE, "live_reference.cpp"), src)
    exe = os.path.join(folder, "live_reference")
    cmd = ["g++", "-O3", "-march=native", "-DNDEBUG", "-I/usr/include/eigen3", src, "-o", exe]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def reference(exe: str, path: str, n: int, core: int) -> dict:
    cmd = ["taskset", "-c", str(core), exe, path, str(n), "50", str(TAU), str(D), "3"]
    lines = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.split("\n")
    per = sorted(float(line.split()[0]) for line in lines if line.strip())
    return {"per_sample_us": per[len(per) // 2], "repeats_us": per}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--checkout",
        action="append",
        default=None,
        help="a folder holding the ladjax/ to measure (repeat for an A/B)",
    )
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--calls", type=int, default=1500, help="calls timed per figure")
    ap.add_argument("--fill-500", type=int, default=700, help="samples before timing C = 500")
    ap.add_argument("--core", type=int, default=0, help="the CPU core every process is pinned to")
    ap.add_argument("--out", default=None, help="JSON path (must not exist)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        args.checkout = (args.checkout or [None])[0]
        print(json.dumps(worker(args)))
        return
    if args.out and os.path.exists(args.out):
        sys.exit(f"--out: {args.out} exists (not overwritten)")
    if shutil.which("g++") is None or not os.path.isdir("/usr/include/eigen3"):
        sys.exit("the C++ reference needs g++ and Eigen (apt-get install -y g++ libeigen3-dev)")
    import numpy as np

    sys.path.insert(0, HERE)
    from common import machine_info, summarize, write_json

    checkouts = args.checkout or [os.path.dirname(HERE)]
    rounds: list[dict] = []
    with tempfile.TemporaryDirectory(prefix="ladjax_bench_live_") as tmp:
        exe = build_reference(tmp)
        xs, ys = stream(args.fill_500 + args.calls + 1)
        path = os.path.join(tmp, "stream.f64")
        np.concatenate([xs.reshape(-1), ys]).astype("<f8").tofile(path)
        for r in range(args.rounds):
            row = {}
            for c in checkouts:
                cmd = [
                    "taskset",
                    "-c",
                    str(args.core),
                    sys.executable,
                    os.path.abspath(__file__),
                    "--worker",
                    "--checkout",
                    c,
                    "--calls",
                    str(args.calls),
                    "--fill-500",
                    str(args.fill_500),
                ]
                env = dict(os.environ, PYTHONPATH=os.path.abspath(c))
                res = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
                row[c] = json.loads(res.stdout.strip().splitlines()[-1])
            row["cpp"] = reference(exe, path, args.fill_500 + args.calls, args.core)
            rounds.append(row)
            print(json.dumps({"round": r, **row}), flush=True)

    def med(get):
        return summarize([get(row) for row in rounds])

    summary = {"cpp_per_sample_us": med(lambda row: row["cpp"]["per_sample_us"])}
    for c in checkouts:
        s = {}
        for key in rounds[0][c]:
            if key == "ladjax":
                continue
            for stat in rounds[0][c][key]:
                s[f"{key}.{stat}"] = med(lambda row, c=c, key=key, stat=stat: row[c][key][stat])
        cpp = summary["cpp_per_sample_us"]["median"]
        s["ratio_eager_p50_to_cpp"] = s["sogp_eager.p50_us"]["median"] / cpp
        s["ratio_jit_call_p50_to_cpp"] = s["sogp_jit_call.p50_us"]["median"] / cpp
        s["ratio_scan_to_cpp"] = s["sogp_scan.per_step_us"]["median"] / cpp
        s["c500_p99_over_p50"] = (
            s["sogp_eager_c500.p99_us"]["median"] / s["sogp_eager_c500.p50_us"]["median"]
        )
        if "sogp_live.p50_us" in s:
            s["ratio_live_p50_to_cpp"] = s["sogp_live.p50_us"]["median"] / cpp
            s["live_c500_p99_over_p50"] = (
                s["sogp_live_c500.p99_us"]["median"] / s["sogp_live_c500.p50_us"]["median"]
            )
        summary[c] = s
    payload = {
        "benchmark": "bench_live",
        "machine": machine_info(),
        "case": {
            "d": D,
            "tau": TAU,
            "capacity": 50,
            "dtype": "float32",
            "every_step": "full update + deletion",
            "pinned_core": args.core,
        },
        "checkouts": checkouts,
        "rounds": rounds,
        "summary": summary,
    }
    print(json.dumps(summary, indent=1))
    if args.out:
        write_json(args.out, payload)


if __name__ == "__main__":
    main()
