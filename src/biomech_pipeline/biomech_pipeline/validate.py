"""Validate a recorded RGBD run against the session's reference (C3D) and ground truth.

    python -m biomech_pipeline.validate RESULTS_BAG --session DIR --out DIR
        [--run NAME=DIR ...] [--scaling NAME=DIR ...]
        [--registration-frames 60] [--time-offset auto|trigger]

RESULTS_BAG: what the node graph published (`/markers`, `/biomech/kinematics`,
`/biomech/joint_torques`, `/biomech/muscle_forces`, `/tracker/timing`,
`/biomech/timing`, recorded by `rgbd_camera recorder`). DIR (--session):
`session/` (the input bag: `/camera/rgbd` frame numbers and stamps, and,
for synthetic sessions, `/ground_truth/*`), `reference.c3d` (optoelectronic
markers, lab frame) and `session.json` (`start_ns`: the reference trigger;
`subject_scales` for synthetic sessions). --run: other runs of the pipeline
(`biomech_pipeline.analyze` output folders), e.g. the reference C3D with the
minimal (RGBD) and the redundant marker set, compared pairwise with the RGBD
run (named `rgbd`) and each other (paper Table 2). --scaling: each method's
`biomech_pipeline.scale` folder, for the scaling-factor table (Table 1).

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
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biomech_pipeline.c3d import C3dError, read_c3d_file
from biomech_pipeline.validation import (
    ValidationError,
    apply,
    apply_inverse,
    bland_altman,
    cycle_profiles,
    cycles,
    distribution,
    fill_frame_gaps,
    resample,
    rigid_registration,
    rmse,
    time_offset,
)
from rgbd_camera import atomic
from rgbd_camera.topics import (
    BIOMECH_TIMING,
    GROUND_TRUTH_JOINT_TORQUES,
    GROUND_TRUTH_KINEMATICS,
    GROUND_TRUTH_MARKERS,
    JOINT_TORQUES,
    KINEMATICS,
    MARKERS,
    MUSCLE_FORCES,
    RGBD,
    TRACKER_TIMING,
    in_root,
)

CAMERA_RATE_HZ = 60.0
SETTLE_S = 0.5  # IK / filter start-up left out of the joint statistics
MAX_FILLED_GAP = 3  # camera frames interpolated at most (50 ms at 60 Hz)
PAPER = {  # Ceglia et al.: RGBD vs Vicon on real data, for scale
    "marker_rmse_3d_mm": 3.32,
    "joint_angle_rmsd_deg": 2.34,
    "joint_torque_rmsd_nm": 0.88,
    "latency_ms": 73.07,
    "tracking_ms": 10.35,
}


def _read(bag: Path, names: tuple[str, ...]) -> dict[str, list[tuple[int, object]]]:
    """{name: [(bag time ns, message)]} of the topics `names` (rgbd_camera.topics, as a root
    graph's bag holds them: `markers` is /markers); deserialized with the project's
    typestore."""
    from rosbags.highlevel import AnyReader

    from rgbd_camera.typestore import rgbd_typestore

    by_topic = {in_root(name): name for name in names}
    out: dict[str, list[tuple[int, object]]] = {name: [] for name in names}
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic in by_topic]
        if connections:
            for connection, time_ns, raw in reader.messages(connections=connections):
                message = reader.deserialize(raw, connection.msgtype)
                out[by_topic[connection.topic]].append((time_ns, message))
    return out


class RunData:
    """The RGBD run: markers, kinematics, torques, muscles and timings by camera frame number."""

    def __init__(self, results: Path, session_bag: Path) -> None:
        from rgbd_camera import conversions as conv

        data = _read(results, (MARKERS, KINEMATICS, JOINT_TORQUES, MUSCLE_FORCES,
                               TRACKER_TIMING, BIOMECH_TIMING))  # fmt: skip
        self.markers = {
            m.frame_number: (t, m)
            for t, m in ((t, conv.markers_from_msg(msg)) for t, msg in data[MARKERS])
        }
        self.kinematics = {
            k.frame_number: k for k in (conv.kinematics_from_msg(m) for _, m in data[KINEMATICS])
        }
        self.torques = {
            k.frame_number: k for k in (conv.torques_from_msg(m) for _, m in data[JOINT_TORQUES])
        }
        self.muscles = {}
        self.latency_ms: dict[str, list[float]] = {"markers": [], "muscle_forces": []}
        for time_ns, msg in data[MUSCLE_FORCES]:
            sample = conv.muscles_from_msg(msg)
            self.muscles[sample.frame_number] = sample
            self.latency_ms["muscle_forces"].append((time_ns - sample.stamp_ns) / 1e6)
        for time_ns, markers in self.markers.values():
            self.latency_ms["markers"].append((time_ns - markers.stamp_ns) / 1e6)
        self.timings: dict[str, list[float]] = {}
        for topic, prefix in ((TRACKER_TIMING, "tracker"), (BIOMECH_TIMING, "biomech")):
            for _, msg in data[topic]:
                timing = conv.timing_from_msg(msg)
                for stage, ms in zip(timing.stages, timing.duration_ms, strict=True):
                    self.timings.setdefault(f"{prefix}.{stage}", []).append(float(ms))
        inputs = _read(session_bag, (RGBD, GROUND_TRUTH_MARKERS, GROUND_TRUTH_KINEMATICS,
                                     GROUND_TRUTH_JOINT_TORQUES))  # fmt: skip
        # frame number -> the session's own stamp (a live-stamped run changes the stamps)
        self.frame_stamps = {int(m.frame_number): conv.stamp_from_msg(m) for _, m in inputs[RGBD]}
        self.truth_markers = {
            k.frame_number: k
            for k in (conv.markers_from_msg(m) for _, m in inputs[GROUND_TRUTH_MARKERS])
        }
        self.truth_kinematics = {
            k.frame_number: k
            for k in (conv.kinematics_from_msg(m) for _, m in inputs[GROUND_TRUTH_KINEMATICS])
        }
        self.truth_torques = {
            k.frame_number: k
            for k in (conv.torques_from_msg(m) for _, m in inputs[GROUND_TRUTH_JOINT_TORQUES])
        }


def _is_itself(truth: object, order: list[int], pixel: np.ndarray, i: int) -> bool:
    """Whether the visible true marker nearest to a tracked marker's pixel is marker i
    (truth markers in the tracked order); a hidden marker has no blob to be mistaken for."""
    distances = np.linalg.norm(truth.pixels[order] - pixel, axis=1)
    return int(np.argmin(np.where(truth.status[order] == 1, distances, np.inf))) == i


def marker_truth_metrics(run: RunData) -> tuple[dict, list[dict]]:
    """Tracked markers vs the ground truth (synthetic sessions), visible markers only. The
    3D RMSE counts every DETECTED position against its own marker's truth, swapped labels
    included (`all`, and its image-plane and depth parts); `without_swaps` leaves out the
    positions whose pixel sits nearest another visible marker (counted: `label_swaps`)."""
    errors, clean, per_marker, swaps, pixel_errors = [], [], {}, 0, []
    for number, (_, markers) in sorted(run.markers.items()):
        truth = run.truth_markers.get(number)
        if truth is None:
            continue
        order = [truth.names.index(n) for n in markers.names]
        for i, name in enumerate(markers.names):
            if truth.status[order[i]] != 1:
                continue
            entry = per_marker.setdefault(name, {"seen": 0, "found": 0, "errors": []})
            entry["seen"] += 1
            if markers.status[i] != 1:
                continue
            error = markers.positions_m[i] - truth.positions_m[order[i]]
            measured = np.isfinite(error).all()
            if measured:
                entry["errors"].append(error)
                errors.append(error)
            if not _is_itself(truth, order, markers.pixels[i], i):
                swaps += 1
                continue
            entry["found"] += 1
            pixel_errors.append(float(np.linalg.norm(truth.pixels[order[i]] - markers.pixels[i])))
            if measured:
                clean.append(error)
    if not errors:
        return {}, []
    e = np.array(errors)
    swap_free = np.array(clean).reshape(-1, 3)
    rows = []
    for name, entry in per_marker.items():
        m = np.array(entry["errors"]).reshape(-1, 3)
        rows.append(
            {
                "marker": name,
                "availability": entry["found"] / max(entry["seen"], 1),
                "rmse_3d_mm": 1000 * float(np.sqrt(np.mean(np.sum(m**2, axis=1))))
                if m.size
                else float("nan"),
            }
        )
    metrics = {
        "marker_rmse_3d_mm": {
            "all": 1000 * float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
            "image_plane": 1000 * float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
            "depth": 1000 * float(np.sqrt(np.mean(e[:, 2] ** 2))),
            "without_swaps": 1000 * float(np.sqrt(np.mean(np.sum(swap_free**2, axis=1))))
            if swap_free.size
            else float("nan"),
        },
        "pixel_error_px": distribution(pixel_errors),
        "bland_altman_mm": {
            axis: bland_altman(e[:, k], np.zeros(len(e))).as_dict(1000)
            for k, axis in enumerate("xyz")
        },
        "label_swaps": swaps,
        "availability": {r["marker"]: r["availability"] for r in rows},
        "recovery_frames": recovery_frames(run),
    }
    return metrics, rows


def recovery_frames(run: RunData) -> dict:
    """Frames from a marker's reappearance (ground truth: hidden, then visible again) to
    its first correct detection (DETECTED, nearest visible true marker); an occlusion that
    ends before the marker is found again counts as unrecovered."""
    pending: dict[str, int] = {}
    was_visible: dict[str, bool] = {}
    recoveries: list[int] = []
    unrecovered = 0
    for number, (_, markers) in sorted(run.markers.items()):
        truth = run.truth_markers.get(number)
        if truth is None:
            continue
        order = [truth.names.index(n) for n in markers.names]
        visible_truth = truth.status[order] == 1
        for i, name in enumerate(markers.names):
            visible = bool(visible_truth[i])
            if visible and was_visible.get(name) is False:
                pending[name] = number  # back in view
            if not visible and name in pending:
                del pending[name]
                unrecovered += 1
            was_visible[name] = visible
            back = name in pending and markers.status[i] == 1
            if back and _is_itself(truth, order, markers.pixels[i], i):
                recoveries.append(number - pending.pop(name))
    values = np.array(recoveries, dtype=np.float64)
    return {
        "episodes": len(recoveries) + unrecovered + len(pending),
        "median": float(np.median(values)) if values.size else float("nan"),
        "p95": float(np.percentile(values, 95)) if values.size else float("nan"),
        "max": int(values.max()) if values.size else 0,
        "unrecovered": unrecovered + len(pending),
    }


def reference_comparison(run: RunData, session: Path, frames: int, offset: str) -> dict:
    """RGBD markers vs the reference C3D: registration, resampling, errors in the camera frame."""
    c3d = read_c3d_file(session / "reference.c3d")
    labels, reference, rate = c3d.labels, c3d.points_m, c3d.rate_hz
    info = json.loads((session / "session.json").read_text(encoding="utf-8"))
    names = next(iter(run.markers.values()))[1].names
    common = [n for n in names if n in labels]
    if len(common) < 3:
        raise ValidationError(f"the reference has {len(common)} of the RGBD markers")
    numbers = np.array(sorted(run.markers))
    positions = np.array(
        [
            np.where(
                (run.markers[n][1].status == 1)[:, None], run.markers[n][1].positions_m, np.nan
            )
            for n in numbers
        ]
    )
    index = [names.index(n) for n in common]
    # dropped frames and short detection gaps only: a wrist hidden for 0.3 s is not a line
    full, filled = fill_frame_gaps(numbers, positions[:, index], max_gap=MAX_FILLED_GAP)
    start_ns = int(info["start_ns"])
    stamps = np.array(
        [run.frame_stamps.get(int(n), start_ns + round(n * 1e9 / CAMERA_RATE_HZ)) for n in full],
        dtype=np.float64,
    )
    rgbd_t = (stamps - start_ns) / 1e9
    ref_t = np.arange(reference.shape[0]) / rate
    rgbd_at_ref = resample(rgbd_t, filled, ref_t)  # (n_ref, n_common, 3), camera frame
    ref_points = reference[:, [labels.index(n) for n in common]]
    lag = 0.0
    if offset == "auto":  # align by cross-correlation of the distance between two markers
        span_rgbd = np.linalg.norm(rgbd_at_ref[:, -1] - rgbd_at_ref[:, 0], axis=1)
        span_ref = np.linalg.norm(ref_points[:, -1] - ref_points[:, 0], axis=1)
        lag = time_offset(span_ref, span_rgbd, rate, max_lag_s=0.5)
        rgbd_at_ref = resample(rgbd_t + lag, filled, ref_t)
    usable = np.isfinite(rgbd_at_ref).all(axis=2) & np.isfinite(ref_points).all(axis=2)
    synced = np.flatnonzero(usable.sum(axis=1) >= 6)[:frames]  # frames with 6+ common markers
    if synced.size == 0:
        raise ValidationError("no reference frame overlaps the RGBD run")
    rotation, translation = rigid_registration(rgbd_at_ref[synced], ref_points[synced])
    ref_in_camera = apply_inverse(rotation, translation, ref_points)
    residual = apply(rotation, translation, rgbd_at_ref[synced]) - ref_points[synced]
    error = rgbd_at_ref - ref_in_camera  # camera frame: x, y image plane, z depth
    depth = ref_in_camera[..., 2]
    bins = {}
    for low in np.arange(0.6, 1.6, 0.2):
        inside = (depth >= low) & (depth < low + 0.2) & np.isfinite(error).all(axis=-1)
        if inside.sum() > 10:
            bins[f"{low:.1f}-{low + 0.2:.1f} m"] = 1000 * rmse(
                np.linalg.norm(error[inside], axis=1), 0.0
            )
    return {
        "markers": common,
        "time_offset_s": lag,
        "registration_frames": int(synced.size),
        "registration_residual_mm": 1000 * rmse(np.linalg.norm(residual, axis=-1), 0.0),
        "rmse_mm": {
            "all": 1000 * rmse(np.linalg.norm(error, axis=-1), 0.0),
            "image_plane": 1000 * rmse(np.linalg.norm(error[..., :2], axis=-1), 0.0),
            "depth": 1000 * rmse(error[..., 2], 0.0),
        },
        "bland_altman_mm": {
            axis: bland_altman(rgbd_at_ref[..., k], ref_in_camera[..., k]).as_dict(1000)
            for k, axis in enumerate("xyz")
        },
        "rmse_by_depth_mm": bins,
        "_errors": error,
    }


def wrapped(q: np.ndarray, q_ref: np.ndarray, dofs: tuple[str, ...]) -> np.ndarray:
    """q with each rotation moved by whole turns to within pi of q_ref (translations kept)."""
    rotation = np.array(["Trans" not in d for d in dofs])
    turns = np.round((q - q_ref) / (2 * np.pi)) * 2 * np.pi
    return np.where(rotation, q - turns, q)


def joint_truth_metrics(run: RunData) -> tuple[dict, list[dict]]:
    """Joint angles (deg) and torques (N m) vs the ground truth, per DoF and pooled."""
    first = min(run.kinematics) if run.kinematics else 0
    settle = first + round(SETTLE_S * CAMERA_RATE_HZ)
    numbers = [n for n in sorted(run.kinematics) if n in run.truth_kinematics and n >= settle]
    if not numbers:
        return {}, []
    dofs = run.kinematics[numbers[0]].names
    q = np.array([run.kinematics[n].q for n in numbers])
    q_true = np.array([run.truth_kinematics[n].q for n in numbers])
    q = wrapped(q, q_true, dofs)  # an EKF angle may sit a whole turn away
    tau_numbers = [n for n in numbers if n in run.torques and n in run.truth_torques]
    tau = np.array([run.torques[n].effort for n in tau_numbers])
    tau_true = np.array([run.truth_torques[n].effort for n in tau_numbers])
    rows = [
        {
            "dof": d,
            "angle_rmsd_deg": float(np.degrees(rmse(q[:, k], q_true[:, k]))),
            "torque_rmsd_nm": rmse(tau[:, k], tau_true[:, k]) if tau.size else float("nan"),
        }
        for k, d in enumerate(dofs)
    ]
    return {
        "frames_compared": len(numbers),
        "joint_angle_rmsd_deg": float(np.degrees(rmse(q, q_true))),
        "joint_torque_rmsd_nm": rmse(tau, tau_true) if tau.size else float("nan"),
        "joint_angle_bland_altman_deg": bland_altman(np.degrees(q), np.degrees(q_true)).as_dict(),
    }, rows


@dataclass(frozen=True)
class Series:
    """One pipeline run's outputs, each quantity on its own times (s from the trigger):
    q (rad or m), tau (N m), force (N); names are the columns' DoFs or muscles."""

    name: str
    quantities: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, ...]]]


