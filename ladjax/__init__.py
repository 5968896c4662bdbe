"""ladjax: Learning Assistance by Demonstration in JAX.

Layers, lowest first; a module imports only from its own layer and the layers below it
(``tests/test_layering.py`` checks every import, including those inside functions, and that
there is no import cycle):

- ``data``: observation and label pytrees, demonstrations, validation, the window buffer,
  versioned ``.npz`` files and the JSON encoder. Imports no learner.
- ``kernels``: the kernel objects (recursive ARD, ARD) and their parameter pytrees.
- ``sogp``: the sparse online GP, SNGD (an optax transformation) and the OIESGP learner.
- ``mixture``: online kernel k-means routing and the online mixture of experts.
- ``policy``: the LAD model (When/How mixtures), its step, replay, sweeps, metrics and
  model files.
- ``sim`` knows ``data`` only: the MJX wheelchair environment, driver and demonstrator.
- ``io`` sits on ``policy``: devices, CAN, recording, and the real-time runner that steps a
  LAD model (and so needs it).
- ``experiments`` (the paper's protocols) uses ``sim``, ``io`` and ``policy``; the
  ``ladjax`` command (``cli`` and ``commands``) sits on top. Neither holds mathematics.

The private helpers ``_compat``, ``_jit``, ``_branch`` and ``_packed`` (the live adapters'
packed states) sit under ``data`` and ``sogp``;
this module itself re-exports ``data``, ``kernels`` and ``sogp``.
"""

__version__ = "0.1.0"

from ladjax import data, kernels, sogp
from ladjax._compat import compiler_options

__all__ = ["__version__", "compiler_options", "data", "kernels", "sogp"]
