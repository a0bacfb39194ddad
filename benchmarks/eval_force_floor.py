"""What the muscle-force comparison with the reference runs can resolve: its floor.

The demo's report compares the RGBD run's muscle forces with those of the minimal and
redundant runs (the same pipeline on the reference C3D markers). Those runs have errors
of their own (their IK, filtering and scaling), so even perfect RGBD kinematics would not
reach 0 N. This script measures that floor on a demo's outputs: the static optimization
on the synthetic session's *ground-truth* kinematics (q, qdot, qddot; the RGBD run's
model, the session's hand force and EMG, as the biomech node takes them), compared with
each reference run exactly as the report compares the RGBD run (`compare_series`: the
reference interpolated at these frames' times, start-up left out), beside the RGBD run's
own figures.

Usage (environment sourced, after `make demo`):
    python benchmarks/eval_force_floor.py [--demo out/demo]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from machine import describe

from biomech_pipeline.emg import EmgProcessor, EnvelopeSettings
from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.offline_analysis import open_session
from biomech_pipeline.pipeline import BiomechPipeline
from biomech_pipeline.validation.metrics import compare_series
from biomech_pipeline.validation.reading import (
    RunData,
    Series,
    series_from_analyze,
    series_from_run,
    session_info,
)
from rgbd_camera.topics import GROUND_TRUTH_MARKERS, in_root


def truth_kinematics_series(demo: Path, run: RunData, start_ns: int) -> Series:
    """Joint torques and muscle forces from the ground-truth kinematics, frame by frame."""
    mapping = SessionMapping.load(demo / "results/scaling/rgbd/mapping.yaml")
    mvc_v = np.array([mapping.mvc_v[channel] for channel in mapping.emg])
    # the ground-truth markers give the frames' clock: the hand force and the EMG
    # up to each frame come with it, as `analyze` reads a bag
    session = open_session(
        demo / "session/session", mapping, topics={"markers": in_root(GROUND_TRUTH_MARKERS)}
    )
    informed = mapping.informed_muscles
    emg = EmgProcessor(mvc_v, EnvelopeSettings(rate_hz=session.emg_rate_hz))
    pipeline = BiomechPipeline(mapping.model, mapping.hand, informed)
    activation = np.zeros(len(informed))
    settle = run.settle_frame()
    numbers, torques, forces = [], [], []
    for frame in session.frames:
        if frame.emg_v is not None and frame.emg_v.shape[1]:
            activation = emg.process(frame.emg_v)[:, -1]
        truth = run.truth_kinematics.get(frame.frame_number)
        if truth is None or frame.frame_number < settle:
            continue
        tau = pipeline.id.torques(truth.q, truth.qdot, truth.qddot, frame.force_lab_n)
        numbers.append(frame.frame_number)
        torques.append(tau)
        forces.append(pipeline.so.solve(truth.q, truth.qdot, tau, activation).force_n)
    t = run.stamps_s(numbers, start_ns)
    names = mapping.model.names
    return Series(
        "ground-truth kinematics",
        {
            "tau": (t, np.array(torques), tuple(names.dofs)),
            "force": (t, np.array(forces), tuple(names.muscles)),
        },
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", type=Path, default=Path("out/demo"), help="make demo's output")
    args = parser.parse_args()
    demo = args.demo
    start_ns = session_info(demo / "session")["start_ns"]
    run = RunData(demo / "results/graph", demo / "session/session")
    candidates = [
        series_from_run(run, start_ns),
        truth_kinematics_series(demo, run, start_ns),
    ]
    print(describe())
    print(f"demo outputs: {demo} ({len(run.kinematics)} RGBD frames)")
    print()
    print("RMSD against each reference run, as the demo's report computes it:")
    print(f"{'':34s} {'reference':>10s} {'torques N m':>12s} {'forces N':>9s}")
    for reference in ("minimal", "redundant"):
        theirs = series_from_analyze(reference, demo / "results" / reference, start_ns)
        for mine in candidates:
            rows = compare_series(mine, theirs)
            print(
                f"{mine.name:34s} {reference:>10s} {rows['tau'].rmsd:12.2f}"
                f" {rows['force'].rmsd:9.2f}"
            )
    rows = compare_series(candidates[0], candidates[1])
    print(
        f"{'rgbd vs ground-truth kinematics':34s} {'':>10s} {rows['tau'].rmsd:12.2f}"
        f" {rows['force'].rmsd:9.2f}"
    )


if __name__ == "__main__":
    main()
