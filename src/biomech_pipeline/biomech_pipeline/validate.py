"""Validate a recorded RGBD run against the session's reference (C3D) and ground truth.

    python -m biomech_pipeline.validate RESULTS_BAG --session DIR --out DIR
        [--reference-results DIR] [--registration-frames 60] [--time-offset auto|trigger]

RESULTS_BAG: what the node graph published (`/markers`, `/biomech/kinematics`,
`/biomech/joint_torques`, `/biomech/muscle_forces`, `/tracker/timing`,
`/biomech/timing`, recorded by `rgbd_camera recorder`). DIR (--session):
`session/` (the input bag: `/camera/rgbd` frame numbers and stamps, and,
for synthetic sessions, `/ground_truth/*`), `reference.c3d` (optoelectronic
markers, lab frame) and `session.json` (`start_ns`: the reference trigger).
--reference-results: `biomech_pipeline.analyze` of the reference C3D, to
compare joint angles and torques between the two marker sources (paper
Table 2).

Steps (paper §2.3, §2.6): the RGBD markers are interpolated over frame
gaps of up to 3 frames at the camera rate from their frame numbers and
resampled to the reference rate; time alignment by the shared trigger (`start_ns`) or, with
`--time-offset auto`, by cross-correlation of a marker coordinate;
registration = the rigid transform camera -> lab fitted on the first
synchronized frames (`--registration-frames`), its inverse brings the
reference into the camera frame, where errors split into image plane (x, y)
and depth (z); Bland-Altman per axis and RMSE by depth bin; joint angles,
torques and muscle forces against the ground truth and the reference run;
cycle mean ± SD plots; per-stage timing and end-to-end latency (receive time
minus the camera stamp: meaningful when the run was stamped live, e.g.
`bringup --restamp`). Writes `report.md` with PNG figures, `metrics.json`
(ARCHITECTURE.md §6 keys) and CSV tables.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from biomech_pipeline.validation import (
    ValidationError,
    apply,
    apply_inverse,
    bland_altman,
    cycle_profiles,
    cycles,
    fill_frame_gaps,
    resample,
    rigid_registration,
    rmse,
    time_offset,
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


def _read(bag: Path, topics: set[str]) -> dict[str, list[tuple[int, object]]]:
    """{topic: [(bag time ns, message)]} (messages deserialized with the project's typestore)."""
    from rosbags.highlevel import AnyReader

    from rgbd_camera.typestore import rgbd_typestore

    out: dict[str, list[tuple[int, object]]] = {t: [] for t in topics}
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic in topics]
        if connections:
            for connection, time_ns, raw in reader.messages(connections=connections):
                out[connection.topic].append((time_ns, reader.deserialize(raw, connection.msgtype)))
    return out


def _stats(values: list[float] | np.ndarray) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not v.size:
        return {"median": float("nan"), "p95": float("nan"), "n": 0}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)), "n": int(v.size)}


def read_c3d_markers(path: Path) -> tuple[list[str], np.ndarray, float]:
    """Labels, points (n_frames, n_markers, 3) in metres (gaps NaN) and rate (Hz) of a C3D."""
    import ezc3d

    c3d = ezc3d.c3d(str(path))
    labels = [str(x) for x in c3d["parameters"]["POINT"]["LABELS"]["value"]]
    rate = float(c3d["parameters"]["POINT"]["RATE"]["value"][0])
    units = c3d["parameters"]["POINT"]["UNITS"]["value"]
    scale = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}.get((units[0] if len(units) else "mm").strip(), 1e-3)
    points = np.transpose(c3d["data"]["points"][:3], (2, 1, 0)) * scale
    points[np.all(points == 0.0, axis=2)] = np.nan
    return labels, points, rate


