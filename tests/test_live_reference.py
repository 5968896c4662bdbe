"""The C++ reference of ``bench/bench_live.py`` computes what ladjax computes.

The benchmark compares ladjax's per-sample time with a small Eigen implementation of the
textbook Csato–Opper recursions; that comparison means something only if both run the same
model. Built with ``g++ -O3`` here (skipped where g++ or Eigen is missing) and run on a
stream where every sample is a full update and, past capacity, a deletion; its last
predictive mean must equal ladjax's in float64.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ladjax import sogp

BENCH = Path(__file__).resolve().parent.parent / "bench"
TAU, D, CAP, N = 10, 19, 20, 120
LS = 4.0  # long enough that the kernel vectors are far from zero

pytestmark = pytest.mark.skipif(
    shutil.which("g++") is None or not os.path.isdir("/usr/include/eigen3"),
    reason="needs g++ and Eigen (libeigen3-dev)",
)


def test_cpp_reference_matches_ladjax_float64(tmp_path):
    sys.path.insert(0, str(BENCH))
    try:
        import bench_live
    finally:
        sys.path.remove(str(BENCH))
    exe = bench_live.build_reference(str(tmp_path))
    xs, ys = bench_live.stream(N, seed=3)
    path = tmp_path / "stream.f64"
    np.concatenate([xs.reshape(-1), ys]).astype("<f8").tofile(path)
    out = subprocess.run(
        [exe, str(path), str(N), str(CAP), str(TAU), str(D), "1", str(LS)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    size, mean_cpp = int(out[1]), float(out[2])

    gp = sogp.regressor(CAP, TAU, D)
    params = gp.params(lengthscale=LS, amplitude=0.05, noise=0.01, eps=1e-3, dtype=jnp.float64)

    def body(s, xy):
        s, info = gp.update(s, *xy)
        return s, info.mean[0]

    state, means = jax.lax.scan(body, gp.init(params), (jnp.asarray(xs), jnp.asarray(ys)))
    assert int(state.n_deleted) == N - CAP  # every sample a full update, then a deletion
    assert size == int(state.size) == CAP
    np.testing.assert_allclose(mean_cpp, float(means[-1]), rtol=1e-8, atol=1e-12)
