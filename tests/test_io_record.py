"""MCAP recording: round trips, truncated files, compiling to demonstration arrays."""

from __future__ import annotations

import os

import jax
import numpy as np
import pytest

from ladjax.io.record import Recorder, compile_demonstration, read_recording, state_digest


def _write_session(path, n=50, threaded=False, flush_interval=0.1):
    rng = np.random.default_rng(0)
    steps = []
    with Recorder(path, {"test": True}, threaded=threaded, flush_interval=flush_interval) as rec:
        for k in range(n):
            t = 0.1 * k
            v = rng.normal(size=2).astype(np.float32)
            c = rng.normal(size=2).astype(np.float32)
            las = rng.uniform(0, 4, 15).astype(np.float32)
            a = rng.normal(size=2).astype(np.float32)
            p = {
                "k": k,
                "t": t,
                "dtype": "float32",
                "velocity": v,
                "command": c,
                "laser": las,
                "labelled": True,
                "h": bool(k % 3 == 0),
                "a": a,
            }
            rec.write("/learner/step", t, p)
            rec.write("/chair/odometry", t, {"velocity": v})
            rec.write("/user/command", t, {"user": c, "demonstrator": a, "h": p["h"]})
            rec.write("/laser", t, {"ranges": las})
            steps.append(p)
    return steps


@pytest.mark.parametrize("threaded", [False, True])
def test_round_trip_is_exact(tmp_path, threaded):
    path = tmp_path / "s.mcap"
    steps = _write_session(path, threaded=threaded)
    rec = read_recording(path)
    assert not rec.truncated and rec.error is None
    assert rec.metadata["test"] is True
    got = [p for _, p in rec["/learner/step"]]
    assert len(got) == len(steps)
    for g, s in zip(got, steps, strict=True):
        for key in ("velocity", "command", "laser", "a"):
            np.testing.assert_array_equal(np.asarray(g[key], np.float32), s[key])


def test_compile_learner_and_raw_sources_agree(tmp_path):
    path = tmp_path / "s.mcap"
    steps = _write_session(path)
    d = compile_demonstration(path)
    assert d.meta["compiled_from"] == "learner" and d.n_steps == len(steps)
    np.testing.assert_array_equal(
        np.asarray(d.observation.environment.laser), np.stack([s["laser"] for s in steps])
    )
    assert np.asarray(d.label.h).tolist() == [s["h"] for s in steps]
    r = compile_demonstration(path, source="raw")
    assert r.n_steps == len(steps) and bool(np.all(r.mask))
    np.testing.assert_allclose(
        np.asarray(r.observation.user.velocity), np.asarray(d.observation.user.velocity)
    )
    np.testing.assert_allclose(np.asarray(r.time), np.asarray(d.time), atol=1e-9)


def test_raw_compile_masks_gaps(tmp_path):
    path = tmp_path / "gap.mcap"
    with Recorder(path) as rec:
        for k in list(range(10)) + list(range(20, 30)):
            t = 0.1 * k
            rec.write("/chair/odometry", t, {"velocity": [0.1 * k, 0.0]})
            rec.write("/user/command", t, {"user": [0.2, 0.0], "h": False})
    d = compile_demonstration(path, source="raw")
    mask = np.asarray(d.mask)
    assert d.n_steps == 30 and mask[:10].all() and mask[20:].all()
    assert not mask[12:20].any()  # more than two periods without data


def test_truncated_recording_is_readable_up_to_the_cut(tmp_path):
    path = tmp_path / "s.mcap"
    _write_session(path, n=80, flush_interval=0.5)
    full = read_recording(path)
    n_full = len(full["/learner/step"])
    data = path.read_bytes()
    counts = []
    for frac in (0.05, 0.3, 0.5, 0.77, 0.95, 0.999):
        cut = tmp_path / f"cut{frac}.mcap"
        cut.write_bytes(data[: int(len(data) * frac)])
        rec = read_recording(cut)
        assert rec.truncated
        got = [p["k"] for _, p in rec["/learner/step"]]
        assert got == list(range(len(got)))  # a prefix, in order, nothing corrupted
        counts.append(len(got))
        if frac >= 0.5:
            d = compile_demonstration(rec)
            assert d.n_steps == len(got) and d.meta["truncated"]
    assert counts == sorted(counts) and counts[-1] >= n_full - 10 and counts[0] < n_full


def test_not_mcap_is_a_clear_error(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello world")
    with pytest.raises(ValueError, match="not an MCAP"):
        read_recording(p)
    with pytest.raises(FileNotFoundError):
        read_recording(tmp_path / "none.mcap")
    empty = tmp_path / "empty.mcap"
    with Recorder(empty):
        pass
    with pytest.raises(ValueError, match=r"nothing|no /chair"):
        compile_demonstration(empty)


def test_state_digest_sees_single_bit_changes():
    a = {"x": np.arange(4, dtype=np.float32), "n": np.int32(3)}
    b = {"x": np.arange(4, dtype=np.float32), "n": np.int32(3)}
    assert state_digest(a) == state_digest(b)
    b["x"] = b["x"].copy()
    b["x"].view(np.uint32)[2] ^= 1
    assert state_digest(a) != state_digest(b)
    assert state_digest({"x": np.zeros(2, np.float32)}) != state_digest(
        {"x": -np.zeros(2, np.float32)}
    )


def test_rosbag_import_without_rosbags_is_a_clear_error(tmp_path, monkeypatch):
    import builtins

    from ladjax.io.record import import_rosbag

    real = builtins.__import__

    def no_rosbags(name, *a, **k):
        if name.startswith("rosbags"):
            raise ImportError("no rosbags")
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_rosbags)
    with pytest.raises(ImportError, match="pip install rosbags"):
        import_rosbag(tmp_path / "bag", tmp_path / "out.mcap")
    assert not os.path.exists(tmp_path / "out.mcap")


