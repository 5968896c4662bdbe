"""Recording sessions as MCAP, reading them back (also truncated ones), and importing logs.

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
:func:`read_recording` up to its last complete chunk: it parses records sequentially and
stops quietly at a truncated one.

:func:`compile_demonstration` turns a recording into the padded arrays of
:mod:`ladjax.data.demonstration` at 10 Hz: exactly the learner's samples when
``/learner/step`` is present, otherwise by zero-order-hold resampling of the raw streams.
:func:`replay_lad` rebuilds the recorded LAD model from ``/learner/model`` and replays the
session through the same jitted step (:func:`replay` does it for any step).
:func:`import_can_log` (BLF/ASC/candump, via python-can) and :func:`import_rosbag` (via
``rosbags``) convert other logs to the same MCAP layout.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import queue
import threading
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ladjax.data.demonstration import Demonstration, demonstration
from ladjax.data.types import N_LASER, EnvironmentState, Label, Observation, UserState

SCHEMA_NAME = "ladjax.json"
_PRIORITY = object()
PROFILE = "ladjax"
FORMAT_VERSION = 1


def _import_mcap():
    try:
        from mcap.writer import CompressionType, Writer  # type: ignore[import-not-found]
    except ImportError as err:
        raise ImportError("recording needs mcap: pip install 'ladjax[io]'") from err
    return Writer, CompressionType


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
        writer_cls, compression = _import_mcap()
        self.path = os.fspath(path)
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        try:
            import zstandard  # noqa: F401

            comp = compression.ZSTD
        except ImportError:
            comp = compression.NONE
        self._file = open(self.path, "wb")
        self._w = writer_cls(self._file, chunk_size=chunk_size, compression=comp)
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
                from ladjax.io.runner import set_realtime_priority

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


@dataclass
class Recording:
    """Messages read from an MCAP file.

    Attributes:
        topics: topic -> list of ``(t [s], payload dict)`` in file order.
        metadata: the ``ladjax`` metadata record (empty if not reached).
        truncated: the file ended early (no footer); everything before the cut is here.
        error: what stopped the reader, if anything.
        path: the file read.
    """

    topics: dict[str, list[tuple[float, dict]]] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    error: str | None = None
    path: str = ""

    def __getitem__(self, topic: str) -> list[tuple[float, dict]]:
        return self.topics.get(topic, [])

    def faults(self) -> list[dict]:
        return [p for _, p in self["/fault"]]

    def summary(self) -> dict | None:
        for _, p in self["/session"]:
            if p.get("event") == "end":
                return p.get("summary")
        return None


def read_recording(path: str | os.PathLike) -> Recording:
    """Read every message of an MCAP file sequentially, tolerating a truncated end.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not MCAP at all (bad magic).
    """
    from mcap.records import Channel, Footer, Message, Metadata
    from mcap.stream_reader import StreamReader

    path = os.fspath(path)
    rec = Recording(path=path)
    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        head = f.read(8)
        if len(head) < 8 or not head.startswith(b"\x89MCAP"):
            raise ValueError(f"{path}: not an MCAP file")
        f.seek(0)
        saw_footer = False
        try:
            for r in StreamReader(f, record_size_limit=1 << 28).records:
                if isinstance(r, Channel):
                    channels[r.id] = r.topic
                elif isinstance(r, Message):
                    topic = channels.get(r.channel_id)
                    if topic is None:
                        continue
                    try:
                        payload = json.loads(r.data)
                    except (UnicodeDecodeError, json.JSONDecodeError):
                        continue
                    rec.topics.setdefault(topic, []).append((r.log_time * 1e-9, payload))
                elif isinstance(r, Metadata) and r.name == "ladjax":
                    rec.metadata = {k: json.loads(v) for k, v in r.metadata.items()}
                elif isinstance(r, Footer):
                    saw_footer = True
        except Exception as err:  # a truncated record: keep what came before it
            rec.error = f"{type(err).__name__}: {err}"
        rec.truncated = not saw_footer
    return rec


def haptic_samples(rec: Recording | str | os.PathLike, name: str = "user") -> list:
    """The ``/falcon/<name>`` samples of a recording as
    :class:`~ladjax.io.falcon.device.HapticSample` s (for
    :class:`~ladjax.io.falcon.replay.ReplayDevice`)."""
    from ladjax.io.falcon.device import HapticSample

    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    keys = ("t", "position", "encoders", "buttons", "homed", "fresh")
    out = []
    for _, p in rec[f"/falcon/{name}"]:
        # batched messages hold columns (lists over samples); single ones hold one sample
        rows = (
            zip(*(p[k] for k in keys), strict=True)
            if isinstance(p["t"], list)
            else [tuple(p[k] for k in keys)]
        )
        for t, pos, enc, buttons, homed, fresh in rows:
            out.append(
                HapticSample(
                    float(t),
                    np.asarray(pos, float),
                    tuple(enc),
                    int(buttons),
                    bool(homed),
                    bool(fresh),
                )
            )
    return out


def state_digest(state) -> str:
    """SHA-256 over every leaf's dtype, shape and bytes (bitwise identity of a pytree)."""
    import jax

    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(state):
        a = np.asarray(leaf)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def learner_inputs(payload: Mapping[str, Any]) -> tuple[Observation, Label | None]:
    """Rebuild the exact step inputs from a ``/learner/step`` message (same dtype, same bits)."""
    import jax.numpy as jnp

    dt = np.dtype(payload.get("dtype", "float32"))
    obs = Observation(
        user=UserState(
            velocity=jnp.asarray(np.asarray(payload["velocity"], dt)),
            command=jnp.asarray(np.asarray(payload["command"], dt)),
        ),
        environment=EnvironmentState(laser=jnp.asarray(np.asarray(payload["laser"], dt))),
    )
    label = None
    if payload.get("labelled"):
        label = Label(
            h=jnp.asarray(bool(payload["h"])), a=jnp.asarray(np.asarray(payload["a"], dt))
        )
    return obs, label


