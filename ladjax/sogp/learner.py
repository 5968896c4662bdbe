"""Bundled learners in the optax style: ``gp = regressor(...)``, then ``gp.init/update/predict``.

``SparseOnlineGP`` is a ``NamedTuple`` of pure functions closed over a static
:class:`SOGPConfig`; ``vmap`` them over states, ``lax.scan`` them over time. ``update`` and
``predict`` come jitted (once per input shape), so a plain Python loop over samples runs
compiled code: called unjitted, their loops and branches would be traced and compiled anew on
every call (about a second each, and memory that grows with every call). Inside your own
``jit``, ``vmap`` or ``scan`` they are inlined like any other function.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

from ladjax._jit import LazyJit
from ladjax.kernels import Kernel
from ladjax.sogp import predict as _predict
from ladjax.sogp import state as _state
from ladjax.sogp import update as _update
from ladjax.sogp.config import DeletionScore, KernelName, SOGPConfig, SOGPParams, make_params
from ladjax.sogp.update import validate_sample, validate_window


class SparseOnlineGP(NamedTuple):
    """A sparse online GP: a static config and pure ``init``, ``update``, ``predict``.

    - ``init(params) -> SOGPState``
    - ``update(state, x, y) -> (SOGPState, UpdateInfo)``
    - ``predict(state, x) -> Prediction``
    - ``params(**values) -> SOGPParams`` validated hyper-parameters (see ``make_params``).
    """

    config: SOGPConfig
    init: Callable
    update: Callable
    predict: Callable
    params: Callable


def _check_update(config: SOGPConfig, state, x, y, **kw):
    return (state, *validate_sample(config, x, y, state.mean.dtype)), kw


def _check_predict(config: SOGPConfig, state, x, **kw):
    return (state, validate_window(config, x, dtype=state.mean.dtype)), kw


def from_config(config: SOGPConfig) -> SparseOnlineGP:
    """The learner for a given static configuration."""
    return SparseOnlineGP(
        config=config,
        init=functools.partial(_state.init, config),
        update=LazyJit(
            functools.partial(_update.update, config),
            functools.partial(_check_update, config),
            doc=_update.update,
        ),
        predict=LazyJit(
            functools.partial(_predict.predict, config),
            functools.partial(_check_predict, config),
            doc=_predict.predict,
        ),
        params=functools.partial(make_params, config),
    )


def regressor(
    capacity: int,
    tau: int,
    dim: int,
    n_outputs: int = 1,
    *,
    kernel: KernelName | Kernel = "recursive_ard",
    deletion: DeletionScore = "kl",
    refactor_every: int = 64,
) -> SparseOnlineGP:
    """A Gaussian-likelihood sparse online GP regressor with ``n_outputs`` outputs.

    ``refactor_every=0`` turns off the periodic O(m^3) re-factorisation (see
    :class:`SOGPConfig`): every step then costs the same, as a live loop wants."""
    return from_config(
        SOGPConfig(capacity, tau, dim, n_outputs, "gaussian", kernel, deletion, refactor_every)
    )


def classifier(
    capacity: int,
    tau: int,
    dim: int,
    *,
    kernel: KernelName | Kernel = "recursive_ard",
    deletion: DeletionScore = "kl",
    refactor_every: int = 64,
) -> SparseOnlineGP:
    """A probit sparse online GP classifier (labels ``y > 0`` positive); ``refactor_every``
    as in :func:`regressor`."""
    return from_config(
        SOGPConfig(capacity, tau, dim, 1, "probit", kernel, deletion, refactor_every)
    )


__all__ = ["SOGPParams", "SparseOnlineGP", "classifier", "from_config", "regressor"]
