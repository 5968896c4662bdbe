"""Falcon codec, kinematics and device backends (simulated, FTDI error paths, joystick, replay)."""

from __future__ import annotations

import os
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ladjax.io.clock import ManualClock
from ladjax.io.falcon import codec
from ladjax.io.falcon.codec import FrameError, FrameParser
from ladjax.io.falcon.device import DeviceLost, DeviceUnavailable, FalconDevice
from ladjax.io.falcon.fast import FastKinematics
from ladjax.io.falcon.ftdi import FALCON_PRODUCT, FALCON_VENDOR, FtdiTransport
from ladjax.io.falcon.kinematics import (
    DEFAULT_GEOMETRY,
    FalconGeometry,
    force_to_torque,
    forward_kinematics,
    ik_jacobian,
    inverse_kinematics,
    torque_to_force,
)
from ladjax.io.falcon.replay import ReplayDevice
from ladjax.io.falcon.sim import LinkFaults, ScriptedHand, SimFirmware
from ladjax.io.joystick import JoystickDevice

int16 = st.integers(-0x8000, 0x7FFF)
G = DEFAULT_GEOMETRY
W = 0.05  # test inside the workspace cube, away from its faces
coord = st.floats(-W, W, allow_nan=False)

# ---------------------------------------------------------------- codec


@given(st.tuples(int16, int16, int16), st.integers(0, 15), st.integers(0, 7))
def test_device_frame_round_trip(enc, buttons, homed):
    f = codec.encode_device_frame(enc, buttons, homed)
    assert len(f) == 16 and f[0] == 0x3C and f[15] == 0x3E and f[14] == 0x41
    assert all(0x41 <= b <= 0x50 for b in f[1:13])
    d = codec.decode_device_frame(f)
    assert d == codec.DeviceFrame(enc, buttons, homed)


@given(st.tuples(int16, int16, int16), st.sampled_from([0, 2, 4, 8, 14]), st.booleans())
def test_host_frame_round_trip(cmd, leds, homing):
    d = codec.decode_host_frame(codec.encode_host_frame(cmd, leds, homing))
    assert d == codec.HostFrame(cmd, leds, homing)


def test_nibble_layout_is_least_significant_first():
    f = codec.encode_frame((0x1234, -1, 0), 0)
    assert list(f[1:5]) == [0x41 + 4, 0x41 + 3, 0x41 + 2, 0x41 + 1]
    assert list(f[5:9]) == [0x41 + 15] * 4


@pytest.mark.parametrize(
    "mutate, match",
    [
        (lambda b: b[:15], "16 bytes"),
        (lambda b: b + b"A", "16 bytes"),
        (lambda b: b"[" + b[1:], "delimiters"),
        (lambda b: b[:15] + b"]", "delimiters"),
        (lambda b: b[:14] + b"B" + b[15:], "byte 14"),
        (lambda b: b[:3] + b"\x40" + b[4:], "nibble"),
        (lambda b: b[:3] + b"Q" + b[4:], "nibble"),
        (lambda b: b[:13] + b"\x30" + b[14:], "status"),
        (lambda b: b[:13] + bytes([0x41 + 0x80]) + b[14:], "undefined bits"),
    ],
)
def test_malformed_frames_are_rejected(mutate, match):
    good = codec.encode_device_frame((1, 2, 3), 5, 7)
    with pytest.raises(FrameError, match=match):
        codec.decode_device_frame(mutate(good))


def test_encode_rejects_out_of_range():
    with pytest.raises(ValueError, match="16-bit"):
        codec.encode_frame((0x8000, 0, 0), 0)
    with pytest.raises(ValueError, match="buttons"):
        codec.encode_device_frame((0, 0, 0), 16, 0)
    with pytest.raises(ValueError, match="leds"):
        codec.encode_host_frame((0, 0, 0), leds=1)


@given(
    st.lists(st.tuples(int16, int16, int16), min_size=1, max_size=6),
    st.lists(st.binary(max_size=20), min_size=7, max_size=7),
    st.integers(1, 17),
)
@settings(max_examples=60)
def test_parser_recovers_frames_between_garbage(frames, junk, chunk):
    # garbage without '<' (0x3C) cannot start a frame, so every frame must come back
    junk = [bytes(b for b in j if b != 0x3C) for j in junk]
    stream = junk[0]
    for i, f in enumerate(frames):
        stream += codec.encode_device_frame(f, 0, 0) + junk[i + 1]
    p = FrameParser()
    out = []
    for i in range(0, len(stream), chunk):
        out += p.feed(stream[i : i + chunk])
    assert [o.encoders for o in out] == frames
    assert p.frames_ok == len(frames)
    assert p.bytes_discarded == sum(len(j) for j in junk[: len(frames) + 1])
    assert p.frames_bad == 0


