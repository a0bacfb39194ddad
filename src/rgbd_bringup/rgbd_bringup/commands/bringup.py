"""Bring up the node graph without `ros2 launch` (pip-only Jazzy has no launch).

    python -m rgbd_bringup.commands.bringup --session DIR [--record OUT] [--rate 1.0] [--restamp]
        [--mapping YAML] [--namespace NS] [--fastdds-profile XML | --no-fastdds-profile]
        [--quiet]
    python -m rgbd_bringup.commands.bringup --live [--tracker-config YAML --labels YAML
        --mapping YAML] [--camera-source synthetic|folder|realsense|realsense_file ...]
    either with [--view [--view-port 8765]]: the live view for the Foxglove app

Starts the graph of `rgbd_bringup.graph` (the one the launch files of a full Jazzy
install start too), each node as its own process (`install/<pkg>/lib/<pkg>/<exe>
--ros-args --params-file share/<pkg>/config/<exe>_params.yaml -p ... [-r __ns:=/NS]`):
`marker_tracker tracker`, `biomech_pipeline biomech`, `biomech_pipeline emg`,
optionally `rgbd_camera recorder` (the output topics into OUT) and
`biomech_pipeline viewer` (--view: ws://127.0.0.1:PORT for the Foxglove app), then the
source: `rgbd_camera player` replaying DIR/session (a session written by
`biomech_pipeline simulate`, or any folder holding session/, tracker.yaml,
labels.yaml, mapping.yaml; --mapping replaces the last, e.g. by a scaled one
from `biomech_pipeline scale`) or, with --live, `rgbd_camera camera`. Each node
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
import sys
from pathlib import Path

from rgbd_bringup.graph import BringupError, full_namespace, live_specs, session_specs, with_viewer
from rgbd_bringup.supervisor import PROFILE_VARIABLE, run, shipped_profile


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
            specs = live_specs(
                args.tracker_config,
                args.labels,
                args.mapping,
                args.record,
                args.camera_source,
                args.camera_path,
                args.camera_rate,
            )
    except BringupError as err:
        print(f"bringup: {err}", file=sys.stderr)
        return 2
    if args.view:
        mapping = args.mapping or (args.session / "mapping.yaml" if args.session else None)
        specs = with_viewer(specs, args.view_port, mapping)
    return run(specs, env, quiet=args.quiet, source_ends=bool(args.session), namespace=namespace)


if __name__ == "__main__":
    sys.exit(main())
