"""Train a LAD model offline on demonstration files of different lengths, save it, load it.

The same as ``ladjax train a.npz b.npz --test t.npz -o model.npz``, from Python. The files
here are the synthetic 2-D assistance task (``ladjax.data.assistance_task``); use
``ladjax simulate`` for wheelchair demonstrations in MJX, or ``.mcap`` recordings from
``ladjax record``/``ladjax run`` (compiled with ``ladjax.io.record.compile_demonstration``).
``ladjax.policy.replay`` pads each demonstration to a power-of-two length, so the 300- and
420-step files below run one compiled program.

    python examples/train_from_recordings.py [--out out/train]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import jax.numpy as jnp

from ladjax import data, policy
from ladjax.experiments.train import load_demonstration_files, train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("out/train"))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    files = []
    for name, n_steps, seed in (("drive_a", 300, 0), ("drive_b", 420, 1), ("held_out", 250, 2)):
        demo, _ = data.assistance_task(n_steps, seed=seed)
        path = args.out / f"{name}.npz"
        data.save_demonstrations(path, demo)
        files.append(path)

    config = policy.LADConfig(k_max=10)  # Table 1, fewer experts
    state = policy.init(config, config.params(jnp.float32))
    demos = load_demonstration_files(files[:2])
    test = load_demonstration_files(files[2:])
    state, report = train(config, state, demos, test)
    for kind in ("train", "test"):
        for s in report[kind]:
            lin, ang = s["rmse"]
            print(
                f"{kind:>5}: {s['steps']} steps, AUC {s['auc']:.3f}, "
                f"RMSE {lin:.3f} / {ang:.3f}, precision {s['precision']:.3f}, "
                f"recall {s['recall']:.3f}"
            )
    print("experts (When, How):", report["experts"])

    path = args.out / "model.npz"
    policy.save_model(path, config, state)
    config2, state2 = policy.load_model(path)
    _, out = policy.replay(config2, state2, test[0], learn=False)
    print(
        f"saved {path}; reloaded, it assists on {int(out.assist.sum())} of {test[0].n_steps} steps"
    )


if __name__ == "__main__":
    main()
