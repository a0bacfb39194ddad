"""Parts of the tracker: the pixel Kalman filters against the textbook update, the
optical-flow window, depth at a depth edge, the depth memory, two markers whose blobs
merge."""

import numpy as np
import pytest

from marker_tracker.config import Area, AreaFilters, TrackerConfig, TrackingSettings
from marker_tracker.depth import DepthMemory, blob_positions, depth_at
from marker_tracker.detection import detect_blobs
from marker_tracker.tracker import MarkerTracker, _PixelKalman, flow_window
from rgbd_camera.camera_model import project_points
from rgbd_camera.frames import MARKER_DETECTED, MARKER_PREDICTED, RgbdFrame
from rgbd_camera.synthetic import (
    EFFECT_PRESETS,
    Capsule,
    MarkerPatch,
    SyntheticCamera,
    d455_color_intrinsics,
)


def textbook_update(x, p, r, z):
    """x, p of one filter; measurement z of (u, v) with H = [I 0]."""
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    gain = p @ h.T @ np.linalg.inv(h @ p @ h.T + r)
    return x + gain @ (z - h @ x), (np.eye(4) - gain @ h) @ p


def test_batched_update_matches_the_textbook_filter():
    rng = np.random.default_rng(4)
    kalman = _PixelKalman(5, process_noise=0.5, measurement_noise=2.0)
    for i in range(5):
        kalman.reset(i, rng.uniform(0, 800, 2))
    kalman.predict(3)
    kalman.x[:, 2:] = rng.normal(0, 2, (5, 2))
    before_x, before_p = kalman.x.copy(), kalman.p.copy()
    which = np.array([0, 2, 3])
    pixels = before_x[which, :2] + rng.normal(0, 3, (3, 2))
    kalman.update(which, pixels)
    for k, i in enumerate(which):
        x, p = textbook_update(before_x[i], before_p[i], kalman.r, pixels[k])
        np.testing.assert_allclose(kalman.x[i], x, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(kalman.p[i], p, rtol=1e-12, atol=1e-12)
    for i in (1, 4):  # the others are untouched
        np.testing.assert_array_equal(kalman.x[i], before_x[i])
        np.testing.assert_array_equal(kalman.p[i], before_p[i])
    kalman.update(np.array([], dtype=int), np.zeros((0, 2)))  # nothing detected: no error


def test_flow_window_holds_every_area_and_the_pyramid_reach_within_the_image():
    intrinsics = d455_color_intrinsics()
    areas = (Area("a", (300, 100, 400, 200), ("m1",)), Area("b", (350, 150, 500, 300), ("m2",)))
    config = TrackerConfig(areas, gating_radius_px=10.0)
    settings = TrackingSettings(flow_window_px=15, flow_levels=2)
    margin = 15 * 4 + 10  # the LK window at the coarsest level, in full-size pixels, + gate
    assert flow_window(config, intrinsics, settings) == (
        300 - margin,
        100 - margin,
        501 + margin,
        301 + margin,
    )
    edge = TrackerConfig((Area("c", (0, 0, 847, 479), ("m3",)),))
    assert flow_window(edge, intrinsics, settings) == (0, 0, 848, 480)  # clipped to the image


INTRINSICS = d455_color_intrinsics()
FACING = np.array([0.0, 0.0, -1.0])  # markers facing the camera
# two markers a, b on a chest seen straight on (the rendered scenes below)
TWO_MARKERS = TrackerConfig(
    (
        Area(
            "thorax",
            (300, 100, 550, 400),
            ("a", "b"),
            AreaFilters(
                threshold=(215, 255), blob_area_px=(3, 400), clahe_clip=0.0, blur_kernel_px=0
            ),
        ),
    )
)


def frame_of(color, depth, number=0):
    return RgbdFrame(number * 16_666_667, number, color, depth, 0.001, INTRINSICS)


def test_a_marker_in_a_depth_hole_takes_its_skin_or_nan_never_the_background():
    """Markers whose depth camera returns nothing over them and a rim (rendered): at its
    own blob (`in_hole`) and with its expected depth, a marker on the skin takes the
    plane of the skin around the hole at its pixel (within 3 mm of its true depth, the
    trunk seen obliquely), also at the trunk's edge where the ring holds the wall 1.3 m
    behind; without an expectation, or standing 3 cm off the skin (its surface
    disagrees with where it was), NaN."""
    from rgbd_camera.synthetic import RenderEffects

    trunk = Capsule(np.array([0.0, -0.3, 1.1]), np.array([0.0, 0.3, 1.1]), 0.15)
    axis = np.array([0.0, 0.0, 1.1])

    def on_skin(x, y, standoff=0.0):
        direction = np.array([x, 0.0, -np.sqrt(0.15**2 - x**2)]) / 0.15
        return np.array([0.0, y, 0.0]) + axis + (0.15 + standoff) * direction, direction

    spots = {
        "middle": on_skin(0.0, 0.0),
        "oblique": on_skin(0.09, -0.1),
        "edge": on_skin(-0.125, 0.1),
        "standing off": on_skin(0.04, 0.15, 0.03),
    }
    markers = [MarkerPatch(k, c, n) for k, (c, n) in spots.items()]
    camera = SyntheticCamera(INTRINSICS, RenderEffects(marker_depth_holes=1.0), seed=0)
    color, depth = camera.render([([trunk], markers)], 0.0)
    frame = frame_of(color, depth)
    for name, (center, _) in spots.items():
        u, v = project_points(center[None], INTRINSICS)[0]
        assert np.isnan(depth_at(frame, u, v, 3)), name  # in a hole, nothing expected
        assert np.isnan(depth_at(frame, u, v, 3, expected_m=center[2]))  # no blob said so
        found = depth_at(frame, u, v, 3, expected_m=center[2], in_hole=True)
        if name == "standing off":
            assert np.isnan(found)
        else:
            assert abs(found - center[2]) < 0.003, (name, found, center[2])


def test_depth_memory_renews_on_detections_and_refuses_jumps():
    """Two markers on a flat 0.98 m surface: detected, they remember 0.98 m; the surface
    then jumps to 1.26 m (the wall behind): refused (NaN) for `max_rejected_depths` frames
    in a row and then taken; a PREDICTED marker measures but never renews; `restore` puts
    a marker back to its depth before the frame."""
    settings = TrackingSettings(max_depth_jump_m=0.05, max_rejected_depths=2)
    memory = DepthMemory(2, settings)
    pixels = np.array([[200.0, 240.0], [300.0, 240.0]])
    black = np.zeros((480, 848, 3), np.uint8)
    near, far = (np.full((480, 848), mm, np.uint16) for mm in (980, 1260))
    detected = np.array([MARKER_DETECTED, MARKER_DETECTED], np.uint8)
    memory.advance(1)
    np.testing.assert_allclose(memory.lookup(frame_of(black, near), pixels, detected), 0.98)
    np.testing.assert_allclose(memory.depth, 0.98)
    np.testing.assert_array_equal(memory.age, 0)
    mixed = np.array([MARKER_DETECTED, MARKER_PREDICTED], np.uint8)
    for _ in range(2):  # 28 cm in a frame: refused twice (max_rejected_depths)
        memory.advance(1)
        assert np.isnan(memory.lookup(frame_of(black, far), pixels, mixed)).all()
    memory.advance(1)
    found = memory.lookup(frame_of(black, far), pixels, mixed)
    assert found[0] == pytest.approx(1.26) and np.isnan(found[1])  # the detection's third: taken
    assert (
        memory.depth[0] == pytest.approx(1.26)
        and memory.depth[1] == pytest.approx(0.98)
        and memory.age[1] == 3
    )
    memory.advance(1)
    memory.renew(1, 0.71)
    memory.restore(np.array([1]))
    assert memory.depth[1] == pytest.approx(0.98) and memory.age[1] == 4


def test_a_depth_nearer_than_a_marker_can_have_come_is_an_occluders():
    """A detected marker last measured at 1.00 m whose window now holds only pixels 5 cm
    in front (an occluder's rim around a hole over the marker): one frame later that is
    farther than it can have come (3 cm plus 1.5 cm per frame since): flagged
    implausible (the tracker judges the blob with it, then gives no position) and no
    renewal; three frames after its last depth, 5 cm is within reach and taken."""
    memory = DepthMemory(1, TrackingSettings())
    pixel = np.array([[200.0, 240.0]])
    black = np.zeros((480, 848, 3), np.uint8)
    at, nearer = (np.full((480, 848), mm, np.uint16) for mm in (1000, 950))
    detected = np.array([MARKER_DETECTED], np.uint8)
    memory.advance(1)
    assert memory.lookup(frame_of(black, at), pixel, detected)[0] == pytest.approx(1.0)
    memory.advance(1)
    assert memory.lookup(frame_of(black, nearer), pixel, detected)[0] == pytest.approx(0.95)
    assert memory.implausible[0]
    assert memory.depth[0] == pytest.approx(1.0) and memory.age[0] == 1
    memory.advance(2)
    assert memory.lookup(frame_of(black, nearer), pixel, detected)[0] == pytest.approx(0.95)
    assert not memory.implausible[0] and memory.depth[0] == pytest.approx(0.95)


def test_depth_at_a_depth_edge_is_the_expected_surface():
    depth = np.zeros((480, 848), np.uint16)
    depth[:, :400] = 980  # a marker's surface, mm
    depth[:, 400:] = 870  # an occluder in front of it, from column 400 on
    frame = frame_of(np.zeros((480, 848, 3), np.uint8), depth)
    # the 3x3 window around (400, 240) holds one column at 0.98 m and two at 0.87 m
    assert depth_at(frame, 400, 240, 3) == 0.87  # no expectation: the median of both
    assert depth_at(frame, 400, 240, 3, expected_m=0.975) == 0.98
    assert depth_at(frame, 400, 240, 3, expected_m=0.865) == 0.87
    # no edge: the window's median, even far from the expectation (the jump check's case)
    assert depth_at(frame, 200, 240, 3, expected_m=0.5) == 0.98
    # an edge but nothing near the expectation: the median of all
    assert depth_at(frame, 400, 240, 3, expected_m=1.5) == 0.87


def test_two_markers_whose_blobs_merge_are_neither_detected_on_the_merged_blob():
    intrinsics, config = INTRINSICS, TWO_MARKERS
    trunk = Capsule(np.array([0.0, -0.25, 1.0]), np.array([0.0, 0.25, 1.0]), 0.13)
    facing = FACING
    camera = SyntheticCamera(intrinsics, EFFECT_PRESETS["ideal"], seed=1)
    # two 2 cm square markers on the chest, 6 cm apart, touch (overlap) and part again
    separations_m = [0.06, 0.05, 0.04, 0.03, 0.022, 0.016, 0.016, 0.022, 0.03, 0.04, 0.05]
    frames = []
    for k, separation in enumerate(separations_m):
        centers = np.array([[-separation / 2, 0.0, 0.87], [separation / 2, 0.0, 0.87]])
        patches = [MarkerPatch("a", centers[0], facing), MarkerPatch("b", centers[1], facing)]
        color, depth = camera.render([([trunk], patches)], k / 60)
        frames.append((frame_of(color, depth, k), project_points(centers, intrinsics)))
    tracker = MarkerTracker(config, intrinsics)
    first, truth = frames[0]
    tracker.label(first, {"a": tuple(truth[0]), "b": tuple(truth[1])})
    merged_frames = 0
    for frame, truth in frames[1:]:
        markers, _ = tracker.step(frame)
        blobs = detect_blobs(frame.color, frame.depth, 0.001, config.areas[0])
        if blobs.centers.shape[0] == 1:  # merged: the centroid is halfway between them
            merged_frames += 1
            assert (markers.status == MARKER_PREDICTED).all()
        else:  # apart (again): each on its own blob, none swapped
            assert blobs.centers.shape[0] == 2
            assert (markers.status == MARKER_DETECTED).all()
            np.testing.assert_allclose(markers.pixels, truth, atol=0.3)
    assert merged_frames == 2
    assert tracker.counters()["merged_blobs"] == 2


def test_only_detections_renew_a_markers_reference_depth():
    """A marker hidden behind an arm 6 cm in front of it for two frames, while the body
    moves 3 cm away from the camera: its predicted pixel sits on the arm, whose depth must
    not become the marker's reference, or the marker's true depth when it is back (9 cm
    from the arm's) would be refused as a jump. Back, it is DETECTED with its true depth
    (the allowed jump grows with the frames since its last detected depth)."""
    intrinsics, config, facing = INTRINSICS, TWO_MARKERS, FACING
    camera = SyntheticCamera(intrinsics, EFFECT_PRESETS["ideal"], seed=1)
    offsets_m = [0.0, 0.0, 0.0, 0.015, 0.03, 0.03]  # the body's distance change
    hidden = (3, 4)
    frames, truth = [], []
    for k, dz in enumerate(offsets_m):
        trunk = Capsule(np.array([0.0, -0.25, 1.0 + dz]), np.array([0.0, 0.25, 1.0 + dz]), 0.13)
        centers = np.array([[-0.05, 0.0, 0.87 + dz], [0.05, 0.0, 0.87 + dz]])
        patches = [MarkerPatch("b", centers[1], facing)]
        capsules = [trunk]
        if k in hidden:  # an arm across marker a, 6 cm in front of the body
            arm = Capsule(np.array([-0.05, -0.2, 0.84]), np.array([-0.05, 0.2, 0.84]), 0.03)
            capsules.append(arm)
        else:
            patches.append(MarkerPatch("a", centers[0], facing))
        color, depth = camera.render([(capsules, patches)], k / 60)
        frames.append(frame_of(color, depth, k))
        truth.append(centers)
    tracker = MarkerTracker(config, intrinsics)
    pixels = project_points(truth[0], intrinsics)
    tracker.label(frames[0], {"a": tuple(pixels[0]), "b": tuple(pixels[1])})
    for k, frame in enumerate(frames[1:], start=1):
        markers, _ = tracker.step(frame)
        a = markers.names.index("a")
        if k in hidden:
            assert markers.status[a] == MARKER_PREDICTED
        else:
            assert markers.status[a] == MARKER_DETECTED
            np.testing.assert_allclose(markers.positions_m[a], truth[k][0], atol=0.003)


def test_a_marker_seen_as_a_sliver_takes_its_own_surface_not_the_occluders():
    """A marker whose blob is a sliver beside an occluder 4 cm in front (the marker's
    own pixels a depth hole, its skin left of it): the window around its pixel holds only
    the occluder, which the plain median takes; as a sliver (`partial`) with its expected
    depth, the window grows until it holds its own surface; with nothing near the
    expected depth within the window, NaN rather than the occluder."""
    depth = np.zeros((480, 848), np.uint16)
    depth[:, :399] = 980  # the skin around the marker, mm
    depth[:, 401:] = 940  # the occluder, from column 401 on (columns 399-400: the hole)
    frame = frame_of(np.zeros((480, 848, 3), np.uint8), depth)
    assert depth_at(frame, 401, 240, 3, expected_m=0.98) == pytest.approx(0.94)
    assert depth_at(frame, 401, 240, 3, expected_m=0.98, partial=True) == pytest.approx(0.98)
    assert np.isnan(depth_at(frame, 403, 240, 1, expected_m=0.98, partial=True))
    # no expectation: nothing tells the surfaces apart, the plain median
    assert depth_at(frame, 401, 240, 3, partial=True) == pytest.approx(0.94)


def test_the_rim_of_a_hole_over_a_marker_is_its_depth_only_where_it_expects_it():
    """A marker's own pixels a depth hole and everything around at one depth (a flat
    surface): the rim is the marker's skin when within 1 cm of the marker's expected
    depth, and an occluder's when 2.6 cm in front (on low_contrast seed 3 the scapula
    marker, partly behind the shoulder, took such rims and then kept them as its
    expectation: 30 mm in front for frames). Without an expectation, or for a blob's own
    depth (`blob_positions`, what re-acquisition judges a blob by), a hole at the centre
    has no depth of its own: NaN. A marker not on its own blob (`in_hole` False) still
    reads the window."""
    h, w, (u0, v0) = INTRINSICS.height, INTRINSICS.width, (424, 240)
    v, u = np.mgrid[:h, :w]
    hole = np.hypot(u - u0, v - v0) <= 5

    def frame_at(surface_mm):
        depth = np.where(hole, 0, surface_mm).astype(np.uint16)
        return frame_of(np.zeros((h, w, 3), np.uint8), depth)

    occluded, skin = frame_at(983), frame_at(1005)
    expected = 1.009
    assert np.isnan(depth_at(occluded, u0, v0, 6, expected_m=expected, in_hole=True))
    assert depth_at(skin, u0, v0, 6, expected_m=expected, in_hole=True) == pytest.approx(1.005)
    assert np.isnan(depth_at(skin, u0, v0, 6, in_hole=True))
    assert depth_at(occluded, u0, v0, 6, expected_m=expected) == pytest.approx(0.983)
    depths, points = blob_positions(skin, np.array([[u0, v0], [u0 + 20, v0]]), INTRINSICS, 6)
    assert np.isnan(depths[0]) and np.isnan(points[0]).all()
    assert depths[1] == pytest.approx(1.005)  # a blob whose centre has a depth


def test_a_marker_on_its_blob_without_a_depth_keeps_its_blob():
    """A rigid group of three markers on a chest, and an unlabelled blob where the third
    one's mirror image across the other two would be (the same distances to both). When
    the depth camera returns nothing around the third marker, it is still on its own blob
    (DETECTED at its pixel, no 3D position), not moved to the free blob whose depth fits
    its group's distances (which took a neighbour's blob on low-contrast sessions)."""
    trunk = Capsule(np.array([0.0, -0.25, 1.0]), np.array([0.0, 0.25, 1.0]), 0.13)
    centers = np.array([[-0.05, 0.0, 0.87], [0.05, 0.0, 0.87], [0.0, 0.05, 0.88]])
    mirror = centers[2] * np.array([1.0, -1.0, 1.0])
    names = ("a", "b", "c")
    config = TrackerConfig(
        (
            Area(
                "thorax",
                (300, 100, 550, 400),
                names,
                AreaFilters(
                    threshold=(215, 255), blob_area_px=(3, 400), clahe_clip=0.0, blur_kernel_px=0
                ),
            ),
        ),
        rigid_groups=(names,),
    )
    camera = SyntheticCamera(INTRINSICS, EFFECT_PRESETS["ideal"], seed=1)
    patches = [MarkerPatch(n, c, FACING) for n, c in zip(names, centers, strict=True)]
    patches.append(MarkerPatch("free", mirror, FACING))
    color, depth = camera.render([([trunk], patches)], 0.0)
    pixels = project_points(centers, INTRINSICS)
    u, v = np.round(pixels[2]).astype(int)
    holed = depth.copy()
    holed[v - 25 : v + 26, u - 25 : u + 26] = 0  # nothing around the third marker
    frames = [frame_of(color, depth, k) for k in range(4)] + [frame_of(color, holed, 4)]
    tracker = MarkerTracker(config, INTRINSICS)
    tracker.label(frames[0], {n: tuple(p) for n, p in zip(names, pixels, strict=True)})
    for frame in frames[1:]:
        markers, _ = tracker.step(frame)
    assert (markers.status == MARKER_DETECTED).all()
    np.testing.assert_allclose(markers.pixels[2], pixels[2], atol=0.3)
    assert np.isnan(markers.positions_m[2]).all()
    np.testing.assert_allclose(markers.positions_m[:2], centers[:2], atol=0.003)


def test_a_hole_is_filled_only_from_a_surface_around_it():
    """Depth holes drawn on a sloped surface (2 mm per pixel, 1 m away): with the surface
    on every side, the hole takes the plane's depth at its centre (within 1 mm). At a
    limb's rim, the surface on one side only and a wall 2.4 m behind on the other, it is
    NaN: a plane extrapolated across the hole is exact on this flat surface but not on a
    limb (on the low_contrast session, 24 of 100 such fills were more than 10 mm off,
    against 5 of 96 fills from a surface around the hole). A lone valid pixel at the
    window's edge 3 cm off the expected depth is the hole's rim, not the marker: the
    surface around is taken instead."""
    h, w, (u0, v0) = INTRINSICS.height, INTRINSICS.width, (424, 240)
    v, u = np.mgrid[:h, :w]
    surface_mm = 1000.0 + 2.0 * (u - u0)
    hole = np.hypot(u - u0, v - v0) <= 6
    truth_m = 1.0

    def lookup(depth_mm, expected_m=truth_m + 0.004):
        frame = frame_of(np.zeros((h, w, 3), np.uint8), depth_mm.astype(np.uint16))
        return depth_at(frame, u0, v0, 3, expected_m=expected_m, in_hole=True)

    around = np.where(hole, 0, surface_mm)
    assert abs(lookup(around) - truth_m) < 0.001
    rim = np.where(u < u0 - 1, 2400, around)  # the limb ends at the hole's left edge
    rim[hole] = 0
    assert np.isnan(lookup(rim))
    lone = around.copy()
    lone[v0, u0 + 3] = 970  # one pixel 3 cm in front, at the edge of the 7x7 window
    assert abs(lookup(lone) - truth_m) < 0.001
