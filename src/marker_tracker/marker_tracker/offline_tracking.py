"""Tracking the markers of a recorded session offline (the command:
`python -m marker_tracker.commands.track`).

`track_bag(bag, config, labels, out, ...)` reads `rgbd_msgs/RGBD` frames from a rosbag2,
labels one frame and tracks every following frame. Labels are the pixels a user clicks
(`marker_tracker.labels`; frames before the frame they were clicked on are not tracked)
or, without labels, `marker_tracker.autolabel`'s on the first frame it labels
unambiguously (the reason is given when no frame qualifies). Writes OUT (a rosbag2) with
`/markers` (rgbd_msgs/MarkerArray, camera optical frame, stamps and frame numbers of the
input frames), `/tracker/timing` (rgbd_msgs/StageTimings) and, with `annotate_every` N,
every Nth tracked frame as `/tracker/annotated_image` (sensor_msgs/Image, bgr8: areas and
markers by status). Frames that cannot be used are counted and skipped; `summary(counts)`
says how many. With `auto_filters`, each area's filters are tuned
(`marker_tracker.tuning`) on the labelled frame and the frames after it, before tracking.
"""

from __future__ import annotations

from contextlib import closing
from pathlib import Path

import numpy as np

from marker_tracker.annotate import annotate_frame
from marker_tracker.config import TrackerConfig
from marker_tracker.labels import Labels, labels_for
from marker_tracker.tracker import MarkerTracker, TrackingError
from marker_tracker.tuning import FOLLOWING_FRAMES, tune_filters
from rgbd_camera.topics import (
    ANNOTATED_IMAGE,
    MARKERS,
    RGBD,
    TRACKER_TIMING,
    TYPES,
    in_root,
)

# marker statuses in rgbd_camera.frames order (LOST, DETECTED, PREDICTED, MODEL_CORRECTED)
STATUS_NAMES = ("lost", "detected", "predicted", "model_corrected")
OUTPUT_TOPICS = {in_root(name): TYPES[name] for name in (MARKERS, TRACKER_TIMING)}


