"""The standard view of recordings: ROS 2 types decoded by mcap's own ROS 2 decoder, the
ROS 2 bag round trip, a bag written from scratch by rosbags training through --topic, and
CAN logs both ways."""

import math

import jax
import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

pytest.importorskip("rosbags")
pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from ladjax.cli import main
from ladjax.io import ros2_messages as rm
from ladjax.io.compile import compile_demonstration
from ladjax.io.record import read_recording
from ladjax.io.ros2_bag import read_any, read_ros
from ladjax.io.session import SimSessionConfig, run_sim_session


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A 6 s demonstration session with two hard turns demonstrated (cycle 3 s)."""
    path = tmp_path_factory.mktemp("rec") / "demo.mcap"
    run_sim_session(SimSessionConfig(duration=6.0, cycle=3.0, record=str(path)))
    return path


def _decoded(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        out = {}
        for schema, channel, message, msg in reader.iter_decoded_messages(
            topics=[*rm.TOPICS, "/falcon/user/state", "/falcon/demonstrator/state"]
        ):
            out.setdefault(channel.topic, []).append((schema.name, message.log_time, msg))
    return out


def test_recording_decodes_with_mcaps_ros2_decoder_with_types_and_values(recording):
    rec = read_recording(recording)
    assert rec.metadata["format_version"] == 2 and rec.metadata["standard_topics"] is True
    got = _decoded(recording)
    for topic, typename in rm.TOPICS.items():
        assert {s for s, _, _ in got[topic]} == {typename}, topic
    ns = lambda t: round(t * 1e9)
    # laser: one LaserScan per /laser sample, 15 beams, right to left, same ranges (float32)
    assert len(got["/scan"]) == len(rec["/laser"])
    for (t, p), (_, log_time, m) in zip(rec["/laser"], got["/scan"], strict=True):
        assert log_time == ns(t) == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        np.testing.assert_array_equal(np.asarray(m.ranges, np.float32), np.float32(p["ranges"]))
        assert len(m.ranges) == 15
        assert math.isclose(m.angle_min, -math.pi / 2 + math.pi / 30, rel_tol=1e-6)
    # commands: user, assistant, h, executed; odometry velocity
    for (t, p), (_, lt, u), (_, _, a), (_, _, h) in zip(
        rec["/user/command"],
        got["/lad/user_cmd"],
        got["/lad/assistant_cmd"],
        got["/lad/assist"],
        strict=True,
    ):
        assert lt == ns(t)
        assert [u.twist.linear.x, u.twist.angular.z] == list(map(float, p["user"]))
        assert [a.twist.linear.x, a.twist.angular.z] == list(map(float, p["demonstrator"]))
        assert h.data == p["h"]
    assert any(h.data for _, _, h in got["/lad/assist"])  # the turns were demonstrated
    for (t, p), (_, lt, c) in zip(rec["/chair/command"], got["/cmd_vel"], strict=True):
        assert lt == ns(t) and [c.twist.linear.x, c.twist.angular.z] == list(p["command"])
    for (t, p), (_, lt, o) in zip(rec["/chair/odometry"], got["/odom"], strict=True):
        assert lt == ns(t)
        assert [o.twist.twist.linear.x, o.twist.twist.angular.z] == list(p["velocity"])
    # the model's steps: h, p(h), V[f], the command
    for (t, p), (_, lt, m) in zip(rec["/policy/output"], got["/lad/model_step"], strict=True):
        assert lt == ns(t) and m.k == p["k"] and m.assist == p["assist"]
        assert m.p_help == p["p_help"] and m.labelled == (p["h"] is not None)
        assert m.action_var == p["action_var"] or (
            math.isnan(m.action_var) and math.isnan(p["action_var"])
        )
        assert [m.command.linear.x, m.command.angular.z] == list(p["command"])
    # Falcon: one message per sample, log time = the sample's time
    rows = [
        (t, pos, enc, b)
        for _, q in rec["/falcon/user"]
        for t, pos, enc, b in zip(q["t"], q["position"], q["encoders"], q["buttons"], strict=True)
        if math.isfinite(t)
    ]
    states = got["/falcon/user/state"]
    assert len(states) == len(rows) > 0
    for (t, pos, enc, b), (s, lt, m) in zip(rows, states, strict=True):
        assert s == rm.FALCON_TYPE and lt == ns(t)
        assert [m.position.x, m.position.y, m.position.z] == list(pos)
        assert list(m.encoders) == list(enc) and m.buttons == b


@given(
    t=st.floats(0, 1e6),
    pos=st.lists(st.floats(-1, 1, allow_nan=False), min_size=3, max_size=3),
    enc=st.lists(st.integers(-(2**31), 2**31 - 1), min_size=3, max_size=3),
    buttons=st.integers(0, 255),
    homed=st.booleans(),
    fresh=st.booleans(),
    force=st.lists(st.floats(-20, 20), min_size=3, max_size=3),
    frame=st.text("abcdefghijklmnopqrstuvwxyz_", max_size=20),
)
def test_falcon_state_fast_packer_is_rosbags_cdr(t, pos, enc, buttons, homed, fresh, force, frame):
    fast = rm.falcon_state_cdr(t, pos, enc, buttons, homed, fresh, force, frame)
    msg = rm.falcon_state(t, pos, enc, buttons, homed, fresh, force, frame)
    assert fast == rm.serialize(msg, rm.FALCON_TYPE)


def _same(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bag_round_trip_is_exact(recording, tmp_path, storage):
    bag = tmp_path / "out.bag"
    r = CliRunner().invoke(
        main, ["export", str(recording), "--ros2", str(bag), "--storage", storage]
    )
    assert r.exit_code == 0, r.output
    original = compile_demonstration(recording, source="raw")
    assert original.label.h.sum() > 0
    _same(compile_demonstration(read_any(bag)), original)
    # an existing bag is not overwritten unasked
    r = CliRunner().invoke(main, ["export", str(recording), "--ros2", str(bag)])
    assert r.exit_code == 1 and "exists" in r.output and "Traceback" not in r.output


def _foreign_bag(path, n=40):
    """A bag written by rosbags alone, with other topic names and plain Twist messages."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    V = T["geometry_msgs/msg/Vector3"]
    rng = np.random.default_rng(0)
    u = rng.uniform(-0.5, 0.5, (n, 2))
    a = rng.uniform(-0.5, 0.5, (n, 2))
    v = rng.uniform(-0.5, 0.5, (n, 2))
    h = np.arange(n) % 7 < 3
    ranges = rng.uniform(0.2, 3.0, (n, 181)).astype(np.float32)
    with Writer(path, version=8) as w:
        c_u = w.add_connection("/joy/cmd_vel", "geometry_msgs/msg/Twist", typestore=store)
        c_a = w.add_connection("/helper/cmd_vel", "geometry_msgs/msg/Twist", typestore=store)
        c_h = w.add_connection("/helper/active", "std_msgs/msg/Bool", typestore=store)
        c_o = w.add_connection("/wheelchair/odom", "nav_msgs/msg/Odometry", typestore=store)
        c_s = w.add_connection("/base_scan", "sensor_msgs/msg/LaserScan", typestore=store)
        for i in range(n):
            ns = 10**9 + i * 10**8  # 10 Hz from t = 1 s
            tw = lambda x: T["geometry_msgs/msg/Twist"](
                linear=V(x=x[0], y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=x[1])
            )
            w.write(c_u, ns, store.serialize_cdr(tw(u[i]), "geometry_msgs/msg/Twist"))
            w.write(c_a, ns, store.serialize_cdr(tw(a[i]), "geometry_msgs/msg/Twist"))
            w.write(
                c_h,
                ns,
                store.serialize_cdr(T["std_msgs/msg/Bool"](data=bool(h[i])), "std_msgs/msg/Bool"),
            )
            odo = rm.odometry(ns * 1e-9, v[i])
            w.write(c_o, ns, store.serialize_cdr(odo, "nav_msgs/msg/Odometry"))
            scan = rm.laser_scan(ns * 1e-9, np.zeros(15))
            scan = type(scan)(
                **{
                    **{k: getattr(scan, k) for k in scan.__dataclass_fields__},
                    "angle_min": -math.pi / 2,
                    "angle_max": math.pi / 2,
                    "angle_increment": math.pi / 180,
                    "range_max": 4.0,
                    "ranges": ranges[i],
                }
            )
            w.write(c_s, ns, store.serialize_cdr(scan, "sensor_msgs/msg/LaserScan"))
    return u, a, v, h, ranges


