"""Every backend option of ``ladjax run/record``: the FTDI Falcon through real pyftdi over a
fake pyusb stack, a chair on a python-can virtual bus (and its CAN log, both ways), replayed
devices, and missing extras (exit 1, one line, no traceback)."""

import json
import sys
import threading
import time
import uuid

import numpy as np
import pytest
from click.testing import CliRunner

from ladjax.cli import main
from ladjax.io.can_log import read_frames, write_can_log

pytest.importorskip("pyftdi")

import fake_usb_falcon as fake


def _json(output: str) -> dict:
    return json.loads(output[output.index("{") :])


def test_ftdi_falcons_through_pyftdi_and_a_fake_usb_stack(tmp_path, monkeypatch):
    firmware = tmp_path / "falcon.bin"
    firmware.write_bytes(bytes(range(256)) * 3)
    units = [fake.FakeFalcon("FALC0001", 1), fake.FakeFalcon("FALC0002", 2)]
    fake.install(monkeypatch, units)
    r = CliRunner().invoke(
        main,
        ["run", "--falcon", "ftdi", "--firmware", str(firmware), "--duration", "1.0", "--json"],
    )
    assert r.exit_code == 0, r.output
    s = _json(r.output)
    assert s["realtime"] is True  # real devices: wall-clock loops by default
    for unit in units:  # each got the whole image, then ran the firmware on our frames
        assert bytes(unit.uploaded) == firmware.read_bytes() and unit.running
        assert unit.frames_in > 0
    for name, unit in zip(("user", "demonstrator"), units, strict=True):
        # every answer decoded (how many fit in 1 s depends on the machine's load)
        dev = s["devices"][name]
        assert 0 < dev["frames_ok"] <= unit.frames_in and dev["frames_bad"] == 0


