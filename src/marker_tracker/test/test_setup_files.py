"""The set-up page's two files belong together: a save interrupted between them is refused
by the readers, never tracked with a configuration the labels were not made for."""

import os

import pytest

from marker_tracker import setup_app
from marker_tracker.labels import read_labels
from marker_tracker.tracker import TrackingError


def config(threshold: int) -> dict:
    area = {
        "name": "thorax",
        "rect_px": [300, 100, 550, 400],
        "markers": ["a", "b"],
        "filters": {"threshold": [threshold, 255]},
    }
    return {"areas": [area]}


LABELS = {"frame_number": 3, "markers": {"a": [350.0, 150.0], "b": [400.0, 200.0]}}


def test_a_save_interrupted_between_its_two_files_is_refused(tmp_path, monkeypatch):
    setup_app.save(tmp_path, config(200), LABELS)
    config_file, labels_file = tmp_path / "tracker.yaml", tmp_path / "labels.yaml"
    assert read_labels(labels_file, config_file).positions == {
        "a": (350.0, 150.0),
        "b": (400.0, 200.0),
    }
    renames = []

    def crash_on_the_second(source, target):
        renames.append(target)
        if len(renames) == 2:
            raise OSError("power cut")
        real_replace(source, target)

    real_replace = os.replace
    monkeypatch.setattr(setup_app.os, "replace", crash_on_the_second)
    with pytest.raises(OSError, match="power cut"):
        setup_app.save(tmp_path, config(150), LABELS)  # the new configuration is renamed
    monkeypatch.undo()
    assert "150" in config_file.read_text(encoding="utf-8")  # new configuration, old labels
    with pytest.raises(TrackingError, match=r"saved with another tracker\.yaml"):
        read_labels(labels_file, config_file)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.yaml", "tracker.yaml"]
    setup_app.save(tmp_path, config(150), LABELS)  # saved again: a pair
    assert read_labels(labels_file, config_file).frame_number == 3
    # labels without a digest (written by hand, or by the simulator) are taken as they are
    labels_file.write_text("markers: {a: [1, 2], b: [3, 4]}\n", encoding="utf-8")
    assert read_labels(labels_file, config_file).positions["a"] == (1.0, 2.0)
