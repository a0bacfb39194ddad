"""Benchmark: marker tracker per frame at 848x480 on a synthetic session.

Synthesizes a session (easy or hard preset), labels the labelled frame from its
labels file, tracks every frame several times, and prints per-stage median
and p95 (ms). Also compares this tracker's detection of the areas with
cv2.SimpleBlobDetector (same threshold / area / circularity / convexity criteria,
on the same depth-masked grey areas): time per frame, and the distance of the
blob centres to the true marker pixels (visible markers within 2 px).

With --auto-filters, each area's filters are first tuned on the labelled frame and the
30 after it (`marker_tracker.tuning`, what `track --auto-filters` does; the filters a
low-contrast session gets: local contrast, the least colour channel).

Usage (environment sourced): python benchmarks/bench_tracker.py [--preset easy] [--runs 5]
    [--auto-filters]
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

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.config import Area, TrackerConfig
from marker_tracker.detection import area_mask, detect_blobs, grey_image
from marker_tracker.tracker import MarkerTracker
from marker_tracker.tracking_model import TrackingModelSettings
from marker_tracker.tuning import FOLLOWING_FRAMES, tune_filters
from rgbd_camera.frames import MARKER_DETECTED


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
    parser.add_argument(
        "--tracking-model",
        action="store_true",
        help="also with the 3D correction (the paper's four segments), runs"
        " interleaved with the tracker without it",
    )
    parser.add_argument("--auto-filters", action="store_true", help="tune the filters first")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        write_session(
            out,
            SessionSettings(
                duration_s=args.duration, preset=args.preset, seed=3, camera_topics=False
            ),
            progress=False,
        )
        frames, truth = read_tracking_inputs(out)
        config = TrackerConfig.load(out / "tracker.yaml")
        content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]
    if args.auto_filters:
        following = frames[start + 1 : start + 1 + FOLLOWING_FRAMES]
        config, _ = tune_filters(config, frames[start], content["markers"], following)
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
    times: dict[str, list[float]] = {"ours": [], "opencv": []}
    errors: dict[str, list[float]] = {"ours": [], "opencv": []}
    for frame in frames[1:]:
        grays = [grey_image(frame.color, a.filters.least_channel) for a in config.areas]
        t0 = time.perf_counter()
        ours = [
            detect_blobs(g, frame.depth, frame.depth_scale_m, a).centers
            for g, a in zip(grays, config.areas, strict=True)
        ]
        t1 = time.perf_counter()
        opencv = []
        for area, detector, gray in zip(config.areas, detectors, grays, strict=True):
            masked, _, x0, y0 = area_mask(gray, frame.depth, frame.depth_scale_m, area)
            points = [k.pt for k in detector.detect(masked)]
            opencv.append(np.array(points).reshape(-1, 2) + np.array([x0, y0]))
        t2 = time.perf_counter()
        times["ours"].append((t1 - t0) * 1e3)
        times["opencv"].append((t2 - t1) * 1e3)
        true = truth[frame.frame_number]
        visible = true.pixels[true.status == MARKER_DETECTED]
        for name, centers in (("ours", ours), ("opencv", opencv)):
            for center in np.concatenate(centers):
                error = np.linalg.norm(visible - center, axis=1).min()
                if error < 2.0:  # a marker's blob, not a partial one or a stray blob
                    errors[name].append(error)
    print(describe())
    print(
        f"preset {args.preset}, {len(frames) - 1} frames x {args.runs} runs, 848x480, "
        f"{len(config.marker_names)} markers in {len(config.areas)} areas"
        + (", filters tuned on the labelled frame" if args.auto_filters else "")
    )
    for name, table in stages.items():
        print(f"\n3D correction {name}\n{'stage':12s} {'median ms':>10s} {'p95 ms':>8s}")
        for stage, values in table.items():
            print(f"{stage:12s} {np.median(values):10.3f} {np.percentile(values, 95):8.3f}")
    print("\ndetection of all areas, one frame: median / p95 ms; centre error median / p95 px")
    for name, label in (
        ("ours", "connected components (ours)"),
        ("opencv", "cv2.SimpleBlobDetector"),
    ):
        t, e = times[name], errors[name]
        print(
            f"  {label:28s} {np.median(t):.3f} / {np.percentile(t, 95):.3f} ms;"
            f" {np.median(e):.3f} / {np.percentile(e, 95):.3f} px"
        )


if __name__ == "__main__":
    main()
