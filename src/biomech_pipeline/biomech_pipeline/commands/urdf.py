"""Write a bioMod as a URDF robot, for RViz and robot_state_publisher.

    python -m biomech_pipeline.commands.urdf model.bioMod --out arm.urdf [--name arm]
        [--lab-frame lab]

The links and joints: `biomech_pipeline.urdf`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biomech_pipeline.model import BiomechModel, ModelError
from biomech_pipeline.urdf import urdf_text
from rgbd_camera import atomic


def main(argv: list[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m biomech_pipeline.commands.urdf", description=__doc__.splitlines()[0]
    )
    parser.add_argument("model", type=Path, help="the bioMod (e.g. a scale command's model.bioMod)")
    parser.add_argument("--out", type=Path, required=True, help="the URDF to write")
    parser.add_argument("--name", default="arm", help="the robot's name")
    parser.add_argument("--lab-frame", default="lab", help="the link the root hangs on")
    args = parser.parse_args(argv)
    try:
        model = BiomechModel.load(args.model)
    except ModelError as err:
        print(f"urdf: {err}", file=sys.stderr)
        return 2
    atomic.write_text(args.out, urdf_text(model, args.name, args.lab_frame))
    print(f"urdf: {args.out}: {model.biorbd.nbSegment()} segments, {model.nq} joints")
    return 0


if __name__ == "__main__":
    sys.exit(main())
