"""How many When-to-Help experts grow, against the expert-creation threshold w_gen.

Records demonstrations on the Fig. 3a course in MJX (the scripted demonstrator), then trains
one LAD model per w_gen value on all but the last demonstration and tests it on the last, all
configurations at once in one vmapped ``ladjax.policy.sweep`` (one compile). Prints the
table, plots experts grown and test AUC against w_gen, and saves the trained model of the
configuration with the best test AUC (``keep_states=True``, ``result.state(i)``), which
``ladjax.policy.load_model`` reads back.

With the unit-variance distance of paper eq. 7 (see the docs' *Mixture of experts* page),
``d_k`` lies in ``[0, 2]`` and an expert whose basis vectors are spread out (mean similarity
``S_k / m_k^2`` small) is never farther than about ``1 + S_k / m_k^2`` from anything, so
``exp(-d_k) < w_gen`` can only fire for ``w_gen`` above about ``exp(-1.2) = 0.30``. On this
course the count goes from one expert to ``K_max`` between about 0.32 and 0.37; Table 1's 0.4
sits past the top of that range.

    python examples/expert_threshold_sweep.py [--demos 3] [--w-gen 0.3 0.33 ...] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ladjax import policy
from ladjax.experiments.reproduce import default_model, horizon_steps, record_demonstrations
from ladjax.sim import cached_env

GRID = (0.30, 0.32, 0.33, 0.34, 0.35, 0.36, 0.37, 0.38, 0.40, 0.45)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=3, help="demonstrations (the last is the test)")
    ap.add_argument("--w-gen", type=float, nargs="+", default=list(GRID), help="values to sweep")
    ap.add_argument("--k-max", type=int, default=50, help="experts per mixture (Table 1: 50)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "output" / "expert_threshold"))
    args = ap.parse_args()
    if args.demos < 2:
        ap.error("--demos: need at least 2 (training demonstrations, then one test)")

    env = cached_env(course="fig3a")
    demos, _ = record_demonstrations(env, args.demos, horizon_steps(env, None), seed=0)
    train, test = demos[: args.demos - 1], demos[args.demos - 1]

    config = default_model(k_max=args.k_max)  # the reproduce command's model (Table 1 + l_U)
    params, values = policy.grid(config, dtype=jnp.float32, when_w_gen=args.w_gen)
    result = policy.sweep(config, params, train, test, values=values, keep_states=True)
    print(result.table(sort_by=None, top=None))

    w = np.asarray(result.values["when_w_gen"])
    experts = np.asarray(result.metrics["experts_when"])
    auc = np.asarray(result.metrics["auc_test"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    best = int(np.nanargmax(auc))
    policy.save_model(out / "best_model.npz", config, result.state(best))
    print(f"wrote {out / 'best_model.npz'} (w_gen {w[best]:g}, test AUC {auc[best]:.4f})")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed (pip install 'ladjax[plot]'): no figure")
        return
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(w, experts, "o-", color="tab:blue")
    ax.set_xlabel("expert-creation threshold w_gen")
    ax.set_ylabel("When-to-Help experts grown", color="tab:blue")
    ax.axvline(0.4, color="grey", lw=0.8, ls="--")
    ax.text(0.4, 0.5 * max(experts.max(), 1), " Table 1", color="grey")
    ax2 = ax.twinx()
    ax2.plot(w, auc, "s-", color="tab:red")
    ax2.set_ylabel("test AUC", color="tab:red")
    ax.set_title(f"{args.demos - 1} training demonstration(s), Fig. 3a course")
    fig.tight_layout()
    fig.savefig(out / "experts_vs_w_gen.png", dpi=120)
    print(f"wrote {out / 'experts_vs_w_gen.png'}")


if __name__ == "__main__":
    main()
