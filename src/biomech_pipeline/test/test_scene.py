"""The 3D scene: where its pieces are (against biorbd's own calls), its colours, its message."""

import numpy as np
import pytest

from biomech_pipeline.scene import (
    FORCE_COLOUR_HIGH,
    FORCE_COLOUR_LOW,
    MUSCLE_WIDTH_M,
    STATUS_COLOURS,
    SceneBuilder,
    force_colour,
    scene_to_cdr,
    status_colour,
)
from rgbd_camera.frames import MARKER_DETECTED, MARKER_MODEL_CORRECTED, MARKER_PREDICTED


@pytest.fixture
def scene_at_random_pose(right_model):
    rng = np.random.default_rng(11)
    q = rng.uniform(-0.4, 0.4, right_model.nq)
    tracked = rng.normal(0.0, 0.3, (4, 3))
    tracked[2] = np.nan  # lost: no position
    status = np.array([MARKER_DETECTED, MARKER_PREDICTED, 0, MARKER_MODEL_CORRECTED])
    forces = np.linspace(0.0, 2000.0, right_model.n_muscles)
    camera_to_lab = np.array([[1.0, 0, 0, 0.1], [0, 0, 1, 0.2], [0, -1, 0, 0.3], [0, 0, 0, 1]])
    builder = SceneBuilder(right_model, camera_to_lab)
    scene = builder.build(q, 123, tracked, ("a", "b", "c", "d"), status, forces)
    lab = np.column_stack([tracked[:, 0] + 0.1, tracked[:, 2] + 0.2, 0.3 - tracked[:, 1]])
    return right_model, q, lab, scene


def test_the_scene_is_where_biorbd_puts_the_model(scene_at_random_pose):
    """Bones join the segments' origins (biorbd's globalJCS of each, called on its own),
    muscles follow biorbd's path at q (via points included), the model markers are
    biorbd's, tracked markers are put in the lab frame, those without a position left out."""
    model, q, tracked, scene = scene_at_random_pose
    b = model.biorbd
    origins = np.array([b.globalJCS(q, i).to_array()[:3, 3] for i in range(b.nbSegment())])
    parents = [b.segment(i).parent().to_string() for i in range(b.nbSegment())]
    links = [
        (model.names.segments.index(p), i)
        for i, p in enumerate(parents)
        if p in model.names.segments
    ]
    assert len(scene.bones_m) == len(links) + 1  # and the hand's segment to its last marker
    for k, (parent, child) in enumerate(links):
        np.testing.assert_allclose(scene.bones_m[k], [origins[parent], origins[child]], atol=1e-12)
    markers = np.array([m.to_array() for m in b.markers(q)])
    np.testing.assert_allclose(scene.model_markers_m, markers, atol=1e-12)
    assert np.any(np.all(np.isclose(scene.bones_m[-1, 1], markers, atol=1e-12), axis=1))
    assert len(scene.muscle_paths_m) == model.n_muscles
    for i, path in enumerate(scene.muscle_paths_m):
        expected = np.array([p.to_array() for p in b.muscle(i).musclesPointsInGlobal(b, q)])
        np.testing.assert_allclose(path, expected, atol=1e-12)
    assert max(len(p) for p in scene.muscle_paths_m) > 2  # some have via points
    assert scene.tracked_names == ("a", "b", "d")
    np.testing.assert_allclose(scene.tracked_m, tracked[[0, 1, 3]], atol=1e-15)


def test_colours_tell_status_and_force():
    assert status_colour(MARKER_DETECTED) == STATUS_COLOURS[MARKER_DETECTED]
    assert (
        len(
            {
                status_colour(s)
                for s in (MARKER_DETECTED, MARKER_PREDICTED, MARKER_MODEL_CORRECTED, 0)
            }
        )
        == 4
    )
    np.testing.assert_allclose(force_colour(0.0, 500.0), FORCE_COLOUR_LOW)
    np.testing.assert_allclose(force_colour(500.0, 500.0), FORCE_COLOUR_HIGH)
    np.testing.assert_allclose(force_colour(900.0, 500.0), FORCE_COLOUR_HIGH)
    red = [force_colour(f, 500.0)[0] for f in (0.0, 100.0, 250.0, 400.0)]
    assert red == sorted(red) and len(set(red)) == 4
    unknown = np.array(force_colour(np.nan, 500.0))
    assert not np.allclose(unknown, FORCE_COLOUR_LOW) and not np.allclose(
        unknown, FORCE_COLOUR_HIGH
    )


