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
import math
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ladjax._compat import compiler_options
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
from ladjax.mixture import Stacked
from ladjax.policy.config import LADConfig
from ladjax.policy.model import LADModel, LADState, PolicyOutput, lad, step

SMALL_BYTES = 16 * 1024
"""A state leaf smaller than this is packed; larger ones (the experts' float buffers and
routing bases) stay separate arrays, updated in place by a donated step."""


class PackedState(NamedTuple):
    """A :class:`~ladjax.policy.LADState` with its small leaves in one buffer per dtype.

    Attributes:
        large: the state's large leaves (``>= SMALL_BYTES``), as they are.
        small: every other leaf, laid end to end in one 1-D buffer per dtype (the layout of
            :class:`~ladjax.mixture.Stacked`).

    Made by :meth:`LiveModel.pack`; :meth:`LiveModel.unpack` gives the ``LADState`` back,
    bit for bit. The layout is the :class:`LiveModel`'s, not stored here, so this is a plain
    tuple of arrays (cheap for a jitted call to take).
    """

    large: tuple[Array, ...]
    small: tuple[Array, ...]

    def __repr__(self) -> str:
        def shapes(arrays):
            return ", ".join(f"{np.dtype(a.dtype).name}{tuple(a.shape)}" for a in arrays)

        return f"PackedState(large=[{shapes(self.large)}], small=[{shapes(self.small)}])"


class _Layout(NamedTuple):
    """Where each leaf of a LADState goes in a PackedState (static, hashable)."""

    treedef: Any  # of LADState
    large: tuple[int, ...]  # leaf indices kept as they are
    small: Any  # the Stacked layout of the other leaves

    @classmethod
    def of(cls, state) -> _Layout:
        leaves, treedef = jax.tree_util.tree_flatten(state)
        large = tuple(
            i
            for i, a in enumerate(leaves)
            if math.prod(a.shape) * np.dtype(a.dtype).itemsize >= SMALL_BYTES
        )
        small = [a for i, a in enumerate(leaves) if i not in large]
        # the layout only: packing abstract leaves allocates nothing
        layout = jax.eval_shape(lambda *a: Stacked.pack(a, lead=0), *small).layout
        return cls(treedef, large, layout)

    def pack(self, state: LADState) -> PackedState:
        leaves = jax.tree_util.tree_leaves(state)
        small = Stacked.pack(tuple(a for i, a in enumerate(leaves) if i not in self.large), lead=0)
        return PackedState(tuple(leaves[i] for i in self.large), small.buffers)

    def update(self, packed: PackedState, old: LADState, new: LADState) -> PackedState:
        """``packed`` (which holds ``old``) made to hold ``new``: only the small leaves that
        are not ``old``'s own arrays are written, each into its slice (in place when the
        buffers are donated), so an assisting step leaves the experts' counters alone."""
        old_leaves = jax.tree_util.tree_leaves(old)
        new_leaves = jax.tree_util.tree_leaves(new)
        small = [i for i in range(len(new_leaves)) if i not in self.large]
        buffers = list(packed.small)
        for f, i in zip(self.small.leaves, small, strict=True):
            if new_leaves[i] is not old_leaves[i]:
                part = jnp.ravel(new_leaves[i]).astype(buffers[f.buffer].dtype)
                buffers[f.buffer] = buffers[f.buffer].at[f.offset : f.offset + f.size].set(part)
        return PackedState(tuple(new_leaves[i] for i in self.large), tuple(buffers))

    def unpack(self, packed: PackedState) -> LADState:
        small = iter(Stacked(packed.small, self.small).unpack())
        large = iter(packed.large)
        n = self.treedef.num_leaves
        leaves = [next(large) if i in self.large else next(small) for i in range(n)]
        return jax.tree_util.tree_unflatten(self.treedef, leaves)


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


def _flat(out: PolicyOutput, dtype) -> Float[Array, " n"]:
    return jnp.concatenate([jnp.ravel(a).astype(dtype) for a in out])


def _learn(config: LADConfig, layout: _Layout, packed: PackedState, x):
    state = layout.unpack(packed)
    new, out = step(config, state, *_inputs(config, x))
    return layout.update(packed, state, new), _flat(out, x.dtype)


def _assist(config: LADConfig, layout: _Layout, small, large, x):
    """An unlabelled step: only small leaves change (the window and two counters), so the
    large ones go in and are not returned."""
    packed = PackedState(large, small)
    state = layout.unpack(packed)
    new, out = step(config, state, *_inputs(config, x))
    packed = layout.update(packed, state, new)
    if any(a is not b for a, b in zip(packed.large, large, strict=True)):
        raise RuntimeError("internal: an assisting step changed a large state leaf")
    return packed.small, _flat(out, x.dtype)


class LiveOutput:
    """A step's :class:`~ladjax.policy.PolicyOutput` as one host vector, read field by field.

    ``out.command``, ``out.assist``, ... give what the ``PolicyOutput`` field holds, as numpy
    values of its dtype (a scalar or a ``(2,)`` array); :meth:`policy_output` gives the whole
    ``PolicyOutput``. A live loop gets one of these a step right after the XLA program, whose
    working set has pushed the interpreter's out of the caches (every Python operation then
    costs several times its warm figure), so making one does nothing but keep the vector.
    """

    __slots__ = ("_fields", "vector")

    def __init__(self, vector: np.ndarray, fields: dict[str, tuple[int | slice, Any]]):
        self.vector = vector
        self._fields = fields

    def __getattr__(self, name: str):
        try:
            index, convert = self._fields[name]
        except KeyError:
            raise AttributeError(name) from None
        value = self.vector[index]
        return value if convert is None else convert(value)

    def policy_output(self) -> PolicyOutput:
        return PolicyOutput(*(getattr(self, f) for f in PolicyOutput._fields))

    def __repr__(self) -> str:
        return repr(self.policy_output()).replace("PolicyOutput", "LiveOutput", 1)


def _fields(shapes: PolicyOutput, dtype) -> dict[str, tuple[int | slice, Any]]:
    """Where each field of ``_flat``'s vector lies, and how to convert it."""
    fields, at = {}, 0
    for name, s in zip(PolicyOutput._fields, shapes, strict=True):
        if len(s.shape) > 1:
            raise NotImplementedError("PolicyOutput leaves are scalars or vectors")
        n = math.prod(s.shape)
        t = np.dtype(s.dtype)
        convert = None
        if t != dtype:
            convert = (lambda a, t=t: a.astype(t)) if s.shape else t.type
        fields[name] = (slice(at, at + n) if s.shape else at, convert)
        at += n
    return fields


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
    layout = _Layout.of(template)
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
            fields.append(_fields(shapes, dtype))
        return packed, LiveOutput(np.asarray(v), fields[0])

    live_step._cache_size = lambda: learn._cache_size() + assist._cache_size()
    return LiveModel(config, model, dtype, pack, unpack, live_step)
