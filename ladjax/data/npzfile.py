"""Versioned ``.npz`` files: named arrays plus a JSON header with a format name and version.

Shared by the demonstration files (:mod:`ladjax.data.demonstration`) and the saved models
(:mod:`ladjax.policy.checkpoint`). Writing goes through a temporary file and an atomic
rename, so an interrupted write never leaves a half-written file behind; reading turns a
truncated, foreign or too-new file into a ``ValueError`` that says which.
"""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np

from ladjax.data.atomic import write_atomic
from ladjax.data.jsonable import dumps

_HEADER = "__header__"


def write_npz(path: str | os.PathLike, header: Mapping[str, Any], arrays: Mapping[str, Any]):
    """Write ``arrays`` and the JSON ``header`` (which carries ``format`` and ``version``)."""
    out = {k: np.asarray(v) for k, v in arrays.items()}
    try:
        text = dumps(dict(header))
    except TypeError as err:
        raise TypeError(f"header: {err}") from err
    out[_HEADER] = np.frombuffer(text.encode(), np.uint8)
    write_atomic(path, lambda f: np.savez(f, **out), binary=True, suffix=".npz.tmp")


def read_npz(
    path: str | os.PathLike, fmt: str, version: int, what: str
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read a file written by :func:`write_npz`: ``(header, arrays)``.

    Args:
        fmt: the expected ``header["format"]``.
        version: the newest format version this reader understands.
        what: the kind of file, for messages ("demonstration", "model").

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: if it is truncated, foreign, has a corrupt header or a newer version.
    """
    path = os.fspath(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except (zipfile.BadZipFile, OSError, EOFError, ValueError) as err:
        raise ValueError(
            f"{path}: not a readable ladjax {what} file (truncated or foreign): {err}"
        ) from err
    if _HEADER not in data:
        raise ValueError(f"{path}: not a ladjax {what} file (no header)")
    try:
        header = json.loads(bytes(data.pop(_HEADER)).decode())
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: corrupt header in {what} file") from err
    if not isinstance(header, dict):
        raise ValueError(f"{path}: corrupt header in {what} file (not a JSON object)")
    if header.get("format") != fmt:
        raise ValueError(f"{path}: not a ladjax {what} file (format {header.get('format')!r})")
    file_version = header.get("version")
    if not isinstance(file_version, int) or isinstance(file_version, bool):
        raise ValueError(
            f"{path}: corrupt header in {what} file (version {file_version!r}, expected an int)"
        )
    if file_version > version:
        raise ValueError(
            f"{path}: {what} format version {header['version']} is newer than this ladjax "
            f"supports ({version}); upgrade ladjax"
        )
    return header, data
