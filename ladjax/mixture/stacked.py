"""The mixture's experts, stored as one buffer per dtype (a "packed" structure of arrays).

A mixture holds ``K_max`` expert states, each a pytree of a few dozen small arrays
(``SOGPState``/``OIESGPState``). Stacked leaf by leaf, every update would gather and scatter
each leaf separately, and every jitted call would pass and return each one: on a CPU both
cost about a microsecond an array, and on a GPU every leaf is its own gather and scatter
kernel. :class:`Stacked` keeps the same data as one ``(..., K, P_dtype)`` buffer per dtype
(the leaves of an expert flattened and laid end to end) and a static layout, so one expert is
read or written with one slice per dtype.

It reads like the stacked pytree it replaces: attribute access goes to the unpacked view,
so ``state.experts.gp.basis`` is the ``(K, M, tau, d)`` stack of bases as before (a
static slice and reshape of a buffer: free inside ``jit``). Its pytree leaves are the
buffers, so ``vmap``, ``scan``, sharding and donation see a handful of arrays.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array


class _Leaf(NamedTuple):
    buffer: int  # which buffer (one per dtype)
    offset: int
    size: int
    shape: tuple[int, ...]


class _Layout(NamedTuple):
    """Static description of one expert's leaves inside the buffers (hashable)."""

    treedef: Any
    dtypes: tuple[str, ...]  # one per buffer
    leaves: tuple[_Leaf, ...]
    widths: tuple[int, ...]  # each buffer's row length (padding included)


ALIGN_BYTES = 128
"""Every leaf starts, and every row ends, on a multiple of this many bytes of its buffer."""