def test_parser_discards_and_counts_a_corrupted_frame():
    a = codec.encode_device_frame((1, 1, 1), 0, 7)
    b = bytearray(codec.encode_device_frame((2, 2, 2), 0, 7))
    b[5] = 0x20
    c = codec.encode_device_frame((3, 3, 3), 0, 7)
    p = FrameParser()
    out = p.feed(a + bytes(b) + c)
    assert [o.encoders for o in out] == [(1, 1, 1), (3, 3, 3)]
    assert p.frames_bad == 1 and p.bytes_discarded == 16


# ---------------------------------------------------------------- kinematics


@given(coord, coord, coord)
@settings(max_examples=200, deadline=None)
def test_fast_fk_inverts_ik_over_the_workspace(x, y, z):
    k = FastKinematics(G)
    th = k.ik((x, y, z))
    assert th is not None
    p, res, ok = k.fk(th)
    assert ok and res < 1e-9
    np.testing.assert_allclose(p, (x, y, z), atol=1e-9)


@given(coord, coord, coord)
@settings(max_examples=50, deadline=None)
def test_ik_of_fk_is_identity_on_angles(x, y, z):
    k = FastKinematics(G)
    th = k.ik((x, y, z))
    th2 = k.ik(k.fk(th)[0])
    np.testing.assert_allclose(th2, th, atol=1e-9)


def test_jax_fk_inverts_ik_on_a_grid():
    grid = np.stack(np.meshgrid(*[np.linspace(-W, W, 7)] * 3), -1).reshape(-1, 3)
    theta = inverse_kinematics(G, jnp.asarray(grid))
    assert bool(jnp.all(jnp.isfinite(theta)))
    res = jax.vmap(lambda t: forward_kinematics(G, t))(theta)
    assert bool(jnp.all(res.converged))
    tol = 1e-9 if jax.config.jax_enable_x64 else 2e-5
    np.testing.assert_allclose(np.asarray(res.position), grid, atol=tol)


@given(coord, coord, coord)
@settings(max_examples=30, deadline=None)
def test_fast_and_jax_kinematics_agree(x, y, z):
    k = FastKinematics(G)
    th, jac = k.ik_jacobian((x, y, z))
    p = jnp.asarray([x, y, z])
    np.testing.assert_allclose(th, np.asarray(inverse_kinematics(G, p)), atol=1e-5)
    jj = np.asarray(ik_jacobian(G, p))
    np.testing.assert_allclose(np.asarray(jac), jj, rtol=1e-4, atol=1e-4 * np.abs(jj).max())


def test_counts_to_position_round_trip_within_encoder_resolution():
    k = FastKinematics(G)
    for p in [(0.0, 0.0, 0.0), (0.04, -0.03, 0.02), (-0.05, 0.05, -0.05)]:
        counts = k.angles_to_counts(k.ik(p))
        q, _, ok = k.fk(k.counts_to_angles(counts))
        assert ok
        # half a count is 1/4000 rad; times the arm length that is < 0.1 mm
        np.testing.assert_allclose(q, p, atol=1e-4)
    assert k.angles_to_counts(k.ik((0.0, 0.0, 0.0))) == (0, 0, 0)


@given(st.tuples(coord, coord, coord), st.tuples(*[st.floats(-30, 30)] * 3))
@settings(max_examples=60, deadline=None)
def test_torques_saturate_all_three_together(p, f):
    k = FastKinematics(G)
    cmd, scale = k.force_to_commands(p, f)
    assert max(abs(c) for c in cmd) <= G.max_command * (1 + 1e-9)
    assert 0 < scale <= 1
    # the delivered force is the requested one scaled: the direction is kept
    tau = tuple(c * G.torque_per_command for c in cmd)
    np.testing.assert_allclose(k.torque_to_force(p, tau), np.multiply(f, scale), atol=1e-6)
    if scale < 1:
        assert max(abs(c) for c in cmd) == pytest.approx(G.max_command)


def test_jax_force_map_is_jacobian_transpose():
    p = jnp.asarray([0.01, -0.02, 0.03])
    f = jnp.asarray([1.0, -2.0, 0.5])
    r = force_to_torque(G, p, f)
    assert float(r.scale) == 1.0
    np.testing.assert_allclose(np.asarray(torque_to_force(G, p, r.torque)), f, atol=1e-4)
    big = force_to_torque(G, p, 100 * f)
    assert float(jnp.max(jnp.abs(big.commands))) == pytest.approx(G.max_command, rel=1e-5)
    np.testing.assert_allclose(
        np.asarray(big.torque), 100 * float(big.scale) * np.asarray(r.torque), rtol=1e-4
    )


