"""The tracker node alone (full Jazzy install): `ros2 launch marker_tracker tracker.launch.py
config:=tracker.yaml labels:=labels.yaml`."""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """Arguments: config (tracker YAML), labels (labels YAML)."""
    share = get_package_share_directory("marker_tracker")
    return LaunchDescription(
        [
            DeclareLaunchArgument("config", description="tracker YAML"),
            DeclareLaunchArgument("labels", default_value=""),
            Node(
                package="marker_tracker",
                executable="tracker",
                name="tracker",
                output="screen",
                parameters=[
                    share + "/config/tracker_params.yaml",
                    {
                        "config_file": LaunchConfiguration("config"),
                        "labels_file": LaunchConfiguration("labels"),
                    },
                ],
            ),
        ]
    )