def _zoh(times: np.ndarray, stream: list[tuple[float, Any]], max_age: float):
    """Zero-order hold: index of the last sample at or before each time, and whether it is
    fresh (exists and is at most ``max_age`` old)."""
    if not stream:
        return np.zeros(len(times), int), np.zeros(len(times), bool)
    ts = np.array([t for t, _ in stream])
    order = np.argsort(ts, kind="stable")
    ts = ts[order]
    # 1 us of slack: a sample stamped on the grid (ns-rounded) belongs to that tick
    i = np.searchsorted(ts, times + 1e-6, side="right") - 1
    ok = (i >= 0) & (times - ts[np.maximum(i, 0)] <= max_age + 1e-6)
    return order[np.maximum(i, 0)], ok


def compile_demonstration(
    rec: Recording | str | os.PathLike,
    rate_hz: float = 10.0,
    source: str = "auto",
    laser_fill: float = 4.0,
    max_age: float | None = None,
) -> Demonstration:
    """Compile a recording into a :class:`~ladjax.data.demonstration.Demonstration`.

    Args:
        rec: a :class:`Recording` or a path.
        rate_hz: output rate [Hz] (the learner's 10 Hz).
        source: ``"learner"`` uses ``/learner/step`` (exactly what the step saw; requires
            ``rate_hz`` to match the session's learner rate), ``"raw"`` resamples
            ``/chair/odometry``, ``/user/command`` and ``/laser`` by zero-order hold,
            ``"auto"`` picks ``"learner"`` when present.
        laser_fill: range [m] used when the recording has no laser at all (CAN-only logs).
        max_age: a resampled tick whose newest sample of a stream is older than this [s] is
            masked out (default two output periods).

    Raises:
        ValueError: if the recording has nothing to compile.
    """
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    steps = rec["/learner/step"]
    if source == "auto":
        source = "learner" if steps else "raw"
    meta = {"source": os.path.basename(rec.path), "compiled_from": source}
    if rec.truncated:
        meta["truncated"] = True
    if source == "learner":
        if not steps:
            raise ValueError(f"{rec.path}: no /learner/step messages to compile")
        p = [s for _, s in steps]
        dt = np.dtype(p[0].get("dtype", "float32"))
        t = np.array([s["t"] for s in p])
        obs = Observation(
            UserState(
                np.asarray([s["velocity"] for s in p], dt),
                np.asarray([s["command"] for s in p], dt),
            ),
            EnvironmentState(np.asarray([s["laser"] for s in p], dt)),
        )
        lab = Label(
            h=np.array([bool(s.get("h", False)) for s in p]),
            a=np.asarray([s.get("a", [0.0, 0.0]) for s in p], dt),
        )
        return demonstration(obs, lab, time=t - t[0], rate_hz=rate_hz, metadata=meta)
    if source != "raw":
        raise ValueError(f"source: expected 'auto', 'learner' or 'raw', got {source!r}")
    odo, cmd, las = rec["/chair/odometry"], rec["/user/command"], rec["/laser"]
    if not cmd:  # CAN-only logs: the chair command is the user's command
        cmd = [(t, {"user": p["command"]}) for t, p in rec["/chair/command"]]
    if not odo and not cmd:
        raise ValueError(f"{rec.path}: no /chair/odometry or command messages to compile")
    all_t = [t for s in (odo, cmd, las) for t, _ in s]
    t0, t1 = min(all_t), max(all_t)
    period = 1.0 / rate_hz
    n = math.floor((t1 - t0) / period + 1e-9) + 1
    times = t0 + period * np.arange(n)
    max_age = 2.0 * period if max_age is None else max_age
    io, ok_o = _zoh(times, odo, max_age)
    ic, ok_c = _zoh(times, cmd, max_age)
    mask = ok_c & (ok_o if odo else True)
    vel = np.array([odo[i][1]["velocity"] for i in io]) if odo else np.zeros((n, 2))
    com = np.array([cmd[i][1]["user"] for i in ic])
    if las:
        il, ok_l = _zoh(times, las, max_age)
        laser = np.array([las[i][1]["ranges"] for i in il])
        mask &= ok_l
    else:
        laser = np.full((n, N_LASER), laser_fill)
        meta["laser"] = "absent"
    h = np.array([bool(cmd[i][1].get("h", False)) for i in ic]) & mask
    a = np.array([cmd[i][1].get("demonstrator", [0.0, 0.0]) for i in ic])
    dt = np.float32
    obs = Observation(UserState(vel.astype(dt), com.astype(dt)), EnvironmentState(laser.astype(dt)))
    return demonstration(
        obs, Label(h=h, a=a.astype(dt)), time=times - t0, mask=mask, rate_hz=rate_hz, metadata=meta
    )


