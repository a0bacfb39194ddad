"""Tracker configurations: YAML, the original tool's project JSON, clear errors."""

import json

import pytest
import yaml

from marker_tracker.config import ConfigError, TrackerConfig, original_project_labels

CONFIG = {
    "areas": [
        {
            "name": "thorax",
            "rect_px": [400, 150, 520, 320],
            "markers": ["xiph", "ster"],
            "filters": {"threshold": [215, 255], "blob_area_px": [3, 200], "clahe_clip": 0.0},
        },
        {"name": "arm", "rect_px": [300, 200, 470, 430], "markers": ["delt"]},
    ],
    "gating_radius_px": 12.0,
}


def test_yaml_round_trip(tmp_path):
    path = tmp_path / "tracker.yaml"
    path.write_text(yaml.safe_dump(CONFIG), encoding="utf-8")
    config = TrackerConfig.load(path)
    assert config.marker_names == ("xiph", "ster", "delt")
    assert config.areas[0].filters.threshold == (215, 255)
    assert config.areas[1].filters.threshold == (150, 255)  # default
    assert config.gating_radius_px == 12.0


def test_tracking_model_section(tmp_path):
    from marker_tracker.tracking_model import TrackingModelSettings

    custom = TrackingModelSettings.from_dict(
        {
            "segments": [
                {"name": "trunk", "markers": ["xiph", "ster"], "translations": "xyz"},
                {"name": "arm", "parent": "trunk", "joint_at": "ster", "markers": ["delt"]},
            ],
            "noise_factor": 1e-6,
        }
    )
    content = dict(CONFIG, tracking_model=custom.to_dict())
    path = tmp_path / "tracker.yaml"
    path.write_text(yaml.safe_dump(content), encoding="utf-8")
    config = TrackerConfig.load(path)
    assert config.tracking_model == custom
    assert config.tracking_model.segments[1].joint_at == "ster"
    assert TrackerConfig.from_dict(CONFIG).tracking_model is None  # no section: no 3D model


def test_tracking_section():
    content = dict(
        CONFIG, tracking={"lost_after": 12, "model_reject_px": 12.0, "model_seeds_filters": True}
    )
    tracking = TrackerConfig.from_dict(content).tracking
    assert (tracking.lost_after, tracking.model_reject_px) == (12, 12.0)
    assert tracking.model_seeds_filters and tracking.model_gate_px is None
    default = TrackerConfig.from_dict(CONFIG).tracking  # no section: the defaults
    assert default.model_reject_px is None and not default.model_seeds_filters


def test_original_project_json(tmp_path):
    project = {
        "crops": [
            {
                "name": "shoulder",
                "area": [350, 60, 450, 160],
                "filters": {},
                "markers": [{"name": "M1", "pos": [40, 30]}, {"name": "M2", "pos": [50, 70]}],
            }
        ]
    }
    path = tmp_path / "project.json"
    path.write_text(json.dumps(project), encoding="utf-8")
    config = TrackerConfig.load(path)
    assert config.areas[0].rect_px == (350, 60, 450, 160)
    # positions are (row, col) relative to the area: u = x_min + col, v = y_min + row
    assert original_project_labels(project) == {"M1": (380.0, 100.0), "M2": (420.0, 110.0)}


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda c: c["areas"][0].update(rect_px=[500, 150, 400, 320]), "is not x0 < x1"),
        (lambda c: c["areas"][1].update(markers=["xiph"]), r"\['xiph'\] are listed in several"),
        (lambda c: c["areas"][0]["filters"].update(threshold=[250, 200]), "low < high"),
        (lambda c: c["areas"][0]["filters"].update(blur_kernel_px=4), "expected 0 or odd"),
        (lambda c: c["areas"][0]["filters"].update(least_channel="yes"), "expected true or false"),
        (lambda c: c["areas"][0].pop("markers"), "invalid tracker configuration"),
        (lambda c: c.update(tracking_model={}), r"tracking_model markers \['M1'"),
        (
            lambda c: c.update(
                tracking_model={"segments": [{"name": "t", "markers": ["xiph"], "rotations": "xq"}]}
            ),
            "distinct axes",
        ),
        (lambda c: c.update(marker_layout_m={"M1": [0, 0, 0]}), r"\['M1'\] that are in no area"),
        (lambda c: c.update(marker_layout_m={"xiph": [0, 0]}), r"\['xiph'\] are not \[x, y, z\]"),
        (lambda c: c.update(marker_layout_m={"xiph": [0, "a", 0]}), "invalid tracker config"),
        (lambda c: c.update(tracking={"lost_after": 0}), r"\['lost_after'\] out of range"),
        (lambda c: c.update(tracking={"model_gate_px": -1}), r"\['model_gate_px'\] out of"),
        (lambda c: c.update(tracking={"merged_blob_ratio": 1.0}), r"\['merged_blob_ratio'\] out"),
        (lambda c: c.update(tracking={"lost_afterr": 3}), "unexpected keyword"),
    ],
)
def test_bad_configurations(edit, match):
    content = json.loads(json.dumps(CONFIG))
    edit(content)
    with pytest.raises(ConfigError, match=match):
        TrackerConfig.from_dict(content)
