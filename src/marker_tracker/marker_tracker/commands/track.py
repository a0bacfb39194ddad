"""Track the markers of a recorded session offline.

    python -m marker_tracker.commands.track BAG --config tracker.yaml
        (--labels labels.yaml | --auto) --out OUT [--auto-filters] [--annotate-every N]
        [--rgbd-topic /camera/rgbd] [--quiet]

What is read and written: `marker_tracker.offline_tracking`. With --auto-filters the
tuned configuration goes to OUT.tracker.yaml.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import yaml

from marker_tracker.config import ConfigError, TrackerConfig, areas_as_dicts
from marker_tracker.labels import read_labels
from marker_tracker.offline_tracking import summary, track_bag
from marker_tracker.tracker import TrackingError
from marker_tracker.tuning import FOLLOWING_FRAMES
from rgbd_camera.topics import RGBD, in_root


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="track", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--config", type=Path, required=True, help="tracker YAML or project JSON")
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--labels", type=Path, help="labels YAML")
    source.add_argument("--auto", action="store_true", help="label automatically")
    parser.add_argument("--out", type=Path, required=True, help="rosbag2 folder to create")
    parser.add_argument(
        "--annotate-every",
        type=int,
        default=0,
        metavar="N",
        help="write every Nth tracked frame annotated (0: none)",
    )
    parser.add_argument(
        "--auto-filters",
        action="store_true",
        help="tune each area's filters on the labelled frame and the"
        f" {FOLLOWING_FRAMES} after it; the tuned configuration is written to"
        " OUT.tracker.yaml",
    )
    parser.add_argument("--rgbd-topic", default=in_root(RGBD))
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        config = TrackerConfig.load(args.config)
        labels = None if args.auto else read_labels(args.labels, args.config)
        counts, tracked = track_bag(
            args.bag,
            config,
            labels,
            args.out,
            args.rgbd_topic,
            not args.quiet,
            args.annotate_every,
            args.auto_filters,
        )
        if args.auto_filters:
            written = _write_tuned(args.config, tracked, Path(f"{args.out}.tracker.yaml"))
    except (ConfigError, TrackingError, OSError) as err:
        print(f"track: {err}", file=sys.stderr)
        return 2
    how = "automatically" if args.auto else "from the labels"
    print(
        f"track: {counts['frames_tracked']} of {counts['frames_in']} frames tracked"
        f" ({counts['frames_skipped']} skipped, {counts['frames_before_labels']} before the"
        f" labelled frame {counts['labelled_frame']}, labelled {how}, confidence"
        f" {counts['label_confidence']:.2f}) -> {args.out}"
    )
    print(f"track: {summary(counts)}")
    if args.auto_filters:
        found = ", ".join(
            f"{a.name} {counts[f'tuning_{a.name}']} of {counts[f'tuning_{a.name}_labelled']}"
            for a in tracked.areas
        )
        print(f"track: filters tuned (labelled markers found: {found}) -> {written}")
    return 0


def _write_tuned(source: Path, tuned: TrackerConfig, path: Path) -> Path:
    """The configuration file `source` (YAML; an original project JSON gives its areas
    only) with the tuned areas, written to `path` (atomically)."""
    from rgbd_camera.atomic import write_text

    content = {}
    if Path(source).suffix.lower() != ".json":
        content = yaml.safe_load(Path(source).read_text(encoding="utf-8"))
    content["areas"] = areas_as_dicts(tuned.areas)
    write_text(path, yaml.safe_dump(content, sort_keys=False, default_flow_style=None))
    return path


if __name__ == "__main__":
    sys.exit(main())
