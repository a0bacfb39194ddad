"""Print the demo's summary table: analysis results against the session's ground truth.

Reads out/demo/session (ground truth in the bag) and out/demo/results/*
(q.csv, tau.csv, timing.json) and writes out/demo/report/metrics.json.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader

from rgbd_camera import conversions as conv
from rgbd_camera.typestore import rgbd_typestore

UPPER = ("xiph", "ster", "clavsc", "M1", "M2", "M3", "clavac", "delt")
MISSING_STAGES = (
    ("3D articulated-model correction and automatic labelling of the tracker", "issue 5"),
    ("live node graph: player -> tracker -> biomech, emg; recording", "issue 6"),
    ("validation report vs the reference: Bland-Altman, latency tables", "issue 7"),
)


def ground_truth(bag: Path) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """stamp_ns -> (q, tau) of the session's ground truth."""
    truth: dict[int, list] = {}
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        wanted = ("/ground_truth/kinematics", "/ground_truth/joint_torques")
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == wanted[0]:
                sample = conv.kinematics_from_msg(msg)
                truth.setdefault(sample.stamp_ns, [None, None])[0] = sample.q
            else:
                sample = conv.torques_from_msg(msg)
                truth.setdefault(sample.stamp_ns, [None, None])[1] = sample.effort
    return {k: (v[0], v[1]) for k, v in truth.items() if v[0] is not None and v[1] is not None}


def read_table(path: Path) -> list[tuple[int, np.ndarray]]:
    """(stamp_ns, values) per row of an analyze CSV (stamps kept exact as integers)."""
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))[1:]
    return [(int(row[1]), np.array(row[3:], dtype=float)) for row in rows]


def compare(result: Path, truth: dict, start_ns: int, skip_s: float = 0.5) -> dict:
    """RMSD of joint angles (deg) and torques (N m) against the ground truth."""
    angle_errors, torque_errors = [], []
    for (stamp, q), (_, tau) in zip(
        read_table(result / "q.csv"), read_table(result / "tau.csv"), strict=True
    ):
        if stamp - start_ns < skip_s * 1e9 or stamp not in truth:
            continue
        true_q, true_tau = truth[stamp]
        angle_errors.append(np.degrees(q - true_q))
        torque_errors.append(tau - true_tau)
    timing = json.loads((result / "timing.json").read_text(encoding="utf-8"))
    return {
        "frames_compared": len(angle_errors),
        "joint_angle_rmsd_deg": float(np.sqrt(np.mean(np.square(angle_errors)))),
        "joint_torque_rmsd_nm": float(np.sqrt(np.mean(np.square(torque_errors)))),
        "frames_in": timing["frames_in"],
        "frames_processed": timing["frames_processed"],
        "stage_timing_ms": timing["stages"],
    }


def read_markers(bag: Path, topic: str) -> dict:
    """frame_number -> LabelledMarkers of a topic."""
    out = {}
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        for connection, _, raw in reader.messages(connections=connections):
            markers = conv.markers_from_msg(reader.deserialize(raw, connection.msgtype))
            out[markers.frame_number] = markers
    return out


