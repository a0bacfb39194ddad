"""The session's messages as the Foxglove app shows them (ROS-free; the Foxglove SDK's types).

The viewer node (`biomech_pipeline.viewer_node`) streams, through the Foxglove SDK's
WebSocket server, what these functions make of the session (ROS messages, rclpy or
rosbags objects alike: only their fields are read):

- `scene_update(scene, frame_id)`: a `biomech_pipeline.scene.Scene` as a serialized
  `foxglove.SceneUpdate`, an entity per drawable (the same items, colours and widths as
  the biomech node's `/biomech/scene` for RViz).
- `image_message(jpeg, stamp_ns, frame_id)`: a `foxglove.CompressedImage`.
- `joint_angles(joint_state)`: {DoF name: degrees (rotations) or metres (translations)}.
- `muscle_forces(muscle_forces)`: {muscle name: N}.

A value that is not finite (a force not solved) is sent as null: JSON has no NaN.

The JSON plots' schemas (`plot_schema(names)`) name every field, so the app's Plot panel
offers them (e.g. `/view/joint_angles.humerus_RotY`).
"""

from __future__ import annotations

import struct
from typing import Any

import numpy as np
from foxglove.messages import CompressedImage, Timestamp

from biomech_pipeline.scene import Drawable, Scene, drawables


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


# The scene update is written as protobuf bytes straight from the arrays (the schema is
# the SDK's `foxglove.SceneUpdate`; field numbers below are its): a scene of ~30 spheres
# and ~140 line points costs ~0.2 ms this way, ~1.4 ms as the SDK's message objects.
_VECTOR = struct.Struct("<BdBdBd")  # Vector3 / Point3: x, y, z (fields 1-3, doubles)
_QUAD = struct.Struct("<BdBdBdBd")  # Color r, g, b, a / Quaternion x, y, z, w
_POINT = np.dtype(
    [
        ("key", "u1"),
        ("size", "u1"),
        ("kx", "u1"),
        ("x", "<f8"),
        ("ky", "u1"),
        ("y", "<f8"),
        ("kz", "u1"),
        ("z", "<f8"),
    ]
)
_LINE_TYPES = {"line_strip": 0, "line_list": 2}  # foxglove.LinePrimitive.Type
_DELETE_ALL = 1  # foxglove.SceneEntityDeletion.Type.ALL


_ONE_BYTE = [bytes((value,)) for value in range(0x80)]  # varints below 128
_LENGTH_KEYS = [bytes((number << 3 | 2,)) for number in range(16)]  # fields 1-15


def _varint(value: int) -> bytes:
    if value < 0x80:
        return _ONE_BYTE[value]
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _field(number: int, payload: bytes) -> bytes:
    """A length-delimited field (an embedded message or a string) of number 1-15."""
    return _LENGTH_KEYS[number] + _varint(len(payload)) + payload


def _vector(x: float, y: float, z: float) -> bytes:
    return _VECTOR.pack(0x09, x, 0x11, y, 0x19, z)


def _quad(values: tuple[float, ...]) -> bytes:
    a, b, c, d = values
    return _QUAD.pack(0x09, float(a), 0x11, float(b), 0x19, float(c), 0x21, float(d))


_IDENTITY_POSE = _field(1, _vector(0.0, 0.0, 0.0)) + _field(2, _quad((0.0, 0.0, 0.0, 1.0)))


def _timestamp(stamp_ns: int) -> bytes:
    """A google.protobuf.Timestamp: seconds (1), nanos (2)."""
    seconds, nanos = divmod(int(stamp_ns), 1_000_000_000)
    return bytes([0x08]) + _varint(seconds) + bytes([0x10]) + _varint(nanos)


def _points(points_m: np.ndarray) -> bytes:
    """Repeated Point3 of a LinePrimitive (field 5), vectorized: 29 bytes per point."""
    xyz = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    out = np.empty(len(xyz), _POINT)
    out["key"], out["size"] = 5 << 3 | 2, _VECTOR.size
    out["kx"], out["ky"], out["kz"] = 0x09, 0x11, 0x19
    out["x"], out["y"], out["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    return out.tobytes()


def _entity(item: Drawable, stamp: bytes, frame_id: bytes) -> bytes:
    """A SceneEntity: timestamp (1), frame_id (2), id (3), spheres (9) or a line (11)."""
    parts = [_field(1, stamp), _field(2, frame_id), _field(3, f"{item.ns}/{item.index}".encode())]
    if item.kind == "spheres":
        size = _field(2, _vector(item.size_m, item.size_m, item.size_m))
        orientation = _field(2, _quad((0.0, 0.0, 0.0, 1.0)))
        colours = item.point_rgba or (item.rgba,) * len(item.points_m)
        for (x, y, z), colour in zip(
            np.asarray(item.points_m, dtype=float).reshape(-1, 3).tolist(), colours, strict=True
        ):
            pose = _field(1, _vector(x, y, z)) + orientation
            parts.append(_field(9, _field(1, pose) + size + _field(3, _quad(colour))))
    else:
        line = (
            bytes([0x08])
            + _varint(_LINE_TYPES[item.kind])
            + _field(2, _IDENTITY_POSE)
            + struct.pack("<Bd", 3 << 3 | 1, float(item.size_m))
            + _points(item.points_m)
            + _field(6, _quad(item.rgba))
        )
        parts.append(_field(11, line))
    return b"".join(parts)


def scene_update(scene: Scene, frame_id: str) -> bytes:
    """A scene (`biomech_pipeline.scene`) as a serialized `foxglove.SceneUpdate` (protobuf,
    the schema `foxglove.messages.SceneUpdate.get_schema()`): a deletion of everything
    shown before (1), then an entity per drawable, named `ns/index` (2)."""
    stamp, frame = _timestamp(scene.stamp_ns), frame_id.encode()
    deletion = _field(1, _field(1, stamp) + bytes([0x10]) + _varint(_DELETE_ALL))
    return deletion + b"".join(_field(2, _entity(item, stamp, frame)) for item in drawables(scene))


def image_message(jpeg: bytes, stamp_ns: int, frame_id: str) -> CompressedImage:
    """A JPEG image as a Foxglove compressed image."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return CompressedImage(
        timestamp=Timestamp(sec=sec, nsec=nsec), frame_id=frame_id, data=jpeg, format="jpeg"
    )


def plot_schema(names: tuple[str, ...]) -> dict:
    """The JSON schema of a plot message: `stamp_ns` and a number per name."""
    fields = {name: {"type": ["number", "null"]} for name in names}
    return {"type": "object", "properties": {"stamp_ns": {"type": "integer"}, **fields}}


def _number(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def joint_angles(joint_state: Any) -> dict[str, float | None]:
    """{`stamp_ns`, DoF: degrees for a rotation (`_Rot` in its name), metres otherwise}."""
    out: dict[str, float | None] = {"stamp_ns": _stamp_ns(joint_state.header)}
    for name, value in zip(joint_state.name, joint_state.position, strict=True):
        out[str(name)] = _number(np.degrees(value) if "_Rot" in name else value)
    return out


def muscle_forces(msg: Any) -> dict[str, float | None]:
    """{`stamp_ns`, muscle: force N} of a `rgbd_msgs/MuscleForces`."""
    out: dict[str, float | None] = {"stamp_ns": _stamp_ns(msg.header)}
    out.update((str(n), _number(f)) for n, f in zip(msg.name, msg.force, strict=True))
    return out
