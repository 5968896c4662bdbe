"""Reading a recorded MCAP file back: every message by topic, tolerating a cut-short end
and damaged chunks.

:func:`read_recording` parses records sequentially (no index needed), so a file whose writer
was killed reads up to its last complete chunk, and a damaged chunk loses only itself (what
was lost is counted in :attr:`Recording.lost`); :func:`haptic_samples` turns a device's
stream back into samples for :class:`~ladjax.io.falcon.replay.ReplayDevice`.
"""

from __future__ import annotations

import io
import json
import os
import struct
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ladjax.io.falcon.device import HapticSample

try:  # optional: the [io] extra
    from mcap.data_stream import ReadDataStream  # type: ignore[import-not-found]
    from mcap.opcode import Opcode  # type: ignore[import-not-found]
    from mcap.records import (  # type: ignore[import-not-found]
        Attachment,
        AttachmentIndex,
        Channel,
        Chunk,
        ChunkIndex,
        DataEnd,
        Footer,
        Header,
        Message,
        MessageIndex,
        Metadata,
        MetadataIndex,
        Schema,
        Statistics,
        SummaryOffset,
    )
    from mcap.stream_reader import StreamReader, breakup_chunk  # type: ignore[import-not-found]

    # the top-level records besides chunks, by opcode
    _RECORDS = {
        Opcode.ATTACHMENT: Attachment.read,
        Opcode.ATTACHMENT_INDEX: AttachmentIndex.read,
        Opcode.CHANNEL: Channel.read,
        Opcode.CHUNK_INDEX: ChunkIndex.read,
        Opcode.DATA_END: DataEnd.read,
        Opcode.FOOTER: Footer.read,
        Opcode.HEADER: Header.read,
        Opcode.MESSAGE: Message.read,
        Opcode.MESSAGE_INDEX: MessageIndex.read,
        Opcode.METADATA: Metadata.read,
        Opcode.METADATA_INDEX: MetadataIndex.read,
        Opcode.SCHEMA: Schema.read,
        Opcode.STATISTICS: Statistics.read,
        Opcode.SUMMARY_OFFSET: SummaryOffset.read,
    }
except ImportError:  # pragma: no cover - without the extra, read_recording says what to install
    StreamReader = None
    _RECORDS = {}


@dataclass
class Recording:
    """Messages read from an MCAP file.

    Attributes:
        topics: topic -> list of ``(t [s], payload dict)`` in file order.
        metadata: the ``ladjax`` metadata record (empty if not reached).
        truncated: the file ended early (no footer); everything before the cut is here.
        error: what stopped the reader, or the first damage it skipped, if anything.
        path: the file read.
        lost: what could not be read: ``chunks`` (damaged chunks skipped) and their
            ``bytes``, ``messages`` (in them, as counted by the file's own indexes),
            ``undecodable`` (messages whose payload is not JSON) and ``unknown_channel``
            (messages of a channel whose definition was lost). A cut-short end is
            :attr:`truncated`, not a loss.
    """

    topics: dict[str, list[tuple[float, dict]]] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    truncated: bool = False
    error: str | None = None
    path: str = ""
    lost: dict[str, int] = field(default_factory=lambda: dict.fromkeys(_LOSSES, 0))

    def __getitem__(self, topic: str) -> list[tuple[float, dict]]:
        return self.topics.get(topic, [])

    @property
    def damaged(self) -> bool:
        """Anything inside the file could not be read (see :attr:`lost`)."""
        return any(self.lost[k] for k in ("chunks", "messages", "undecodable", "unknown_channel"))

    def loss_report(self) -> str:
        """One line saying what was lost (empty when nothing was)."""
        if not self.damaged:
            return ""
        lost = self.lost
        return (
            f"{self.path}: lost {lost['messages']} messages in {lost['chunks']} damaged "
            f"chunk(s) ({lost['bytes']} bytes), {lost['undecodable']} undecodable, "
            f"{lost['unknown_channel']} of unknown channels"
        )

    def faults(self) -> list[dict]:
        return [p for _, p in self["/fault"]]

    def summary(self) -> dict | None:
        for _, p in self["/session"]:
            if p.get("event") == "end":
                return p.get("summary")
        return None


_LOSSES = ("chunks", "bytes", "messages", "undecodable", "unknown_channel")
_HEAD = struct.Struct("<BQ")  # a record's opcode and content length


def _chunk_records(body: bytes) -> list:
    """The records of one chunk (decompressed, CRC checked); raises if it is damaged."""
    chunk = Chunk.read(ReadDataStream(io.BytesIO(body)))
    return breakup_chunk(chunk, validate_crc=True)


def _resync(data: bytes, start: int) -> int | None:
    """Offset of the next intact chunk record at or after ``start`` (``None``: none)."""
    pos = data.find(b"\x06", start)
    while pos != -1 and pos + _HEAD.size <= len(data):
        _, length = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + length
        if end <= len(data):
            try:
                _chunk_records(data[pos + _HEAD.size : end])
                return pos
            except Exception:  # not a chunk boundary, or another damaged chunk
                pass
        pos = data.find(b"\x06", pos + 1)
    return None


