"""What the 3D scene of a session shows, at one frame (ROS-free).

`SceneBuilder(model, camera_to_lab).build(q, ...)` gives a `Scene`: the tracked markers
(put in the lab frame, with their status), the model's markers at q, the skeleton as line
segments from each segment's origin to its children's (a leaf segment: to its farthest
marker) and each muscle's path from origin through its via points to insertion (biorbd's
muscle geometry at q), with its force.
All positions are metres in the lab frame. `scene_to_cdr` turns a scene into a serialized
`visualization_msgs/MarkerArray` (written from the arrays, so this module imports no ROS)
for RViz and other ROS tools; the colours are chosen here
(`status_colour`: the annotated images' colours; `force_colour`) so every view agrees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from biomech_pipeline.model import BiomechModel
from marker_tracker.annotate import STATUS_COLORS_BGR
from rgbd_camera.frames import MARKER_DETECTED

# RGBA in [0, 1]; a tracked marker's status in the colour the annotated images give it
STATUS_COLOURS = {
    status: (r / 255.0, g / 255.0, b / 255.0, 1.0)
    for status, (b, g, r) in STATUS_COLORS_BGR.items()
}
OTHER_STATUS_COLOUR = (0.6, 0.6, 0.6, 1.0)
MODEL_MARKER_COLOUR = (0.85, 0.3, 0.85, 1.0)
BONE_COLOUR = (0.9, 0.9, 0.85, 1.0)
FORCE_COLOUR_LOW = np.array([0.2, 0.35, 0.9, 0.9])  # a muscle at rest
FORCE_COLOUR_HIGH = np.array([0.95, 0.15, 0.1, 1.0])  # at the scale's force
_LOW, _HIGH = tuple(FORCE_COLOUR_LOW.tolist()), tuple(FORCE_COLOUR_HIGH.tolist())


@dataclass(frozen=True)
class Scene:
    """One frame of the 3D scene, lab frame, metres.

    tracked_m (n, 3) with tracked_names and tracked_status (rgbd_msgs/Marker STATUS_*),
    only markers with a position; model_markers_m (k, 3); bones_m (b, 2, 3) line segments;
    muscle_paths_m: one (points, 3) path per muscle in `muscle_names` order,
    muscle_forces_n (n_muscles,) (NaN: not solved this frame) and each muscle's maximal
    isometric force muscle_max_forces_n (the scale of its colour and width)."""

    stamp_ns: int
    tracked_m: np.ndarray
    tracked_names: tuple[str, ...]
    tracked_status: np.ndarray
    model_markers_m: np.ndarray
    bones_m: np.ndarray
    muscle_names: tuple[str, ...]
    muscle_paths_m: tuple[np.ndarray, ...]
    muscle_forces_n: np.ndarray
    muscle_max_forces_n: np.ndarray


def status_colour(status: int) -> tuple[float, float, float, float]:
    """RGBA of a tracked marker's status."""
    return STATUS_COLOURS.get(int(status), OTHER_STATUS_COLOUR)


def force_share(force_n: float, scale_n: float) -> float:
    """A muscle's force as a share of `scale_n`, within 0-1 (0 where it is unknown)."""
    force_n, scale_n = float(force_n), float(scale_n)
    if not math.isfinite(force_n) or not scale_n > 0:
        return 0.0
    return min(max(force_n / scale_n, 0.0), 1.0)


def force_colour(force_n: float, scale_n: float) -> tuple[float, float, float, float]:
    """RGBA of a muscle pulling `force_n`: blue at rest to red at `scale_n` and above
    (grey where the force is unknown)."""
    if not math.isfinite(float(force_n)):
        return OTHER_STATUS_COLOUR
    share = force_share(force_n, scale_n)
    return tuple(low + share * (high - low) for low, high in zip(_LOW, _HIGH, strict=True))


class SceneBuilder:
    """Builds scenes on one model (the skeleton's layout read once); tracked markers come in
    the camera frame and are put in the lab by `camera_to_lab` (4x4, default identity)."""

    def __init__(self, model: BiomechModel, camera_to_lab: np.ndarray | None = None) -> None:
        self.model = model
        self.camera_to_lab = np.eye(4) if camera_to_lab is None else np.asarray(camera_to_lab)
        b = model.biorbd
        names = model.names.segments
        parents = [b.segment(i).parent().to_string() for i in range(b.nbSegment())]
        self._links = [(names.index(p), i) for i, p in enumerate(parents) if p in names]
        marker_segment = np.array(
            [names.index(b.marker(i).parent().to_string()) for i in range(b.nbMarkers())]
        )
        self._max_forces_n = np.array(
            [b.muscle(i).characteristics().forceIsoMax() for i in range(model.n_muscles)]
        )
        has_child = {parent for parent, _ in self._links}
        self._leaves = [
            (i, np.flatnonzero(marker_segment == i))
            for i in range(len(names))
            if i not in has_child and (marker_segment == i).any()
        ]

    def build(
        self,
        q: np.ndarray,
        stamp_ns: int,
        tracked_camera_m: np.ndarray,
        tracked_names: tuple[str, ...],
        tracked_status: np.ndarray,
        muscle_forces_n: np.ndarray,
    ) -> Scene:
        """The scene at q (nq,); tracked markers (n, 3) in the camera frame, NaN rows (no
        position) left out; muscle forces (n_muscles,) N."""
        model, b = self.model, self.model.biorbd
        q_vector = model.q_vector.fill(q)
        origins = np.array([frame.to_array()[:3, 3] for frame in b.allGlobalJCS(q_vector)])
        markers = model.markers(q)
        bones = [(origins[p], origins[c]) for p, c in self._links]
        for segment, on_it in self._leaves:
            farthest = on_it[np.argmax(np.linalg.norm(markers[on_it] - origins[segment], axis=1))]
            bones.append((origins[segment], markers[farthest]))
        b.updateMuscles(q_vector, True)
        paths = tuple(
            np.array([p.to_array() for p in b.muscle(i).musclesPointsInGlobal()])
            for i in range(model.n_muscles)
        )
        rotation, translation = self.camera_to_lab[:3, :3], self.camera_to_lab[:3, 3]
        tracked_m = np.asarray(tracked_camera_m, dtype=np.float64).reshape(-1, 3)
        tracked_m = tracked_m @ rotation.T + translation
        keep = np.isfinite(tracked_m).all(axis=1)
        return Scene(
            stamp_ns=stamp_ns,
            tracked_m=tracked_m[keep],
            tracked_names=tuple(n for n, k in zip(tracked_names, keep, strict=True) if k),
            tracked_status=np.asarray(tracked_status, dtype=np.uint8)[keep],
            model_markers_m=markers,
            bones_m=np.array(bones, dtype=np.float64).reshape(-1, 2, 3),
            muscle_names=model.names.muscles,
            muscle_paths_m=paths,
            muscle_forces_n=np.asarray(muscle_forces_n, dtype=np.float64),
            muscle_max_forces_n=self._max_forces_n,
        )


