"""Benchmark: start-up of the pip-only `ros2` command's verbs (scripts/pip_ros2/ros2).

Per verb, wall time from the command's start to its end (list and info verbs end
once discovery settled; `echo --once` once a message arrived; `hz` and `play` to
their first report / first published message), with a player publishing a small
bag at 60 Hz in the same ROS domain (loopback discovery, a domain of its own).
Prints median and p95 over the runs, and the machine.

Usage (environment sourced): python benchmarks/bench_ros2_cli.py [--runs 10]
"""

from __future__ import annotations

import argparse
import os
import random
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import describe

WORKSPACE = Path(__file__).resolve().parents[1]
ROS2 = WORKSPACE / "scripts" / "pip_ros2" / "ros2"
sys.path.insert(0, str(WORKSPACE / "tests"))


def small_bag(folder: Path) -> Path:
    """/markers at 60 Hz for 10 s (random sample messages)."""
    from message_samples import sample, to_rclpy
    from rclpy.serialization import serialize_message

    from rgbd_camera.qos import QosSpec
    from rgbd_camera.recording import BagRecorder

    path = folder / "markers"
    recorder = BagRecorder(path)
    recorder.add_topic(
        "/markers", "rgbd_msgs/msg/MarkerArray", (QosSpec("reliable", "volatile", "keep_last", 10),)
    )
    rng = np.random.default_rng(0)
    for k in range(600):
        message = serialize_message(to_rclpy(sample("rgbd_msgs/msg/MarkerArray", rng)))
        recorder.write("/markers", message, 1_000_000_000 + int(k * 1e9 / 60))
    recorder.close()
    return path


def until_output(command: list[str], pattern: str, env: dict[str, str]) -> float:
    """Seconds from start until `pattern` appears in the output (the process then stopped)."""
    start = time.perf_counter()
    process = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    assert process.stdout is not None
    output = ""
    for line in process.stdout:
        output += line
        if re.search(pattern, output):
            break
    elapsed = time.perf_counter() - start
    process.terminate()
    process.wait(timeout=30)
    return elapsed


def main() -> None:
    """Each verb `--runs` times; median and p95 (s)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    args = parser.parse_args()
    env = dict(
        os.environ,
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(random.randint(101, 200)),
    )
    print(describe())
    with tempfile.TemporaryDirectory() as folder:
        bag = small_bag(Path(folder))
        verbs = {
            "ros2 --help": ([str(ROS2), "--help"], "ros2 run"),
            "ros2 run rgbd_camera bag_info --help": (
                [str(ROS2), "run", "rgbd_camera", "bag_info", "--help"],
                "usage",
            ),
            "ros2 bag info (600 messages)": ([str(ROS2), "bag", "info", str(bag)], "Topic:"),
            "ros2 topic list": ([str(ROS2), "topic", "list"], r"/markers\n"),
            "ros2 topic info /markers": ([str(ROS2), "topic", "info", "/markers"], "Sub"),
            "ros2 node list": ([str(ROS2), "node", "list"], r"/player\n"),
            "ros2 topic echo --once /markers": (
                [str(ROS2), "topic", "echo", "--once", "/markers"],
                "---",
            ),
            "ros2 topic hz /markers (first report)": (
                [str(ROS2), "topic", "hz", "/markers"],
                "average rate",
            ),
        }
        player = subprocess.Popen(
            [str(ROS2), "bag", "play", str(bag), "--loop"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            time.sleep(3.0)
            for label, (command, pattern) in verbs.items():
                times = [until_output(command, pattern, env) for _ in range(args.runs)]
                print(
                    f"  {label:40s} median {np.median(times):6.3f} s"
                    f"  p95 {np.percentile(times, 95):6.3f} s"
                )
        finally:
            player.terminate()
            player.wait(timeout=30)


if __name__ == "__main__":
    main()
