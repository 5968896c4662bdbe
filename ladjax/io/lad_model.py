"""The LAD model a session runs, and its config as JSON (the recorded ``/learner/model``)."""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

from ladjax.policy import LADConfig, LADModel, lad
from ladjax.policy.checkpoint import config_from_dict, config_to_dict


@functools.lru_cache(maxsize=8)
def lad_model(config: LADConfig | None = None) -> LADModel:
    """The LAD model for ``config`` (default: the paper's Table 1), one per config and
    process, so every session in a process shares its compiled step."""
    return lad(config)


def lad_config_json(config) -> dict:
    """A :class:`~ladjax.policy.LADConfig` as JSON-able values (as in a saved model file)."""
    return config_to_dict(config)


def lad_config_from_json(d: Mapping[str, Any]):
    """The :class:`~ladjax.policy.LADConfig` written by :func:`lad_config_json`."""
    return config_from_dict(dict(d))
