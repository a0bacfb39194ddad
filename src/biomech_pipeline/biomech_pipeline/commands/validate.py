"""Validate a recorded RGBD run against the session's reference (C3D) and ground truth.

    python -m biomech_pipeline.commands.validate RESULTS_BAG --session DIR --out DIR
        [--run NAME=DIR ...] [--scaling NAME=DIR ...]
        [--registration-frames 60] [--time-offset auto|trigger]

RESULTS_BAG: what the node graph published (`/markers`, `/biomech/kinematics`,
`/biomech/joint_torques`, `/biomech/muscle_forces`, `/tracker/timing`,
`/biomech/timing`, recorded by `rgbd_camera recorder`). DIR (--session):
`session/` (the input bag: `/camera/rgbd` frame numbers and stamps, and,
for synthetic sessions, `/ground_truth/*`), `reference.c3d` (optoelectronic
markers, lab frame) and `session.json` (`start_ns`: the reference trigger;
`subject_scales` for synthetic sessions). --run: other runs of the pipeline
(`biomech_pipeline analyze` output folders), e.g. the reference C3D with the
minimal (RGBD) and the redundant marker set, compared pairwise with the RGBD
run (named `rgbd`) and each other (paper Table 2). --scaling: each method's
`biomech_pipeline scale` folder, for the scaling-factor table (Table 1).

Steps (paper §2.3, §2.6): the RGBD markers are interpolated over frame
gaps of up to 3 frames at the camera rate from their frame numbers and
resampled to the reference rate; time alignment by the shared trigger (`start_ns`) or, with
`--time-offset auto`, by cross-correlation of a marker coordinate;
registration = the rigid transform camera -> lab fitted on the first
synchronized frames (`--registration-frames`), its inverse brings the
reference into the camera frame, where errors split into image plane (x, y)
and depth (z); Bland-Altman per axis and RMSE by depth bin; against the
ground truth, label swaps, availability and the frames a marker takes to be
found again after an occlusion; joint angles,
torques and muscle forces of every pair of runs (the second interpolated at
the first's times, start-up left out) and of each run against the ground
truth; cycle mean ± SD plots per run; per-stage timing and end-to-end
latency (receive time minus the camera stamp: meaningful when the run was
stamped live, e.g. `bringup --restamp`). Writes `report.md` with PNG
figures, `metrics.json` (ARCHITECTURE.md §6 keys) and CSV tables.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from biomech_pipeline.c3d import C3dError
from biomech_pipeline.validation.agreement import ValidationError, distribution
from biomech_pipeline.validation.figures import write_figures
from biomech_pipeline.validation.metrics import (
    FrameCounts,
    Metrics,
    joint_truth_metrics,
    latency,
    marker_truth_metrics,
    method_comparison,
    reference_comparison,
)
from biomech_pipeline.validation.reading import (
    RunData,
    ik_of_runs,
    labels_frame,
    scaling_records,
    series_from_analyze,
    series_from_run,
    session_info,
    truth_series,
)
from biomech_pipeline.validation.report import summary, write_outputs


def validate(
    results: Path,
    session: Path,
    out: Path,
    runs: dict[str, Path] | None = None,
    registration_frames: int = 60,
    offset: str = "trigger",
    scalings: dict[str, Path] | None = None,
) -> Metrics:
    """Compute everything and write the report into `out`."""
    out.mkdir(parents=True, exist_ok=True)
    run = RunData(results, session / "session")
    if not run.markers:
        raise ValidationError(f"{results} has no /markers messages")
    info = session_info(session)
    label_frame = labels_frame(session)
    frames_in = len([n for n in run.frame_stamps if n > label_frame]) or len(run.frame_stamps)
    start_ns = int(info["start_ns"])
    series = [series_from_run(run, start_ns)] + [
        series_from_analyze(name, folder, start_ns) for name, folder in (runs or {}).items()
    ]
    truth_run = truth_series(run, start_ns)
    metrics = Metrics(
        frames=FrameCounts(frames_in, len(run.markers), len(run.muscles)),
        markers_vs_ground_truth=marker_truth_metrics(run),
        markers_vs_reference=reference_comparison(run, session, registration_frames, offset),
        joints_vs_ground_truth=joint_truth_metrics(run),
        method_comparison=method_comparison(series, truth_run),
        scaling_factors=scaling_records(scalings or {}, info),
        ik_of_runs=ik_of_runs(runs or {}),
        stage_timing_ms={name: distribution(v) for name, v in sorted(run.timings.items())},
        latency_ms=latency(run),
    )
    figures = write_figures(out, metrics.markers_vs_reference, series, truth_run)
    write_outputs(out, metrics, figures)
    return metrics


def _named_folders(items: list[str], option: str) -> dict[str, Path]:
    """NAME=DIR arguments as {name: folder}; a clear error for any other form."""
    out = {}
    for item in items:
        name, sep, folder = item.partition("=")
        if not sep or not name or not folder:
            raise SystemExit(f"validate: {option} {item!r}: expected NAME=DIR")
        if name == "rgbd" and option == "--run":
            raise SystemExit("validate: --run rgbd: the name of the recorded RGBD run is taken")
        out[name] = Path(folder)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="validate", description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="rosbag2 of the RGBD run's outputs")
    parser.add_argument("--session", type=Path, required=True, help="session folder")
    parser.add_argument("--out", type=Path, required=True, help="report folder")
    parser.add_argument(
        "--run",
        action="append",
        default=[],
        metavar="NAME=DIR",
        help="another pipeline run to compare with (analyze output), e.g. minimal=DIR",
    )
    parser.add_argument(
        "--scaling",
        action="append",
        default=[],
        metavar="NAME=DIR",
        help="a method's scale output (scaling.json), e.g. rgbd=DIR",
    )
    parser.add_argument("--registration-frames", type=int, default=60)
    parser.add_argument("--time-offset", choices=("trigger", "auto"), default="trigger")
    parser.add_argument("--summary", action="store_true", help="print the summary table")
    args = parser.parse_args(argv)
    try:
        metrics = validate(
            args.results,
            args.session,
            args.out,
            _named_folders(args.run, "--run"),
            args.registration_frames,
            args.time_offset,
            _named_folders(args.scaling, "--scaling"),
        )
    except (ValidationError, C3dError, OSError, KeyError) as err:
        print(f"validate: {err}", file=sys.stderr)
        return 2
    if args.summary:
        print(summary(metrics))
    print(f"validate: {metrics.frames.tracked} frames compared; report in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
