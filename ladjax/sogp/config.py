"""Static configuration and traced hyper-parameters of a sparse online GP.

Static (``SOGPConfig``): what fixes shapes or code paths — capacity, window length, input and
output dimension, likelihood, kernel, deletion score. Changing any of these compiles anew.
Traced (``SOGPParams``): kernel log-hyper-parameters, log noise and the novelty threshold
``eps``. They live in the state, so a sweep ``vmap``s over them without recompiling and SNGD
can adapt them.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Literal, NamedTuple

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ladjax.data.validate import require_positive
from ladjax.kernels import ARDParams, Kernel, RecursiveARDParams, as_kernel

Likelihood = Literal["gaussian", "probit"]
KernelName = Literal["recursive_ard", "ard"]
DeletionScore = Literal["kl", "alpha"]


@dataclasses.dataclass(frozen=True)
class SOGPConfig:
    """Static configuration (hashable; fixes every array shape).

    Attributes:
        capacity: maximum number of basis vectors ``m``; the state keeps ``capacity + 1``
            slots (a new BV goes into the spare slot, then the lowest-scoring one is deleted).
        tau: window length (samples); inputs are ``(tau, dim)`` windows.
        dim: features per time step ``d``.
        n_outputs: ``p``, outputs of a regressor (alpha is ``m x p``); 1 for a classifier.
        likelihood: ``"gaussian"`` (regression) or ``"probit"`` (classification).
        kernel: a :class:`ladjax.kernels.Kernel`, or the shorthand ``"recursive_ard"``
            (paper eq. 2) or ``"ard"`` (plain, flattened window).
        deletion: ``"kl"`` scores ``|alpha_i|^2 / (Q_ii + C_ii)`` (Csato & Opper's KL
            criterion), ``"alpha"`` scores ``|alpha_i|^2 / Q_ii``.
        refactor_every: also re-derive the inverse square root ``W`` from a fresh Cholesky
            factorisation of ``K_B`` every this many deletions (0: never). The update
            already re-orthonormalises one row of ``W`` a step in O(m^2), which keeps the
            round-off of the Householder deletions bounded; a periodic re-factorisation
            costs O(m^3) on one step in many (a latency spike at large capacities: pass 0
            for a live loop) and leaves predictions unchanged up to round-off.
    """

    capacity: int
    tau: int
    dim: int
    n_outputs: int = 1
    likelihood: Likelihood = "gaussian"
    kernel: KernelName | Kernel = "recursive_ard"
    deletion: DeletionScore = "kl"
    refactor_every: int = 64

    def __post_init__(self):
        for name in ("capacity", "tau", "dim", "n_outputs"):
            v = getattr(self, name)
            if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: expected a positive int, got {v!r}")
        if self.likelihood not in ("gaussian", "probit"):
            raise ValueError(
                f"likelihood: expected 'gaussian' or 'probit', got {self.likelihood!r}"
            )
        if self.likelihood == "probit" and self.n_outputs != 1:
            raise ValueError(f"n_outputs: a probit classifier has 1 output, got {self.n_outputs}")
        as_kernel(self.kernel)  # a known name or a hashable Kernel
        if self.deletion not in ("kl", "alpha"):
            raise ValueError(f"deletion: expected 'kl' or 'alpha', got {self.deletion!r}")
        r = self.refactor_every
        if not isinstance(r, int | np.integer) or isinstance(r, bool) or r < 0:
            raise ValueError(f"refactor_every: expected an int >= 0 (samples), got {r!r}")

    @property
    def slots(self) -> int:
        """Allocated BV slots, ``capacity + 1``."""
        return self.capacity + 1

    @property
    def kernel_fn(self) -> Kernel:
        """The kernel object (a string ``kernel`` resolved): ``k(params, s1, s2)``."""
        return as_kernel(self.kernel)

    @property
    def slot_rows_fn(self):
        """The kernel over a slot-last basis ``(..., tau, d, m)`` against one window."""
        return self.kernel_fn.slot_rows

    @property
    def slot_gram_fn(self):
        """The kernel's Gram matrix over the slots of a slot-last basis ``(..., tau, d, m)``."""
        return self.kernel_fn.slot_gram

    @property
    def amplitude_fn(self):
        """``k(s, s)`` from the kernel's parameters (the prior variance)."""
        return self.kernel_fn.amplitude


class SOGPParams(NamedTuple):
    """Traced hyper-parameters.

    Attributes:
        kernel: the kernel's parameter pytree of log-values (:class:`RecursiveARDParams`,
            :class:`ARDParams` or a user kernel's own).
        log_noise: ``()`` log ``sigma_n^2`` (Gaussian: noise variance of the target;
            probit: the latent noise of ``Phi(y f / sigma_n)``).
        eps: ``()`` relative novelty threshold: a sample becomes a BV iff
            ``gamma > eps * k(x, x)``.
    """

    kernel: RecursiveARDParams | ARDParams | Any
    log_noise: Float[Array, ""]
    eps: Float[Array, ""]


def make_params(
    config: SOGPConfig,
    *,
    lengthscale=1.0,
    amplitude: float = 0.1,
    noise: float = 0.1,
    rho: float = 1.01,
    eps: float = 1e-3,
    dtype=None,
    kernel_params=None,
) -> SOGPParams:
    """Validated hyper-parameters from positive values (not logs).

    Args:
        config: the static configuration (fixes the length-scale shape ``(dim,)``).
        lengthscale: scalar or ``(dim,)`` length-scales, in the inputs' units (> 0).
        amplitude: signal variance ``sigma_f^2`` (> 0).
        noise: noise variance ``sigma_n^2`` (> 0).
        rho: temporal scale ``sigma_rho^2`` of the recursive kernel (> 0; unused by ``ard``).
        eps: relative novelty threshold (>= 0).
        dtype: float dtype (default JAX's float: float32 unless x64 is enabled).
        kernel_params: the kernel's parameter pytree, given as it is (then ``lengthscale``,
            ``amplitude`` and ``rho`` are not used); by default the kernel's
            ``init_params`` makes it from those values.
    """
    dtype = jnp.result_type(float) if dtype is None else dtype
    kernel = config.kernel_fn
    if kernel_params is None:
        kp = kernel.init_params(
            dim=config.dim,
            tau=config.tau,
            lengthscale=lengthscale,
            amplitude=amplitude,
            rho=rho,
            dtype=dtype,
        )
    else:
        kp = kernel_params
    kernel.check_params(kp, dim=config.dim, tau=config.tau)
    require_positive("noise", noise, "sigma_n^2")
    e = np.asarray(eps, dtype=float)
    if e.shape != () or not np.isfinite(e) or e < 0:
        raise ValueError(f"eps: expected a finite scalar >= 0 (relative novelty), got {eps!r}")
    return SOGPParams(
        kernel=kp,
        log_noise=jnp.log(jnp.asarray(noise, dtype)),
        eps=jnp.asarray(eps, dtype),
    )
