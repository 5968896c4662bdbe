"""Blend the user's and the model's commands instead of switching between them.

Records demonstrations on the Fig. 3a course, trains a LAD model on the first, then drives
impaired laps with the learned model under the paper's switch and the two blended policies of
``ladjax.policy.blend`` (``u = (1 - lambda) u_user + lambda a``), the same drivers for all,
and prints lap time, user authority (mean ``1 - lambda``) and the RMS jerk of the command.

    python examples/blended_policy.py --demos 2 --laps 4
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from ladjax.experiments.reproduce import default_model, horizon_steps, record_demonstrations
from ladjax.policy import init, replay
from ladjax.policy.blend import MAPPINGS, blend_hook, blend_weight
from ladjax.sim import (
    batched_rollout,
    cached_env,
    lap_times,
    randomized_params,
    to_demonstration,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demos", type=int, default=2, help="demonstrations recorded")
    ap.add_argument("--laps", type=int, default=4, help="closed-loop laps per policy")
    ap.add_argument("--k-max", type=int, default=10, help="experts per mixture")
    args = ap.parse_args()

    env = cached_env(course="fig3a")
    n_steps = horizon_steps(env, None)
    demos, _ = record_demonstrations(env, args.demos, n_steps, seed=0)
    cfg = default_model(k_max=args.k_max)
    model, _ = replay(cfg, init(cfg, cfg.params()), demos[0], learn=True)

    # each lap starts with an empty window (a new drive) and the same trained experts
    fresh = model._replace(window=init(cfg).window)
    drivers = randomized_params(jax.random.key(4), args.laps, "impaired")
    states = jax.tree_util.tree_map(lambda x: np.broadcast_to(x, (args.laps, *x.shape)), fresh)
    dt = env.config.control_dt
    print(f"{'policy':<12} {'lap [s]':>8} {'authority':>9} {'jerk w [rad/s^3]':>17}")
    for mapping in MAPPINGS:
        res = batched_rollout(
            env,
            drivers,
            n_steps,
            assist=blend_hook(cfg, mapping),
            assist_state=states,
            assist_state_batched=True,
        )
        lap = np.asarray(lap_times(res.final))[:, 0]
        # lambda of every step: the closed-loop model does not learn, so replaying the laps'
        # observations through it gives the predictions it drove with
        laps = to_demonstration(env, res, "assisted")
        mask = np.asarray(laps.mask)
        lam = np.zeros(mask.shape)
        for i in range(args.laps):
            _, out = replay(cfg, fresh, laps[i], learn=False)
            ok = (
                (np.asarray(out.n_experts_when) > 0)
                & (np.asarray(out.n_experts_how) > 0)
                & np.asarray(out.valid)
                & np.all(np.isfinite(np.asarray(out.action)), axis=-1)
            )
            lam[i] = blend_weight(
                mapping, out.p_help, out.action_var, cfg.how.amplitude, cfg.w_h, ok
            )
        e = np.asarray(res.records.executed)[..., 1]
        inner = mask[:, 2:] & mask[:, :-2]
        jerk = np.sqrt(np.mean((((e[:, 2:] - 2 * e[:, 1:-1] + e[:, :-2]) / dt**2)[inner]) ** 2))
        print(f"{mapping:<12} {np.nanmean(lap):8.1f} {np.mean(1 - lam[mask]):9.3f} {jerk:17.2f}")


if __name__ == "__main__":
    main()
