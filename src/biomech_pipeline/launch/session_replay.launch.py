"""Replay a recorded session through the node graph (full Jazzy install).

    ros2 launch biomech_pipeline session_replay.launch.py session:=/path/to/session [record:=OUT]
        [view:=true [view_port:=8765]]

The same nodes, parameter files and parameters as the pip-only
`python -m biomech_pipeline.bringup --session DIR [--record OUT]`.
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
    """The graph for the given session folder."""
    session = LaunchConfiguration("session").perform(context)
    record = LaunchConfiguration("record").perform(context)
    rate = float(LaunchConfiguration("rate").perform(context))
    mapping = {"mapping_file": f"{session}/mapping.yaml"}
    graph = [
        Node(package="biomech_pipeline", executable="biomech", name="biomech", output="screen",
             parameters=[params("biomech_pipeline", "biomech"), mapping]),
        Node(package="biomech_pipeline", executable="emg", name="emg", output="screen",
             parameters=[params("biomech_pipeline", "emg"), mapping]),
        Node(package="marker_tracker", executable="tracker", name="tracker", output="screen",
             parameters=[params("marker_tracker", "tracker"),
                         {"config_file": f"{session}/tracker.yaml",
                          "labels_file": f"{session}/labels.yaml"}]),
        Node(package="rgbd_camera", executable="player", name="player", output="screen",
             parameters=[params("rgbd_camera", "player"),
                         {"bag": f"{session}/session", "rate": rate,
                          "topics": ["/camera/rgbd", "/pedal/wrench", "/emg/raw"],
                          "wait_for_topics": ["/camera/rgbd", "/emg/raw"]}]),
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
    if record:
        graph.append(Node(package="rgbd_camera", executable="recorder", name="recorder",
                          output="screen", parameters=[params("rgbd_camera", "recorder"),
                                                       {"output": record, "topics":
                                                        list(OUTPUT_TOPICS)}]))  # fmt: skip
    return graph


def generate_launch_description() -> LaunchDescription:
    """Arguments: session (folder), record (bag to create, optional), rate (speed factor)."""
    return LaunchDescription([
        DeclareLaunchArgument("session", description="session folder (session/, tracker.yaml,"
                              " labels.yaml, mapping.yaml)"),
        DeclareLaunchArgument("record", default_value="", description="bag of the outputs"),
        DeclareLaunchArgument("view", default_value="false",
                              description="true: the live view for the Foxglove app (viewer)"),
        DeclareLaunchArgument("view_port", default_value="8765", description="its port"),
        DeclareLaunchArgument("rate", default_value="1.0", description="replay speed factor"),
        OpaqueFunction(function=nodes),
    ])  # fmt: skip
