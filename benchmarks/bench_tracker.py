"""Benchmark: marker tracker per frame at 848x480 on a synthetic session.

Synthesizes a session (easy or hard preset), labels the labelled frame from its
labels file, tracks every frame several times, and prints per-stage median
and p95 (ms). Also times the detection of the same areas with
cv2.SimpleBlobDetector (same threshold / area / circularity / convexity
criteria) against this tracker's connected-components detection.

Usage (environment sourced): python benchmarks/bench_tracker.py [--preset easy] [--runs 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import yaml
from machine import describe

from biomech_pipeline.simulate import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.config import Area, TrackerConfig
from marker_tracker.detection import detect_blobs
from marker_tracker.tracker import MarkerTracker
from marker_tracker.tracking_model import TrackingModelSettings


def simple_blob_detector(area: Area) -> cv2.SimpleBlobDetector:
    """OpenCV's detector with the area's criteria."""
    f = area.filters
    params = cv2.SimpleBlobDetector_Params()
    params.minThreshold, params.maxThreshold = float(f.threshold[0]), 255.0
    params.filterByColor, params.blobColor = True, 255
    params.filterByArea = True
    params.minArea, params.maxArea = f.blob_area_px
    params.filterByCircularity, params.minCircularity = True, f.circularity
    params.filterByConvexity, params.minConvexity = True, f.convexity
    params.filterByInertia = False
    return cv2.SimpleBlobDetector_create(params)


def main() -> None:
    """Run and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="easy")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--tracking-model", action="store_true",
                        help="also with the 3D correction (the paper's four segments), runs"
                             " interleaved with the tracker without it")  # fmt: skip
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        write_session(out, SessionSettings(duration_s=args.duration, preset=args.preset, seed=3,
                                           camera_topics=False), progress=False)  # fmt: skip
        frames, _ = read_tracking_inputs(out)
        config = TrackerConfig.load(out / "tracker.yaml")
        content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]
    frames = frames[start:]
    variants = {"off": config}
    if args.tracking_model:  # both, run after run, so that the VM's drifts hit both alike
        variants["on"] = replace(config, tracking_model=TrackingModelSettings())
    if args.tracking_model:  # the model's first 90 updates also calibrate its joints
        variants["on, after the calibration"] = variants["on"]
    stages: dict[str, dict[str, list[float]]] = {name: {} for name in variants}
    for _ in range(args.runs):
        for name, variant in variants.items():
            if name.startswith("on, "):
                continue  # filled by the "on" runs
            tracker = MarkerTracker(variant, frames[0].intrinsics)
            tracker.label(frames[0], content["markers"])
            for frame in frames[1:]:
                _, timings = tracker.step(frame)
                timings["total"] = sum(timings.values())
                tables = [stages[name]]
                if tracker.model is not None and tracker.model.calibrated:
                    tables.append(stages["on, after the calibration"])
                for table in tables:
                    for stage, ms in timings.items():
                        table.setdefault(stage, []).append(ms)
    detectors = [simple_blob_detector(a) for a in config.areas]
    ours, opencv = [], []
    for frame in frames[1:]:
        t0 = time.perf_counter()
        for area in config.areas:
            detect_blobs(frame.color, frame.depth, frame.depth_scale_m, area)
        t1 = time.perf_counter()
        gray = cv2.cvtColor(frame.color, cv2.COLOR_BGR2GRAY)
        for area, detector in zip(config.areas, detectors, strict=True):
            x0, y0, x1, y1 = area.rect_px
            detector.detect(gray[y0 : y1 + 1, x0 : x1 + 1])
        t2 = time.perf_counter()
        ours.append((t1 - t0) * 1e3)
        opencv.append((t2 - t1) * 1e3)
    print(describe())
    print(f"preset {args.preset}, {len(frames) - 1} frames x {args.runs} runs, 848x480, "
          f"{len(config.marker_names)} markers in {len(config.areas)} areas")  # fmt: skip
    for name, table in stages.items():
        print(f"\n3D correction {name}\n{'stage':12s} {'median ms':>10s} {'p95 ms':>8s}")
        for stage, values in table.items():
            print(f"{stage:12s} {np.median(values):10.3f} {np.percentile(values, 95):8.3f}")
    print("\ndetection of all areas, one frame:")
    print(f"  connected components (ours)  median {np.median(ours):.3f} ms")
    print(f"  cv2.SimpleBlobDetector       median {np.median(opencv):.3f} ms")


if __name__ == "__main__":
    main()
