"""The kernels that a string names, and the conversion the learners' configs use."""

from __future__ import annotations

from ladjax.kernels.kernel import Kernel
from ladjax.kernels.recursive_ard import ARD, RecursiveARD

RECURSIVE_ARD = RecursiveARD()
"""The recursive ARD kernel; ``"recursive_ard"`` is its shorthand."""
ARD_KERNEL = ARD()
"""The plain ARD kernel; ``"ard"`` is its shorthand."""

NAMED: dict[str, Kernel] = {"recursive_ard": RECURSIVE_ARD, "ard": ARD_KERNEL}
"""The kernels a string names."""


def as_kernel(kernel: str | Kernel) -> Kernel:
    """The :class:`Kernel` that ``kernel`` is or names (a ``ValueError`` for anything else)."""
    expected = f"kernel: expected one of {sorted(NAMED)} or a ladjax.kernels.Kernel"
    if isinstance(kernel, str):
        if kernel not in NAMED:
            raise ValueError(f"{expected}, got {kernel!r}")
        return NAMED[kernel]
    if not isinstance(kernel, Kernel):
        raise ValueError(f"{expected}, got {type(kernel).__name__}")
    try:
        hash(kernel)
    except TypeError as err:
        raise ValueError(
            f"kernel: {type(kernel).__name__} must be hashable (make it a frozen dataclass)"
        ) from err
    return kernel