def test_the_scene_as_a_marker_array(scene_at_random_pose):
    """The bytes written from the arrays decode (rclpy's own deserializer) to one sphere
    list of tracked markers coloured per status, the model's markers, the skeleton's lines,
    a line strip per muscle widened by its share of its maximal force; every pose a valid
    identity (RViz refuses a zero quaternion); every other field empty."""
    from rclpy.serialization import deserialize_message
    from visualization_msgs.msg import MarkerArray

    model, _, _, scene = scene_at_random_pose
    msg = deserialize_message(scene_to_cdr(scene, "lab"), MarkerArray)
    by_ns = {}
    for marker in msg.markers:
        by_ns.setdefault(marker.ns, []).append(marker)
        assert marker.header.frame_id == "lab" and marker.header.stamp.nanosec == 123
        assert marker.action == marker.ADD and marker.pose.orientation.w == 1.0
        assert marker.scale.x == marker.scale.y == marker.scale.z
        assert (
            marker.lifetime.sec,
            marker.text,
            marker.mesh_resource,
            len(marker.texture.data),
            len(marker.uv_coordinates),
        ) == (0, "", "", 0, 0)
    assert sorted(by_ns) == ["model_markers", "muscles", "skeleton", "tracked"]
    (tracked,) = by_ns["tracked"]
    assert tracked.type == tracked.SPHERE_LIST and len(tracked.points) == 3
    np.testing.assert_allclose([(p.x, p.y, p.z) for p in tracked.points], scene.tracked_m)
    assert [tuple(np.float32((c.r, c.g, c.b, c.a))) for c in tracked.colors] == [
        tuple(np.float32(status_colour(s))) for s in scene.tracked_status
    ]
    (model_markers,) = by_ns["model_markers"]
    np.testing.assert_allclose(
        [(p.x, p.y, p.z) for p in model_markers.points], scene.model_markers_m
    )
    assert not model_markers.colors
    (skeleton,) = by_ns["skeleton"]
    assert skeleton.type == skeleton.LINE_LIST and len(skeleton.points) == 2 * len(scene.bones_m)
    muscles = by_ns["muscles"]
    assert [m.id for m in muscles] == list(range(model.n_muscles))
    assert all(m.type == m.LINE_STRIP for m in muscles)
    share = np.clip(scene.muscle_forces_n / scene.muscle_max_forces_n, 0.0, 1.0)
    widths = MUSCLE_WIDTH_M[0] + share * (MUSCLE_WIDTH_M[1] - MUSCLE_WIDTH_M[0])
    np.testing.assert_allclose([m.scale.x for m in muscles], widths)
    for marker, path, force, scale in zip(
        muscles, scene.muscle_paths_m, scene.muscle_forces_n, scene.muscle_max_forces_n, strict=True
    ):
        np.testing.assert_allclose([(p.x, p.y, p.z) for p in marker.points], path)
        c = marker.color
        np.testing.assert_allclose((c.r, c.g, c.b, c.a), force_colour(force, scale), atol=1e-7)


def test_the_scene_for_foxglove_draws_the_same_items(scene_at_random_pose):
    """The viewer's Foxglove scene: an entity per drawable, same points, sizes, colours."""
    pytest.importorskip("foxglove", reason="the live view needs foxglove-sdk")
    pytest.importorskip("google.protobuf", reason="decoding needs protobuf")
    from foxglove.messages import SceneUpdate
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    from biomech_pipeline.live_view import scene_update
    from biomech_pipeline.scene import drawables

    schema = SceneUpdate.get_schema()  # the SDK's objects are opaque: decode what it sends
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    decoded = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    _, _, _, scene = scene_at_random_pose
    update = decoded.FromString(scene_update(scene, "lab"))
    items = drawables(scene)
    (deletion,) = update.deletions
    assert deletion.type == deletion.ALL  # each update replaces the previous scene
    assert [e.id for e in update.entities] == [f"{d.ns}/{d.index}" for d in items]
    for entity, item in zip(update.entities, items, strict=True):
        assert entity.frame_id == "lab"
        assert (entity.timestamp.seconds, entity.timestamp.nanos) == (0, 123)
        if item.kind == "spheres":
            positions = [
                (p.pose.position.x, p.pose.position.y, p.pose.position.z) for p in entity.spheres
            ]
            colours = [(p.color.r, p.color.g, p.color.b, p.color.a) for p in entity.spheres]
            np.testing.assert_allclose(positions, item.points_m.reshape(-1, 3))
            np.testing.assert_allclose(colours, item.point_rgba or [item.rgba] * len(colours))
            assert all(p.size.x == p.size.z == item.size_m for p in entity.spheres)
            assert all(p.pose.orientation.w == 1.0 for p in entity.spheres)
        else:
            (line,) = entity.lines
            np.testing.assert_allclose([(p.x, p.y, p.z) for p in line.points], item.points_m)
            assert line.thickness == pytest.approx(item.size_m)
            kinds = {line.LINE_STRIP: "line_strip", line.LINE_LIST: "line_list"}
            assert kinds[line.type] == item.kind and line.pose.orientation.w == 1.0
            c = line.color
            np.testing.assert_allclose((c.r, c.g, c.b, c.a), item.rgba)
