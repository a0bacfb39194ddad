"""`ros2` for the pip-only environment: the part of ros2cli this project's users need.

PyPI carries no ros2cli, so `env.sh` puts `scripts/pip_ros2/ros2` (which runs
this module) on PATH when no real `ros2` is there; on a full Jazzy install
the real one stays. Same arguments and output layout as ros2cli where they
overlap:

    ros2 run PKG EXE [ARGS...] [--ros-args ...]
    ros2 launch PKG FILE.launch.py [NAME:=VALUE ...]      (this project's launch files)
    ros2 bag play BAG [-r RATE] [-l] [--topics T ...] [--start-offset S] [--clock] [-d S]
    ros2 bag record [-o OUT] [-s mcap|sqlite3] (-a | TOPIC ...)
    ros2 bag info BAG
    ros2 topic list [-t] | echo TOPIC [--once] | hz TOPIC [--window N] | info TOPIC
    ros2 node list
    ros2 service call SERVICE TYPE [YAML]

The verbs run this workspace's own executables (player, recorder, bag_info,
`rgbd_bringup.commands.bringup`) or a short-lived rclpy node (topic, node,
service: `rgbd_camera.graph_node`). Any other verb is refused with the list
of these.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import Any

SUBSET = (
    "run",
    "launch",
    "bag play|record|info",
    "topic list|echo|hz|info",
    "node list",
    "service call",
)
# launch files this project ships -> how the pip-only environment runs them: the graphs
# through `rgbd_bringup.commands.bringup` (launch argument -> option), single nodes as their
# executable with the package's parameter file (launch argument -> parameter)
# view:=true is the flag --view
COMMON = {
    "view": "--view",
    "view_port": "--view-port",
    "namespace": "--namespace",
    "mapping": "--mapping",
    "record": "--record",
}
GRAPHS = {
    ("rgbd_bringup", "session_replay.launch.py"): (
        ["--session"],
        {"session": "--session", "rate": "--rate", **COMMON},
    ),
    ("rgbd_bringup", "live.launch.py"): (
        ["--live"],
        {
            "tracker_config": "--tracker-config",
            "labels": "--labels",
            "camera_source": "--camera-source",
            "camera_path": "--camera-path",
            **COMMON,
        },
    ),
}
NODES = {
    ("marker_tracker", "tracker.launch.py"): (
        "tracker",
        {"config": "config_file", "labels": "labels_file"},
    ),
    ("rgbd_camera", "camera.launch.py"): ("camera", {"source": "source", "path": "path"}),
}
REQUIRED = {
    "session_replay.launch.py": "session",
    "live.launch.py": "tracker_config",
    "tracker.launch.py": "config",
}
DISCOVERY_S = 0.5  # a listing waits this long for discovery, and until the graph settles
DISCOVERY_MAX_S = 3.0
TRUNCATE = 128  # ros2 topic echo's default truncate length (array elements, characters)


class CliError(RuntimeError):
    """A command line that cannot be run (unknown verb, package, executable, topic)."""


def executable(package: str, name: str) -> Path:
    """The installed executable `name` of `package` (lib/PACKAGE/NAME in its prefix)."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        folder = Path(get_package_prefix(package)) / "lib" / package
    except PackageNotFoundError as err:
        raise CliError(f"package '{package}' not found") from err
    path = folder / name
    if not os.access(path, os.X_OK):
        available = sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []
        raise CliError(
            f"no executable '{name}' in package '{package}'; available:"
            f" {', '.join(available) or 'none'}"
        )
    return path


def share(package: str) -> Path:
    """The share folder of an installed package."""
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory(package))


def ros_string(value: str) -> str:
    """A parameter value as a YAML string for `-p NAME:=VALUE` (paths that look numeric)."""
    return "'" + str(value).replace("'", "''") + "'"


def run_executable(package: str, name: str, args: list[str]) -> None:
    """Replace this process by the executable (as `ros2 run` does)."""
    path = executable(package, name)
    os.execv(str(path), [str(path), *args])


