"""Offline musculoskeletal analysis of a recorded session (C3D or rosbag2); the command
is `biomech_pipeline.commands.analyze`.

`open_session(path, mapping, ...)` reads a C3D file (markers in its lab frame, EMG and
force sensor as analog channels) or a rosbag2 folder (`/markers` rgbd_msgs/MarkerArray in the
camera frame, of which the DETECTED markers are used,
`/pedal/wrench`, `/emg/raw`); `analyze(session, mapping, out_dir, ...)` streams its
frames through the same per-frame pipeline as the live node, in time order and causally,
and writes DIR/biomech (a rosbag2 of `/biomech/joint_states`, `/biomech/kinematics`,
`/biomech/joint_torques`, `/biomech/muscle_forces`), one CSV per quantity
(q, qdot, qddot, tau, activation, muscle_force, residual: columns frame,
stamp_ns, time_s from the first frame, then one per DoF or muscle), ik.csv (per
frame: the IK's marker residual in m, markers measured, outliers left out, DoFs
held, restart and refit as 0/1, DoFs outside the model's joint ranges;
`kinematics.IkDiagnostics`) and timing.json
(frames in / processed / skipped, per-stage median and p95 ms, `ik+id+so` per
frame among them, and `ik`: the
IK's counters over the run and its residual's median and p95 in mm).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biomech_pipeline.c3d import C3dError, read_c3d_file
from biomech_pipeline.dynamics import WrenchResampler
from biomech_pipeline.emg import EmgProcessor, EnvelopeSettings
from biomech_pipeline.kinematics import ik_summary
from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.pipeline import (
    BiomechPipeline,
    FrameResult,
    PipelineInputError,
    PipelineSettings,
    result_cdr,
)
from biomech_pipeline.validation.agreement import distribution
from rgbd_camera import atomic
from rgbd_camera.topics import BIOMECH_OUTPUTS, EMG_RAW, MARKERS, TYPES, WRENCH, in_root


class SessionError(ValueError):
    """A session file that cannot be analyzed (format, units, channels)."""


@dataclass(frozen=True)
class SessionFrame:
    """One marker frame with the sensor data available at its time.

    markers_m (n_technical, 3) in the model's lab frame; force_lab_n (3,) or
    None; emg_v (n_mapped_channels, n) raw samples received since the previous frame.
    """

    frame_number: int
    stamp_ns: int
    markers_m: np.ndarray
    force_lab_n: np.ndarray | None
    emg_v: np.ndarray | None


@dataclass(frozen=True)
class Session:
    """A session's frame stream and its sensor rates."""

    frames: Iterator[SessionFrame]
    n_frames: int
    emg_rate_hz: float | None
    marker_rate_hz: float | None = None


# ----------------------------------------------------------------- C3D input


def read_c3d(
    path: Path, mapping: SessionMapping, force_channels: tuple[str, ...], start_ns: int = 0
) -> Session:
    """Frames of a C3D file (frame i at start_ns + i / rate); EMG/force from analogs."""
    try:
        c3d = read_c3d_file(path)
    except C3dError as err:
        raise SessionError(str(err)) from err
    labels, rate, points = c3d.labels, c3d.rate_hz, c3d.points_m
    index = mapping.marker_index(labels)
    if (index < 0).all():
        raise SessionError(
            f"no marker of {path} matches the mapping; C3D labels: {', '.join(labels)}"
        )
    analog_labels, analogs, analog_rate = c3d.analog_labels, c3d.analogs, c3d.analog_rate_hz
    emg_rows = None
    if mapping.emg and analogs.size:
        try:
            emg_rows = mapping.emg_index(analog_labels)
        except MappingError as err:
            raise SessionError(f"{path}: {err}") from err
    force_rows = None
    if force_channels:
        missing = [c for c in force_channels if c not in analog_labels]
        if missing:
            raise SessionError(f"force channels {missing} are not analogs of {path}")
        force_rows = [analog_labels.index(c) for c in force_channels]
    per_frame = round(analog_rate / rate) if analogs.size else 0
    n_frames = points.shape[0]

    def frames() -> Iterator[SessionFrame]:
        for i in range(n_frames):
            markers = mapping.model_markers(points[i], index)  # C3D gaps: NaN
            span = slice(i * per_frame, (i + 1) * per_frame)
            force = None
            if force_rows is not None:
                force = mapping.hand.force_in_lab(analogs[force_rows, (i + 1) * per_frame - 1])
            emg = analogs[emg_rows][:, span] if emg_rows is not None else None
            yield SessionFrame(i, start_ns + round(i * 1e9 / rate), markers, force, emg)

    return Session(frames(), n_frames, analog_rate if emg_rows is not None else None, rate)


