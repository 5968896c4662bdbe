"""write_atomic: the whole file or the old one, never a half-written one."""

import os

import pytest

from ladjax.data.atomic import write_atomic


def test_write_atomic_replaces_the_file_whole(tmp_path):
    path = tmp_path / "out.txt"
    path.write_text("old")
    write_atomic(path, lambda f: f.write("new"), binary=False, suffix=".tmp")
    assert path.read_text() == "new"
    assert os.listdir(tmp_path) == ["out.txt"]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "out.bin"
    path.write_bytes(b"old")

    def half(f):
        f.write(b"half")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError, match="interrupted"):
        write_atomic(path, half, binary=True, suffix=".bin.tmp")
    assert path.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["out.bin"]
