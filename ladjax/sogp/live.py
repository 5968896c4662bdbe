"""A sparse online GP for host loops: the state in a few device buffers, numpy in and out.

An eager ``gp.update(state, x, y)`` passes the state's 18 arrays in, and the new state's and
the ``UpdateInfo``'s 25 out; on a CPU each array costs a few microseconds of host time, which
at small capacities is several times the update's own arithmetic. A :class:`LiveGP` runs the
same :func:`~ladjax.sogp.update` on a :class:`~ladjax.sogp.PackedState` (the state's small
leaves end to end in one buffer per dtype, the ``(m + 1, tau, d)`` basis as it is), takes the
window and target as one host vector, donates the state and returns the ``UpdateInfo`` as
one vector. Same update, same numbers: the states are bit-identical to ``gp.update``'s.

Use it where a host loop feeds one sample at a time with numpy data::

    gp = ladjax.sogp.regressor(capacity=50, tau=10, dim=19)
    live = ladjax.sogp.live(gp)
    packed = live.pack(gp.init(gp.params(lengthscale=1.0)))
    packed, info = live.update(packed, window, y)   # info.var, info.full: numpy values
    pred = live.predict(packed, window)             # pred.mean, pred.var, pred.noise
    state = live.unpack(packed)                     # an SOGPState, for inspection or scan

``update`` donates ``packed``: carry on with the returned one. For replays and sweeps use
``lax.scan``/``vmap`` over ``gp.update`` instead. At large capacities build the learner with
``refactor_every=0``, so that no live step pays for an O(m^3) re-factorisation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ladjax._compat import compiler_options
from ladjax._packed import HostVector, PackedLayout, PackedState, flat, vector_fields
from ladjax.sogp import predict as _predict
from ladjax.sogp import update as _update
from ladjax.sogp.config import SOGPConfig
from ladjax.sogp.learner import SparseOnlineGP
from ladjax.sogp.state import Prediction, SOGPState, UpdateInfo


class LiveGP(NamedTuple):
    """A sparse online GP for host loops (see the module docstring).

    - ``pack(state: SOGPState) -> PackedState`` (a copy: ``state`` stays valid);
      ``unpack(packed) -> SOGPState``
    - ``update(packed, x, y) -> (PackedState, HostVector of UpdateInfo)``: ``x`` a
      ``(tau, dim)`` window, ``y`` a ``(p,)`` or scalar target (a classifier: ``y > 0`` is the
      positive class); donates ``packed``.
    - ``predict(packed, x) -> HostVector of Prediction``.
    """

    config: SOGPConfig
    dtype: np.dtype
    pack: Callable
    unpack: Callable
    update: Callable
    predict: Callable


def _update_packed(config: SOGPConfig, layout: PackedLayout, packed: PackedState, xy):
    n = config.tau * config.dim
    x = xy[:n].reshape(config.tau, config.dim)
    y = xy[n:] if config.n_outputs > 1 else xy[n]
    state = layout.unpack(packed)
    new, info = _update.update(config, state, x, y)
    return layout.update(packed, state, new), flat(info, xy.dtype)


def _predict_packed(config: SOGPConfig, layout: PackedLayout, packed: PackedState, x):
    pred = _predict.predict(config, layout.unpack(packed), x)
    return flat(pred, x.dtype)


def live(gp: SparseOnlineGP, dtype=jnp.float32) -> LiveGP:
    """A :class:`LiveGP` of ``gp`` for states of float ``dtype`` (float64 needs
    ``jax_enable_x64``)."""
    if not isinstance(gp, SparseOnlineGP):
        raise TypeError(f"gp: expected ladjax.sogp.SparseOnlineGP, got {type(gp).__name__}")
    config = gp.config
    dtype = np.dtype(dtype)
    template = jax.eval_shape(gp.init, gp.params(dtype=dtype))
    if np.dtype(template.mean.dtype) != dtype:
        raise ValueError(f"dtype: {dtype.name} states need jax_enable_x64")
    layout = PackedLayout.of(template)
    opts = compiler_options()
    update_program = jax.jit(
        functools.partial(_update_packed, config, layout),
        donate_argnums=0,
        compiler_options=opts,
    )
    predict_program = jax.jit(
        functools.partial(_predict_packed, config, layout), compiler_options=opts
    )
    pack_copy, unpack_copy = jax.jit(layout.pack), jax.jit(layout.unpack)
    info_fields = vector_fields(
        jax.eval_shape(gp.update, template, *_example(config, dtype))[1], dtype
    )
    pred_fields = vector_fields(
        jax.eval_shape(gp.predict, template, _example(config, dtype)[0]), dtype
    )
    n_x, n_y = config.tau * config.dim, config.n_outputs
    window_shape = (config.tau, config.dim)

    def pack(state: SOGPState) -> PackedState:
        if not isinstance(state, SOGPState):
            raise TypeError(f"state: expected ladjax.sogp.SOGPState, got {type(state).__name__}")
        if not layout.matches(state):
            mean = state.mean
            raise ValueError(
                f"state: expected an unbatched {dtype.name} SOGPState of this learner "
                f"(capacity={config.capacity}, tau={config.tau}, dim={config.dim}), got "
                f"{np.dtype(mean.dtype).name} with mean {tuple(mean.shape)}"
            )
        return pack_copy(state)

    def unpack(packed: PackedState) -> SOGPState:
        return unpack_copy(packed)

    def window(x) -> np.ndarray:
        x = np.asarray(x, dtype)
        if x.shape != window_shape:
            raise ValueError(
                f"x: expected a window of shape {window_shape} (tau, dim), got {x.shape}"
            )
        return x

    def update(packed: PackedState, x, y) -> tuple[PackedState, HostVector]:
        xy = np.empty(n_x + n_y, dtype)
        xy[:n_x] = window(x).ravel()
        y = np.asarray(y, dtype)
        if y.size != n_y or y.ndim > 1:
            want = f"({n_y},)" if n_y > 1 else "a scalar"
            raise ValueError(f"y: expected {want} target, got shape {y.shape}")
        xy[n_x:] = y.ravel()
        packed, v = update_program(packed, xy)
        return packed, HostVector(np.asarray(v), info_fields, UpdateInfo)

    def predict(packed: PackedState, x) -> HostVector:
        v = predict_program(packed, window(x))
        return HostVector(np.asarray(v), pred_fields, Prediction)

    update._cache_size = lambda: update_program._cache_size()
    predict._cache_size = lambda: predict_program._cache_size()
    return LiveGP(config, dtype, pack, unpack, update, predict)


def _example(config: SOGPConfig, dtype) -> tuple[jax.ShapeDtypeStruct, jax.ShapeDtypeStruct]:
    y_shape = (config.n_outputs,) if config.n_outputs > 1 else ()
    return (
        jax.ShapeDtypeStruct((config.tau, config.dim), dtype),
        jax.ShapeDtypeStruct(y_shape, dtype),
    )