def marker_metrics(tracked: dict, truth: dict) -> dict:
    """3D RMSE (mm; all, image plane, depth), availability and swaps vs the ground truth."""
    errors = {"all": [], "upper": []}
    seen = {}
    swaps = 0
    for number, markers in tracked.items():
        gt = truth[number]
        order = [gt.names.index(n) for n in markers.names]
        for i, name in enumerate(markers.names):
            if gt.status[order[i]] != 1:
                continue
            found = markers.status[i] == 1 and not np.isnan(markers.positions_m[i]).any()
            seen.setdefault(name, []).append(found)
            if markers.status[i] != 1:
                continue
            d = np.linalg.norm(gt.pixels[order] - markers.pixels[i], axis=1)
            swaps += int(np.argmin(d) != i)
            if found:
                error = markers.positions_m[i] - gt.positions_m[order[i]]
                errors["all"].append(error)
                if name in UPPER:
                    errors["upper"].append(error)

    def rmse(values: list, axes: slice) -> float:
        array = np.array(values)[:, axes]
        return float(1000 * np.sqrt(np.mean(np.sum(array**2, axis=1))))

    return {
        "marker_rmse_3d_mm": {k: rmse(v, slice(0, 3)) for k, v in errors.items()},
        "marker_rmse_image_plane_mm": {k: rmse(v, slice(0, 2)) for k, v in errors.items()},
        "marker_rmse_depth_mm": {k: rmse(v, slice(2, 3)) for k, v in errors.items()},
        "availability": {name: float(np.mean(v)) for name, v in seen.items()},
        "label_swaps": swaps,
    }


def main() -> int:
    """Print the table and write metrics.json."""
    out = Path(sys.argv[1])
    info = json.loads((out / "session" / "session.json").read_text(encoding="utf-8"))
    truth = ground_truth(out / "session" / "session")
    metrics = {
        name: compare(out / "results" / name, truth, info["start_ns"])
        for name in ("reference", "camera_truth", "rgbd")
    }
    metrics["markers"] = marker_metrics(
        read_markers(out / "results" / "tracked", "/markers"),
        read_markers(out / "session" / "session", "/ground_truth/markers"),
    )
    report = out / "report"
    report.mkdir(parents=True, exist_ok=True)
    (report / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    print()
    print("RGBD upper-limb mocap - demo summary (synthetic session vs its ground truth)")
    print(
        f"  session: {info['frames']} camera frames, {len(info['dropped_frames'])} dropped,"
        f" {info['cadence_rpm']:g} RPM, {info['power_w']:g} W, preset {info['preset']}"
    )
    print()
    print(
        f"  {'input':34s} {'frames':>7s} {'angles RMSD':>12s} {'torques RMSD':>13s}"
        f" {'IK+ID+SO ms':>12s}"
    )
    labels = {
        "reference": "reference C3D markers (120 Hz)",
        "camera_truth": "true camera markers (bag, 60 Hz)",
        "rgbd": "tracked RGBD markers (60 Hz)",
    }
    for name in labels:
        m = metrics[name]
        stages = m["stage_timing_ms"]
        total = sum(stages[s]["median_ms"] for s in ("ik", "id", "so"))
        angles, torques = m["joint_angle_rmsd_deg"], m["joint_torque_rmsd_nm"]
        print(
            f"  {labels[name]:34s} {m['frames_processed']:7d} {angles:10.2f} deg"
            f" {torques:9.2f} N m {total:10.3f}"
        )
    print("  for scale, the paper on real data (RGBD vs minimal Vicon, not vs a ground truth):")
    print("                                             2.34 deg      0.88 N m      4.72")
    markers = metrics["markers"]
    print()
    print("  tracked markers vs ground truth (visible markers):")
    print(
        f"    3D RMSE: thorax/shoulder/deltoid {markers['marker_rmse_3d_mm']['upper']:.2f} mm,"
        f" all {markers['marker_rmse_3d_mm']['all']:.2f} mm (paper vs Vicon: 3.32 mm);"
        f" label swaps {markers['label_swaps']}"
    )
    low = {n: round(a, 2) for n, a in markers["availability"].items() if a < 0.9}
    print(f"    availability below 90 %: {low or 'none'}")
    if markers["label_swaps"] or low:
        print("    -> without the 3D model correction (issue 5) the forearm markers are lost or")
        print("       swapped after occlusions: angles from tracked markers are not usable yet.")
    print()
    for stage, issue in MISSING_STAGES:
        print(f"  not built yet: {stage} ({issue})")
    print(f"\n  written: {out}/session, {out}/results, {report}/metrics.json")
    return 0


if __name__ == "__main__":
    sys.exit(main())
