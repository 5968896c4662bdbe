"""Functions that compile themselves when called eagerly, and are inlined under a trace.

Called unjitted, a learner's update would trace and compile its loops and branches anew on
every call: about a second a call, with memory that grows with every call (each call's
branches are new functions to JAX's caches). So the functions a learner hands out, and
ladjax's own entry points, are :class:`LazyJit` objects: called outside any trace they run
a ``jax.jit`` of themselves (built on the first call, so importing ladjax starts no JAX
backend; once per input shape; with ladjax's compile options). Inside a caller's own
``jit``, ``vmap``, ``scan`` or ``grad`` they are the plain function, so the caller's program
is the same as without them. They pickle as what they wrap.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import threading
from collections.abc import Callable

import jax
import numpy as np

from ladjax._compat import compiler_options, under_trace


class LazyJit:
    """``fn`` under ``jax.jit`` where called eagerly, ``fn`` itself under a trace.

    Args:
        fn: a pure function of arrays and pytrees (a config bound with ``functools.partial``).
        check: optional ``check(*args, **kwargs) -> (args, kwargs)``, run before an eager call
            reaches ``jax.jit``. It looks at shapes and dtypes on the host and raises the
            boundary errors that name the field, shape and units (``jax.jit`` would otherwise
            reject a non-array first, with a message about abstract values), and it may give
            scalars a fixed dtype so that ``1``, ``np.int32(1)`` and ``jnp.asarray(1)`` share
            one program. Under a trace it is skipped: ``fn`` checks its own arguments.
        doc: the function whose name and docstring this carries (default ``fn``).
        **jit_kwargs: passed to ``jax.jit`` (``static_argnames=...``).
    """

    def __init__(self, fn: Callable, check: Callable | None = None, doc=None, **jit_kwargs):
        self._fn, self._check, self._doc, self._jit_kwargs = fn, check, doc, jit_kwargs
        self._jitted = None
        self._lock = threading.Lock()
        # Ahead-of-time compiled programs by argument signature (pytree structure, and each
        # leaf's shape, dtype and weak type). Static arguments would be part of the call, so
        # a function with them goes through ``jax.jit`` itself.
        self._aot = not any(k.startswith("static_") for k in jit_kwargs)
        self._programs: dict = {}
        functools.update_wrapper(
            self,
            doc if doc is not None else fn,
            assigned=("__module__", "__name__", "__qualname__", "__doc__"),
            updated=(),
        )
        try:  # the call's own arguments (fn with its config bound), not those of ``doc``
            self.__signature__ = inspect.signature(fn)
        except (TypeError, ValueError):  # pragma: no cover - a callable without a signature
            pass

    def jitted(self):
        """The ``jax.jit`` object an eager call's programs are compiled from (to lower it);
        ``LazyJit._cache_size()`` counts the programs compiled for eager calls."""
        if self._jitted is None:
            with self._lock:  # threads making the first call at once build one jit
                if self._jitted is None:
                    self._jitted = jax.jit(
                        self._fn, **self._jit_kwargs, compiler_options=compiler_options()
                    )
        return self._jitted

    def __call__(self, *args, **kwargs):
        if under_trace((args, kwargs)):
            return self._fn(*args, **kwargs)
        if not self._aot:
            if self._check is not None:
                args, kwargs = self._check(*args, **kwargs)
            return self.jitted()(*args, **kwargs)
        # Fast path: arguments whose signature has been checked and compiled before go
        # straight to that program (numpy arrays included: a compiled program takes them as
        # they are, without the device_put that would keep ``jax.jit`` from keying numpy and
        # JAX inputs alike), so the host-side cost of an eager call is a pytree flatten.
        program = self._programs.get(_signature((args, kwargs)))
        if program is None:
            if self._check is not None:
                args, kwargs = self._check(*args, **kwargs)
            key = _signature((args, kwargs))
            program = self._programs.get(key)
            if program is None:
                jitted = self.jitted()  # takes self._lock itself (not re-entrant)
                with self._lock:  # threads making the first call at once compile once
                    program = self._programs.get(key)
                    if program is None:
                        program = jitted.lower(*args, **kwargs).compile()
                        self._programs[key] = program
        return program(*args, **kwargs)

    def _cache_size(self) -> int:
        """Programs compiled for eager calls (one per argument signature)."""
        return len(self._programs) + (self._jitted._cache_size() if self._jitted else 0)

    def __reduce__(self):
        # a module's own entry point (``@lazy_jit``) pickles by name, like a function
        module, name = getattr(self, "__module__", None), getattr(self, "__qualname__", "")
        if module and "<" not in name and _lookup(module, name) is self:
            return (_lookup, (module, name))
        return (_rebuild, (self._fn, self._check, self._doc, self._jit_kwargs))

    def __repr__(self) -> str:
        return f"<ladjax LazyJit of {getattr(self, '__name__', self._fn)!r}>"


def _signature(tree):
    """A hashable key of ``tree``'s structure and its leaves' shapes, dtypes and weak types;
    ``None`` when a leaf is not an array (a Python scalar or list: checked and converted)."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    try:
        return treedef, tuple((a.shape, a.dtype, getattr(a, "weak_type", False)) for a in leaves)
    except AttributeError:
        return None


def fixed_scalar(value, dtype, name: str = "value"):
    """``value`` (``None``, a Python or numpy scalar, a JAX scalar) as a ``dtype`` scalar that
    is not weakly typed, for checks: one compiled program whatever the caller passes.

    Raises:
        ValueError: an integer that ``dtype`` cannot hold (naming the argument).
    """
    if value is None:
        return None
    if isinstance(value, jax.Array):
        if value.dtype == dtype and not value.weak_type:
            return value
        # on the device (no host round trip); the convert compiles once per dtype
        return jax.lax.convert_element_type(value, dtype)
    arr = np.asarray(value)
    if np.issubdtype(dtype, np.integer) and arr.dtype.kind in "iu":
        info = np.iinfo(dtype)
        if not info.min <= int(arr) <= info.max:
            raise ValueError(f"{name}: {int(arr)} does not fit {np.dtype(dtype).name}")
    # put on the device like the other arguments: jit keys a host value and a device one apart
    return jax.device_put(arr.astype(dtype))


def _lookup(module: str, qualname: str):
    try:
        obj = importlib.import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        return None
    return obj


def _rebuild(fn, check, doc, jit_kwargs) -> LazyJit:
    return LazyJit(fn, check, doc, **jit_kwargs)


def lazy_jit(fun=None, **jit_kwargs):
    """A decorator: ``LazyJit(fun, **jit_kwargs)`` (``@lazy_jit`` or
    ``@lazy_jit(static_argnames=...)``)."""
    if fun is None:
        return functools.partial(lazy_jit, **jit_kwargs)
    return LazyJit(fun, **jit_kwargs)
