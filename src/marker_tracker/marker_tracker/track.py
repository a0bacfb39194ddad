"""Track the markers of a recorded session offline.

    python -m marker_tracker.track BAG --config tracker.yaml --labels labels.yaml --out OUT
        [--rgbd-topic /camera/rgbd] [--quiet]

Reads `rgbd_msgs/RGBD` frames from a rosbag2, labels one frame from the
labels file (`markers: {name: [u, v]}`, the pixels a user clicks, and
optionally `frame_number:` of the frame they were clicked on, default the
first frame; frames before it are not tracked), tracks every following
frame and writes OUT (a rosbag2) with `/markers` (rgbd_msgs/MarkerArray,
camera optical frame, stamps and frame numbers of the input frames) and
`/tracker/timing` (rgbd_msgs/StageTimings). Frames that cannot be used are
counted and skipped; the summary says how many.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from marker_tracker.config import ConfigError, TrackerConfig
from marker_tracker.tracker import MarkerTracker, TrackingError

OUTPUT_TOPICS = {
    "/markers": "rgbd_msgs/msg/MarkerArray",
    "/tracker/timing": "rgbd_msgs/msg/StageTimings",
}


@dataclass(frozen=True)
class Labels:
    """Marker pixel positions (u, v) and the frame they were given on (None: the first)."""

    positions: dict[str, tuple[float, float]]
    frame_number: int | None = None


def read_labels(path: Path) -> Labels:
    """A labels YAML (`markers: {name: [u, v]}`, optional `frame_number`)."""
    try:
        content = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        positions = {str(k): (float(v[0]), float(v[1])) for k, v in content["markers"].items()}
        frame = content.get("frame_number")
        return Labels(positions, None if frame is None else int(frame))
    except (OSError, yaml.YAMLError, KeyError, TypeError, IndexError, ValueError,
            AttributeError) as err:  # fmt: skip
        raise TrackingError(f"cannot read labels {path}: {err!r}") from err


def track_bag(
    bag: Path, config: TrackerConfig, labels: Labels, out: Path, topic: str, progress: bool
) -> dict[str, int]:
    """Track every frame of `bag` into `out`; returns frame counts."""
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from tqdm import tqdm

    from rgbd_camera import conversions as conv
    from rgbd_camera.frames import StageTiming
    from rgbd_camera.typestore import rgbd_typestore

    if Path(out).exists():
        raise TrackingError(f"{out} exists; choose another --out")
    typestore = rgbd_typestore()
    backend = conv.RosbagsBackend(typestore)
    counts = {"frames_in": 0, "frames_tracked": 0, "frames_skipped": 0, "frames_before_labels": 0}
    with AnyReader([Path(bag)], default_typestore=typestore) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise TrackingError(f"{bag} has no {topic} topic")
        total = sum(c.msgcount for c in connections)
        with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            outputs = {t: writer.add_connection(t, k, typestore=typestore)
                       for t, k in OUTPUT_TOPICS.items()}  # fmt: skip
            tracker = None
            messages = reader.messages(connections=connections)
            bar = tqdm(messages, total=total, disable=not progress, unit="frame", mininterval=2.0)
            for connection, _, raw in bar:
                counts["frames_in"] += 1
                try:
                    frame = conv.rgbd_from_msg(reader.deserialize(raw, connection.msgtype))
                    if tracker is None:
                        if (labels.frame_number is not None
                                and frame.frame_number < labels.frame_number):  # fmt: skip
                            counts["frames_before_labels"] += 1
                            continue
                        tracker = MarkerTracker(config, frame.intrinsics)
                        tracker.label(frame, labels.positions)
                        continue
                    markers, timings = tracker.step(frame)
                except (conv.ConversionError, TrackingError) as err:
                    if tracker is None or not tracker.labelled:
                        raise TrackingError(f"cannot start tracking: {err}") from err
                    counts["frames_skipped"] += 1
                    continue
                stamp = markers.stamp_ns
                writer.write(outputs["/markers"], stamp, typestore.serialize_cdr(
                    conv.markers_to_msg(markers, backend), OUTPUT_TOPICS["/markers"]))  # fmt: skip
                timing = conv.timing_to_msg(StageTiming(
                    stamp, markers.frame_number, tuple(timings),
                    np.array(list(timings.values())), markers.frame_id), backend)  # fmt: skip
                writer.write(outputs["/tracker/timing"], stamp, typestore.serialize_cdr(
                    timing, OUTPUT_TOPICS["/tracker/timing"]))  # fmt: skip
                counts["frames_tracked"] += 1
    return counts


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="track", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--config", type=Path, required=True, help="tracker YAML or project JSON")
    parser.add_argument("--labels", type=Path, required=True, help="labels YAML")
    parser.add_argument("--out", type=Path, required=True, help="rosbag2 folder to create")
    parser.add_argument("--rgbd-topic", default="/camera/rgbd")
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        config = TrackerConfig.load(args.config)
        counts = track_bag(args.bag, config, read_labels(args.labels), args.out, args.rgbd_topic,
                           not args.quiet)  # fmt: skip
    except (ConfigError, TrackingError, OSError) as err:
        print(f"track: {err}", file=sys.stderr)
        return 2
    print(f"track: {counts['frames_tracked']} of {counts['frames_in']} frames tracked"
          f" ({counts['frames_skipped']} skipped, {counts['frames_before_labels']} before the"
          f" labelled frame) -> {args.out}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
