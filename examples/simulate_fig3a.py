"""Simulate the paper's §5 calibration on the Fig. 3a course and draw Fig. 12-style paths.

Runs B randomised one-lap episodes under each condition (baseline, impaired, impaired +
scripted demonstrator) in one batched MJX rollout each, prints the mean lap times against
the paper's (44.0 / 61.6 / 46.1 s), saves the demonstrator's demonstrations and a PNG.

    python examples/simulate_fig3a.py [--episodes 20] [--out examples/output] [--render]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ladjax.sim import (
    batched_rollout,
    cached_env,
    lap_times,
    randomized_params,
    save_rollout,
    to_demonstration,
)
from ladjax.sim.plot import plot_course

PAPER = {"baseline": 44.0, "impaired": 61.6, "demonstrator": 46.1}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=80.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(Path(__file__).parent / "output"))
    ap.add_argument(
        "--render", action="store_true", help="also a MuJoCo offscreen render (MUJOCO_GL=egl)"
    )
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    env = cached_env(course="fig3a")
    n_steps = int(args.seconds * 10)
    summary = {}
    for i, cond in enumerate(PAPER):
        params = randomized_params(args.seed + i, args.episodes, cond)
        res = batched_rollout(env, params, n_steps)
        lt = np.asarray(lap_times(res.final))[:, 0]
        h = np.asarray(res.records.label.h)
        summary[cond] = {
            "lap_time_mean_s": float(np.nanmean(lt)),
            "lap_time_std_s": float(np.nanstd(lt)),
            "laps": int(np.isfinite(lt).sum()),
            "paper_s": PAPER[cond],
            "collisions": int(np.asarray(res.final.collisions).sum()),
            "assisted_steps": int(h.sum()),
        }
        demo = to_demonstration(env, res, cond, {"seed": args.seed + i})
        if cond == "demonstrator":
            save_rollout(out / "fig3a_demonstrator.npz", demo)
        plot_course(
            env.course,
            out / f"fig3a_{cond}.png",
            np.asarray(res.records.pose),
            h,
            np.asarray(demo.mask),
            title=f"Fig. 3a, {cond}: mean lap {np.nanmean(lt):.1f} s (paper {PAPER[cond]} s)",
        )
    ratio = summary["impaired"]["lap_time_mean_s"] / summary["demonstrator"]["lap_time_mean_s"]
    summary["impaired_over_demonstrator"] = ratio
    (out / "fig3a_calibration.json").write_text(json.dumps(summary, indent=2))
    for cond, s in summary.items():
        if isinstance(s, dict):
            print(
                f"{cond:13s} {s['lap_time_mean_s']:5.1f} +- {s['lap_time_std_s']:.1f} s "
                f"(paper {s['paper_s']} s), {s['laps']} laps, {s['collisions']} collisions"
            )
    print(f"impaired / demonstrator = {ratio:.3f} (paper 1.34)")
    if args.render:
        from ladjax.sim.plot import render_course

        render_course("fig3a", out / "fig3a_render.png")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
