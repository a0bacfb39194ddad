"""Summarize a rosbag2 (mcap or sqlite3) bag, like `ros2 bag info`, without ROS.

    python -m rgbd_camera.commands.bag_info BAG [--decode] [--repair]

(or `ros2 run rgbd_camera bag_info BAG`). Prints duration, start/end and, per topic,
type, message count and mean rate (`rgbd_camera.bag_summary`). `--decode` also
deserializes every message with the project's typestore and reports the messages that
fail to decode; the exit status is then 1 if any failed. `--repair` first makes the bag
of a recorder killed hard readable again (`rgbd_camera.bag_repair`; the original folder
is kept as BAG.killed); a bag that needs it is named in the error otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from rgbd_camera.bag_repair import RepairError, needs_repair, repair_bag
from rgbd_camera.bag_summary import format_summary, summarize


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="bag_info", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="rosbag2 folder (or .mcap / .db3 file)")
    parser.add_argument("--decode", action="store_true", help="deserialize every message")
    parser.add_argument(
        "--repair",
        action="store_true",
        help="make the bag of a recorder killed hard readable first",
    )
    args = parser.parse_args(argv)
    if not args.bag.exists():
        print(f"bag_info: {args.bag} does not exist", file=sys.stderr)
        return 2
    broken = args.bag.is_dir() and needs_repair(args.bag)
    if broken and args.repair:
        try:
            report = repair_bag(args.bag)
        except (RepairError, OSError) as err:
            print(f"bag_info: cannot repair {args.bag}: {err}", file=sys.stderr)
            return 2
        print(
            f"bag_info: repaired {report.bag} ({report.cut_bytes} bytes of a cut record"
            f" dropped; the original is {report.original})"
        )
    try:
        summary = summarize(args.bag, decode=args.decode)
    except Exception as err:  # unreadable bag: report it, no traceback
        hint = " (a recorder killed hard? --repair)" if broken and not args.repair else ""
        print(f"bag_info: cannot read {args.bag}: {err}{hint}", file=sys.stderr)
        return 2
    print(format_summary(summary))
    return 1 if any(t.decode_failures for t in summary.topics) else 0


if __name__ == "__main__":
    sys.exit(main())