def test_ftdi_serial_selects_one_unit_and_sim_the_other(tmp_path, monkeypatch):
    firmware = tmp_path / "falcon.bin"
    firmware.write_bytes(b"\x01\x02" * 100)
    units = [fake.FakeFalcon("FALC0001", 1), fake.FakeFalcon("FALC0002", 2)]
    fake.install(monkeypatch, units)
    r = CliRunner().invoke(
        main,
        [
            "run",
            "--user-falcon", "ftdi:FALC0002",
            "--demonstrator-falcon", "sim",
            "--firmware", str(firmware),
            "--duration", "0.5",
            "--json",
        ],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    assert not units[0].uploaded and units[1].running
    r = CliRunner().invoke(
        main, ["run", "--falcon", "ftdi:NOSUCH", "--firmware", str(firmware), "--duration", "0.2"]
    )
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert "Error:" in r.output and len(r.output.strip().splitlines()) == 1


class _Chair(threading.Thread):
    """The simulated chair on a virtual bus channel, on the wall clock (the "real" chair)."""

    def __init__(self, channel: str) -> None:
        super().__init__(daemon=True)
        from ladjax.io.can import SimChair, virtual_bus
        from ladjax.io.clock import MonotonicClock

        self.chair = SimChair(virtual_bus(channel), MonotonicClock())
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            self.chair.tick()
            time.sleep(0.005)
        self.chair.bus.shutdown()


def test_can_interface_channel_and_can_log_round_trip(tmp_path):
    channel = f"test-{uuid.uuid4().hex[:8]}"
    chair = _Chair(channel)
    chair.start()
    log = tmp_path / "chair.log"
    rec = tmp_path / "s.mcap"
    try:
        r = CliRunner().invoke(
            main,
            [
                "record", "--out", str(rec),
                "--can", f"virtual:{channel}",
                "--bitrate", "500000",
                "--can-log", str(log),
                "--duration", "1.0",
            ],
        )  # fmt: skip
    finally:
        chair.stop.set()
        chair.join()
    assert r.exit_code == 0, r.output
    # the chair's frames came in over the interface (a shared, loaded test machine may stall
    # the loop long enough for the watchdog to stop the chair: that is the watchdog's job)
    rx_ok = int(r.output.split("CAN rx: ")[1].split(" ok")[0])
    assert rx_ok > 0
    frames = read_frames(log)
    ids = {m.arbitration_id for m in frames}
    assert {0x100, 0x702} <= ids and {0x180, 0x701} <= ids  # sent and received
    # the log reads back for replay, and equals what the recording saw on the bus
    from ladjax.io.record import read_recording

    seen = read_recording(rec)
    wire = [(p["id"], p["data"]) for _, p in seen["/can/tx"] + seen["/can/rx"]]
    logged = [(m.arbitration_id, bytes(m.data).hex()) for m in frames]
    assert sorted(wire) == sorted(logged)
    r = CliRunner().invoke(main, ["replay", str(log), "--npz", str(tmp_path / "c.npz")])
    assert r.exit_code == 0, r.output and "compiled" in r.output


@pytest.mark.parametrize("t0", [0.5, 1_766_650_000.0], ids=["session_clock", "wall_clock"])
@pytest.mark.parametrize("suffix", ["log", "blf", "asc"])
def test_can_log_round_trip_is_exact(tmp_path, suffix, t0):
    """Frames exactly; times to the microsecond: candump absolute, BLF absolute for
    wall-clock times (it stores the start as a calendar date, so times before 1980, a
    session clock, come back relative to that start, the first frame's millisecond), ASC
    relative to the first frame."""
    from ladjax.io.can import encode

    rng = np.random.default_rng(1)
    stamps = np.round(t0 + np.cumsum(rng.uniform(1e-4, 2e-2, 300)), 6)
    names = ["VelocityCommand", "HostHeartbeat", "EStop"]
    sigs = [
        {"Cmd_Linear": 0.3, "Cmd_Angular": -0.1},
        {"HostHB_State": 1},
        {"EStop_Reason": 2},
    ]
    frames = [
        encode(names[i % 3], sigs[i % 3], i % 16, timestamp=float(t)) for i, t in enumerate(stamps)
    ]
    path = tmp_path / f"x.{suffix}"
    assert write_can_log(frames, path) == len(frames)
    back = read_frames(path)
    assert [(m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) for m in back] == [
        (m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) for m in frames
    ]
    got = np.array([m.timestamp for m in back])
    if suffix == "blf" and t0 < 315_532_800:  # before 1980-01-01: from the start's date,
        # which BLF keeps to the millisecond; the spacing stays exact
        start = stamps[0] - got[0]
        assert 0 <= got[0] < 1e-3 and start == pytest.approx(np.floor(stamps[0] * 1e3) / 1e3)
        got = got + start
    elif suffix == "asc":
        got, stamps = got - got[0], stamps - stamps[0]
    np.testing.assert_array_equal(np.round(got, 6), np.round(stamps, 6))
    with pytest.raises(FileExistsError):
        write_can_log(frames, path)


def test_replayed_devices_from_a_recording(tmp_path):
    rec = tmp_path / "first.mcap"
    r = CliRunner().invoke(main, ["record", "--out", str(rec), "--duration", "1.0"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(
        main, ["run", "--falcon", f"replay:{rec}", "--duration", "0.8", "--json"]
    )
    assert r.exit_code == 0, r.output
    s = _json(r.output)
    assert s["realtime"] is False and s["devices"]["user"]["frames_ok"] > 0
    r = CliRunner().invoke(main, ["run", "--falcon", "replay:/no/such.mcap"])
    assert r.exit_code == 2 and "no such recording" in r.output
    # replay --live: the recorded devices drive a whole session (same backend options)
    r = CliRunner().invoke(main, ["replay", str(rec), "--live"])
    assert r.exit_code == 0, r.output
    user = [ln for ln in r.output.splitlines() if ln.startswith("user:")]
    assert user and int(user[0].split()[1]) > 0


def test_replay_live_sends_a_can_log_with_its_timestamps(tmp_path):
    from ladjax.io.can import encode, virtual_bus

    stamps = 1000.0 + np.round(np.cumsum(np.full(50, 0.004)), 6)
    frames = [
        encode("VelocityCommand", {"Cmd_Linear": 0.01 * i, "Cmd_Angular": 0.0}, i % 16, float(t))
        for i, t in enumerate(stamps)
    ]
    log = tmp_path / "cmds.log"  # candump keeps absolute times (see the round trip above)
    write_can_log(frames, log)
    channel = f"test-{uuid.uuid4().hex[:8]}"
    listener = virtual_bus(channel)
    try:
        r = CliRunner().invoke(main, ["replay", str(log), "--live", "--can", f"virtual:{channel}"])
        assert r.exit_code == 0, r.output
        got = []
        while (m := listener.recv(timeout=0.5)) is not None:
            got.append(m)
    finally:
        listener.shutdown()
    assert [(m.arbitration_id, bytes(m.data)) for m in got] == [
        (m.arbitration_id, bytes(m.data)) for m in frames
    ]
    np.testing.assert_array_equal(np.round([m.timestamp for m in got], 6), stamps)
    r = CliRunner().invoke(main, ["replay", str(log), "--live"])
    assert r.exit_code == 2 and "give its channel" in r.output


@pytest.mark.parametrize(
    ("args", "module", "fix"),
    [
        (["--falcon", "ftdi", "--firmware", __file__], "pyftdi", "pip install 'ladjax[falcon]'"),
        (["--user-device", "joystick"], "pygame", "pip install 'ladjax[joystick]'"),
        (["--can", "socketcan:can0"], "can", "pip install 'ladjax[io]'"),
    ],
)
def test_missing_extra_is_one_line_and_exit_1(monkeypatch, args, module, fix):
    for name in list(sys.modules):
        if name == module or name.startswith(module + "."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, module, None)  # import fails as if not installed
    r = CliRunner().invoke(main, ["run", "--duration", "0.1", *args])
    assert r.exit_code == 1, r.output
    assert fix in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1


def test_bad_backend_values_name_the_option():
    for args, word in (
        (["--falcon", "usb"], "--falcon"),
        (["--can", "nosuchbus:0"], "--can"),
        (["--falcon", "ftdi"], "--firmware"),
    ):
        r = CliRunner().invoke(main, ["run", "--duration", "0.1", *args])
        assert r.exit_code == 2 and word in r.output and "Traceback" not in r.output