QUANTITIES = {  # key: (label, unit, scale of the stored values to the unit)
    "q": ("joint angles", "deg", float(np.degrees(1.0))),
    "tau": ("joint torques", "N m", 1.0),
    "force": ("muscle forces", "N", 1.0),
}


def series_from_run(run: RunData, start_ns: int) -> Series:
    """The RGBD run (node graph recording), start-up frames left out."""
    first = min(run.kinematics) if run.kinematics else 0
    settle = first + round(SETTLE_S * CAMERA_RATE_HZ)
    quantities = {}
    for key, samples, field_name in (
        ("q", run.kinematics, "q"),
        ("tau", run.torques, "effort"),
        ("force", run.muscles, "force_n"),
    ):
        numbers = [n for n in sorted(samples) if n >= settle]
        if not numbers:
            continue
        stamps = [run.frame_stamps.get(n, start_ns + round(n * 1e9 / CAMERA_RATE_HZ))
                  for n in numbers]  # fmt: skip
        t = (np.array(stamps, dtype=np.float64) - start_ns) / 1e9
        values = np.array([getattr(samples[n], field_name) for n in numbers])
        quantities[key] = (t, values, tuple(samples[numbers[0]].names))
    return Series("rgbd", quantities)


def series_from_analyze(name: str, folder: Path, start_ns: int) -> Series:
    """A `biomech_pipeline.analyze` output folder (q.csv, tau.csv, muscle_force.csv)."""
    quantities = {}
    for key, csv_name in (("q", "q.csv"), ("tau", "tau.csv"), ("force", "muscle_force.csv")):
        path = folder / csv_name
        if not path.exists():
            continue
        with path.open(encoding="utf-8") as handle:
            rows = list(csv.reader(handle))
        if len(rows) < 3:
            continue
        t = (np.array([int(r[1]) for r in rows[1:]], dtype=np.float64) - start_ns) / 1e9
        values = np.array([[float(v) for v in r[3:]] for r in rows[1:]])
        keep = t >= t[0] + SETTLE_S
        quantities[key] = (t[keep], values[keep], tuple(rows[0][3:]))
    if "q" not in quantities:
        raise ValidationError(f"{folder} has no q.csv: not an analyze output folder")
    return Series(name, quantities)