def launch(package: str, file: str, arguments: list[str]) -> None:
    """Run one of this project's launch files the pip-only way (see GRAPHS and NODES)."""
    values = {}
    for item in arguments:
        name, sep, value = item.partition(":=")
        if not sep:
            raise CliError(f"launch argument {item!r}: expected NAME:=VALUE")
        values[name] = value
    key = (package, file)
    if key not in GRAPHS and key not in NODES:
        known = ", ".join(f"{p} {f}" for p, f in [*GRAPHS, *NODES])
        raise CliError(
            f"launch file '{file}' of '{package}' is not one this pip-only ros2 runs;"
            f" known: {known}"
        )
    table = GRAPHS[key][1] if key in GRAPHS else NODES[key][1]
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise CliError(f"{file} has no argument {unknown}; arguments: {', '.join(table)}")
    if REQUIRED.get(file) and not values.get(REQUIRED[file]):
        raise CliError(f"{file} needs {REQUIRED[file]}:=...")
    if key in GRAPHS:
        first, options = GRAPHS[key]
        command = [sys.executable, "-m", "rgbd_bringup.commands.bringup"]
        if first == ["--live"]:
            command.append("--live")
        for name, value in values.items():
            if name == "view":
                if value.lower() not in ("true", "false"):
                    raise CliError(f"view:={value}: expected true or false")
                command += ["--view"] if value.lower() == "true" else []
            elif value:
                command += [options[name], value]
        os.execv(sys.executable, command)
    name, parameters = NODES[key]
    params = share(package) / "config" / f"{name}_params.yaml"
    ros_args = ["--ros-args", "--params-file", str(params)]
    for launch_name, value in values.items():
        ros_args += ["-p", f"{parameters[launch_name]}:={ros_string(value)}"]
    run_executable(package, name, ros_args)


def bag(argv: list[str]) -> None:
    """`ros2 bag play | record | info`."""
    parser = argparse.ArgumentParser(prog="ros2 bag")
    verbs = parser.add_subparsers(dest="verb", required=True)
    play = verbs.add_parser("play", help="replay a bag (rgbd_camera player)")
    play.add_argument("bag")
    play.add_argument("-r", "--rate", type=float, default=1.0)
    play.add_argument("-l", "--loop", action="store_true")
    play.add_argument("--topics", nargs="+", default=[])
    play.add_argument("--exclude-topics", nargs="+", default=[])
    play.add_argument("--start-offset", type=float, default=0.0, help="seconds")
    play.add_argument("--clock", action="store_true", help="publish /clock with the bag time")
    play.add_argument("-d", "--delay", type=float, default=0.0, help="wait before playing (s)")
    record = verbs.add_parser("record", help="record topics (rgbd_camera recorder)")
    record.add_argument("topics", nargs="*")
    record.add_argument("-a", "--all", action="store_true", help="every topic that appears")
    record.add_argument("-o", "--output", default="")
    record.add_argument("-s", "--storage", default="mcap", choices=("mcap", "sqlite3"))
    info = verbs.add_parser("info", help="a bag's topics, types and counts")
    info.add_argument("bag")
    args = parser.parse_args(argv)
    if args.verb == "info":
        from rgbd_camera.bag_summary import format_ros2cli, summarize

        if not Path(args.bag).exists():
            raise CliError(f"bag {args.bag} does not exist")
        print(format_ros2cli(summarize(Path(args.bag))))
        return
    if args.verb == "play":
        params = {
            "bag": ros_string(args.bag),
            "rate": repr(args.rate),
            "loop": str(args.loop).lower(),
            "start_offset_s": repr(args.start_offset),
            "publish_clock": str(args.clock).lower(),
            "delay_s": repr(args.delay),
        }
        for name, topics in (("topics", args.topics), ("exclude_topics", args.exclude_topics)):
            if topics:
                params[name] = "[" + ", ".join(ros_string(t) for t in topics) + "]"
        run_executable("rgbd_camera", "player", _ros_args(params))
    if bool(args.topics) == args.all:
        raise CliError("ros2 bag record: give topics or -a (every topic), not both or neither")
    output = args.output or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
    params = {
        "output": ros_string(output),
        "storage": ros_string(args.storage),
        "all_topics": str(args.all).lower(),
    }
    if args.topics:
        params["topics"] = "[" + ", ".join(ros_string(t) for t in args.topics) + "]"
    run_executable("rgbd_camera", "recorder", _ros_args(params))


