"""SIGTERM and SIGHUP take the SIGINT safe-stop path: e-stop and zero velocity first, the
fault recorded, the recording finished."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import can
import pytest

from ladjax.io.can.codec import decode
from ladjax.io.record import read_recording


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_item2_a_terminated_session_stops_the_chair_and_finishes_its_file(tmp_path, sig):
    out = tmp_path / "s.mcap"
    env = {**os.environ, "PYTHONPATH": os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "ladjax.cli",
            "run",
            "--realtime",
            "--duration",
            "120",
            "--record",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
    )
    try:
        deadline = time.monotonic() + 240
        # wait until the control loop is running: the recording grows past its header
        while time.monotonic() < deadline:
            sizes = [f.stat().st_size for f in tmp_path.iterdir()]
            if sizes and max(sizes) > 30_000:
                break
            assert proc.poll() is None, proc.stdout.read().decode()
            time.sleep(0.2)
        time.sleep(1.0)
        proc.send_signal(sig)
        output = proc.communicate(timeout=60)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + sig, output
    assert "Traceback" not in output
    rec = read_recording(out)
    assert not rec.truncated  # the footer was written
    faults = rec.faults()
    assert faults and signal.Signals(sig).name in faults[0]["detail"]
    velocity = []
    for _, p in rec["/can/tx"]:
        msg = can.Message(
            arbitration_id=p["id"], data=bytes.fromhex(p["data"]), is_extended_id=False
        )
        d = decode(msg)
        if d.name == "VelocityCommand":
            velocity.append((d.signals["Cmd_Linear"], d.signals["Cmd_Angular"]))
    assert velocity and velocity[-1] == (0.0, 0.0)
    estops = [p for _, p in rec["/can/tx"] if p["id"] == _estop_id()]
    assert estops
    assert rec.summary() is not None


def _estop_id() -> int:
    from ladjax.io.can.codec import database

    return database().get_message_by_name("EStop").frame_id