# ----------------------------------------------------------------- bag input


def read_bag(path: Path, mapping: SessionMapping, topics: dict[str, str]) -> Session:
    """Frames of a rosbag2: markers (camera frame -> lab), wrench and EMG streams."""
    from rosbags.highlevel import AnyReader

    from rgbd_camera import conversions as conv
    from rgbd_camera.frames import MEASURED_MARKER_STATUS
    from rgbd_camera.typestore import rgbd_typestore

    reader = AnyReader([path], default_typestore=rgbd_typestore())
    reader.open()
    connections = [c for c in reader.connections if c.topic in topics.values()]
    marker_connections = [c for c in connections if c.topic == topics["markers"]]
    if not marker_connections:
        reader.close()
        raise SessionError(f"{path} has no {topics['markers']} topic")
    n_frames = sum(c.msgcount for c in marker_connections)
    emg_rate: list[float] = []
    # the EMG rate is needed before streaming: read it from the first block
    emg_connections = [c for c in connections if c.topic == topics["emg"]]
    if emg_connections:  # (an empty list would make rosbags read every topic)
        for connection, _, raw in reader.messages(connections=emg_connections):
            block = conv.emg_from_msg(reader.deserialize(raw, connection.msgtype))
            emg_rate.append(block.sample_rate_hz)
            break

    def frames() -> Iterator[SessionFrame]:
        resampler = WrenchResampler()
        pending: list[np.ndarray] = []
        emg_rows = None
        try:
            for connection, _, raw in reader.messages(connections=connections):
                msg = reader.deserialize(raw, connection.msgtype)
                if connection.topic == topics["wrench"]:
                    wrench = conv.wrench_from_msg(msg)
                    resampler.add(wrench.stamp_ns, mapping.hand.force_in_lab(wrench.force_n))
                elif connection.topic == topics["emg"]:
                    block = conv.emg_from_msg(msg)
                    if emg_rows is None:
                        emg_rows = mapping.emg_index(block.channel_names)
                    pending.append(block.samples_v[emg_rows])
                else:
                    markers = conv.markers_from_msg(msg)
                    # only measured markers feed the IK: predictions are the tracker's guesses
                    measured = np.isin(markers.status, MEASURED_MARKER_STATUS)
                    emg = np.concatenate(pending, axis=1) if pending else None
                    pending = []
                    yield SessionFrame(
                        markers.frame_number,
                        markers.stamp_ns,
                        mapping.lab_markers(markers.names, markers.positions_m, measured),
                        resampler.at(markers.stamp_ns),
                        emg,
                    )
        finally:
            reader.close()

    return Session(frames(), n_frames, emg_rate[0] if emg_rate else None)


def open_session(
    path: Path,
    mapping: SessionMapping,
    topics: dict[str, str] | None = None,
    force_channels: tuple[str, ...] = (),
    start_ns: int = 0,
) -> Session:
    """A C3D file (by its suffix) or a rosbag2 folder as a frame stream.

    topics: bag topic names by role (markers, wrench, emg); default /markers,
    /pedal/wrench, /emg/raw.
    """
    path = Path(path)
    if not path.exists():
        raise SessionError(f"{path} does not exist")
    if path.suffix.lower() == ".c3d":
        return read_c3d(path, mapping, force_channels, start_ns)
    roles = {"markers": in_root(MARKERS), "wrench": in_root(WRENCH), "emg": in_root(EMG_RAW)}
    return read_bag(path, mapping, {**roles, **(topics or {})})


# ------------------------------------------------------------------ outputs