def compare_series(a: Series, b: Series) -> dict:
    """a vs b for each quantity both have: b interpolated at a's times (overlap only);
    RMSD over every sample and DoF/muscle, rmsd_sd the SD of the per-column RMSDs (the
    paper's SD), Bland-Altman of the pooled differences (bias, sd, limits)."""
    out = {}
    for key, (label, unit, scale) in QUANTITIES.items():
        if key not in a.quantities or key not in b.quantities:
            continue
        t, mine, names = a.quantities[key]
        tb, theirs, names_b = b.quantities[key]
        if names != names_b:
            raise ValidationError(f"{a.name} and {b.name} have different {label}: {names_b}")
        theirs = resample(tb, theirs, t)
        if key == "q":
            mine = wrapped(mine, theirs, names)
        usable = np.isfinite(theirs).all(axis=1) & np.isfinite(mine).all(axis=1)
        if usable.sum() < 2:
            continue
        x, y = mine[usable] * scale, theirs[usable] * scale
        per_column = np.sqrt(np.mean((x - y) ** 2, axis=0))
        out[key] = {
            "quantity": label,
            "unit": unit,
            "rmsd": rmse(x, y),
            "rmsd_sd": float(per_column.std()),
            **bland_altman(x, y).as_dict(),
            "frames": int(usable.sum()),
        }
    return out


