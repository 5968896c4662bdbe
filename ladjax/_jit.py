"""The learners' functions, compiled when called eagerly, behind their boundary checks.

Called unjitted, a learner's update would trace and compile its loops and branches anew on
every call: about a second a call, with memory that grows with every call (each call's
branches are new functions to JAX's caches). So the functions a learner hands out run a
``jax.jit`` of themselves when called outside any trace (once per input shape, with ladjax's
compile options). Inside a caller's own ``jit``, ``vmap``, ``scan`` or ``grad`` they are the
plain function, so the caller's program is the same as without this wrapper.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable

import jax

from ladjax._compat import compiler_options, under_trace


def jit_checked(
    fn: Callable,
    check: Callable | None = None,
    *,
    doc: Callable | None = None,
    static_argnums: tuple[int, ...] = (),
):
    """``fn``, compiled where it is called eagerly, with ``check`` run first.

    ``check(*args, **kwargs) -> (args, kwargs)`` runs the boundary checks before ``jax.jit``
    sees the arguments, so that their errors name the field, shape and units (``jax.jit``
    would otherwise reject a non-array first, with a message about abstract values), and hands
    back the checked arguments as arrays. Under a caller's trace ``check`` is skipped: ``fn``
    runs the same checks on the tracers, and the caller's program stays as it was.

    Args:
        fn: a pure function of arrays and pytrees (config already bound, or static leading
            arguments named by ``static_argnums``).
        check: the boundary checks; ``None``: none.
        doc: the function whose name and docstring the result carries (default ``fn``).
        static_argnums: ``fn``'s hashable static arguments, as for ``jax.jit``.

    Returns:
        the wrapped function; its ``jitted`` attribute is the ``jax.jit`` object it runs
        eagerly.
    """
    jitted = jax.jit(fn, static_argnums=static_argnums, compiler_options=compiler_options())

    def call(*args, **kwargs):
        if under_trace((args, kwargs)):
            return fn(*args, **kwargs)  # fn checks its own arguments; the caller's program
        if check is not None:
            args, kwargs = check(*args, **kwargs)
        return jitted(*args, **kwargs)

    functools.update_wrapper(call, doc if doc is not None else fn)
    try:  # the call's own arguments (fn with its config bound), not those of ``doc``
        call.__signature__ = inspect.signature(fn)
    except (TypeError, ValueError):  # pragma: no cover - a callable without a signature
        pass
    call.jitted = jitted
    return call
