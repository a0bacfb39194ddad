"""Benchmark: this project's IK against OpenSim 4.6's, side by side on the real trial.

The same trial (tests/data/markers_analogs.c3d, 580 frames at 100 Hz, the
mapped markers, unscaled or scaled as `bench_real_trial`) and the same model:
the default model written as `.osim` by `biomech_pipeline.osim.write_osim`,
first held to the bioMod by `check_conversion` (every coordinate alone, and
combined poses: the two files must put every marker at the same place, or the
benchmark stops). Solved by
- OpenSim's `InverseKinematicsSolver` (what its InverseKinematicsTool runs:
  assembled on the first frame, then tracked frame by frame; accuracy 1e-5 as
  the tool's default, every marker weight 1, coordinates clamped to the
  model's ranges),
- this project's IK as `analyze` runs it (`MarkerIK`: EKF, outliers, holds;
  ranges counted, not enforced),
- this project's per-frame bounded least squares (`fit_pose` within the
  ranges, warm-started from the previous frame, the first frame from every
  quarter turn of the root).
and, for time only, OpenSim's InverseKinematicsTool as users run it (a .trc
file in, a .mot out: per frame, its wall time over the frames). Every figure
is computed the same way for all three from their joint angles,
with biorbd on the bioMod: the marker residual (RMS over the frame's measured
markers), frames with a joint-angle step above 10 deg, DoF-frames and frames
outside the joint ranges (the free thorax has none), time per frame (median /
p95 over the frames; ranges over the runs), and the per-DoF angle difference
to OpenSim (median / p95, deg).

Usage (environment sourced; `opensim` from requirements.txt):
    python benchmarks/bench_opensim_ik.py [--runs 3] [--scaled]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from machine import describe

from biomech_pipeline.kinematics import IkSettings, MarkerIK, fit_pose
from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.osim import check_conversion, write_osim
from biomech_pipeline.static_scaling import scale_mapping, trial_markers

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"
TRIAL = DATA / "markers_analogs.c3d"
MAPPING = DATA / "markers_analogs_default_mapping.yaml"
SCALING = DATA / "markers_analogs_scaling.yaml"
RATE_HZ = 100.0
STEP_DEG = 10.0
ACCURACY = 1e-5  # InverseKinematicsTool's default


def marker_table(names: list[str], markers: np.ndarray) -> object:
    """OpenSim's TimeSeriesTableVec3 of `markers` (frames, n, 3) m named `names`, at
    RATE_HZ; a missing marker is NaN (OpenSim's IK leaves it out)."""
    import opensim

    table = opensim.TimeSeriesTableVec3()
    table.setColumnLabels(names)
    for k, frame in enumerate(markers):
        row = opensim.RowVectorVec3(len(names))
        for i, point in enumerate(frame):
            row[i] = opensim.Vec3(*point) if np.isfinite(point).all() else opensim.Vec3(np.nan)
        table.appendRow(k / RATE_HZ, row)
    table.addTableMetaDataString("Units", "m")
    return table


def opensim_ik(
    osim_path: Path, names: list[str], markers: np.ndarray, dofs: list[str]
) -> tuple[np.ndarray, np.ndarray]:
    """OpenSim's IK of `markers` (frames, n, 3) m named `names` (NaN: missing): q per frame
    (frames, nq) of the coordinates named `dofs` (`write_osim` names them as the bioMod's
    DoFs), and the solve time per frame (s)."""
    import opensim

    model = opensim.Model(str(osim_path))
    state = model.initSystem()
    table = marker_table(names, markers)
    weights = opensim.SetMarkerWeights()
    for name in names:
        weights.cloneAndAppend(opensim.MarkerWeight(name, 1.0))
    reference = opensim.MarkersReference(table, weights)
    solver = opensim.InverseKinematicsSolver(
        model, reference, opensim.SimTKArrayCoordinateReference()
    )
    solver.setAccuracy(ACCURACY)
    coordinates = model.getCoordinateSet()
    q = np.zeros((len(markers), coordinates.getSize()))
    seconds = np.zeros(len(markers))
    for k in range(len(markers)):
        state.setTime(k / RATE_HZ)
        start = time.perf_counter()
        if k == 0:
            solver.assemble(state)
        else:
            solver.track(state)
        seconds[k] = time.perf_counter() - start
        q[k] = [coordinates.get(i).getValue(state) for i in range(coordinates.getSize())]
    return q[:, [coordinates.getIndex(d) for d in dofs]], seconds


def opensim_tool_seconds(
    osim_path: Path, names: list[str], markers: np.ndarray, work: Path
) -> float:
    """Wall time (s) of OpenSim's InverseKinematicsTool as users run it: the markers
    written as a .trc file, the tool reading it and the model, solving every frame and
    writing its .mot (the same settings as `opensim_ik`)."""
    import opensim

    table = marker_table(names, markers)
    for key in ("DataRate", "CameraRate"):
        table.addTableMetaDataString(key, str(RATE_HZ))
    trc = work / "trial.trc"
    opensim.TRCFileAdapter.write(table, str(trc))
    start = time.perf_counter()
    tool = opensim.InverseKinematicsTool()
    model = opensim.Model(str(osim_path))  # kept: the tool does not own it
    tool.setModel(model)
    tool.setMarkerDataFileName(str(trc))
    tool.setStartTime(0.0)
    tool.setEndTime((len(markers) - 1) / RATE_HZ)
    tool.set_accuracy(ACCURACY)
    tasks = tool.getIKTaskSet()
    for name in names:
        task = opensim.IKMarkerTask()
        task.setName(name)
        task.setWeight(1.0)
        tasks.cloneAndAppend(task)
    tool.setResultsDir(str(work))
    tool.setOutputMotionFileName(str(work / "ik.mot"))
    tool.run()
    return time.perf_counter() - start


def project_ik(model: BiomechModel, markers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`MarkerIK` (as `analyze`) on every frame: q (frames, nq), time per frame (s)."""
    ik = MarkerIK(model, IkSettings(rate_hz=RATE_HZ))
    q = np.full((len(markers), model.nq), np.nan)
    seconds = np.zeros(len(markers))
    for k, frame in enumerate(markers):
        start = time.perf_counter()
        state = ik.step(frame, k)
        seconds[k] = time.perf_counter() - start
        if state is not None:
            q[k] = state.q
    return q, seconds


def bounded_least_squares(
    model: BiomechModel, markers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """`fit_pose` within the ranges per frame, warm-started: q (frames, nq), time (s)."""
    q = np.zeros((len(markers), model.nq))
    seconds = np.zeros(len(markers))
    previous = None
    for k, frame in enumerate(markers):
        start = time.perf_counter()
        previous = fit_pose(model, frame, previous, within_ranges=True)
        seconds[k] = time.perf_counter() - start
        q[k] = previous
    return q, seconds


def figures(model: BiomechModel, markers: np.ndarray, q: np.ndarray) -> dict[str, float]:
    """Residual, steps and range figures of one solution, computed the same way for all."""
    residual = np.full(len(q), np.nan)
    for k, (pose, frame) in enumerate(zip(q, markers, strict=True)):
        if np.isfinite(pose).all():
            d = np.linalg.norm(model.technical_markers(pose) - frame, axis=1)
            residual[k] = np.sqrt(np.nanmean(d**2))
    rotation = np.array(["_Rot" in n for n in model.names.dofs])
    steps = np.degrees(np.abs(np.diff(q[:, rotation], axis=0))).max(axis=1)
    outside = (q < model.q_lower - 1e-9) | (q > model.q_upper + 1e-9)
    return {
        "residual mean mm": float(np.nanmean(residual) * 1e3),
        "residual p95 mm": float(np.nanpercentile(residual, 95) * 1e3),
        f"frames with a step > {STEP_DEG:g} deg": int((steps > STEP_DEG).sum()),
        "largest step deg": float(np.nanmax(steps)),
        "DoF-frames outside ranges": int(outside.sum()),
        "frames outside ranges": int(outside.any(axis=1).sum()),
    }


def joint_differences(model: BiomechModel, q: np.ndarray, reference: np.ndarray) -> str:
    """Per segment, median / p95 over the frames of the angle (deg) of the rotation between
    its joint rotations in `q` and in `reference` (parametrization-free: equivalent Euler
    angles, or the trade of two angles in a gimbal lock, count 0), and of the distance (mm)
    between its joint translations."""
    from scipy.spatial.transform import Rotation

    out, first = [], 0
    for k in range(model.biorbd.nbSegment()):
        segment = model.biorbd.segment(k)
        translations, rotations = segment.seqT().to_string(), segment.seqR().to_string()
        t = slice(first, first + len(translations))
        r = slice(t.stop, t.stop + len(rotations))
        first = r.stop
        name = segment.name().to_string()
        if rotations:
            turn = Rotation.from_euler(rotations.upper(), q[:, r]).inv() * Rotation.from_euler(
                rotations.upper(), reference[:, r]
            )
            angle = np.degrees(turn.magnitude())
            out.append(f"{name} {np.median(angle):.1f}/{np.percentile(angle, 95):.1f} deg")
        if translations:
            distance = np.linalg.norm(q[:, t] - reference[:, t], axis=1) * 1e3
            out.append(f"{name} {np.median(distance):.1f}/{np.percentile(distance, 95):.1f} mm")
    return ", ".join(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--scaled", action="store_true", help="the scaled and placed model")
    parser.add_argument("--mapping", type=Path, default=MAPPING, help="the trial's mapping")
    parser.add_argument("--scaling", type=Path, default=SCALING, help="its scaling")
    args = parser.parse_args()
    print(describe())
    with tempfile.TemporaryDirectory(prefix="bench_opensim_") as folder:
        work = Path(folder)
        mapping_path = args.mapping
        if args.scaled:
            scale_mapping(TRIAL, args.mapping, work / "scaled", args.scaling, static_frames="0:30")
            mapping_path = work / "scaled" / "mapping.yaml"
        mapping = SessionMapping.load(mapping_path)
        model = mapping.model
        bio = work / "model.bioMod"
        bio.write_text(model.path.read_text(encoding="utf-8"), encoding="utf-8")
        model = BiomechModel.load(bio)
        osim_path = write_osim(model, work / "model.osim")
        report = check_conversion(osim_path, bio, tolerance_m=1e-6)
        print(
            f"conversion held to the bioMod: {len(report.coordinates)} coordinates, combined"
            f" poses within {report.combined_pose_error_m * 1e3:.2e} mm"
        )
        markers = trial_markers(TRIAL, mapping)
        seen = ~np.isnan(markers).all(axis=(0, 2))
        names = [n for n, s in zip(model.names.technical_markers, seen, strict=True) if s]
        print(
            f"trial: {len(markers)} frames, {len(names)} markers; model"
            f" {'scaled' if args.scaled else 'unscaled'}, {model.nq} DoF"
        )
        solvers = {
            "OpenSim 4.6 IK": lambda: opensim_ik(
                osim_path, names, markers[:, seen], list(model.names.dofs)
            ),
            "this project (analyze's IK)": lambda: project_ik(model, markers),
            "this project, bounded least squares": lambda: bounded_least_squares(model, markers),
        }
        results, times = {}, {}
        for label, solve in solvers.items():
            per_run = []
            for _ in range(args.runs):
                q, seconds = solve()
                per_run.append(seconds)
            results[label] = q
            times[label] = per_run
        tool = [
            opensim_tool_seconds(osim_path, names, markers[:, seen], work) for _ in range(args.runs)
        ]
    rows = {label: figures(model, markers, q) for label, q in results.items()}
    for label, per_run in times.items():
        ms = [s * 1e3 for s in per_run]
        rows[label]["time per frame median ms"] = [float(np.median(m)) for m in ms]
        rows[label]["time per frame p95 ms"] = [float(np.percentile(m, 95)) for m in ms]
        rows[label]["time per frame mean ms"] = [float(np.mean(m)) for m in ms]
    for label in rows:
        rows[label]["whole tool per frame ms"] = "—"
    rows["OpenSim 4.6 IK"]["whole tool per frame ms"] = [t / len(markers) * 1e3 for t in tool]
    labels = list(rows)
    print("\n| | " + " | ".join(labels) + " |\n|---|" + "---|" * len(labels))
    for key in rows[labels[0]]:
        cells = []
        for label in labels:
            value = rows[label][key]
            if isinstance(value, list):
                cells.append(
                    f"{min(value):.2f}–{max(value):.2f}" if len(value) > 1 else f"{value[0]:.2f}"
                )
            else:
                cells.append(f"{value:.1f}" if isinstance(value, float) else str(value))
        print(f"| {key} | " + " | ".join(cells) + " |")
    reference = results["OpenSim 4.6 IK"]
    for label in labels[1:]:
        print(
            f"\n{label} vs OpenSim, median/p95 per joint: "
            f"{joint_differences(model, results[label], reference)}"
        )


if __name__ == "__main__":
    main()