def truth_series(run: RunData, start_ns: int) -> Series | None:
    """The synthetic ground truth (q, tau), when the session has one."""
    if not run.truth_kinematics:
        return None
    quantities = {}
    for key, samples, field_name in (
        ("q", run.truth_kinematics, "q"),
        ("tau", run.truth_torques, "effort"),
    ):
        numbers = sorted(samples)
        if numbers:
            t = (np.array([samples[n].stamp_ns for n in numbers], dtype=np.float64)
                 - start_ns) / 1e9  # fmt: skip
            values = np.array([getattr(samples[n], field_name) for n in numbers])
            quantities[key] = (t, values, tuple(samples[numbers[0]].names))
    return Series("ground truth", quantities)


def method_comparison(series: list[Series], truth: Series | None) -> dict:
    """Every pair of runs (paper Table 2: RGBD vs redundant, minimal vs redundant, RGBD vs
    minimal; the second of a pair interpolated at the first's times), and each run
    against the ground truth."""
    pairs = {}
    for i, a in enumerate(series):
        for b in series[i + 1 :]:
            pairs[f"{a.name} vs {b.name}"] = compare_series(a, b)
    versus_truth = {s.name: compare_series(s, truth) for s in series} if truth else {}
    return {"pairs": pairs, "vs_ground_truth": versus_truth}


