"""Benchmark the MJX wheelchair simulator: control steps per second of batched rollouts.

One control step is 0.1 s of simulated time: 15 laser rays, the driver, impairment,
demonstrator and safety layer, ``n_substeps`` physics steps (``mjx.step``), localisation,
lap timing and collision checks, and the per-step records a demonstration needs. Beside it,
MuJoCo's C ``mj_step`` on the same model, single-threaded (driven from Python: per control
step ``n_substeps`` ``mj_step`` calls and 15 ``mj_ray`` calls; and ``mj_step`` alone).

    python bench/bench_sim.py                                  # CPU: B = 1, 64, 256, 1024
    python bench/bench_sim.py --batches 1024 8192 32768        # one GPU

Writes ``bench/results/bench_sim_<platform>_<device>[_<tag>].json`` (``--tag`` names a variant,
e.g. ``--substeps 1 --tag sub1``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import jax
import numpy as np
from common import machine_info, summarize


def bench_mjx(env, batch: int, n_steps: int, repeats: int) -> dict:
    from ladjax.sim import batched_rollout, randomized_params

    params = randomized_params(0, batch, "demonstrator")
    t0 = time.perf_counter()
    jax.block_until_ready(batched_rollout(env, params, n_steps).final.progress)
    compile_s = time.perf_counter() - t0
    times = []
    for r in range(repeats):
        params = randomized_params(r + 1, batch, "demonstrator")
        jax.block_until_ready(params)
        t0 = time.perf_counter()
        res = batched_rollout(env, params, n_steps)
        jax.block_until_ready(res.records.pose)
        times.append(time.perf_counter() - t0)
    best = min(times)
    steps = batch * n_steps
    return {
        "batch": batch,
        "n_steps": n_steps,
        "first_call_s": compile_s,
        "times_s": times,
        "control_steps_per_s": steps / best,
        "control_steps_per_s_median": steps / float(np.median(times)),
        "control_steps_per_s_summary": summarize([steps / t for t in times]),
        "physics_steps_per_s": steps * env.config.n_substeps / best,
    }


def bench_c(env, n_steps: int) -> dict:
    """MuJoCo C on the same model, single thread, driven from Python."""
    import mujoco

    m = env.mj_model
    d = mujoco.MjData(m)
    line = env.course.line
    d.qpos[:3] = (*line.points[0], line.heading[0])
    mujoco.mj_forward(m, d)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"laser_{j:02d}") for j in range(15)]
    group = np.array([1, 0, 0, 0, 0, 0], np.uint8)
    gid = np.zeros(1, np.int32)
    n_sub = env.config.n_substeps
    t0 = time.perf_counter()
    for _ in range(n_steps):
        for s in sites:
            mujoco.mj_ray(
                m,
                d,
                d.site_xpos[s],
                d.site_xmat[s].reshape(3, 3)[:, 2].copy(),
                group,
                1,
                env.chair_body,
                gid,
            )
        th = d.qpos[2]
        d.qvel[:] = (0.3 * np.cos(th), 0.3 * np.sin(th), 0.1)
        for _ in range(n_sub):
            mujoco.mj_step(m, d)
    ctrl = n_steps / (time.perf_counter() - t0)
    n_phys = 20 * n_steps
    t0 = time.perf_counter()
    for _ in range(n_phys):
        mujoco.mj_step(m, d)
    phys = n_phys / (time.perf_counter() - t0)
    return {"control_steps_per_s": ctrl, "mj_step_per_s": phys, "n_substeps": n_sub}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--course", default="fig3a")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 256, 1024])
    ap.add_argument("--steps", type=int, default=200, help="control steps per rollout")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--substeps", type=int, default=None)
    ap.add_argument("--no-c", action="store_true", help="skip the MuJoCo C baseline")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    ap.add_argument("--tag", default="", help="suffix of the JSON file name (a variant)")
    args = ap.parse_args()

    from ladjax.sim import SimConfig, WheelchairEnv

    cfg = SimConfig(course=args.course)
    if args.substeps:
        cfg = SimConfig(course=args.course, n_substeps=args.substeps)
    env = WheelchairEnv.make(cfg)
    dev = jax.devices()[0]
    result = {
        "benchmark": "ladjax.sim batched rollout (demonstrator condition, records kept)",
        "course": env.course.name,
        "ngeom": int(env.mj_model.ngeom),
        "n_wall_boxes": len(env.course.walls),
        "n_laser_rays": 15,
        "n_substeps": env.config.n_substeps,
        "control_dt_s": env.config.control_dt,
        "platform": dev.platform,
        "device": getattr(dev, "device_kind", str(dev)),
        "jax": jax.__version__,
        "host": platform.node(),
        "cpu_count": __import__("os").cpu_count(),
        "machine": machine_info(),
        "mjx": [],
    }
    import mujoco

    result["mujoco"] = mujoco.__version__
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = f"_{args.tag}" if args.tag else ""
    path = out / f"bench_sim_{dev.platform}_{result['device'].replace(' ', '_')}{tag}.json"
    for b in args.batches:
        r = bench_mjx(env, b, args.steps, args.repeats)
        result["mjx"].append(r)
        path.write_text(json.dumps(result, indent=2))  # kept if a later batch fails
        print(
            f"B={b:6d}: {r['control_steps_per_s']:.3e} control steps/s "
            f"({r['physics_steps_per_s']:.3e} physics steps/s), "
            f"first call {r['first_call_s']:.1f} s",
            flush=True,
        )
    if not args.no_c:
        c = bench_c(env, max(args.steps, 500))
        result["mujoco_c"] = c
        for r in result["mjx"]:
            r["ratio_vs_c_control_steps"] = r["control_steps_per_s"] / c["control_steps_per_s"]
        print(
            f"MuJoCo C (1 thread, from Python): {c['control_steps_per_s']:.3e} control steps/s, "
            f"mj_step alone {c['mj_step_per_s']:.3e}/s",
            flush=True,
        )
    path.write_text(json.dumps(result, indent=2))
    print(path)


if __name__ == "__main__":
    main()
