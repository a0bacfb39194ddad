"""A synthesized session: bag, reference C3D and set-up files agree with the ground truth."""

import csv
import json

import ezc3d
import numpy as np
import pytest
import yaml
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader

from biomech_pipeline.commands import analyze
from biomech_pipeline.dynamics import InverseDynamics
from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import ModelOptions
from biomech_pipeline.synthetic_session import SessionSettings, write_session
from rgbd_camera import conversions as conv
from rgbd_camera.camera_model import project_points
from rgbd_camera.frames import CameraIntrinsics
from rgbd_camera.typestore import rgbd_typestore

DURATION_S = 1.0


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim")
    info = write_session(
        out,
        SessionSettings(duration_s=DURATION_S, preset="easy", seed=3, drop_rate=0.05),
        progress=False,
    )
    return out, info


def read_topic(path, topic):
    with AnyReader([path], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [
            (reader.deserialize(raw, c.msgtype), bytes(raw), c.msgtype)
            for c, _, raw in reader.messages(connections=connections)
        ]


def test_bag_topics_and_counts(session):
    out, info = session
    with AnyReader([out / "session"], default_typestore=rgbd_typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    frames = round(DURATION_S * 60)
    assert counts["/camera/rgbd"] == frames - len(info["dropped_frames"])
    assert counts["/camera/camera/color/image_raw"] == counts["/camera/rgbd"]
    assert counts["/ground_truth/markers"] == frames
    assert counts["/pedal/wrench"] == round(DURATION_S * 100)
    assert counts["/emg/raw"] == round(DURATION_S * 2160 / 36)
    numbers = [m.frame_number for m, _, _ in read_topic(out / "session", "/camera/rgbd")]
    assert sorted(set(range(frames)) - set(numbers)) == info["dropped_frames"]


def test_messages_decode_with_rclpy(session):
    out, _ = session
    backend = conv.RclpyBackend()
    for topic in (
        "/camera/rgbd",
        "/camera/camera/aligned_depth_to_color/image_raw",
        "/emg/raw",
        "/pedal/wrench",
        "/ground_truth/markers",
    ):
        msg, raw, msgtype = read_topic(out / "session", topic)[0]
        decoded = deserialize_message(raw, backend.message_class(msgtype))
        assert decoded.header.stamp.sec == msg.header.stamp.sec
    raw = read_topic(out / "session", "/camera/rgbd")[0][1]
    rgbd_class = backend.message_class("rgbd_msgs/msg/RGBD")
    frame = conv.rgbd_from_msg(deserialize_message(raw, rgbd_class))
    assert frame.color.shape == (480, 848, 3) and frame.depth_scale_m == 0.001


def truth(out, info):
    model = BiomechModel.default(ModelOptions(side="right"))
    bag = out / "session"
    kinematics = [
        conv.kinematics_from_msg(m) for m, _, _ in read_topic(bag, "/ground_truth/kinematics")
    ]
    markers = [conv.markers_from_msg(m) for m, _, _ in read_topic(bag, "/ground_truth/markers")]
    return model, kinematics, markers, np.array(info["camera_to_lab"])


def test_true_markers_are_forward_kinematics_of_true_q(session):
    out, info = session
    model, kinematics, markers, camera_to_lab = truth(out, info)
    stored = info["intrinsics"]
    intrinsics = CameraIntrinsics(
        **{**stored, "distortion_coeffs": tuple(stored["distortion_coeffs"])}
    )
    lab_to_camera = np.linalg.inv(camera_to_lab)
    index = [model.names.markers.index(n) for n in markers[0].names]
    for k, m in zip(kinematics, markers, strict=True):
        lab = model.markers(k.q)[index]
        camera = lab @ lab_to_camera[:3, :3].T + lab_to_camera[:3, 3]
        np.testing.assert_allclose(m.positions_m, camera, atol=1e-9)
        np.testing.assert_allclose(m.pixels, project_points(camera, intrinsics), atol=1e-6)


def test_depth_at_visible_marker_centres_is_their_depth(session):
    out, info = session
    _, _, markers, _ = truth(out, info)
    by_frame = {m.frame_number: m for m in markers}
    checked = 0
    for msg, _, _ in read_topic(out / "session", "/camera/rgbd"):
        frame = conv.rgbd_from_msg(msg)
        gt = by_frame[frame.frame_number]
        for (u, v), p, status in zip(gt.pixels, gt.positions_m, gt.status, strict=True):
            if status != 1:
                continue
            value = frame.depth[int(np.rint(v)), int(np.rint(u))]
            if value == 0:  # a dropout pixel
                continue
            noise = info["effects"]["depth_noise_at_1m_m"] * p[2] ** 2
            assert abs(value * 0.001 - p[2]) <= 4 * noise + 0.0005 + 0.002  # + marker tilt
            checked += 1
    assert checked > 0.5 * len(markers) * 13  # most markers are seen in most frames


def test_stored_torques_are_inverse_dynamics_of_the_stored_motion(session):
    out, info = session
    model, kinematics, _, _ = truth(out, info)
    mapping = SessionMapping.load(out / "mapping.yaml")
    solver = InverseDynamics(model, mapping.hand)
    torques = {
        m.frame_number: conv.torques_from_msg(m)
        for m, _, _ in read_topic(out / "session", "/ground_truth/joint_torques")
    }
    wrenches = {
        conv.wrench_from_msg(m).stamp_ns: conv.wrench_from_msg(m)
        for m, _, _ in read_topic(out / "session", "/pedal/wrench")
    }
    compared = 0
    for k in kinematics:
        if k.stamp_ns not in wrenches:  # 60 Hz frames meet 100 Hz samples every 50 ms
            continue
        force = mapping.hand.force_in_lab(wrenches[k.stamp_ns].force_n)
        np.testing.assert_allclose(
            solver.torques(k.q, k.qdot, k.qddot, force), torques[k.frame_number].effort, atol=1e-6
        )
        compared += 1
    assert compared >= round(DURATION_S * 20) - 1


def test_reference_c3d_reads_back(session):
    out, info = session
    c3d = ezc3d.c3d(str(out / "reference.c3d"))
    assert c3d["parameters"]["POINT"]["RATE"]["value"][0] == 120.0
    assert c3d["parameters"]["ANALOG"]["RATE"]["value"][0] == 2160.0
    assert c3d["parameters"]["POINT"]["UNITS"]["value"][0] == "mm"
    labels = list(c3d["parameters"]["POINT"]["LABELS"]["value"])
    assert {"xiph", "styl_u", "C7", "T10", "epic_m"} <= set(labels)
    assert c3d["data"]["points"].shape[2] == round(DURATION_S * 120)
    model, kinematics, _, _ = truth(out, info)
    # C3D frame 2 is at 1/60 s: camera frame 1
    points = c3d["data"]["points"][:3, :, 2].T / 1000.0
    np.testing.assert_allclose(points, model.markers(kinematics[1].q)[: len(labels)], atol=1e-6)


def test_setup_files_match_the_first_frame_showing_every_marker(session):
    out, info = session
    _, _, markers, _ = truth(out, info)
    content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    labels, label_frame = content["markers"], content["frame_number"]
    first_complete = next(i for i, m in enumerate(markers) if (m.status == 1).all())
    assert label_frame == first_complete
    for name, pixel in zip(markers[label_frame].names, markers[label_frame].pixels, strict=True):
        np.testing.assert_allclose(labels[name], pixel, atol=0.01)
    config = yaml.safe_load((out / "tracker.yaml").read_text(encoding="utf-8"))
    for area in config["areas"]:
        x0, y0, x1, y1 = area["rect_px"]
        for name in area["markers"]:
            u, v = labels[name]
            assert x0 <= u <= x1 and y0 <= v <= y1, (area["name"], name)
    assert (
        json.loads((out / "session.json").read_text(encoding="utf-8"))["start_ns"]
        == markers[0].stamp_ns
    )


def test_analyze_recovers_the_true_angles_from_the_reference(session, tmp_path):
    out, info = session
    arguments = [
        "--start-ns",
        str(info["start_ns"]),
        str(out / "reference.c3d"),
        "--out",
        str(tmp_path / "a"),
        "--mapping",
        str(out / "mapping.yaml"),
        "--force-channels",
        "Fx,Fy,Fz",
        "--quiet",
        "--mvc-c3d",
        str(out / "mvc_1.c3d"),
        str(out / "mvc_2.c3d"),
    ]
    code = analyze.main(arguments)
    assert code == 0
    timing = json.loads((tmp_path / "a" / "timing.json").read_text(encoding="utf-8"))
    assert timing["emg_informed"] and timing["frames_processed"] == round(DURATION_S * 120)
    with (tmp_path / "a" / "q.csv").open(encoding="utf-8") as handle:
        rows = list(csv.reader(handle))[1:]
    _, kinematics, _, _ = truth(out, info)
    true_q = {k.stamp_ns: k.q for k in kinematics}
    errors = [
        np.degrees(np.array(row[3:], dtype=float) - true_q[int(row[1])])
        for row in rows
        if int(row[0]) >= 30 and int(row[1]) in true_q
    ]
    assert len(errors) > 20
    rmse = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rmse[:9].max() < 2.0, rmse


def test_recorded_markers_drive_a_new_session(session, tmp_path):
    out, info = session
    # the reference C3D moved into another lab frame: the rigid thorax fit undoes it
    c3d = ezc3d.c3d(str(out / "reference.c3d"))
    angle = np.radians(30.0)
    rotation = np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    points = c3d["data"]["points"]
    points[:3] = (
        np.einsum("ij,jmf->imf", rotation, points[:3])
        + np.array([500.0, -200.0, 900.0])[:, None, None]
    )
    c3d["data"]["points"] = points
    moved = tmp_path / "moved.c3d"
    c3d.write(str(moved))
    replay = tmp_path / "replay"
    from biomech_pipeline.commands.simulate import main as simulate

    assert (
        simulate(
            [
                "--out",
                str(replay),
                "--duration",
                "0.5",
                "--motion",
                str(moved),
                "--no-camera-topics",
                "--quiet",
            ]
        )
        == 0
    )
    replay_info = json.loads((replay / "session.json").read_text(encoding="utf-8"))
    _, original, _, _ = truth(out, info)
    model, kinematics, markers, camera_to_lab = truth(replay, replay_info)
    assert len(kinematics) == 30
    for new, old in zip(kinematics[5:], original[5:30], strict=False):
        # the reconstruction of noise-free markers returns the original angles
        np.testing.assert_allclose(new.q[:9], old.q[:9], atol=np.radians(1.0))
    lab_to_camera = np.linalg.inv(camera_to_lab)
    index = [model.names.markers.index(n) for n in markers[0].names]
    camera = model.markers(kinematics[7].q)[index] @ lab_to_camera[:3, :3].T + lab_to_camera[:3, 3]
    np.testing.assert_allclose(markers[7].positions_m, camera, atol=1e-9)


def test_soft_tissue_moves_skin_markers_relative_to_bone(tmp_path):
    from biomech_pipeline.commands.simulate import main as simulate

    out = tmp_path / "sta"
    assert (
        simulate(
            [
                "--out",
                str(out),
                "--duration",
                "0.3",
                "--soft-tissue",
                "0.006",
                "--no-camera-topics",
                "--quiet",
                "--preset",
                "ideal",
            ]
        )
        == 0
    )
    info = json.loads((out / "session.json").read_text(encoding="utf-8"))
    model, kinematics, markers, camera_to_lab = truth(out, info)
    lab_to_camera = np.linalg.inv(camera_to_lab)
    index = [model.names.markers.index(n) for n in markers[0].names]
    offsets = []
    for k, m in zip(kinematics, markers, strict=True):
        bone = model.markers(k.q)[index] @ lab_to_camera[:3, :3].T + lab_to_camera[:3, 3]
        offsets.append(np.linalg.norm(m.positions_m - bone, axis=1))
    offsets = np.array(offsets)
    soft = [markers[0].names.index(n) for n in ("delt", "arm_l", "larm_l")]
    assert offsets.max() <= 0.006 + 1e-9
    assert offsets[:, soft].max() > 0.003  # skin markers really move
    # the reference C3D holds the same skin positions (C3D frame 2i = camera frame i)
    c3d = ezc3d.c3d(str(out / "reference.c3d"))
    labels = list(c3d["parameters"]["POINT"]["LABELS"]["value"])
    c3d_lab = c3d["data"]["points"][:3, :, 6].T / 1000.0
    camera = markers[3].positions_m
    lab = (camera - lab_to_camera[:3, 3]) @ lab_to_camera[:3, :3]
    for j, name in enumerate(markers[3].names):
        np.testing.assert_allclose(c3d_lab[labels.index(name)], lab[j], atol=1e-6)


def test_scaling_inputs_static_rgbd_trial_redundant_mapping_and_caliper(session):
    """What the three scaling methods need: an RGBD static trial in the labelled pose, a
    mapping of every reference marker, and a caliper C7 - manubrium near the true one."""
    from biomech_pipeline.mapping import SessionMapping
    from biomech_pipeline.synthetic_session import STATIC_RGBD_FRAMES

    out, info = session
    frames = [conv.rgbd_from_msg(m) for m, _, _ in read_topic(out / "static_rgbd", "/camera/rgbd")]
    assert [f.frame_number for f in frames] == list(range(STATIC_RGBD_FRAMES))
    assert all(f.stamp_ns < info["start_ns"] for f in frames)  # recorded before the session
    # the subject holds still: frames differ by sensor noise only, far less than a marker
    difference = np.abs(frames[0].color.astype(int) - frames[-1].color.astype(int))
    assert np.percentile(difference, 99) < 40
    static_labels = yaml.safe_load((out / "static_labels.yaml").read_text(encoding="utf-8"))
    labels = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    assert static_labels == {"frame_number": 0, "markers": labels["markers"]}
    _, kinematics, _, _ = truth(out, info)
    label_q = next(k.q for k in kinematics if k.frame_number == labels["frame_number"])
    model, *_ = truth(out, info)
    redundant = SessionMapping.load(out / "mapping_redundant.yaml")
    assert len(redundant.model.names.technical_markers) == 19
    positions = dict(zip(model.names.markers, model.markers(label_q), strict=True))
    true_distance = np.linalg.norm(positions["C7"] - positions["ster"])
    assert abs(info["caliper_c7_manubrium_m"] - true_distance) < 0.005
    assert info["subject_scales"] == SessionSettings().subject_scales.__dict__


def test_calibration_motion_trial_is_the_labelled_pose_moving(session):
    """The calibration motion: 1 s of the subject cycling from the labelled pose, recorded
    before the session; its frame 0 is labelled like the session's labelled frame, and the
    arm really moves (a pose per frame, not a static trial)."""
    from biomech_pipeline.synthetic_session import CALIBRATION_FRAMES

    out, info = session
    frames = [
        conv.rgbd_from_msg(m) for m, _, _ in read_topic(out / "calibration_rgbd", "/camera/rgbd")
    ]
    labels = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    expected = min(CALIBRATION_FRAMES, info["frames"] - labels["frame_number"])
    assert [f.frame_number for f in frames] == list(range(expected))
    assert all(f.stamp_ns < info["start_ns"] for f in frames)
    calibration = yaml.safe_load((out / "calibration_labels.yaml").read_text(encoding="utf-8"))
    assert calibration == {"frame_number": 0, "markers": labels["markers"]}
    # frame 0 is the labelled frame's pose: every labelled pixel is on a white marker
    grey = frames[0].color.mean(axis=2)
    for name, (u, v) in calibration["markers"].items():
        assert grey[round(v), round(u)] > 200, name
    # the last frame shows the arm elsewhere: many pixels changed by far more than noise
    moved = np.abs(frames[-1].color.astype(int) - frames[0].color.astype(int)).max(axis=2)
    assert (moved > 80).mean() > 0.01
