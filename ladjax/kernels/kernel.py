"""Kernels as small objects: what the learners need of a kernel.

A learner (``ladjax.sogp``, OIESGP, the mixture) takes a kernel as part of its static
configuration, so a kernel object must be hashable and compare by value (a frozen dataclass
does both). It holds no hyper-parameters: those are a separate pytree of unconstrained
log-values that lives in the learner's traced state, so sweeps ``vmap`` over it and SNGD
adapts it.

To write a kernel, subclass :class:`Kernel` as a frozen dataclass and implement
``__call__(params, s1, s2)`` (broadcasting over leading axes) and ``init_params``. The
learners assume a *stationary* kernel with ``k(s, s) = amplitude(params)`` for every ``s``
(the default reads ``exp(params.log_amplitude)``; override :meth:`Kernel.amplitude` for
another parameterisation). An OIESGP classifier adapts the leaves named ``log_lengthscale``
and ``log_amplitude`` only; a regressor adapts every leaf. The strings ``"recursive_ard"``
and ``"ard"`` are shorthands for the two given kernels (:mod:`ladjax.kernels.named`).
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
from jaxtyping import Array, Float


@dataclass(frozen=True)
class Kernel:
    """A stationary kernel over windows ``(tau, d)`` with a parameter pytree.

    Subclasses implement :meth:`__call__` and :meth:`init_params`; the slot-last methods
    have generic defaults that a kernel may replace with a faster layout (the given ones do).
    """

    def __call__(
        self, params, s1: Float[Array, "... tau d"], s2: Float[Array, "... tau d"]
    ) -> Float[Array, ...]:
        """``k(s1, s2)``, broadcasting ``s1`` and ``s2`` against each other over leading
        axes (a pair, a row against the basis vectors or a whole Gram matrix)."""
        raise NotImplementedError(f"{type(self).__name__}: implement __call__(params, s1, s2)")

    def init_params(
        self,
        *,
        dim: int,
        tau: int,
        lengthscale=1.0,
        amplitude: float = 0.1,
        rho: float = 1.01,
        dtype=None,
    ):
        """Validated initial hyper-parameters (a pytree of log-values) from positive values:
        what ``ladjax.sogp.make_params`` calls. A kernel ignores the values it has no use
        for (``rho`` outside the recursive kernel)."""
        raise NotImplementedError(
            f"{type(self).__name__}: implement init_params, or give make_params kernel_params="
        )

    def amplitude(self, params) -> Float[Array, ""]:
        """``k(s, s)``, the prior variance (the same for every ``s``: stationary)."""
        return jnp.exp(params.log_amplitude)

    def check_params(self, params, *, dim: int, tau: int) -> None:
        """Raise a ``ValueError`` naming the field if ``params`` does not fit windows of
        ``tau`` steps of ``dim`` features (shapes only: safe on tracers)."""

    def slot_rows(
        self, params, basis: Float[Array, "... tau d m"], x: Float[Array, "tau d"]
    ) -> Float[Array, "... m"]:
        """``k(basis[..., j], x)`` for every slot ``j`` of a basis stored slot-last."""
        return self(params, jnp.moveaxis(basis, -1, -3), x)

    def slot_gram(self, params, basis: Float[Array, "... tau d m"]) -> Float[Array, "... m m"]:
        """The Gram matrix of the slots of a slot-last basis."""
        b = jnp.moveaxis(basis, -1, -3)
        return self(params, b[..., :, None, :, :], b[..., None, :, :, :])