def read_recording(path: str | os.PathLike) -> Recording:
    """Read every message of an MCAP file, tolerating a truncated end and damaged chunks.

    Records are parsed sequentially (no index needed), as ``mcap recover`` does: a chunk
    that does not decompress or fails its CRC is skipped and counted, with the messages the
    file's index says it held, and reading goes on with the next chunk (found by its length,
    or by scanning for the next intact chunk when the length itself is damaged). A record
    cut short by the end of the file ends the reading: :attr:`Recording.truncated`.

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not MCAP at all (bad magic).
    """
    if StreamReader is None:
        raise ImportError("reading recordings needs mcap: pip install 'ladjax[io]'")
    path = os.fspath(path)
    rec = Recording(path=path)
    with open(path, "rb") as f:
        data = f.read()
    if len(data) < 8 or not data.startswith(b"\x89MCAP"):
        raise ValueError(f"{path}: not an MCAP file")
    channels: dict[int, str] = {}
    other: set[int] = set()  # channels of the standard view: read by ROS 2 tools, not here
    messages: list = []
    stats = None
    saw_footer = False
    after_damage = False  # the message indexes right after a skipped chunk count its loss

    def note(err: str) -> None:
        if rec.error is None:
            rec.error = err

    def handle(r) -> None:
        nonlocal stats
        if isinstance(r, Channel):
            channels[r.id] = r.topic
            if r.message_encoding != "json":  # the standard (ROS 2, cdr) view
                other.add(r.id)
        elif isinstance(r, Message):
            messages.append(r)
        elif isinstance(r, Metadata) and r.name == "ladjax":
            try:
                rec.metadata = {k: json.loads(v) for k, v in r.metadata.items()}
            except (UnicodeDecodeError, json.JSONDecodeError):
                rec.lost["undecodable"] += 1
        elif isinstance(r, Statistics):
            stats = r

    pos = 8
    while pos < len(data):
        if pos + _HEAD.size > len(data):
            note(f"truncated record header at byte {pos}")
            break
        op, length = _HEAD.unpack_from(data, pos)
        end = pos + _HEAD.size + length
        known = op in _RECORDS or op == Opcode.CHUNK
        if end > len(data) or not known:
            nxt = _resync(data, pos + 1)
            if nxt is None:
                if known:
                    note(f"truncated record at byte {pos}")
                else:
                    note(f"unreadable record (opcode {op}) at byte {pos}; nothing intact after it")
                    rec.lost["chunks"] += 1
                    rec.lost["bytes"] += len(data) - pos
                break
            note(f"damaged record at byte {pos}: skipped {nxt - pos} bytes")
            rec.lost["chunks"] += 1
            rec.lost["bytes"] += nxt - pos
            after_damage = True
            pos = nxt
            continue
        body = data[pos + _HEAD.size : end]
        if op == Opcode.CHUNK:
            try:
                records = _chunk_records(body)
            except Exception as err:
                note(f"damaged chunk at byte {pos}: {type(err).__name__}: {err}")
                rec.lost["chunks"] += 1
                rec.lost["bytes"] += length
                after_damage = True
            else:
                after_damage = False
                for r in records:
                    handle(r)
        elif op == Opcode.MESSAGE_INDEX:
            if after_damage:
                try:
                    index = MessageIndex.read(ReadDataStream(io.BytesIO(body)))
                    if index.channel_id not in other:  # the standard view is not counted
                        rec.lost["messages"] += len(index.records)
                except Exception:
                    pass
        else:
            after_damage = False
            try:
                stream = ReadDataStream(io.BytesIO(body))
                r = _RECORDS[op](stream, length) if op == Opcode.MESSAGE else _RECORDS[op](stream)
            except Exception as err:
                note(f"damaged record at byte {pos}: {type(err).__name__}: {err}")
            else:
                handle(r)
                if op == Opcode.FOOTER:
                    saw_footer = True
                    break
        pos = end
    rec.truncated = not saw_footer
    read = 0
    for m in messages:
        topic = channels.get(m.channel_id)
        if topic is None:
            rec.lost["unknown_channel"] += 1
            continue
        if m.channel_id in other:
            continue
        try:
            payload = json.loads(m.data)
        except (UnicodeDecodeError, json.JSONDecodeError):
            rec.lost["undecodable"] += 1
            continue
        read += 1
        rec.topics.setdefault(topic, []).append((m.log_time * 1e-9, payload))
    if stats is not None and rec.lost["chunks"]:
        # the summary's statistics count every message written, the lost ones included
        written = stats.message_count - sum(
            n for c, n in stats.channel_message_counts.items() if c in other
        )  # (the standard view's messages are not counted)
        unread = written - read - rec.lost["undecodable"]
        rec.lost["messages"] = max(rec.lost["messages"], unread - rec.lost["unknown_channel"])
    return rec


def haptic_samples(rec: Recording | str | os.PathLike, name: str = "user") -> list:
    """The ``/falcon/<name>`` samples of a recording as
    :class:`~ladjax.io.falcon.device.HapticSample` s (for
    :class:`~ladjax.io.falcon.replay.ReplayDevice`)."""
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
