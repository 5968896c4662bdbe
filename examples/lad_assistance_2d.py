"""Learn when and how to help from one demonstration, then assist (ladjax.policy).

A synthetic 2-D task (``ladjax.data.assistance_task``): a robot drives laps, an assistant
takes over inside two marked regions with a known action plus noise. The LAD model (paper
Table 1 defaults) watches one pass, learning online, then runs a fresh pass on its own.
It prints AUC / RMSE / precision-recall, sweeps the assistance threshold ``W_h`` with one
vmapped call, saves the model and reloads it, and plots p(h) over time.

Run:  python examples/lad_assistance_2d.py      (about a minute on a laptop CPU)
"""

from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from ladjax import data, policy

OUT = os.path.join(os.path.dirname(__file__), "output")


def main() -> None:
    noise = 0.1
    train, _ = data.assistance_task(2500, action_noise_std=noise, seed=0)
    test, truth = data.assistance_task(1000, action_noise_std=noise, seed=1)

    model = policy.lad()  # paper Table 1: K_max 50, capacity 50, tau 10, W_h 0.5
    state = model.init(model.params(jnp.float32))
    # One demonstration, online: each step predicts first, then learns from the label.
    state, online = policy.replay(model.config, state, train)
    # A fresh drive, no labels: the policy decides alone.
    _, out = policy.replay(model.config, state, test, learn=False)

    h = np.asarray(test.label.h)
    n_when, n_how = (int(v) for v in policy.count_experts(state))
    prec, rec = policy.precision_recall(out.assist, h)
    print(f"experts grown: When-to-Help {n_when}, How-to-Help {n_how}")
    print(
        f"When-to-Help AUC: online {float(policy.auc(online.p_help, train.label.h)):.4f}, "
        f"fresh drive {float(policy.auc(out.p_help, h)):.4f}"
    )
    rmse = np.asarray(policy.rmse(out.action, test.label.a, h))
    print(f"How-to-Help RMSE (a_x, a_theta): {rmse.round(4)}  (action noise std {noise})")
    print(f"assist decisions: precision {float(prec):.3f}, recall {float(rec):.3f}")

    # Sweep the threshold and the When-to-Help expert-creation threshold in one call.
    params, values = policy.grid(
        model.config, dtype=jnp.float32, w_h=[0.3, 0.5, 0.7, 0.9], when_w_gen=[0.2, 0.4, 0.6]
    )
    # chunk=4: at most 4 configurations a call, all calls one compiled program (for sweeps
    # larger than the device's memory); progress= is told after each call.
    with tqdm(total=len(params.w_h), desc="sweep", unit="config") as bar:
        result = policy.sweep(
            model.config, params, train, test, values=values, chunk=4, progress=bar.update
        )
    print("\nsweep (best first):")
    print(result.table(sort_by="loglik_test", top=6))

    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "lad_model.npz")
    policy.save_model(path, model.config, state)
    config, loaded = policy.load_model(path)
    _, again = policy.replay(config, loaded, test, learn=False)
    assert np.array_equal(np.asarray(again.p_help), np.asarray(out.p_help))
    print(f"\nsaved and reloaded {path}: identical predictions")

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("matplotlib not installed: skipping the plot (pip install 'ladjax[plot]')")
        return
    t = np.asarray(test.time)
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].fill_between(t, 0, h, color="tab:green", alpha=0.25, step="mid", label="assistant helps")
    ax[0].plot(t, np.asarray(out.p_help), lw=1, label="p(h = 1 | x)")
    ax[0].axhline(0.5, color="k", lw=0.6, ls=":")
    ax[0].set_ylabel("When to help")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, np.asarray(test.label.a)[:, 1], ".", ms=2, color="0.6", label="demonstrated")
    ax[1].plot(
        t,
        np.where(np.asarray(out.assist), np.asarray(out.action)[:, 1], np.nan),
        lw=1.2,
        label="policy (when assisting)",
    )
    ax[1].plot(t, truth["action_mean"][:, 1], lw=0.6, color="k", label="noise-free")
    ax[1].set_ylabel("a_theta [rad/s]")
    ax[1].set_xlabel("time [s]")
    ax[1].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    png = os.path.join(OUT, "lad_assistance_2d.png")
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
