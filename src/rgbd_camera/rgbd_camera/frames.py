"""Plain-numpy containers exchanged by the cores, nodes and offline tools.

Conventions used across all packages:

- Time stamps are integer nanoseconds (`stamp_ns`) of the ROS clock.
- Pixels follow OpenCV: `u` to the right, `v` down, integer coordinates at
  pixel centres. Pixel arrays have shape `(n, 2)` as `[u, v]`.
- 3D points are in metres in the color camera's optical frame (x right,
  y down, z forward), shape `(n, 3)`.
- Images are `(height, width)` or `(height, width, channels)` arrays, row 0
  at the top.
- Missing values are NaN, never a sentinel number.

These containers carry no ROS types: `rgbd_camera.conversions` turns them into
messages and back, for rclpy and rosbags messages alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Marker status codes (the STATUS_* constants of rgbd_msgs/Marker).
MARKER_LOST = 0
MARKER_DETECTED = 1
MARKER_PREDICTED = 2
MARKER_MODEL_CORRECTED = 3
# Statuses whose positions are measurements of this frame (a blob), not model
# estimates or predictions: what the musculoskeletal IK takes by default.
MEASURED_MARKER_STATUS = (MARKER_DETECTED,)


class FrameError(ValueError):
    """A container was built from inconsistent arrays (shape, dtype, length)."""


def _check_shape(name: str, array: np.ndarray, shape: tuple[int | None, ...]) -> None:
    if array.ndim != len(shape) or any(
        expected is not None and got != expected
        for got, expected in zip(array.shape, shape, strict=True)
    ):
        expected_text = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise FrameError(f"{name} has shape {array.shape}; expected {expected_text}")


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics and lens distortion of one camera stream (pixels).

    `distortion_model` is the ROS CameraInfo name (e.g. `plumb_bob`,
    `rational_polynomial`) or a RealSense SDK name (`inverse_brown_conrady`);
    `distortion_coeffs` are its coefficients in that model's order
    (`k1, k2, p1, p2, k3` for Brown-Conrady variants).
    """

    width: int
    height: int
    fx: float
    fy: float
    ppx: float
    ppy: float
    distortion_model: str = "plumb_bob"
    distortion_coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise FrameError(f"image size {self.width}x{self.height} must be positive")
        for name in ("fx", "fy"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise FrameError(f"{name} = {value}; expected a positive focal length in pixels")
        for name in ("ppx", "ppy"):
            if not math.isfinite(getattr(self, name)):
                raise FrameError(f"{name} = {getattr(self, name)} is not finite")
        object.__setattr__(
            self, "distortion_coeffs", tuple(float(c) for c in self.distortion_coeffs)
        )

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K = [[fx, 0, ppx], [0, fy, ppy], [0, 0, 1]]."""
        return np.array(
            [[self.fx, 0.0, self.ppx], [0.0, self.fy, self.ppy], [0.0, 0.0, 1.0]], dtype=np.float64
        )


@dataclass(frozen=True)
class RgbdFrame:
    """One color frame and the depth aligned to it.

    color: (height, width, 3) uint8 in `color_encoding` channel order (bgr8 or rgb8).
    depth: (height, width) uint16; metres = depth * depth_scale_m; 0 = no depth.
    """

    stamp_ns: int
    frame_number: int
    color: np.ndarray
    depth: np.ndarray
    depth_scale_m: float
    intrinsics: CameraIntrinsics
    frame_id: str = "camera_color_optical_frame"
    color_encoding: str = "bgr8"

    def __post_init__(self) -> None:
        _check_shape("color", self.color, (self.intrinsics.height, self.intrinsics.width, 3))
        _check_shape("depth", self.depth, (self.intrinsics.height, self.intrinsics.width))
        if self.color.dtype != np.uint8:
            raise FrameError(f"color has dtype {self.color.dtype}; expected uint8")
        if self.depth.dtype != np.uint16:
            raise FrameError(f"depth has dtype {self.depth.dtype}; expected uint16")
        if self.color_encoding not in ("bgr8", "rgb8"):
            raise FrameError(f"color_encoding {self.color_encoding!r}; expected bgr8 or rgb8")
        if not (math.isfinite(self.depth_scale_m) and 0 < self.depth_scale_m < 1):
            raise FrameError(
                f"depth_scale_m = {self.depth_scale_m}; expected metres per unit in (0, 1),"
                " e.g. 0.001 for a RealSense D455"
            )
        if self.frame_number < 0:
            raise FrameError(f"frame_number = {self.frame_number} must be >= 0")

    @property
    def color_bgr(self) -> np.ndarray:
        """The color image in bgr8 channel order (a view; OpenCV's order)."""
        return self.color if self.color_encoding == "bgr8" else self.color[..., ::-1]


@dataclass(frozen=True)
class LabelledMarkers:
    """Labelled markers of one camera frame.

    pixels: (n, 2) float64 [u, v]; positions_m: (n, 3) float64 in the optical
    frame `frame_id`; status: (n,) uint8 (MARKER_* above);
    confidence: (n,) float32 in [0, 1] or NaN.
    """

    stamp_ns: int
    frame_number: int
    names: tuple[str, ...]
    pixels: np.ndarray
    positions_m: np.ndarray
    status: np.ndarray
    confidence: np.ndarray
    frame_id: str = "camera_color_optical_frame"

    def __post_init__(self) -> None:
        n = len(self.names)
        _check_shape("pixels", self.pixels, (n, 2))
        _check_shape("positions_m", self.positions_m, (n, 3))
        _check_shape("status", self.status, (n,))
        _check_shape("confidence", self.confidence, (n,))


@dataclass(frozen=True)
class JointSample:
    """Named joint values of one instant; any array may be empty (not given).

    position in rad or m, velocity per second, effort in N m or N.
    """

    stamp_ns: int
    names: tuple[str, ...]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    frame_id: str = ""

    def __post_init__(self) -> None:
        n = len(self.names)
        for field in ("position", "velocity", "effort"):
            array = getattr(self, field)
            if array.ndim != 1 or array.shape[0] not in (0, n):
                raise FrameError(
                    f"{field} has shape {array.shape}; expected ({n},) or empty for {n} names"
                )


@dataclass(frozen=True)
class Wrench:
    """A force/torque sample in the sensor frame `frame_id`.

    force_n: (3,) newtons; torque_nm: (3,) newton-metres about the frame origin.
    """

    stamp_ns: int
    force_n: np.ndarray
    torque_nm: np.ndarray
    frame_id: str = "pedal_sensor"

    def __post_init__(self) -> None:
        _check_shape("force_n", self.force_n, (3,))
        _check_shape("torque_nm", self.torque_nm, (3,))


@dataclass(frozen=True)
class EmgBlock:
    """Consecutive raw EMG samples of all channels.

    samples_v: (n_channels, n_samples) float64 volts; sample i of the block was
    taken at stamp_ns + i / sample_rate_hz seconds.
    """

    stamp_ns: int
    sample_rate_hz: float
    channel_names: tuple[str, ...]
    samples_v: np.ndarray
    frame_id: str = ""

    def __post_init__(self) -> None:
        _check_shape("samples_v", self.samples_v, (len(self.channel_names), None))
        if not (math.isfinite(self.sample_rate_hz) and self.sample_rate_hz > 0):
            raise FrameError(f"sample_rate_hz = {self.sample_rate_hz}; expected a positive rate")


def _check_lengths(owner: str, names: tuple[str, ...], **arrays: np.ndarray) -> None:
    for field, array in arrays.items():
        if array.shape != (len(names),):
            raise FrameError(
                f"{owner}.{field} has shape {array.shape}; expected ({len(names)},) for its names"
            )


@dataclass(frozen=True)
class KinematicsSample:
    """Generalized coordinates of one camera frame: q (rad or m), qdot, qddot (per s, s^2)."""

    stamp_ns: int
    frame_number: int
    names: tuple[str, ...]
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    frame_id: str = ""

    def __post_init__(self) -> None:
        _check_lengths("KinematicsSample", self.names, q=self.q, qdot=self.qdot, qddot=self.qddot)


@dataclass(frozen=True)
class TorqueSample:
    """Generalized forces of one camera frame: effort and residual (N m or N)."""

    stamp_ns: int
    frame_number: int
    names: tuple[str, ...]
    effort: np.ndarray
    residual: np.ndarray
    frame_id: str = ""

    def __post_init__(self) -> None:
        _check_lengths("TorqueSample", self.names, effort=self.effort, residual=self.residual)


@dataclass(frozen=True)
class MuscleSample:
    """Static-optimization output of one camera frame.

    activation (n_muscles,) in [0, 1]; force_n (n_muscles,) N; residual
    (n_dofs,) N m or N for `dof_names`; status: rgbd_msgs/MuscleForces STATUS_*.
    """

    stamp_ns: int
    frame_number: int
    names: tuple[str, ...]
    activation: np.ndarray
    force_n: np.ndarray
    dof_names: tuple[str, ...]
    residual: np.ndarray
    status: int
    cost: float
    iterations: int
    frame_id: str = ""

    def __post_init__(self) -> None:
        _check_lengths("MuscleSample", self.names, activation=self.activation, force_n=self.force_n)
        _check_lengths("MuscleSample", self.dof_names, residual=self.residual)


@dataclass(frozen=True)
class ActivationSample:
    """Processed, normalized EMG of named muscles or channels at one instant, in [0, 1]."""

    stamp_ns: int
    names: tuple[str, ...]
    activation: np.ndarray
    frame_id: str = ""

    def __post_init__(self) -> None:
        _check_lengths("ActivationSample", self.names, activation=self.activation)


@dataclass(frozen=True)
class StageTiming:
    """Per-stage durations (ms) of one processed frame, in pipeline order."""

    stamp_ns: int
    frame_number: int
    stages: tuple[str, ...]
    duration_ms: np.ndarray
    frame_id: str = ""

    def __post_init__(self) -> None:
        _check_lengths("StageTiming", self.stages, duration_ms=self.duration_ms)