def _can_messages_to_recording(messages: Iterable, recorder: Recorder) -> dict[str, int]:
    from ladjax.io.can.codec import RxFilter

    filt = RxFilter(max_age=math.inf)
    counts = {"frames": 0, "accepted": 0}
    for msg in messages:
        counts["frames"] += 1
        t = float(msg.timestamp)
        d = filt.accept(msg, t)
        recorder.write(
            "/can/rx",
            t,
            {
                "id": msg.arbitration_id,
                "data": bytes(msg.data).hex(),
                "accepted": d is not None,
                "name": None if d is None else d.name,
            },
        )
        if d is None:
            continue
        counts["accepted"] += 1
        if d.name == "Odometry":
            v = [d.signals["Odom_Linear"], d.signals["Odom_Angular"]]
            recorder.write("/chair/odometry", t, {"velocity": v})
        elif d.name == "VelocityCommand":
            c = [d.signals["Cmd_Linear"], d.signals["Cmd_Angular"]]
            recorder.write("/chair/command", t, {"command": c})
    counts.update({f"discarded_{k}": v for k, v in filt.stats.as_dict().items() if k != "ok"})
    return counts


def import_can_log(log_path: str | os.PathLike, out_path: str | os.PathLike) -> dict[str, int]:
    """Convert a python-can log (``.blf``, ``.asc``, candump ``.log``, ...) of the chair's
    frames to a ladjax MCAP recording. Invalid frames are kept in ``/can/rx`` (marked
    ``accepted: false``) and counted. Returns the counts."""
    import can

    log_path = os.fspath(log_path)
    if not os.path.isfile(log_path):
        raise FileNotFoundError(log_path)
    with Recorder(out_path, {"imported_from": os.path.basename(log_path)}) as rec:
        reader = can.LogReader(log_path)
        try:
            counts = _can_messages_to_recording(reader, rec)
        finally:
            stop = getattr(reader, "stop", None)
            if stop is not None:
                stop()
        rec.write("/session", 0.0, {"event": "end", "summary": counts})
    return counts