TOPICS = [
    "--topic", "user_cmd=/joy/cmd_vel",
    "--topic", "assistant_cmd=/helper/cmd_vel",
    "--topic", "assist=/helper/active",
    "--topic", "odom=/wheelchair/odom",
    "--topic", "scan=/base_scan",
]  # fmt: skip


def test_bag_from_scratch_with_other_topics_trains_through_topic_map(tmp_path):
    bag = tmp_path / "foreign"
    u, a, v, h, ranges = _foreign_bag(bag)
    topics = dict(t.split("=") for t in TOPICS[1::2])
    demo = compile_demonstration(read_ros(bag, topics), source="raw")
    n = len(u)
    assert demo.n_steps == n and demo.mask.all()
    np.testing.assert_array_equal(demo.observation.user.command, u.astype(np.float32))
    np.testing.assert_array_equal(demo.observation.user.velocity, v.astype(np.float32))
    np.testing.assert_array_equal(demo.label.h, h)
    np.testing.assert_array_equal(demo.label.a, a.astype(np.float32))
    # 181 beams over -90..90 deg (angles as the message stores them, float32): the minimum
    # over each of the 15 segments of 12 deg
    ang = float(np.float32(-math.pi / 2)) + float(np.float32(math.pi / 180)) * np.arange(181)
    edges = np.linspace(-math.pi / 2, math.pi / 2, 16)
    for k in range(15):
        sel = (ang >= edges[k]) & (ang < edges[k + 1])
        np.testing.assert_array_equal(
            demo.observation.environment.laser[:, k], ranges[:, sel].min(axis=1)
        )
    out = tmp_path / "model.npz"
    r = CliRunner().invoke(
        main, ["train", str(bag), *TOPICS, "-o", str(out), "--k-max", "2", "--capacity", "5"]
    )
    assert r.exit_code == 0, r.output
    assert out.exists() and f"{n:>6}" in r.output
    # without the map the default topics are not there: a one-line error, exit 1
    r = CliRunner().invoke(main, ["train", str(bag), "-o", str(tmp_path / "m2.npz")])
    assert r.exit_code == 1 and "--topic" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["train", str(bag), "--topic", "bogus=/x"])
    assert r.exit_code == 2 and "unknown role" in r.output


