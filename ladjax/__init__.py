"""ladjax: Learning Assistance by Demonstration in JAX.

Layers (each imports only the ones below it): ``data`` -> ``kernels`` -> ``sogp`` ->
``mixture`` -> ``policy``; ``sim`` and ``io`` know ``data`` only; ``experiments`` and ``cli``
sit on top.
"""

__version__ = "0.1.0"

from ladjax import data, kernels, sogp

__all__ = ["__version__", "data", "kernels", "sogp"]
