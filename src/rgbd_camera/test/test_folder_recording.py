"""The original tool's folder format reads back exactly, to frames and to a bag; the camera
test double loops such a bag."""

import json

import cv2
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from rgbd_camera import conversions as conv
from rgbd_camera.camera_sources import CameraSettings, SourceError, StreamProfile, open_source
from rgbd_camera.commands.folder_recording import main
from rgbd_camera.folder_recording import FolderRecording, RecordingError, read_camera_json
from rgbd_camera.typestore import rgbd_typestore

# Example values of the original tool's camera JSON (original-implementation.md).
CAMERA = {
    "depth_scale": 0.0010000000474974513,
    "depth_fx_fy": [429.6, 429.6],
    "depth_ppx_ppy": [425.1, 238.2],
    "color_fx_fy": [420.1, 419.8],
    "color_ppx_ppy": [423.9, 241.7],
    "depth_to_color_trans": [-0.059, 0.0, 0.0],
    "depth_to_color_rot": [1, 0, 0, 0, 1, 0, 0, 0, 1],
    "model_color": "inverse_brown_conrady",
    "model_depth": "brown_conrady",
    "dist_coeffs_color": [-0.055, 0.066, 0.0004, 0.0007, -0.021],
    "dist_coeffs_depth": [0, 0, 0, 0, 0],
    "size_color": [848, 480],
    "size_depth": [848, 480],
    "color_rate": 60,
    "depth_rate": 60,
}
NUMBERS = (3, 4, 5, 7, 8)  # frame 6 was dropped


@pytest.fixture
def folder(tmp_path):
    rng = np.random.default_rng(0)
    frames = {}
    for n in NUMBERS:
        color = rng.integers(0, 256, (480, 848, 3), dtype=np.uint8)
        depth = rng.integers(0, 65536, (480, 848), dtype=np.uint16)
        cv2.imwrite(str(tmp_path / f"color_{n}.png"), color)
        cv2.imwrite(str(tmp_path / f"depth_{n}.png"), depth)
        frames[n] = (color, depth)
    (tmp_path / "camera.json").write_text(json.dumps(CAMERA), encoding="utf-8")
    return tmp_path, frames


def test_camera_json_gives_the_color_intrinsics(folder):
    intrinsics, depth_scale, rate = read_camera_json(folder[0] / "camera.json")
    assert (intrinsics.fx, intrinsics.fy) == (420.1, 419.8)  # color, not depth
    assert (intrinsics.ppx, intrinsics.ppy) == (423.9, 241.7)  # not swapped
    assert intrinsics.distortion_model == "inverse_brown_conrady"
    assert depth_scale == pytest.approx(0.001) and rate == 60


def test_frames_read_back_exactly_with_gaps(folder):
    path, frames = folder
    recording = FolderRecording(path, start_ns=10**9)
    assert recording.frame_numbers == list(NUMBERS)
    assert recording.dropped == [6]
    for frame in recording.frames():
        color, depth = frames[frame.frame_number]
        np.testing.assert_array_equal(frame.color, color)
        np.testing.assert_array_equal(frame.depth, depth)
        assert frame.stamp_ns == 10**9 + round(frame.frame_number * 1e9 / 60)


def test_folder_becomes_a_bag(folder, tmp_path_factory):
    path, frames = folder
    bag = tmp_path_factory.mktemp("bag") / "recording"
    assert main([str(path), "--out", str(bag), "--quiet"]) == 0
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert counts["/camera/rgbd"] == len(NUMBERS)
        connection = next(c for c in reader.connections if c.topic == "/camera/rgbd")
        numbers = []
        for _, _, raw in reader.messages(connections=[connection]):
            frame = conv.rgbd_from_msg(reader.deserialize(raw, connection.msgtype))
            np.testing.assert_array_equal(frame.depth, frames[frame.frame_number][1])
            numbers.append(frame.frame_number)
    assert numbers == list(NUMBERS)


def test_bad_folders(folder, tmp_path_factory):
    path, _ = folder
    (path / "depth_8.png").unlink()
    with pytest.raises(RecordingError, match=r"frame 8 has no depth_8\.png"):
        list(FolderRecording(path).frames())
    empty = tmp_path_factory.mktemp("empty")
    (empty / "camera.json").write_text(json.dumps(CAMERA), encoding="utf-8")
    with pytest.raises(RecordingError, match=r"no color_<n>\.png"):
        FolderRecording(empty)
    (empty / "camera.json").write_text("{}", encoding="utf-8")
    with pytest.raises(RecordingError, match="cannot read camera JSON"):
        FolderRecording(empty)


def test_the_camera_test_double_loops_a_session_bag(folder, tmp_path_factory):
    """`synthetic` with a path: the bag's frames in order, again and again, numbers counting on
    (loop k adds k x (last number + 1)), so a recorded gap stays a gap."""
    path, frames = folder
    bag = tmp_path_factory.mktemp("loop") / "recording"
    assert main([str(path), "--out", str(bag), "--quiet"]) == 0
    settings = CameraSettings(source="synthetic", path=str(bag))
    source = open_source(settings, StreamProfile(848, 480, 30))
    try:
        assert source.rate_hz == 30.0
        read = [source.read() for _ in range(3 * len(NUMBERS))]
    finally:
        source.close()
    period = NUMBERS[-1] + 1
    expected = [n + k * period for k in range(3) for n in NUMBERS]
    assert [f.frame_number for f in read] == expected
    for frame in read:
        color, depth = frames[frame.frame_number % period]
        np.testing.assert_array_equal(frame.color, color)
        np.testing.assert_array_equal(frame.depth, depth)


def test_the_camera_test_double_refuses_what_it_cannot_loop(folder, tmp_path):
    with pytest.raises(SourceError, match="does not exist"):
        open_source(
            CameraSettings(source="synthetic", path=str(tmp_path / "nothing")), StreamProfile()
        )
    with pytest.raises(SourceError, match="cannot open bag"):
        open_source(CameraSettings(source="synthetic", path=str(folder[0])), StreamProfile())
    with pytest.raises(SourceError, match="takes no 'path'"):
        CameraSettings(source="realsense", path="x.bag")