class OutputWriter:
    """The biomech bag, CSV tables and timing summary of one analysis."""

    def __init__(self, out_dir: Path, mapping: SessionMapping) -> None:
        from rgbd_camera.recording import BagRecorder

        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        bag_path = out_dir / "biomech"
        if bag_path.exists():
            raise SessionError(f"{bag_path} exists; choose another --out or remove it")
        self.bag = BagRecorder(bag_path)
        for topic in BIOMECH_OUTPUTS:  # named as a root graph's bag names them
            self.bag.add_topic(in_root(topic), TYPES[topic])
        self.mapping = mapping
        self.origin_ns: int | None = None  # time_s counts from the first written frame
        self.rows: dict[str, list[list[float]]] = {
            k: []
            for k in ("q", "qdot", "qddot", "tau", "activation", "muscle_force", "residual", "ik")
        }

    def write(self, result: FrameResult) -> None:
        """One frame into the bag and the tables."""
        names = self.mapping.model.names
        k, m = result.kinematics, result.muscles
        stamp, frame = result.stamp_ns, result.frame_number
        for topic, raw in result_cdr(result, names.dofs, names.muscles, "lab").items():
            self.bag.write(in_root(topic), raw, stamp)
        if self.origin_ns is None:
            self.origin_ns = stamp
        time_s = (stamp - self.origin_ns) / 1e9
        for key, values in (
            ("q", k.q),
            ("qdot", k.qdot),
            ("qddot", k.qddot),
            ("tau", result.torques),
            ("activation", m.activation),
            ("muscle_force", m.force_n),
            ("residual", m.residual),
        ):
            self.rows[key].append([frame, stamp, time_s, *values.tolist()])
        d = k.diagnostics
        self.rows["ik"].append(
            [
                frame,
                stamp,
                time_s,
                d.residual_m,
                k.markers_used,
                d.outliers,
                d.held_dofs,
                int(d.restarted),
                int(d.refitted),
                d.at_bound_dofs,
            ]
        )

    def close(self, timing: dict) -> None:
        """Finish the bag and write the CSV and timing files."""
        self.bag.close()
        names = self.mapping.model.names
        headers = {"activation": names.muscles, "muscle_force": names.muscles, "ik": IK_COLUMNS}
        for key, rows in self.rows.items():
            with atomic.open_text(self.out_dir / f"{key}.csv", newline="") as handle:
                table = csv.writer(handle)
                table.writerow(["frame", "stamp_ns", "time_s", *headers.get(key, names.dofs)])
                table.writerows(rows)
        atomic.write_text(self.out_dir / "timing.json", json.dumps(timing, indent=2) + "\n")


# ---------------------------------------------------------------- analysis

IK_COLUMNS = (
    "residual_m",
    "markers_used",
    "outliers",
    "held_dofs",
    "restarted",
    "refitted",
    "at_bound_dofs",
)


def _with_sources(per_marker: dict[str, float], mapping: SessionMapping) -> dict[str, float]:
    """Model marker name -> "name (the session's marker feeding it)" where one does."""
    source = {model: trial for trial, model in mapping.markers.items() if model}
    return {
        (f"{k} ({source[k]})" if source.get(k, k) != k else k): v for k, v in per_marker.items()
    }


def analyze(
    session: Session,
    mapping: SessionMapping,
    out_dir: Path,
    settings: PipelineSettings,
    mvc_v: np.ndarray | None,
    progress: bool = True,
) -> dict:
    """Run the pipeline over a session and write the outputs; returns the timing summary."""
    from tqdm import tqdm

    processor = None
    informed: tuple[str, ...] = ()
    if mvc_v is not None and session.emg_rate_hz:
        processor = EmgProcessor(mvc_v, EnvelopeSettings(rate_hz=session.emg_rate_hz))
        informed = mapping.informed_muscles
    pipeline = BiomechPipeline(mapping.model, mapping.hand, informed, settings)
    writer = OutputWriter(out_dir, mapping)
    stages: dict[str, list[float]] = {}
    counts = {"frames_in": 0, "frames_processed": 0, "frames_skipped": 0, "frames_waiting_ik": 0}
    activation = np.zeros(len(informed)) if informed else None
    errors: list[str] = []
    try:
        for frame in tqdm(
            session.frames,
            total=session.n_frames,
            disable=not progress,
            unit="frame",
            desc="analyze",
        ):
            counts["frames_in"] += 1
            if processor is not None and frame.emg_v is not None and frame.emg_v.shape[1]:
                activation = processor.process(frame.emg_v)[:, -1]
            try:
                result = pipeline.step(
                    frame.frame_number,
                    frame.stamp_ns,
                    frame.markers_m,
                    frame.force_lab_n,
                    activation,
                )
            except PipelineInputError as err:
                counts["frames_skipped"] += 1
                if len(errors) < 20:
                    errors.append(str(err))
                continue
            if result is None:
                counts["frames_waiting_ik"] += 1
                continue
            counts["frames_processed"] += 1
            for stage, ms in result.timings_ms.items():
                stages.setdefault(stage, []).append(ms)
            ms = result.timings_ms
            stages.setdefault("ik+id+so", []).append(ms["ik"] + ms["id"] + ms["so"])
            writer.write(result)
    finally:
        timing = {
            **counts,
            "emg_informed": bool(informed),
            "stages": {stage: distribution(values, "_ms") for stage, values in stages.items()},
            "ik": ik_summary(
                pipeline.ik.counters(),
                [row[3] for row in writer.rows["ik"]],
                _with_sources(pipeline.ik.marker_misfit_m(), mapping),
            ),
            "skipped_examples": errors,
        }
        writer.close(timing)
    return timing
