"""Reading a recorded MCAP file back: every message by topic, tolerating a cut-short end.

:func:`read_recording` parses records sequentially (no index needed), so a file whose writer
was killed reads up to its last complete chunk; :func:`haptic_samples` turns a device's
stream back into samples for :class:`~ladjax.io.falcon.replay.ReplayDevice`.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ladjax.io.falcon.device import HapticSample

try:  # optional: the [io] extra
    from mcap.records import Channel, Footer, Message, Metadata  # type: ignore[import-not-found]
    from mcap.stream_reader import StreamReader  # type: ignore[import-not-found]
except ImportError:  # pragma: no cover - without the extra, read_recording says what to install
    StreamReader = None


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
    if StreamReader is None:
        raise ImportError("reading recordings needs mcap: pip install 'ladjax[io]'")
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
