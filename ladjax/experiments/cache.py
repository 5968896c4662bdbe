"""JAX's persistent compilation cache for the experiment commands.

``ladjax reproduce`` and ``ladjax study`` compile a few large programs (the batched protocol,
the closed-loop rollouts); a later run with the same shapes loads them from disk instead.
The cache lives in ``$LADJAX_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/ladjax/jax``, else
``~/.cache/ladjax/jax``. A ``JAX_COMPILATION_CACHE_DIR`` already set wins; set
``LADJAX_COMPILATION_CACHE=0`` to turn it off. Entries are keyed by the program, the
compiler options and the JAX version, so a kept folder is safe to reuse and to delete.

On a GPU, XLA's autotuning of its kernels made the first compile of these programs take
minutes; :func:`fast_gpu_compiles` turns it off (``--xla_gpu_autotune_level=0``) unless
``XLA_FLAGS`` already sets it. The programs are dominated by small per-step kernels whose
choice of algorithm barely matters.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The folder the experiment commands keep compiled programs in (see the module)."""
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return Path(os.environ["JAX_COMPILATION_CACHE_DIR"])
    if os.environ.get("LADJAX_CACHE_DIR"):
        return Path(os.environ["LADJAX_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ladjax" / "jax"


def enable_compilation_cache() -> Path | None:
    """Turn JAX's persistent compilation cache on in :func:`cache_dir` (programs that took
    at least a second to compile); returns the folder, or ``None`` when turned off."""
    if os.environ.get("LADJAX_COMPILATION_CACHE", "1").strip().lower() in ("0", "off", "no"):
        return None
    import jax

    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache
    jax.config.update("jax_compilation_cache_dir", str(path))
    if not os.environ.get("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"):
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


def fast_gpu_compiles() -> None:
    """Add ``--xla_gpu_autotune_level=0`` to ``XLA_FLAGS`` unless it names an autotune level
    (call before JAX starts its backends; no effect on a CPU)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_gpu_autotune_level" not in flags:
        os.environ["XLA_FLAGS"] = (flags + " --xla_gpu_autotune_level=0").strip()