def _ros_args(params: dict[str, str]) -> list[str]:
    out = ["--ros-args"]
    for name, value in params.items():
        out += ["-p", f"{name}:={value}"]
    return out


def hz_text(arrivals_s: list[float]) -> str:
    """ros2 topic hz's report of arrival times (s, increasing)."""
    import numpy as np

    periods = np.diff(np.asarray(arrivals_s, dtype=float))
    return (
        f"average rate: {1.0 / periods.mean():.3f}\n"
        f"\tmin: {periods.min():.3f}s max: {periods.max():.3f}s"
        f" std dev: {periods.std():.5f}s window: {periods.size + 1}"
    )


def message_yaml(message: Any, truncate: int = TRUNCATE) -> str:
    """A message in ros2 topic echo's YAML layout (block style, fields in order; arrays and
    strings longer than `truncate` cut, with '...')."""
    import yaml

    return yaml.dump(
        _plain(message, truncate),
        default_flow_style=False,
        sort_keys=False,
        width=float("inf"),
        allow_unicode=True,
    )


def _plain(value: Any, truncate: int) -> Any:
    """Messages as dicts, arrays as lists, numpy scalars as Python numbers."""
    if hasattr(value, "get_fields_and_field_types"):
        return {
            name: _plain(getattr(value, name), truncate)
            for name in value.get_fields_and_field_types()
        }
    if isinstance(value, (bytes, bytearray)):
        value = list(value)
    if isinstance(value, str):
        return value if len(value) <= truncate else value[:truncate] + "..."
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        items = [_plain(v, truncate) for v in value[:truncate]]
        return [*items, "..."] if len(value) > truncate else items
    return value


def set_fields(message: Any, values: dict) -> None:
    """Set a message's fields from a mapping (nested messages from nested mappings)."""
    fields = message.get_fields_and_field_types()
    for name, value in values.items():
        if name not in fields:
            raise CliError(
                f"{type(message).__name__} has no field '{name}'; fields: {', '.join(fields)}"
            )
        current = getattr(message, name)
        if isinstance(value, dict) and hasattr(current, "get_fields_and_field_types"):
            set_fields(current, value)
        else:
            try:
                setattr(message, name, value)
            except (TypeError, ValueError, AssertionError) as err:
                raise CliError(f"field '{name}' = {value!r}: {err}") from err


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from rgbd_camera import graph_node

    verbs = {
        "bag": bag,
        "topic": graph_node.topic,
        "node": graph_node.node,
        "service": graph_node.service,
    }
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    verb, rest = argv[0], argv[1:]
    try:
        if verb == "run":
            if len(rest) < 2:
                raise CliError("usage: ros2 run PACKAGE EXECUTABLE [ARGS...]")
            run_executable(rest[0], rest[1], rest[2:])
        elif verb == "launch":
            if len(rest) < 2:
                raise CliError("usage: ros2 launch PACKAGE FILE.launch.py [NAME:=VALUE ...]")
            launch(rest[0], rest[1], rest[2:])
        elif verb in verbs:
            verbs[verb](rest)
        else:
            raise CliError(
                f"'{verb}' is not in this pip-only ros2 (PyPI has no ros2cli); it"
                f" has: {', '.join(SUBSET)}. A full Jazzy install has them all."
            )
    except CliError as err:
        print(f"ros2: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0


if __name__ == "__main__":  # the module's own copy, so that graph_node's CliError is this one
    from rgbd_camera.ros2_cli import main as installed_main

    sys.exit(installed_main())
