"""Benchmark: per-frame musculoskeletal pipeline (smoothing, IK, ID, SO), 34 and 31 muscles.

Streams a 60 RPM hand-cycling-like motion (markers by forward kinematics +
2 mm noise, a rotating hand force, 8 EMG channels) through
`BiomechPipeline`, several runs, and prints per-stage median and p95 (ms)
plus IK + ID + SO, for each static-optimization solver, on the default model
(34 muscles) and on its 31-muscle variant (the size of the Wu et al. model). Also prints how far
OSQP's activations are from the exact (daqp) solution on the same frames.

Usage (environment sourced): python benchmarks/bench_biomech.py [--runs 5] [--frames 600]
"""

from __future__ import annotations

import argparse

import numpy as np
from machine import describe

from biomech_pipeline.dynamics import HandForce
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import HAND_GRIP_MARKER, REFERENCE_POSE_ARM, ModelOptions
from biomech_pipeline.model_data import EXCLUDED_FOR_31_MUSCLES, RECORDED_MUSCLES
from biomech_pipeline.pipeline import BiomechPipeline, PipelineSettings
from biomech_pipeline.static_optimization import SoSettings

RATE_HZ = 60.0


def stream(model: BiomechModel, n: int, seed: int) -> list[tuple]:
    """(markers, force, emg) per frame of a 1 Hz cycling-like motion."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    amplitude = np.array([0.05, 0.05, 0.1, 0.1, 0.1, 0.4, 0.2, 0.2, 0.4, 0.3])
    q = REFERENCE_POSE_ARM + amplitude * np.sin(2 * np.pi * t[:, None] + np.arange(10))
    frames = []
    for i in range(n):
        markers = model.technical_markers(q[i]) + rng.normal(0, 0.002, (13, 3))
        force = np.array([20 * np.cos(2 * np.pi * t[i]), 10 * np.sin(2 * np.pi * t[i]), -15.0])
        emg = 0.2 + 0.15 * np.sin(2 * np.pi * t[i] + np.arange(8))
        frames.append((markers, force, emg))
    return frames


def run(model: BiomechModel, solver: str, frames: list[tuple]) -> tuple[dict, list]:
    """Per-stage times (ms) and activations of one pass."""
    pipeline = BiomechPipeline(
        model,
        HandForce.at_marker(model, HAND_GRIP_MARKER),
        tuple(RECORDED_MUSCLES.values()),
        PipelineSettings(so=SoSettings(solver=solver)),
    )
    times: dict[str, list[float]] = {}
    activations = []
    for i, (markers, force, emg) in enumerate(frames):
        result = pipeline.step(i, i, markers, force, emg)
        if result is None or i < 10:  # EKF start-up frames are not steady state
            activations.append(None)
            continue
        for stage, ms in result.timings_ms.items():
            times.setdefault(stage, []).append(ms)
        times.setdefault("ik+id+so", []).append(
            result.timings_ms["ik"] + result.timings_ms["id"] + result.timings_ms["so"]
        )
        activations.append(result.muscles.activation)
    return times, activations


def main() -> None:
    """Run and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--frames", type=int, default=600)
    args = parser.parse_args()
    print(describe())
    variants = {
        "default": ModelOptions(),
        "31 muscles": ModelOptions(excluded_muscles=EXCLUDED_FOR_31_MUSCLES),
    }
    for label, options in variants.items():
        model = BiomechModel.default(options)
        print(
            f"model: {label}, {model.nq} DoF, {model.n_muscles} muscles, 13 markers;"
            f" {args.runs} runs x {args.frames} frames\n"
        )
        report(model, stream(model, args.frames, seed=0), args.runs)


def report(model: BiomechModel, frames: list[tuple], runs: int) -> None:
    """Per-stage table for each solver on one model."""
    exact = None
    for solver in ("daqp", "osqp"):
        merged: dict[str, list[float]] = {}
        for _ in range(runs):
            times, activations = run(model, solver, frames)
            for stage, values in times.items():
                merged.setdefault(stage, []).extend(values)
        print(f"solver {solver}")
        print(f"  {'stage':10s} {'median ms':>10s} {'p95 ms':>8s}")
        for stage, values in merged.items():
            print(f"  {stage:10s} {np.median(values):10.3f} {np.percentile(values, 95):8.3f}")
        if solver == "daqp":
            exact = activations
        else:
            gaps = [
                np.abs(a - b).max()
                for a, b in zip(exact, activations, strict=True)
                if a is not None and b is not None
            ]
            print(f"  activation gap to daqp: median {np.median(gaps):.2e}, max {np.max(gaps):.2e}")
        print()


if __name__ == "__main__":
    main()
