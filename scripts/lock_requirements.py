"""Write requirements/constraints.txt from the packages installed in this interpreter.

Run inside a fresh venv after `pip install -r requirements/requirements.txt`
(`make lock` does that). Only real distributions (`.dist-info`) are listed:
some ROS wheels also ship legacy `.egg-info` folders (e.g. `rclpy-7.1.5`) that
describe no installable package.
"""

from __future__ import annotations

import sys
from importlib import metadata
from pathlib import Path

HEADER = (
    "# Exact versions for the pip-only environment (Python 3.11 and 3.12, x86_64).\n"
    "# Regenerate with `make lock` (fresh venv, requirements.txt, then this file).\n"
)
SKIPPED = {"pip", "wheel"}


def main() -> int:
    """Print or write the pinned list; argument: output path."""
    pins = {}
    for dist in metadata.distributions():
        path = getattr(dist, "_path", None)
        name = dist.metadata["Name"]
        if path is None or not str(path).endswith(".dist-info") or name is None:
            continue
        if name.lower() in SKIPPED:
            continue
        pins[name.lower()] = f"{name}=={dist.version}"
    text = HEADER + "".join(line + "\n" for _, line in sorted(pins.items()))
    Path(sys.argv[1]).write_text(text, encoding="utf-8")
    print(f"wrote {len(pins)} pins to {sys.argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
