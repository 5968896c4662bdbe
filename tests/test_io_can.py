"""Chair CAN frames over python-can's virtual bus, discard counting, watchdogs, log import."""

from __future__ import annotations

import uuid

import can
import numpy as np
import pytest

from ladjax.io.can import (
    ChairLink,
    RxFilter,
    SimChair,
    database,
    decode,
    encode,
    virtual_bus,
)
from ladjax.io.can.codec import CanFrameError
from ladjax.io.clock import ManualClock


@pytest.fixture
def buses():
    ch = f"test-{uuid.uuid4().hex}"
    a, b = virtual_bus(ch), virtual_bus(ch)
    yield a, b
    a.shutdown()
    b.shutdown()


def test_dbc_defines_the_chair_frames():
    names = {m.name for m in database().messages}
    assert {"VelocityCommand", "Odometry", "ChairHeartbeat", "HostHeartbeat", "EStop"} <= names


@pytest.mark.parametrize("v, w", [(0.0, 0.0), (0.5, -0.15), (-0.3, 0.5), (1.999, -2.999)])
def test_round_trip_over_the_virtual_bus(buses, v, w):
    a, b = buses
    a.send(encode("VelocityCommand", {"Cmd_Linear": v, "Cmd_Angular": w}, 7, timestamp=3.25))
    msg = b.recv(timeout=1.0)
    d = decode(msg)
    assert d.name == "VelocityCommand" and d.counter == 7 and d.timestamp == 3.25
    assert d.signals["Cmd_Linear"] == pytest.approx(v, abs=5e-4)
    assert d.signals["Cmd_Angular"] == pytest.approx(w, abs=5e-4)


def test_out_of_range_commands_clamp():
    d = decode(encode("VelocityCommand", {"Cmd_Linear": 50.0, "Cmd_Angular": -50.0}, 0))
    assert d.signals["Cmd_Linear"] == pytest.approx(2.0)
    assert d.signals["Cmd_Angular"] == pytest.approx(-3.0)


def _msg(**kw):
    m = encode("Odometry", {"Odom_Linear": 0.2}, kw.pop("counter", 0), kw.pop("t", 0.0))
    for k, v in kw.items():
        setattr(m, k, v)
    return m


def test_garbage_frames_are_rejected_with_a_reason():
    good = _msg()
    bad_sum = can.Message(
        arbitration_id=good.arbitration_id,
        data=bytes(good.data[:-1]) + b"\x00",
        is_extended_id=False,
    )
    with pytest.raises(CanFrameError) as e:
        decode(bad_sum)
    assert e.value.kind == "bad_checksum"
    with pytest.raises(CanFrameError) as e:
        decode(can.Message(arbitration_id=0x123, data=b"\x00", is_extended_id=False))
    assert e.value.kind == "unknown_id"
    with pytest.raises(CanFrameError) as e:
        decode(
            can.Message(
                arbitration_id=good.arbitration_id, data=good.data[:3], is_extended_id=False
            )
        )
    assert e.value.kind == "bad_length"


def test_rx_filter_counts_duplicates_late_drops_and_garbage():
    f = RxFilter(max_age=0.1)
    assert f.accept(_msg(counter=1, t=1.00), now=1.00) is not None
    assert f.accept(_msg(counter=1, t=1.00), now=1.01) is None  # duplicate
    assert f.accept(_msg(counter=4, t=1.02), now=1.02) is not None  # 2 and 3 dropped
    assert f.accept(_msg(counter=5, t=1.01), now=1.03) is None  # older than the last: late
    assert f.accept(_msg(counter=6, t=1.03), now=1.20) is None  # too old on arrival: late
    assert f.accept(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False), 1.2) is None
    s = f.stats
    assert (s.ok, s.duplicate, s.dropped, s.late, s.unknown_id) == (2, 1, 2, 2, 1)
    assert s.discarded == 4


def _pair(clock, buses, **kw):
    a, b = buses
    return ChairLink(a, clock, **kw), SimChair(b, clock)


