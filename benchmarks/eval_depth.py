"""3D positions of the tracked markers against the truth, session by session.

Synthesizes sessions (seed, duration s, preset; cached in --keep DIR), tracks each from
its labels file with the default configuration and prints, per session: the 3D
positions published (DETECTED markers with a depth), their RMSE, p99 and largest error
against the true marker centre, how many are more than 3 cm off (the under-load issue's
bound), label swaps (a detected marker nearest another visible true marker) and
availability (visible markers detected on their own blob). What it shows: markers seen
as a sliver beside an occluder (`marker_tracker.depth`, `partial`).

Usage (environment sourced): python benchmarks/eval_depth.py [--keep DIR]
    [--sessions 11:6:easy 4:4:hard ...]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import yaml
from machine import describe

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.config import TrackerConfig
from marker_tracker.tracker import MarkerTracker
from rgbd_camera.frames import MARKER_DETECTED

FAR_M = 0.03
SESSIONS = (
    "11:6:easy",
    "4:4:hard",
    "21:6:hard",
    "7:4:easy",
    "3:6:easy",
    "8:6:hard",
    "1:6:easy",
    "15:6:hard",
    "30:8:easy",
)


def evaluate(session: Path) -> dict[str, float]:
    """Track `session` offline from its labels; the figures of one row."""
    frames, truth = read_tracking_inputs(session)
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    tracker = MarkerTracker(TrackerConfig.load(session / "tracker.yaml"), frames[0].intrinsics)
    start = next(i for i, f in enumerate(frames) if f.frame_number == labels["frame_number"])
    tracker.label(frames[start], {k: tuple(v) for k, v in labels["markers"].items()})
    errors, swaps, visible, found = [], 0, 0, 0
    for frame in frames[start + 1 :]:
        markers, _ = tracker.step(frame)
        true = truth[frame.frame_number]
        order = [true.names.index(n) for n in markers.names]
        shown = true.status[order] == 1
        visible += int(shown.sum())
        for i in range(len(markers.names)):
            if markers.status[i] == MARKER_DETECTED and shown[i]:
                distances = np.linalg.norm(true.pixels[order] - markers.pixels[i], axis=1)
                itself = int(np.argmin(np.where(shown, distances, np.inf))) == i
                found += itself
                swaps += not itself
            if np.isfinite(markers.positions_m[i]).all():
                errors.append(np.linalg.norm(markers.positions_m[i] - true.positions_m[order[i]]))
    e = np.array(errors)
    return {
        "positions": e.size,
        "rmse_mm": 1000 * float(np.sqrt(np.mean(e**2))),
        "p99_mm": 1000 * float(np.percentile(e, 99)),
        "max_mm": 1000 * float(e.max()),
        "far": int((e > FAR_M).sum()),
        "swaps": swaps,
        "availability": found / max(visible, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--sessions", nargs="*", default=list(SESSIONS), help="SEED:DURATION_S:PRESET each"
    )
    parser.add_argument("--keep", type=Path, help="folder to keep (and reuse) the sessions in")
    args = parser.parse_args()
    print(describe())
    with tempfile.TemporaryDirectory() as scratch:
        root = args.keep or Path(scratch)
        print(
            f"{'session':16s} {'positions':>9s} {'RMSE mm':>8s} {'p99 mm':>7s} {'max mm':>7s}"
            f" {'> 3 cm':>6s} {'swaps':>5s} {'availability':>12s}"
        )
        total = 0
        for item in args.sessions:
            seed, duration, preset = item.split(":")
            folder = root / f"{preset}_{duration}s_seed{seed}"
            if not (folder / "session").exists():
                settings = SessionSettings(
                    duration_s=float(duration), preset=preset, seed=int(seed), camera_topics=False
                )
                write_session(folder, settings, progress=False)
            row = evaluate(folder)
            total += row["far"]
            print(
                f"{preset} {duration} s, {seed:>3s} {row['positions']:9d} {row['rmse_mm']:8.2f}"
                f" {row['p99_mm']:7.1f} {row['max_mm']:7.1f} {row['far']:6d} {row['swaps']:5d}"
                f" {row['availability']:12.4f}",
                flush=True,
            )
        print(f"positions more than {FAR_M * 100:.0f} cm off, all sessions: {total}")


if __name__ == "__main__":
    main()
