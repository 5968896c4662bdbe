"""Test configuration: float64 available everywhere (tests compare against exact algebra in
float64 and opt into float32 explicitly where users run), hypothesis profiles for CI, and a
persistent compilation cache."""

import contextlib
import getpass
import os
import subprocess
import sys
import tempfile

import jax
import pytest
from hypothesis import HealthCheck, settings

# Many tests compile the same programs (the same small configs, in this process, in the other
# pytest-xdist worker and in the subprocesses that check fresh processes): JAX's persistent
# cache compiles each once. It is keyed by the program, the compiler options and the JAX
# version, so a kept directory is safe (a full run adds about 20 MB; delete it at will); set
# JAX_COMPILATION_CACHE_DIR to move it. Exported so that subprocesses share it.
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    os.path.join(tempfile.gettempdir(), f"ladjax-tests-jax-cache-{getpass.getuser()}"),
)
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.3")
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)
jax.config.update("jax_enable_x64", True)

settings.register_profile(
    "ci",
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    derandomize=True,
)
settings.register_profile(
    "dev",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def compile_count(jitted) -> int:
    """Number of distinct compilations cached by a ``jax.jit`` function."""
    return jitted._cache_size()


@contextlib.contextmanager
def backend_compiles():
    """Collect the names of the XLA backend compiles made inside the block (a list)."""
    events: list[str] = []

    def listener(event, duration, **_):
        if "backend_compile" in event:
            events.append(event)

    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield events
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)


def count_primitive(closed_jaxpr, name: str, where=None) -> int:
    """How many equations of primitive ``name`` a (closed) jaxpr holds, sub-jaxprs included
    (only those for which ``where(eqn)`` holds, if given)."""

    def subs(value):
        if hasattr(value, "eqns"):
            yield value
        elif hasattr(value, "jaxpr") and hasattr(value.jaxpr, "eqns"):
            yield value.jaxpr
        elif isinstance(value, tuple | list):
            for v in value:
                yield from subs(v)

    def count(jx):
        n = 0
        for e in jx.eqns:
            n += e.primitive.name == name and (where is None or where(e))
            for v in e.params.values():
                for sub in subs(v):
                    n += count(sub)
        return n

    return count(closed_jaxpr.jaxpr if hasattr(closed_jaxpr, "jaxpr") else closed_jaxpr)


def count_branches(closed_jaxpr) -> int:
    """Real branches in a jaxpr: ``cond`` equations plus the one-trip ``while`` loops of
    ``ladjax._branch`` whose predicate is unbatched. ``vmap`` of a loop with a batched
    predicate reduces it over the batch (``reduce_or``) in the loop's ``cond_jaxpr``."""

    def unbatched(eqn):
        return count_primitive(eqn.params["cond_jaxpr"], "reduce_or") == 0

    return count_primitive(closed_jaxpr, "cond") + count_primitive(closed_jaxpr, "while", unbatched)


def run_script(script, args, cwd) -> subprocess.CompletedProcess:
    """Run ``python script *args`` in ``cwd`` (matplotlib headless, 15 min at most) and
    assert that it exits 0, showing the tail of its output otherwise."""
    r = subprocess.run(
        [sys.executable, str(script), *args],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "MPLBACKEND": "Agg"},
        cwd=cwd,
    )
    assert r.returncode == 0, f"{script} failed:\n{r.stdout[-2000:]}\n{r.stderr[-4000:]}"
    return r


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(1234)
