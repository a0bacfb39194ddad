"""Bring up the node graph without `ros2 launch` (pip-only Jazzy has no launch).

    python -m rgbd_bringup.bringup --session DIR [--record OUT] [--rate 1.0] [--restamp]
        [--mapping YAML] [--namespace NS] [--fastdds-profile XML | --no-fastdds-profile]
        [--quiet]
    python -m rgbd_bringup.bringup --live [--tracker-config YAML --labels YAML
        --mapping YAML] [--camera-source synthetic|folder|realsense|realsense_file ...]
    either with [--view [--view-port 8765]]: the live view for the Foxglove app

Starts the graph of `rgbd_bringup.graph` (the one the launch files of a full Jazzy
install start too), each node as its own process (`install/<pkg>/lib/<pkg>/<exe>
--ros-args --params-file share/<pkg>/config/<exe>_params.yaml -p ... [-r __ns:=/NS]`):
`marker_tracker tracker`, `biomech_pipeline biomech`, `biomech_pipeline emg`,
optionally `rgbd_camera recorder` (the output topics into OUT) and
`biomech_pipeline viewer` (--view: ws://127.0.0.1:PORT for the Foxglove app), then the
source: `rgbd_camera player` replaying DIR/session (a session written by
`biomech_pipeline.simulate`, or any folder holding session/, tracker.yaml,
labels.yaml, mapping.yaml; --mapping replaces the last, e.g. by a scaled one
from `biomech_pipeline.scale`) or, with --live, `rgbd_camera camera`. Each node
is started after the previous one reported it is ready; the player waits for
the tracker's and EMG node's subscriptions, so no frame is lost. With a
session, when the player reaches the end of the bag every node is stopped
with SIGINT (as Ctrl-C), in order, the recorder last, and waited for (killed
after a timeout): no orphan process. Ctrl-C (SIGINT), SIGTERM and SIGHUP stop
everything the same way. With --live the camera node is the source and runs
until stopped; `--camera-source synthetic --camera-path SESSION_BAG` makes it a
camera test double looping a recorded session's frames at the camera rate.
Arguments are checked before any node starts (exit code 2 with a message).
The exit code is 0 when every node exited cleanly. At the end, the CPU time each
node used (user + system, from the kernel's accounting of the reaped process) is
printed, split at the moment the whole graph was up: `bringup: CPU s per node
(start-up + running): tracker 1.52+4.10, ...`, then how long it ran from that moment
to the last node's exit: `bringup: graph up for 10.21 s` (a node's share of a core is
its running CPU time over that).

With --namespace station1 every node runs in /station1 (/station1/markers,
/station1/tracker/reset, ...; the session bag replayed into it, the recorded bag holding
/station1/... names): several graphs share one DDS domain side by side.

The Fast DDS profile is --fastdds-profile, else the one FASTRTPS_DEFAULT_PROFILES_FILE
already names, else rgbd_bringup's `config/fastdds_shm.xml` (shared memory with a
32 MB segment, for 2 MB frames).
The ROS environment (ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE) is
passed on unchanged.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from rgbd_bringup.graph import (
    BringupError,
    NodeSpec,
    full_namespace,
    live_specs,
    session_specs,
    stop_order,
    with_viewer,
)

# Ctrl-C, a supervisor's or `kill`'s SIGTERM, a closed terminal's SIGHUP: each stops the graph.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
PROFILE_VARIABLE = "FASTRTPS_DEFAULT_PROFILES_FILE"


class NodeProcess:
    """A started node: its output is echoed with a prefix and kept for readiness checks;
    once it has exited, `cpu_s` is the CPU time (s, user + system) it used."""

    def __init__(self, spec: NodeSpec, env: dict[str, str], quiet: bool,
                 namespace: str = "") -> None:  # fmt: skip
        self.spec = spec
        self.name = f"{spec.package}/{spec.executable}"
        self.lines: list[str] = []
        self.process = subprocess.Popen(
            spec.command(namespace),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
        )
        self._reader = threading.Thread(target=self._read, args=(quiet,), daemon=True)
        self._reader.start()
        self.cpu_s: float | None = None
        self.startup_cpu_s: float | None = None

    def mark_started(self) -> None:
        """Note the CPU time used so far (start-up: imports, models; Linux /proc)."""
        try:
            fields = Path(f"/proc/{self.process.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return
        self.startup_cpu_s = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def exited(self) -> bool:
        """Whether the process has exited (reaped with its resource usage: `cpu_s`)."""
        if self.process.returncode is not None:
            return True
        try:
            pid, status, usage = os.wait4(self.process.pid, os.WNOHANG)
        except ChildProcessError:  # reaped elsewhere: its exit code only
            return self.process.poll() is not None
        if pid == 0:
            return False
        self.process.returncode = os.waitstatus_to_exitcode(status)
        self.cpu_s = usage.ru_utime + usage.ru_stime
        return True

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
        pattern = self.spec.ready_pattern()
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if (
                sum(bool(pattern.search(line)) for line in list(self.lines))
                >= self.spec.ready_count
            ):
                return
            if self.exited():
                self._reader.join(timeout=1.0)
                tail = "\n  ".join(self.lines[-8:])
                raise BringupError(
                    f"{self.name} exited with {self.process.returncode} while starting:\n  {tail}"
                )
            time.sleep(0.05)
        raise BringupError(f"{self.name} did not report ready within {timeout_s} s")

    def stop(self, timeout_s: float) -> int:
        """SIGINT, wait, kill after the timeout; the exit code."""
        if not self.exited():
            self.process.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        while not self.exited() and time.monotonic() < deadline:
            time.sleep(0.02)
        if not self.exited():
            os.killpg(self.process.pid, signal.SIGKILL)
            while not self.exited():
                time.sleep(0.02)
        self._reader.join(timeout=2.0)
        return self.process.returncode


def run(
    specs: list[NodeSpec],
    env: dict[str, str],
    quiet: bool = False,
    ready_timeout_s: float = 60.0,
    stop_timeout_s: float = 20.0,
    source_ends: bool = True,
    namespace: str = "",
) -> int:
    """Start `specs` in order in `namespace` (full, '' the root); when the last (the source)
    exits, stop the others (`graph.stop_order`); the exit code."""
    started: list[NodeProcess] = []
    interrupted = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: interrupted.set()) for sig in STOP_SIGNALS}
    code = 0
    up_since = None
    try:
        for spec in specs:
            if interrupted.is_set():
                break
            node = NodeProcess(spec, env, quiet, namespace)
            started.append(node)
            node.wait_ready(ready_timeout_s)
        source = started[-1] if started and source_ends else None
        for node in started:
            node.mark_started()
        up_since = time.monotonic()
        while not interrupted.is_set():
            if source is not None and source.exited():
                code = source.process.returncode
                break
            dead = [n for n in started if n is not source and n.exited()]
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
        # each node takes what it was sent, works it and waits for its outputs'
        # acknowledgements before it goes (ros_node.finish), so nothing in flight is lost
        by_spec = {id(n.spec): n for n in started}
        order = [by_spec[id(s)] for s in stop_order([n.spec for n in started])]
        for node in order:
            exit_code = node.stop(stop_timeout_s)
            if exit_code not in (0, -signal.SIGINT) and code == 0:
                code = 1
                print(f"bringup: {node.name} exited with {exit_code}", file=sys.stderr)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        measured = [n for n in started if n.cpu_s is not None and n.startup_cpu_s is not None]
        used = [f"{n.spec.executable} {n.startup_cpu_s:.2f}+{n.cpu_s - n.startup_cpu_s:.2f}"
                for n in measured]  # fmt: skip
        if used:
            print(f"bringup: CPU s per node (start-up + running): {', '.join(used)}", flush=True)
        if up_since is not None:
            print(f"bringup: graph up for {time.monotonic() - up_since:.2f} s", flush=True)
    return code


def shipped_profile() -> Path | None:
    """rgbd_bringup's config/fastdds_shm.xml (installed), if found."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        path = Path(get_package_share_directory("rgbd_bringup")) / "config" / "fastdds_shm.xml"
    except PackageNotFoundError:
        return None
    return path if path.exists() else None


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
    parser.add_argument(
        "--camera-source",
        default="realsense",
        help="camera node source (--live): realsense, realsense_file, folder or synthetic",
    )
    parser.add_argument(
        "--camera-path",
        type=Path,
        help="realsense_file: SDK .bag; folder: PNG folder; synthetic: a session bag to loop",
    )
    parser.add_argument(
        "--camera-rate",
        type=float,
        default=0.0,
        help="frames per second of a file, folder or synthetic camera (0: the recorded)",
    )
    profile = parser.add_mutually_exclusive_group()
    profile.add_argument("--fastdds-profile", type=Path, help="Fast DDS XML profile")
    profile.add_argument("--no-fastdds-profile", action="store_true", help="DDS defaults")
    parser.add_argument(
        "--view",
        action="store_true",
        help="also start the live view for the Foxglove app (viewer node)",
    )
    parser.add_argument(
        "--view-port",
        type=int,
        default=8765,
        help="its port on 127.0.0.1 (default 8765, the app's default)",
    )
    parser.add_argument(
        "--namespace",
        default="",
        help="run the whole graph in this namespace (e.g. station1: /station1/markers, ...)",
    )
    parser.add_argument("--quiet", action="store_true", help="do not echo node output")
    args = parser.parse_args(argv)
    env = dict(os.environ)
    if not args.no_fastdds_profile:
        xml = args.fastdds_profile or env.get(PROFILE_VARIABLE) or shipped_profile()
        if xml:
            env[PROFILE_VARIABLE] = str(Path(xml).resolve())
    try:
        namespace = full_namespace(args.namespace)
        if args.session:
            specs = session_specs(args.session, args.record, args.rate, args.restamp, args.mapping)
        else:
            specs = live_specs(args.tracker_config, args.labels, args.mapping, args.record,
                               args.camera_source, args.camera_path, args.camera_rate)  # fmt: skip
    except BringupError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2
    if args.view:
        mapping = args.mapping or (args.session / "mapping.yaml" if args.session else None)
        specs = with_viewer(specs, args.view_port, mapping)
    return run(specs, env, quiet=args.quiet, source_ends=bool(args.session), namespace=namespace)


if __name__ == "__main__":
    sys.exit(main())
