"""Wall-clock cost of ``ladjax reproduce`` and ``ladjax study``, as a user runs them.

Modes (each writes one JSON to ``bench/results/`` unless ``--out`` says otherwise):

- ``reproduce``: the command in a fresh process, first with an empty compilation cache
  (cold: compilation included), then again with that cache (warm), ``--repeats`` times
  each; also whether the two runs' numbers agree.
- ``study``: one ``ladjax study`` run (cold cache) with the given study arguments;
  configuration-experiments per hour.
- ``ab``: ``ladjax reproduce`` of this checkout against another checkout (``--base``, e.g.
  ``git worktree add /tmp/base 6d4797a``), alternating runs, the same arguments, each with
  its own warm cache; and how far the base's numbers are from this checkout's.

On a machine with ``nvidia-smi`` the GPU's utilisation is sampled every 0.2 s during each run
(``gpu_busy``: the mean and the share of samples above 0 %).

Examples::

    python bench/bench_reproduce.py reproduce --repeats 2
    python bench/bench_reproduce.py study -- --grid w_h=0.3:0.8:32 --grid when_w_gen=0.2:0.55:32
    python bench/bench_reproduce.py ab --base /tmp/base --rounds 3 -- --quick
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import machine_info, nvidia_smi, summarize

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class GpuSampler:
    """Samples ``nvidia-smi``'s GPU utilisation [%] in a thread while a run lasts."""

    def __init__(self, period: float = 0.2):
        self.period, self.samples, self._stop = period, [], threading.Event()
        self._thread = None
        self.available = shutil.which("nvidia-smi") is not None

    def _run(self):
        while not self._stop.is_set():
            try:
                out = nvidia_smi("utilization.gpu", "csv,noheader,nounits", timeout=5)
                self.samples.append(float(out.stdout.split()[0]))
            except (OSError, ValueError, IndexError, subprocess.SubprocessError):
                pass
            self._stop.wait(self.period)

    def __enter__(self):
        if self.available:
            self._thread = threading.Thread(target=self._run, daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def summary(self) -> dict | None:
        if not self.samples:
            return None
        s = self.samples
        return {
            "mean_utilization_pct": sum(s) / len(s),
            "busy_share": sum(x > 0 for x in s) / len(s),
            "samples": len(s),
            "period_s": self.period,
        }


def run_cli(root: str, args: list[str], cache: str, env_extra: dict | None = None) -> dict:
    """``ladjax <args>`` from checkout ``root`` in a fresh process; wall time and output."""
    env = dict(os.environ)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    env["LADJAX_CACHE_DIR"] = cache
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(env_extra or {})
    with GpuSampler() as gpu:
        t0 = time.perf_counter()
        r = subprocess.run(
            [sys.executable, "-m", "ladjax.cli", *args],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
        )
        wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"ladjax {' '.join(args)} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}")
    return {"wall_s": wall, "stdout": r.stdout, "gpu_busy": gpu.summary()}


def _reproduce_args(extra: list[str], out: str) -> list[str]:
    return ["reproduce", "--no-plot", "-o", out, *extra]


def _numbers(summary: dict) -> dict:
    """The reproduction's headline numbers (for comparing two runs)."""
    w, hw, cl = summary["when_to_help"], summary["how_to_help"], summary["closed_loop"]
    out = {
        "auc_test_mixture": w["mixture"]["auc_test_phase"]["values"],
        "auc_train_mixture": w["mixture"]["auc_train_phase"]["values"],
        "experts_when": w["mixture"]["experts"]["values"],
        "rmse_angular_pooled": [hw["mixture"]["rmse_test_pooled"]["angular"]],
        "gate": [cl["gate"]["assist_max_var"]],
    }
    if "single" in w:
        out["auc_test_single"] = w["single"]["auc_test_phase"]["values"]
    for c, s in cl["lap_time_s"].items():
        out[f"lap_{c}_s"] = s["values"]
    out["model_assist_steps"] = [cl["model_assistance"]["steps"]]
    return out


def _diff(a: dict, b: dict) -> dict:
    """Largest absolute difference of each headline number (``None``: one side missing)."""
    out = {}
    for k in a:
        x, y = a.get(k), b.get(k)
        if x is None or y is None or len(x) != len(y):
            out[k] = None
            continue
        d = [abs(p - q) for p, q in zip(x, y, strict=True) if p is not None and q is not None]
        nulls = sum((p is None) != (q is None) for p, q in zip(x, y, strict=True))
        out[k] = {"max_abs": max(d) if d else 0.0, "null_mismatches": nulls}
    return out


