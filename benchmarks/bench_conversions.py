"""Benchmark: RGBD frame <-> message conversion and serialization at 848x480.

Measures, per D455-sized frame (bgr8 color + 16UC1 depth + CameraInfo):
- build:    rgbd_to_msg with the rclpy backend (what the camera node does)
- serialize / deserialize: rclpy.serialization (what DDS costs in Python)
- read:     rgbd_from_msg on the received message (what the tracker does)
- rosbags:  rgbd_to_msg with the rosbags backend + serialize_cdr (bag writing)
Several runs of many frames; prints median and p95 (ms) per stage and the machine.

Usage (environment sourced): python benchmarks/bench_conversions.py [--runs 5] [--frames 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import describe
from rclpy.serialization import deserialize_message, serialize_message

from rgbd_camera.conversions import RclpyBackend, RosbagsBackend, rgbd_from_msg, rgbd_to_msg
from rgbd_camera.frames import CameraIntrinsics, RgbdFrame
from rgbd_camera.typestore import rgbd_typestore


def make_frames(count: int) -> list[RgbdFrame]:
    """Distinct random frames so no stage benefits from repeated identical input."""
    rng = np.random.default_rng(0)
    intrinsics = CameraIntrinsics(848, 480, 420.1, 419.7, 421.3, 243.9)
    return [
        RgbdFrame(
            stamp_ns=i,
            frame_number=i,
            color=rng.integers(0, 256, (480, 848, 3), dtype=np.uint8),
            depth=rng.integers(0, 4000, (480, 848), dtype=np.uint16),
            depth_scale_m=0.001,
            intrinsics=intrinsics,
        )
        for i in range(count)
    ]


def run(frames: list[RgbdFrame], timings: dict[str, list[float]]) -> None:
    """One pass over the frames, appending per-frame stage times (ms)."""
    rclpy_backend = RclpyBackend()
    typestore = rgbd_typestore()
    rosbags_backend = RosbagsBackend(typestore)
    msg_class = rclpy_backend.message_class("rgbd_msgs/msg/RGBD")
    for frame in frames:
        t0 = time.perf_counter()
        msg = rgbd_to_msg(frame, rclpy_backend)
        t1 = time.perf_counter()
        raw = serialize_message(msg)
        t2 = time.perf_counter()
        received = deserialize_message(raw, msg_class)
        t3 = time.perf_counter()
        rgbd_from_msg(received)
        t4 = time.perf_counter()
        typestore.serialize_cdr(rgbd_to_msg(frame, rosbags_backend), "rgbd_msgs/msg/RGBD")
        t5 = time.perf_counter()
        for stage, seconds in (
            ("build", t1 - t0),
            ("serialize", t2 - t1),
            ("deserialize", t3 - t2),
            ("read", t4 - t3),
            ("rosbags", t5 - t4),
        ):
            timings[stage].append(seconds * 1e3)


def main() -> None:
    """Parse arguments, run, print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=200)
    args = parser.parse_args()
    frames = make_frames(min(args.frames, 50))
    run(frames[:5], {k: [] for k in ("build", "serialize", "deserialize", "read", "rosbags")})
    per_run: dict[str, list[float]] = {}
    all_times: dict[str, list[float]] = {}
    for _ in range(args.runs):
        timings: dict[str, list[float]] = {
            k: [] for k in ("build", "serialize", "deserialize", "read", "rosbags")
        }
        for start in range(0, args.frames, len(frames)):
            run(frames[: min(len(frames), args.frames - start)], timings)
        for stage, values in timings.items():
            per_run.setdefault(stage, []).append(float(np.median(values)))
            all_times.setdefault(stage, []).extend(values)
    print(describe())
    print(f"{args.runs} runs x {args.frames} frames of 848x480 bgr8 + 16UC1\n")
    print(f"{'stage':12s} {'median ms':>10s} {'p95 ms':>8s} {'run medians ms':>s}")
    for stage, values in all_times.items():
        medians = " ".join(f"{m:.3f}" for m in per_run[stage])
        print(f"{stage:12s} {np.median(values):10.3f} {np.percentile(values, 95):8.3f}   {medians}")


if __name__ == "__main__":
    main()
