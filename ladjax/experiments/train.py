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

from ladjax.data.demonstration import Demonstration, demonstration, load_demonstrations
from ladjax.policy import (
    LADConfig,
    LADState,
    auc,
    count_experts,
    precision_recall,
    replay,
    rmse,
)


def load_demonstration_files(
    paths: Sequence[str | os.PathLike], rate_hz: float = 10.0
) -> list[Demonstration]:
    """Unbatched demonstrations from ``.npz`` files (a batched file gives each of its
    demonstrations in order) and ``.mcap`` recordings (compiled at ``rate_hz``), in the
    order given.

    Raises:
        ValueError: naming the file, for an unknown suffix, a file that is truncated or not
            a demonstration, arrays at another sample rate than ``rate_hz`` [Hz], or a
            recording none of whose learner steps was demonstrated (an ``assist`` or
            ``manual`` session: its ``h`` would be the model's own decisions). In a
            demonstration session, the steps the demonstrator missed are masked (the count
            is in the metadata, ``undemonstrated_steps_masked``).
    """
    out: list[Demonstration] = []
    for p in paths:
        try:
            out.extend(_load_one(p, rate_hz))
        except (ValueError, TypeError, OSError) as err:
            msg = str(err)
            raise ValueError(msg if os.fspath(p) in msg else f"{p}: {msg}") from err
    return out


def _load_one(path: str | os.PathLike, rate_hz: float) -> list[Demonstration]:
    suffix = Path(path).suffix.lower()
    if suffix == ".npz":
        demo = load_demonstrations(path)
        rate = demo.meta.get("rate_hz")
        if rate is not None and not np.isclose(float(rate), rate_hz):
            raise ValueError(
                f"{path}: demonstrations sampled at {rate} Hz, the model learns at {rate_hz} Hz"
            )
        return _unbatched(demo)
    if suffix == ".mcap":
        from ladjax.io.record import compile_demonstration, read_recording

        rec = read_recording(path)
        steps = rec["/learner/step"]
        labelled = np.array([bool(payload.get("labelled")) for _, payload in steps], bool)
        if steps and not labelled.any():
            raise ValueError(
                f"{path}: none of its {len(steps)} learner steps was demonstrated (an assist "
                "or manual session: its h would be the model's own decisions); train on "
                "demonstrations (`ladjax run --mode demonstrate`, `ladjax record`)"
            )
        if len(steps) > 1:
            rate = 1.0 / float(np.median(np.diff([payload["t"] for _, payload in steps])))
            if not np.isclose(rate, rate_hz, rtol=0.05):
                raise ValueError(
                    f"{path}: the learner stepped at {rate:.3g} Hz, the model learns at "
                    f"{rate_hz} Hz"
                )
        demo = compile_demonstration(rec, rate_hz=rate_hz)
        if steps and not labelled.all():
            # Steps the demonstrator missed (its device dropped out) are masked: learning
            # them as "no help" would teach the model the dropout.
            mask = np.asarray(demo.mask) & labelled
            demo = demonstration(
                demo.observation,
                demo.label._replace(h=np.asarray(demo.label.h) & mask),
                time=demo.time,
                mask=mask,
                rate_hz=rate_hz,
                metadata={**demo.meta, "undemonstrated_steps_masked": int((~labelled).sum())},
            )
        return [demo]
    raise ValueError(f"{path}: expected a demonstration .npz or a .mcap recording, got {suffix!r}")


def check_features(
    config: LADConfig, demos: Sequence[Demonstration], names: Sequence[str] | None = None
) -> None:
    """Every demonstration has the assistant's command exactly when ``config`` learns from it
    (``LADConfig.with_assistant``); the error names the first that does not."""
    names = [f"demonstration {i}" for i in range(len(demos))] if names is None else names
    for name, d in zip(names, demos, strict=True):
        has = d.observation.assistant is not None
        if has != config.with_assistant:
            raise ValueError(
                f"{name}: the demonstration {'has' if has else 'lacks'} the assistant's command "
                f"and the model is built {'with' if config.with_assistant else 'without'} it "
                "(LADConfig.with_assistant)"
            )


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


def _unbatched(demos) -> list[Demonstration]:
    """A list of unbatched demonstrations from one (batched or not) or a sequence of them."""
    demos = [demos] if isinstance(demos, Demonstration) else list(demos)
    out = []
    for d in demos:
        out.extend([d[i] for i in range(d.batch_shape[0])] if d.batch_shape else [d])
    return out


def train(
    config: LADConfig,
    state: LADState,
    demos: Sequence[Demonstration],
    test: Sequence[Demonstration] = (),
    progress: Callable[[int], object] | None = None,
) -> tuple[LADState, dict]:
    """Replay ``demos`` prequentially into ``state``, then score ``test`` in test mode.

    ``demos`` and ``test``: a :class:`Demonstration` (batched ones give each of theirs) or a
    sequence of them.

    Returns ``(state, report)``: ``report["train"]`` and ``report["test"]`` hold one
    :func:`score` per demonstration (prequential for training), ``report["experts"]`` the
    ``(when, how)`` experts after training. ``progress(1)`` is called after each
    demonstration.
    """
    demos, test = _unbatched(demos), _unbatched(test)
    if not demos:
        raise ValueError("demos: expected at least one demonstration to train on")
    check_features(config, [*demos, *test])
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
