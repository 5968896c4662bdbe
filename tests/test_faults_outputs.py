"""Outputs never destroy what was there: MCAP, ``.npz`` and model files are written to a
temporary file in the same folder and renamed at the end; an existing output is refused
unless asked (``--force``); every output path is checked before the work starts."""

from __future__ import annotations

import os

import pytest
from click.testing import CliRunner

from ladjax.cli import main
from ladjax.io.record import Recorder, read_recording


def _old_recording(path, n=200):
    with Recorder(path, {"old": True}) as rec:
        for k in range(n):
            rec.write("/laser", 0.01 * k, {"k": k})
    return path.read_bytes()


def test_item1_recorder_refuses_an_existing_file(tmp_path):
    path = tmp_path / "old.mcap"
    before = _old_recording(path)
    with pytest.raises(FileExistsError, match="old.mcap"):
        Recorder(path)
    assert path.read_bytes() == before


def test_item1_recorder_keeps_the_old_file_until_the_new_one_is_finished(tmp_path):
    path = tmp_path / "old.mcap"
    before = _old_recording(path)
    rec = Recorder(path, overwrite=True)
    for k in range(50):
        rec.write("/laser", 0.01 * k, {"k": -k}, flush=True)
    # killed here (warm-up, a crash): the old recording is intact, the new one is beside it
    assert path.read_bytes() == before
    assert os.path.exists(rec.partial_path)
    assert os.path.dirname(rec.partial_path) == str(tmp_path)
    rec.close()
    assert not os.path.exists(rec.partial_path)
    assert [p["k"] for _, p in read_recording(path)["/laser"]] == [-k for k in range(50)]
    assert sorted(os.listdir(tmp_path)) == ["old.mcap"]


def test_item1_record_from_a_non_log_keeps_the_existing_recording(tmp_path):
    out = tmp_path / "old.mcap"
    before = _old_recording(out)
    junk = tmp_path / "junk.log"
    junk.write_text("this is not a CAN log\n" * 50)
    refused = CliRunner().invoke(main, ["record", "--out", str(out), "--from-can-log", str(junk)])
    assert refused.exit_code == 2, refused.output
    assert "--force" in refused.output and "Traceback" not in refused.output
    forced = CliRunner().invoke(
        main, ["record", "--out", str(out), "--from-can-log", str(junk), "--force"]
    )
    assert forced.exit_code == 1, forced.output
    assert forced.exception is None or isinstance(forced.exception, SystemExit)
    assert "Traceback" not in forced.output
    assert out.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["junk.log", "old.mcap"]


def test_item1_train_and_replay_refuse_existing_outputs_before_working(tmp_path):
    from ladjax import data

    demo, _ = data.assistance_task(60, seed=0)
    data.save_demonstrations(tmp_path / "d.npz", demo)
    model = tmp_path / "m.npz"
    model.write_bytes(b"precious")
    res = CliRunner().invoke(main, ["train", str(tmp_path / "d.npz"), "-o", str(model)])
    assert res.exit_code == 2, res.output
    assert "--force" in res.output and model.read_bytes() == b"precious"

    rec = tmp_path / "r.mcap"
    _old_recording(rec)
    npz = tmp_path / "out.npz"
    npz.write_bytes(b"precious")
    res = CliRunner().invoke(main, ["replay", str(rec), "--npz", str(npz)])
    assert res.exit_code == 2, res.output
    assert npz.read_bytes() == b"precious"
    res = CliRunner().invoke(main, ["replay", str(rec), "--save-model", str(model)])
    assert res.exit_code == 2, res.output
    assert model.read_bytes() == b"precious"


def test_item1_run_checks_save_model_before_the_session(tmp_path):
    res = CliRunner().invoke(
        main, ["run", "--duration", "0.5", "--save-model", str(tmp_path / "no" / "m.npz")]
    )
    assert res.exit_code == 2, res.output
    assert "no such folder" in res.output
    assert "steps" not in res.output  # no session ran
