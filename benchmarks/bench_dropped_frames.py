"""Benchmark: the marker tracker when frames are dropped, as a loaded tracker node drops them.

A busy machine makes the tracker node skip to the newest frame: it then sees the session
with gaps of one to a few frames. This script tracks a synthetic session (written here,
or --session DIR from biomech_pipeline simulate) from its labels file with frames dropped
at random — each step advances 1 to --max-gap frames, uniformly, several patterns per
value — and prints per largest gap, over the patterns (median and worst):

- label swaps: DETECTED markers, visible in the truth, nearer another visible marker's
  true pixel than their own (what a wrong identity looks like);
- availability: visible markers that are DETECTED, on their own blob, per visible marker;
- 3D positions published more than 3 cm from the truth (any status);
- the tracker's time per frame (median, p95; ms).

Then the same figures for one stall of the tracker (a node held up by the machine skips to
the newest frame): `--stall` frames skipped at once, at --patterns places of the session.

Usage (environment sourced): python benchmarks/bench_dropped_frames.py [--session DIR]
    [--preset easy] [--seed 7] [--duration 4] [--max-gap 1 2 3 4 6] [--patterns 6]
    [--stall 4 8 12 20]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml
from machine import describe

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.config import TrackerConfig
from marker_tracker.tracker import MarkerTracker
from rgbd_camera.frames import MARKER_DETECTED

FAR_M = 0.03  # a published position farther than this from the truth is garbage


def track_with_gaps(session: Path, max_gap: int, seed: int) -> dict[str, float]:
    """Track the session dropping frames at random (steps of 1..max_gap frames)."""
    rng = np.random.default_rng(seed)
    return track(session, lambda index: index + int(rng.integers(1, max_gap + 1)))


def track_with_stall(session: Path, frames_skipped: int, at_share: float) -> dict[str, float]:
    """Track every frame but for one stall: at `at_share` of the frames after the labelled
    one, the next `frames_skipped` frames are never seen (a tracker node held up that
    long takes the newest frame)."""
    n_frames = len(read_tracking_inputs(session)[0])
    stall = round(at_share * n_frames)
    return track(session, lambda index: index + (frames_skipped + 1 if index == stall else 1))


def track(session: Path, next_index: Callable[[int], int]) -> dict[str, float]:
    """Track the session from its labelled frame over the frames `next_index` steps to."""
    frames, truth = read_tracking_inputs(session)
    config = TrackerConfig.load(session / "tracker.yaml")
    labels = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    start = next(i for i, f in enumerate(frames) if f.frame_number == labels["frame_number"])
    tracker = MarkerTracker(config, frames[start].intrinsics)
    tracker.label(frames[start], labels["markers"])
    swaps = visible = on_own_blob = far = steps = 0
    times = []
    index = start
    while (index := next_index(index)) < len(frames):
        t0 = time.perf_counter()
        markers, _ = tracker.step(frames[index])
        times.append((time.perf_counter() - t0) * 1e3)
        steps += 1
        true = truth[frames[index].frame_number]
        order = [true.names.index(n) for n in markers.names]
        seen = true.status[order] == MARKER_DETECTED
        pixels, points = true.pixels[order], true.positions_m[order]
        visible += int(seen.sum())
        for i in np.flatnonzero(seen & (markers.status == MARKER_DETECTED)):
            distance = np.linalg.norm(pixels - markers.pixels[i], axis=1)
            distance[~seen] = np.inf
            own = int(np.argmin(distance)) == i
            on_own_blob += int(own)
            swaps += int(not own)
        placed = np.isfinite(markers.positions_m).all(axis=1)
        far += int(
            (np.linalg.norm(markers.positions_m[placed] - points[placed], axis=1) > FAR_M).sum()
        )
    return {
        "steps": steps,
        "swaps": swaps,
        "availability": on_own_blob / max(visible, 1),
        "far": far,
        "median_ms": float(np.median(times)),
        "p95_ms": float(np.percentile(times, 95)),
    }


def outcome_cells(runs: list[dict[str, float]]) -> str:
    """The swaps, availability and far-positions cells of a table row (median / worst)."""
    swaps = [r["swaps"] for r in runs]
    availability = [r["availability"] for r in runs]
    far = [r["far"] for r in runs]
    return (
        f"{np.median(swaps):.0f} / {max(swaps)} |"
        f" {np.median(availability):.3f} / {min(availability):.3f} |"
        f" {np.median(far):.0f} / {max(far)} |"
    )


def main() -> None:
    """Run and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session", type=Path, help="a session written by simulate")
    parser.add_argument("--preset", default="easy")
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--duration", type=float, default=4.0)
    parser.add_argument("--max-gap", type=int, nargs="+", default=[1, 2, 3, 4, 6])
    parser.add_argument("--patterns", type=int, default=6)
    parser.add_argument(
        "--stall",
        type=int,
        nargs="*",
        default=[4, 8, 12, 20],
        help="frames skipped by one stall of the tracker, at --patterns places",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        session = args.session
        if session is None:
            session = Path(folder)
            print(f"writing a {args.duration} s {args.preset} session (seed {args.seed})...")
            settings = SessionSettings(
                duration_s=args.duration, preset=args.preset, seed=args.seed, camera_topics=False
            )
            write_session(session, settings)
        print(describe())
        print(f"session: {session}")
        print(
            "| largest gap | patterns | steps | label swaps, median / worst | availability,"
            " median / worst | positions > 3 cm off, median / worst | ms per frame,"
            " median / p95 |"
        )
        print("|---|---|---|---|---|---|---|")
        for max_gap in args.max_gap:
            patterns = 1 if max_gap == 1 else args.patterns
            runs = [track_with_gaps(session, max_gap, seed) for seed in range(patterns)]
            print(
                f"| {max_gap} | {patterns} | {int(np.median([r['steps'] for r in runs]))} |"
                f" {outcome_cells(runs)}"
                f" {np.median([r['median_ms'] for r in runs]):.2f} /"
                f" {np.median([r['p95_ms'] for r in runs]):.2f} |"
            )
        if args.stall:
            print(
                "\n| one stall, frames skipped | places | label swaps, median / worst |"
                " availability, median / worst | positions > 3 cm off, median / worst |"
            )
            print("|---|---|---|---|---|")
        for skipped in args.stall:
            places = np.linspace(0.2, 0.8, args.patterns)
            runs = [track_with_stall(session, skipped, float(at)) for at in places]
            print(f"| {skipped} | {len(runs)} | {outcome_cells(runs)}")


if __name__ == "__main__":
    main()
