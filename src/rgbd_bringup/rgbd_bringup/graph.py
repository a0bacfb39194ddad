"""The node graph, defined once: which nodes a session or the live system runs, their
parameters, the order they start in, the log line each reports ready with, the order
they stop in.

Both ways of starting it read this module: the pip-only bring-up (`rgbd_bringup.commands.bringup`,
one process per node, each started once the previous one is ready) and the launch files of
a full Jazzy install (`launch_node_arguments`, for `launch_ros.actions.Node`). Every node
takes the graph's namespace (`--namespace station1`, `namespace:=station1`): the nodes use
relative names (`rgbd_camera.topics`), so the whole graph then lives under /station1 and
several graphs share one DDS domain. ROS-free (ament_index for the installed files only).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

from rgbd_camera import topics

# The live camera waits this long (s) for the tracker's subscription before its first frame, so
# the first frames (the one a labels file was made for) are not lost to DDS discovery.
CAMERA_WAITS_FOR_TRACKER_S = 15.0
# a ROS namespace: tokens of letters, digits and '_', not starting with a digit, '/'-separated
NAMESPACE = re.compile(r"/?[A-Za-z_][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*/?")


# launch arguments both graphs' launch files take: (name, default, description)
COMMON_LAUNCH_ARGUMENTS = (
    ("record", "", "bag of the outputs (empty: none)"),
    ("mapping", "", "mapping YAML (empty: the session's, or the default model live)"),
    ("namespace", "", "namespace of the whole graph (e.g. station1; empty: the root)"),
    ("view", "false", "true: the live view for the Foxglove app (viewer)"),
    ("view_port", "8765", "its port"),
)


class BringupError(RuntimeError):
    """A graph that cannot be brought up (missing files, bad options, a node that did not
    start)."""


@dataclass
class NodeSpec:
    """One node: its executable (also its node name), parameters (None: the package's
    parameter file or the node's default holds) and the start of the log message that says
    it is ready (`ready_count` times; empty: ready once started)."""

    package: str
    executable: str
    parameters: dict[str, object] = field(default_factory=dict)
    ready: str = ""
    ready_count: int = 1

    def ready_pattern(self) -> re.Pattern[str]:
        """The ready line as rcl logs it, `[INFO] [...] [station1.tracker]: tracking ...`
        (the logger is the node's name, prefixed by its namespace)."""
        return re.compile(rf"\[(?:\w+\.)*{re.escape(self.executable)}\]: {re.escape(self.ready)}")

    def parameter_file(self) -> Path | None:
        """The package's shipped `config/<executable>_params.yaml`, if any (installed)."""
        path = self._installed()[1] / "config" / f"{self.executable}_params.yaml"
        return path if path.exists() else None

    def command(self, namespace: str = "") -> list[str]:
        """The command line: the installed executable, its package's parameter file, the
        set parameters, the namespace (`-r __ns:=/station1`; empty: the root)."""
        prefix, _ = self._installed()
        exe = prefix / "lib" / self.package / self.executable
        if not exe.exists():
            raise BringupError(f"{exe} does not exist; rebuild the workspace (make setup)")
        command = [str(exe), "--ros-args"]
        params_file = self.parameter_file()
        if params_file is not None:
            command += ["--params-file", str(params_file)]
        for name, value in self.parameters.items():
            if value is not None:
                command += ["-p", f"{name}:={ros_value(value)}"]
        if namespace:
            command += ["-r", f"__ns:={namespace}"]
        return command

    def _installed(self) -> tuple[Path, Path]:
        """(install prefix, share folder) of the package."""
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_prefix,
            get_package_share_directory,
        )

        try:
            return (
                Path(get_package_prefix(self.package)),
                Path(get_package_share_directory(self.package)),
            )
        except PackageNotFoundError as err:
            raise BringupError(f"package {self.package} is not built/sourced: {err}") from err


def ros_value(value: object) -> str:
    """A parameter value as rcl's `-p name:=VALUE` parses it (YAML): strings quoted, so an
    empty string, `true` or `1` stay strings."""
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(ros_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    return str(value)


def full_namespace(text: str) -> str:
    """`station1` or `/lab/station1` as a full namespace (`/station1`); '' or '/': the root
    (''). BringupError for a name ROS refuses."""
    if text in ("", "/"):
        return ""
    if not NAMESPACE.fullmatch(text):
        raise BringupError(
            f"namespace {text!r}: use letters, digits and '_' in '/'-separated"
            " parts, none starting with a digit (e.g. station1)"
        )
    return "/" + text.strip("/")


def processing_specs(
    tracker_config: Path, labels: Path | None, mapping: Path | None
) -> list[NodeSpec]:
    """The nodes between the source and the recorder: biomech, emg, tracker (in start order)."""
    model = {"mapping_file": None if mapping is None else str(mapping)}
    tracker = {
        "config_file": str(tracker_config),
        "labels_file": None if labels is None else str(labels),
    }
    return [
        NodeSpec("biomech_pipeline", "biomech", model, "model "),
        NodeSpec("biomech_pipeline", "emg", model, "processing "),
        NodeSpec("marker_tracker", "tracker", tracker, "tracking "),
    ]


def recorder_spec(record: Path) -> NodeSpec:
    """The recorder of the session's outputs (topics.SESSION_OUTPUTS, in the graph's
    namespace) into the bag `record`; ready once it records them all."""
    parameters = {"output": str(record), "topics": list(topics.SESSION_OUTPUTS)}
    return NodeSpec(
        "rgbd_camera", "recorder", parameters, "recording /", len(topics.SESSION_OUTPUTS)
    )


def viewer_spec(port: int, mapping: Path | None) -> NodeSpec:
    """The live view for the Foxglove app on ws://127.0.0.1:`port`, of the model of
    `mapping` (None: the default model), ready once serving."""
    parameters = {"port": port, "mapping_file": None if mapping is None else str(mapping)}
    return NodeSpec("biomech_pipeline", "viewer", parameters, "live view on ")


def with_viewer(specs: list[NodeSpec], port: int, mapping: Path | None) -> list[NodeSpec]:
    """`specs` with the viewer started just before the source (the last node)."""
    return [*specs[:-1], viewer_spec(port, mapping), specs[-1]]


def stop_order(specs: list[NodeSpec]) -> list[NodeSpec]:
    """The order nodes are stopped in: the source first and back up the graph, the recorder
    last, so each node works off what it was sent and nothing in flight is lost."""
    return [s for s in reversed(specs) if s.executable != "recorder"] + [
        s for s in specs if s.executable == "recorder"
    ]


def _require_files(files: dict[str, Path | None]) -> None:
    """BringupError naming every given file (by its option) that does not exist."""
    missing = [
        f"{option} {path}"
        for option, path in files.items()
        if path is not None and not Path(path).exists()
    ]
    if missing:
        raise BringupError("not found: " + ", ".join(missing))


def session_specs(
    session: Path,
    record: Path | None,
    rate: float,
    restamp: bool = False,
    mapping_file: Path | None = None,
) -> list[NodeSpec]:
    """Nodes replaying a session folder (session/, tracker.yaml, labels.yaml, mapping.yaml
    unless `mapping_file` is given), the player last. The session bag is a root graph's
    (/camera/rgbd, ...); the player publishes it in the graph's namespace."""
    needed = {n: session / n for n in ("session", "tracker.yaml", "labels.yaml", "mapping.yaml")}
    if mapping_file is not None:
        needed["mapping.yaml"] = mapping_file
    missing = [str(p) for p in needed.values() if not p.exists()]
    if missing:
        raise BringupError(f"the session folder lacks {missing}")
    if not rate > 0:
        raise BringupError(f"--rate {rate}; expected > 0")
    specs = processing_specs(needed["tracker.yaml"], needed["labels.yaml"], needed["mapping.yaml"])
    if record is not None:
        specs.append(recorder_spec(record))
    from rosbags.rosbag2 import Reader

    with Reader(needed["session"]) as reader:
        inputs = [
            topics.in_root(t) for t in topics.SESSION_INPUTS if topics.in_root(t) in reader.topics
        ]
    rgbd, emg = topics.in_root(topics.RGBD), topics.in_root(topics.EMG_RAW)
    if rgbd not in inputs:
        raise BringupError(f"{needed['session']} has no {rgbd} topic to replay")
    specs.append(
        NodeSpec(
            "rgbd_camera",
            "player",
            {
                "bag": str(needed["session"]),
                "rate": float(rate),
                "topics": inputs,
                "restamp": restamp,
                "wait_for_topics": [rgbd, emg],
            },
            "playing ",
        )
    )
    return specs


def live_specs(
    tracker_config: Path | None,
    labels: Path | None,
    mapping: Path | None,
    record: Path | None,
    camera_source: str,
    camera_path: Path | None = None,
    camera_rate_hz: float = 0.0,
) -> list[NodeSpec]:
    """Nodes of the live system: the processing nodes, the recorder, the camera node last.

    Checked before anything starts: the files exist, the camera source is known and has the
    path it needs (`rgbd_camera.camera_sources.CameraSettings`); `camera_rate_hz` (0: the
    source's own) is for the file, folder and synthetic sources."""
    from rgbd_camera.camera_sources import CameraSettings, SourceError

    if tracker_config is None:
        raise BringupError("--live needs --tracker-config (and usually --labels)")
    _require_files(
        {
            "--tracker-config": tracker_config,
            "--labels": labels,
            "--mapping": mapping,
            "--camera-path": camera_path,
        }
    )
    if camera_rate_hz and camera_source == "realsense":
        raise BringupError(
            "--camera-rate: a RealSense streams at its profile's rate"
            " (rgb_camera.color_profile, e.g. 848,480,30)"
        )
    try:
        CameraSettings(
            source=camera_source,
            path="" if camera_path is None else str(camera_path),
            rate_hz=camera_rate_hz,
        )
    except SourceError as err:
        raise BringupError(f"camera: {err}") from err
    specs = processing_specs(tracker_config, labels, mapping)
    if record is not None:
        specs.append(recorder_spec(record))
    camera = {
        "source": camera_source,
        "path": None if camera_path is None else str(camera_path),
        "wait_for_subscriber_s": CAMERA_WAITS_FOR_TRACKER_S,
        "rate_hz": float(camera_rate_hz),
    }
    specs.append(NodeSpec("rgbd_camera", "camera", camera, "camera source "))
    return specs


def launch_node_arguments(spec: NodeSpec, namespace: str = "") -> dict[str, object]:
    """Keyword arguments of `launch_ros.actions.Node` starting `spec` as the bring-up does:
    same executable, node name, parameter file, parameters, namespace."""
    files = [str(p) for p in (spec.parameter_file(),) if p is not None]
    values = {
        name: list(v) if isinstance(v, tuple) else v
        for name, v in spec.parameters.items()
        if v is not None
    }
    return {
        "package": spec.package,
        "executable": spec.executable,
        "name": spec.executable,
        "namespace": full_namespace(namespace),
        "output": "screen",
        "parameters": [*files, values],
    }
