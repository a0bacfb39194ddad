"""Run the musculoskeletal pipeline offline on a recorded session (C3D or rosbag2).

    python -m biomech_pipeline.commands.analyze SESSION --out DIR [--mapping YAML]
        [--smoothing kalman|moving_average|none] [--solver daqp|osqp]
        [--force-channels Fx,Fy,Fz] [--mvc-c3d FILE ...]

What is read and written: `biomech_pipeline.offline_analysis`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from biomech_pipeline.c3d import C3dError, read_c3d_file
from biomech_pipeline.emg import EnvelopeSettings, mvc_from_trials
from biomech_pipeline.kinematics import ik_summary_text
from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.offline_analysis import SessionError, analyze, open_session
from biomech_pipeline.pipeline import PipelineSettings
from biomech_pipeline.static_optimization import SoSettings
from rgbd_camera.topics import EMG_RAW, MARKERS, WRENCH, in_root


def _mvc(args: argparse.Namespace, mapping: SessionMapping) -> np.ndarray | None:
    """MVC per mapped channel: from --mvc-c3d trials, else the mapping's mvc_v, else None."""
    if args.mvc_c3d:
        trials = [read_c3d_file(path) for path in args.mvc_c3d]
        emg = [t.analogs[mapping.emg_index(t.analog_labels)] for t in trials]
        return mvc_from_trials(emg, EnvelopeSettings(rate_hz=trials[0].analog_rate_hz))
    if mapping.mvc_v and set(mapping.mvc_v) == set(mapping.emg):
        return np.array([mapping.mvc_v[c] for c in mapping.emg])
    return None


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="analyze", description=__doc__.splitlines()[0])
    parser.add_argument("session", type=Path, help="C3D file or rosbag2 folder")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--mapping", type=Path, help="mapping YAML (default: default model)")
    parser.add_argument(
        "--smoothing", default="kalman", choices=("kalman", "moving_average", "none")
    )
    parser.add_argument("--solver", default="daqp", choices=("daqp", "osqp"))
    parser.add_argument(
        "--rate",
        type=float,
        default=None,
        help="marker rate (Hz) for IK and smoothing (default: the C3D's; 60 for bags)",
    )
    parser.add_argument(
        "--force-channels",
        default="",
        help="C3D analog channels of the hand force (sensor frame, N), e.g. Fx,Fy,Fz",
    )
    parser.add_argument(
        "--mvc-c3d",
        type=Path,
        nargs="*",
        default=[],
        help="maximal-effort trials (C3D) for the EMG normalization",
    )
    parser.add_argument(
        "--start-ns",
        type=int,
        default=0,
        help="time of the C3D's first frame (ns), e.g. a session.json start_ns",
    )
    parser.add_argument("--markers-topic", default=in_root(MARKERS))
    parser.add_argument("--wrench-topic", default=in_root(WRENCH))
    parser.add_argument("--emg-topic", default=in_root(EMG_RAW))
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        mapping = SessionMapping.load(args.mapping) if args.mapping else SessionMapping.default()
        topics = {"markers": args.markers_topic, "wrench": args.wrench_topic, "emg": args.emg_topic}
        channels = tuple(c for c in args.force_channels.split(",") if c)
        session = open_session(args.session, mapping, topics, channels, args.start_ns)
        rate = args.rate or session.marker_rate_hz or 60.0  # RGBD camera default
        base = PipelineSettings()
        settings = PipelineSettings(
            smoothing=args.smoothing,
            kalman=type(base.kalman)(**{**base.kalman.__dict__, "rate_hz": rate}),
            ik=type(base.ik)(**{**base.ik.__dict__, "rate_hz": rate}),
            so=mapping.so_settings(SoSettings(solver=args.solver)),
        )
        timing = analyze(
            session, mapping, args.out, settings, _mvc(args, mapping), progress=not args.quiet
        )
    except (SessionError, MappingError, C3dError, OSError) as err:
        print(f"analyze: {err}", file=sys.stderr)
        return 2
    print(
        f"analyze: {timing['frames_processed']} of {timing['frames_in']} frames processed"
        f" ({timing['frames_skipped']} skipped), outputs in {args.out}\n"
        f"  IK: {ik_summary_text(timing['ik'])}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
