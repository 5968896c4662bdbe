"""The LAD model and shared-control policy (paper §3, §4.3, eq. 1).

Quick use::

    model = ladjax.policy.lad()                       # Table 1 defaults, float32
    state = model.init()
    state, out = model.step(state, obs, label)       # demonstrating: predict, then learn
    state, out = model.step(state, obs)              # assisting: out.command, out.assist
    state, outs = ladjax.policy.replay(model.config, state, demo)   # lax.scan over a log

For a host loop (numpy in, numpy out, one step a call), :func:`live` runs the same step on a
packed state with fewer arrays to pass per call::

    live = ladjax.policy.live(model)
    packed = live.pack(state)
    packed, out = live.step(packed, obs, label)
"""

from ladjax.policy.checkpoint import config_from_dict, config_to_dict, load_model, save_model
from ladjax.policy.config import (
    HOW_TO_HELP,
    TRACED_FIELDS,
    WHEN_TO_HELP,
    ExpertDefaults,
    LADConfig,
    LADParams,
)
from ladjax.policy.live import LiveModel, PackedState, live
from ladjax.policy.metrics import auc, nlpd, precision_recall, rmse
from ladjax.policy.model import (
    LADModel,
    LADState,
    PolicyOutput,
    StepOptions,
    count_experts,
    init,
    lad,
    log_likelihood,
    predict,
    step,
)
from ladjax.policy.replay import bucket_length, replay
from ladjax.policy.sweeps import SweepResult, batched_init, batched_step, grid, sweep

__all__ = [
    "HOW_TO_HELP",
    "TRACED_FIELDS",
    "WHEN_TO_HELP",
    "ExpertDefaults",
    "LADConfig",
    "LADModel",
    "LADParams",
    "LADState",
    "LiveModel",
    "PackedState",
    "PolicyOutput",
    "StepOptions",
    "SweepResult",
    "auc",
    "batched_init",
    "batched_step",
    "bucket_length",
    "config_from_dict",
    "config_to_dict",
    "count_experts",
    "grid",
    "init",
    "lad",
    "live",
    "load_model",
    "log_likelihood",
    "nlpd",
    "precision_recall",
    "predict",
    "replay",
    "rmse",
    "save_model",
    "step",
    "sweep",
]
