"""A picture (PNG) of a running live view, headless.

    python -m biomech_pipeline.commands.view_snapshot [--url ws://127.0.0.1:8765]
        [--seconds 3] [--out live_view.png] [--wait 10]

What is collected and drawn: `biomech_pipeline.view_snapshot`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biomech_pipeline.view_snapshot import SnapshotError, collect, draw


def main(argv: list[str] | None = None) -> int:
    """Collect, draw, say where; exit code 2 when there is nothing to draw."""
    parser = argparse.ArgumentParser(
        prog="python -m biomech_pipeline.commands.view_snapshot",
        description=__doc__.splitlines()[0],
    )
    parser.add_argument("--url", default="ws://127.0.0.1:8765", help="the viewer's address")
    parser.add_argument("--seconds", type=float, default=3.0, help="how long to collect (s)")
    parser.add_argument("--out", type=Path, default=Path("live_view.png"), help="PNG to write")
    parser.add_argument(
        "--wait", type=float, default=10.0, help="how long to wait for the viewer to accept (s)"
    )
    args = parser.parse_args(argv)
    try:
        messages = collect(args.url, args.seconds, args.wait).messages
    except SnapshotError as err:
        print(f"view_snapshot: {err}", file=sys.stderr)
        return 2
    counts = ", ".join(f"{topic} {len(m)}" for topic, m in sorted(messages.items()))
    print(f"view_snapshot: {draw(messages, args.out, f'{args.url}: {counts}')} ({counts})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
