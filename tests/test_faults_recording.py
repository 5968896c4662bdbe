"""Faults in recordings: a damaged chunk is skipped and the chunks after it are read, with
the loss counted and reported; ``ladjax replay`` fails on loss unless ``--allow-loss``."""

from __future__ import annotations

import struct

from click.testing import CliRunner

from ladjax.cli import main
from ladjax.io.record import Recorder, read_recording

N = 4000


def _record(path, chunk_size=4096):
    with Recorder(path, {"test": True}, chunk_size=chunk_size) as rec:
        for k in range(N):
            rec.write("/laser", 0.01 * k, {"k": k, "ranges": [1.0 + 1e-4 * k] * 15})
    return path


def _chunk_offsets(data: bytes) -> list[tuple[int, int]]:
    """(offset, length) of every top-level Chunk record (opcode 0x06)."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if op == 0x06:
            out.append((pos, length))
        if op == 0x02:  # footer
            break
        pos += 9 + length
    return out


def _damage_middle_chunk(path) -> int:
    data = bytearray(path.read_bytes())
    chunks = _chunk_offsets(bytes(data))
    assert len(chunks) >= 10
    pos, length = chunks[len(chunks) // 2]
    mid = pos + 9 + length // 2
    data[mid : mid + 32] = bytes(b ^ 0xFF for b in data[mid : mid + 32])
    path.write_bytes(bytes(data))
    return len(chunks)


def test_item7_a_damaged_chunk_loses_only_itself(tmp_path):
    path = _record(tmp_path / "r.mcap")
    n_chunks = _damage_middle_chunk(path)
    rec = read_recording(path)
    ks = [p["k"] for _, p in rec["/laser"]]
    assert ks == sorted(ks)
    # the messages after the damaged chunk are read: only about one chunk's worth is lost
    assert ks[-1] == N - 1
    lost = N - len(ks)
    assert 0 < lost <= 2 * N // n_chunks
    assert rec.lost["chunks"] == 1
    assert rec.lost["messages"] == lost
    assert rec.damaged


def test_item7_undecodable_messages_are_counted(tmp_path):
    path = tmp_path / "u.mcap"
    with Recorder(path, chunk_size=1 << 20) as rec:
        for k in range(10):
            rec.write("/x", 0.1 * k, {"k": k})
        rec._w.add_message(
            rec._channel("/x"), log_time=2_000_000_000, data=b"\xff{", publish_time=0
        )
    got = read_recording(path)
    assert len(got["/x"]) == 10
    assert got.lost["undecodable"] == 1
    assert got.damaged


def test_item7_replay_exits_nonzero_on_loss_unless_allowed(tmp_path):
    path = _record(tmp_path / "r.mcap")
    intact = CliRunner().invoke(main, ["replay", str(path)])
    assert intact.exit_code == 0, intact.output
    _damage_middle_chunk(path)
    res = CliRunner().invoke(main, ["replay", str(path)])
    assert res.exit_code == 1, res.output
    assert "lost" in res.output and "Traceback" not in res.output
    ok = CliRunner().invoke(main, ["replay", str(path), "--allow-loss"])
    assert ok.exit_code == 0, ok.output
    assert "lost" in ok.output
