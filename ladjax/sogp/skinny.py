"""Products of a square matrix with a matrix of few columns (the ``(M, p)`` means and targets).

XLA's CPU backend runs a matrix product with an ``(M, p)`` operand through its general matrix
multiply, whose fixed cost is that of a square product, many times that of a matrix-vector
product at the sizes ladjax uses (``M = 51``, ``p = 2``). Written one column at a time the products
stay matrix-vector products (on a GPU they fuse alike).
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float


def matmul(a: Float[Array, "m n"], b: Float[Array, "n p"]) -> Float[Array, "m p"]:
    """``a @ b`` for a ``b`` with few columns (``p`` is static; one product per column)."""
    return jnp.stack([a @ b[:, j] for j in range(b.shape[1])], axis=1)


def tmatmul(a: Float[Array, "n m"], b: Float[Array, "n p"]) -> Float[Array, "m p"]:
    """``a.T @ b`` for a ``b`` with few columns (one vector-matrix product per column)."""
    return jnp.stack([b[:, j] @ a for j in range(b.shape[1])], axis=1)
