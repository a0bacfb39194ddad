"""Frame sources of the camera node, without ROS: one `read()` per frame.

- `realsense`: a live RealSense (pyrealsense2; device by serial or the first one);
- `realsense_file`: a RealSense SDK `.bag` played through pyrealsense2;
- `folder`: the original tool's PNG folder (`rgbd_camera.folder_recording`);
- `synthetic`: a test double for a camera. With `path`, the `/camera/rgbd`
  frames of a recorded session (e.g. from `biomech_pipeline simulate`: a
  whole subject with its 13 markers), read from the bag as they are due and
  replayed as a live camera at the camera rate, looping; frame numbers keep
  counting across loops (loop k adds k x (last number + 1)), so the first
  pass keeps the session's numbers and a labels file made for it applies.
  Without `path`, a built-in scene: an arm-like capsule with three white
  markers swinging in front of the lens (`rgbd_camera.synthetic`), one 2 s
  cycle rendered before the first frame (about 7 s here) and then repeated.

`open_source(settings)` builds one; `read()` returns an `RgbdFrame` or None
at the end of a finite source. Live-like sources (realsense, synthetic, and
files when `restamp`) stamp frames with the time they are read, so latency
from the stamp is measurable downstream.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from rgbd_camera import topics
from rgbd_camera.frames import RgbdFrame
from rgbd_camera.settings import setting

SOURCES = ("realsense", "realsense_file", "folder", "synthetic")


class SourceError(ValueError):
    """A source setting that cannot be used."""


@dataclass(frozen=True)
class CameraSettings:
    """Which source, and how it streams."""

    source: str = setting("realsense", "realsense, realsense_file, folder or synthetic")
    path: str = setting(
        "", "the .bag (realsense_file), PNG folder (folder) or session bag to loop (synthetic)"
    )
    serial_no: str = setting("", "RealSense serial number (empty: the first device)")
    loop: bool = setting(False, "files: start again at the end")
    rate_hz: float = setting(0.0, "folder/synthetic/files: frames per second (0: the recorded)")
    restamp: bool = setting(True, "stamp frames with the time they are read (files, folder)")
    frame_id: str = setting("camera_color_optical_frame", "optical frame of the color stream")
    retry_period_s: float = setting(2.0, "realsense: wait between connection attempts (s)")
    wait_for_subscriber_s: float = setting(
        0.0, "wait up to this long for wait_for_count subscribers of wait_for_topic (s)"
    )
    wait_for_topic: str = setting(topics.RGBD, "the output topic wait_for_subscriber_s watches")
    wait_for_count: int = setting(1, "subscribers of wait_for_topic to wait for")
    throttle_rate_hz: float = setting(
        15.0,
        "rate of camera/rgbd_throttle, a copy of some"
        " frames for live views, sent only while subscribed"
        " (Hz; 0: no such topic)",
    )

    def __post_init__(self) -> None:
        if self.source not in SOURCES:
            raise SourceError(f"source {self.source!r}; expected one of {', '.join(SOURCES)}")
        if self.source in ("realsense_file", "folder") and not self.path:
            raise SourceError(f"source {self.source} needs 'path'")
        if self.path and self.source == "realsense":
            raise SourceError(
                "source realsense reads a device and takes no 'path';"
                " realsense_file plays an SDK .bag"
            )
        if self.rate_hz < 0 or self.throttle_rate_hz < 0:
            raise SourceError(
                f"rate_hz = {self.rate_hz}, throttle_rate_hz ="
                f" {self.throttle_rate_hz}; expected >= 0"
            )


@dataclass(frozen=True)
class StreamProfile:
    """Width, height (px) and frame rate (Hz), e.g. from `848,480,60`."""

    width: int = 848
    height: int = 480
    fps: int = 60

    @classmethod
    def parse(cls, text: str) -> StreamProfile:
        """realsense2_camera's `W,H,FPS` (or `WxHxFPS`) profile string."""
        parts = text.replace("x", ",").split(",")
        try:
            width, height, fps = (int(p) for p in parts)
        except ValueError as err:
            raise SourceError(f"profile {text!r}; expected W,H,FPS such as 848,480,60") from err
        if min(width, height, fps) <= 0:
            raise SourceError(f"profile {text!r} must be positive")
        return cls(width, height, fps)


class FrameSource(Protocol):
    """What the camera node reads from."""

    rate_hz: float

    def read(self) -> RgbdFrame | None:
        """The next frame; None at the end."""

    def close(self) -> None:
        """Release the device or files."""


class FolderSource:
    """PNG folder of the original tool, in frame-number order (loop optional)."""

    def __init__(self, settings: CameraSettings) -> None:
        from rgbd_camera.folder_recording import FolderRecording, RecordingError

        try:
            self.recording = FolderRecording(settings.path)
        except RecordingError as err:
            raise SourceError(str(err)) from err
        self.settings = settings
        self.rate_hz = settings.rate_hz or self.recording.rate_hz
        self._index = 0

    def read(self) -> RgbdFrame | None:
        """The next PNG pair."""
        numbers = self.recording.frame_numbers
        if self._index >= len(numbers):
            if not self.settings.loop:
                return None
            self._index = 0
        frame = self.recording.frame(numbers[self._index])
        self._index += 1
        return frame

    def close(self) -> None:
        """Nothing to release."""


