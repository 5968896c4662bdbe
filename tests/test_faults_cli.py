"""Every user error of the ``ladjax`` command is one line of message and a non-zero exit
(2: usage, 1: runtime), never a traceback, and is caught before any work starts."""

from __future__ import annotations

import pytest
from click.testing import CliRunner

from ladjax import data
from ladjax.cli import main
from ladjax.io.record import Recorder
from ladjax.policy import LADConfig, config_to_dict


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    demo, _ = data.assistance_task(40, seed=0)
    data.save_demonstrations(d / "demo.npz", demo)
    (d / "text.txt").write_text("hello\n")
    (d / "junk.log").write_text("not a CAN log\n" * 20)
    (d / "fake.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
    with Recorder(d / "plain.mcap") as rec:
        rec.write("/laser", 0.0, {"ranges": [1.0] * 15})
    # a LAD recording whose learner steps lack their fields
    with Recorder(d / "holes.mcap") as rec:
        cfg = LADConfig(k_max=2, capacity=4, tau=2)
        info = {"policy": "lad", "config": config_to_dict(cfg), "dtype": "float32"}
        rec.write("/learner/model", 0.0, {**info, "initial_digest": "0" * 64})
        rec.write("/learner/step", 0.1, {"k": 0, "t": 0.1, "dtype": "float32"})
    (d / "model.npz").write_bytes(b"not a model")
    (d / "demo_out").mkdir()
    (d / "demo_out" / "summary.json").write_text("{}")
    return d


CASES = [
    # (arguments, expected exit status); {d} is the files' folder
    (["demo", "--capacity", "0"], 2),
    (["demo", "--steps", "-5"], 2),
    (["demo", "--tau", "0"], 2),
    (["demo", "--eps", "nan"], 2),
    (["demo", "--nope"], 2),
    (["demo", "--steps", "300", "--out", "{d}/demo_out"], 2),  # summary.json exists
    (["run", "--duration", "nan"], 2),
    (["run", "--duration", "-1"], 2),
    (["run", "--duration", "inf"], 2),
    (["run", "--set", "sngd=1"], 2),
    (["run", "--set", "nope=1"], 2),
    (["run", "--set", "capacity=abc"], 2),
    (["run", "--set", "noequals"], 2),
    (["run", "--k-max", "0"], 2),
    (["run", "--capacity", "-3"], 2),
    (["run", "--model", "{d}/model.npz"], 1),
    (["run", "--model", "{d}/demo.npz"], 1),
    (["run", "--save-model", "{d}/missing/m.npz"], 2),
    (["run", "--record", "{d}/missing/deeper/../x.mcap", "--duration", "nan"], 2),
    (["run", "--rt-priority", "5"], 2),
    (["record"], 2),
    (["record", "--out", "{d}/plain.mcap"], 2),  # exists
    (["record", "--out", "{d}/new.mcap", "--from-can-log", "{d}/junk.log"], 1),
    (["record", "--out", "{d}/new2.mcap", "--from-can-log", "{d}/text.txt"], 1),
    (
        [
            "record",
            "--out",
            "{d}/n3.mcap",
            "--from-can-log",
            "{d}/junk.log",
            "--from-rosbag",
            "{d}",
        ],
        2,
    ),
    (["record", "--out", "{d}/n4.mcap", "--duration", "nan"], 2),
    (["replay", "{d}/demo.npz"], 1),
    (["replay", "{d}/text.txt"], 1),
    (["replay", "{d}/fake.mcap"], 1),
    (["replay", "{d}/holes.mcap"], 1),
    (["replay", "{d}/nope.mcap"], 2),
    (["replay", "{d}/plain.mcap", "--save-model", "{d}/missing/m.npz"], 2),
    (["replay", "{d}/plain.mcap", "--npz", "{d}/missing/x.npz"], 2),
    (["replay", "{d}/plain.mcap", "--model", "{d}/model.npz"], 1),
    (["train", "{d}/text.txt", "-o", "{d}/t1.npz"], 1),
    (["train", "{d}/fake.mcap", "-o", "{d}/t2.npz"], 1),
    (["train", "{d}/demo.npz", "-o", "{d}/missing/t.npz"], 2),
    (["train", "{d}/demo.npz", "-o", "{d}/demo.npz"], 2),  # exists
    (["train", "{d}/demo.npz", "-o", "{d}/t3.npz", "--k-max", "0"], 2),
    (["train", "{d}/demo.npz", "-o", "{d}/t5.npz", "--json", "{d}/text.txt"], 2),  # exists
    (["train", "{d}/demo.npz", "-o", "{d}/t4.npz", "--model", "{d}/model.npz"], 1),
    (["simulate", "--episodes", "0"], 2),
    (["simulate", "--laps", "9"], 2),
    (["simulate", "--output", "{d}/demo.npz"], 2),
    (["reproduce", "--nope"], 2),
    (["nope"], 2),
]


@pytest.mark.parametrize("args, status", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_arguments_and_files_give_one_line_and_a_status(files, args, status):
    argv = [a.format(d=files) for a in args]
    before = {p.name: p.stat().st_mtime_ns for p in files.iterdir()}
    res = CliRunner().invoke(main, argv)
    assert "Traceback" not in res.output
    assert res.exception is None or isinstance(res.exception, SystemExit), repr(res.exception)
    assert res.exit_code == status, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("Error")]
    assert len(errors) == 1, res.output
    # nothing was written, nothing was changed where the command failed
    assert {p.name: p.stat().st_mtime_ns for p in files.iterdir()} == before