ROS_TOPICS = {
    "command": "/cmd_vel",
    "odometry": "/odom",
    "laser": "/scan",
    "assist": "/lad/assist",
    "demonstrator": "/lad/demonstrator_cmd",
}


def laser_segments(
    ranges, angle_min: float, angle_increment: float, range_max: float
) -> list[float]:
    """Reduce a planar scan to 15 forward segments (min range per segment over -90..90 deg,
    right-most first); no return reads ``range_max``."""
    r = np.asarray(ranges, float)
    ang = angle_min + angle_increment * np.arange(len(r))
    r = np.where(np.isfinite(r) & (r > 0), np.minimum(r, range_max), range_max)
    edges = np.linspace(-math.pi / 2, math.pi / 2, N_LASER + 1)
    out = []
    for k in range(N_LASER):
        sel = (ang >= edges[k]) & (ang < edges[k + 1])
        out.append(float(r[sel].min()) if sel.any() else float(range_max))
    return out


def import_rosbag(
    bag_path: str | os.PathLike,
    out_path: str | os.PathLike,
    topics: Mapping[str, str] | None = None,
) -> dict[str, int]:
    """Convert a ROS 1/2 bag to a ladjax MCAP recording (needs ``pip install rosbags``).

    Args:
        topics: role -> ROS topic; roles ``command`` (geometry_msgs/Twist, the user's
            command), ``odometry`` (nav_msgs/Odometry), ``laser`` (sensor_msgs/LaserScan) and
            ``assist`` (std_msgs/Bool, the demonstrator's ``h``), ``demonstrator``
            (geometry_msgs/Twist, the demonstrator's command ``a``; without it ``a`` is the
            command while ``h``); default :data:`ROS_TOPICS`. Roles whose topic is absent from
            the bag are skipped.
    """
    try:
        from rosbags.highlevel import AnyReader  # type: ignore[import-not-found]
    except ImportError as err:
        raise ImportError("importing ROS bags needs rosbags: pip install rosbags") from err
    from pathlib import Path

    roles = {**ROS_TOPICS, **dict(topics or {})}
    by_topic = {v: k for k, v in roles.items()}
    counts = dict.fromkeys(roles, 0)
    h = False
    demo: list[float] | None = None
    try:
        from rosbags.typesys import Stores, get_typestore  # type: ignore[import-not-found]

        default_store = get_typestore(Stores.ROS2_HUMBLE)
    except ImportError:  # older rosbags
        default_store = None
    with (
        AnyReader([Path(bag_path)], default_typestore=default_store) as reader,
        Recorder(out_path, {"imported_from": str(bag_path)}) as rec,
    ):
        conns = [c for c in reader.connections if c.topic in by_topic]
        for conn, ts, raw in reader.messages(connections=conns):
            role = by_topic[conn.topic]
            m = reader.deserialize(raw, conn.msgtype)
            t = ts * 1e-9
            counts[role] += 1
            if role == "command":
                u = [m.linear.x, m.angular.z]
                a = demo if demo is not None else (u if h else [0.0, 0.0])
                rec.write("/user/command", t, {"user": u, "demonstrator": a, "h": h})
            elif role == "demonstrator":
                demo = [m.linear.x, m.angular.z]
            elif role == "odometry":
                tw = m.twist.twist
                rec.write("/chair/odometry", t, {"velocity": [tw.linear.x, tw.angular.z]})
            elif role == "laser":
                seg = laser_segments(m.ranges, m.angle_min, m.angle_increment, m.range_max)
                rec.write("/laser", t, {"ranges": seg})
            elif role == "assist":
                h = bool(m.data)
    return counts


