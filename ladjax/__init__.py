"""ladjax: Learning Assistance by Demonstration in JAX.

Layers (each imports only the ones below it): ``data`` -> ``kernels`` -> ``sogp`` ->
``mixture`` -> ``policy``; ``sim`` and ``io`` know ``data`` only; ``experiments`` and ``cli``
sit on top.
"""

__version__ = "0.1.0"

from ladjax import data, kernels, sogp
from ladjax._compat import compiler_options

__all__ = ["__version__", "compiler_options", "data", "kernels", "sogp"]