def test_link_drives_the_chair_and_reads_odometry(buses):
    c = ManualClock(10.0)
    link, chair = _pair(c, buses)
    for _ in range(200):
        c.advance(0.01)
        link.set_command([0.4, -0.2], c.now())
        link.tick()
        chair.tick()
    assert not link.faults
    np.testing.assert_allclose(chair.velocity, [0.4, -0.2], atol=1e-3)
    np.testing.assert_allclose(link.odometry.velocity, [0.4, -0.2], atol=2e-3)
    assert link.rx.stats.discarded == 0 and link.rx.stats.ok > 100


def test_stale_command_sends_zero_within_one_control_period(buses):
    c = ManualClock(0.0)
    link, chair = _pair(c, buses)
    period = 0.01
    sent = []
    for i in range(1, 40):
        c.set(i * period)
        chair.tick()
        if i <= 10:  # the command source stops at t = 0.10 s
            link.set_command([0.5, 0.0], c.now())
        sent.append((c.now(), link.tick().copy()))
    t_expire = 0.10 + link.command_timeout
    first_zero = next(t for t, cmd in sent if t > 0.10 and not cmd.any())
    assert t_expire < first_zero <= t_expire + period + 1e-9
    assert all(cmd[0] == 0.5 for t, cmd in sent if t <= t_expire)
    assert [f.kind for f in link.faults] == ["command_timeout"]
    # latched: a fresh command after the fault does not restart the chair
    link.set_command([0.5, 0.0], c.now())
    assert not link.tick().any()


def test_lost_heartbeat_stops_the_chair(buses):
    c = ManualClock(0.0)
    link, chair = _pair(c, buses)
    chair.silent_after = 0.3
    sent = []
    for i in range(1, 60):
        c.set(i * 0.01)
        chair.tick()
        link.set_command([0.3, 0.1], c.now())
        sent.append((c.now(), link.tick().copy()))
        if not link.faults:
            last_hb = link._t_chair_hb
    assert [f.kind for f in link.faults] == ["heartbeat_lost"]
    assert 0.25 < last_hb < 0.3
    first_zero = next(t for t, cmd in sent if not cmd.any())
    assert last_hb + link.heartbeat_timeout < first_zero <= last_hb + link.heartbeat_timeout + 0.011


def test_chair_watchdog_stops_without_commands(buses):
    c = ManualClock(0.0)
    link, chair = _pair(c, buses)
    for i in range(1, 100):
        c.set(i * 0.01)
        chair.tick()
        if i < 50:
            link.set_command([0.5, 0.0], c.now())
            link.tick()
    assert chair.watchdog_stop
    assert chair.target[0] == 0.5  # the last command is remembered but not obeyed
    assert chair.velocity[0] < 0.5  # braking at the acceleration limit
    for i in range(100, 200):
        c.set(i * 0.01)
        chair.tick()
    assert chair.velocity[0] == 0.0


def test_estop_latches_on_the_chair(buses):
    c = ManualClock(0.0)
    link, chair = _pair(c, buses)
    link.fault("operator", "test")
    for i in range(1, 30):
        c.set(i * 0.01)
        chair.tick()
    assert chair.estop
    assert link.faults[0].kind == "operator"


def test_garbage_on_the_bus_is_discarded_and_counted(buses):
    a, b = buses
    c = ManualClock(0.0)
    link, chair = ChairLink(a, c), SimChair(b, c)
    for i in range(1, 50):
        c.set(i * 0.01)
        chair.tick()
        if i % 10 == 0:
            b.send(
                can.Message(
                    arbitration_id=0x180, data=b"\xff" * 7, is_extended_id=False, timestamp=c.now()
                )
            )
            b.send(
                can.Message(
                    arbitration_id=0x555, data=b"\x01", is_extended_id=False, timestamp=c.now()
                )
            )
        link.set_command([0.2, 0.0], c.now())
        link.tick()
    assert not link.faults
    assert link.rx.stats.bad_checksum == 4 and link.rx.stats.unknown_id == 4


ASC = """date Sat Dec 12 12:00:00.000 pm 2026
base hex  timestamps absolute
no internal events logged
Begin Triggerblock Sat Dec 12 12:00:00.000 pm 2026
   0.000000 1  180             Rx   d 7 {odo0}
   0.050000 1  100             Tx   d 6 {cmd0}
   0.100000 1  180             Rx   d 7 {odo1}
   0.110000 1  180             Rx   d 7 {odo1}
   0.150000 1  180             Rx   d 7 00 00 00 00 00 00 00
End TriggerBlock
"""