TRACKED_DIAMETER_M = 0.025
MODEL_MARKER_DIAMETER_M = 0.014
BONE_WIDTH_M = 0.012
MUSCLE_WIDTH_M = (0.002, 0.010)  # at rest, at the maximal isometric force


@dataclass(frozen=True)
class Drawable:
    """One item of a scene as a viewer draws it: `kind` "spheres" (one per point, diameter
    size_m), "line_list" (point pairs) or "line_strip" (a path), width size_m; rgba, or
    one colour per point in point_rgba; lab frame, metres. Named `ns`/`index`."""

    ns: str
    index: int
    kind: str
    size_m: float
    rgba: tuple[float, float, float, float]
    points_m: np.ndarray
    point_rgba: tuple[tuple[float, float, float, float], ...] = ()


def drawables(scene: Scene) -> list[Drawable]:
    """What a view draws of a scene: `tracked` spheres coloured by status, `model_markers`,
    the `skeleton`'s lines, and a `muscles` line strip per muscle (index = muscle index),
    coloured and widened by its share of its maximal isometric force."""
    items = [
        Drawable(
            "tracked",
            0,
            "spheres",
            TRACKED_DIAMETER_M,
            STATUS_COLOURS[MARKER_DETECTED],
            scene.tracked_m,
            tuple(status_colour(s) for s in scene.tracked_status),
        ),
        Drawable(
            "model_markers",
            0,
            "spheres",
            MODEL_MARKER_DIAMETER_M,
            MODEL_MARKER_COLOUR,
            scene.model_markers_m,
        ),
        Drawable(
            "skeleton", 0, "line_list", BONE_WIDTH_M, BONE_COLOUR, scene.bones_m.reshape(-1, 3)
        ),
    ]
    low, high = MUSCLE_WIDTH_M
    for i, path in enumerate(scene.muscle_paths_m):
        force, scale = scene.muscle_forces_n[i], scene.muscle_max_forces_n[i]
        items.append(
            Drawable(
                "muscles",
                i,
                "line_strip",
                low + force_share(force, scale) * (high - low),
                force_colour(force, scale),
                path,
            )
        )
    return items


# visualization_msgs/Marker type of each drawable kind
MARKER_TYPES = {"spheres": 7, "line_strip": 4, "line_list": 5}


def scene_to_cdr(scene: Scene, frame_id: str) -> bytes:
    """A scene's `drawables` as a serialized `visualization_msgs/MarkerArray` (namespace
    and id as theirs, action ADD, identity poses, no lifetime), written straight from the
    arrays: a few hundred points cost ~0.3 ms this way, ~3 ms as message objects."""
    from rgbd_camera.conversions import CdrWriter

    items = drawables(scene)
    cdr = CdrWriter()
    cdr.uint32(len(items))
    for item in items:
        cdr.header(scene.stamp_ns, frame_id)
        cdr.string(item.ns)
        for value in (item.index, MARKER_TYPES[item.kind], 0):  # id, type, action ADD
            cdr.int32(value)
        cdr.float64s([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # pose: origin, identity
        cdr.float64s([item.size_m] * 3)  # scale
        cdr.float32s(item.rgba)
        cdr.int32(0)  # lifetime: forever (the next scene replaces it)
        cdr.uint32(0)
        cdr.boolean(False)  # frame_locked
        cdr.uint32(len(item.points_m))
        cdr.float64s(np.asarray(item.points_m).reshape(-1))
        cdr.uint32(len(item.point_rgba))
        cdr.float32s(np.asarray(item.point_rgba, dtype=np.float64).reshape(-1))
        cdr.string("")  # texture_resource
        cdr.header(0, "")  # texture: an empty sensor_msgs/CompressedImage
        cdr.string("")
        cdr.uint32(0)
        cdr.uint32(0)  # uv_coordinates
        cdr.string("")  # text
        cdr.string("")  # mesh_resource
        cdr.string("")  # mesh_file: filename, data
        cdr.uint32(0)
        cdr.boolean(False)  # mesh_use_embedded_materials
    return cdr.data()
