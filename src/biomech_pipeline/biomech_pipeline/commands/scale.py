"""Scale a mapping's model (the default or any bioMod / .osim) from a static trial.

    python -m biomech_pipeline.commands.scale TRIAL --mapping YAML --out DIR
        [--scaling CONFIG.yaml] [--static-frames START:STOP] [--distance A-B=M ...]
        [--c7-manubrium M] [--markers-topic /markers] [--quiet]

TRIAL: a C3D (optoelectronic markers) or a rosbag2 folder with `/markers` (e.g. the
`marker_tracker track` output of an RGBD static trial). --scaling: the scaling
configuration (default: the default model's own, required for any other model).
--static-frames: the frames where the subject holds still, for marker placement (default:
all). --distance: a caliper distance (m) for a pair the trial lacks; --c7-manubrium M is
`--distance C7-ster=M`. What is written: `biomech_pipeline.static_scaling`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biomech_pipeline.mapping import MappingError
from biomech_pipeline.model import ModelError
from biomech_pipeline.model_builder import ModelBuildError
from biomech_pipeline.offline_analysis import SessionError
from biomech_pipeline.osim import OsimError
from biomech_pipeline.scaling import FactorResult, Placement, ScalingError
from biomech_pipeline.static_scaling import scale_mapping
from rgbd_camera.topics import MARKERS, in_root


def table(result: FactorResult, placement: Placement | None = None) -> str:
    """Factors, the pairs behind each (or that it was not measured), and the placement."""
    lines = [f"  {'factor':13s} {'value':>7s}  from"]
    for name, value in result.factors.items():
        pairs = result.pairs.get(name, {})
        source = ", ".join(pairs) if result.measured[name] else "not measured"
        lines.append(f"  {name:13s} {value:7.3f}  {source}")
    if placement is not None:
        worst = max(placement.moved_m.items(), key=lambda item: item[1])
        lines.append(
            f"  markers placed on the static pose: {len(placement.moved_m)} moved,"
            f" {placement.residual_m * 1e3:.1f} mm RMS before, largest {worst[0]}"
            f" {worst[1] * 1e3:.1f} mm"
        )
    return "\n".join(lines)


def _distance(text: str) -> tuple[tuple[str, str], float]:
    try:
        pair, value = text.split("=")
        a, b = pair.split("-")
        return (a, b), float(value)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: expected A-B=METRES") from err


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="scale", description=__doc__.splitlines()[0])
    parser.add_argument("trial", type=Path, help="static trial: C3D file or rosbag2 folder")
    parser.add_argument("--mapping", type=Path, required=True, help="mapping YAML to scale")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--scaling", type=Path, default=None, help="scaling configuration YAML")
    parser.add_argument("--static-frames", default=None, help="START:STOP frames for placement")
    parser.add_argument(
        "--distance",
        type=_distance,
        action="append",
        default=[],
        help="caliper distance of a marker pair, A-B=METRES",
    )
    parser.add_argument("--c7-manubrium", type=float, default=None, help="caliper distance (m)")
    parser.add_argument("--markers-topic", default=in_root(MARKERS))
    parser.add_argument("--quiet", action="store_true", help="no factor table")
    args = parser.parse_args(argv)
    distances = dict(args.distance)
    if args.c7_manubrium is not None:
        distances[("C7", "ster")] = args.c7_manubrium
    try:
        result, placement = scale_mapping(
            args.trial,
            args.mapping,
            args.out,
            args.scaling,
            distances,
            args.static_frames,
            args.markers_topic,
        )
    except (
        ScalingError,
        SessionError,
        MappingError,
        ModelError,
        ModelBuildError,
        OsimError,
        OSError,
    ) as err:
        print(f"scale: {err}", file=sys.stderr)
        return 2
    if not args.quiet:
        print(table(result, placement))
    print(f"scale: scaled mapping in {args.out / 'mapping.yaml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