class RunData:
    """The RGBD run: markers, kinematics, torques, muscles and timings by camera frame number."""

    def __init__(self, results: Path, session_bag: Path) -> None:
        from rgbd_camera import conversions as conv

        topics = {
            "/markers",
            "/biomech/kinematics",
            "/biomech/joint_torques",
            "/biomech/muscle_forces",
            "/tracker/timing",
            "/biomech/timing",
        }
        data = _read(results, topics)
        self.markers = {
            m.frame_number: (t, m)
            for t, m in ((t, conv.markers_from_msg(msg)) for t, msg in data["/markers"])
        }
        self.kinematics = {
            k.frame_number: k
            for k in (conv.kinematics_from_msg(m) for _, m in data["/biomech/kinematics"])
        }
        self.torques = {
            k.frame_number: k
            for k in (conv.torques_from_msg(m) for _, m in data["/biomech/joint_torques"])
        }
        self.muscles = {}
        self.latency_ms: dict[str, list[float]] = {"markers": [], "muscle_forces": []}
        for time_ns, msg in data["/biomech/muscle_forces"]:
            sample = conv.muscles_from_msg(msg)
            self.muscles[sample.frame_number] = sample
            self.latency_ms["muscle_forces"].append((time_ns - sample.stamp_ns) / 1e6)
        for time_ns, markers in self.markers.values():
            self.latency_ms["markers"].append((time_ns - markers.stamp_ns) / 1e6)
        self.timings: dict[str, list[float]] = {}
        for topic, prefix in (("/tracker/timing", "tracker"), ("/biomech/timing", "biomech")):
            for _, msg in data[topic]:
                timing = conv.timing_from_msg(msg)
                for stage, ms in zip(timing.stages, timing.duration_ms, strict=True):
                    self.timings.setdefault(f"{prefix}.{stage}", []).append(float(ms))
        inputs = _read(
            session_bag,
            {
                "/camera/rgbd",
                "/ground_truth/markers",
                "/ground_truth/kinematics",
                "/ground_truth/joint_torques",
            },
        )
        # frame number -> the session's own stamp (a live-stamped run changes the stamps)
        self.frame_stamps = {
            int(m.frame_number): conv.stamp_from_msg(m) for _, m in inputs["/camera/rgbd"]
        }
        self.truth_markers = {
            k.frame_number: k
            for k in (conv.markers_from_msg(m) for _, m in inputs["/ground_truth/markers"])
        }
        self.truth_kinematics = {
            k.frame_number: k
            for k in (conv.kinematics_from_msg(m) for _, m in inputs["/ground_truth/kinematics"])
        }
        self.truth_torques = {
            k.frame_number: k
            for k in (conv.torques_from_msg(m) for _, m in inputs["/ground_truth/joint_torques"])
        }


def marker_truth_metrics(run: RunData) -> tuple[dict, list[dict]]:
    """Tracked markers vs the ground truth (synthetic sessions), visible markers only."""
    errors, per_marker, swaps, pixel_errors = [], {}, 0, []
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
            distances = np.linalg.norm(truth.pixels[order] - markers.pixels[i], axis=1)
            if np.argmin(distances) != i:
                swaps += 1
                continue
            entry["found"] += 1
            pixel_errors.append(distances[i])
            error = markers.positions_m[i] - truth.positions_m[order[i]]
            if np.isfinite(error).all():
                entry["errors"].append(error)
                errors.append(error)
    if not errors:
        return {}, []
    e = np.array(errors)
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
        },
        "pixel_error_px": _stats(pixel_errors),
        "bland_altman_mm": {
            axis: bland_altman(e[:, k], np.zeros(len(e))).as_dict(1000)
            for k, axis in enumerate("xyz")
        },
        "label_swaps": swaps,
        "availability": {r["marker"]: r["availability"] for r in rows},
    }
    return metrics, rows


def reference_comparison(run: RunData, session: Path, frames: int, offset: str) -> dict:
    """RGBD markers vs the reference C3D: registration, resampling, errors in the camera frame."""
    labels, reference, rate = read_c3d_markers(session / "reference.c3d")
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
        inside = (depth >= low) & (depth < low + 0.2)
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