def test_unreachable_angles_do_not_converge():
    k = FastKinematics(G)
    _, _, ok = k.fk((3.0, 3.0, 3.0))
    assert not ok
    assert k.ik((0.0, 0.0, 0.5)) is None


# ---------------------------------------------------------------- devices


def _sim_device(clock, faults=None, hand=None, name="user"):
    hand = hand or ScriptedHand([(0.0, [0.02, -0.01, 0.0], 1)])
    return FalconDevice(SimFirmware(clock, hand, faults=faults), clock=clock, name=name)


def test_sim_device_homes_and_tracks_the_hand():
    c = ManualClock()
    dev = _sim_device(c)
    dev.open()
    assert dev.sample.homed
    for _ in range(800):
        c.advance(1e-3)
        s = dev.exchange(np.zeros(3))
    assert s.fresh and s.buttons == 1
    np.testing.assert_allclose(s.position, [0.02, -0.01, 0.0], atol=3e-4)
    np.testing.assert_allclose(s.position, dev.transport.position, atol=2e-4)
    assert dev.stats.frames_bad == dev.stats.dropped == 0


def test_device_force_reaches_the_mechanics():
    c = ManualClock()
    dev = _sim_device(c, hand=ScriptedHand([(0.0, [0.0, 0.0, 0.0], 0, 100.0)]))
    dev.open()
    for _ in range(1500):
        c.advance(1e-3)
        s = dev.exchange(np.array([0.0, 2.0, 0.0]))
    # a 2 N push against a 100 N/m hand settles 2 cm out
    assert s.position[1] == pytest.approx(0.02, abs=1e-3)


def test_isolated_bad_frames_are_discarded_and_counted():
    c = ManualClock()
    faults = LinkFaults(drop={20}, garbage={30}, corrupt={40}, duplicate={50}, late={60})
    dev = _sim_device(c, faults)
    dev.open()
    positions = []
    for _ in range(100):
        c.advance(1e-3)
        positions.append(dev.exchange(np.zeros(3)).position)
    st_ = dev.stats
    # no usable frame in the exchanges that were dropped, garbage, corrupted or late
    assert st_.dropped == 4
    assert st_.frames_bad >= 1 and st_.bytes_discarded >= 16
    assert st_.stale == 2  # the duplicate and the late frame superseded
    assert np.all(np.isfinite(positions)) and np.abs(positions).max() < 0.06


def test_vanished_device_raises_device_lost():
    c = ManualClock()
    dev = _sim_device(c, LinkFaults(vanish_after=10))
    dev.open()
    with pytest.raises(DeviceLost, match="user"):
        for _ in range(20):
            c.advance(1e-3)
            dev.exchange(np.zeros(3))


def test_homing_timeout_is_a_clear_error():
    c = ManualClock()
    dev = FalconDevice(SimFirmware(c, homing_frames=10**9), clock=c, home_timeout=0.05)
    with pytest.raises(DeviceUnavailable, match="homing"):
        dev.open()


# ---------------------------------------------------------------- FTDI backend


class FakeFtdi:
    devices: ClassVar[list] = []
    echo = True
    log: ClassVar[list] = []

    @classmethod
    def find_all(cls, ids):
        assert ids == [(FALCON_VENDOR, FALCON_PRODUCT)]
        return cls.devices

    def open(self, vendor, product, index=0, serial=None):
        self.log.append(("open", vendor, product, index))

    def __getattr__(self, name):
        def f(*a):
            self.log.append((name, *a))
            if name == "read_data":
                last = [x for x in self.log if x[0] == "write_data"][-1][1]
                return last if self.echo else b"\x00" * len(last)
            return None

        return f


def test_ftdi_backend_requires_the_users_firmware(tmp_path):
    with pytest.raises(DeviceUnavailable, match="firmware"):
        FtdiTransport(None).open()
    with pytest.raises(DeviceUnavailable, match="no such file"):
        FtdiTransport(tmp_path / "missing.bin").open()
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(DeviceUnavailable, match="empty"):
        FtdiTransport(empty).open()


def test_ftdi_backend_without_pyftdi_is_a_clear_error(tmp_path, monkeypatch):
    import builtins

    fw = tmp_path / "fw.bin"
    fw.write_bytes(b"\x01" * 10)
    real_import = builtins.__import__

    def no_pyftdi(name, *a, **k):
        if name.startswith("pyftdi"):
            raise ImportError("No module named 'pyftdi'")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pyftdi)
    with pytest.raises(DeviceUnavailable, match="pip install pyftdi"):
        FtdiTransport(fw).open()


