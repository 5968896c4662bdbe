"""Kernels as small objects: what the learners need of a kernel, and the two given ones.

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
and ``"ard"`` are shorthands for :data:`RECURSIVE_ARD` and :data:`ARD_KERNEL`.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
from jaxtyping import Array, Float

from ladjax.kernels.params import ARDParams, RecursiveARDParams, ard_params, recursive_ard_params
from ladjax.kernels.recursive_ard import (
    amplitude,
    ard,
    ard_slot_gram,
    ard_slot_rows,
    recursive_ard,
    recursive_ard_slot_gram,
    recursive_ard_slot_rows,
)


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


def _check_lengthscale(params, dim: int, tau: int, per_lag: bool) -> None:
    ls = jnp.shape(params.log_lengthscale)
    if ls != (dim,) and not (per_lag and ls == (tau, dim)):
        raise ValueError(
            f"params.kernel.log_lengthscale: expected shape ({dim},) "
            f"(one per input dimension), got {tuple(ls)}"
        )


@dataclass(frozen=True)
class RecursiveARD(Kernel):
    """The recursive ARD kernel over windows (paper eq. 2); parameters
    :class:`RecursiveARDParams` (see :func:`ladjax.kernels.recursive_ard`)."""

    def __call__(self, params: RecursiveARDParams, s1, s2):
        return recursive_ard(params, s1, s2)

    def init_params(self, *, dim, tau, lengthscale=1.0, amplitude=0.1, rho=1.01, dtype=None):
        return recursive_ard_params(lengthscale, amplitude, rho, dim=dim, dtype=dtype)

    def amplitude(self, params):
        return amplitude(params)

    def check_params(self, params, *, dim, tau):
        _check_lengthscale(params, dim, tau, per_lag=False)

    def slot_rows(self, params, basis, x):
        return recursive_ard_slot_rows(params, basis, x)

    def slot_gram(self, params, basis):
        return recursive_ard_slot_gram(params, basis)


@dataclass(frozen=True)
class ARD(Kernel):
    """The plain ARD squared exponential over the flattened window; parameters
    :class:`ARDParams`, length-scales ``(d,)`` or ``(tau, d)`` (see
    :func:`ladjax.kernels.ard`)."""

    def __call__(self, params: ARDParams, s1, s2):
        return ard(params, s1, s2)

    def init_params(self, *, dim, tau, lengthscale=1.0, amplitude=0.1, rho=1.01, dtype=None):
        del rho  # no temporal scale
        return ard_params(lengthscale, amplitude, dim=dim, dtype=dtype)

    def amplitude(self, params):
        return amplitude(params)

    def check_params(self, params, *, dim, tau):
        _check_lengthscale(params, dim, tau, per_lag=True)

    def slot_rows(self, params, basis, x):
        return ard_slot_rows(params, basis, x)

    def slot_gram(self, params, basis):
        return ard_slot_gram(params, basis)


RECURSIVE_ARD = RecursiveARD()
"""The recursive ARD kernel; ``"recursive_ard"`` is its shorthand."""
ARD_KERNEL = ARD()
"""The plain ARD kernel; ``"ard"`` is its shorthand."""

NAMED: dict[str, Kernel] = {"recursive_ard": RECURSIVE_ARD, "ard": ARD_KERNEL}
"""The kernels a string names."""


def as_kernel(kernel: str | Kernel) -> Kernel:
    """The :class:`Kernel` that ``kernel`` is or names (a ``ValueError`` for anything else)."""
    if isinstance(kernel, str):
        if kernel not in NAMED:
            raise ValueError(
                f"kernel: expected one of {sorted(NAMED)} or a ladjax.kernels.Kernel, "
                f"got {kernel!r}"
            )
        return NAMED[kernel]
    if not isinstance(kernel, Kernel):
        raise ValueError(
            f"kernel: expected one of {sorted(NAMED)} or a ladjax.kernels.Kernel, "
            f"got {type(kernel).__name__}"
        )
    try:
        hash(kernel)
    except TypeError as err:
        raise ValueError(
            f"kernel: {type(kernel).__name__} must be hashable (make it a frozen dataclass)"
        ) from err
    return kernel
