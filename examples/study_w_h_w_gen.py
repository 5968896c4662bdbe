"""A study of the §5 experiment over W_h x w_gen (the When-to-Help expert threshold).

Every configuration runs the whole experiment of ``ladjax reproduce``: demonstrations,
train/test over the permutations, the confidence gate, closed-loop laps and the eight checks.
The configurations differ only in traced values, so each chunk of them is one compiled
program. Prints the best configurations and writes the table and the figures.

    python examples/study_w_h_w_gen.py                  # 6 x 5 grid, quick settings
    python examples/study_w_h_w_gen.py --tiny           # seconds-long smoke run
    ladjax study --grid w_h=0.3:0.8:11 --grid when_w_gen=0.2:0.5:7   # the same, as a command
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from ladjax.experiments.reproduce import ReproduceConfig
from ladjax.experiments.study import (
    best_rows,
    grid_values,
    run_study,
    write_figures,
    write_table,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tiny", action="store_true", help="2 x 2 grid, 2 short demonstrations")
    ap.add_argument("--out", type=Path, default=Path("out/study_w_h_w_gen"))
    args = ap.parse_args()

    if args.tiny:
        base = ReproduceConfig.quick(n_demos=2, n_permutations=2, n_laps=2, seconds=30.0)
        base = base.replace(model=base.model.replace(k_max=3, capacity=8, adapt=False))
        axes = {"w_h": [0.4, 0.6], "when_w_gen": [0.3, 0.5]}
    else:
        base = ReproduceConfig.quick()
        axes = {
            "w_h": np.round(np.linspace(0.3, 0.8, 6), 3).tolist(),
            "when_w_gen": np.round(np.linspace(0.2, 0.5, 5), 3).tolist(),
        }
    values = grid_values(axes)
    print(f"{len(values)} configurations of the §5 experiment ({base.course_name})")
    res = run_study(base, values, keep_summaries=False)
    args.out.mkdir(parents=True, exist_ok=True)
    files = write_table(res.rows, res.fields, args.out)
    try:
        files += write_figures(res.rows, res.fields, args.out)
    except ImportError:
        print("matplotlib not installed: no figures")
    print(f"{'w_h':>5} {'w_gen':>6} {'checks':>6} {'AUC':>6} {'lap s':>6} {'won back':>8}")
    for i in best_rows(res.rows, 5):
        r = res.rows[i]
        lap = "—" if r["lap_model_s"] is None else f"{r['lap_model_s']:.1f}"
        share = "—" if r["impairment_recovered"] is None else f"{r['impairment_recovered']:.0%}"
        print(
            f"{r['w_h']:5.2f} {r['when_w_gen']:6.2f} {r['checks_passed']:6d} "
            f"{r['auc_test']:6.3f} {lap:>6} {share:>8}"
        )
    print(f"{res.timing['total_s']:.0f} s")
    for f in files:
        print(f"wrote {f}")


if __name__ == "__main__":
    main()
