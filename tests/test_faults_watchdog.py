"""Faults on the CAN link: the watchdog judges liveness by receive time, rejects and counts
frames stamped in the future or jumping ahead, and stops on the chair's own fault reports."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

from ladjax.io.can import ChairLink, virtual_bus
from ladjax.io.can.codec import NODE_STATES, encode
from ladjax.io.clock import ManualClock


@pytest.fixture
def buses():
    ch = f"faults-{uuid.uuid4().hex}"
    a, b = virtual_bus(ch), virtual_bus(ch)
    yield a, b
    a.shutdown()
    b.shutdown()


def _run(link, chair, clock, until, t0=0.0, hb_until=None, extra=None, counter=None, base=0.0):
    """Tick the link at 100 Hz from ``t0`` to ``until``; the chair sends a genuine heartbeat
    (stamped now) every 20 ms while ``t < hb_until``; ``extra(t)`` may send more frames.
    Returns ``[(t, command sent)]``."""
    counter = counter if counter is not None else [0]
    sent = []
    for i in range(round(t0 * 100) + 1, round(until * 100) + 1):
        t = i * 0.01
        clock.set(t)
        if (hb_until is None or t < hb_until) and i % 2 == 0:
            counter[0] = (counter[0] + 1) & 0xF
            chair.send(
                encode("ChairHeartbeat", {"ChairHB_State": NODE_STATES["ok"]}, counter[0], base + t)
            )
        if extra is not None:
            extra(t, counter)
        link.set_command([0.5, 0.0], t)
        sent.append((t, link.tick().copy()))
    return sent


def test_item3_a_future_stamped_heartbeat_is_rejected_and_does_not_blind_the_watchdog(buses):
    host, chair = buses
    clock = ManualClock(0.0)
    link = ChairLink(host, clock)

    def future(t, counter):
        if abs(t - 0.5) < 1e-9:  # one heartbeat stamped 5 s ahead
            counter[0] = (counter[0] + 1) & 0xF
            chair.send(encode("ChairHeartbeat", {"ChairHB_State": 1}, counter[0], t + 5.0))

    sent = _run(link, chair, clock, until=1.5, hb_until=1.0, extra=future)
    assert link.rx.stats.future == 1
    # the genuine heartbeats after it were used, not thrown away as late
    assert link.rx.stats.late == 0
    assert [f.kind for f in link.faults] == ["heartbeat_lost"]
    first_zero = next(t for t, cmd in sent if not cmd.any())
    # the last genuine heartbeat arrived at 0.98 s: stopped within the 100 ms timeout + a tick
    assert (
        0.98 + link.heartbeat_timeout - 1e-9 < first_zero <= 0.98 + link.heartbeat_timeout + 0.011
    )


def test_item3_a_jumping_timestamp_is_rejected_and_counted(buses):
    """On a bus with a clock of its own (epoch stamps), one frame whose stamp jumps 5 s
    ahead is rejected and counted, and does not make the genuine frames after it late."""
    host, chair = buses
    clock = ManualClock(0.0)
    link = ChairLink(host, clock)
    base = 1.7e9

    def jump(t, counter):
        for when, ahead, v in ((0.5, 0.0, 0.4), (0.52, 5.0, 9.0), (0.54, 0.0, 0.3)):
            if abs(t - when) < 1e-9:
                chair.send(
                    encode("Odometry", {"Odom_Linear": v}, round(when * 100), base + t + ahead)
                )

    _run(link, chair, clock, until=0.6, extra=jump, base=base)
    assert link.rx.stats.jump == 1
    assert link.rx.stats.late == 0
    assert link.odometry is not None and link.odometry.velocity[0] == pytest.approx(0.3, abs=1e-3)
    assert not link.faults


def test_item3_liveness_is_judged_by_receive_time(buses):
    """A heartbeat stamped slightly early (within the late limit) still counts as alive from
    when it arrived: the timeout runs from the last arrival."""
    host, chair = buses
    clock = ManualClock(0.0)
    link = ChairLink(host, clock)
    _run(link, chair, clock, until=0.5, hb_until=0.3)
    assert link.faults and link.faults[0].kind == "heartbeat_lost"
    # the last heartbeat (stamped and received at 0.28 s): the stop came 0.1 s after it
    assert 0.38 - 1e-9 <= link.faults[0].time <= 0.39 + 1e-9


@pytest.mark.parametrize(
    "frame",
    [
        ("ChairHeartbeat", {"ChairHB_State": NODE_STATES["fault"]}),
        ("Odometry", {"Odom_Linear": 0.5, "Odom_Fault": 1.0}),
    ],
    ids=["heartbeat-fault-state", "odometry-fault-flag"],
)
def test_item4_the_chairs_fault_reports_stop_the_session(buses, frame):
    host, chair = buses
    clock = ManualClock(0.0)
    link = ChairLink(host, clock)
    name, signals = frame

    def report(t, counter):
        if abs(t - 0.3) < 1e-9:
            counter[0] = (counter[0] + 1) & 0xF
            chair.send(encode(name, signals, counter[0] if name == "ChairHeartbeat" else 3, t))

    sent = _run(link, chair, clock, until=0.5, extra=report)
    assert [f.kind for f in link.faults] == ["chair_fault"]
    assert link.faults[0].time == pytest.approx(0.3, abs=1e-9)
    after = [cmd for t, cmd in sent if t >= 0.3 - 1e-9]
    assert after and all(not np.any(cmd) for cmd in after)