def _aligned(n: int, dtype: str) -> int:
    step = max(1, ALIGN_BYTES // np.dtype(dtype).itemsize)
    return -(-n // step) * step


def _layout(leaves, treedef, lead: int) -> _Layout:
    dtypes: list[str] = []
    offsets: list[int] = []
    out = []
    for a in leaves:
        name = np.dtype(a.dtype).name
        if name not in dtypes:
            dtypes.append(name)
            offsets.append(0)
        b = dtypes.index(name)
        shape = tuple(int(n) for n in a.shape[lead:])
        size = math.prod(shape)
        out.append(_Leaf(b, offsets[b], size, shape))
        offsets[b] = _aligned(offsets[b] + size, name)
    return _Layout(treedef, tuple(dtypes), tuple(out), tuple(offsets))


@jax.tree_util.register_pytree_with_keys_class
class Stacked:
    """Expert states stacked on leading axes, stored as one buffer per dtype.

    Attributes:
        buffers: ``(..., P_dtype)`` arrays, one per dtype, in the layout's order; the leading
            axes (``(K,)`` in a mixture, ``(C, K)`` in a sweep) are the stacking axes.
        layout: the static layout (the expert's treedef and where each leaf lies).

    Build one with :meth:`pack`; :attr:`tree` is the unpacked view.
    """

    __slots__ = ("_tree", "buffers", "layout")

    def __init__(self, buffers: tuple[Array, ...], layout: _Layout):
        # No work here: JAX rebuilds the object from arbitrary placeholders when it
        # flattens and unflattens (vmap axes, shardings, abstract values).
        self.buffers = tuple(buffers)
        self.layout = layout
        self._tree = None

    @classmethod
    def pack(cls, tree, lead: int = 1) -> Stacked:
        """Pack a pytree of arrays that share ``lead`` leading (stacking) axes."""
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        if not leaves:
            raise ValueError("experts: expected a pytree of arrays, got no leaves")
        leaves = [jnp.asarray(a) for a in leaves]
        batch = leaves[0].shape[:lead]
        for a in leaves:
            if a.shape[:lead] != batch:
                raise ValueError(
                    f"experts: every leaf must share the leading shape {batch}, got {a.shape}"
                )
        layout = _layout(leaves, treedef, lead)
        return cls(_concat(layout, leaves, batch), layout)

    def unpack(self, buffers=None):
        """The expert pytree read from ``buffers`` (default: this object's own), whose
        leading axes may differ from the stored ones (a row ``buffers[k]`` is one expert)."""
        buffers = self.buffers if buffers is None else buffers
        leaves = [
            buffers[f.buffer][..., f.offset : f.offset + f.size].reshape(
                *buffers[f.buffer].shape[:-1], *f.shape
            )
            for f in self.layout.leaves
        ]
        return jax.tree_util.tree_unflatten(self.layout.treedef, leaves)

    @property
    def tree(self):
        """The unpacked view: the expert pytree with the stacking axes leading each leaf."""
        if self._tree is None:
            self._tree = self.unpack()
        return self._tree

    def take(self, k):
        """Expert ``k`` (an int index into the first stacking axis) as an expert pytree."""
        return self.unpack(tuple(b[k] for b in self.buffers))

    def put(self, k, expert, where=True) -> Stacked:
        """This stack with expert ``k`` replaced by ``expert`` where ``where`` (traced bool).

        One dynamic-update-slice per buffer; inside ``jit`` it updates in place."""
        leaves, treedef = jax.tree_util.tree_flatten(expert)
        if treedef != self.layout.treedef:
            raise ValueError(f"expert: expected the structure {self.layout.treedef}, got {treedef}")
        rows = _concat(self.layout, [jnp.asarray(a) for a in leaves], ())
        # A buffer's write waits for the new rows of every smaller buffer. Those rows are
        # computed from reads of the larger ones (an int32 count from a float32 test) that
        # XLA fuses into them; a read not ordered before an in-place write makes XLA copy
        # the whole buffer first. A small buffer may still be copied; the large ones are
        # not. ``0 * x != 1`` is true for every x (NaN included) and XLA does not fold it.
        ready = [jnp.sum(r.astype(jnp.float32)) * 0.0 != 1.0 for r in rows]
        sizes = [r.shape[-1] for r in rows]
        buffers = []
        for i, (b, r) in enumerate(zip(self.buffers, rows, strict=True)):
            ok = jnp.asarray(where, bool)
            for j, d in enumerate(ready):
                if sizes[j] < sizes[i] or (sizes[j] == sizes[i] and j < i):
                    ok = ok & d
            buffers.append(b.at[k].set(jnp.where(ok, r, b[k])))
        return Stacked(tuple(buffers), self.layout)

    def __getattr__(self, name: str):
        # Private names and protocol probes (copy, pickle) are never the view's fields; this
        # also keeps an object made without ``__init__`` from recursing on ``_tree``.
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.tree, name)

    def __repr__(self) -> str:
        shapes = ", ".join(
            f"{d}{tuple(np.shape(b))}"
            for d, b in zip(self.layout.dtypes, self.buffers, strict=True)
        )
        return f"Stacked({shapes})"

    # -- pytree ----------------------------------------------------------------------------
    def tree_flatten_with_keys(self):
        keys = [jax.tree_util.GetAttrKey(d) for d in self.layout.dtypes]
        return list(zip(keys, self.buffers, strict=True)), self.layout

    def tree_flatten(self):
        return self.buffers, self.layout

    @classmethod
    def tree_unflatten(cls, layout, buffers):
        return cls(tuple(buffers), layout)


def _check_leaves(layout: _Layout, leaves, batch) -> None:
    for f, a in zip(layout.leaves, leaves, strict=True):
        if (
            tuple(a.shape[len(batch) :]) != f.shape
            or np.dtype(a.dtype).name != layout.dtypes[f.buffer]
        ):
            raise ValueError(
                f"expert leaf: expected {layout.dtypes[f.buffer]}{f.shape}, got "
                f"{np.dtype(a.dtype).name}{tuple(a.shape[len(batch) :])}"
            )


def _concat(layout: _Layout, leaves, batch) -> tuple[Array, ...]:
    _check_leaves(layout, leaves, batch)
    parts: list[list[Array]] = [[] for _ in layout.dtypes]
    ends = [0] * len(layout.dtypes)

    def pad(b, upto):
        if upto > ends[b]:
            parts[b].append(jnp.zeros((*batch, upto - ends[b]), layout.dtypes[b]))

    for f, a in zip(layout.leaves, leaves, strict=True):
        pad(f.buffer, f.offset)
        parts[f.buffer].append(a.reshape(*batch, f.size))
        ends[f.buffer] = f.offset + f.size
    for b, width in enumerate(layout.widths):
        pad(b, width)
    return tuple(p[0] if len(p) == 1 else jnp.concatenate(p, axis=-1) for p in parts)


def unstacked(tree):
    """``tree`` with every :class:`Stacked` replaced by its unpacked view (for saving or
    inspecting a whole model state leaf by leaf)."""
    return jax.tree_util.tree_map(
        lambda x: x.tree if isinstance(x, Stacked) else x,
        tree,
        is_leaf=lambda x: isinstance(x, Stacked),
    )
