"""Convert a recording in the original tool's folder format to a rosbag2.

    python -m rgbd_camera.commands.folder_recording FOLDER --out BAG [--camera-json FILE]
        [--start-ns NS] [--quiet]

The folder format and the bag's topics: `rgbd_camera.folder_recording`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rgbd_camera.folder_recording import FolderRecording, RecordingError, write_bag


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point: folder -> bag."""
    parser = argparse.ArgumentParser(prog="folder_recording", description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--out", type=Path, required=True, help="rosbag2 folder to create")
    parser.add_argument("--camera-json", type=Path)
    parser.add_argument("--start-ns", type=int, default=0)
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        recording = FolderRecording(args.folder, args.camera_json, args.start_ns)
        count = write_bag(recording, args.out, progress=not args.quiet)
    except (RecordingError, ValueError, OSError) as err:
        print(f"folder_recording: {err}", file=sys.stderr)
        return 2
    print(f"folder_recording: {count} frames ({len(recording.dropped)} dropped) -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
