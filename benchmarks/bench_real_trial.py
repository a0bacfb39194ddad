"""Benchmark: the musculoskeletal pipeline on the real trial (tests/data/markers_analogs.c3d).

`biomech_pipeline.offline_analysis` (the offline tool's core, writing its bag and CSVs)
on the real 100 Hz trial with the default model through
tests/data/markers_analogs_default_mapping.yaml, EMG-informed with MVCs from
the trial itself: unscaled and scaled (`biomech_pipeline.static_scaling` on the same
trial with tests/data/markers_analogs_scaling.yaml: factors and marker
placement on the first 30 frames), with 34 muscles and the 31-muscle
variant. Prints, per variant, the ranges over the runs of the per-stage
median and p95 (ms), of the offline throughput (frames / s of the whole
analysis, reading and writing included; model loading excluded) and the
IK's counters: marker residual, restarts, frames with a joint-angle step
above 10 deg, the largest step and the DoF-frames the IK put on a bound of the joint
ranges.

Usage (environment sourced): python benchmarks/bench_real_trial.py [--runs 5]
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml
from machine import describe

from biomech_pipeline.emg import EnvelopeSettings, mvc_from_trials
from biomech_pipeline.kinematics import IkSettings
from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.model_data import EXCLUDED_FOR_31_MUSCLES
from biomech_pipeline.offline_analysis import analyze, open_session
from biomech_pipeline.pipeline import PipelineSettings
from biomech_pipeline.static_scaling import scale_mapping

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
TRIAL = DATA / "markers_analogs.c3d"
MAPPING = DATA / "markers_analogs_default_mapping.yaml"
SCALING = DATA / "markers_analogs_scaling.yaml"
STATIC_FRAMES = "0:30"
STAGES = ("smoothing", "ik", "id", "so", "ik+id+so")


def mvc(mapping: SessionMapping) -> np.ndarray:
    """MVC per mapped EMG channel from the trial itself (as `analyze --mvc-c3d TRIAL`)."""
    import ezc3d

    c3d = ezc3d.c3d(str(TRIAL))
    labels = [str(x) for x in c3d["parameters"]["ANALOG"]["LABELS"]["value"]]
    rate = float(c3d["parameters"]["ANALOG"]["RATE"]["value"][0])
    emg = c3d["data"]["analogs"][0][mapping.emg_index(labels)]
    return mvc_from_trials([emg], EnvelopeSettings(rate_hz=rate))


def steps_deg(out: Path) -> np.ndarray:
    """Largest rotational step between consecutive frames of q.csv, per frame (deg)."""
    with (out / "q.csv").open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    rotation = [i for i, name in enumerate(rows[0]) if "_Rot" in name]
    q = np.array([[float(row[i]) for i in rotation] for row in rows[1:]])
    return np.degrees(np.abs(np.diff(q, axis=0))).max(axis=1)


def run(mapping_path: Path, work: Path, label: str, runs: int) -> None:
    """`runs` analyses of the trial with one mapping; prints one block."""
    mapping = SessionMapping.load(mapping_path)
    settings = PipelineSettings(ik=IkSettings(rate_hz=100.0))
    mvc_v = mvc(mapping)
    per_run: dict[str, list[float]] = {}
    for k in range(runs):
        session = open_session(TRIAL, mapping)
        out = work / f"{label.replace(' ', '_')}_{k}"
        start = time.perf_counter()
        timing = analyze(session, mapping, out, settings, mvc_v, progress=False)
        elapsed = time.perf_counter() - start
        values = {"frames/s": timing["frames_processed"] / elapsed}
        for stage in STAGES:
            values[f"{stage} median"] = timing["stages"][stage]["median_ms"]
            values[f"{stage} p95"] = timing["stages"][stage]["p95_ms"]
        steps = steps_deg(out)
        values.update(
            residual_mm=timing["ik"]["residual_median_mm"],
            restarts=timing["ik"]["restarts"],
            steps_over_10deg=(steps > 10).sum(),
            largest_step_deg=steps.max(),
            at_bound=timing["ik"]["at_bound_frames"],
        )
        for key, value in values.items():
            per_run.setdefault(key, []).append(float(value))
    print(
        f"{label}: {mapping.model.nq} DoF, {mapping.model.n_muscles} muscles,"
        f" {timing['frames_processed']} frames, {runs} runs (ranges over runs)"
    )
    for key, values in per_run.items():
        print(f"  {key:18s} {min(values):10.3f} - {max(values):10.3f}")
    print()


def main() -> None:
    """Unscaled / scaled x 34 / 31 muscles."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    print(describe())
    with tempfile.TemporaryDirectory() as folder:
        work = Path(folder)
        content = yaml.safe_load(MAPPING.read_text(encoding="utf-8"))
        content["model_options"] = {
            **content["model_options"],
            "excluded_muscles": list(EXCLUDED_FOR_31_MUSCLES),
        }
        mapping_31 = work / "mapping_31.yaml"
        mapping_31.write_text(yaml.safe_dump(content), encoding="utf-8")
        for mapping, folder in ((MAPPING, "scaled"), (mapping_31, "scaled_31")):
            scale_mapping(TRIAL, mapping, work / folder, SCALING, static_frames=STATIC_FRAMES)
        variants = {
            "unscaled, 34 muscles": MAPPING,
            "unscaled, 31 muscles": mapping_31,
            "scaled, 34 muscles": work / "scaled" / "mapping.yaml",
            "scaled, 31 muscles": work / "scaled_31" / "mapping.yaml",
        }
        for label, path in variants.items():
            run(path, work, label, args.runs)


if __name__ == "__main__":
    main()
