"""A learner's state as a few device buffers, and its outputs as one host vector.

A jitted call pays a fixed host-side cost for every array it takes and returns (a few
microseconds each on a CPU), so a state of two dozen small arrays costs more to pass than a
small model costs to update. :class:`PackedLayout` lays a state's small leaves end to end in
one 1-D buffer per dtype and keeps its large leaves as they are; a donated step then takes
and returns a handful of arrays and writes only the slices that changed.
:class:`HostVector` reads a step's outputs, flattened into one vector, field by field on the
host. ``ladjax.sogp.live`` and ``ladjax.policy.live`` are built on them.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

SMALL_BYTES = 16 * 1024
"""A state leaf smaller than this is packed; larger ones (bases, the experts' float
buffers) stay separate arrays, updated in place by a donated step."""


class PackedState(NamedTuple):
    """A state with its small leaves in one buffer per dtype.

    Attributes:
        large: the state's large leaves (``>= SMALL_BYTES``), as they are.
        small: every other leaf, raveled and laid end to end in one 1-D buffer per dtype.

    The layout is the live adapter's, not stored here, so this is a plain tuple of arrays
    (cheap for a jitted call to take). The adapter's ``unpack`` gives the state back, bit
    for bit.
    """

    large: tuple[Array, ...]
    small: tuple[Array, ...]

    def __repr__(self) -> str:
        def shapes(arrays):
            return ", ".join(f"{np.dtype(a.dtype).name}{tuple(a.shape)}" for a in arrays)

        return f"PackedState(large=[{shapes(self.large)}], small=[{shapes(self.small)}])"


class _Slot(NamedTuple):
    buffer: int  # which small buffer (one per dtype)
    offset: int
    size: int
    shape: tuple[int, ...]


class PackedLayout(NamedTuple):
    """Where each leaf of a state goes in a :class:`PackedState` (static, hashable)."""

    treedef: Any
    large: tuple[int, ...]  # leaf indices kept as they are
    small: tuple[int, ...]  # leaf indices packed, in the order of ``slots``
    slots: tuple[_Slot, ...]
    dtypes: tuple[str, ...]  # one per small buffer
    sizes: tuple[int, ...]  # each small buffer's length

    @classmethod
    def of(cls, state, small_bytes: int = SMALL_BYTES) -> PackedLayout:
        """The layout of ``state`` (arrays or ``jax.ShapeDtypeStruct``s: nothing is read)."""
        leaves, treedef = jax.tree_util.tree_flatten(state)
        large, small, slots = [], [], []
        dtypes: list[str] = []
        sizes: list[int] = []
        for i, a in enumerate(leaves):
            size = math.prod(a.shape)
            if size * np.dtype(a.dtype).itemsize >= small_bytes:
                large.append(i)
                continue
            name = np.dtype(a.dtype).name
            if name not in dtypes:
                dtypes.append(name)
                sizes.append(0)
            b = dtypes.index(name)
            small.append(i)
            slots.append(_Slot(b, sizes[b], size, tuple(int(n) for n in a.shape)))
            sizes[b] += size
        return cls(treedef, tuple(large), tuple(small), tuple(slots), tuple(dtypes), tuple(sizes))

    def matches(self, state) -> bool:
        """Whether ``state`` has this layout's structure, shapes and dtypes."""
        return PackedLayout.of(state) == self

    def pack(self, state) -> PackedState:
        leaves = jax.tree_util.tree_leaves(state)
        parts: list[list] = [[] for _ in self.dtypes]
        for i, slot in zip(self.small, self.slots, strict=True):
            parts[slot.buffer].append(jnp.ravel(leaves[i]))
        small = tuple(
            jnp.concatenate(p) if p else jnp.zeros((0,), d)
            for p, d in zip(parts, self.dtypes, strict=True)
        )
        return PackedState(tuple(leaves[i] for i in self.large), small)

    def unpack(self, packed: PackedState):
        leaves: list = [None] * self.treedef.num_leaves
        for i, a in zip(self.large, packed.large, strict=True):
            leaves[i] = a
        for i, s in zip(self.small, self.slots, strict=True):
            leaves[i] = packed.small[s.buffer][s.offset : s.offset + s.size].reshape(s.shape)
        return jax.tree_util.tree_unflatten(self.treedef, leaves)

    def update(self, packed: PackedState, old, new) -> PackedState:
        """``packed`` (which holds ``old``) made to hold ``new``: only the small leaves that
        are not ``old``'s own arrays are written, each into its slice (in place when the
        buffers are donated), so a step that leaves a leaf alone costs nothing for it."""
        old_leaves = jax.tree_util.tree_leaves(old)
        new_leaves = jax.tree_util.tree_leaves(new)
        buffers = list(packed.small)
        for i, s in zip(self.small, self.slots, strict=True):
            if new_leaves[i] is not old_leaves[i]:
                part = jnp.ravel(new_leaves[i]).astype(buffers[s.buffer].dtype)
                buffers[s.buffer] = buffers[s.buffer].at[s.offset : s.offset + s.size].set(part)
        return PackedState(tuple(new_leaves[i] for i in self.large), tuple(buffers))


def flat(out, dtype) -> Float[Array, " n"]:
    """Every leaf of ``out`` (scalars and vectors) raveled, cast to ``dtype`` and joined."""
    return jnp.concatenate([jnp.ravel(a).astype(dtype) for a in jax.tree_util.tree_leaves(out)])


def vector_fields(shapes, dtype) -> dict[str, tuple[int | slice, Any]]:
    """Where each field of a NamedTuple of scalars and vectors lies in :func:`flat`'s
    vector of ``dtype``, and how to convert it back (``None``: no conversion)."""
    fields, at = {}, 0
    for name, s in zip(type(shapes)._fields, shapes, strict=True):
        if len(s.shape) > 1:
            raise NotImplementedError(f"{name}: only scalar and vector fields, got {s.shape}")
        n = math.prod(s.shape)
        t = np.dtype(s.dtype)
        convert = None
        if t != dtype:
            convert = (lambda a, t=t: a.astype(t)) if s.shape else t.type
        fields[name] = (slice(at, at + n) if s.shape else at, convert)
        at += n
    return fields


class HostVector:
    """A step's outputs (a NamedTuple of scalars and vectors) as one host vector, read field
    by field: ``v.<field>`` is a numpy value of the field's dtype, :meth:`value` the whole
    NamedTuple. A live loop gets one of these a step right after the XLA program, whose
    working set has pushed the interpreter's out of the caches, so making one does nothing
    but keep the vector."""

    __slots__ = ("_fields", "_kind", "vector")

    def __init__(self, vector: np.ndarray, fields: dict, kind: type):
        self.vector = vector
        self._fields = fields
        self._kind = kind

    def __getattr__(self, name: str):
        try:
            index, convert = self._fields[name]
        except KeyError:
            raise AttributeError(name) from None
        value = self.vector[index]
        return value if convert is None else convert(value)

    def value(self):
        """The outputs as their NamedTuple (numpy leaves)."""
        return self._kind(*(getattr(self, f) for f in self._kind._fields))

    def __repr__(self) -> str:
        r = repr(self.value())
        return type(self).__name__ + r[r.index("(") :]
