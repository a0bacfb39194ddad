"""Conversions between the numpy containers of `rgbd_camera.frames` and messages.

The one place where arrays become ROS messages and back, used by every node and
every offline tool. It works on two kinds of message objects with the same
field names:

- rclpy-generated classes (`sensor_msgs.msg.Image`, ...) — `RclpyBackend`;
- `rosbags` typestore classes (bag reading/writing without ROS) —
  `RosbagsBackend(typestore)`.

Readers (`*_from_msg`) accept either kind: they only read fields.
Writers (`*_to_msg`) take a backend that builds the message objects.
`*_from_cdr` / `*_to_cdr` read and write the serialized (CDR) bytes of the
live graph's busiest messages straight from and to the arrays, with no message
objects (a node publishes and subscribes the bytes; rclpy's conversions were
most of what those messages cost): tested byte for byte against rosbags'
serializer and decoded by rclpy's.
Every failure raises `ConversionError` saying what was expected and received.

Image layout: row-major, `step` bytes per row, `is_bigendian` for the byte
order of multi-byte pixels. Readers return a view of the message buffer when
no byte swap or de-padding is needed (`copy=True` for an independent array).
"""

from __future__ import annotations

import array
import importlib
import sys
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any, Protocol

import numpy as np

from rgbd_camera.frames import (
    ActivationSample,
    CameraIntrinsics,
    EmgBlock,
    FrameError,
    JointSample,
    KinematicsSample,
    LabelledMarkers,
    MuscleSample,
    RgbdFrame,
    StageTiming,
    TorqueSample,
    Wrench,
)

_NATIVE_BIG_ENDIAN = sys.byteorder == "big"

# encoding -> (numpy dtype, channels). The first five are what writers produce.
IMAGE_ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "bgr8": (np.dtype(np.uint8), 3),
    "rgb8": (np.dtype(np.uint8), 3),
    "mono8": (np.dtype(np.uint8), 1),
    "16UC1": (np.dtype(np.uint16), 1),
    "32FC1": (np.dtype(np.float32), 1),
    # read-only aliases with the same memory layout
    "8UC1": (np.dtype(np.uint8), 1),
    "8UC3": (np.dtype(np.uint8), 3),
    "mono16": (np.dtype(np.uint16), 1),
}
COLOR_ENCODINGS = ("bgr8", "rgb8")
DEPTH_ENCODINGS = ("16UC1", "mono16")


class ConversionError(ValueError):
    """A message or array could not be converted (wrong encoding, size, field)."""


class MessageBackend(Protocol):
    """Builds message objects of one message library."""

    def new(self, type_name: str, **fields: Any) -> Any:
        """Instantiate `type_name` (e.g. `sensor_msgs/msg/Image`) with all its fields."""

    def uint8_sequence(self, data: np.ndarray) -> Any:
        """Value for a `uint8[]` field from a contiguous uint8 array."""

    def float64_sequence(self, values: np.ndarray) -> Any:
        """Value for a `float64[]` field."""


class RclpyBackend:
    """Builds rclpy-generated message objects (needs the ROS environment sourced)."""

    def __init__(self) -> None:
        self._classes: dict[str, type] = {}

    def message_class(self, type_name: str) -> type:
        """The generated class of `pkg/msg/Name`, imported once."""
        cls = self._classes.get(type_name)
        if cls is None:
            package, kind, name = _split_type_name(type_name)
            try:
                module = importlib.import_module(f"{package}.{kind}")
                cls = getattr(module, name)
            except (ImportError, AttributeError) as err:
                raise ConversionError(
                    f"message type {type_name} is not importable; is the workspace built and"
                    " its environment sourced (source env.sh)?"
                ) from err
            self._classes[type_name] = cls
        return cls

    def new(self, type_name: str, **fields: Any) -> Any:
        """Instantiate an rclpy message class with keyword fields."""
        return self.message_class(type_name)(**fields)

    def uint8_sequence(self, data: np.ndarray) -> array.array:
        """`array.array('B')` sharing no memory with `data` (fast bulk copy)."""
        return array.array("B", data.tobytes())

    def float64_sequence(self, values: np.ndarray) -> array.array:
        """`array.array('d')` built by one bulk copy."""
        return array.array("d", np.ascontiguousarray(values, dtype=np.float64).tobytes())


class RosbagsBackend:
    """Builds `rosbags` message objects of a typestore (see `rgbd_camera.typestore`)."""

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore

    def new(self, type_name: str, **fields: Any) -> Any:
        """Instantiate a typestore dataclass; every field must be given."""
        try:
            cls = self.typestore.types[type_name]
        except KeyError as err:
            raise ConversionError(
                f"message type {type_name} is not in the typestore; build it with"
                " rgbd_camera.typestore.rgbd_typestore()"
            ) from err
        return cls(**fields)

    def uint8_sequence(self, data: np.ndarray) -> np.ndarray:
        """rosbags stores `uint8[]` as a uint8 numpy array."""
        return np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)

    def float64_sequence(self, values: np.ndarray) -> np.ndarray:
        """rosbags stores `float64[]` as a float64 numpy array."""
        return np.ascontiguousarray(values, dtype=np.float64).reshape(-1)


