"""Atomic file writes: whole or not at all, nothing left beside."""

import csv

import pytest

from rgbd_camera import atomic


def test_a_write_replaces_the_file_whole_and_leaves_nothing_beside(tmp_path):
    path = tmp_path / "timing.json"
    path.write_text("old", encoding="utf-8")
    assert atomic.write_text(path, "new\n") == path
    assert path.read_text(encoding="utf-8") == "new\n"
    with atomic.open_text(tmp_path / "table.csv", newline="") as handle:
        csv.writer(handle).writerows([["a", "b"], [1, 2]])
    assert (tmp_path / "table.csv").read_bytes() == b"a,b\r\n1,2\r\n"  # csv line ends kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv", "timing.json"]


def test_a_write_that_fails_keeps_the_old_file(tmp_path):
    """A writer that fails half-way (an exception in the block, or in a library's own
    writer): the file keeps its former content, no partial file stays."""
    path = tmp_path / "metrics.json"
    path.write_text("before", encoding="utf-8")
    with pytest.raises(RuntimeError), atomic.open_text(path) as handle:
        handle.write("half of the new")
        raise RuntimeError("disk full")
    assert path.read_text(encoding="utf-8") == "before"

    def library_writer(partial):
        partial.write_text("half", encoding="utf-8")
        raise ValueError("the model cannot be written")

    with pytest.raises(ValueError):
        atomic.replace_with(path, library_writer)
    assert path.read_text(encoding="utf-8") == "before"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]

    def model_writer(partial):
        partial.write_text("version 4\n", encoding="utf-8")

    written = atomic.replace_with(tmp_path / "model.bioMod", model_writer)
    assert written.read_text(encoding="utf-8") == "version 4\n"
