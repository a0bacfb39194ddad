"""The live system on a full Jazzy install: camera, tracker, biomech and EMG nodes.

    ros2 launch rgbd_bringup live.launch.py tracker_config:=tracker.yaml labels:=labels.yaml
        [mapping:=mapping.yaml] [camera_source:=realsense] [camera_path:=...] [record:=OUT]
        [namespace:=station1] [view:=true [view_port:=8765]]

The nodes and parameters of `rgbd_bringup.graph.live_specs`, the ones
`python -m rgbd_bringup.commands.bringup --live` starts (here all at once; the camera waits for
the tracker's subscription). A force-sensor driver publishing pedal/wrench and an EMG
driver publishing emg/raw (in the same namespace) are the lab's own.
"""

from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from rgbd_bringup import graph

FILES = ("tracker_config", "labels", "mapping", "camera_path", "record")


def nodes(context: object) -> list:
    """The live graph."""
    value = {
        k: LaunchConfiguration(k).perform(context)
        for k in (*FILES, "camera_source", "namespace", "view", "view_port")
    }
    path = {k: Path(value[k]) if value[k] else None for k in FILES}
    specs = graph.live_specs(
        path["tracker_config"],
        path["labels"],
        path["mapping"],
        path["record"],
        value["camera_source"],
        path["camera_path"],
    )
    if value["view"].lower() == "true":
        specs = graph.with_viewer(specs, int(value["view_port"]), path["mapping"])
    return [Node(**graph.launch_node_arguments(s, value["namespace"])) for s in specs]


def generate_launch_description() -> LaunchDescription:
    """Arguments: tracker_config, labels, mapping, camera_source, camera_path, record,
    namespace, view, view_port."""
    return LaunchDescription(
        [
            DeclareLaunchArgument("tracker_config", description="tracker YAML"),
            DeclareLaunchArgument("labels", default_value="", description="labels YAML"),
            DeclareLaunchArgument("camera_source", default_value="realsense"),
            DeclareLaunchArgument("camera_path", default_value=""),
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, default, text in graph.COMMON_LAUNCH_ARGUMENTS
            ),
            OpaqueFunction(function=nodes),
        ]
    )