class RealSenseFileOrDevice:
    """pyrealsense2 pipeline (live device or SDK file)."""

    def __init__(self, settings: CameraSettings, profile: StreamProfile, align: bool) -> None:
        from rgbd_camera.realsense import RealSenseSettings, RealSenseSource

        self.source = RealSenseSource(
            RealSenseSettings(
                file=settings.path if settings.source == "realsense_file" else "",
                serial=settings.serial_no,
                width=profile.width,
                height=profile.height,
                fps=profile.fps,
                align_depth=align,
                loop=settings.loop,
                real_time=settings.rate_hz == 0.0,
            )
        )
        self.rate_hz = settings.rate_hz or float(profile.fps)

    def read(self) -> RgbdFrame | None:
        """The next aligned frameset."""
        return self.source.read()

    def close(self) -> None:
        """Stop the pipeline."""
        self.source.close()


class SessionLoopSource:
    """A camera test double: a recorded session's RGBD frames, looped (see module doc)."""

    TOPIC = topics.in_root(topics.RGBD)  # in the bag

    def __init__(self, settings: CameraSettings, profile: StreamProfile) -> None:
        from rgbd_camera.playback import BagPlayback, PlaybackError, PlaybackSettings
        from rgbd_camera.typestore import rgbd_typestore

        if not Path(settings.path).exists():
            raise SourceError(f"session bag {settings.path} does not exist")
        try:
            self._playback = BagPlayback(PlaybackSettings(bag=settings.path, topics=(self.TOPIC,)))
        except PlaybackError as err:
            raise SourceError(str(err)) from err
        self._msgtype = self._playback.topics[0].msgtype
        self._typestore = rgbd_typestore()
        self.rate_hz = settings.rate_hz or float(profile.fps)
        self._messages = self._playback.messages()
        self._loop = 0
        self._numbers_per_loop = 0

    def read(self) -> RgbdFrame:
        """The session's next frame (the first again after the last)."""
        from rgbd_camera import conversions as conv

        raw = next(self._messages, None)
        if raw is None:
            self._loop += 1
            self._messages = self._playback.messages()
            raw = next(self._messages, None)
            if raw is None:
                raise SourceError(f"{self.TOPIC} of the session bag holds no frame")
        try:
            frame = conv.rgbd_from_msg(self._typestore.deserialize_cdr(raw[1], self._msgtype))
        except conv.ConversionError as err:
            raise SourceError(f"frame of the session bag not usable: {err}") from err
        if self._loop == 0:
            self._numbers_per_loop = max(self._numbers_per_loop, frame.frame_number + 1)
        number = frame.frame_number + self._loop * self._numbers_per_loop
        return replace(frame, frame_number=number)

    def close(self) -> None:
        """Close the bag."""
        self._playback.close()


class SyntheticSource:
    """A camera test double: a swinging capsule with markers, one cycle pre-rendered."""

    def __init__(
        self, settings: CameraSettings, profile: StreamProfile, period_s: float = 2.0
    ) -> None:
        from rgbd_camera.synthetic import (
            EFFECT_PRESETS,
            Capsule,
            MarkerPatch,
            SyntheticCamera,
            d455_color_intrinsics,
        )

        self.rate_hz = settings.rate_hz or float(profile.fps)
        intrinsics = d455_color_intrinsics(profile.width, profile.height)
        camera = SyntheticCamera(intrinsics, EFFECT_PRESETS["easy"], seed=0)
        n = max(round(period_s * self.rate_hz), 1)
        self._frames = []
        for i in range(n):
            angle = 0.5 * np.sin(2 * np.pi * i / n)
            top = np.array([0.0, -0.15, 1.0])
            bottom = top + 0.3 * np.array([np.sin(angle), np.cos(angle), 0.0])
            arm = Capsule(top, bottom, 0.045)
            normal = np.array([0.0, 0.0, -1.0])
            markers = [
                MarkerPatch(f"m{k}", top + (bottom - top) * f + np.array([0, 0, -0.045]), normal)
                for k, f in enumerate((0.2, 0.5, 0.8))
            ]
            color, depth = camera.render([([arm], markers)], i / self.rate_hz)
            self._frames.append(RgbdFrame(0, i, color, depth, 0.001, intrinsics))
        self._count = 0

    def read(self) -> RgbdFrame:
        """The next frame of the cycle, numbered from 0."""
        frame = self._frames[self._count % len(self._frames)]
        self._count += 1
        return replace(frame, frame_number=self._count - 1)

    def close(self) -> None:
        """Nothing to release."""


def open_source(
    settings: CameraSettings, profile: StreamProfile, align: bool = True
) -> FrameSource:
    """The source named by `settings.source` (CameraError/SourceError when unusable)."""
    if settings.source == "folder":
        return FolderSource(settings)
    if settings.source == "synthetic":
        if settings.path:
            return SessionLoopSource(settings, profile)
        return SyntheticSource(settings, profile)
    return RealSenseFileOrDevice(settings, profile, align)


def stamped_now(frame: RgbdFrame, frame_id: str) -> RgbdFrame:
    """The frame stamped with the current time (ns since the epoch) in `frame_id`."""
    return replace(frame, stamp_ns=time.time_ns(), frame_id=frame_id)
