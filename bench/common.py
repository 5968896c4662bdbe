"""Shared helpers for the benchmarks: machine description, timing statistics, JSON output."""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from importlib import metadata

# A benchmark measures the checkout it lives in, not whichever ladjax happens to be installed.
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if os.path.isdir(os.path.join(_ROOT, "ladjax")) and sys.path[:1] != [_ROOT]:
    sys.path.insert(0, _ROOT)


def _source() -> dict:
    """Where the measured ladjax comes from: its path and, in a git checkout, the commit."""
    import ladjax

    info = {"path": os.path.dirname(os.path.abspath(ladjax.__file__))}
    try:
        top = subprocess.run(
            ["git", "-C", _ROOT, "rev-parse", "--show-toplevel"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if top.returncode != 0 or os.path.realpath(top.stdout.strip()) != os.path.realpath(_ROOT):
            return info  # not a checkout of its own (a copy inside another repository)
        commit = subprocess.run(
            ["git", "-C", _ROOT, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10
        )
        dirty = subprocess.run(
            ["git", "-C", _ROOT, "status", "--porcelain", "--untracked-files=no", "ladjax"],
            capture_output=True,
            text=True,
            timeout=10,
        )
        if commit.returncode == 0:
            info["commit"] = commit.stdout.strip()
            info["dirty"] = bool(dirty.stdout.strip())
    except (OSError, subprocess.SubprocessError):
        pass
    return info


def nvidia_smi(query: str, fmt: str, timeout: float) -> subprocess.CompletedProcess:
    """``nvidia-smi --query-gpu=<query> --format=<fmt>``, its output captured as text.

    Raises ``OSError`` where there is no ``nvidia-smi`` and ``subprocess.TimeoutExpired``
    after ``timeout`` [s]; the caller decides what a missing GPU means.
    """
    return subprocess.run(
        ["nvidia-smi", f"--query-gpu={query}", f"--format={fmt}"],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def machine_info() -> dict:
    """CPU model, core count, OS, Python and package versions, JAX devices, ``XLA_FLAGS``."""
    import jax

    from ladjax._platform import cpu_model

    cpu = cpu_model()
    gpu = None
    try:
        out = nvidia_smi("name,memory.total,driver_version", "csv,noheader", timeout=10)
        if out.returncode == 0:
            gpu = out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    versions = {}
    for pkg in ("ladjax", "jax", "jaxlib", "numpy", "equinox", "optax", "mujoco", "mujoco-mjx"):
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "gpu": gpu,
        "versions": versions,
        "ladjax_source": _source(),
        "x64": bool(jax.config.jax_enable_x64),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def summarize(samples: list[float]) -> dict:
    """Median and spread (min, max, interquartile range) of repeated measurements."""
    s = sorted(samples)
    q = statistics.quantiles(s, n=4) if len(s) >= 2 else [s[0], s[0], s[0]]
    return {
        "median": statistics.median(s),
        "min": s[0],
        "max": s[-1],
        "iqr": q[2] - q[0],
        "repeats": len(s),
    }


def time_repeats(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall-clock seconds of ``fn()`` (which must block until its result is ready)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def write_json(path: str, payload: dict) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(payload, f, indent=2, sort_keys=True)
        f.write("\n")
    print(f"wrote {path}")
