"""Accuracy report: the marker tracker with and without its 3D model, against ground truth.

Synthesizes a session (or reuses --session DIR written by biomech_pipeline simulate),
tracks it from its labels file with three configurations — no 3D model, the 3D model
(defaults: calibrated joint centres, estimates as outputs only), and the 3D model with
the paper's choices (its reprojections seed the Kalman filters and the optical flow,
innovation gate 12 px, second gating 15 px) — and prints per marker: availability
(frames DETECTED / frames visible in the truth), 3D RMSE of the detected markers,
how many hidden markers the model placed (MODEL_CORRECTED) and their 3D RMSE, and
label swaps (a detected marker whose nearest visible true marker is another one).

With --auto-filters, each area's filters are first tuned on the labelled frame and the
30 after it (`marker_tracker.tuning`, what `track --auto-filters` does). The summary
line of each configuration also gives the detected markers' 3D RMSE over all markers,
the detections more than 15 mm from their truth, and whether the 3D model started.

Usage (environment sourced): python benchmarks/eval_tracker.py [--preset easy] [--seed 3]
    [--duration 8] [--session DIR] [--auto-filters]
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from machine import describe

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.config import TrackerConfig, TrackingSettings
from marker_tracker.tracker import MarkerTracker
from marker_tracker.tracking_model import TrackingModelSettings
from marker_tracker.tuning import FOLLOWING_FRAMES, tune_filters
from rgbd_camera.frames import MARKER_DETECTED, MARKER_MODEL_CORRECTED

PAPER = TrackingSettings(model_reject_px=12.0, model_gate_px=15.0, model_seeds_filters=True)


def evaluate(session: Path, config: TrackerConfig, settings: TrackingSettings | None) -> dict:
    """Per-marker counts and errors (see the module docstring) of one configuration."""
    frames, truth = read_tracking_inputs(session)
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    start = labels["frame_number"]
    tracker = MarkerTracker(config, frames[0].intrinsics, settings)
    tracker.label(frames[start], labels["markers"])
    names = tracker.names
    stats = {n: {"visible": 0, "detected": [], "placed": [], "swaps": 0} for n in names}
    for frame in frames[start + 1 :]:
        markers, _ = tracker.step(frame)
        true = truth[frame.frame_number]
        order = [true.names.index(n) for n in names]
        visible = true.status[order] == MARKER_DETECTED
        true_pixels, true_points = true.pixels[order], true.positions_m[order]
        for i, name in enumerate(names):
            error = np.linalg.norm(markers.positions_m[i] - true_points[i])
            entry = stats[name]
            entry["visible"] += int(visible[i])
            if markers.status[i] == MARKER_DETECTED and visible[i]:
                entry["detected"].append(error)
                distances = np.linalg.norm(true_pixels - markers.pixels[i], axis=1)
                entry["swaps"] += int(np.argmin(np.where(visible, distances, np.inf)) != i)
            elif markers.status[i] == MARKER_MODEL_CORRECTED:
                entry["placed"].append(error)
    return stats


def rms_mm(errors: list[float]) -> str:
    """RMS of the finite errors (m) in mm, '-' without any."""
    values = np.array([e for e in errors if np.isfinite(e)])
    return f"{1000 * np.sqrt(np.mean(values**2)):.1f}" if values.size else "-"


def main() -> None:
    """Write or read the session, evaluate the three configurations, print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="easy")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--session", type=Path, help="a session directory (default: synthesize)")
    parser.add_argument("--auto-filters", action="store_true", help="tune the filters first")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        session = args.session
        if session is None:
            session = Path(folder)
            write_session(
                session,
                SessionSettings(
                    duration_s=args.duration,
                    preset=args.preset,
                    seed=args.seed,
                    camera_topics=False,
                ),
                progress=False,
            )
        config = TrackerConfig.load(session / "tracker.yaml")
        if args.auto_filters:
            frames, _ = read_tracking_inputs(session)
            labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
            start = labels["frame_number"]
            config, _ = tune_filters(
                config,
                frames[start],
                labels["markers"],
                frames[start + 1 : start + 1 + FOLLOWING_FRAMES],
            )
        model = replace(config, tracking_model=TrackingModelSettings())
        variants = {
            "no 3D model": (config, None),
            "3D model": (model, None),
            "3D model, paper's seeding and gatings": (model, PAPER),
        }
        results = {name: evaluate(session, c, s) for name, (c, s) in variants.items()}
    print(describe())
    source = args.session or f"synthetic, preset {args.preset}, seed {args.seed}, {args.duration} s"
    tuned = ", filters tuned on the labelled frame" if args.auto_filters else ""
    print(f"session: {source}{tuned}\n")
    for name, stats in results.items():
        swaps = sum(s["swaps"] for s in stats.values())
        placed = [e for s in stats.values() for e in s["placed"]]
        detected = [e for s in stats.values() for e in s["detected"]]
        visible = sum(s["visible"] for s in stats.values())
        far = sum(1 for e in detected if e > 0.015)
        print(
            f"## {name}: availability {len(detected) / max(visible, 1):.2f}, detected"
            f" {rms_mm(detected)} mm RMS, {far} detections > 15 mm off, {swaps} label swaps,"
            f" {len(placed)} model-placed markers, {rms_mm(placed)} mm RMS\n"
        )
        print("| marker | availability | detected RMSE mm | model-placed | placed RMSE mm |")
        print("|---|---|---|---|---|")
        for marker, s in stats.items():
            availability = len(s["detected"]) / max(s["visible"], 1)
            print(
                f"| {marker} | {availability:.2f} | {rms_mm(s['detected'])} |"
                f" {len(s['placed'])} | {rms_mm(s['placed'])} |"
            )
        print()


if __name__ == "__main__":
    main()
