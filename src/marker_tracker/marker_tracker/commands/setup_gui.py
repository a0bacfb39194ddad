"""Session set-up in the browser: areas, filters with a live blob preview, labels.

    python -m marker_tracker.commands.setup_gui (BAG | --live [--topic /camera/rgbd])
        --out DIR [--config tracker.yaml] [--labels labels.yaml] [--host 127.0.0.1]
        [--port 8765]

The page, what it checks and saves, its HTTP API and who may use it:
`marker_tracker.setup_app`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from marker_tracker.config import ConfigError
from marker_tracker.setup_app import SetupError, load_app, make_server
from marker_tracker.tracker import TrackingError
from rgbd_camera.topics import RGBD, in_root


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="setup_gui", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, nargs="?", help="rosbag2 with /camera/rgbd")
    parser.add_argument("--live", action="store_true", help="frames of a running camera")
    parser.add_argument(
        "--topic",
        default=in_root(RGBD),
        help="--live: the RGBD topic (a station's: /station1/camera/rgbd)",
    )
    parser.add_argument("--out", type=Path, required=True, help="folder for the saved files")
    parser.add_argument("--config", type=Path, help="tracker YAML to start from")
    parser.add_argument("--labels", type=Path, help="labels YAML to start from")
    parser.add_argument("--host", default="127.0.0.1", help="address to serve on (loopback)")
    parser.add_argument("--port", type=int, default=8765)
    args = parser.parse_args(argv)
    if (args.bag is None) == (not args.live):
        parser.error("give a BAG or --live (one of them)")
    try:
        app = load_app(
            args.bag, args.out, args.config, args.labels, args.topic if args.live else None
        )
        server = make_server(app, args.host, args.port)
    except (SetupError, ConfigError, TrackingError, OSError) as err:
        print(f"setup_gui: {err}", file=sys.stderr)
        return 2
    print(f"setup_gui: open {server.url} (Ctrl-C to stop); saves into {args.out}")
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
        app.frames.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
