"""The optional confidence gate in closed loop: where the learned model takes over, and how fast
the laps are, with and without ``LADConfig.assist_max_var``.

The paper's policy assists whenever ``p(h = 1 | x) > W_h``. Near the edge of what one
demonstration covers the probit ``p`` can sit just above 0.5; the gate (not in the paper) also
asks that the How-to-Help variance ``V[f]`` be below a fraction of its prior ``sigma_f^2``.
``ladjax reproduce`` sets the gate from the demonstrations (``auto``:
``reproduce.calibrate_gate``); ``off`` is the paper's rule. This script takes the
reproduction's models after a single demonstration (the same demonstrations, orders and random
drivers as ``ladjax reproduce``), drives the impaired driver with each gate, and prints where
assistance happened.

``--held-out-w-h`` also chooses ``W_h`` the usual way for a threshold, on data the models
did not learn: each model predicts the demonstrations other than its own (test mode), and the
``W_h`` of the grid with the highest pooled F1 of ``p > W_h`` against the demonstrator's
``h`` drives one more closed-loop row (gate off):

    python examples/confidence_gate_closed_loop.py --held-out-w-h  # the docs' table (minutes)
    python examples/confidence_gate_closed_loop.py --gates off auto 0.7 --seed 1
    python examples/confidence_gate_closed_loop.py --gates off auto --laps 4 --demos 3

Writes ``gate_closed_loop.json`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ladjax.experiments import reproduce as rep
from ladjax.sim import cached_env

W_H_GRID = np.round(np.arange(0.30, 0.951, 0.05), 2)


def _gate(text: str) -> float | str | None:
    t = text.lower()
    return None if t in ("none", "off") else "auto" if t == "auto" else float(t)


def held_out_f1(model_cfg, demos, orders, models, grid=W_H_GRID) -> list[dict]:
    """Pooled F1, precision and recall of ``p > W_h`` against ``h`` for each ``W_h`` of
    ``grid``, over every model's prediction (test mode) of the demonstrations it did not learn.
    """
    p_help, h = [], []
    for held, out in rep.held_out_predictions(model_cfg, demos, orders, models):
        mask = np.asarray(held.mask)
        p_help.append(np.asarray(out.p_help)[mask])
        h.append(np.asarray(held.label.h)[mask])
    p_help, h = np.concatenate(p_help), np.concatenate(h).astype(bool)
    if not h.any():
        raise SystemExit(
            "--held-out-w-h: no held-out step with h = 1 to score a threshold on; "
            "record at least two demonstrations (--demos)"
        )
    rows = []
    for w in grid:
        a = p_help > w
        tp, fp, fn = int(np.sum(a & h)), int(np.sum(a & ~h)), int(np.sum(~a & h))
        rows.append(
            {
                "w_h": float(w),
                "f1": 2 * tp / max(2 * tp + fp + fn, 1),
                "precision": tp / max(tp + fp, 1),
                "recall": tp / max(int(h.sum()), 1),
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gates", nargs="+", type=_gate, default=[None, "auto", 0.7, 0.5])
    ap.add_argument("--demos", type=int, default=10, help="demonstrations recorded [10]")
    ap.add_argument("--permutations", type=int, default=15, help="models (one per order) [15]")
    ap.add_argument("--laps", type=int, default=20, help="closed-loop laps per gate [20]")
    ap.add_argument(
        "--held-out-w-h",
        action="store_true",
        help="also run W_h chosen by the best F1 on the demonstrations each model did not learn",
    )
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

    runs = [(gate, None) for gate in args.gates]
    threshold = None
    if args.held_out_w_h:
        f1 = held_out_f1(cfg.model, demos, orders, models)
        best = max(f1, key=lambda r: r["f1"])
        threshold = {"grid": f1, "chosen": best["w_h"]}
        print("held-out W_h:  " + "  ".join(f"{r['w_h']:.2f}: F1 {r['f1']:.3f}" for r in f1))
        print(f"chosen W_h = {best['w_h']:.2f} (F1 {best['f1']:.4f})")
        runs.append((None, best["w_h"]))

    calibrated = None
    if "auto" in args.gates:
        calibrated = rep.calibrate_gate(cfg.model, demos, orders, models, rep.GATE_QUANTILE)
        print(
            f"auto gate: {calibrated['assist_max_var']} (the {rep.GATE_QUANTILE:.0%} quantile "
            f"over {calibrated['steps']} held-out assisted steps)"
        )
    rows = []
    print(
        f"{'gate':>6} {'W_h':>5} {'steps':>6} {'hard %':>7} {'soft':>5} {'left':>5} "
        f"{'early':>6} {'lap s':>7}"
    )
    for gate, w_h in runs:
        source = "auto" if gate == "auto" else "fixed" if gate is not None else "off"
        if gate == "auto":
            gate = calibrated["assist_max_var"]
        model_cfg = cfg.model.replace(assist_max_var=gate)
        run_models = models
        if w_h is not None:  # W_h is traced: the models' own field, not the config
            run_models = [m._replace(w_h=jnp.asarray(w_h, m.w_h.dtype)) for m in models]
        loop = rep.closed_loop(
            env, model_cfg, run_models, cfg.n_laps, n_steps, cfg.seed, conditions=("model",)
        )["model"]
        where = rep.zone_attribution(env.course, loop["assist"], loop["zone"], loop["progress"])
        onset = rep.onset_attribution(env.course, loop["assist"], loop["progress"], loop["mask"])
        laps = loop["lap_time_s"]
        row = {
            "assist_max_var": gate,
            "gate": source,
            "w_h": float(models[0].w_h) if w_h is None else w_h,
            "assistance": where,
            "early_laps": onset["early_laps"],
            "lap_time_s_median": float(np.nanmedian(laps)) if np.isfinite(laps).any() else None,
            "laps_completed": int(np.isfinite(laps).sum()),
            "collisions": loop["collisions"],
        }
        rows.append(row)
        lap = row["lap_time_s_median"]
        print(
            f"{'off' if gate is None else f'{gate:.3g}':>6} {row['w_h']:>5.2f} {where['steps']:>6} "
            f"{100 * (where['hard_fraction'] or 0):>7.1f} {where['soft_right']:>5} "
            f"{where['left']:>5} {onset['early_laps']:>6} "
            f"{'-' if lap is None else f'{lap:.1f}':>7}"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "gate_closed_loop.json"
    path.write_text(
        json.dumps(
            rep.to_jsonable(
                {
                    "config": cfg.as_dict(),
                    "rows": rows,
                    "held_out_w_h": threshold,
                    "auto_gate": calibrated,
                }
            ),
            indent=1,
        )
    )
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
