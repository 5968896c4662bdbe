"""Test configuration: float64 available everywhere (tests compare against exact algebra in
float64 and opt into float32 explicitly where users run), hypothesis profiles for CI."""

import os

import jax
import pytest
from hypothesis import HealthCheck, settings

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


@pytest.fixture
def rng():
    import numpy as np

    return np.random.default_rng(1234)
