"""Synthesize a recorded hand-cycling session with ground truth.

    python -m biomech_pipeline.commands.simulate --out DIR [--duration S] [--preset easy|hard]
        [--seed N] [--cadence RPM] [--power W] [--no-camera-topics] [--compress]
        [--motion FILE.c3d] [--subject-scales thorax=1.04,...] [--soft-tissue M]

What DIR holds: `biomech_pipeline.synthetic_session`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biomech_pipeline.model_builder import SegmentScales
from biomech_pipeline.synthesis import CyclingSettings
from biomech_pipeline.synthetic_session import SessionSettings, SimulationError, write_session
from rgbd_camera.synthetic import EFFECT_PRESETS


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="simulate", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--duration", type=float, default=10.0, help="seconds")
    parser.add_argument("--preset", default="easy", choices=sorted(EFFECT_PRESETS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cadence", type=float, default=60.0, help="RPM")
    parser.add_argument("--power", type=float, default=30.0, help="W")
    parser.add_argument(
        "--no-camera-topics",
        action="store_true",
        help="only /camera/rgbd, not the realsense2_camera image topics",
    )
    parser.add_argument(
        "--compress", action="store_true", help="zstd-compress the bag (slower to replay)"
    )
    parser.add_argument(
        "--motion",
        type=Path,
        default=None,
        help="C3D whose marker trajectories drive the body (default: hand cycling)",
    )
    parser.add_argument(
        "--soft-tissue",
        type=float,
        default=0.0,
        help="skin-marker motion amplitude (m), e.g. 0.005",
    )
    parser.add_argument(
        "--subject-scales",
        default="",
        help="the subject's segment factors, e.g. thorax=1.04,clavicle=1.06,humerus=0.97"
        f" (segments: {', '.join(SegmentScales().__dict__)})",
    )
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    try:
        scales = {}
        for item in filter(None, args.subject_scales.split(",")):
            name, _, value = item.partition("=")
            if name.strip() not in SegmentScales().__dict__:
                raise SimulationError(f"--subject-scales: unknown segment {name.strip()!r}")
            scales[name.strip()] = float(value)
        settings = SessionSettings(
            motion_c3d=args.motion,
            soft_tissue_m=args.soft_tissue,
            duration_s=args.duration,
            preset=args.preset,
            seed=args.seed,
            cycling=CyclingSettings(cadence_rpm=args.cadence, power_w=args.power),
            camera_topics=not args.no_camera_topics,
            compress=args.compress,
            subject_scales=SegmentScales(**scales),
        )
        info = write_session(args.out, settings, progress=not args.quiet)
    except (SimulationError, ValueError, OSError) as err:
        print(f"simulate: {err}", file=sys.stderr)
        return 2
    print(
        f"simulate: {info['frames']} frames ({len(info['dropped_frames'])} dropped) in {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
