"""A LAD model for host loops: the state packed on the device, one array in and one out.

A jitted call pays for every array it takes and returns (about a microsecond or two each on
a CPU). :meth:`LADModel.step <ladjax.policy.LADModel>` passes the state's 26 arrays, the
observation's and label's five and the output's ten. A :class:`LiveModel` runs the same
:func:`~ladjax.policy.step` on a :class:`PackedState` (the state's small leaves laid end to
end in one buffer per dtype, its large ones as they are: 7 arrays at ``K_max = 10``), takes
the observation and label as one host vector and returns the output as one. A learning call
then takes 8 arrays and returns 8 (31 and 36 for ``LADModel.step``); an assisting call
returns 4 (13). Same step, same numbers: the states and outputs are bit-identical to
``LADModel.step``'s.

Use it where a host loop calls one step at a time with numpy data (a live robot, a
simulator driven from Python)::

    live = ladjax.policy.live(model)          # model = ladjax.policy.lad(config)
    packed = live.pack(state)                 # LADState -> PackedState
    packed, out = live.step(packed, obs, label)   # out.command, out.assist: numpy values
    state = live.unpack(packed)               # for save_model, inspection, replay

The learning step donates ``packed`` (carry on with the returned one). ``out`` is read on the
host, so :meth:`LiveModel.step` returns when the step is done; for sweeps and replays use
``vmap``/``lax.scan`` over :func:`~ladjax.policy.step` instead.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ladjax._compat import compiler_options
from ladjax._packed import HostVector, PackedLayout, PackedState, flat, vector_fields
from ladjax.data import (
    N_LASER,
    AssistantState,
    EnvironmentState,
    Label,
    Observation,
    UserState,
    label_vector,
    observation_vector,
)
from ladjax.policy.config import LADConfig
from ladjax.policy.model import LADModel, LADState, PolicyOutput, lad, step


def _inputs(config: LADConfig, x: Float[Array, " n"]) -> tuple[Observation, Label | None]:
    """The observation (and label, when ``x`` has one) of a host vector: the observation in
    the order of :func:`~ladjax.data.types.features`, then ``(h, a_x, a_theta)``."""
    i = 4 + (2 if config.with_assistant else 0)
    obs = Observation(
        user=UserState(velocity=x[0:2], command=x[2:4]),
        environment=EnvironmentState(laser=x[i : i + N_LASER]),
        assistant=AssistantState(command=x[4:6]) if config.with_assistant else None,
    )
    if x.shape[0] == config.dim:
        return obs, None
    # h stays a float, so that a NaN flag reaches `step` as "no label" (NaN > 0 is False)
    return obs, Label(h=x[config.dim], a=x[config.dim + 1 : config.dim + 3])


def _learn(config: LADConfig, layout: PackedLayout, packed: PackedState, x):
    state = layout.unpack(packed)
    new, out = step(config, state, *_inputs(config, x))
    return layout.update(packed, state, new), flat(out, x.dtype)


def _assist(config: LADConfig, layout: PackedLayout, small, large, x):
    """An unlabelled step: only small leaves change (the window and two counters), so the
    large ones go in and are not returned."""
    packed = PackedState(large, small)
    state = layout.unpack(packed)
    new, out = step(config, state, *_inputs(config, x))
    packed = layout.update(packed, state, new)
    if any(a is not b for a, b in zip(packed.large, large, strict=True)):
        raise RuntimeError("internal: an assisting step changed a large state leaf")
    return packed.small, flat(out, x.dtype)


class LiveOutput(HostVector):
    """A step's :class:`~ladjax.policy.PolicyOutput` as one host vector, read field by field.

    ``out.command``, ``out.assist``, ... give what the ``PolicyOutput`` field holds, as numpy
    values of its dtype (a scalar or a ``(2,)`` array); :meth:`policy_output` gives the whole
    ``PolicyOutput``.
    """

    __slots__ = ()

    def __init__(self, vector: np.ndarray, fields: dict[str, tuple[int | slice, Any]]):
        super().__init__(vector, fields, PolicyOutput)

    def policy_output(self) -> PolicyOutput:
        return self.value()


class LiveModel(NamedTuple):
    """A LAD model for host loops (see the module docstring).

    - ``pack(state: LADState) -> PackedState`` (a copy: ``state`` stays valid);
      ``unpack(packed) -> LADState``
    - ``step(packed, obs, label=None) -> (PackedState, LiveOutput)``: numpy in, numpy out
      (the output's fields read as numpy scalars and ``(2,)`` arrays), the same numbers as
      :func:`~ladjax.policy.step`. The learning step donates ``packed``.
    """

    config: LADConfig
    model: LADModel
    dtype: np.dtype
    pack: Callable
    unpack: Callable
    step: Callable


def live(model: LADModel | LADConfig | None = None, dtype=jnp.float32) -> LiveModel:
    """A :class:`LiveModel` of ``model`` (a :class:`~ladjax.policy.LADModel`, a config, or
    ``None`` for Table 1) for states of float ``dtype`` (float64 needs ``jax_enable_x64``)."""
    if model is None or isinstance(model, LADConfig):
        model = lad(model)
    if not isinstance(model, LADModel):
        raise TypeError(f"model: expected ladjax.policy.LADModel, got {type(model).__name__}")
    config = model.config
    dtype = np.dtype(dtype)
    template = jax.eval_shape(model.init, model.params(dtype))
    if np.dtype(template.w_h.dtype) != dtype:
        raise ValueError(
            f"dtype: {dtype.name} states need jax_enable_x64; got {template.w_h.dtype}"
        )
    layout = PackedLayout.of(template)
    opts = compiler_options()
    learn = jax.jit(
        functools.partial(_learn, config, layout), donate_argnums=0, compiler_options=opts
    )
    assist = jax.jit(
        functools.partial(_assist, config, layout), donate_argnums=0, compiler_options=opts
    )
    # Undonated, so every output is a new buffer: neither side is invalidated by the other.
    pack_copy, unpack_copy = jax.jit(layout.pack), jax.jit(layout.unpack)
    fields: list[dict] = []  # the output vector's layout, from the first step

    def pack(state: LADState) -> PackedState:
        if not isinstance(state, LADState):
            raise TypeError(f"state: expected ladjax.policy.LADState, got {type(state).__name__}")
        want = jax.tree_util.tree_structure(template)
        got = jax.tree_util.tree_structure(state)
        shapes = [(a.shape, np.dtype(a.dtype)) for a in jax.tree_util.tree_leaves(state)]
        if got != want or shapes != [
            (a.shape, np.dtype(a.dtype)) for a in jax.tree_util.tree_leaves(template)
        ]:
            raise ValueError(
                f"state: expected an unbatched {dtype.name} LADState of this model's config "
                f"(k_max={config.k_max}, capacity={config.capacity}, dim={config.dim})"
            )
        return pack_copy(state)

    def unpack(packed: PackedState) -> LADState:
        return unpack_copy(packed)

    def live_step(packed: PackedState, obs, label=None) -> tuple[PackedState, LiveOutput]:
        x = observation_vector(obs, dtype)
        if (obs.assistant is not None) != config.with_assistant:
            want = "an AssistantState" if config.with_assistant else "None"
            raise ValueError(
                f"observation.assistant: this model has with_assistant="
                f"{config.with_assistant}, so expected {want}"
            )
        if label is None:
            small, v = assist(packed.small, packed.large, x)
            packed = PackedState(packed.large, small)
        else:
            packed, v = learn(packed, np.concatenate([x, label_vector(label, dtype)]))
        if not fields:
            shapes = jax.eval_shape(functools.partial(step, config), template, obs)[1]
            fields.append(vector_fields(shapes, dtype))
        return packed, LiveOutput(np.asarray(v), fields[0])

    live_step._cache_size = lambda: learn._cache_size() + assist._cache_size()
    return LiveModel(config, model, dtype, pack, unpack, live_step)
