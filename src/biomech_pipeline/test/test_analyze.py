"""The offline analysis tool on a C3D session and on a rosbag2 session it did not make."""

import csv
import json
from pathlib import Path

import ezc3d
import numpy as np
import pytest
import yaml
from biomech_motion import known_motion
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from biomech_pipeline.commands import analyze
from biomech_pipeline.dynamics import HandForce, InverseDynamics
from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.model_builder import HAND_GRIP_MARKER
from biomech_pipeline.model_data import RECORDED_MUSCLES
from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.frames import EmgBlock, LabelledMarkers, Wrench
from rgbd_camera.typestore import rgbd_typestore

POINT_RATE = 120.0
EMG_RATE = 2160.0
SECONDS = 3.0


@pytest.fixture(scope="module")
def mapping():
    return SessionMapping.default()


def read_csv(path):
    with path.open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return rows[0], np.array(rows[1:], dtype=float)


def test_c3d_session(tmp_path, mapping):
    model = mapping.model
    n = int(SECONDS * POINT_RATE)
    q, qdot, qddot, force_lab = known_motion(n, POINT_RATE)
    # force sensor rotated 90 deg about z with respect to the lab
    sensor_to_lab = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    # the sensor reads the hand's load on it: -R^T f_hand for each row
    force_sensor = -force_lab @ sensor_to_lab[:3, :3]
    names = list(model.names.technical_markers)
    c3d = ezc3d.c3d()
    c3d["parameters"]["POINT"]["RATE"]["value"] = [POINT_RATE]
    c3d["parameters"]["POINT"]["LABELS"]["value"] = tuple(names)
    c3d["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    points = np.ones((4, len(names), n))
    points[:3] = np.transpose([model.technical_markers(qi) for qi in q], (2, 1, 0)) * 1000
    points[:3, 4, 100:110] = 0.0  # a gap as C3D writes it
    c3d["data"]["points"] = points
    per_frame = int(EMG_RATE / POINT_RATE)
    rng = np.random.default_rng(0)
    emg = rng.normal(0, 1e-4, (8, n * per_frame))
    analogs = np.concatenate([emg, np.repeat(force_sensor.T, per_frame, axis=1)])
    c3d["parameters"]["ANALOG"]["RATE"]["value"] = [EMG_RATE]
    c3d["parameters"]["ANALOG"]["LABELS"]["value"] = (*RECORDED_MUSCLES, "Fx", "Fy", "Fz")
    c3d["data"]["analogs"] = analogs[None]
    session = tmp_path / "session.c3d"
    c3d.write(str(session))
    mapping_file = tmp_path / "mapping.yaml"
    content = yaml.safe_load(
        (Path(__file__).resolve().parents[1] / "config" / "default_mapping.yaml").read_text(
            encoding="utf-8"
        )
    )
    content["force_sensor"]["sensor_to_lab"] = sensor_to_lab.tolist()
    content["mvc_v"] = {channel: 2e-4 for channel in RECORDED_MUSCLES}
    mapping_file.write_text(yaml.safe_dump(content), encoding="utf-8")
    out = tmp_path / "out"
    code = analyze.main(
        [
            str(session),
            "--out",
            str(out),
            "--mapping",
            str(mapping_file),
            "--force-channels",
            "Fx,Fy,Fz",
            "--quiet",
        ]
    )
    assert code == 0
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    assert timing["frames_in"] == n and timing["frames_processed"] == n
    assert timing["emg_informed"] is True
    assert set(timing["stages"]) == {"smoothing", "ik", "id", "so", "ik+id+so"}
    assert timing["ik"]["frames"] == n and timing["ik"]["restarts"] == 0
    ik_header, ik = read_csv(out / "ik.csv")
    assert (
        ik_header[3:]
        == [
            "residual_m",
            "markers_used",
            "outliers",
            "held_dofs",
            "restarted",
            "refitted",
            "at_bound_dofs",
        ]
        and len(ik) == n
    )
    assert np.median(ik[:, 3]) < 0.002  # noise-free markers: the model fits them
    header, table = read_csv(out / "q.csv")
    assert header[3:] == list(model.names.dofs)
    steady = table[:, 0] >= 120
    frames = table[steady, 0].astype(int)
    error = np.degrees(np.abs(table[steady, 3:] - q[frames]))
    assert np.sqrt((error[:, :9] ** 2).mean(axis=0)).max() < 2.0  # noise-free markers
    _, tau = read_csv(out / "tau.csv")
    solver = InverseDynamics(model, HandForce.at_marker(model, HAND_GRIP_MARKER))
    expected = np.array([solver.torques(q[i], qdot[i], qddot[i], force_lab[i]) for i in frames])
    assert np.sqrt(((tau[steady, 3:] - expected) ** 2).mean(axis=0))[5:9].max() < 1.5
    _, activation = read_csv(out / "activation.csv")
    assert ((activation[:, 3:] >= 0) & (activation[:, 3:] <= 1)).all()
    with AnyReader([out / "biomech"], default_typestore=rgbd_typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts == {topics.in_root(topic): n for topic in topics.BIOMECH_OUTPUTS}
        connection = next(c for c in reader.connections if c.topic == "/biomech/muscle_forces")
        _, _, raw = next(reader.messages(connections=[connection]))
        first = conv.muscles_from_msg(reader.deserialize(raw, connection.msgtype))
        assert first.names == model.names.muscles and first.frame_number == 0


def test_bag_session_in_the_camera_frame(tmp_path, mapping):
    model = mapping.model
    rate = 60.0
    n = int(SECONDS * rate)
    q, _, _, force_lab = known_motion(n, rate)
    # camera 1.2 m in front of the subject, looking back at it (optical z -> lab -x)
    camera_to_lab = np.array([[0, 0, -1, 1.2], [-1, 0, 0, 0], [0, -1, 0, 0.1], [0, 0, 0, 1.0]])
    rotation, translation = camera_to_lab[:3, :3], camera_to_lab[:3, 3]
    typestore = rgbd_typestore()
    backend = conv.RosbagsBackend(typestore)
    names = model.names.technical_markers
    bag = tmp_path / "session"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        markers_c = writer.add_connection(
            "/markers", "rgbd_msgs/msg/MarkerArray", typestore=typestore
        )
        wrench_c = writer.add_connection(
            "/pedal/wrench", "geometry_msgs/msg/WrenchStamped", typestore=typestore
        )
        emg_c = writer.add_connection("/emg/raw", "rgbd_msgs/msg/EmgSamples", typestore=typestore)
        rng = np.random.default_rng(1)

        def write(connection, stamp, msg, type_name):
            writer.write(connection, stamp, typestore.serialize_cdr(msg, type_name))

        for i in range(n):
            stamp = 10**9 + round(i * 1e9 / rate)
            samples = rng.normal(0, 1e-4, (8, 36))
            block = EmgBlock(stamp, EMG_RATE, tuple(RECORDED_MUSCLES), samples)
            write(emg_c, stamp, conv.emg_to_msg(block, backend), "rgbd_msgs/msg/EmgSamples")
            reading = -force_lab[i]  # identity sensor_to_lab: the hand's load on the sensor
            wrench = conv.wrench_to_msg(Wrench(stamp, reading, np.zeros(3)), backend)
            write(wrench_c, stamp, wrench, "geometry_msgs/msg/WrenchStamped")
            camera = (model.technical_markers(q[i]) - translation) @ rotation  # R^T (p - t)
            markers = LabelledMarkers(
                stamp,
                i + 5,
                tuple(reversed(names)),
                np.zeros((13, 2)),
                camera[::-1],
                np.ones(13, np.uint8),
                np.ones(13, np.float32),
            )
            write(
                markers_c,
                stamp + 1,
                conv.markers_to_msg(markers, backend),
                "rgbd_msgs/msg/MarkerArray",
            )
    mapping_file = tmp_path / "mapping.yaml"
    mapping_file.write_text(
        yaml.safe_dump(
            {
                "markers": {m: m for m in names},
                "camera_to_lab": camera_to_lab.tolist(),
                "emg": dict(RECORDED_MUSCLES),
                "mvc_v": {c: 2e-4 for c in RECORDED_MUSCLES},
            }
        ),
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert (
        analyze.main([str(bag), "--out", str(out), "--mapping", str(mapping_file), "--quiet"]) == 0
    )
    timing = json.loads((out / "timing.json").read_text(encoding="utf-8"))
    assert timing["frames_processed"] == n and timing["emg_informed"]
    _, table = read_csv(out / "q.csv")
    assert table[0, 0] == 5  # frame numbers come from the bag
    steady = table[:, 0] >= 65
    error = np.degrees(np.abs(table[steady, 3:] - q[table[steady, 0].astype(int) - 5]))
    assert np.sqrt((error[:, :9] ** 2).mean(axis=0)).max() < 2.0


def test_cli_errors(tmp_path, capsys):
    assert analyze.main([str(tmp_path / "nope.c3d"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err
    (tmp_path / "bad.yaml").write_text("markers: [1, 2\n", encoding="utf-8")
    code = analyze.main(
        [str(tmp_path), "--out", str(tmp_path / "o"), "--mapping", str(tmp_path / "bad.yaml")]
    )
    assert code == 2
    assert "cannot read mapping" in capsys.readouterr().err