def _analyze_table(path: Path, start_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Times (s from start_ns) and values of an analyze CSV (frame, stamp_ns, time_s, ...)."""
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    times = (np.array([int(r[1]) for r in rows[1:]], dtype=np.float64) - start_ns) / 1e9
    return times, np.array([[float(v) for v in r[3:]] for r in rows[1:]])


def reference_run_metrics(run: RunData, folder: Path, start_ns: int) -> dict:
    """RGBD joint angles, torques and muscle forces vs the pipeline run on the reference
    markers (`biomech_pipeline.analyze` output), resampled to the RGBD frames."""
    ref_t, ref_q = _analyze_table(folder / "q.csv", start_ns)
    numbers = sorted(run.kinematics)
    settle = numbers[0] + round(SETTLE_S * CAMERA_RATE_HZ)
    numbers = [n for n in numbers if n >= settle and n in run.frame_stamps]
    t = (np.array([run.frame_stamps[n] for n in numbers], dtype=np.float64) - start_ns) / 1e9
    q = np.array([run.kinematics[n].q for n in numbers])
    at = resample(ref_t, ref_q, t)
    dofs = run.kinematics[numbers[0]].names
    q = wrapped(q, at, dofs)
    reference_vs_truth = float("nan")
    if all(n in run.truth_kinematics for n in numbers):  # the reference run against the truth
        q_true = np.array([run.truth_kinematics[n].q for n in numbers])
        reference_vs_truth = float(np.degrees(rmse(wrapped(at, q_true, dofs), q_true)))
    extra = {}
    for name, csv_name, samples, field in (
        ("joint_torque_rmsd_nm", "tau.csv", run.torques, "effort"),
        ("muscle_force_rmsd_n", "muscle_force.csv", run.muscles, "force_n"),
    ):
        path = folder / csv_name
        common = [n for n in numbers if n in samples]
        if not path.exists() or not common:
            continue
        table_t, table = _analyze_table(path, start_ns)
        stamps = np.array([run.frame_stamps[n] for n in common], dtype=np.float64)
        mine = np.array([getattr(samples[n], field) for n in common])
        theirs = resample(table_t, table, (stamps - start_ns) / 1e9)
        extra[name] = rmse(mine, theirs)
        extra[name.replace("rmsd", "bland_altman")] = bland_altman(mine, theirs).as_dict()
    return {
        **extra,
        "reference_run_vs_ground_truth_deg": reference_vs_truth,
        "joint_angle_rmsd_deg": float(np.degrees(rmse(q, at))),
        "joint_angle_bland_altman_deg": bland_altman(np.degrees(q), np.degrees(at)).as_dict(),
        "frames_compared": len(numbers),
        "_q": q,
        "_ref": at,
    }


def _figures(out: Path, reference: dict | None, run: RunData, ref_run: dict | None) -> list[str]:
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
    if run.kinematics:
        measured = sorted(run.kinematics)
        dofs = run.kinematics[measured[0]].names
        numbers, q = fill_frame_gaps(
            np.array(measured), np.degrees([run.kinematics[n].q for n in measured])
        )  # one sample per camera frame
        elbow = dofs.index("ulna_RotZ") if "ulna_RotZ" in dofs else 0
        qt = None
        if all(n in run.truth_kinematics for n in numbers):
            qt = np.degrees(np.array([run.truth_kinematics[n].q for n in numbers]))
            q = np.degrees(wrapped(np.radians(q), np.radians(qt), dofs))
        # cycles from the true elbow angle when there is one (the measured one otherwise)
        starts = cycles((q if qt is None else qt)[:, elbow], CAMERA_RATE_HZ)
        if len(starts) >= 3:
            profiles = cycle_profiles(q, starts)
            truth = None if qt is None else cycle_profiles(qt, starts)
            fig, axes = plt.subplots(2, 5, figsize=(15, 5.5), sharex=True)
            phase = np.linspace(0, 100, profiles.shape[1])
            for k, ax in enumerate(axes.flat[: len(dofs)]):
                mean, sd = profiles[:, :, k].mean(axis=0), profiles[:, :, k].std(axis=0)
                ax.fill_between(phase, mean - sd, mean + sd, color="C0", alpha=0.3)
                ax.plot(phase, mean, color="C0", label="RGBD")
                if truth is not None:
                    ax.plot(
                        phase, truth[:, :, k].mean(axis=0), color="k", ls="--", label="ground truth"
                    )
                ax.set_title(dofs[k], fontsize=9)
            axes.flat[0].legend(fontsize=8)
            fig.suptitle(f"Joint angles (deg) over {len(starts) - 1} cycles, mean ± SD")
            fig.tight_layout()
            fig.savefig(out / "joint_angle_cycles.png", dpi=110)
            plt.close(fig)
            written.append("joint_angle_cycles.png")
    return written


def validate(
    results: Path,
    session: Path,
    out: Path,
    reference_results: Path | None = None,
    registration_frames: int = 60,
    offset: str = "trigger",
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
    ref_run = (
        reference_run_metrics(run, reference_results, int(info["start_ns"]))
        if reference_results
        else None
    )
    stage = {name: _stats(values) for name, values in sorted(run.timings.items())}
    pick = {
        "tracking_2d": "tracker.total",
        "correction_3d": "tracker.model_3d",
        "ik": "biomech.ik",
        "id": "biomech.id",
        "so": "biomech.so",
    }
    latency = {k: _stats(v) for k, v in run.latency_ms.items()}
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
        "joints_vs_reference_run": {
            k: v for k, v in (ref_run or {}).items() if not k.startswith("_")
        },
        "timing_ms": {k: stage.get(v, _stats([])) for k, v in pick.items()},
        "stage_timing_ms": stage,
        "latency_ms": latency if live else None,
        "paper": PAPER,
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    _write_csv(out / "markers.csv", marker_rows)
    _write_csv(out / "joints.csv", joint_rows)
    _write_csv(out / "timing.csv", [{"stage": k, **v} for k, v in stage.items()])
    figures = _figures(out, reference, run, ref_run)
    (out / "report.md").write_text(_report(metrics, figures), encoding="utf-8")
    return metrics


def _labels_frame(session: Path) -> int:
    import yaml

    path = session / "labels.yaml"
    if not path.exists():
        return -1
    return int((yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("frame_number", -1))


def _write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="", encoding="utf-8") as handle:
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
            f"| marker 3D RMSE vs ground truth (all / image plane / depth) | "
            f"{_fmt(r['all'])} / {_fmt(r['image_plane'])} / {_fmt(r['depth'])} mm |"
            f" 3.32 mm |"
        )
        lines.append(f"| label swaps | {truth['label_swaps']} | — |")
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
    if m["joints_vs_reference_run"]:
        lines.append(
            f"| joint angle RMSD vs the reference-marker run |"
            f" {_fmt(m['joints_vs_reference_run']['joint_angle_rmsd_deg'])} deg |"
            f" 2.34 deg |"
        )
        ref_run = m["joints_vs_reference_run"]
        for key, label, unit, paper in (
            ("joint_torque_rmsd_nm", "joint torque RMSD", "N m", "0.88 N m"),
            ("muscle_force_rmsd_n", "muscle force RMSD", "N", "—"),
        ):
            if key in ref_run:
                lines.append(f"| {label} vs the reference-marker run | {_fmt(ref_run[key])}"
                             f" {unit} | {paper} |")  # fmt: skip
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
    for figure in figures:
        lines += ["", f"![{figure}]({figure})"]
    lines += [
        "",
        "Left out of this report: the scaling-factor table (paper Table 1) and the",
        "minimal-vs-redundant reference marker-set comparison.",
        "",
    ]
    return "\n".join(lines)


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
                "  image plane / depth",
                f"{_fmt(truth['marker_rmse_3d_mm']['image_plane'])}"
                f" / {_fmt(truth['marker_rmse_3d_mm']['depth'])} mm",
                "",
            )
        )
        rows.append(("label swaps", str(truth["label_swaps"]), ""))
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
    ref_run = m["joints_vs_reference_run"]
    if ref_run:
        rows.append(
            (
                "same pipeline on the reference C3D markers",
                _fmt(ref_run["reference_run_vs_ground_truth_deg"], " deg"),
                "(vs truth)",
            )
        )
        rows.append(
            (
                "joint angles: RGBD run vs reference run",
                _fmt(ref_run["joint_angle_rmsd_deg"], " deg"),
                "2.34 deg",
            )
        )
        if "joint_torque_rmsd_nm" in ref_run:
            torques = _fmt(ref_run["joint_torque_rmsd_nm"], " N m")
            rows.append(("joint torques: RGBD run vs reference run", torques, "0.88 N m"))
        if "muscle_force_rmsd_n" in ref_run:
            forces = _fmt(ref_run["muscle_force_rmsd_n"], " N")
            rows.append(("muscle forces: RGBD run vs reference run", forces, ""))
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


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(prog="validate", description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="rosbag2 of the RGBD run's outputs")
    parser.add_argument("--session", type=Path, required=True, help="session folder")
    parser.add_argument("--out", type=Path, required=True, help="report folder")
    parser.add_argument("--reference-results", type=Path, help="analyze output of the C3D")
    parser.add_argument("--registration-frames", type=int, default=60)
    parser.add_argument("--time-offset", choices=("trigger", "auto"), default="trigger")
    parser.add_argument("--summary", action="store_true", help="print the summary table")
    args = parser.parse_args(argv)
    try:
        metrics = validate(
            args.results,
            args.session,
            args.out,
            args.reference_results,
            args.registration_frames,
            args.time_offset,
        )
    except (ValidationError, OSError, KeyError) as err:
        print(f"validate: {err}", file=sys.stderr)
        return 2
    if args.summary:
        print(summary(metrics))
    print(f"validate: {metrics['frames']['tracked']} frames compared; report in {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
