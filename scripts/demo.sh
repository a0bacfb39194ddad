#!/usr/bin/env bash
# `make demo`: runs the main job as far as it is built (called after setup).
#
# The full demo (ARCHITECTURE.md §6) synthesizes a hand-cycling session,
# replays it through the real node graph (player -> tracker -> biomech, emg),
# records the outputs, validates them and writes out/demo/. Each stage is
# added by its issue; until then this script runs the stages that exist and
# names the ones that do not. It never prints made-up results.
set -euo pipefail
ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$ROOT"
# shellcheck source=/dev/null
source scripts/ros_env.sh
ros_env_workspace
ros_env_isolate

python - <<'PY'
import importlib.metadata as md

import rclpy  # noqa: F401  (the environment imports)
from rgbd_camera.typestore import installed_msg_dir, rgbd_typestore

types = sorted(t for t in rgbd_typestore().types if t.startswith("rgbd_msgs/"))
print("RGBD upper-limb mocap — demo")
print(f"  ROS 2 Jazzy from PyPI: rclpy {md.version('ros-jazzy-rclpy')}, rmw_fastrtps_cpp")
print(f"  interfaces: {len(types)} rgbd_msgs messages from {installed_msg_dir()}")
print()
stages = [
    ("synthesize a hand-cycling session with ground truth", "issue 4"),
    ("replay it through player -> tracker -> biomech, emg", "issues 5, 3, 6"),
    ("record the outputs, validate, write out/demo/report", "issue 7"),
]
print("  stage                                                  status")
for stage, issue in stages:
    print(f"  {stage:54s} not built yet ({issue})")
print()
print("Nothing else to run yet: the workspace, interfaces and message helpers are in place;")
print("`make test` exercises them over real DDS and real bags.")
PY
