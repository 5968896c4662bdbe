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

import json
import os
import queue
import threading
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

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
FORMAT_VERSION = 1


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if hasattr(x, "__array__"):
        return np.asarray(x).tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def encode_payload(payload: Mapping[str, Any]) -> bytes:
    """JSON bytes of a message (numpy and JAX arrays become lists; floats round-trip exactly)."""
    return json.dumps(payload, default=_jsonable, separators=(",", ":")).encode()


class Recorder:
    """Write a session's streams to an MCAP file.

    Args:
        path: output ``.mcap`` file (parent directories are created).
        metadata: written to ``/session`` and as MCAP metadata ``ladjax``.
        threaded: encode and write on a background thread (the live runner) so the control
            loop only enqueues; ``False`` writes synchronously (deterministic tests).
        flush_interval: seconds of session time between flushes (the most a crash loses).
        chunk_size: MCAP chunk size [bytes].
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: Mapping[str, Any] | None = None,
        threaded: bool = False,
        flush_interval: float = 0.5,
        chunk_size: int = 256 * 1024,
    ) -> None:
        if Writer is None:
            raise ImportError("recording needs mcap: pip install 'ladjax[io]'")
        self.path = os.fspath(path)
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        comp = CompressionType.ZSTD if _HAVE_ZSTD else CompressionType.NONE
        self._file = open(self.path, "wb")
        self._w = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._w.start(profile=PROFILE, library="ladjax")
        self._schema = self._w.register_schema(
            SCHEMA_NAME, "jsonschema", json.dumps({"type": "object"}).encode()
        )
        self._channels: dict[str, int] = {}
        self._lock = threading.Lock()
        self.flush_interval = float(flush_interval)
        self._last_flush: float | None = None
        self.messages = 0
        self.flush_offsets: list[int] = []
        """File size after each flush: a crash loses nothing before the last of these."""
        self._closed = False
        self._error: BaseException | None = None
        meta = {"format_version": FORMAT_VERSION, **dict(metadata or {})}
        self._w.add_metadata(
            "ladjax", {k: json.dumps(v, default=_jsonable) for k, v in meta.items()}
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

    def _write_now(self, topic: str, t: float, payload, flush: bool) -> None:
        if callable(payload):
            payload = payload()
        ns = max(round(t * 1e9), 0)
        with self._lock:
            self._w.add_message(
                self._channel(topic), log_time=ns, data=encode_payload(payload), publish_time=ns
            )
            self.messages += 1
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
        if self._error is not None:
            raise RuntimeError(f"recording to {self.path!r} failed") from self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
