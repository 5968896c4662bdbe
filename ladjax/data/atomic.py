"""Write a file whole or not at all: a temporary file in the same folder, then a rename."""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable
from typing import IO, Any


def write_atomic(
    path: str | os.PathLike, write: Callable[[IO[Any]], None], *, binary: bool, suffix: str
) -> None:
    """Call ``write(f)`` on a fresh file beside ``path``, sync it, and rename it to ``path``.

    An interrupted or failed write leaves the old file (or none), never a half-written one,
    and removes the temporary file. The temporary name is fresh and opened exclusively,
    not made by ``mkstemp``: ``mkstemp`` makes the file owner-only, where ``open`` gives it
    the mode the user's umask asks for.

    Args:
        path: the file to write (replaced if it exists; callers check for overwrites).
        write: writes the content to the open file.
        binary: open the temporary file in binary (``"xb"``) rather than text (``"x"``).
        suffix: the temporary file's name ends ``.ladjax-<hex><suffix>``.
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    tmp = os.path.join(folder, f".ladjax-{uuid.uuid4().hex}{suffix}")
    try:
        with open(tmp, "xb" if binary else "x") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