def scaling_table(scalings: dict[str, Path], session_info: dict) -> dict:
    """Segment scale factors per method (`biomech_pipeline.scale` folders) and the truth."""
    table = {}
    if "subject_scales" in session_info:
        table["ground truth"] = {"scales": session_info["subject_scales"], "measured": {}}
    for name, folder in scalings.items():
        path = folder / "scaling.json"
        if not path.exists():
            raise ValidationError(f"{folder} has no scaling.json (biomech_pipeline.scale output)")
        record = json.loads(path.read_text(encoding="utf-8"))
        table[name] = {"scales": record["scales"], "measured": record["measured"],
                       "markers": len(record["markers"])}  # fmt: skip
    return table


def _figures(
    out: Path, reference: dict | None, series: list[Series], truth: Series | None
) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    if reference is not None:
        error = reference["_errors"].reshape(-1, 3) * 1000
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        for k, axis in enumerate("xyz"):
            values = error[:, k][np.isfinite(error[:, k])]
            stats = reference["bland_altman_mm"][axis]
            axes[k].hist(values, bins=60, color="0.4")
            for x, style in (
                (stats["bias"], "-"),
                (stats["loa_lower"], "--"),
                (stats["loa_upper"], "--"),
            ):
                axes[k].axvline(x, color="C3", linestyle=style)
            axes[k].set_title(f"camera {axis} ({'depth' if axis == 'z' else 'image plane'})")
            axes[k].set_xlabel("RGBD - reference (mm)")
        fig.suptitle("Markers: RGBD vs reference, bias and 95 % limits of agreement")
        fig.tight_layout()
        fig.savefig(out / "markers_agreement.png", dpi=110)
        plt.close(fig)
        written.append("markers_agreement.png")
    written += _cycle_figures(plt, out, series, truth)
    return written


CYCLE_FIGURES = {"q": "joint_angle_cycles.png", "tau": "joint_torque_cycles.png",
                 "force": "muscle_force_cycles.png"}  # fmt: skip


def _cycle_figures(plt: object, out: Path, series: list[Series], truth: Series | None) -> list[str]:
    """Mean ± SD over the crank cycles of each run (paper Figs. 7-9), on the RGBD run's
    time span at the camera rate; cycles start where the elbow angle (the true one when
    there is a ground truth) crosses its mean upwards."""
    rgbd = series[0]
    if "q" not in rgbd.quantities:
        return []
    t_rgbd, _, dofs = rgbd.quantities["q"]
    grid = np.arange(t_rgbd[0], t_rgbd[-1], 1.0 / CAMERA_RATE_HZ)
    timing = truth if truth is not None and "q" in truth.quantities else rgbd
    t, q, _ = timing.quantities["q"]
    elbow = dofs.index("ulna_RotZ") if "ulna_RotZ" in dofs else 0
    starts = cycles(resample(t, q[:, elbow], grid), CAMERA_RATE_HZ)
    if len(starts) < 3:
        return []
    written = []
    curves = series + ([truth] if truth is not None else [])
    for key, filename in CYCLE_FIGURES.items():
        if key not in rgbd.quantities:
            continue
        label, unit, scale = QUANTITIES[key]
        names = rgbd.quantities[key][2]
        columns = min(len(names), 5)
        rows = -(-len(names) // columns)
        fig, axes = plt.subplots(rows, columns, figsize=(3 * columns, 2.6 * rows + 0.6),
                                 sharex=True, squeeze=False)  # fmt: skip
        phase = np.linspace(0, 100, 101)
        for index, s in enumerate(curves):
            if key not in s.quantities:
                continue
            ts, values, _ = s.quantities[key]
            on_grid = resample(ts, values, grid) * scale
            if key == "q" and s is not rgbd:  # same turn as the RGBD run
                mine = resample(t_rgbd, rgbd.quantities["q"][1], grid) * scale
                on_grid = np.degrees(wrapped(np.radians(on_grid), np.radians(mine), names))
            profiles = cycle_profiles(on_grid, starts)
            mean, sd = np.nanmean(profiles, axis=0), np.nanstd(profiles, axis=0)
            style = {"color": "k", "ls": "--"} if s is truth else {"color": f"C{index}"}
            for k, ax in enumerate(axes.flat[: len(names)]):
                if s is not truth:
                    ax.fill_between(phase, mean[:, k] - sd[:, k], mean[:, k] + sd[:, k],
                                    color=style["color"], alpha=0.2)  # fmt: skip
                ax.plot(phase, mean[:, k], label=s.name, **style)
                ax.set_title(names[k], fontsize=9)
        for ax in axes.flat[len(names) :]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=7)
        fig.suptitle(f"{label.capitalize()} ({unit}) over {len(starts) - 1} cycles, mean ± SD")
        fig.tight_layout()
        fig.savefig(out / filename, dpi=100)
        plt.close(fig)
        written.append(filename)
    return written


