"""JSON for numpy and JAX values: the one encoder every ladjax file writer uses.

``json`` knows Python's ``dict``, ``list``, ``tuple``, ``str``, ``int``, ``float``, ``bool``
and ``None``. ladjax's headers, recordings and reports also hold numpy scalars and arrays,
JAX arrays and sets; :func:`json_default` is the ``default=`` hook that turns those into
their Python equivalents (an array becomes nested lists of its values, which round-trip
exactly for floats), and :func:`dumps` is ``json.dumps`` with it. :func:`to_jsonable` makes
the same conversion eagerly and can write non-finite floats as ``null`` for readers that
follow the JSON standard strictly (it has no NaN or infinity).
"""

from __future__ import annotations

import json
import math
from typing import Any, Literal

import numpy as np


def json_default(value: Any) -> Any:
    """The ``default=`` hook of ``json.dump``/``json.dumps`` for numpy and JAX values.

    numpy scalars become Python scalars, numpy and JAX arrays (anything with
    ``__array__``) nested lists, sets and frozensets lists (sorted where their items
    sort). Anything else raises ``TypeError`` naming its type, as ``json`` itself does.
    """
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, set | frozenset):
        try:
            return sorted(value)
        except TypeError:
            return list(value)
    if hasattr(value, "__array__"):
        return np.asarray(value).tolist()
    raise TypeError(f"{type(value).__name__} is not JSON-serialisable")


def dumps(value: Any, **kwargs) -> str:
    """``json.dumps(value, default=json_default, **kwargs)``."""
    return json.dumps(value, default=json_default, **kwargs)


def to_jsonable(value: Any, *, nonfinite: Literal["keep", "null"] = "keep") -> Any:
    """``value`` as plain Python containers and scalars that ``json`` writes as they are.

    Args:
        value: nested dicts (keys become strings), lists, tuples, numpy/JAX values.
        nonfinite: ``"keep"`` leaves NaN and infinities as floats (``json`` writes them as
            ``NaN``/``Infinity``, which Python reads back); ``"null"`` makes them ``None``.
    """
    if nonfinite not in ("keep", "null"):
        raise ValueError(f"nonfinite: expected 'keep' or 'null', got {nonfinite!r}")

    def convert(v):
        if isinstance(v, dict):
            return {str(k): convert(x) for k, x in v.items()}
        if isinstance(v, list | tuple):
            return [convert(x) for x in v]
        if isinstance(v, bool | int | str) or v is None:
            return v
        if isinstance(v, float):
            return None if nonfinite == "null" and not math.isfinite(v) else v
        return convert(json_default(v))

    return convert(value)
