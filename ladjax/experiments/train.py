"""Train a LAD model offline on recorded demonstrations (what ``ladjax train`` runs).

Demonstration files are ``.npz`` arrays (:func:`ladjax.data.save_demonstrations`, e.g. from
``ladjax simulate`` or ``ladjax replay --npz``) or ``.mcap`` recordings (compiled with
:func:`ladjax.io.record.compile_demonstration`). They are replayed in order, prequentially
(each step predicted, then learned), through one model; optional test demonstrations are
then scored in test mode. :func:`ladjax.policy.replay` pads every demonstration to a
power-of-two length, so recordings of different lengths share one compiled program.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from ladjax.data.demonstration import Demonstration, load_demonstrations
from ladjax.policy import (
    LADConfig,
    LADState,
    auc,
    count_experts,
    precision_recall,
    replay,
    rmse,
)


def load_demonstration_files(paths: Sequence[str | os.PathLike]) -> list[Demonstration]:
    """Unbatched demonstrations from ``.npz`` files (a batched file gives each of its
    demonstrations in order) and ``.mcap`` recordings, in the order given.

    Raises:
        ValueError: for an unknown suffix, or a file that is truncated or not a
            demonstration (the loaders' own messages, naming the file).
    """
    out: list[Demonstration] = []
    for p in paths:
        suffix = Path(p).suffix.lower()
        if suffix == ".npz":
            demo = load_demonstrations(p)
            out.extend(
                [demo[i] for i in range(demo.batch_shape[0])] if demo.batch_shape else [demo]
            )
        elif suffix == ".mcap":
            from ladjax.io.record import compile_demonstration

            out.append(compile_demonstration(p))
        else:
            raise ValueError(
                f"{p}: expected a demonstration .npz or a .mcap recording, got {suffix!r}"
            )
    return out


def score(out, demo: Demonstration) -> dict:
    """One demonstration's scores: steps, the share of ``h = 1``, AUC of ``p(h)``,
    ``(linear, angular)`` RMSE of the action over ``h = 1`` steps, and the assist
    decision's precision and recall (NaN where undefined)."""
    m = np.asarray(demo.mask)
    h = np.asarray(demo.label.h) & m
    n = int(m.sum())
    n_help = int(h.sum())
    a = float(auc(out.p_help, h, m)) if 0 < n_help < n else float("nan")
    r = np.asarray(rmse(out.action, demo.label.a, h), float) if n_help else np.full(2, np.nan)
    prec, rec = precision_recall(out.assist, h, m)
    return {
        "steps": n,
        "help_fraction": n_help / max(n, 1),
        "auc": a,
        "rmse": r.tolist(),
        "precision": float(prec),
        "recall": float(rec),
    }


def train(
    config: LADConfig,
    state: LADState,
    demos: Sequence[Demonstration],
    test: Sequence[Demonstration] = (),
    progress: Callable[[int], object] | None = None,
) -> tuple[LADState, dict]:
    """Replay ``demos`` prequentially into ``state``, then score ``test`` in test mode.

    Returns ``(state, report)``: ``report["train"]`` and ``report["test"]`` hold one
    :func:`score` per demonstration (prequential for training), ``report["experts"]`` the
    ``(when, how)`` experts after training. ``progress(1)`` is called after each
    demonstration.
    """
    if not demos:
        raise ValueError("demos: expected at least one demonstration to train on")
    report: dict = {"train": [], "test": []}
    for d in demos:
        state, out = replay(config, state, d, learn=True)
        report["train"].append(score(out, d))
        if progress is not None:
            progress(1)
    for d in test:
        _, out = replay(config, state, d, learn=False)
        report["test"].append(score(out, d))
        if progress is not None:
            progress(1)
    n_when, n_how = count_experts(state)
    report["experts"] = [int(n_when), int(n_how)]
    return state, report
