"""The live system on a full Jazzy install: camera, tracker, biomech and EMG nodes.

    ros2 launch biomech_pipeline live.launch.py tracker_config:=tracker.yaml labels:=labels.yaml
        [mapping:=mapping.yaml] [camera_source:=realsense] [camera_path:=...] [record:=OUT]
        [view:=true [view_port:=8765]]

The same nodes and parameters as `python -m biomech_pipeline.bringup --live`.
A force-sensor driver publishing /pedal/wrench and an EMG driver publishing
/emg/raw are the lab's own.
"""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from biomech_pipeline.bringup import OUTPUT_TOPICS


def params(package: str, executable: str) -> object:
    """The package's shipped parameter file of `executable`."""
    return get_package_share_directory(package) + f"/config/{executable}_params.yaml"


def nodes(context: object) -> list:
    """The live graph."""
    value = {
        k: LaunchConfiguration(k).perform(context)
        for k in ("tracker_config", "labels", "mapping", "camera_source", "camera_path", "record")
    }
    mapping = {"mapping_file": value["mapping"]} if value["mapping"] else {}
    tracker = {"config_file": value["tracker_config"]}
    if value["labels"]:
        tracker["labels_file"] = value["labels"]
    graph = [
        Node(package="biomech_pipeline", executable="biomech", name="biomech", output="screen",
             parameters=[params("biomech_pipeline", "biomech"), mapping]),
        Node(package="biomech_pipeline", executable="emg", name="emg", output="screen",
             parameters=[params("biomech_pipeline", "emg"), mapping]),
        Node(package="marker_tracker", executable="tracker", name="tracker", output="screen",
             parameters=[params("marker_tracker", "tracker"), tracker]),
        Node(package="rgbd_camera", executable="camera", name="camera", output="screen",
             parameters=[params("rgbd_camera", "camera"),
                         {"source": value["camera_source"], "path": value["camera_path"]}]),
    ]  # fmt: skip
    if LaunchConfiguration("view").perform(context).lower() == "true":
        graph.insert(
            0,
            Node(
                package="biomech_pipeline",
                executable="viewer",
                name="viewer",
                output="screen",
                parameters=[
                    mapping,
                    {"port": int(LaunchConfiguration("view_port").perform(context))},
                ],
            ),
        )
    if value["record"]:
        recording = {"output": value["record"], "topics": list(OUTPUT_TOPICS)}
        graph.insert(
            0,
            Node(
                package="rgbd_camera",
                executable="recorder",
                name="recorder",
                output="screen",
                parameters=[params("rgbd_camera", "recorder"), recording],
            ),
        )
    return graph


def generate_launch_description() -> LaunchDescription:
    """Arguments: tracker_config, labels, mapping, camera_source, camera_path, record."""
    return LaunchDescription([
        DeclareLaunchArgument("tracker_config", description="tracker YAML"),
        DeclareLaunchArgument("labels", default_value="", description="labels YAML"),
        DeclareLaunchArgument("mapping", default_value="", description="mapping YAML"),
        DeclareLaunchArgument("camera_source", default_value="realsense"),
        DeclareLaunchArgument("camera_path", default_value=""),
        DeclareLaunchArgument("record", default_value="", description="bag of the outputs"),
        DeclareLaunchArgument("view", default_value="false",
                              description="true: the live view for the Foxglove app (viewer)"),
        DeclareLaunchArgument("view_port", default_value="8765", description="its port"),
        OpaqueFunction(function=nodes),
    ])  # fmt: skip
