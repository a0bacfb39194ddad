"""The graph's default names: relative, valid ROS names, typed, mapped to bag names."""

import re
from pathlib import Path

import yaml

from rgbd_camera import topics
from rgbd_camera.camera_sources import CameraSettings

# a relative ROS topic name: tokens of letters, digits, '_' (not starting with a digit), '/'
RELATIVE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
CONFIG = Path(__file__).resolve().parents[1] / "config"


def names(prefix=""):
    return {
        k: v
        for k, v in vars(topics).items()
        if k.isupper() and isinstance(v, str) and not k.endswith("SUFFIX") and v.startswith(prefix)
    }


def test_topics_are_relative_and_services_private():
    services = names("~/")
    assert set(services) == {"LABEL_MARKERS", "RESET_TRACKER", "MVC_CALIBRATION"}
    for key, name in names().items():
        if key not in services:
            assert RELATIVE.fullmatch(name), (key, name)
    for name in services.values():
        assert RELATIVE.fullmatch(name[2:]), name


def test_what_a_session_records_and_replays_has_a_type():
    assert set(topics.SESSION_OUTPUTS) | set(topics.SESSION_INPUTS) <= set(topics.TYPES)
    assert set(topics.BIOMECH_OUTPUTS) <= set(topics.SESSION_OUTPUTS)
    assert all(re.fullmatch(r"\w+/msg/\w+", kind) for kind in topics.TYPES.values())


def test_root_and_relative_names_convert_both_ways():
    assert topics.in_root(topics.MARKERS) == "/markers"
    assert topics.in_root("/markers") == "/markers"
    assert topics.relative("/camera/rgbd") == topics.RGBD == topics.relative(topics.RGBD)
    assert topics.RGBD_THROTTLE == "camera/rgbd_throttle"


def test_the_camera_parameter_file_holds_the_default_names():
    shipped = yaml.safe_load((CONFIG / "camera_params.yaml").read_text(encoding="utf-8"))
    assert shipped["camera"]["ros__parameters"]["wait_for_topic"] == CameraSettings().wait_for_topic
    assert CameraSettings().wait_for_topic == topics.RGBD
