"""The optional confidence gate in closed loop: where the learned model takes over, and how fast
the laps are, with and without ``LADConfig.assist_max_var``.

The paper's policy assists whenever ``p(h = 1 | x) > W_h``. Near the edge of what one
demonstration covers the probit ``p`` can sit just above 0.5; the gate (not in the paper) also
asks that the How-to-Help variance ``V[f]`` be below a fraction of its prior ``sigma_f^2``.
This script takes the reproduction's models after a single demonstration (the same
demonstrations, orders and random drivers as ``ladjax reproduce``), drives the impaired driver
with each gate, and prints where assistance happened:

    python examples/confidence_gate_closed_loop.py               # the README's table, ~10 min
    python examples/confidence_gate_closed_loop.py --gates none 0.7 --laps 4 --demos 3

Writes ``gate_closed_loop.json`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ladjax.experiments import reproduce as rep
from ladjax.sim import cached_env


def _gate(text: str) -> float | None:
    return None if text.lower() in ("none", "off") else float(text)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gates", nargs="+", type=_gate, default=[None, 0.7, 0.5])
    ap.add_argument("--demos", type=int, default=10, help="demonstrations recorded [10]")
    ap.add_argument("--permutations", type=int, default=15, help="models (one per order) [15]")
    ap.add_argument("--laps", type=int, default=20, help="closed-loop laps per gate [20]")
    ap.add_argument("--course", default="sim", choices=sorted(rep.COURSES))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("out/gate"))
    args = ap.parse_args()

    cfg = rep.ReproduceConfig(
        course=args.course,
        n_demos=args.demos,
        n_permutations=args.permutations,
        n_laps=args.laps,
        seed=args.seed,
    )
    env = cached_env(course=cfg.course_name)
    n_steps = rep.horizon_steps(env, cfg.seconds)
    print(f"recording {cfg.n_demos} demonstrations on {env.course.name} ...")
    demos, _ = rep.record_demonstrations(env, cfg.n_demos, n_steps, cfg.seed)
    orders = rep.permutation_orders(cfg.n_demos, cfg.n_permutations, cfg.seed)
    print(f"training {len(orders)} models, each on one demonstration ...")
    models = rep.first_demonstration_models(cfg.model, demos, orders)

    rows = []
    print(
        f"{'gate':>6} {'steps':>6} {'hard %':>7} {'soft':>5} {'left':>5} {'early':>6} {'lap s':>7}"
    )
    for gate in args.gates:
        model_cfg = cfg.model.replace(assist_max_var=gate)
        loop = rep.closed_loop(
            env, model_cfg, models, cfg.n_laps, n_steps, cfg.seed, conditions=("model",)
        )["model"]
        where = rep.zone_attribution(env.course, loop["assist"], loop["zone"], loop["progress"])
        onset = rep.onset_attribution(env.course, loop["assist"], loop["progress"], loop["mask"])
        laps = loop["lap_time_s"]
        row = {
            "assist_max_var": gate,
            "assistance": where,
            "early_laps": onset["early_laps"],
            "lap_time_s_median": float(np.nanmedian(laps)) if np.isfinite(laps).any() else None,
            "laps_completed": int(np.isfinite(laps).sum()),
            "collisions": loop["collisions"],
        }
        rows.append(row)
        lap = row["lap_time_s_median"]
        print(
            f"{'off' if gate is None else gate:>6} {where['steps']:>6} "
            f"{100 * (where['hard_fraction'] or 0):>7.1f} {where['soft_right']:>5} "
            f"{where['left']:>5} {onset['early_laps']:>6} "
            f"{'-' if lap is None else f'{lap:.1f}':>7}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "gate_closed_loop.json"
    path.write_text(json.dumps(rep.to_jsonable({"config": cfg.as_dict(), "rows": rows}), indent=1))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