def replay(
    rec: Recording | str | os.PathLike,
    step: Callable,
    state,
    check_digests: bool = True,
) -> ReplayResult:
    """Run the recorded learner inputs through ``step`` again, in order, one call per sample.

    The same jitted ``step`` on the same backend reproduces the recorded run bitwise (the
    inputs are stored exactly); with ``check_digests`` each recorded ``/learner/digest`` is
    compared and the first mismatch reported.
    """
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    digests = {p["k"]: p["sha256"] for _, p in rec["/learner/digest"]} if check_digests else {}
    outputs = []
    mismatch = None
    checked = 0
    for _, p in rec["/learner/step"]:
        obs, label = learner_inputs(p)
        state, out = step(state, obs, label)
        outputs.append(out)
        k = p["k"]
        if k in digests:
            checked += 1
            if mismatch is None and state_digest(state) != digests[k]:
                mismatch = k
    return ReplayResult(state, outputs, len(outputs), checked, mismatch, rec.truncated)


def lad_config_json(config) -> dict:
    """A :class:`~ladjax.policy.LADConfig` as JSON-able values (as in a saved model file)."""
    from ladjax.policy.checkpoint import config_to_dict

    return config_to_dict(config)


def lad_config_from_json(d: Mapping[str, Any]):
    """The :class:`~ladjax.policy.LADConfig` written by :func:`lad_config_json`."""
    from ladjax.policy.checkpoint import config_from_dict

    return config_from_dict(dict(d))


def recorded_model(rec: Recording | str | os.PathLike, state=None, model=None):
    """The LAD model and initial state a recorded session started from: ``(model, state)``.

    Args:
        rec: the recording (its ``/learner/model`` message names the config and the initial
            state's digest).
        state: the initial state, when the session started from a saved model (the state of
            :func:`ladjax.policy.load_model`); default: the config's untrained ``init()``.
        model: a :class:`~ladjax.policy.LADModel` to use instead of building one (it must
            have the recorded config); pass the session's own to share its compiled step.

    Raises:
        ValueError: the recording has no LAD model record, ``model`` has another config, or
            the initial state does not match the recorded digest (the message says which
            file to pass).
    """
    from ladjax.policy import LADModel

    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    msgs = rec["/learner/model"]
    if not msgs or msgs[0][1].get("policy") != "lad":
        name = msgs[0][1].get("policy") if msgs else None
        raise ValueError(
            f"{rec.path}: the session did not run a ladjax.policy LAD model "
            f"(policy {name!r}); replay it from Python with ladjax.io.record.replay(rec, "
            "step, state)"
        )
    info = msgs[0][1]
    config = lad_config_from_json(info["config"])
    if model is None:
        from ladjax.io.runner import lad_model

        model = lad_model(config)
    elif not isinstance(model, LADModel) or model.config != config:
        raise ValueError("model: expected a ladjax.policy.LADModel with the recorded config")
    if state is None:
        state = model.init(model.params(np.dtype(info.get("dtype", "float32"))))
        if state_digest(state) != info["initial_digest"]:
            raise ValueError(
                f"{rec.path}: the session started from a trained model, not an untrained one; "
                "pass that model's state (ladjax replay --model FILE)"
            )
    elif state_digest(state) != info["initial_digest"]:
        raise ValueError(
            f"{rec.path}: the initial state given is not the one the session started from "
            "(digest differs)"
        )
    return model, state


def replay_lad(rec: Recording | str | os.PathLike, state=None, model=None) -> ReplayResult:
    """Replay a recorded LAD session through the recorded model's jitted step (see
    :func:`recorded_model` for ``state`` and ``model``); bitwise on the same backend."""
    if not isinstance(rec, Recording):
        rec = read_recording(rec)
    model, state = recorded_model(rec, state, model)
    return replay(rec, model.step, state)


@dataclass
class ReplayResult:
    """Result of :func:`replay`.

    Attributes:
        state: learner state after the last replayed step.
        outputs: the step's outputs, one per sample.
        n_steps: samples replayed.
        digests_checked: recorded digests compared.
        first_mismatch: step index of the first digest that differed (``None``: all equal).
        truncated: the recording was cut short.
    """

    state: Any
    outputs: list
    n_steps: int
    digests_checked: int
    first_mismatch: int | None
    truncated: bool