def _split_type_name(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] not in ("msg", "srv"):
        raise ConversionError(f"type name {type_name!r}; expected 'package/msg/Name'")
    return parts[0], parts[1], parts[2]


# ----------------------------------------------------------------- headers


def stamp_from_msg(msg: Any) -> int:
    """Nanoseconds of a message's `header.stamp`."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_to_msg(stamp_ns: int, frame_id: str, backend: MessageBackend) -> Any:
    """A `std_msgs/Header` for `stamp_ns` nanoseconds (>= 0, fits int32 seconds)."""
    stamp_ns = int(stamp_ns)
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    if not 0 <= sec < 2**31:
        raise ConversionError(f"stamp {stamp_ns} ns is outside the ROS time range [0, 2^31) s")
    stamp = backend.new("builtin_interfaces/msg/Time", sec=sec, nanosec=nanosec)
    return backend.new("std_msgs/msg/Header", stamp=stamp, frame_id=frame_id)


# ------------------------------------------------------------------ images


def image_to_msg(
    image: np.ndarray,
    encoding: str,
    backend: MessageBackend,
    *,
    stamp_ns: int = 0,
    frame_id: str = "",
) -> Any:
    """A `sensor_msgs/Image` holding `image` (H x W, or H x W x 3 for bgr8/rgb8).

    The dtype must match the encoding (uint8 for bgr8/rgb8/mono8, uint16 for
    16UC1, float32 for 32FC1). Rows are written without padding, in native
    byte order (`is_bigendian` set to match).
    """
    if encoding not in IMAGE_ENCODINGS or encoding in ("8UC1", "8UC3", "mono16"):
        raise ConversionError(
            f"cannot write encoding {encoding!r}; expected one of bgr8, rgb8, mono8, 16UC1, 32FC1"
        )
    dtype, channels = IMAGE_ENCODINGS[encoding]
    expected_ndim = 3 if channels > 1 else 2
    if image.ndim != expected_ndim or (channels > 1 and image.shape[2] != channels):
        layout = "(height, width, 3)" if channels > 1 else "(height, width)"
        raise ConversionError(f"{encoding} image has shape {image.shape}; expected {layout}")
    if image.dtype != dtype:
        raise ConversionError(f"{encoding} image has dtype {image.dtype}; expected {dtype}")
    height, width = image.shape[:2]
    contiguous = np.ascontiguousarray(image)
    return backend.new(
        "sensor_msgs/msg/Image",
        header=header_to_msg(stamp_ns, frame_id, backend),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=int(_NATIVE_BIG_ENDIAN and dtype.itemsize > 1),
        step=width * channels * dtype.itemsize,
        data=backend.uint8_sequence(contiguous.view(np.uint8).reshape(-1)),
    )


def image_from_msg(
    msg: Any, *, encodings: Sequence[str] | None = None, copy: bool = False
) -> np.ndarray:
    """The pixels of a `sensor_msgs/Image` as (H, W) or (H, W, 3) native-order array.

    `encodings` restricts the accepted encodings (e.g. `DEPTH_ENCODINGS`).
    Raises `ConversionError` for an unknown encoding, a step shorter than a
    row, or a data length other than step * height.
    """
    encoding = msg.encoding
    if encoding not in IMAGE_ENCODINGS or (encodings is not None and encoding not in encodings):
        allowed = ", ".join(encodings if encodings is not None else IMAGE_ENCODINGS)
        raise ConversionError(f"image encoding {encoding!r} is not supported; expected {allowed}")
    dtype, channels = IMAGE_ENCODINGS[encoding]
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise ConversionError(
            f"{encoding} image step is {step} bytes; a {width}-pixel row needs {row_bytes}"
        )
    buffer = np.frombuffer(msg.data, dtype=np.uint8)
    if buffer.size != step * height:
        raise ConversionError(
            f"{encoding} image of {height}x{width} with step {step} needs {step * height} bytes;"
            f" received {buffer.size}"
        )
    rows = buffer.reshape(height, step)[:, :row_bytes]
    swapped = bool(msg.is_bigendian) != _NATIVE_BIG_ENDIAN and dtype.itemsize > 1
    stored = dtype.newbyteorder(">" if msg.is_bigendian else "<") if dtype.itemsize > 1 else dtype
    if not rows.flags.c_contiguous:
        rows = np.ascontiguousarray(rows)
    pixels = rows.view(stored).reshape(
        (height, width, channels) if channels > 1 else (height, width)
    )
    if swapped:
        return pixels.astype(dtype)
    if copy:
        return pixels.astype(dtype, copy=True)
    return pixels.view(dtype)


# ------------------------------------------------------------- camera info


def camera_info_to_msg(
    intrinsics: CameraIntrinsics, backend: MessageBackend, *, stamp_ns: int = 0, frame_id: str = ""
) -> Any:
    """A `sensor_msgs/CameraInfo` with K, P (no rectification: R = I) and distortion."""
    k = intrinsics.matrix
    p = np.zeros((3, 4))
    p[:, :3] = k
    roi = backend.new(
        "sensor_msgs/msg/RegionOfInterest",
        x_offset=0,
        y_offset=0,
        height=0,
        width=0,
        do_rectify=False,
    )
    return backend.new(
        "sensor_msgs/msg/CameraInfo",
        header=header_to_msg(stamp_ns, frame_id, backend),
        height=intrinsics.height,
        width=intrinsics.width,
        distortion_model=intrinsics.distortion_model,
        d=backend.float64_sequence(np.asarray(intrinsics.distortion_coeffs, dtype=np.float64)),
        k=k.reshape(-1),
        r=np.eye(3).reshape(-1),
        p=p.reshape(-1),
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def intrinsics_from_camera_info(msg: Any) -> CameraIntrinsics:
    """`CameraIntrinsics` from a `sensor_msgs/CameraInfo` (reads K, size, D)."""
    k = np.asarray(msg.k, dtype=np.float64).reshape(-1)
    if k.size != 9:
        raise ConversionError(f"CameraInfo.k has {k.size} values; expected 9")
    if k[1] != 0.0 or k[3] != 0.0 or k[6] != 0.0 or k[7] != 0.0 or k[8] != 1.0:
        raise ConversionError(
            f"CameraInfo.k = {k.tolist()} is not a pinhole matrix [fx 0 ppx; 0 fy ppy; 0 0 1]"
        )
    try:
        return CameraIntrinsics(
            width=int(msg.width),
            height=int(msg.height),
            fx=float(k[0]),
            fy=float(k[4]),
            ppx=float(k[2]),
            ppy=float(k[5]),
            distortion_model=str(msg.distortion_model),
            distortion_coeffs=tuple(float(c) for c in msg.d),
        )
    except FrameError as err:
        raise ConversionError(f"invalid CameraInfo: {err}") from err


# -------------------------------------------------------------------- RGBD


def rgbd_to_msg(frame: RgbdFrame, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/RGBD` message of one frame (color, aligned depth, color intrinsics)."""
    stamp, frame_id = frame.stamp_ns, frame.frame_id
    return backend.new(
        "rgbd_msgs/msg/RGBD",
        header=header_to_msg(stamp, frame_id, backend),
        frame_number=int(frame.frame_number),
        color=image_to_msg(
            frame.color, frame.color_encoding, backend, stamp_ns=stamp, frame_id=frame_id
        ),
        depth=image_to_msg(frame.depth, "16UC1", backend, stamp_ns=stamp, frame_id=frame_id),
        depth_scale=float(frame.depth_scale_m),
        camera_info=camera_info_to_msg(
            frame.intrinsics, backend, stamp_ns=stamp, frame_id=frame_id
        ),
    )


