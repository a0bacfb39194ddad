"""Recordings in the original tool's folder format, as frames or as a rosbag2.

A folder holds `color_{n}.png` (8-bit BGR), `depth_{n}.png` (16-bit, aligned
to color) for each frame number n (a missing n is a dropped frame) and a
camera JSON (keys `depth_scale`, `color_fx_fy`, `color_ppx_ppy`,
`dist_coeffs_color`, `model_color`, `size_color`, `color_rate`, ...; see
../shared/reference/original-implementation.md). Because the depth is aligned
to color, the frames carry the *color* intrinsics. Frames have no clock: the
stamp of frame n is start_ns + n / color_rate. `write_bag(FolderRecording(...), bag)`
converts one (the command: `python -m rgbd_camera.commands.folder_recording`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from rgbd_camera.frames import CameraIntrinsics, RgbdFrame
from rgbd_camera.topics import (
    COLOR_IMAGE,
    COLOR_INFO,
    DEPTH_IMAGE,
    RGBD,
    TYPES,
    in_root,
)

_COLOR_NAME = re.compile(r"color_(\d+)\.png$")
# RealSense SDK distortion names (as the original tool stores them) -> CameraInfo names.
_DISTORTION_MODELS = {
    "inverse_brown_conrady": "inverse_brown_conrady",
    "brown_conrady": "plumb_bob",
    "modified_brown_conrady": "plumb_bob",
    "none": "plumb_bob",
    "distortion.inverse_brown_conrady": "inverse_brown_conrady",
    "distortion.brown_conrady": "plumb_bob",
}


class RecordingError(ValueError):
    """A folder that is not a readable recording (missing files, bad JSON, sizes)."""


def read_camera_json(path: Path) -> tuple[CameraIntrinsics, float, float]:
    """Color intrinsics, depth scale (m per unit) and frame rate (Hz) of a camera JSON."""
    try:
        content = json.loads(Path(path).read_text(encoding="utf-8"))
        fx, fy = (float(v) for v in content["color_fx_fy"])
        ppx, ppy = (float(v) for v in content["color_ppx_ppy"])
        width, height = (int(v) for v in content["size_color"])
        depth_scale = float(content["depth_scale"])
        rate = float(content.get("color_rate", 60.0))
        model = str(content.get("model_color", "none")).strip().lower()
        coeffs = tuple(float(c) for c in content.get("dist_coeffs_color", (0.0,) * 5))
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise RecordingError(f"cannot read camera JSON {path}: {err}") from err
    if model not in _DISTORTION_MODELS:
        raise RecordingError(f"{path}: unknown distortion model {model!r}")
    if width < height:  # stored as (height, width) in some recordings
        width, height = height, width
    intrinsics = CameraIntrinsics(
        width, height, fx, fy, ppx, ppy, _DISTORTION_MODELS[model], coeffs
    )
    return intrinsics, depth_scale, rate


class FolderRecording:
    """Frames of one recording folder, in frame-number order."""

    def __init__(self, folder: Path, camera_json: Path | None = None, start_ns: int = 0) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise RecordingError(f"{self.folder} is not a folder")
        if camera_json is None:
            candidates = sorted(self.folder.glob("*.json"))
            if len(candidates) != 1:
                raise RecordingError(
                    f"{self.folder} holds {len(candidates)} JSON files; pass the camera JSON"
                )
            camera_json = candidates[0]
        self.intrinsics, self.depth_scale_m, self.rate_hz = read_camera_json(camera_json)
        self.start_ns = start_ns
        numbers = []
        for path in self.folder.iterdir():
            match = _COLOR_NAME.match(path.name)
            if match:
                numbers.append(int(match.group(1)))
        self.frame_numbers = sorted(numbers)
        if not self.frame_numbers:
            raise RecordingError(f"no color_<n>.png in {self.folder}")

    @property
    def dropped(self) -> list[int]:
        """Frame numbers missing between the first and the last frame."""
        present = set(self.frame_numbers)
        return [n for n in range(self.frame_numbers[0], self.frame_numbers[-1]) if n not in present]

    def frame(self, number: int) -> RgbdFrame:
        """Read one frame; clear error for a missing or mismatched depth image."""
        color = cv2.imread(str(self.folder / f"color_{number}.png"), cv2.IMREAD_COLOR)
        depth = cv2.imread(str(self.folder / f"depth_{number}.png"), cv2.IMREAD_UNCHANGED)
        if color is None:
            raise RecordingError(f"cannot read color_{number}.png in {self.folder}")
        if depth is None:
            raise RecordingError(f"frame {number} has no depth_{number}.png in {self.folder}")
        if depth.dtype != np.uint16 or depth.ndim != 2:
            raise RecordingError(
                f"depth_{number}.png is {depth.dtype} with shape {depth.shape};"
                " expected a 16-bit single-channel PNG"
            )
        expected = (self.intrinsics.height, self.intrinsics.width)
        if color.shape[:2] != expected or depth.shape != expected:
            raise RecordingError(
                f"frame {number}: color {color.shape[:2]}, depth {depth.shape}; the camera"
                f" JSON says {expected}"
            )
        stamp = self.start_ns + round(number * 1e9 / self.rate_hz)
        return RgbdFrame(stamp, number, color, depth, self.depth_scale_m, self.intrinsics)

    def frames(self) -> Iterator[RgbdFrame]:
        """Every frame in order."""
        for number in self.frame_numbers:
            yield self.frame(number)


def write_bag(recording: FolderRecording, bag: Path, progress: bool = True) -> int:
    """Write `/camera/rgbd` and the realsense2_camera topics; returns the frame count."""
    from tqdm import tqdm

    from rgbd_camera import conversions as conv
    from rgbd_camera.recording import BagRecorder

    if Path(bag).exists():
        raise RecordingError(f"{bag} exists; choose another output")
    recorder = BagRecorder(bag, compress=True)
    backend = conv.RosbagsBackend(recorder.typestore)
    for name in (RGBD, COLOR_IMAGE, COLOR_INFO, DEPTH_IMAGE):
        recorder.add_topic(in_root(name), TYPES[name])
    count = 0
    try:
        for frame in tqdm(
            recording.frames(),
            total=len(recording.frame_numbers),
            disable=not progress,
            unit="frame",
            mininterval=2.0,
        ):
            fid, stamp = frame.frame_id, frame.stamp_ns
            messages = {
                in_root(RGBD): conv.rgbd_to_msg(frame, backend),
                in_root(COLOR_IMAGE): conv.image_to_msg(
                    frame.color, frame.color_encoding, backend, stamp_ns=stamp, frame_id=fid
                ),
                in_root(COLOR_INFO): conv.camera_info_to_msg(
                    frame.intrinsics, backend, stamp_ns=stamp, frame_id=fid
                ),
                in_root(DEPTH_IMAGE): conv.image_to_msg(
                    frame.depth, "16UC1", backend, stamp_ns=stamp, frame_id=fid
                ),
            }
            for topic, msg in messages.items():
                recorder.write_message(topic, msg, stamp)
            count += 1
    finally:
        recorder.close()
    return count
