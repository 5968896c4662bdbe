"""Bitwise identity of a pytree (the recorded ``/learner/digest`` of a session)."""

from __future__ import annotations

import hashlib

import jax
import numpy as np


def state_digest(state) -> str:
    """SHA-256 over every leaf's dtype, shape and bytes (bitwise identity of a pytree)."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(state):
        a = np.asarray(leaf)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()