def test_replay_reads_a_foreign_bag_and_compiles_it(tmp_path):
    bag = tmp_path / "foreign"
    _foreign_bag(bag, n=12)
    npz = tmp_path / "d.npz"
    r = CliRunner().invoke(main, ["replay", str(bag), *TOPICS, "--npz", str(npz)])
    assert r.exit_code == 0, r.output
    assert "compiled 12 of 12 steps" in r.output


def test_format_1_recordings_still_read(tmp_path):
    """A recording without the standard view (format 1) compiles the same."""
    from ladjax.io.mcap_write import Recorder

    paths = {}
    for standard in (True, False):
        p = paths[standard] = tmp_path / f"s{standard}.mcap"
        with Recorder(p, {}, standard=standard) as rec:
            for i in range(20):
                t = 0.1 * i
                rec.write(
                    "/user/command",
                    t,
                    {"user": [0.1 * i, -0.1], "demonstrator": [0, 0], "h": i > 9},
                )
                rec.write("/chair/odometry", t, {"velocity": [0.05 * i, 0.0]})
                rec.write("/laser", t, {"ranges": [1.0 + i] * 15})
    a, b = read_recording(paths[True]), read_recording(paths[False])
    a.topics.pop("/session"), b.topics.pop("/session")  # says which format it is
    assert a.topics == b.topics and not a.damaged and not b.damaged
    _same(compile_demonstration(a), compile_demonstration(b))
    assert "/scan" not in _decoded(paths[False]) and len(_decoded(paths[True])["/scan"]) == 20
