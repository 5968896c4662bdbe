"""A numpy-only boundary check for the device loops (no JAX: it runs at 1 kHz)."""

from __future__ import annotations

import numpy as np


def vector(name: str, value, size: int, units: str) -> np.ndarray:
    """``value`` as a float ``(size,)`` array, or an error that names the field.

    Raises:
        TypeError: not numeric.
        ValueError: not of shape ``(size,)``.
    """
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError) as err:
        raise TypeError(
            f"{name}: expected a numeric array of shape ({size},) {units}, "
            f"got {type(value).__name__}"
        ) from err
    if arr.shape != (size,):
        raise ValueError(f"{name}: expected shape ({size},) {units}, got {arr.shape}")
    return arr
