"""Data integrity: a recording is never destroyed, and a damaged one loses only its damage.

Writes a recording, shows that a second recorder refuses to overwrite it (and that with
``overwrite=True`` the old file survives until the new one is finished), then flips 32 bytes
inside one chunk of it and reads it back: the damaged chunk is skipped, every chunk after it
is read, and what was lost is counted. Files go to examples/output/.

    python examples/io_recovery.py
"""

from __future__ import annotations

import os
import struct

from ladjax.io.mcap_read import read_recording
from ladjax.io.mcap_write import Recorder

OUT = os.path.join(os.path.dirname(__file__), "output")
N = 3000


def write(path: str, overwrite: bool) -> Recorder:
    rec = Recorder(path, {"example": "io_recovery"}, chunk_size=8192, overwrite=overwrite)
    for k in range(N):
        rec.write("/laser", 0.1 * k, {"k": k, "ranges": [2.0 + 1e-3 * (k % 100)] * 15})
    return rec


def chunks(data: bytes) -> list[tuple[int, int]]:
    """``(offset, length)`` of the top-level chunk records (opcode 0x06) of an MCAP file."""
    out, pos = [], 8
    while pos + 9 <= len(data) and data[pos] != 0x02:  # up to the footer
        length = struct.unpack_from("<Q", data, pos + 1)[0]
        if data[pos] == 0x06:
            out.append((pos, length))
        pos += 9 + length
    return out


def main() -> None:
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "io_recovery.mcap")
    write(path, overwrite=True).close()
    try:
        Recorder(path)
    except FileExistsError as err:
        print(f"refused: {err}")
    rec = write(path, overwrite=True)  # not closed yet: the old file is untouched
    print(f"while recording, {path} still holds {len(read_recording(path)['/laser'])} messages")
    rec.close()

    data = bytearray(open(path, "rb").read())
    found = chunks(bytes(data))
    pos, length = found[len(found) // 2]
    mid = pos + 9 + length // 2
    data[mid : mid + 32] = bytes(b ^ 0xFF for b in data[mid : mid + 32])
    damaged = os.path.join(OUT, "io_recovery_damaged.mcap")
    with open(damaged, "wb") as f:
        f.write(bytes(data))
    got = read_recording(damaged)
    ks = [p["k"] for _, p in got["/laser"]]
    print(f"damaged chunk {len(found) // 2} of {len(found)}: read {len(ks)} of {N} messages")
    print(f"  last message read: k = {ks[-1]} (the chunks after the damage are kept)")
    print(f"  {got.loss_report()}")


if __name__ == "__main__":
    main()