def test_laser_segments_from_a_scan():
    from ladjax.io.record import laser_segments

    n = 181
    ranges = np.full(n, 3.0)
    ranges[0] = np.inf  # no return
    ranges[90] = 0.5  # straight ahead
    seg = laser_segments(ranges, -np.pi / 2, np.pi / (n - 1), 4.0)
    assert len(seg) == 15 and seg[7] == 0.5 and seg[0] == 3.0


def test_rosbag2_import(tmp_path):
    rosbags = pytest.importorskip("rosbags")
    del rosbags
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    from ladjax.io.record import import_rosbag

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    hdr = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="base"
    )
    vec = T["geometry_msgs/msg/Vector3"]
    bag = tmp_path / "bag"
    with Writer(bag, version=9) as w:
        c_cmd = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ts)
        c_odo = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        c_scan = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=ts)
        c_h = w.add_connection("/lad/assist", "std_msgs/msg/Bool", typestore=ts)
        for k in range(20):
            t = 1_000_000_000 + k * 100_000_000
            tw = T["geometry_msgs/msg/Twist"](
                linear=vec(x=0.3, y=0.0, z=0.0), angular=vec(x=0.0, y=0.0, z=-0.1 * (k >= 10))
            )
            w.write(
                c_h, t, ts.serialize_cdr(T["std_msgs/msg/Bool"](data=k >= 10), "std_msgs/msg/Bool")
            )
            w.write(c_cmd, t + 1, ts.serialize_cdr(tw, "geometry_msgs/msg/Twist"))
            odo = T["nav_msgs/msg/Odometry"](
                header=hdr,
                child_frame_id="base",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](
                        position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                    covariance=np.zeros(36),
                ),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36)),
            )
            w.write(c_odo, t + 2, ts.serialize_cdr(odo, "nav_msgs/msg/Odometry"))
            scan = T["sensor_msgs/msg/LaserScan"](
                header=hdr,
                angle_min=-np.pi / 2,
                angle_max=np.pi / 2,
                angle_increment=np.pi / 180,
                time_increment=0.0,
                scan_time=0.1,
                range_min=0.02,
                range_max=4.0,
                ranges=np.full(181, 2.0, np.float32),
                intensities=np.zeros(181, np.float32),
            )
            w.write(c_scan, t + 3, ts.serialize_cdr(scan, "sensor_msgs/msg/LaserScan"))
    counts = import_rosbag(bag, tmp_path / "bag.mcap")
    assert counts == {"command": 20, "odometry": 20, "laser": 20, "assist": 20, "demonstrator": 0}
    d = compile_demonstration(tmp_path / "bag.mcap", source="raw")
    assert d.n_steps == 20 and bool(np.all(d.mask))
    np.testing.assert_allclose(np.asarray(d.observation.environment.laser), 2.0)
    h = np.asarray(d.label.h)
    assert not h[:10].any() and h[10:].all()
    np.testing.assert_allclose(np.asarray(d.observation.user.command)[15], [0.3, -0.1], atol=1e-6)
    np.testing.assert_allclose(np.asarray(d.label.a)[15], [0.3, -0.1], atol=1e-6)
    np.testing.assert_allclose(np.asarray(d.label.a)[5], [0.0, 0.0])


def test_training_files_accept_recordings(tmp_path):
    """``ladjax train``'s loader compiles a ``.mcap`` as ``compile_demonstration`` does."""
    from ladjax.experiments.train import load_demonstration_files

    path = tmp_path / "s.mcap"
    _write_session(path)
    (got,) = load_demonstration_files([path])
    want = compile_demonstration(path)
    assert got.meta == want.meta
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match=r"x\.csv: expected a demonstration \.npz or a \.mcap"):
        load_demonstration_files([tmp_path / "x.csv"])

    # an assist-mode session: its learner steps carry no demonstrator label
    def session(path, labelled):
        with Recorder(path) as rec:
            for k, lab in enumerate(labelled):
                p = {"k": k, "t": 0.1 * k, "dtype": "float32", "velocity": [0.0, 0.0]}
                p |= {"command": [0.1, 0.0], "laser": [4.0] * 15, "labelled": lab}
                p |= {"h": True, "a": [0.2, 0.0]}
                rec.write("/learner/step", 0.1 * k, p)

    session(tmp_path / "assist.mcap", [False] * 5)
    with pytest.raises(ValueError, match=r"assist\.mcap: none of its 5 learner steps was"):
        load_demonstration_files([tmp_path / "assist.mcap"])
    # a demonstration whose demonstrator dropped out for two steps: those are masked
    session(tmp_path / "drop.mcap", [True, True, False, False, True])
    (d,) = load_demonstration_files([tmp_path / "drop.mcap"])
    assert np.asarray(d.mask).tolist() == [True, True, False, False, True]
    assert np.asarray(d.label.h).tolist() == [True, True, False, False, True]
    assert d.meta["undemonstrated_steps_masked"] == 2
    with pytest.raises(ValueError, match=r"s\.mcap.*(rate|Hz)"):
        load_demonstration_files([path], rate_hz=20.0)
