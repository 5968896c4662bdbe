"""Replaying a recorded session through a step again, bitwise.

:func:`replay_lad` rebuilds the recorded LAD model from ``/learner/model`` and replays the
session through the same jitted step (:func:`replay` does it for any step), comparing each
recorded ``/learner/digest``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import jax.numpy as jnp
import numpy as np

from ladjax.data.types import EnvironmentState, Label, Observation, UserState
from ladjax.io.digest import state_digest
from ladjax.io.lad_model import lad_config_from_json, lad_model
from ladjax.io.mcap_read import Recording, read_recording
from ladjax.policy import LADModel


def learner_inputs(payload: Mapping[str, Any]) -> tuple[Observation, Label | None]:
    """Rebuild the exact step inputs from a ``/learner/step`` message (same dtype, same bits)."""
    dt = np.dtype(payload.get("dtype", "float32"))
    obs = Observation(
        user=UserState(
            velocity=jnp.asarray(np.asarray(payload["velocity"], dt)),
            command=jnp.asarray(np.asarray(payload["command"], dt)),
        ),
        environment=EnvironmentState(laser=jnp.asarray(np.asarray(payload["laser"], dt))),
    )
    label = None
    if payload.get("labelled"):
        label = Label(
            h=jnp.asarray(bool(payload["h"])), a=jnp.asarray(np.asarray(payload["a"], dt))
        )
    return obs, label


def replay(
    rec: Recording | str | os.PathLike,
    step: Callable,
    state,
    check_digests: bool = True,
) -> ReplayResult:
    """Run the recorded learner inputs through ``step`` again, in order, one call per sample.

    The same jitted ``step`` on the same backend reproduces the recorded run bitwise (the
    inputs are stored exactly); with ``check_digests`` each recorded ``/learner/digest`` is
    compared and the first mismatch reported.
    """
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    digests = {p["k"]: p["sha256"] for _, p in rec["/learner/digest"]} if check_digests else {}
    outputs = []
    mismatch = None
    checked = 0
    for _, p in rec["/learner/step"]:
        obs, label = learner_inputs(p)
        state, out = step(state, obs, label)
        outputs.append(out)
        k = p["k"]
        if k in digests:
            checked += 1
            if mismatch is None and state_digest(state) != digests[k]:
                mismatch = k
    return ReplayResult(state, outputs, len(outputs), checked, mismatch, rec.truncated)


def recorded_model(rec: Recording | str | os.PathLike, state=None, model=None):
    """The LAD model and initial state a recorded session started from: ``(model, state)``.

    Args:
        rec: the recording (its ``/learner/model`` message names the config and the initial
            state's digest).
        state: the initial state, when the session started from a saved model (the state of
            :func:`ladjax.policy.load_model`); default: the config's untrained ``init()``.
        model: a :class:`~ladjax.policy.LADModel` to use instead of building one (it must
            have the recorded config); pass the session's own to share its compiled step.

    Raises:
        ValueError: the recording has no LAD model record, ``model`` has another config, or
            the initial state does not match the recorded digest (the message says which
            file to pass).
    """
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    msgs = rec["/learner/model"]
    if not msgs or msgs[0][1].get("policy") != "lad":
        name = msgs[0][1].get("policy") if msgs else None
        raise ValueError(
            f"{rec.path}: the session did not run a ladjax.policy LAD model "
            f"(policy {name!r}); replay it from Python with ladjax.io.record.replay(rec, "
            "step, state)"
        )
    info = msgs[0][1]
    config = lad_config_from_json(info["config"])
    if model is None:
        model = lad_model(config)
    elif not isinstance(model, LADModel) or model.config != config:
        raise ValueError("model: expected a ladjax.policy.LADModel with the recorded config")
    if state is None:
        state = model.init(model.params(np.dtype(info.get("dtype", "float32"))))
        if state_digest(state) != info["initial_digest"]:
            raise ValueError(
                f"{rec.path}: the session started from a trained model, not an untrained one; "
                "pass that model's state (ladjax replay --model FILE)"
            )
    elif state_digest(state) != info["initial_digest"]:
        raise ValueError(
            f"{rec.path}: the initial state given is not the one the session started from "
            "(digest differs)"
        )
    return model, state


def replay_lad(rec: Recording | str | os.PathLike, state=None, model=None) -> ReplayResult:
    """Replay a recorded LAD session through the recorded model's jitted step (see
    :func:`recorded_model` for ``state`` and ``model``); bitwise on the same backend."""
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    model, state = recorded_model(rec, state, model)
    return replay(rec, model.step, state)


@dataclass
class ReplayResult:
    """Result of :func:`replay`.

    Attributes:
        state: learner state after the last replayed step.
        outputs: the step's outputs, one per sample.
        n_steps: samples replayed.
        digests_checked: recorded digests compared.
        first_mismatch: step index of the first digest that differed (``None``: all equal).
        truncated: the recording was cut short.
    """

    state: Any
    outputs: list
    n_steps: int
    digests_checked: int
    first_mismatch: int | None
    truncated: bool
