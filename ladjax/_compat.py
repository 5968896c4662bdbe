"""Small shims over JAX APIs that moved between releases, and the XLA options ladjax compiles
its entry points with."""

from __future__ import annotations

import functools
import os

import jax

try:  # public up to at least JAX 0.10; later releases may drop the alias
    Tracer = jax.core.Tracer
except AttributeError:  # pragma: no cover - depends on the installed JAX
    from jax._src.core import Tracer


def is_tracer(x) -> bool:
    """``x`` is an abstract value being traced (inside ``jit``/``vmap``/``grad``)."""
    return isinstance(x, Tracer)


try:  # private, but the only way to see a trace that no argument shows (closed-over values)
    from jax._src.core import trace_state_clean as _trace_state_clean
except ImportError:  # pragma: no cover - depends on the installed JAX
    _trace_state_clean = None


def under_trace(args) -> bool:
    """Whether a caller's ``jit``/``vmap``/``scan``/``grad`` is being traced (``args``: the
    call's arguments, looked at only where JAX does not say)."""
    if _trace_state_clean is not None:
        return not _trace_state_clean()
    return any(is_tracer(a) for a in jax.tree_util.tree_leaves(args))  # pragma: no cover


_FAST_CPU = {"xla_cpu_experimental_ynn_fusion_type": ""}


@functools.cache
def compiler_options() -> dict[str, str]:
    """XLA compile options for ladjax's jitted entry points (``lad``, ``replay``, ``sweep``).

    XLA's CPU backend hands some reductions to YNNPACK ("ynn fusions"). For the kernel rows
    of the mixtures (a sum over ``d = 19`` inputs for every BV of every expert) those run
    slower than XLA's own loops, so ladjax turns them off (the docs' *Performance* page
    has the figures). The options are
    probed once (lazily, so importing ladjax does not start a JAX backend) and dropped where
    the installed jaxlib does not know them; set ``LADJAX_XLA_DEFAULTS=1`` to keep XLA's
    defaults. Pass them to your own ``jax.jit(..., compiler_options=compiler_options())``.
    """
    if os.environ.get("LADJAX_XLA_DEFAULTS", "") not in ("", "0"):
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=_FAST_CPU).lower(1.0).compile()
    except Exception:  # pragma: no cover - depends on the installed jaxlib
        return {}
    return dict(_FAST_CPU)
