"""Recording a session to one MCAP file.

Every stream of a session goes to one MCAP file, one topic per stream, JSON-encoded messages
stamped with the session clock (``log_time`` in ns):

=========================  ===========================================================
``/session``               configuration at the start, summary at the end
``/falcon/<name>``         device samples (10 per message, as columns): time, grip
                           position, encoders, buttons, homed, fresh, force sent
``/haptics``               paired-controller mode, targets and gains (10 per message)
``/user/command``          user command (after impairment), demonstrator command, ``h``
``/chair/command``         velocity command sent to the chair
``/chair/odometry``        measured velocity
``/laser``                 15 laser ranges [m]
``/can/tx``, ``/can/rx``   raw CAN frames (id, hex data, accepted or not)
``/learner/model``         the policy: the LAD config, the dtype, the initial state's digest
``/learner/step``          the exact observation and label given to the LAD step (10 Hz)
``/policy/output``         what the step returned (command, assist, ``p(h=1|x)``)
``/learner/digest``        SHA-256 of the learner state after a step
``/fault``                 safety faults
=========================  ===========================================================

The file is chunked and flushed every ``flush_interval`` seconds, and at once after a fault.
A periodic flush hands the data to the operating system, so a crash of the process loses
nothing before it; a fault's flush and :meth:`Recorder.close` also ``fsync`` the file to
the disk, so a power cut loses nothing before them. A file cut short either way reads with
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any

from ladjax.data.jsonable import json_default
from ladjax.io import ros2_messages
from ladjax.io.realtime import set_realtime_priority

try:  # optional: the [io] extra
    from mcap.writer import CompressionType, Writer  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - without the extra, Recorder() says what to install
    CompressionType = Writer = None
try:
    import zstandard  # noqa: F401  # type: ignore[import-not-found]

    _HAVE_ZSTD = True
except ImportError:  # pragma: no cover
    _HAVE_ZSTD = False

SCHEMA_NAME = "ladjax.json"
_PRIORITY = object()
PROFILE = "ladjax"
FORMAT_VERSION = 2
"""1: ladjax JSON topics only; 2: also the standard ROS 2 view (:mod:`ladjax.io.ros2_messages`).
Both read the same: the JSON topics did not change."""


def encode_payload(payload: Mapping[str, Any]) -> bytes:
    """JSON bytes of a message (numpy and JAX arrays become lists; floats round-trip exactly)."""
    return json.dumps(payload, default=json_default, separators=(",", ":")).encode()


class Recorder:
    """Write a session's streams to an MCAP file.

    Args:
        path: output ``.mcap`` file (parent directories are created).
        metadata: written to ``/session`` and as MCAP metadata ``ladjax``.
        threaded: encode and write on a background thread (the live runner) so the control
            loop only enqueues; ``False`` writes synchronously (deterministic tests).
        flush_interval: seconds of session time between flushes (the most a crash loses).
        chunk_size: MCAP chunk size [bytes].
        overwrite: replace an existing ``path`` (when the new file is finished); without it
            an existing file is refused.
        standard: also write each sample as a standard ROS 2 message (``ros2msg`` schema,
            ``cdr`` encoding; see :mod:`ladjax.io.ros2_messages`), so Foxglove and ROS 2
            tools read the recording with their own types. Needs ``rosbags``; without it
            only the JSON topics are written.

    The recording is written to :attr:`partial_path` (``path`` + ``.partial``, in the same
    folder) and renamed to ``path`` by :meth:`close`, so an existing file survives until
    the new one is complete, and a session killed before its end leaves its data, readable
    up to the last flush, in the partial file instead of destroying anything.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is off, or a partial file of
            another (interrupted) recording is in the way.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: Mapping[str, Any] | None = None,
        threaded: bool = False,
        flush_interval: float = 0.5,
        chunk_size: int = 256 * 1024,
        overwrite: bool = False,
        standard: bool = True,
    ) -> None:
        if Writer is None:
            raise ImportError("recording needs mcap: pip install 'ladjax[io]'")
        self.path = os.fspath(path)
        self.overwrite = bool(overwrite)
        check_output_path(self.path, self.overwrite)
        self.partial_path = partial_path(self.path)
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        comp = CompressionType.ZSTD if _HAVE_ZSTD else CompressionType.NONE
        try:
            self._file = open(self.partial_path, "wb" if self.overwrite else "xb")
        except FileExistsError:
            raise FileExistsError(
                f"{self.partial_path}: the partial file of an interrupted recording is in the "
                "way (read it with read_recording, then move or delete it; or overwrite it)"
            ) from None
        self._w = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._w.start(profile=PROFILE, library="ladjax")
        self._schema = self._w.register_schema(
            SCHEMA_NAME, "jsonschema", json.dumps({"type": "object"}).encode()
        )
        self._channels: dict[str, int] = {}
        self._standard = standard and ros2_messages.available()
        self._ros_schemas: dict[str, int] = {}
        self._lock = threading.Lock()
        self.flush_interval = float(flush_interval)
        self._last_flush: float | None = None
        self.messages = 0
        self.flush_offsets: list[int] = []
        """File size after each flush: a crash loses nothing before the last of these."""
        self._closed = False
        self._error: BaseException | None = None
        meta = {
            "format_version": FORMAT_VERSION,
            "standard_topics": self._standard,
            **dict(metadata or {}),
        }
        self._w.add_metadata(
            "ladjax", {k: json.dumps(v, default=json_default) for k, v in meta.items()}
        )
        self._queue: queue.SimpleQueue | None = None
        self._thread: threading.Thread | None = None
        if threaded:
            self._queue = queue.SimpleQueue()
            self._thread = threading.Thread(target=self._drain, name="ladjax-recorder", daemon=True)
            self._thread.start()
        self.write("/session", 0.0, {"event": "start", "metadata": meta})

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._w.register_channel(topic, "json", self._schema)
            self._channels[topic] = cid
        return cid

    def _ros_channel(self, topic: str, typename: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._ros_schemas.get(typename)
            if sid is None:
                sid = self._w.register_schema(
                    ros2_messages.schema_name(typename),
                    "ros2msg",
                    ros2_messages.schema_text(typename),
                )
                self._ros_schemas[typename] = sid
            cid = self._w.register_channel(topic, "cdr", sid)
            self._channels[topic] = cid
        return cid

    def _write_now(self, topic: str, t: float, payload, flush: bool) -> None:
        if callable(payload):
            payload = payload()
        ns = max(round(t * 1e9), 0)
        standard: list | tuple = ()
        if self._standard:
            try:
                standard = list(ros2_messages.standard_messages(topic, t, payload))
            except (KeyError, TypeError, ValueError, IndexError):
                # a payload the standard view does not know (a partial or custom message):
                # the JSON message below still records it exactly
                standard = ()
        with self._lock:
            self._w.add_message(
                self._channel(topic), log_time=ns, data=encode_payload(payload), publish_time=ns
            )
            self.messages += 1
            for ros_topic, ts, typename, msg in standard:
                ts_ns = max(round(ts * 1e9), 0)
                self._w.add_message(
                    self._ros_channel(ros_topic, typename),
                    log_time=ts_ns,
                    data=ros2_messages.serialize(msg, typename),
                    publish_time=ts_ns,
                )
            if self._last_flush is None:
                self._last_flush = t
            if flush or t - self._last_flush >= self.flush_interval:
                self._w.flush()
                self._file.flush()
                if flush:
                    os.fsync(self._file.fileno())
                self._last_flush = t
                self.flush_offsets.append(self._file.tell())

    def _drain(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            if item is None:
                return
            if item[0] is _PRIORITY:
                set_realtime_priority(item[1])
                continue
            try:
                self._write_now(*item)
            except BaseException as err:  # keep the loop alive; report on close
                self._error = err

    def set_thread_priority(self, priority: int | None) -> None:
        """Run the writer thread under ``SCHED_FIFO`` at ``priority`` (threaded mode). A
        writer at normal priority that is preempted while holding the GIL would stall the
        real-time loops behind it."""
        if self._queue is not None and priority is not None:
            self._queue.put((_PRIORITY, int(priority)))

    def write(
        self,
        topic: str,
        t: float,
        payload: Mapping[str, Any] | Callable[[], Mapping[str, Any]],
        flush: bool = False,
    ) -> None:
        """Record ``payload`` on ``topic`` at session time ``t`` [s]; ``flush``: write it to
        the disk now (faults). Payload arrays must not be mutated afterwards (threaded mode).
        A callable payload is evaluated by the writer (off the control loop in threaded
        mode), e.g. a state digest over immutable JAX arrays."""
        if self._closed:
            raise RuntimeError(f"recorder for {self.path!r} is closed")
        if self._queue is not None:
            self._queue.put((topic, t, payload, flush))
        else:
            self._write_now(topic, t, payload, flush)

    def close(self, summary: Mapping[str, Any] | None = None, t: float = 0.0) -> None:
        """Write the ``/session`` end message, finish the file (summary, footer) and close it."""
        if self._closed:
            return
        if summary is not None:
            self.write("/session", t, {"event": "end", "summary": dict(summary)})
        self._closed = True
        if self._queue is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join()
        with self._lock:
            try:
                self._w.finish()
                self._file.flush()
                os.fsync(self._file.fileno())
            finally:
                self._file.close()
        publish(self.partial_path, self.path, self.overwrite)
        if self._error is not None:
            raise RuntimeError(f"recording to {self.path!r} failed") from self._error

    def abort(self) -> None:
        """Stop writing and delete the partial file (an import that failed half-way): the
        output is not created and whatever was at ``path`` stays."""
        if self._closed:
            return
        self._closed = True
        if self._queue is not None and self._thread is not None:
            self._queue.put(None)
            self._thread.join()
        with self._lock:
            self._file.close()
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.partial_path)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # an exception inside the block means the recording is not what was asked for
        if exc_type is None:
            self.close()
        else:
            self.abort()


def partial_path(path: str | os.PathLike) -> str:
    """Where a recording to ``path`` is written until it is finished."""
    return os.fspath(path) + ".partial"


def check_output_path(path: str | os.PathLike, overwrite: bool = False) -> None:
    """Refuse an output path before any work: an existing file unless ``overwrite``, a
    directory, or a parent that is not a folder.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is off.
        IsADirectoryError / NotADirectoryError: ``path`` is a folder, or its parent is a file.
    """
    path = os.fspath(path)
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path}: is a folder, expected a file path")
    parent = os.path.dirname(os.path.abspath(path))
    while parent and not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if parent and not os.path.isdir(parent):
        raise NotADirectoryError(f"{path}: {parent} is not a folder")
    if os.path.lexists(path) and not overwrite:
        raise FileExistsError(f"{path}: exists; refusing to overwrite it")


def publish(tmp: str, path: str, overwrite: bool) -> None:
    """Move the finished ``tmp`` to ``path`` atomically (same folder). Without ``overwrite``
    a file that appeared at ``path`` meanwhile is not replaced: ``tmp`` stays, and
    :class:`FileExistsError` says where."""
    if overwrite:
        os.replace(tmp, path)
        return
    try:
        os.link(tmp, path)  # fails if path exists, atomically
    except FileExistsError:
        raise FileExistsError(
            f"{path}: appeared while recording; the recording is in {tmp}"
        ) from None
    except OSError:  # a file system without hard links
        if os.path.lexists(path):
            raise FileExistsError(
                f"{path}: appeared while recording; the recording is in {tmp}"
            ) from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)
