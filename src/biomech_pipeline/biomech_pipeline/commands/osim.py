"""Convert an OpenSim .osim model to a bioMod (biobuddy), checked by OpenSim.

    python -m biomech_pipeline.commands.osim MODEL.osim --out MODEL.bioMod [--tolerance-mm 0.1]

The conversion and its check: `biomech_pipeline.osim`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biomech_pipeline.osim import OsimError, convert_osim


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m biomech_pipeline.commands.osim",
        description="Convert an OpenSim .osim model to a bioMod (biobuddy), checked by OpenSim.",
    )
    parser.add_argument("osim", type=Path, help="the OpenSim model")
    parser.add_argument("--out", type=Path, required=True, help="the bioMod to write")
    parser.add_argument(
        "--tolerance-mm",
        type=float,
        default=0.1,
        help="largest marker distance allowed between the two (mm)",
    )
    args = parser.parse_args(argv)
    try:
        report = convert_osim(args.osim, args.out, args.tolerance_mm * 1e-3)
    except OsimError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    worst = max((c.max_marker_error_m for c in report.coordinates), default=0.0)
    print(
        f"wrote {args.out}: {len(report.coordinates)} coordinates, markers within"
        f" {worst * 1e3:.4f} mm of OpenSim's"
    )
    if report.tilted_joints:
        print(f"  left-handed rotation axes worked around in {list(report.tilted_joints)}")
    for name, error in report.muscle_length_errors_m.items():
        print(
            f"  warning: muscle {name}: length up to {error * 1e3:.1f} mm from OpenSim's"
            " (its forces are not OpenSim's)"
        )
    print(f"  report: {args.out.with_suffix('.conversion.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