def validate(
    results: Path,
    session: Path,
    out: Path,
    runs: dict[str, Path] | None = None,
    registration_frames: int = 60,
    offset: str = "trigger",
    scalings: dict[str, Path] | None = None,
) -> dict:
    """Compute everything, write the report; returns metrics.json's content."""
    out.mkdir(parents=True, exist_ok=True)
    run = RunData(results, session / "session")
    if not run.markers:
        raise ValidationError(f"{results} has no /markers messages")
    info = json.loads((session / "session.json").read_text(encoding="utf-8"))
    label_frame = _labels_frame(session)
    frames_in = len([n for n in run.frame_stamps if n > label_frame]) or len(run.frame_stamps)
    truth, marker_rows = marker_truth_metrics(run)
    reference = reference_comparison(run, session, registration_frames, offset)
    joints, joint_rows = joint_truth_metrics(run)
    start_ns = int(info["start_ns"])
    series = [series_from_run(run, start_ns)] + [
        series_from_analyze(name, folder, start_ns) for name, folder in (runs or {}).items()
    ]
    truth_run = truth_series(run, start_ns)
    methods = method_comparison(series, truth_run)
    stage = {name: distribution(values) for name, values in sorted(run.timings.items())}
    pick = {
        "tracking_2d": "tracker.total",
        "correction_3d": "tracker.model_3d",
        "ik": "biomech.ik",
        "id": "biomech.id",
        "so": "biomech.so",
    }
    latency = {k: distribution(v) for k, v in run.latency_ms.items()}
    live = all(0 < s["median"] < 10_000 for s in latency.values() if s["n"])
    metrics = {
        "frames": {
            "in": frames_in,
            "tracked": len(run.markers),
            "processed": len(run.muscles),
            "dropped": frames_in - len(run.markers),
        },
        "markers_vs_ground_truth": truth,
        "markers_vs_reference": {k: v for k, v in reference.items() if not k.startswith("_")},
        "joints_vs_ground_truth": joints,
        "method_comparison": methods,
        "scaling_factors": scaling_table(scalings or {}, info),
        "ik_of_runs": ik_of_runs(runs or {}),
        "timing_ms": {k: stage.get(v, distribution([])) for k, v in pick.items()},
        "stage_timing_ms": stage,
        "latency_ms": latency if live else None,
        "paper": PAPER,
    }
    atomic.write_text(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
    _write_csv(out / "markers.csv", marker_rows)
    _write_csv(out / "joints.csv", joint_rows)
    _write_csv(out / "timing.csv", [{"stage": k, **v} for k, v in stage.items()])
    _write_csv(out / "scaling_factors.csv", [
        {"method": name, **entry["scales"]} for name, entry in metrics["scaling_factors"].items()
    ])  # fmt: skip
    _write_csv(out / "method_comparison.csv", [
        {"comparison": pair, **values} for pair, by_quantity in methods["pairs"].items()
        for values in by_quantity.values()
    ])  # fmt: skip
    figures = _figures(out, reference, series, truth_run)
    atomic.write_text(out / "report.md", _report(metrics, figures))
    return metrics


def _labels_frame(session: Path) -> int:
    import yaml

    path = session / "labels.yaml"
    if not path.exists():
        return -1
    return int((yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("frame_number", -1))


def _write_csv(path: Path, rows: list[dict]) -> None:
    with atomic.open_text(path, newline="") as handle:
        if rows:
            writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)


def _fmt(value: object, unit: str = "") -> str:
    if isinstance(value, float):
        return "n/a" if not np.isfinite(value) else f"{value:.2f}{unit}"
    return f"{value}{unit}"


def _report(m: dict, figures: list[str]) -> str:
    lines = [
        "# Validation report",
        "",
        "RGBD run (node graph) against the session's reference and ground truth.",
        "",
    ]
    f = m["frames"]
    lines += [
        f"Frames after labelling: {f['in']}; tracked {f['tracked']}; biomechanics"
        f" {f['processed']}; not tracked {f['dropped']}.",
        "",
    ]
    lines += ["| quantity | this run | paper (real data vs Vicon) |", "|---|---|---|"]
    truth, ref, joints = (
        m["markers_vs_ground_truth"],
        m["markers_vs_reference"],
        m["joints_vs_ground_truth"],
    )
    if truth:
        r = truth["marker_rmse_3d_mm"]
        lines.append(
            f"| marker 3D RMSE vs ground truth, every detected position (all / image plane"
            f" / depth) | {_fmt(r['all'])} / {_fmt(r['image_plane'])} / {_fmt(r['depth'])} mm"
            f" | 3.32 mm |"
        )
        lines.append(f"| the same without the swapped positions | {_fmt(r['without_swaps'])}"
                     " mm | — |")  # fmt: skip
        lines.append(f"| label swaps | {truth['label_swaps']} | — |")
        rec = truth["recovery_frames"]
        lines.append(f"| frames to re-find a marker back in view (median / p95 / max;"
                     f" episodes, unrecovered) | {_fmt(rec['median'])} / {_fmt(rec['p95'])} /"
                     f" {rec['max']} ({rec['episodes']}, {rec['unrecovered']}) | — |")  # fmt: skip
    r = ref["rmse_mm"]
    lines.append(
        f"| marker RMSE vs reference C3D (all / image plane / depth) | {_fmt(r['all'])}"
        f" / {_fmt(r['image_plane'])} / {_fmt(r['depth'])} mm | 3.32 mm |"
    )
    if joints:
        lines.append(
            f"| joint angle RMSD vs ground truth | {_fmt(joints['joint_angle_rmsd_deg'])}"
            f" deg | 2.34 deg (vs Vicon) |"
        )
        lines.append(
            f"| joint torque RMSD vs ground truth |"
            f" {_fmt(joints['joint_torque_rmsd_nm'])} N m | 0.88 N m |"
        )
    rgbd_pairs = {k: v for k, v in m["method_comparison"]["pairs"].items()
                  if k.startswith("rgbd vs ")}  # fmt: skip
    for pair, by_quantity in rgbd_pairs.items():
        for key, paper in (("q", "2.34 deg"), ("tau", "0.88 N m"), ("force", "3.55 N")):
            if key in by_quantity:
                c = by_quantity[key]
                lines.append(f"| {c['quantity']} RMSD, {pair} run | {_fmt(c['rmsd'])}"
                             f" {c['unit']} | {paper} (RGBD vs minimal) |")  # fmt: skip
    if m["latency_ms"]:
        lat = m["latency_ms"]["muscle_forces"]
        lines.append(
            f"| camera -> muscle forces latency (median / p95) | {_fmt(lat['median'])}"
            f" / {_fmt(lat['p95'])} ms | 73.07 ms |"
        )
    lines += [
        "",
        "## Markers vs the reference (camera frame)",
        "",
        f"Registration on {ref['registration_frames']} synchronized frames, residual"
        f" {_fmt(ref['registration_residual_mm'])} mm; time offset"
        f" {ref['time_offset_s'] * 1000:.1f} ms.",
        "",
        "| axis | bias mm | SD mm | limits of agreement mm |",
        "|---|---|---|---|",
    ]
    for axis, s in ref["bland_altman_mm"].items():
        lines.append(
            f"| {axis} | {_fmt(s['bias'])} | {_fmt(s['sd'])} |"
            f" {_fmt(s['loa_lower'])} .. {_fmt(s['loa_upper'])} |"
        )
    if ref["rmse_by_depth_mm"]:
        lines += [
            "",
            "RMSE by distance: "
            + ", ".join(f"{k}: {_fmt(v)} mm" for k, v in ref["rmse_by_depth_mm"].items()),
        ]
    lines += ["", "## Timing per frame (ms)", "", "| stage | median | p95 |", "|---|---|---|"]
    for name, s in m["stage_timing_ms"].items():
        lines.append(f"| {name} | {_fmt(s['median'])} | {_fmt(s['p95'])} |")
    if m["latency_ms"]:
        lines += [
            "",
            "End-to-end latency from the camera stamp (ms): "
            + ", ".join(
                f"{k} {_fmt(v['median'])} median, {_fmt(v['p95'])} p95"
                for k, v in m["latency_ms"].items()
            ),
        ]
    lines += _scaling_lines(m["scaling_factors"]) + _ik_lines(m["ik_of_runs"])
    lines += _comparison_lines(m["method_comparison"])
    for figure in figures:
        lines += ["", f"![{figure}]({figure})"]
    lines.append("")
    return "\n".join(lines)


def ik_of_runs(runs: dict[str, Path]) -> dict[str, dict]:
    """The IK summary (`ik` of timing.json) of each `analyze` run folder that has one."""
    out = {}
    for name, folder in runs.items():
        path = Path(folder) / "timing.json"
        if path.exists():
            ik = json.loads(path.read_text(encoding="utf-8")).get("ik")
            if ik:
                out[name] = ik
    return out


def _ik_lines(table: dict[str, dict]) -> list[str]:
    """What the IK did in each offline run (the node graph's IK: the biomech node's log)."""
    if not table:
        return []
    lines = ["", "## IK of the offline runs", "",
             "| run | marker residual median / p95 mm | restarts | refits | outliers left out |"
             " held DoF-frames | DoF-frames put on a range's bound |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for name, ik in table.items():
        lines.append(f"| {name} | {_fmt(ik['residual_median_mm'])} / {_fmt(ik['residual_p95_mm'])}"
                     f" | {ik['restarts']} | {ik['refits']} | {ik['outliers']} |"
                     f" {ik['held_frames']} |"
                     f" {ik.get('at_bound_frames', 'n/a')} |")  # fmt: skip
    return lines


def _scaling_lines(table: dict) -> list[str]:
    """Paper Table 1: scale factor per segment and method (* = taken from the parent)."""
    if not table:
        return []
    methods = list(table)
    lines = [
        "",
        "## Scaling factors (paper Table 1)",
        "",
        "| segment | " + " | ".join(methods) + " |",
        "|---" * (len(methods) + 1) + "|",
    ]
    for segment in next(iter(table.values()))["scales"]:
        cells = []
        for name in methods:
            entry = table[name]
            flag = "" if entry["measured"].get(segment, True) else " *"
            cells.append(f"{entry['scales'][segment]:.3f}{flag}")
        lines.append(f"| {segment} | " + " | ".join(cells) + " |")
    lines += ["", "\\* not measured by that marker set: the parent segment's factor."]
    return lines


def _comparison_lines(methods: dict) -> list[str]:
    """Paper Table 2: RMSD, SD over DoFs / muscles, limits of agreement and bias."""
    if not methods["pairs"] and not methods["vs_ground_truth"]:
        return []
    lines = ["", "## Runs compared (paper Table 2)", "",
             "| quantity | comparison | RMSD | SD of DoF RMSDs | LOA lower | LOA upper | bias |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    rows = [(pair, c) for pair, by in methods["pairs"].items() for c in by.values()]
    rows += [(f"{name} vs ground truth", c) for name, by in methods["vs_ground_truth"].items()
             for c in by.values()]  # fmt: skip
    for pair, c in sorted(rows, key=lambda r: r[1]["quantity"]):
        lines.append(f"| {c['quantity']} ({c['unit']}) | {pair} | {_fmt(c['rmsd'])} |"
                     f" {_fmt(c['rmsd_sd'])} | {_fmt(c['loa_lower'])} | {_fmt(c['loa_upper'])} |"
                     f" {_fmt(c['bias'])} |")  # fmt: skip
    return lines


def summary(m: dict) -> str:
    """The demo's table: this run next to the paper's figures."""
    truth, ref, joints = (
        m["markers_vs_ground_truth"],
        m["markers_vs_reference"],
        m["joints_vs_ground_truth"],
    )
    t = m["timing_ms"]
    rows = [
        ("frames tracked / after labelling", f"{m['frames']['tracked']} / {m['frames']['in']}", "")
    ]
    if truth:
        rows.append(
            (
                "marker 3D RMSE vs ground truth",
                _fmt(truth["marker_rmse_3d_mm"]["all"], " mm"),
                "3.32 mm (vs Vicon)",
            )
        )
        rows.append(
            (
                "  without the swapped positions",
                _fmt(truth["marker_rmse_3d_mm"]["without_swaps"], " mm"),
                "",
            )
        )
        rows.append(
            (
                "  image plane / depth",
                f"{_fmt(truth['marker_rmse_3d_mm']['image_plane'])}"
                f" / {_fmt(truth['marker_rmse_3d_mm']['depth'])} mm",
                "",
            )
        )
        rows.append(("label swaps", str(truth["label_swaps"]), ""))
        rec = truth["recovery_frames"]
        rows.append(("frames to re-find a marker (median / max)",
                     f"{_fmt(rec['median'])} / {rec['max']}", ""))  # fmt: skip
    rows.append(("marker RMSE vs reference C3D", _fmt(ref["rmse_mm"]["all"], " mm"), "3.32 mm"))
    if joints:
        rows.append(
            (
                "joint angle RMSD vs ground truth",
                _fmt(joints["joint_angle_rmsd_deg"], " deg"),
                "2.34 deg (vs Vicon)",
            )
        )
        rows.append(
            (
                "joint torque RMSD vs ground truth",
                _fmt(joints["joint_torque_rmsd_nm"], " N m"),
                "0.88 N m",
            )
        )
    methods = m["method_comparison"]
    for name, by_quantity in methods["vs_ground_truth"].items():
        if name != "rgbd" and "q" in by_quantity:
            rows.append((f"joint angles: {name} reference run vs truth",
                         _fmt(by_quantity["q"]["rmsd"], " deg"), ""))  # fmt: skip
    papers = {"rgbd vs minimal": ("2.34 deg", "0.88 N m", "3.55 N"),
              "rgbd vs redundant": ("4.50 deg", "2.26 N m", ""),
              "minimal vs redundant": ("4.46 deg", "2.25 N m", "")}  # fmt: skip
    for pair, by_quantity in methods["pairs"].items():
        for key, paper in zip(("q", "tau", "force"), papers.get(pair, ("", "", "")), strict=True):
            if key in by_quantity:
                c = by_quantity[key]
                rows.append((f"{c['quantity']}: {pair}", _fmt(c["rmsd"], f" {c['unit']}"), paper))
    rows.append(
        (
            "2D tracking per frame (median)",
            _fmt(t["tracking_2d"]["median"], " ms"),
            "10.35 ms (2D + 3D)",
        )
    )
    ik_id_so = sum(t[k]["median"] for k in ("ik", "id", "so"))
    rows.append(("IK + ID + SO per frame (median)", _fmt(ik_id_so, " ms"), "4.72 ms"))
    if m["latency_ms"]:
        lat = m["latency_ms"]["muscle_forces"]
        rows.append(
            (
                "camera -> muscle forces (median / p95)",
                f"{_fmt(lat['median'])} / {_fmt(lat['p95'])} ms",
                "73.07 ms",
            )
        )
    width = max(len(r[0]) for r in rows)
    lines = ["", "RGBD upper-limb mocap - demo summary (node graph vs reference and truth)", ""]
    lines += [f"  {'':{width}s}  {'this run':>22s}  paper"]
    lines += [f"  {a:{width}s}  {b:>22s}  {c}" for a, b, c in rows]
    return "\n".join(lines) + "\n"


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
    print(f"validate: {metrics['frames']['tracked']} frames compared; report in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