def _hex(m):
    return " ".join(f"{b:02X}" for b in m.data)


def test_import_golden_asc_and_candump_logs(tmp_path):
    from ladjax.io.record import compile_demonstration, import_can_log, read_recording

    odo0 = encode("Odometry", {"Odom_Linear": 0.25, "Odom_Angular": -0.1}, 0)
    odo1 = encode("Odometry", {"Odom_Linear": 0.3, "Odom_Angular": -0.1}, 1)
    cmd0 = encode("VelocityCommand", {"Cmd_Linear": 0.3, "Cmd_Angular": -0.1}, 0)
    asc = tmp_path / "golden.asc"
    asc.write_text(ASC.format(odo0=_hex(odo0), odo1=_hex(odo1), cmd0=_hex(cmd0)))
    counts = import_can_log(asc, tmp_path / "asc.mcap")
    assert counts["frames"] == 5 and counts["accepted"] == 3
    assert counts["discarded_duplicate"] == 1 and counts["discarded_bad_checksum"] == 1
    rec = read_recording(tmp_path / "asc.mcap")
    assert not rec.truncated
    v = [p["velocity"] for _, p in rec["/chair/odometry"]]
    np.testing.assert_allclose(v, [[0.25, -0.1], [0.3, -0.1]], atol=1e-3)
    demo = compile_demonstration(rec, source="raw")
    assert demo.meta["laser"] == "absent" and demo.n_steps == 2

    dump = tmp_path / "golden.log"
    lines = [
        f"(1700000000.000000) vcan0 180#{bytes(odo0.data).hex().upper()}",
        f"(1700000000.020000) vcan0 100#{bytes(cmd0.data).hex().upper()}",
        "(1700000000.040000) vcan0 555#0102",
    ]
    dump.write_text("\n".join(lines) + "\n")
    counts = import_can_log(dump, tmp_path / "dump.mcap")
    assert counts["frames"] == 3 and counts["accepted"] == 2 and counts["discarded_unknown_id"] == 1


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@given(st.floats(-2, 2), st.floats(-3, 3), st.integers(0, 15), st.booleans(), st.booleans())
@settings(max_examples=100, deadline=None)
def test_fast_packing_matches_cantools(v, w, counter, estop, wd):
    db = database()
    m = encode(
        "Odometry",
        {
            "Odom_Linear": v,
            "Odom_Angular": w,
            "Odom_EStop": float(estop),
            "Odom_WatchdogStop": float(wd),
        },
        counter,
    )
    ref = db.get_message_by_name("Odometry").decode(m.data, decode_choices=False)
    assert ref["Odom_Counter"] == counter and ref["Odom_EStop"] == int(estop)
    assert ref["Odom_Linear"] == pytest.approx(v, abs=5e-4)
    assert ref["Odom_Angular"] == pytest.approx(w, abs=5e-4)
    d = decode(m)
    assert d.signals["Odom_Linear"] == pytest.approx(ref["Odom_Linear"], abs=1e-12)
    cm = db.get_message_by_name("VelocityCommand")
    raw = cm.encode(
        {
            "Cmd_Linear": round(v, 3),
            "Cmd_Angular": round(w, 3),
            "Cmd_Counter": counter,
            "Cmd_Checksum": 0,
        }
    )
    ours = encode(
        "VelocityCommand", {"Cmd_Linear": round(v, 3), "Cmd_Angular": round(w, 3)}, counter
    )
    assert bytes(ours.data[:-1]) == bytes(raw[:-1])


def test_import_blf_log(tmp_path):
    from ladjax.io.record import import_can_log

    path = tmp_path / "golden.blf"
    w = can.BLFWriter(str(path))
    for k in range(10):
        w.on_message_received(
            encode("Odometry", {"Odom_Linear": 0.01 * k}, k, timestamp=1.7e9 + 0.02 * k)
        )
    w.on_message_received(
        can.Message(
            arbitration_id=0x180, data=b"\x00" * 7, is_extended_id=False, timestamp=1.7e9 + 0.5
        )
    )
    w.stop()
    counts = import_can_log(path, tmp_path / "blf.mcap")
    assert counts["frames"] == 11 and counts["accepted"] == 10
    assert counts["discarded_bad_checksum"] == 1