class _CdrReader:
    """Sequential reads of CDR (XCDR1) data: alignment counted from the data's start."""

    def __init__(self, cdr: bytes) -> None:
        if len(cdr) < 4:
            raise ConversionError(f"{len(cdr)} bytes cannot be a CDR message")
        self.cdr, self.position = memoryview(cdr), 4
        self.order = "little" if cdr[1] == 1 else "big"

    def _take(self, size: int, align: int) -> memoryview:
        if size == 0:  # an empty sequence's items: no alignment either
            return self.cdr[self.position : self.position]
        start = 4 + -(-(self.position - 4) // align) * align
        if start + size > len(self.cdr):
            raise ConversionError(f"{len(self.cdr)} bytes end within the message (at {start})")
        self.position = start + size
        return self.cdr[start : start + size]

    def uint(self, size: int) -> int:
        return int.from_bytes(self._take(size, size), self.order)

    def string(self) -> str:
        return bytes(self._take(self.uint(4), 1)).rstrip(b"\0").decode("utf-8", "replace")

    def header(self) -> tuple[int, str]:
        sec, nanosec = self.uint(4), self.uint(4)
        return sec * 1_000_000_000 + nanosec, self.string()

    def floats(self, count: int, size: int) -> np.ndarray:
        """`count` consecutive float64 (size 8) or float32 (size 4) values."""
        kind = ("<" if self.order == "little" else ">") + f"f{size}"
        return np.frombuffer(self._take(count * size, size), kind)

    def sequence_length(self, item_bytes: int) -> int:
        """The length of a sequence, checked against the bytes left."""
        count = self.uint(4)
        if count * item_bytes > len(self.cdr) - self.position:
            raise ConversionError(f"a sequence of {count} items in {len(self.cdr)} bytes")
        return count

    def image(self) -> SimpleNamespace:
        """A sensor_msgs/Image's fields (`image_from_msg` reads them); data a view, no copy."""
        self.header()
        height, width = self.uint(4), self.uint(4)
        encoding = self.string()
        is_bigendian = self.uint(1)
        step = self.uint(4)
        data = self._take(self.sequence_length(1), 1)
        return SimpleNamespace(
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=is_bigendian,
            step=step,
            data=data,
        )

    def camera_info(self) -> SimpleNamespace:
        """The fields of a sensor_msgs/CameraInfo that `intrinsics_from_camera_info` reads
        (the rest of the message is left unread)."""
        self.header()
        height, width = self.uint(4), self.uint(4)
        distortion_model = self.string()
        d = self.floats(self.sequence_length(8), 8)
        k = self.floats(9, 8)
        return SimpleNamespace(
            height=height, width=width, distortion_model=distortion_model, d=d, k=k
        )


class CdrWriter:
    """Sequential writes of little-endian CDR (XCDR1) data, aligned from the data's start:
    for a message built faster from arrays than from message objects (`data()` the bytes,
    encapsulation header included; publish them as a serialized message)."""

    def __init__(self) -> None:
        self.buffer = bytearray(b"\x00\x01\x00\x00")

    def _align(self, size: int) -> None:
        self.buffer += bytes(-(len(self.buffer) - 4) % size)

    def uint32(self, value: int) -> None:
        self._align(4)
        self.buffer += int(value).to_bytes(4, "little")

    def int32(self, value: int) -> None:
        self._align(4)
        self.buffer += int(value).to_bytes(4, "little", signed=True)

    def uint64(self, value: int) -> None:
        self._align(8)
        self.buffer += int(value).to_bytes(8, "little")

    def boolean(self, value: bool) -> None:
        self.buffer += b"\x01" if value else b"\x00"

    def uint8(self, value: int) -> None:
        self.buffer += int(value).to_bytes(1, "little")

    def string(self, text: str) -> None:
        data = text.encode("utf-8") + b"\x00"
        self.uint32(len(data))
        self.buffer += data

    def float64s(self, values: np.ndarray) -> None:
        """Consecutive float64 (a fixed-size group such as a point, or a sequence's items;
        none: no alignment either)."""
        data = np.ascontiguousarray(values, dtype="<f8").tobytes()
        if data:
            self._align(8)
            self.buffer += data

    def float32s(self, values: np.ndarray) -> None:
        data = np.ascontiguousarray(values, dtype="<f4").tobytes()
        if data:
            self._align(4)
            self.buffer += data

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.int32(sec)
        self.uint32(nanosec)
        self.string(frame_id)

    def strings(self, texts: Sequence[str]) -> None:
        """A string[] field."""
        self.uint32(len(texts))
        for text in texts:
            self.string(text)

    def float64_sequence(self, values: np.ndarray) -> None:
        """A float64[] field."""
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        self.uint32(values.size)
        self.float64s(values)

    def stamped(
        self, stamp_ns: int, frame_id: str, frame_number: int, names: Sequence[str]
    ) -> None:
        """The header, uint64 frame_number and string[] name that rgbd_msgs outputs begin with."""
        self.header(stamp_ns, frame_id)
        self.uint64(frame_number)
        self.strings(names)

    def data(self) -> bytes:
        return bytes(self.buffer)


def stamp_and_number_from_cdr(cdr: bytes) -> tuple[int, int]:
    """(stamp ns, frame number) of the serialized bytes of a message that begins with a
    std_msgs/Header and a uint64 frame number (rgbd_msgs RGBD, MarkerArray), the rest left
    undecoded."""
    reader = _CdrReader(cdr)
    stamp_ns, _ = reader.header()
    return stamp_ns, reader.uint(8)


def markers_from_cdr(cdr: bytes) -> LabelledMarkers:
    """`markers_from_msg` of serialized rgbd_msgs/MarkerArray bytes, read straight from them
    (no message objects: a third of the time of deserializing with rclpy first)."""
    reader = _CdrReader(cdr)
    stamp_ns, frame_id = reader.header()
    number = reader.uint(8)
    count = reader.uint(4)
    if count > len(cdr):
        raise ConversionError(f"{count} markers in {len(cdr)} bytes")
    names, values, status, confidence = [], np.empty((count, 5)), [], []
    for i in range(count):
        names.append(reader.string())
        values[i] = reader.floats(5, 8)  # u, v, then the position's x, y, z
        status.append(reader.uint(1))
        confidence.append(reader.floats(1, 4)[0])
    return LabelledMarkers(
        stamp_ns=stamp_ns,
        frame_number=number,
        names=tuple(names),
        pixels=values[:, :2],
        positions_m=values[:, 2:],
        status=np.array(status, dtype=np.uint8),
        confidence=np.array(confidence, dtype=np.float32),
        frame_id=frame_id,
    )


def rgbd_color_from_cdr(cdr: bytes) -> tuple[int, int, str, np.ndarray, str]:
    """(stamp ns, frame number, frame id, color pixels (H, W, 3) uint8, color encoding) of
    serialized rgbd_msgs/RGBD bytes, the depth and camera info left undecoded: what a
    viewer needs of a frame, a view on `cdr` (no copy)."""
    reader = _CdrReader(cdr)
    stamp_ns, frame_id = reader.header()
    number = reader.uint(8)
    color = reader.image()
    pixels = image_from_msg(color, encodings=COLOR_ENCODINGS)
    return stamp_ns, number, frame_id, pixels, color.encoding


def rgbd_from_cdr(cdr: bytes) -> RgbdFrame:
    """`rgbd_from_msg` of serialized rgbd_msgs/RGBD bytes, read straight from them: the
    images are read-only views on `cdr` (rclpy's deserialization of a 2 MB frame took
    2.6 ms, most of the tracker node's input cost; this takes ~0.05 ms)."""
    reader = _CdrReader(cdr)
    stamp_ns, frame_id = reader.header()
    number = reader.uint(8)
    color, depth = reader.image(), reader.image()
    depth_scale = float(reader.floats(1, 8)[0])
    info = reader.camera_info()
    return _rgbd_frame(stamp_ns, frame_id, number, color, depth, depth_scale, info, copy=False)


def rgbd_from_msg(msg: Any, *, copy: bool = False) -> RgbdFrame:
    """An `RgbdFrame` from an `rgbd_msgs/RGBD` message; checks sizes and encodings."""
    return _rgbd_frame(
        stamp_from_msg(msg),
        str(msg.header.frame_id),
        int(msg.frame_number),
        msg.color,
        msg.depth,
        float(msg.depth_scale),
        msg.camera_info,
        copy=copy,
    )


def _rgbd_frame(
    stamp_ns: int,
    frame_id: str,
    frame_number: int,
    color_msg: Any,
    depth_msg: Any,
    depth_scale_m: float,
    info_msg: Any,
    *,
    copy: bool,
) -> RgbdFrame:
    """The checked frame of an RGBD message's parts (message objects or CDR fields)."""
    intrinsics = intrinsics_from_camera_info(info_msg)
    color = image_from_msg(color_msg, encodings=COLOR_ENCODINGS, copy=copy)
    depth = image_from_msg(depth_msg, encodings=DEPTH_ENCODINGS, copy=copy)
    if color.shape[:2] != depth.shape:
        raise ConversionError(
            f"depth is {depth.shape}, color is {color.shape[:2]}; expected the same size"
            " (depth aligned to color)"
        )
    try:
        return RgbdFrame(
            stamp_ns=stamp_ns,
            frame_number=frame_number,
            color=color,
            depth=depth,
            depth_scale_m=depth_scale_m,
            intrinsics=intrinsics,
            frame_id=frame_id,
            color_encoding=str(color_msg.encoding),
        )
    except FrameError as err:
        raise ConversionError(f"invalid RGBD message: {err}") from err


# ----------------------------------------------------------------- markers


def markers_to_msg(markers: LabelledMarkers, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/MarkerArray` from labelled markers."""
    items = []
    for i, name in enumerate(markers.names):
        x, y, z = (float(c) for c in markers.positions_m[i])
        items.append(
            backend.new(
                "rgbd_msgs/msg/Marker",
                name=name,
                u=float(markers.pixels[i, 0]),
                v=float(markers.pixels[i, 1]),
                position=backend.new("geometry_msgs/msg/Point", x=x, y=y, z=z),
                status=int(markers.status[i]),
                confidence=float(markers.confidence[i]),
            )
        )
    return backend.new(
        "rgbd_msgs/msg/MarkerArray",
        header=header_to_msg(markers.stamp_ns, markers.frame_id, backend),
        frame_number=int(markers.frame_number),
        markers=items,
    )


def markers_to_cdr(markers: LabelledMarkers) -> bytes:
    """The serialized rgbd_msgs/MarkerArray of `markers_to_msg`, written straight from the
    arrays (publish the bytes): a fifth of the cost of building the message objects and
    having rclpy convert them (measured in the tracker node)."""
    cdr = CdrWriter()
    cdr.header(markers.stamp_ns, markers.frame_id)
    cdr.uint64(markers.frame_number)
    cdr.uint32(len(markers.names))
    values = np.column_stack([markers.pixels, markers.positions_m]).astype("<f8")
    for i, name in enumerate(markers.names):
        cdr.string(name)
        cdr.float64s(values[i])  # u, v, then the position's x, y, z
        cdr.uint8(markers.status[i])
        cdr.float32s(markers.confidence[i : i + 1])
    return cdr.data()


def markers_from_msg(msg: Any) -> LabelledMarkers:
    """`LabelledMarkers` from an `rgbd_msgs/MarkerArray` (an empty array is valid)."""
    items = list(msg.markers)
    return LabelledMarkers(
        stamp_ns=stamp_from_msg(msg),
        frame_number=int(msg.frame_number),
        names=tuple(str(m.name) for m in items),
        pixels=np.array([(m.u, m.v) for m in items], dtype=np.float64).reshape(-1, 2),
        positions_m=np.array(
            [(m.position.x, m.position.y, m.position.z) for m in items], dtype=np.float64
        ).reshape(-1, 3),
        status=np.array([m.status for m in items], dtype=np.uint8),
        confidence=np.array([m.confidence for m in items], dtype=np.float32),
        frame_id=str(msg.header.frame_id),
    )


# ------------------------------------------------------------ joint states


def joint_state_to_msg(sample: JointSample, backend: MessageBackend) -> Any:
    """A `sensor_msgs/JointState` (position, velocity, effort; empty arrays allowed)."""
    return backend.new(
        "sensor_msgs/msg/JointState",
        header=header_to_msg(sample.stamp_ns, sample.frame_id, backend),
        name=list(sample.names),
        position=backend.float64_sequence(sample.position),
        velocity=backend.float64_sequence(sample.velocity),
        effort=backend.float64_sequence(sample.effort),
    )


def joint_state_to_cdr(sample: JointSample) -> bytes:
    """The serialized `joint_state_to_msg`, written straight from the arrays."""
    cdr = CdrWriter()
    cdr.header(sample.stamp_ns, sample.frame_id)
    cdr.strings(sample.names)
    for values in (sample.position, sample.velocity, sample.effort):
        cdr.float64_sequence(values)
    return cdr.data()


def joint_state_from_msg(msg: Any) -> JointSample:
    """A `JointSample` from a `sensor_msgs/JointState`; array lengths are checked."""
    try:
        return JointSample(
            stamp_ns=stamp_from_msg(msg),
            names=tuple(str(n) for n in msg.name),
            position=np.array(msg.position, dtype=np.float64),
            velocity=np.array(msg.velocity, dtype=np.float64),
            effort=np.array(msg.effort, dtype=np.float64),
            frame_id=str(msg.header.frame_id),
        )
    except FrameError as err:
        raise ConversionError(f"invalid JointState: {err}") from err


# ------------------------------------------------------------------ wrench


def wrench_to_msg(wrench: Wrench, backend: MessageBackend) -> Any:
    """A `geometry_msgs/WrenchStamped` in the sensor frame."""
    fx, fy, fz = (float(c) for c in wrench.force_n)
    tx, ty, tz = (float(c) for c in wrench.torque_nm)
    body = backend.new(
        "geometry_msgs/msg/Wrench",
        force=backend.new("geometry_msgs/msg/Vector3", x=fx, y=fy, z=fz),
        torque=backend.new("geometry_msgs/msg/Vector3", x=tx, y=ty, z=tz),
    )
    return backend.new(
        "geometry_msgs/msg/WrenchStamped",
        header=header_to_msg(wrench.stamp_ns, wrench.frame_id, backend),
        wrench=body,
    )


def wrench_from_msg(msg: Any) -> Wrench:
    """A `Wrench` from a `geometry_msgs/WrenchStamped`."""
    force, torque = msg.wrench.force, msg.wrench.torque
    return Wrench(
        stamp_ns=stamp_from_msg(msg),
        force_n=np.array([force.x, force.y, force.z], dtype=np.float64),
        torque_nm=np.array([torque.x, torque.y, torque.z], dtype=np.float64),
        frame_id=str(msg.header.frame_id),
    )


# --------------------------------------------------------------------- EMG


def emg_to_msg(block: EmgBlock, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/EmgSamples` block (channel-major samples)."""
    return backend.new(
        "rgbd_msgs/msg/EmgSamples",
        header=header_to_msg(block.stamp_ns, block.frame_id, backend),
        sample_rate_hz=float(block.sample_rate_hz),
        channel_names=list(block.channel_names),
        samples_per_channel=int(block.samples_v.shape[1]),
        samples=backend.float64_sequence(block.samples_v.reshape(-1)),
    )


def emg_from_msg(msg: Any) -> EmgBlock:
    """An `EmgBlock` from `rgbd_msgs/EmgSamples`; checks the sample count."""
    return _emg_block(
        stamp_from_msg(msg),
        str(msg.header.frame_id),
        float(msg.sample_rate_hz),
        tuple(str(n) for n in msg.channel_names),
        int(msg.samples_per_channel),
        np.array(msg.samples, dtype=np.float64),
    )


def emg_from_cdr(cdr: bytes) -> EmgBlock:
    """`emg_from_msg` of serialized rgbd_msgs/EmgSamples bytes, read straight from them."""
    reader = _CdrReader(cdr)
    stamp_ns, frame_id = reader.header()
    rate_hz = float(reader.floats(1, 8)[0])
    names = tuple(reader.string() for _ in range(reader.sequence_length(5)))
    n_samples = reader.uint(4)
    samples = reader.floats(reader.sequence_length(8), 8).astype(np.float64)
    return _emg_block(stamp_ns, frame_id, rate_hz, names, n_samples, samples)


def _emg_block(
    stamp_ns: int,
    frame_id: str,
    rate_hz: float,
    names: tuple[str, ...],
    n_samples: int,
    samples: np.ndarray,
) -> EmgBlock:
    """The checked block of an EmgSamples message's fields."""
    if samples.size != len(names) * n_samples:
        raise ConversionError(
            f"EmgSamples has {samples.size} samples; expected {len(names)} channels x"
            f" {n_samples} samples = {len(names) * n_samples}"
        )
    try:
        return EmgBlock(
            stamp_ns=stamp_ns,
            sample_rate_hz=rate_hz,
            channel_names=names,
            samples_v=samples.reshape(len(names), n_samples),
            frame_id=frame_id,
        )
    except FrameError as err:
        raise ConversionError(f"invalid EmgSamples: {err}") from err


# --------------------------------------------------- biomechanics outputs


def kinematics_to_msg(sample: KinematicsSample, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/JointKinematics` (q, qdot, qddot per DoF)."""
    return backend.new(
        "rgbd_msgs/msg/JointKinematics",
        header=header_to_msg(sample.stamp_ns, sample.frame_id, backend),
        frame_number=int(sample.frame_number),
        name=list(sample.names),
        position=backend.float64_sequence(sample.q),
        velocity=backend.float64_sequence(sample.qdot),
        acceleration=backend.float64_sequence(sample.qddot),
    )


def kinematics_to_cdr(sample: KinematicsSample) -> bytes:
    """The serialized `kinematics_to_msg`, written straight from the arrays."""
    cdr = CdrWriter()
    cdr.stamped(sample.stamp_ns, sample.frame_id, sample.frame_number, sample.names)
    for values in (sample.q, sample.qdot, sample.qddot):
        cdr.float64_sequence(values)
    return cdr.data()


def kinematics_from_msg(msg: Any) -> KinematicsSample:
    """A `KinematicsSample` from `rgbd_msgs/JointKinematics`; lengths are checked."""
    try:
        return KinematicsSample(
            stamp_ns=stamp_from_msg(msg),
            frame_number=int(msg.frame_number),
            names=tuple(str(n) for n in msg.name),
            q=np.array(msg.position, dtype=np.float64),
            qdot=np.array(msg.velocity, dtype=np.float64),
            qddot=np.array(msg.acceleration, dtype=np.float64),
            frame_id=str(msg.header.frame_id),
        )
    except FrameError as err:
        raise ConversionError(f"invalid JointKinematics: {err}") from err


def torques_to_msg(sample: TorqueSample, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/JointTorques` (effort and residual per DoF)."""
    return backend.new(
        "rgbd_msgs/msg/JointTorques",
        header=header_to_msg(sample.stamp_ns, sample.frame_id, backend),
        frame_number=int(sample.frame_number),
        name=list(sample.names),
        effort=backend.float64_sequence(sample.effort),
        residual=backend.float64_sequence(sample.residual),
    )


def torques_to_cdr(sample: TorqueSample) -> bytes:
    """The serialized `torques_to_msg`, written straight from the arrays."""
    cdr = CdrWriter()
    cdr.stamped(sample.stamp_ns, sample.frame_id, sample.frame_number, sample.names)
    cdr.float64_sequence(sample.effort)
    cdr.float64_sequence(sample.residual)
    return cdr.data()


def torques_from_msg(msg: Any) -> TorqueSample:
    """A `TorqueSample` from `rgbd_msgs/JointTorques`; lengths are checked."""
    try:
        return TorqueSample(
            stamp_ns=stamp_from_msg(msg),
            frame_number=int(msg.frame_number),
            names=tuple(str(n) for n in msg.name),
            effort=np.array(msg.effort, dtype=np.float64),
            residual=np.array(msg.residual, dtype=np.float64),
            frame_id=str(msg.header.frame_id),
        )
    except FrameError as err:
        raise ConversionError(f"invalid JointTorques: {err}") from err


def muscles_to_msg(sample: MuscleSample, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/MuscleForces` (activations, forces, residuals, solver outcome)."""
    return backend.new(
        "rgbd_msgs/msg/MuscleForces",
        header=header_to_msg(sample.stamp_ns, sample.frame_id, backend),
        frame_number=int(sample.frame_number),
        name=list(sample.names),
        activation=backend.float64_sequence(sample.activation),
        force=backend.float64_sequence(sample.force_n),
        joint_name=list(sample.dof_names),
        residual_torque=backend.float64_sequence(sample.residual),
        status=int(sample.status),
        cost=float(sample.cost),
        iterations=int(sample.iterations),
    )


def muscles_to_cdr(sample: MuscleSample) -> bytes:
    """The serialized `muscles_to_msg`, written straight from the arrays."""
    cdr = CdrWriter()
    cdr.stamped(sample.stamp_ns, sample.frame_id, sample.frame_number, sample.names)
    cdr.float64_sequence(sample.activation)
    cdr.float64_sequence(sample.force_n)
    cdr.strings(sample.dof_names)
    cdr.float64_sequence(sample.residual)
    cdr.uint8(sample.status)
    cdr.float64s(np.array([sample.cost]))
    cdr.uint32(sample.iterations)
    return cdr.data()


def muscles_from_msg(msg: Any) -> MuscleSample:
    """A `MuscleSample` from `rgbd_msgs/MuscleForces`; lengths are checked."""
    try:
        return MuscleSample(
            stamp_ns=stamp_from_msg(msg),
            frame_number=int(msg.frame_number),
            names=tuple(str(n) for n in msg.name),
            activation=np.array(msg.activation, dtype=np.float64),
            force_n=np.array(msg.force, dtype=np.float64),
            dof_names=tuple(str(n) for n in msg.joint_name),
            residual=np.array(msg.residual_torque, dtype=np.float64),
            status=int(msg.status),
            cost=float(msg.cost),
            iterations=int(msg.iterations),
            frame_id=str(msg.header.frame_id),
        )
    except FrameError as err:
        raise ConversionError(f"invalid MuscleForces: {err}") from err


def activation_to_msg(sample: ActivationSample, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/MuscleActivation` (normalized EMG per name)."""
    return backend.new(
        "rgbd_msgs/msg/MuscleActivation",
        header=header_to_msg(sample.stamp_ns, sample.frame_id, backend),
        name=list(sample.names),
        activation=backend.float64_sequence(sample.activation),
    )


def activation_to_cdr(sample: ActivationSample) -> bytes:
    """The serialized rgbd_msgs/MuscleActivation of `activation_to_msg`, written straight
    from the arrays (publish the bytes)."""
    cdr = CdrWriter()
    cdr.header(sample.stamp_ns, sample.frame_id)
    cdr.strings(sample.names)
    cdr.float64_sequence(sample.activation)
    return cdr.data()


def activation_from_msg(msg: Any) -> ActivationSample:
    """An `ActivationSample` from `rgbd_msgs/MuscleActivation`; checks the lengths."""
    try:
        return ActivationSample(
            stamp_ns=stamp_from_msg(msg),
            names=tuple(str(n) for n in msg.name),
            activation=np.array(msg.activation, dtype=np.float64),
            frame_id=str(msg.header.frame_id),
        )
    except FrameError as err:
        raise ConversionError(f"invalid MuscleActivation: {err}") from err


def timing_to_msg(timing: StageTiming, backend: MessageBackend) -> Any:
    """An `rgbd_msgs/StageTimings` (stage names and durations in ms)."""
    return backend.new(
        "rgbd_msgs/msg/StageTimings",
        header=header_to_msg(timing.stamp_ns, timing.frame_id, backend),
        frame_number=int(timing.frame_number),
        stage=list(timing.stages),
        duration_ms=backend.float64_sequence(timing.duration_ms),
    )


def timing_to_cdr(timing: StageTiming) -> bytes:
    """The serialized `timing_to_msg`, written straight from the arrays."""
    cdr = CdrWriter()
    cdr.stamped(timing.stamp_ns, timing.frame_id, timing.frame_number, timing.stages)
    cdr.float64_sequence(timing.duration_ms)
    return cdr.data()


def timing_from_msg(msg: Any) -> StageTiming:
    """A `StageTiming` from `rgbd_msgs/StageTimings`; checks the lengths."""
    try:
        return StageTiming(
            stamp_ns=stamp_from_msg(msg),
            frame_number=int(msg.frame_number),
            stages=tuple(str(n) for n in msg.stage),
            duration_ms=np.array(msg.duration_ms, dtype=np.float64),
            frame_id=str(msg.header.frame_id),
        )
    except FrameError as err:
        raise ConversionError(f"invalid StageTimings: {err}") from err


# ----------------------------------------------------------- poses


def quaternion_from_matrix(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w), w >= 0, of a 3x3 rotation matrix."""
    r = np.asarray(rotation, dtype=np.float64)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0:
        s = 2.0 * np.sqrt(trace + 1.0)
        q = np.array(
            [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, 0.25 * s]
        )
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + r[i, i] - r[j, j] - r[k, k])
        q = np.empty(4)
        q[i] = 0.25 * s
        q[j] = (r[j, i] + r[i, j]) / s
        q[k] = (r[k, i] + r[i, k]) / s
        q[3] = (r[k, j] - r[j, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def pose_to_msg(matrix: np.ndarray, stamp_ns: int, frame_id: str, backend: MessageBackend) -> Any:
    """A `geometry_msgs/PoseStamped` of a 4x4 pose (a segment's frame in `frame_id`, m)."""
    x, y, z, w = quaternion_from_matrix(matrix[:3, :3])
    tx, ty, tz = (float(c) for c in matrix[:3, 3])
    return backend.new(
        "geometry_msgs/msg/PoseStamped",
        header=header_to_msg(stamp_ns, frame_id, backend),
        pose=backend.new(
            "geometry_msgs/msg/Pose",
            position=backend.new("geometry_msgs/msg/Point", x=tx, y=ty, z=tz),
            orientation=backend.new("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w),
        ),
    )


def pose_to_cdr(matrix: np.ndarray, stamp_ns: int, frame_id: str) -> bytes:
    """The serialized `pose_to_msg`, written straight from the matrix."""
    cdr = CdrWriter()
    cdr.header(stamp_ns, frame_id)
    cdr.float64s(np.concatenate([matrix[:3, 3], quaternion_from_matrix(matrix[:3, :3])]))
    return cdr.data()


def transform_stamped_to_msg(
    matrix: np.ndarray, stamp_ns: int, frame_id: str, child_frame_id: str, backend: MessageBackend
) -> Any:
    """A `geometry_msgs/TransformStamped` of a 4x4 pose of `child_frame_id` in `frame_id`."""
    x, y, z, w = quaternion_from_matrix(matrix[:3, :3])
    tx, ty, tz = (float(c) for c in matrix[:3, 3])
    return backend.new(
        "geometry_msgs/msg/TransformStamped",
        header=header_to_msg(stamp_ns, frame_id, backend),
        child_frame_id=child_frame_id,
        transform=backend.new(
            "geometry_msgs/msg/Transform",
            translation=backend.new("geometry_msgs/msg/Vector3", x=tx, y=ty, z=tz),
            rotation=backend.new("geometry_msgs/msg/Quaternion", x=x, y=y, z=z, w=w),
        ),
    )