def track_bag(
    bag: Path,
    config: TrackerConfig,
    labels: Labels | None,
    out: Path,
    topic: str = in_root(RGBD),
    progress: bool = True,
    annotate_every: int = 0,
    auto_filters: bool = False,
) -> tuple[dict[str, int | float], TrackerConfig]:
    """Track every frame of `bag` into `out` (labels None: automatic); returns frame
    counts, the labelled frame's number, the labelling confidence, marker-frames per
    status (`markers_<status>`) and the tracker's counters (rigid-group refusals,
    markers found again, 3D-model restarts, whether the model calibrated), and the
    configuration tracked with: with `auto_filters`, each area's filters tuned
    (`marker_tracker.tuning`) on the labelled frame and the FOLLOWING_FRAMES after it
    (counts `tuning_<area>`: its labelled markers found, of `tuning_<area>_labelled`)."""
    from rosbags.highlevel import AnyReader
    from tqdm import tqdm

    from rgbd_camera import conversions as conv
    from rgbd_camera.frames import StageTiming
    from rgbd_camera.recording import BagRecorder
    from rgbd_camera.typestore import rgbd_typestore

    if Path(out).exists():
        raise TrackingError(f"{out} exists; choose another --out")
    typestore = rgbd_typestore()
    backend = conv.RosbagsBackend(typestore)
    counts: dict[str, int | float] = {
        "frames_in": 0,
        "frames_tracked": 0,
        "frames_skipped": 0,
        "frames_before_labels": 0,
    }
    topics = dict(OUTPUT_TOPICS)
    if annotate_every > 0:
        topics[in_root(ANNOTATED_IMAGE)] = TYPES[ANNOTATED_IMAGE]
    refusal = "no frame"
    statuses = np.zeros(len(STATUS_NAMES), dtype=np.int64)
    with AnyReader([Path(bag)], default_typestore=typestore) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise TrackingError(f"{bag} has no {topic} topic")
        total = sum(c.msgcount for c in connections)
        with closing(BagRecorder(out)) as recorder:
            for name, msgtype in topics.items():
                recorder.add_topic(name, msgtype)

            tracker = None
            tuning: list = []  # the labelled frame, its labels, the frames read after it

            def write_frame(frame: object, markers: object, timings: dict) -> None:
                nonlocal statuses
                stamp = markers.stamp_ns
                recorder.write_message(
                    in_root(MARKERS), conv.markers_to_msg(markers, backend), stamp
                )
                timing = StageTiming(
                    stamp,
                    markers.frame_number,
                    tuple(timings),
                    np.array(list(timings.values())),
                    markers.frame_id,
                )
                recorder.write_message(
                    in_root(TRACKER_TIMING), conv.timing_to_msg(timing, backend), stamp
                )
                counts["frames_tracked"] += 1
                statuses += np.bincount(markers.status, minlength=len(STATUS_NAMES))
                if annotate_every > 0 and (counts["frames_tracked"] - 1) % annotate_every == 0:
                    image = annotate_frame(frame, markers, config.areas)
                    msg = conv.image_to_msg(
                        image, "bgr8", backend, stamp_ns=stamp, frame_id=markers.frame_id
                    )
                    recorder.write_message(in_root(ANNOTATED_IMAGE), msg, stamp)

            def start(frames: list, positions: dict) -> None:
                nonlocal tracker, config
                if auto_filters:
                    config, report = tune_filters(config, frames[0], positions, frames[1:])
                    for r in report:
                        counts[f"tuning_{r.area}"] = r.found
                        counts[f"tuning_{r.area}_labelled"] = r.labelled
                tracker = MarkerTracker(config, frames[0].intrinsics)
                tracker.label(frames[0], positions)
                counts["labelled_frame"] = frames[0].frame_number
                for frame in frames[1:]:
                    track(frame)

            def track(frame: object) -> None:
                try:
                    markers, timings = tracker.step(frame)
                except TrackingError:
                    counts["frames_skipped"] += 1
                    return
                write_frame(frame, markers, timings)

            messages = reader.messages(connections=connections)
            bar = tqdm(messages, total=total, disable=not progress, unit="frame", mininterval=2.0)
            for connection, _, raw in bar:
                counts["frames_in"] += 1
                try:
                    frame = conv.rgbd_from_msg(reader.deserialize(raw, connection.msgtype))
                except conv.ConversionError as err:
                    if tracker is None:
                        raise TrackingError(f"cannot start tracking: {err}") from err
                    counts["frames_skipped"] += 1
                    continue
                if tracker is not None:
                    track(frame)
                    continue
                if tuning:  # frames after the labelled one, for the filters
                    tuning[0].append(frame)
                    if len(tuning[0]) > FOLLOWING_FRAMES:
                        start(*tuning)
                    continue
                positions, confidence, refusal = labels_for(frame, config, labels)
                if positions is None:
                    counts["frames_before_labels"] += 1
                    continue
                counts["label_confidence"] = confidence
                tuning = [[frame], positions]
                if not auto_filters:
                    start(*tuning)
            if tracker is None and tuning:  # a bag shorter than the tuning frames
                start(*tuning)
    if "labelled_frame" not in counts:
        raise TrackingError(f"no frame was labelled ({counts['frames_in']} read): {refusal}")
    counts |= {f"markers_{name}": int(n) for name, n in zip(STATUS_NAMES, statuses, strict=True)}
    counts |= tracker.counters()
    return counts, config


def summary(counts: dict[str, int | float]) -> str:
    """One line on what became of the markers (shares of marker-frames by status) and the
    tracker's checks, from `track_bag`'s counts."""
    total = max(sum(int(counts[f"markers_{n}"]) for n in STATUS_NAMES), 1)
    shares = ", ".join(
        f"{100 * int(counts[f'markers_{n}']) / total:.1f} % {n.replace('_', '-')}"
        for n in ("detected", "model_corrected", "predicted", "lost")
    )
    line = (
        f"markers: {shares}; {counts['rigidity_refusals']} refused by the rigid groups,"
        f" {counts['reacquired']} found again,"
        f" {counts['merged_blobs']} merged blobs left"
    )
    if counts.get("groups_placed"):
        line += f", {counts['groups_placed']} stuck groups placed again"
    if counts["model_calibrated"] or counts["model_resets"]:
        line += (
            f"; 3D model {'calibrated' if counts['model_calibrated'] else 'not calibrated'},"
            f" {counts['model_resets']} restarts"
        )
    return line
