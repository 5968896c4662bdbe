"""Small shims over JAX APIs that moved between releases."""

from __future__ import annotations

import jax

try:  # public up to at least JAX 0.10; later releases may drop the alias
    Tracer = jax.core.Tracer
except AttributeError:  # pragma: no cover - depends on the installed JAX
    from jax._src.core import Tracer


def is_tracer(x) -> bool:
    """``x`` is an abstract value being traced (inside ``jit``/``vmap``/``grad``)."""
    return isinstance(x, Tracer)