def bench_reproduce(args, extra):
    runs = {"cold": [], "warm": []}
    numbers = []
    timing = []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cache = os.path.join(tmp, "cache")
            for kind in ("cold", "warm"):
                out = os.path.join(tmp, kind)
                r = run_cli(ROOT, _reproduce_args(extra, out), cache)
                (name,) = [f for f in os.listdir(out) if f.endswith("_results.json")]
                s = json.load(open(os.path.join(out, name)))
                runs[kind].append({"wall_s": r["wall_s"], "gpu_busy": r["gpu_busy"]})
                timing.append({"kind": kind, **s["timing"]})
                numbers.append(_numbers(s))
                print(f"reproduce {kind}: {r['wall_s']:.1f} s  {s['timing']}", flush=True)
    return {
        "what": "ladjax reproduce in a fresh process, cold then warm compilation cache",
        "args": extra,
        "cold_s": summarize([r["wall_s"] for r in runs["cold"]]),
        "warm_s": summarize([r["wall_s"] for r in runs["warm"]]),
        "runs": runs,
        "stage_timing": timing,
        "cold_vs_warm_numbers": _diff(numbers[0], numbers[1]),
        "numbers": numbers[0],
    }


def _commit(root: str) -> str | None:
    """The commit checked out at ``root`` (``None`` outside a git checkout)."""
    r = subprocess.run(
        ["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return r.stdout.strip() or None if r.returncode == 0 else None


def bench_study(args, extra):
    with tempfile.TemporaryDirectory() as tmp:
        cache = os.path.join(tmp, "cache")
        out = os.path.join(tmp, "study")
        r = run_cli(ROOT, ["study", "-o", out, *extra], cache)
        table = json.load(open(os.path.join(out, "study.json")))
        if args.keep:
            os.makedirs(args.keep, exist_ok=True)
            for f in os.listdir(out):
                p = os.path.join(out, f)
                if os.path.isfile(p):
                    shutil.copy(p, args.keep)
    n = table["n_configurations"]
    cfg = table["config"]
    print(r["stdout"][-2000:], flush=True)
    return {
        "what": "one ladjax study run in a fresh process, cold compilation cache",
        "args": extra,
        "wall_s": r["wall_s"],
        "n_configurations": n,
        "configuration_experiments_per_hour": n / r["wall_s"] * 3600.0,
        "sizes": {
            "k_max": cfg["model"]["k_max"],
            "n_permutations": cfg["n_permutations"],
            "n_demos": cfg["n_demos"],
            "n_laps": cfg["n_laps"],
        },
        "study_timing": table["timing"],
        "gpu_busy": r["gpu_busy"],
        "all_checks_pass": sum(row["checks_passed"] == 8 for row in table["rows"]),
    }


def bench_ab(args, extra):
    if not args.base or not os.path.isdir(os.path.join(args.base, "ladjax")):
        raise SystemExit("ab: --base must be a checkout of ladjax (git worktree add /tmp/base REV)")
    sides = {"new": ROOT, "base": os.path.abspath(args.base)}
    walls = {k: [] for k in sides}
    inner = {k: [] for k in sides}
    numbers = {}
    with tempfile.TemporaryDirectory() as tmp:
        caches = {k: os.path.join(tmp, f"cache-{k}") for k in sides}
        for k, root in sides.items():  # warm each side's cache once, untimed
            run_cli(root, _reproduce_args(extra, os.path.join(tmp, f"warm-{k}")), caches[k])
        for i in range(args.rounds):
            order = ("new", "base") if i % 2 == 0 else ("base", "new")
            for k in order:
                out = os.path.join(tmp, f"{k}-{i}")
                r = run_cli(sides[k], _reproduce_args(extra, out), caches[k])
                (name,) = [f for f in os.listdir(out) if f.endswith("_results.json")]
                s = json.load(open(os.path.join(out, name)))
                walls[k].append(r["wall_s"])
                inner[k].append(s["timing"]["total_s"])
                numbers[k] = _numbers(s)
                print(f"round {i} {k}: {r['wall_s']:.1f} s (inside {s['timing']})", flush=True)
    return {
        "what": "ladjax reproduce, this checkout against a base, alternating, warm caches",
        "args": extra,
        "base": sides["base"],
        "base_commit": _commit(sides["base"]),
        "wall_s": {k: summarize(v) for k, v in walls.items()},
        "inside_total_s": {k: summarize(v) for k, v in inner.items()},
        "new_over_base_median": summarize(walls["new"])["median"]
        / summarize(walls["base"])["median"],
        "numbers_new_minus_base": _diff(numbers["new"], numbers["base"]),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", choices=["reproduce", "study", "ab"])
    ap.add_argument("--repeats", type=int, default=1, help="reproduce: cold+warm pairs [1]")
    ap.add_argument("--rounds", type=int, default=3, help="ab: alternating rounds [3]")
    ap.add_argument("--base", help="ab: the other checkout")
    ap.add_argument("--keep", help="study: copy the study's outputs into this folder")
    ap.add_argument("--out", help="the JSON to write (default bench/results/...)")
    ap.add_argument("--tag", default="", help="added to the default file name")
    args, extra = ap.parse_known_args()
    extra = [a for a in extra if a != "--"]
    t0 = time.perf_counter()
    result = {"reproduce": bench_reproduce, "study": bench_study, "ab": bench_ab}[args.mode](
        args, extra
    )
    result["bench_s"] = time.perf_counter() - t0
    result["machine"] = machine_info()
    path = args.out or os.path.join(
        ROOT, "bench", "results", f"bench_reproduce_{args.mode}{args.tag}.json"
    )
    if os.path.exists(path) and not args.out:
        raise SystemExit(f"{path} exists; pass --out or --tag to write elsewhere")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
