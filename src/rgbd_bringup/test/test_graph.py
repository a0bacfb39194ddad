"""The graph definition: what each variant starts, in which order, and how it is named."""

from pathlib import Path

import pytest
from catkin_pkg.package import parse_package
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

from rgbd_bringup import graph

PACKAGE = Path(__file__).resolve().parents[1]
EXEC_DEPENDS = {d.name for d in parse_package(PACKAGE).exec_depends}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A session folder whose bag holds /camera/rgbd and /pedal/wrench (no /emg/raw)."""
    folder = tmp_path_factory.mktemp("session")
    for name in ("tracker.yaml", "labels.yaml", "mapping.yaml"):
        (folder / name).write_text("{}\n", encoding="utf-8")
    typestore = get_typestore(Stores.ROS2_JAZZY)
    with Writer(folder / "session", version=9) as writer:
        writer.add_connection("/camera/rgbd", "sensor_msgs/msg/Image", typestore=typestore)
        writer.add_connection(
            "/pedal/wrench", "geometry_msgs/msg/WrenchStamped", typestore=typestore
        )
    return folder


def variants(session):
    """Every graph the bring-up and the launch files can start."""
    tracker = session / "tracker.yaml"
    replay = graph.session_specs(session, session / "out", 1.0)
    live = graph.live_specs(tracker, None, None, session / "out", "synthetic")
    return {
        "replay": graph.session_specs(session, None, 1.0),
        "replay, recorded, viewed": graph.with_viewer(replay, 8765, None),
        "live": graph.live_specs(tracker, None, None, None, "realsense"),
        "live, recorded, viewed": graph.with_viewer(live, 8766, None),
    }


def test_every_started_package_is_a_declared_dependency(session):
    for name, specs in variants(session).items():
        started = {s.package for s in specs}
        assert started <= EXEC_DEPENDS, (name, started - EXEC_DEPENDS)


def test_the_source_starts_last_and_stops_first_and_the_recorder_stops_last(session):
    for name, specs in variants(session).items():
        executables = [s.executable for s in specs]
        assert executables[-1] in ("player", "camera"), name
        assert executables[:3] == ["biomech", "emg", "tracker"], name
        stopped = [s.executable for s in graph.stop_order(specs)]
        assert sorted(stopped) == sorted(executables)
        assert stopped[0] == executables[-1]
        if "recorder" in executables:
            assert stopped[-1] == "recorder"
        if "viewer" in executables:
            assert executables[-2] == "viewer"


def test_the_player_replays_only_the_topics_the_bag_has(session):
    player = graph.session_specs(session, None, 2.0)[-1]
    assert player.parameters["topics"] == ["/camera/rgbd", "/pedal/wrench"]
    assert player.parameters["rate"] == 2.0


def test_the_recorder_records_the_session_outputs_by_relative_name(tmp_path):
    recorder = graph.recorder_spec(tmp_path / "bag")
    names = recorder.parameters["topics"]
    assert "markers" in names and "biomech/joint_states" in names
    assert not any(n.startswith("/") for n in names)  # in the graph's namespace
    assert recorder.ready_count == len(names)


def test_a_session_without_an_rgbd_topic_or_files_is_refused(tmp_path, session):
    with pytest.raises(graph.BringupError, match="lacks"):
        graph.session_specs(tmp_path, None, 1.0)
    with pytest.raises(graph.BringupError, match="--rate"):
        graph.session_specs(session, None, 0.0)
    other = tmp_path / "other"
    other.mkdir()
    for name in ("tracker.yaml", "labels.yaml", "mapping.yaml"):
        (other / name).write_text("{}\n", encoding="utf-8")
    with Writer(other / "session", version=9) as writer:
        writer.add_connection(
            "/pedal/wrench",
            "geometry_msgs/msg/WrenchStamped",
            typestore=get_typestore(Stores.ROS2_JAZZY),
        )
    with pytest.raises(graph.BringupError, match="no /camera/rgbd"):
        graph.session_specs(other, None, 1.0)


@pytest.mark.parametrize(
    ("text", "full"),
    [
        ("", ""),
        ("/", ""),
        ("station1", "/station1"),
        ("/lab/station_2", "/lab/station_2"),
        ("station1/", "/station1"),
    ],
)
def test_namespaces_are_made_full(text, full):
    assert graph.full_namespace(text) == full


@pytest.mark.parametrize("text", ["1station", "station-1", "a//b", "a b", "~/x"])
def test_namespaces_ros_refuses_are_refused(text):
    with pytest.raises(graph.BringupError, match="namespace"):
        graph.full_namespace(text)


def test_ready_lines_are_recognised_in_any_namespace():
    pattern = graph.NodeSpec("marker_tracker", "tracker", ready="tracking ").ready_pattern()
    assert pattern.search("[INFO] [1766.2] [tracker]: tracking 13 markers from /camera/rgbd")
    assert pattern.search("[INFO] [1766.2] [station1.tracker]: tracking 13 markers")
    assert pattern.search("[INFO] [1766.2] [lab.station1.tracker]: tracking 13 markers")
    assert not pattern.search("[INFO] [1766.2] [station1.mytracker]: tracking 13 markers")
    assert not pattern.search("[INFO] [1766.2] [biomech]: tracking 13 markers")


def test_launch_arguments_carry_the_namespace_file_and_only_set_parameters():
    spec = graph.NodeSpec("rgbd_camera", "player", {"bag": "b", "topics": ("/a",), "rate": None})
    arguments = graph.launch_node_arguments(spec, "station1")
    assert arguments["namespace"] == "/station1" and arguments["name"] == "player"
    assert arguments["package"] == "rgbd_camera" and arguments["executable"] == "player"
    shipped, values = arguments["parameters"]
    assert shipped.endswith("share/rgbd_camera/config/player_params.yaml")
    assert values == {"bag": "b", "topics": ["/a"]}  # unset: the file's or the node's default
    assert graph.launch_node_arguments(spec)["namespace"] == ""


def test_the_command_line_names_the_namespace_and_the_shipped_parameters():
    spec = graph.NodeSpec(
        "marker_tracker", "tracker", {"config_file": "t.yaml", "labels_file": None}
    )
    command = spec.command("/station1")
    assert Path(command[0]).parts[-3:] == ("lib", "marker_tracker", "tracker")
    assert command[command.index("--params-file") + 1].endswith("config/tracker_params.yaml")
    assert command[-2:] == ["-r", "__ns:=/station1"]
    assert "config_file:='t.yaml'" in command and not any("labels_file" in c for c in command)
    assert "__ns:=" not in " ".join(spec.command())