def test_cli_record_imports_a_can_log(tmp_path):
    from click.testing import CliRunner

    from ladjax.cli import main

    log = tmp_path / "x.log"
    odo = encode("Odometry", {"Odom_Linear": 0.25}, 0)
    log.write_text(f"(1700000000.000000) can0 180#{bytes(odo.data).hex().upper()}\n")
    r = CliRunner().invoke(
        main, ["record", "--from-can-log", str(log), "--out", str(tmp_path / "x.mcap")]
    )
    assert r.exit_code == 0, r.output
    assert "1 frames (1 valid)" in r.output


def test_rx_filter_puts_a_bus_clock_of_its_own_on_the_session_clock():
    # SocketCAN stamps frames with the kernel's epoch time; the session clock counts from boot.
    epoch = 1.7e9
    f = RxFilter(max_age=0.1)
    d = f.accept(_msg(counter=1, t=epoch), now=5.0)
    assert d.timestamp == pytest.approx(5.0, abs=1e-6)
    d = f.accept(_msg(counter=2, t=epoch + 0.02), now=5.025)  # 5 ms in transit
    assert d.timestamp == pytest.approx(5.02, abs=1e-4)
    assert f.accept(_msg(counter=3, t=epoch + 0.04), now=5.34) is None  # queued 0.3 s: late
    # a frame that arrives sooner after its stamp than any before lowers the offset
    d = f.accept(_msg(counter=4, t=epoch + 0.36), now=5.3595)
    assert d.timestamp == pytest.approx(5.3595, abs=1e-6)
    assert (f.stats.ok, f.stats.late) == (3, 1)
    # the offset may rise by `drift` a second only: after a 10 s silence of the bus a burst
    # of frames queued all that time is still late
    assert f.accept(_msg(counter=5, t=epoch + 0.38), now=15.4) is None
    # a frame stamped NaN is refused: as the first it would have made every age NaN, so no
    # heartbeat could ever be missed
    n = RxFilter(max_age=0.1)
    assert n.accept(_msg(counter=1, t=float("nan")), now=5.0) is None
    assert n.offset is None and n.stats.bad_timestamp == 1 and n.stats.discarded == 1
    assert n.accept(_msg(counter=2, t=epoch), now=5.0).timestamp == pytest.approx(5.0)
    # a bus on the clock's own time base keeps its timestamps
    g = RxFilter(max_age=0.1)
    assert g.accept(_msg(counter=1, t=5.0), now=5.01).timestamp == 5.0 and g.offset == 0.0


def test_heartbeat_loss_is_detected_on_a_bus_that_stamps_epoch_time():
    ch = f"epoch-{uuid.uuid4().hex}"
    # preserve_timestamps=False: the virtual bus stamps time.time() on send, as a real one would
    host, chair = (virtual_bus(ch, preserve_timestamps=False) for _ in range(2))
    try:
        clock = ManualClock(100.0)
        link = ChairLink(host, clock)
        link.set_command([0.5, 0.0], clock.now())
        chair.send(encode("ChairHeartbeat", {"ChairHB_State": 1}, 0))
        chair.send(encode("Odometry", {"Odom_Linear": 0.5}, 0))
        assert link.tick()[0] == pytest.approx(0.5) and not link.faults
        assert link.odometry.time == pytest.approx(100.0, abs=0.05)  # on the session clock
        for k in range(1, 20):  # the chair goes silent
            clock.set(100.0 + 0.01 * k)
            link.set_command([0.5, 0.0], clock.now())
            sent = link.tick()
        assert [f.kind for f in link.faults] == ["heartbeat_lost"]
        assert np.all(sent == 0.0)
    finally:
        host.shutdown()
        chair.shutdown()


def test_a_malformed_command_is_refused_naming_the_field(buses):
    link = ChairLink(buses[0], ManualClock(0.0))
    with pytest.raises(ValueError, match=r"command: expected shape \(2,\) \(u_x \[m/s\]"):
        link.set_command([0.1, 0.2, 0.3], 0.0)
