"""Replay a recorded session through the node graph (full Jazzy install).

    ros2 launch rgbd_bringup session_replay.launch.py session:=/path/to/session [record:=OUT]
        [rate:=1.0] [mapping:=YAML] [namespace:=station1] [view:=true [view_port:=8765]]

The nodes and parameters of `rgbd_bringup.graph.session_specs`, the ones the pip-only
`python -m rgbd_bringup.commands.bringup --session DIR` starts (here all at once; the player
waits for the tracker's and EMG node's subscriptions).
"""

from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from rgbd_bringup import graph


def nodes(context: object) -> list:
    """The graph for the given session folder."""
    value = {
        k: LaunchConfiguration(k).perform(context)
        for k in ("session", "record", "rate", "mapping", "namespace", "view", "view_port")
    }
    session = Path(value["session"])
    mapping = Path(value["mapping"]) if value["mapping"] else None
    specs = graph.session_specs(
        session,
        Path(value["record"]) if value["record"] else None,
        float(value["rate"]),
        mapping_file=mapping,
    )
    if value["view"].lower() == "true":
        specs = graph.with_viewer(
            specs, int(value["view_port"]), mapping or session / "mapping.yaml"
        )
    return [Node(**graph.launch_node_arguments(s, value["namespace"])) for s in specs]


def generate_launch_description() -> LaunchDescription:
    """Arguments: session, record, rate, mapping, namespace, view, view_port."""
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "session",
                description="session folder (session/, tracker.yaml, labels.yaml, mapping.yaml)",
            ),
            DeclareLaunchArgument("rate", default_value="1.0", description="replay speed factor"),
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, default, text in graph.COMMON_LAUNCH_ARGUMENTS
            ),
            OpaqueFunction(function=nodes),
        ]
    )
