"""Closed-loop laps (paper Fig. 5): the unimpaired driver, the impaired driver, the impaired
driver with the scripted demonstrator, and the impaired driver with the learned LAD step as
the simulator's assist hook (no demonstrator).

The three conditions without a model are one batched MJX rollout; the ``model`` condition
is another, over every configuration and lap at once: episode ``i`` of configuration ``c``
drives with that configuration's model of permutation ``i mod P`` (trained on that order's
first demonstration) and the configuration's own confidence gate, a traced threshold on the
How-to-Help variance, so configurations with different gates share one program. Every
configuration drives with the same randomised drivers (common random numbers), so their lap
times differ only by their models.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from ladjax.data.window import window_init
from ladjax.policy import LADConfig, LADState
from ladjax.policy.model import step

CONDITIONS = ("baseline", "impaired", "demonstrator", "model")
"""Closed-loop conditions of Fig. 5 (``model``: impaired driver, learned LAD assistance)."""


class NoBar:
    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def gate_threshold(cfg: LADConfig, gate: float | None) -> float:
    """The hook's threshold on ``V[f]`` for a gate ``V[f] / sigma_f^2 < gate`` (``None``:
    the paper's rule, no gate)."""
    return np.inf if gate is None else gate * cfg.how.amplitude


def assist_hook(cfg: LADConfig):
    """The learned LAD step as the simulator's assist hook (predict only, no learning), on
    ``(LADState, threshold)``: it assists where the step does and ``V[f] < threshold``
    (:func:`gate_threshold`). ``cfg.assist_max_var`` must be ``None`` (the threshold is
    the gate)."""
    if cfg.assist_max_var is not None:
        raise ValueError("assist_hook: pass the gate as the threshold, not cfg.assist_max_var")

    def hook(hook_state, obs):
        state, threshold = hook_state
        state, out = step(cfg, state, obs)
        assist = out.assist & (out.action_var < threshold)
        return (state, threshold), assist, out.action

    return hook


def _lap_models(models, n_laps: int, cfg: LADConfig) -> LADState:
    """``(C, P)`` models -> ``(C * n_laps,)`` states: lap ``i`` of configuration ``c`` gets
    model ``(c, i mod P)`` with an empty window (a new drive)."""
    c, p = np.shape(models.w_h)[:2]
    pick = np.arange(n_laps) % p
    laps = jax.tree_util.tree_map(lambda x: x[:, pick].reshape(c * n_laps, *x.shape[2:]), models)
    fresh = window_init(cfg.tau, cfg.dim, models.w_h.dtype)
    window = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (c * n_laps, *x.shape)), fresh)
    return laps._replace(window=window)


def _as_batched(models) -> tuple[LADState, bool]:
    """A list of one configuration's models (one per permutation) or a ``(C, P)`` batched
    state -> ``((C, P) state, was_a_list)``."""
    if isinstance(models, LADState):
        return models, False
    models = list(models)
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs)[None], *models)
    return stacked, True


def _info(env, res, condition, sel=slice(None)):
    from ladjax.sim import lap_times, to_demonstration

    res = jax.tree_util.tree_map(lambda x: x[sel], res)
    demo = to_demonstration(env, res, condition)
    mask = np.asarray(demo.mask)
    return {
        "lap_time_s": np.asarray(lap_times(res.final))[..., 0].astype(float),
        "collisions": int(np.asarray(res.final.collisions).sum()),
        "pose": np.asarray(res.records.pose),
        "assist": np.asarray(res.records.label.h) & mask,
        "zone": np.asarray(res.records.zone),
        "progress": np.asarray(res.records.progress),
        "user_turn": np.asarray(demo.observation.user.command)[..., 1],
        "mask": mask,
    }


