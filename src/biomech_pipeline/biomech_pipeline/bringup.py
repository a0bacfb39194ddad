"""Bring up the node graph without `ros2 launch` (pip-only Jazzy has no launch).

    python -m biomech_pipeline.bringup --session DIR [--record OUT] [--rate 1.0] [--restamp]
        [--mapping YAML] [--fastdds-profile XML | --no-fastdds-profile] [--quiet]
    python -m biomech_pipeline.bringup --live [--tracker-config YAML --labels YAML
        --mapping YAML] [--camera-source synthetic|folder|realsense|realsense_file ...]

Starts the same executables, parameters and topics as the launch files of a
full Jazzy install, each as its own process (`install/<pkg>/lib/<pkg>/<exe>
--ros-args --params-file share/<pkg>/config/<exe>_params.yaml -p ...`):
`marker_tracker tracker`, `biomech_pipeline biomech`, `biomech_pipeline emg`,
optionally `rgbd_camera recorder` (the output topics into OUT), then the
source: `rgbd_camera player` replaying DIR/session (a session written by
`biomech_pipeline.simulate`, or any folder holding session/, tracker.yaml,
labels.yaml, mapping.yaml; --mapping replaces the last, e.g. by a scaled one
from `biomech_pipeline.scale`) or, with --live, `rgbd_camera camera`. Each node
is started after the previous one reported it is ready; the player waits for
the tracker's and EMG node's subscriptions, so no frame is lost. With a
session, when the player reaches the end of the bag every node is stopped
with SIGINT (as Ctrl-C), in order, the recorder last, and waited for (killed
after a timeout): no orphan process. Ctrl-C stops everything the same way.
The exit code is 0 when every node exited cleanly.

The Fast DDS profile (shared memory with a 32 MB segment, for 2 MB
frames) is `config/fastdds_shm.xml` of the workspace unless told otherwise.
The ROS environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE) is
passed on unchanged.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

OUTPUT_TOPICS = (
    "/markers", "/tracker/timing", "/emg/activation", "/biomech/joint_states",
    "/biomech/kinematics", "/biomech/joint_torques", "/biomech/muscle_forces", "/biomech/timing",
)  # fmt: skip
SESSION_INPUTS = ("/camera/rgbd", "/pedal/wrench", "/emg/raw")


class BringupError(RuntimeError):
    """A graph that could not be brought up (missing files, a node that did not start)."""


@dataclass
class NodeSpec:
    """One node process: executable, parameters, and the log line that says it is ready."""

    package: str
    executable: str
    parameters: dict[str, object] = field(default_factory=dict)
    ready: str = ""
    ready_count: int = 1

    def command(self) -> list[str]:
        """The command line (installed executable, package params file, overrides)."""
        from ament_index_python.packages import (
            PackageNotFoundError,
            get_package_prefix,
            get_package_share_directory,
        )

        try:
            prefix = Path(get_package_prefix(self.package))
            share = Path(get_package_share_directory(self.package))
        except PackageNotFoundError as err:
            raise BringupError(f"package {self.package} is not built/sourced: {err}") from err
        exe = prefix / "lib" / self.package / self.executable
        if not exe.exists():
            raise BringupError(f"{exe} does not exist; rebuild the workspace (make setup)")
        command = [str(exe), "--ros-args"]
        params_file = share / "config" / f"{self.executable}_params.yaml"
        if params_file.exists():
            command += ["--params-file", str(params_file)]
        for name, value in self.parameters.items():
            command += ["-p", f"{name}:={_ros_value(value)}"]
        return command


def _ros_value(value: object) -> str:
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(_ros_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


class NodeProcess:
    """A started node: its output is echoed with a prefix and kept for readiness checks."""

    def __init__(self, spec: NodeSpec, env: dict[str, str], quiet: bool) -> None:
        self.spec = spec
        self.name = f"{spec.package}/{spec.executable}"
        self.lines: list[str] = []
        self.process = subprocess.Popen(
            spec.command(), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
            bufsize=1, start_new_session=True,
        )  # fmt: skip
        self._reader = threading.Thread(target=self._read, args=(quiet,), daemon=True)
        self._reader.start()

    def _read(self, quiet: bool) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self.lines.append(line.rstrip())
            if not quiet:
                print(f"[{self.spec.executable}] {line.rstrip()}", flush=True)

    def wait_ready(self, timeout_s: float) -> None:
        """Wait for the spec's ready line(s); BringupError if the node dies or times out."""
        if not self.spec.ready:
            return
        pattern = re.compile(self.spec.ready)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if (
                sum(bool(pattern.search(line)) for line in list(self.lines))
                >= self.spec.ready_count
            ):
                return
            if self.process.poll() is not None:
                self._reader.join(timeout=1.0)
                tail = "\n  ".join(self.lines[-8:])
                raise BringupError(
                    f"{self.name} exited with {self.process.returncode} while starting:\n  {tail}"
                )
            time.sleep(0.05)
        raise BringupError(f"{self.name} did not report ready within {timeout_s} s")

    def stop(self, timeout_s: float) -> int:
        """SIGINT, wait, kill after the timeout; the exit code."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        self._reader.join(timeout=2.0)
        return self.process.returncode


def session_specs(
    session: Path,
    record: Path | None,
    rate: float,
    restamp: bool = False,
    mapping_file: Path | None = None,
) -> list[NodeSpec]:
    """Nodes replaying a session folder (session/, tracker.yaml, labels.yaml, mapping.yaml
    unless `mapping_file` is given)."""
    needed = {n: session / n for n in ("session", "tracker.yaml", "labels.yaml", "mapping.yaml")}
    if mapping_file is not None:
        needed["mapping.yaml"] = mapping_file
    missing = [str(p) for p in needed.values() if not p.exists()]
    if missing:
        raise BringupError(f"the session folder lacks {missing}")
    mapping = str(needed["mapping.yaml"])
    specs = [
        NodeSpec("biomech_pipeline", "biomech", {"mapping_file": mapping}, r"\[biomech\]: model "),
        NodeSpec("biomech_pipeline", "emg", {"mapping_file": mapping}, r"\[emg\]: processing "),
        NodeSpec("marker_tracker", "tracker", {"config_file": str(needed["tracker.yaml"]),
                 "labels_file": str(needed["labels.yaml"])}, r"\[tracker\]: tracking "),
    ]  # fmt: skip
    if record is not None:
        specs.append(NodeSpec("rgbd_camera", "recorder",
                              {"output": str(record), "topics": list(OUTPUT_TOPICS)},
                              r"\[recorder\]: recording /", len(OUTPUT_TOPICS)))  # fmt: skip
    from rosbags.rosbag2 import Reader

    with Reader(needed["session"]) as reader:
        inputs = [t for t in SESSION_INPUTS if t in reader.topics]
    if "/camera/rgbd" not in inputs:
        raise BringupError(f"{needed['session']} has no /camera/rgbd topic to replay")
    specs.append(NodeSpec("rgbd_camera", "player", {
        "bag": str(needed["session"]), "rate": float(rate), "topics": inputs, "restamp": restamp,
        "wait_for_topics": ["/camera/rgbd", "/emg/raw"]}, r"\[player\]: playing "))  # fmt: skip
    return specs


def run(
    specs: list[NodeSpec],
    env: dict[str, str],
    quiet: bool = False,
    ready_timeout_s: float = 60.0,
    stop_timeout_s: float = 20.0,
    source_ends: bool = True,
) -> int:
    """Start `specs` in order; when the last (the source) exits, stop the others; exit code."""
    started: list[NodeProcess] = []
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    code = 0
    try:
        for spec in specs:
            if interrupted.is_set():
                break
            node = NodeProcess(spec, env, quiet)
            started.append(node)
            node.wait_ready(ready_timeout_s)
        source = started[-1] if started and source_ends else None
        while not interrupted.is_set():
            if source is not None and source.process.poll() is not None:
                code = source.process.returncode
                time.sleep(1.0)  # let the last outputs arrive before stopping the graph
                break
            dead = [n for n in started if n is not source and n.process.poll() is not None]
            if dead:
                code = 1
                print(f"bringup: {dead[0].name} exited with {dead[0].process.returncode}",
                      file=sys.stderr)  # fmt: skip
                break
            time.sleep(0.1)
    except BringupError as err:
        print(f"bringup: {err}", file=sys.stderr)
        code = 2
    finally:
        # the source first, the recorder last, so nothing in flight is lost
        order = [n for n in reversed(started) if n.spec.executable != "recorder"]
        order += [n for n in started if n.spec.executable == "recorder"]
        for node in order:
            exit_code = node.stop(stop_timeout_s)
            if exit_code not in (0, -signal.SIGINT) and code == 0:
                code = 1
                print(f"bringup: {node.name} exited with {exit_code}", file=sys.stderr)
        signal.signal(signal.SIGINT, previous)
    return code


def workspace_profile() -> Path | None:
    """config/fastdds_shm.xml of the workspace this module was built from, if found."""
    candidates = [os.environ.get("RGBD_WORKSPACE", ""), *map(str, Path(__file__).parents)]
    for root in candidates:
        if root and (Path(root) / "config" / "fastdds_shm.xml").exists():
            return Path(root) / "config" / "fastdds_shm.xml"
    return None


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="bringup", description=__doc__.splitlines()[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--session", type=Path, help="session folder to replay")
    source.add_argument("--live", action="store_true", help="run the camera node as the source")
    parser.add_argument("--record", type=Path, help="record the output topics into this bag")
    parser.add_argument("--rate", type=float, default=1.0, help="replay speed factor")
    parser.add_argument(
        "--restamp",
        action="store_true",
        help="replay with stamps of the playback time (latency measurement)",
    )
    parser.add_argument("--tracker-config", type=Path, help="tracker YAML (--live)")
    parser.add_argument("--labels", type=Path, help="labels YAML (--live)")
    parser.add_argument("--mapping", type=Path, help="mapping YAML (--session: default its own)")
    parser.add_argument("--camera-source", default="realsense", help="camera node source (--live)")
    parser.add_argument("--camera-path", default="", help="folder or .bag of the camera source")
    profile = parser.add_mutually_exclusive_group()
    profile.add_argument("--fastdds-profile", type=Path, help="Fast DDS XML profile")
    profile.add_argument("--no-fastdds-profile", action="store_true", help="DDS defaults")
    parser.add_argument("--quiet", action="store_true", help="do not echo node output")
    args = parser.parse_args(argv)
    env = dict(os.environ)
    if not args.no_fastdds_profile:
        xml = args.fastdds_profile or workspace_profile()
        if xml is not None:
            env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(Path(xml).resolve())
    try:
        if args.session:
            specs = session_specs(args.session, args.record, args.rate, args.restamp, args.mapping)
        else:
            if not args.tracker_config:
                raise BringupError("--live needs --tracker-config (and usually --labels)")
            mapping = {"mapping_file": str(args.mapping)} if args.mapping else {}
            tracker = {"config_file": str(args.tracker_config)}
            if args.labels:
                tracker["labels_file"] = str(args.labels)
            specs = [
                NodeSpec("biomech_pipeline", "biomech", mapping, r"\[biomech\]: model "),
                NodeSpec("biomech_pipeline", "emg", mapping, r"\[emg\]: processing "),
                NodeSpec("marker_tracker", "tracker", tracker, r"\[tracker\]: tracking "),
            ]
            if args.record:
                recorder = {"output": str(args.record), "topics": list(OUTPUT_TOPICS)}
                ready = r"\[recorder\]: recording \["
                specs.append(NodeSpec("rgbd_camera", "recorder", recorder, ready))
            specs.append(NodeSpec("rgbd_camera", "camera", {"source": args.camera_source,
                                  "path": args.camera_path}, r"\[camera\]: "))  # fmt: skip
    except BringupError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2
    return run(specs, env, quiet=args.quiet, source_ends=bool(args.session))


if __name__ == "__main__":
    sys.exit(main())
