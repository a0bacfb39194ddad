"""The camera node alone (full Jazzy install): `ros2 launch rgbd_camera camera.launch.py
source:=realsense_file path:=recording.bag`."""

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description() -> LaunchDescription:
    """Arguments: source, path."""
    params = get_package_share_directory("rgbd_camera") + "/config/camera_params.yaml"
    return LaunchDescription(
        [
            DeclareLaunchArgument("source", default_value="realsense"),
            DeclareLaunchArgument("path", default_value=""),
            Node(
                package="rgbd_camera",
                executable="camera",
                name="camera",
                output="screen",
                parameters=[
                    params,
                    {"source": LaunchConfiguration("source"), "path": LaunchConfiguration("path")},
                ],
            ),
        ]
    )
