"""Intel RealSense through pyrealsense2: a live D455 or an SDK `.bag` recording (no ROS).

`RealSenseSource(settings)` starts a pyrealsense2 pipeline on a device (by
serial, or the first one) or on a `.bag` file recorded by the SDK, aligns
depth to color (`rs.align`), and `read()` returns `RgbdFrame`s: color (bgr8
or rgb8 as streamed), depth aligned to color (z16), the depth scale of the
device, the *color* stream's intrinsics and distortion (what deprojection
of aligned depth needs), the SDK frame number and the frame timestamp.
`read()` returns None at the end of a file (without loop) and raises
`CameraError` when no frame arrives in time.

`write_sdk_bag(path, frames, fps)` writes frames in the SDK's own recording
layout (a ROS 1 bag, file-format version 4, uncompressed), which
pyrealsense2's playback reads like a recording of a real camera: to feed
RealSense tools, or to test this module without a camera. The layout and
its pitfalls are described in the project's reference notes.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbd_camera.frames import CameraIntrinsics, RgbdFrame

# RealSense SDK distortion model names -> CameraIntrinsics names
SDK_DISTORTION = {
    "brown_conrady": "plumb_bob",
    "modified_brown_conrady": "plumb_bob",
    "inverse_brown_conrady": "inverse_brown_conrady",
    "none": "plumb_bob",
}


class CameraError(RuntimeError):
    """No camera, a file that is not a RealSense recording, or frames that stopped coming."""


@dataclass(frozen=True)
class RealSenseSettings:
    """Device or file, stream profile (px, Hz) and behaviour of the pipeline."""

    file: str = ""
    serial: str = ""
    width: int = 848
    height: int = 480
    fps: int = 60
    align_depth: bool = True
    loop: bool = False
    real_time: bool = True
    timeout_s: float = 2.0


class RealSenseSource:
    """RGBD frames from a RealSense pipeline."""

    def __init__(self, settings: RealSenseSettings) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError as err:  # the wheel needs libusb-1.0-0
            raise CameraError(f"pyrealsense2 cannot be imported: {err}") from err
        self._rs = rs
        self.settings = settings
        self._pipeline = rs.pipeline()
        config = rs.config()
        if settings.file:
            if not Path(settings.file).exists():
                raise CameraError(f"RealSense recording {settings.file} does not exist")
            config.enable_device_from_file(settings.file, repeat_playback=settings.loop)
        else:
            devices = rs.context().query_devices()
            if len(devices) == 0:
                raise CameraError("no RealSense device is connected")
            if settings.serial:
                config.enable_device(settings.serial)
            size, fps = (settings.width, settings.height), settings.fps
            config.enable_stream(rs.stream.depth, *size, rs.format.z16, fps)
            config.enable_stream(rs.stream.color, *size, rs.format.bgr8, fps)
        try:
            profile = self._pipeline.start(config)
        except RuntimeError as err:
            raise CameraError(f"the RealSense pipeline did not start: {err}") from err
        device = profile.get_device()
        self._playback = device.as_playback() if settings.file else None
        if self._playback is not None:
            self._playback.set_real_time(settings.real_time)
        self.depth_scale_m = float(device.first_depth_sensor().get_depth_scale())
        self._align = rs.align(rs.stream.color) if settings.align_depth else None
        color_profile = profile.get_stream(rs.stream.color).as_video_stream_profile()
        self.intrinsics = intrinsics_from_sdk(color_profile.get_intrinsics())
        encodings = {rs.format.bgr8: "bgr8", rs.format.rgb8: "rgb8"}
        if color_profile.format() not in encodings:
            self.close()
            raise CameraError(f"color format {color_profile.format()} is not bgr8 or rgb8")
        self.color_encoding = encodings[color_profile.format()]
        self.closed = False

    def read(self) -> RgbdFrame | None:
        """The next frame (depth aligned to color); None at the end of a file."""
        rs = self._rs
        timeout_ms = int(self.settings.timeout_s * 1000)
        while True:
            ok, frames = self._pipeline.try_wait_for_frames(timeout_ms)
            if ok:
                break
            if self._playback is not None and (
                self._playback.current_status() == rs.playback_status.stopped
            ):
                return None
            raise CameraError(f"no frame from the RealSense within {self.settings.timeout_s} s")
        if self._align is not None:
            frames = self._align.process(frames)
        color, depth = frames.get_color_frame(), frames.get_depth_frame()
        if not color or not depth:
            raise CameraError("a frameset without color or depth")
        stamp_ns = round(color.get_timestamp() * 1e6)  # the SDK's timestamp is in ms
        return RgbdFrame(
            stamp_ns=stamp_ns,
            frame_number=int(color.get_frame_number()),
            color=np.asanyarray(color.get_data()).copy(),
            depth=np.asanyarray(depth.get_data()).copy(),
            depth_scale_m=self.depth_scale_m,
            intrinsics=self.intrinsics,
            color_encoding=self.color_encoding,
        )

    def close(self) -> None:
        """Stop the pipeline (safe to call twice)."""
        if not getattr(self, "closed", False):
            self._pipeline.stop()
            self.closed = True


def intrinsics_from_sdk(sdk: object) -> CameraIntrinsics:
    """CameraIntrinsics of a pyrealsense2 `intrinsics` object."""
    model = str(sdk.model).split(".")[-1].lower()
    return CameraIntrinsics(
        int(sdk.width),
        int(sdk.height),
        float(sdk.fx),
        float(sdk.fy),
        float(sdk.ppx),
        float(sdk.ppy),
        SDK_DISTORTION.get(model, "plumb_bob"),
        tuple(float(c) for c in sdk.coeffs),
    )


# ----------------------------------------------------------- SDK recordings

STREAM_INFO_MSG = "uint32 fps\nstring encoding\nbool is_recommended\n"
SDK_MODEL_NAMES = {"plumb_bob": "Brown Conrady", "inverse_brown_conrady": "Inverse Brown Conrady"}


def write_sdk_bag(path: Path | str, frames: Iterable[RgbdFrame], fps: int = 60) -> int:
    """Write aligned RGBD frames as a RealSense SDK recording; returns the frame count.

    Depth is stored as the depth stream with the color intrinsics and an
    identity depth-to-color transform (it is already aligned), so
    `rs.align(rs.stream.color)` leaves it where it was.
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    path = Path(path)
    if path.exists():
        raise CameraError(f"{path} exists; choose another file")
    store = get_typestore(Stores.ROS1_NOETIC)
    store.register(get_types_from_msg(STREAM_INFO_MSG, "realsense_msgs/msg/StreamInfo"))
    t = store.types
    writer = Writer(path)  # uncompressed: the SDK refuses rosbags' LZ4 and crashes on BZ2
    writer.open()
    connections: dict[str, object] = {}

    def write(topic: str, msgtype: str, time_ns: int, msg: object) -> None:
        if topic not in connections:
            connections[topic] = writer.add_connection(topic, msgtype, typestore=store)
        writer.write(connections[topic], time_ns, store.serialize_ros1(msg, msgtype))

    def header(seq: int, stamp_ns: int) -> object:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return t["std_msgs/msg/Header"](seq, t["builtin_interfaces/msg/Time"](sec, nanosec), "0")

    def key_value(topic: str, key: str, value: str) -> None:
        write(
            topic, "diagnostic_msgs/msg/KeyValue", 1, t["diagnostic_msgs/msg/KeyValue"](key, value)
        )

    count = 0
    try:
        streams = (
            ("sensor_0", "Depth_0", "mono16", "Stereo Module"),
            ("sensor_1", "Color_0", None, "RGB Camera"),
        )
        for i, frame in enumerate(frames):
            intr = frame.intrinsics
            if i == 0:  # static description at bag time 1 ns
                write("/file_version", "std_msgs/msg/UInt32", 1, t["std_msgs/msg/UInt32"](4))
                for key, value in (
                    ("Name", "Intel RealSense D455"),
                    ("Serial Number", "0"),
                    ("Product Id", "0B5C"),
                ):
                    key_value("/device_0/info", key, value)
                for sensor, stream, depth_encoding, name in streams:
                    base = f"/device_0/{sensor}"
                    key_value(f"{base}/info", "Name", name)
                    option = "Depth_Units" if depth_encoding else "Frames_Queue_Size"
                    value = float(frame.depth_scale_m) if depth_encoding else 16.0
                    write(
                        f"{base}/option/{option}/value",
                        "std_msgs/msg/Float32",
                        1,
                        t["std_msgs/msg/Float32"](value),
                    )
                    write(
                        f"{base}/option/{option}/description",
                        "std_msgs/msg/String",
                        1,
                        t["std_msgs/msg/String"](option.replace("_", " ")),
                    )
                    encoding = depth_encoding or frame.color_encoding
                    write(
                        f"{base}/{stream}/info",
                        "realsense_msgs/msg/StreamInfo",
                        1,
                        t["realsense_msgs/msg/StreamInfo"](fps, encoding, True),
                    )
                    info = t["sensor_msgs/msg/CameraInfo"](
                        header(0, 0),
                        intr.height,
                        intr.width,
                        SDK_MODEL_NAMES.get(intr.distortion_model, "Brown Conrady"),
                        np.array(
                            intr.distortion_coeffs[:5]
                            + (0.0,) * (5 - len(intr.distortion_coeffs[:5])),
                            dtype=np.float64,
                        ),
                        intr.matrix.reshape(-1),
                        np.eye(3).reshape(-1),
                        np.hstack([intr.matrix, np.zeros((3, 1))]).reshape(-1),
                        0,
                        0,
                        t["sensor_msgs/msg/RegionOfInterest"](0, 0, 0, 0, False),
                    )
                    write(
                        f"{base}/{stream}/info/camera_info", "sensor_msgs/msg/CameraInfo", 1, info
                    )
                    identity = t["geometry_msgs/msg/Transform"](
                        t["geometry_msgs/msg/Vector3"](0.0, 0.0, 0.0),
                        t["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0),
                    )
                    write(f"{base}/{stream}/tf/0", "geometry_msgs/msg/Transform", 1, identity)
            time_ns = 2 + round(i * 1e9 / fps)
            stamp_ns = round(i * 1e9 / fps) + 1_000_000_000
            for sensor, stream, depth_encoding, _ in streams:
                image = frame.depth if depth_encoding else frame.color
                encoding = depth_encoding or frame.color_encoding
                step = image.shape[1] * image.itemsize * (image.shape[2] if image.ndim == 3 else 1)
                msg = t["sensor_msgs/msg/Image"](
                    header(frame.frame_number, stamp_ns),
                    image.shape[0],
                    image.shape[1],
                    encoding,
                    0,
                    step,
                    np.ascontiguousarray(image).view(np.uint8).reshape(-1),
                )
                write(
                    f"/device_0/{sensor}/{stream}/image/data", "sensor_msgs/msg/Image", time_ns, msg
                )
            count += 1
    finally:
        writer.close()
    return count
