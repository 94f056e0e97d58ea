"""Atomic writing: a writer that fails leaves the old file as it was and no temporary file."""

import os

import pytest

from jaxcell._atomic import atomic_path, write_text_atomic


def test_write_replaces_whole_file(tmp_path):
    path = tmp_path / "out.csv"
    write_text_atomic(path, "old\n")
    write_text_atomic(path, "new\n")
    assert path.read_text() == "new\n"
    assert os.listdir(tmp_path) == ["out.csv"]


def test_failed_writer_keeps_old_file_and_leaves_nothing(tmp_path):
    path = tmp_path / "fig.png"
    path.write_text("old")
    with pytest.raises(RuntimeError, match="disk"):
        with atomic_path(path) as tmp:
            assert tmp.endswith(".png") and os.path.dirname(tmp) == str(tmp_path)
            with open(tmp, "w") as f:
                f.write("half")
            raise RuntimeError("disk full")
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["fig.png"]