def closed_loop(
    env,
    cfg: LADConfig,
    models,
    n_laps: int,
    n_steps: int,
    seed: int,
    bar=None,
    conditions: Sequence[str] = CONDITIONS,
    gates=None,
    driver: dict | None = None,
):
    """Lap times of the conditions; the ``model`` condition drives with the learned step.

    Args:
        env: the :class:`~ladjax.sim.WheelchairEnv`.
        cfg: the models' static config. Without ``gates`` its ``assist_max_var`` is every
            model's gate.
        models: one configuration's models, a list (one per permutation), or a
            :class:`~ladjax.policy.LADState` with leading ``(C, P)`` (``Runs.first``).
        n_laps: episodes (one lap each) per condition and configuration.
        n_steps: control steps per episode.
        seed: the drivers' seed (condition ``k`` of :data:`CONDITIONS` draws from
            ``seed + 1 + k``).
        bar: optional progress bar (``update``).
        conditions: some of :data:`CONDITIONS`.
        gates: optional ``(C,)`` gates (``V[f] / sigma_f^2`` below which a model may assist;
            NaN or ``None``: no gate), one per configuration.
        driver: optional fixed driver and demonstrator settings for
            :func:`ladjax.sim.randomized_params` (``clamp``, ``omega_max``, ``onset``).

    Returns:
        ``{condition: info}`` with ``lap_time_s`` [s], ``collisions``, and per step the
        pose, the assistance flag, the zone, the arc length ``progress`` [m], the user's
        angular command ``user_turn`` [rad/s] and the mask; the ``model`` condition's
        arrays lead with ``(C, n_laps)`` for batched ``models`` (``(n_laps,)`` for a list).
    """
    unknown = set(conditions) - set(CONDITIONS)
    if unknown:
        raise ValueError(f"conditions: expected some of {CONDITIONS}, got {sorted(unknown)}")
    from ladjax.sim import batched_rollout, randomized_params

    bar = bar or NoBar()
    out = {}

    def drivers(cond):
        k = CONDITIONS.index(cond)
        sim_cond = "impaired" if cond == "model" else cond
        return randomized_params(jax.random.key(seed + 1 + k), n_laps, sim_cond, **(driver or {}))

    plain = [c for c in CONDITIONS if c in conditions and c != "model"]
    if plain:  # one rollout: the conditions differ only in traced flags
        params = [drivers(c) for c in plain]
        params = jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *params)
        res = batched_rollout(env, params, n_steps)
        for i, cond in enumerate(plain):
            out[cond] = _info(env, res, cond, slice(i * n_laps, (i + 1) * n_laps))
            bar.update(1)
    if "model" in conditions:
        batched, was_list = _as_batched(models)
        c = int(np.shape(batched.w_h)[0])
        free = cfg.replace(assist_max_var=None)
        if gates is None:
            gates = [cfg.assist_max_var] * c
        thr = np.asarray(
            [gate_threshold(cfg, None if g is None or not np.isfinite(g) else g) for g in gates],
            np.float64,
        ).astype(batched.w_h.dtype)
        if thr.shape != (c,):
            raise ValueError(f"gates: expected {c} gates (one per configuration), got {thr.shape}")
        states = _lap_models(batched, n_laps, cfg)
        thr = jnp.asarray(np.repeat(thr, n_laps))
        params = drivers("model")
        params = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(x[None], (c, *x.shape)).reshape(c * n_laps, *x.shape[1:]),
            params,
        )
        res = batched_rollout(
            env,
            params,
            n_steps,
            assist=assist_hook(free),
            assist_state=(states, thr),
            assist_state_batched=True,
        )
        info = _info(env, res, "assisted")
        info = {
            k: v if np.ndim(v) == 0 else v.reshape(c, n_laps, *v.shape[1:]) for k, v in info.items()
        }
        if was_list:
            info = {k: v if np.ndim(v) == 0 else v[0] for k, v in info.items()}
        else:  # per configuration
            info["collisions"] = np.asarray(
                np.asarray(res.final.collisions).reshape(c, n_laps, -1).sum(axis=(1, 2))
            )
        out["model"] = info
        bar.update(1)
    return out


def gate_from_variances(rel_var, quantile: float) -> float | None:
    """The gate for relative variances ``V[f] / sigma_f^2`` of assisted steps: their
    ``quantile``, capped at 1; ``None`` (no gate) when there is none to place it on."""
    v = np.asarray(rel_var, float).reshape(-1)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return None
    return float(min(np.quantile(v, quantile), 1.0))


def calibrate_gates(held_action_var, demos, orders, amplitude, quantile: float) -> list[dict]:
    """The closed loop's confidence gate of each configuration, from the demonstrations.

    Each model (trained on the first demonstration of its order) predicted the
    demonstrations it did not learn (:attr:`~ladjax.experiments.protocol.Runs.held_action_var`,
    ``(C, P, N - 1, T)``); a configuration's gate is the ``quantile`` of the How-to-Help
    ``V[f] / sigma_f^2`` over those predictions' steps where the demonstrator helped
    (:func:`gate_from_variances`), pooled over its ``P`` models.

    Args:
        held_action_var: ``(C, P, N - 1, T)``.
        demos: the ``(N, T)`` demonstrations.
        orders: ``(P, N)`` the runs' orders.
        amplitude: ``(C,)`` or scalar How-to-Help ``sigma_f^2`` of each configuration.
        quantile: in ``(0, 1]``.

    Returns:
        One dict a configuration: ``{"assist_max_var": gate or None, "quantile", "steps":
        assisted steps used, "rel_var_at": {"50%", "90%", "99%"}: their quantiles}``.
    """
    var = np.asarray(held_action_var, float)
    orders = np.asarray(orders)
    on = np.asarray(demos.mask) & np.asarray(demos.label.h).astype(bool)  # (N, T)
    held_on = on[orders[:, 1:]]  # (P, N - 1, T)
    amp = np.broadcast_to(np.asarray(amplitude, float), (var.shape[0],))
    out = []
    for c in range(var.shape[0]):
        rel = var[c][held_on] / amp[c]
        rel = rel[np.isfinite(rel)]
        at = {f"{q:g}%": float(np.quantile(rel, q / 100)) for q in (50, 90, 99)} if rel.size else {}
        out.append(
            {
                "assist_max_var": gate_from_variances(rel, quantile),
                "quantile": quantile,
                "steps": int(rel.size),
                "rel_var_at": at,
            }
        )
    return out
