"""The session's messages as the Foxglove app shows them (ROS-free; the Foxglove SDK's types).

The viewer node (`biomech_pipeline.viewer_node`) streams, through the Foxglove SDK's
WebSocket server, what these functions make of the session (ROS messages, rclpy or
rosbags objects alike: only their fields are read):

- `scene_update(scene, frame_id)`: a `biomech_pipeline.scene.Scene` as a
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

from typing import Any

import numpy as np
from foxglove.messages import (
    Color,
    CompressedImage,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from biomech_pipeline.scene import Drawable, Scene, drawables

_LINE_TYPES = {"line_strip": LinePrimitiveLineType.LineStrip,
               "line_list": LinePrimitiveLineType.LineList}  # fmt: skip
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def _timestamp(stamp_ns: int) -> Timestamp:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return Timestamp(sec=sec, nsec=nsec)


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _colour(rgba: tuple[float, ...]) -> Color:
    r, g, b, a = (float(c) for c in rgba)
    return Color(r=r, g=g, b=b, a=a)


def _entity(item: Drawable, stamp: Timestamp, frame_id: str) -> SceneEntity:
    spheres, lines = [], []
    if item.kind == "spheres":
        size = Vector3(x=item.size_m, y=item.size_m, z=item.size_m)
        colours = item.point_rgba or (item.rgba,) * len(item.points_m)
        spheres = [
            SpherePrimitive(pose=Pose(position=Vector3(x=float(x), y=float(y), z=float(z)),
                                      orientation=_IDENTITY), size=size, color=_colour(c))
            for (x, y, z), c in zip(item.points_m, colours, strict=True)
        ]  # fmt: skip
    else:
        points = [Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in item.points_m]
        lines = [LinePrimitive(type=_LINE_TYPES[item.kind], thickness=float(item.size_m),
                               points=points, color=_colour(item.rgba))]  # fmt: skip
    return SceneEntity(timestamp=stamp, frame_id=frame_id, id=f"{item.ns}/{item.index}",
                       spheres=spheres, lines=lines)  # fmt: skip


def scene_update(scene: Scene, frame_id: str) -> SceneUpdate:
    """A scene (`biomech_pipeline.scene`) as a Foxglove scene update: an entity per
    drawable, named `ns/index`, replacing the previous scene's."""
    stamp = _timestamp(scene.stamp_ns)
    return SceneUpdate(
        deletions=[SceneEntityDeletion(type=SceneEntityDeletionType.All)],
        entities=[_entity(item, stamp, frame_id) for item in drawables(scene)],
    )


def image_message(jpeg: bytes, stamp_ns: int, frame_id: str) -> CompressedImage:
    """A JPEG image as a Foxglove compressed image."""
    return CompressedImage(timestamp=_timestamp(stamp_ns), frame_id=frame_id, data=jpeg,
                           format="jpeg")  # fmt: skip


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
