"""The two mixtures of a LAD model, built from its static config (cached per config)."""

from __future__ import annotations

import functools

from ladjax.mixture import OnlineMixture, mixture
from ladjax.sogp.config import SOGPConfig
from ladjax.sogp.learner import from_config
from ladjax.sogp.oiesgp import OIESGP


def gp_config(cfg, likelihood: str) -> SOGPConfig:
    """The experts' sparse-GP config: ``capacity``, ``tau``, ``d`` features; 1 output for the
    probit classifier, 2 ``(a_x, a_theta)`` for the regressor."""
    n_outputs = 1 if likelihood == "probit" else 2
    return SOGPConfig(cfg.capacity, cfg.tau, cfg.dim, n_outputs, likelihood)


def _learner(cfg, likelihood: str):
    gp = gp_config(cfg, likelihood)
    if cfg.adapt:
        return OIESGP(gp, cfg.sngd, rebuild=cfg.rebuild)
    return from_config(gp)


@functools.lru_cache(maxsize=64)
def mixtures(cfg) -> tuple[OnlineMixture, OnlineMixture]:
    """``(when, how)``: the When-to-Help classifier and How-to-Help regressor mixtures."""
    opts = dict(combine=cfg.combine, spawn_test=cfg.spawn_test, layout=cfg.layout)
    when = mixture(_learner(cfg, "probit"), cfg.k_max, **opts)
    how = mixture(_learner(cfg, "gaussian"), cfg.k_max, **opts)
    return when, how
