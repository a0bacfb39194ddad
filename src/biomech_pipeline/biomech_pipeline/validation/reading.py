"""What a validation reads: the run's and the session's bags, analyze and scale folders.

Positions in metres (camera frame), angles in rad (translations in m), torques in N m,
forces in N; a `Series` has its times in s from the session's trigger (`start_ns`).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biomech_pipeline.validation.agreement import ValidationError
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


def read_topics(bag: Path, names: tuple[str, ...]) -> dict[str, list[tuple[int, object]]]:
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
    """The RGBD run: markers, kinematics, torques, muscles and timings by camera frame number,
    with the session's frame stamps and ground truth (synthetic sessions)."""

    def __init__(self, results: Path, session_bag: Path) -> None:
        from rgbd_camera import conversions as conv

        data = read_topics(
            results,
            (MARKERS, KINEMATICS, JOINT_TORQUES, MUSCLE_FORCES, TRACKER_TIMING, BIOMECH_TIMING),
        )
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
        inputs = read_topics(
            session_bag,
            (RGBD, GROUND_TRUTH_MARKERS, GROUND_TRUTH_KINEMATICS, GROUND_TRUTH_JOINT_TORQUES),
        )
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

    def settle_frame(self) -> int:
        """The first frame number of the joint statistics (start-up left out)."""
        first = min(self.kinematics) if self.kinematics else 0
        return first + round(SETTLE_S * CAMERA_RATE_HZ)

    def stamps_s(self, numbers: list[int] | np.ndarray, start_ns: int) -> np.ndarray:
        """The session's stamps of these frame numbers (s from `start_ns`), a frame the
        session does not have at the camera rate from the trigger."""
        stamps = [
            self.frame_stamps.get(int(n), start_ns + round(n * 1e9 / CAMERA_RATE_HZ))
            for n in numbers
        ]
        return (np.array(stamps, dtype=np.float64) - start_ns) / 1e9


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
    settle = run.settle_frame()
    quantities = {}
    for key, samples, field_name in (
        ("q", run.kinematics, "q"),
        ("tau", run.torques, "effort"),
        ("force", run.muscles, "force_n"),
    ):
        numbers = [n for n in sorted(samples) if n >= settle]
        if not numbers:
            continue
        values = np.array([getattr(samples[n], field_name) for n in numbers])
        quantities[key] = (
            run.stamps_s(numbers, start_ns),
            values,
            tuple(samples[numbers[0]].names),
        )
    return Series("rgbd", quantities)


def series_from_analyze(name: str, folder: Path, start_ns: int) -> Series:
    """A `biomech_pipeline analyze` output folder (q.csv, tau.csv, muscle_force.csv)."""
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
            stamps = np.array([samples[n].stamp_ns for n in numbers], dtype=np.float64)
            values = np.array([getattr(samples[n], field_name) for n in numbers])
            quantities[key] = ((stamps - start_ns) / 1e9, values, tuple(samples[numbers[0]].names))
    return Series("ground truth", quantities)


def session_info(session: Path) -> dict:
    """The session's session.json (`start_ns`, and `subject_scales` when synthetic)."""
    return json.loads((session / "session.json").read_text(encoding="utf-8"))


def labels_frame(session: Path) -> int:
    """The frame the session's markers were labelled on (labels.yaml), -1 without one."""
    import yaml

    path = session / "labels.yaml"
    if not path.exists():
        return -1
    return int((yaml.safe_load(path.read_text(encoding="utf-8")) or {}).get("frame_number", -1))


def scaling_records(scalings: dict[str, Path], info: dict) -> dict:
    """Segment scale factors per method (`biomech_pipeline scale` folders) and the truth."""
    table = {}
    if "subject_scales" in info:
        table["ground truth"] = {"scales": info["subject_scales"], "measured": {}}
    for name, folder in scalings.items():
        path = folder / "scaling.json"
        if not path.exists():
            raise ValidationError(f"{folder} has no scaling.json (biomech_pipeline scale output)")
        record = json.loads(path.read_text(encoding="utf-8"))
        table[name] = {
            "scales": record["scales"],
            "measured": record["measured"],
            "markers": len(record["markers"]),
        }
    return table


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