def test_ftdi_backend_no_device_and_upload(tmp_path):
    fw = tmp_path / "fw.bin"
    image = bytes(range(256)) * 2
    fw.write_bytes(image)
    FakeFtdi.devices, FakeFtdi.log = [], []
    with pytest.raises(DeviceUnavailable, match="no Falcon found"):
        FtdiTransport(fw, ftdi_factory=FakeFtdi).open()
    FakeFtdi.devices = [object()]
    t = FtdiTransport(fw, ftdi_factory=FakeFtdi)
    t.open()
    written = b"".join(x[1] for x in FakeFtdi.log if x[0] == "write_data")
    assert written == image  # exactly the user's file, nothing else
    t.write(b"x")
    t.close()
    FakeFtdi.echo = False
    with pytest.raises(DeviceUnavailable, match="echo"):
        FtdiTransport(fw, ftdi_factory=FakeFtdi).open()
    FakeFtdi.echo = True


def test_no_firmware_ships_with_ladjax():
    import ladjax

    root = os.path.dirname(ladjax.__file__)
    for _dirpath, _, files in os.walk(root):
        for f in files:
            assert not f.lower().endswith((".bin", ".hex", ".fw", ".rom")), f


# ---------------------------------------------------------------- joystick, replay


class FakeStick:
    def __init__(self):
        self.axes = [0.0, 0.0]
        self.buttons = [0, 0, 0]

    def get_axis(self, i):
        return self.axes[i]

    def get_button(self, i):
        return self.buttons[i]

    def get_numbuttons(self):
        return len(self.buttons)


def test_joystick_maps_stick_to_grip():
    js = FakeStick()
    dev = JoystickDevice(joystick=js, clock=ManualClock(), travel=0.05)
    dev.open()
    js.axes = [0.5, -1.0]  # right half, full forward
    js.buttons = [1, 0, 1]
    s = dev.exchange(np.zeros(3))
    np.testing.assert_allclose(s.position, [0.05, -0.025, 0.0])
    assert s.buttons == 0b101
    js.axes = [0.01, 0.02]
    np.testing.assert_allclose(dev.exchange(np.zeros(3)).position, 0.0)


def test_joystick_without_pygame_is_a_clear_error(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_pygame(name, *a, **k):
        if name == "pygame":
            raise ImportError("no pygame")
        return real_import(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_pygame)
    with pytest.raises(DeviceUnavailable, match="pygame"):
        JoystickDevice().open()


def test_replay_device_plays_samples_by_time():
    from ladjax.io.falcon.device import HapticSample

    samples = [
        HapticSample(10.0 + 0.1 * i, np.array([0.001 * i, 0, 0]), (i, 0, 0), 0, True)
        for i in range(5)
    ]
    c = ManualClock(100.0)
    dev = ReplayDevice(samples, c, lost_at_end=True)
    dev.open()
    assert dev.exchange(np.zeros(3)).encoders[0] == 0
    c.advance(0.25)
    s = dev.exchange(np.zeros(3))
    assert s.encoders[0] == 2 and s.time == pytest.approx(100.2)
    assert not dev.exchange(np.zeros(3)).fresh
    c.advance(1.0)
    with pytest.raises(DeviceLost):
        dev.exchange(np.zeros(3))


def test_geometry_is_configurable():
    g = FalconGeometry(upper_arm=0.12, lower_arm=0.15)
    k = FastKinematics(g)
    th = k.ik((0.01, 0.02, -0.01))
    np.testing.assert_allclose(k.fk(th)[0], (0.01, 0.02, -0.01), atol=1e-9)


def test_jax_kinematics_in_float32_and_jitted_wrapper():
    from ladjax.io.falcon.kinematics import Kinematics

    grid = np.stack(np.meshgrid(*[np.linspace(-W, W, 5)] * 3), -1).reshape(-1, 3)
    theta = inverse_kinematics(G, jnp.asarray(grid, jnp.float32))
    assert theta.dtype == jnp.float32
    res = jax.vmap(lambda t: forward_kinematics(G, t, tol=1e-4))(theta)
    assert res.position.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(res.position)))
    np.testing.assert_allclose(np.asarray(res.position), grid, atol=5e-5)  # 0.05 mm
    k = Kinematics(G)
    fast = FastKinematics(G)
    counts = fast.angles_to_counts(fast.ik((0.03, -0.02, 0.01)))
    r = k.position(counts)
    assert bool(r.converged)
    np.testing.assert_allclose(
        np.asarray(r.position), fast.fk(fast.counts_to_angles(counts))[0], atol=1e-5
    )
    tr = k.commands(r.position, jnp.array([0.0, 0.0, 100.0]))
    assert float(tr.scale) < 1 and float(jnp.max(jnp.abs(tr.commands))) == pytest.approx(
        G.max_command, rel=1e-4
    )
