"""CAN logs both ways: python-can log files (candump ``.log``, ``.asc``, ``.blf``, ...) read
into a recording for replay and compilation, and written beside a session's MCAP (see
:class:`~ladjax.io.rig.LoggedBus`, and :func:`write_can_log` for frames at hand).

Frames come back exactly. Timestamps come back to the microsecond. Candump ``.log`` keeps
absolute times. BLF keeps them for wall-clock times, but it stores its start as a calendar
date, so times before 1980 (a session clock that starts at zero) come back relative to
that start (the first frame's time, to the millisecond). ASC times are always relative to
the first frame.
"""

from __future__ import annotations

import os
from collections.abc import Iterable

from ladjax.io.importers import can_log_reader, can_messages_to_recording
from ladjax.io.mcap_read import Recording

try:  # optional: the [io] extra
    import can  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover
    can = None


class _Collect:
    """A recorder that keeps messages in a :class:`Recording` instead of a file."""

    def __init__(self, rec: Recording) -> None:
        self.rec = rec

    def write(self, topic: str, t: float, payload, flush: bool = False) -> None:
        self.rec.topics.setdefault(topic, []).append((float(t), dict(payload)))


def _need_can() -> None:
    if can is None:
        raise ImportError("CAN logs need python-can: pip install 'ladjax[io]'")


def read_frames(path: str | os.PathLike) -> list:
    """Every frame of a python-can log, as ``can.Message`` s in file order.

    Raises:
        ValueError: not a log python-can reads.
    """
    _need_can()
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(path)
    with can_log_reader(path) as reader:
        return list(reader)


def read_can_log(path: str | os.PathLike) -> Recording:
    """A CAN log as a :class:`Recording` (``/can/rx`` with every frame, ``/chair/command``
    and ``/chair/odometry`` decoded from the valid ones), at the log's timestamps.

    Raises:
        ValueError: not a CAN log, or no frame in it.
    """
    frames = read_frames(path)
    if not frames:
        raise ValueError(f"{path}: no CAN frames in it (not a CAN log?)")
    rec = Recording(path=os.fspath(path), metadata={"imported_from": os.fspath(path)})
    counts = can_messages_to_recording(frames, _Collect(rec))
    rec.topics.setdefault("/session", []).append((0.0, {"event": "end", "summary": counts}))
    return rec


def write_can_log(frames: Iterable, path: str | os.PathLike, overwrite: bool = False) -> int:
    """Write ``can.Message`` s to a python-can log (format by suffix); returns the count.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is off.
    """
    _need_can()
    path = os.fspath(path)
    if os.path.lexists(path) and not overwrite:
        raise FileExistsError(f"{path}: exists; refusing to overwrite it")
    n = 0
    logger = can.Logger(path)
    try:
        for msg in frames:
            logger.on_message_received(msg)
            n += 1
    finally:
        logger.stop()
    return n
