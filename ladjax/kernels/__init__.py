"""Kernels over windows ``(tau, d)``: the recursive ARD kernel (paper eq. 2) and plain ARD,
as functions and as the :class:`Kernel` objects the learners take."""

from ladjax.kernels.kernel import Kernel
from ladjax.kernels.matrices import KernelFn, cross, gram
from ladjax.kernels.named import ARD_KERNEL, NAMED, RECURSIVE_ARD, as_kernel
from ladjax.kernels.params import ARDParams, RecursiveARDParams, ard_params, recursive_ard_params
from ladjax.kernels.recursive_ard import (
    ARD,
    RecursiveARD,
    amplitude,
    ard,
    ard_slot_gram,
    ard_slot_rows,
    recursive_ard,
    recursive_ard_slot_gram,
    recursive_ard_slot_rows,
)

__all__ = [
    "ARD",
    "ARD_KERNEL",
    "NAMED",
    "RECURSIVE_ARD",
    "ARDParams",
    "Kernel",
    "KernelFn",
    "RecursiveARD",
    "RecursiveARDParams",
    "amplitude",
    "ard",
    "ard_params",
    "ard_slot_gram",
    "ard_slot_rows",
    "as_kernel",
    "cross",
    "gram",
    "recursive_ard",
    "recursive_ard_params",
    "recursive_ard_slot_gram",
    "recursive_ard_slot_rows",
]
