"""The synthetic camera draws markers where projection says and depth where they are."""

import numpy as np
import pytest

from rgbd_camera.camera_model import project_points
from rgbd_camera.synthetic import (
    EFFECT_PRESETS,
    WALL_DEPTH_M,
    Capsule,
    MarkerPatch,
    RenderEffects,
    RenderError,
    SyntheticCamera,
    d455_color_intrinsics,
)

INTRINSICS = d455_color_intrinsics()
TRUNK = Capsule(np.array([0.0, -0.25, 1.0]), np.array([0.0, 0.25, 1.0]), 0.13)
TOWARD_CAMERA = np.array([0.0, 0.0, -1.0])


@pytest.fixture(scope="module")
def ideal():
    return SyntheticCamera(INTRINSICS, EFFECT_PRESETS["ideal"], seed=0)


def painted_centroid(camera, capsules, marker):
    with_marker, _ = camera.render([(capsules, [marker])], 0.0)
    without, _ = camera.render([(capsules, [])], 0.0)
    weight = np.abs(with_marker.astype(float) - without.astype(float)).sum(axis=2)
    ys, xs = np.nonzero(weight)
    if not ys.size:
        return None, 0.0
    w = weight[ys, xs]
    return np.array([(xs * w).sum() / w.sum(), (ys * w).sum() / w.sum()]), weight.sum()


@pytest.mark.parametrize(
    "center",
    [
        (0.0, 0.0, 0.866),
        (0.05, -0.08, 0.872),
        (-0.09, 0.15, 0.905),
        (0.32, 0.21, 1.1),
        (-0.45, -0.2, 0.8),
    ],
)
def test_square_centroid_is_the_projection_of_the_centre(ideal, center):
    # on the uniform back wall, the painted contrast is proportional to coverage
    marker = MarkerPatch("m", np.array(center), TOWARD_CAMERA)
    centroid, _ = painted_centroid(ideal, [], marker)
    expected = project_points(np.array([center]), INTRINSICS)[0]
    # sub-pixel: lens distortion alone moves the area centroid of a ~9 px square
    # away from the projected centre by up to ~0.1 px
    np.testing.assert_allclose(centroid, expected, atol=0.2)


def test_depth_at_the_centre_is_the_marker_depth(ideal):
    center = np.array([0.05, -0.08, 0.872])
    _, depth = ideal.render([([TRUNK], [MarkerPatch("m", center, TOWARD_CAMERA)])], 0.0)
    u, v = np.rint(project_points(center[None], INTRINSICS)[0]).astype(int)
    assert abs(depth[v, u] / 1000.0 - center[2]) <= 0.0005 + 1e-9  # 1 mm quantization
    assert depth[5, 5] == round(WALL_DEPTH_M * 1000)


def test_capsule_depth_matches_its_geometry(ideal):
    _, depth = ideal.render([([TRUNK], [])], 0.0)
    u, v = np.rint(project_points(np.array([[0.0, 0.0, 0.87]]), INTRINSICS)[0]).astype(int)
    assert depth[v, u] == 870  # front of a 0.13 m capsule whose axis is at z = 1 m


def test_hidden_and_backward_markers_are_not_drawn(ideal):
    behind = MarkerPatch("behind", np.array([0.0, 0.0, 1.14]), TOWARD_CAMERA)  # behind the trunk
    away = MarkerPatch("away", np.array([0.35, 0.0, 1.0]), -TOWARD_CAMERA)  # faces the wall
    for marker in (behind, away):
        _, painted = painted_centroid(ideal, [TRUNK], marker)
        assert painted == 0, marker.name


def test_forearm_in_front_occludes_a_marker(ideal):
    marker = MarkerPatch("xiph", np.array([0.0, 0.05, 0.866]), TOWARD_CAMERA)
    forearm = Capsule(np.array([-0.2, 0.05, 0.7]), np.array([0.2, 0.05, 0.7]), 0.035)
    _, visible = painted_centroid(ideal, [TRUNK], marker)
    _, occluded = painted_centroid(ideal, [TRUNK, forearm], marker)
    assert visible > 0 and occluded == 0


def test_depth_noise_grows_with_distance_squared():
    sigma = 0.002
    camera = SyntheticCamera(INTRINSICS, RenderEffects(depth_noise_at_1m_m=sigma), seed=3)
    _, depth = camera.render([([], [])], 0.0)  # the wall only, at 2.4 m
    measured = depth[depth > 0].astype(float).std() / 1000.0
    expected = np.sqrt((sigma * WALL_DEPTH_M**2) ** 2 + 0.001**2 / 12)  # + quantization
    assert measured == pytest.approx(expected, rel=0.05)


def test_dropouts_and_noise_follow_the_preset():
    camera = SyntheticCamera(INTRINSICS, EFFECT_PRESETS["hard"], seed=4)
    color, depth = camera.render([([TRUNK], [])] * 3, 0.0)
    invalid = (depth == 0).mean()
    assert EFFECT_PRESETS["hard"].depth_dropout <= invalid < 0.05
    assert color.dtype == np.uint8 and depth.dtype == np.uint16
    assert color.shape == (480, 848, 3) and depth.shape == (480, 848)


def test_seeded_rendering_is_reproducible():
    renders = [
        SyntheticCamera(INTRINSICS, EFFECT_PRESETS["easy"], seed=9).render([([TRUNK], [])], 0.3)
        for _ in range(2)
    ]
    np.testing.assert_array_equal(renders[0][0], renders[1][0])
    np.testing.assert_array_equal(renders[0][1], renders[1][1])


def test_bad_settings():
    with pytest.raises(RenderError, match="motion_blur_samples"):
        RenderEffects(motion_blur_samples=0)
    with pytest.raises(RenderError, match="must be >= 0"):
        RenderEffects(color_noise=-1)


def test_low_contrast_effects_grey_markers_uneven_light_and_depth_holes():
    """Grey markers are painted at `marker_grey` of the white; the light falls off from
    the upper left corner by `uneven_light`; a marker in a depth hole has no depth over
    itself and a rim, while the scene's true depth (ground truth) keeps it."""
    marker = MarkerPatch("m", np.array([0.0, 0.0, 0.866]), TOWARD_CAMERA)
    pixel = np.rint(project_points(marker.center[None], INTRINSICS)[0]).astype(int)
    grey = SyntheticCamera(INTRINSICS, RenderEffects(marker_grey=0.6), seed=0)
    white = SyntheticCamera(INTRINSICS, RenderEffects(), seed=0)
    painted = [
        c.render([([TRUNK], [marker])], 0.0)[0][pixel[1], pixel[0]].astype(float)
        for c in (grey, white)
    ]
    np.testing.assert_allclose(painted[0], 0.6 * painted[1], atol=1.0)
    lit = SyntheticCamera(INTRINSICS, RenderEffects(uneven_light=0.4), seed=0)
    wall = lit.render([([], [])], 0.0)[0].astype(float).mean(axis=2)
    assert wall[0, 0] / wall[-1, -1] == pytest.approx(1 / 0.6, rel=0.03)
    holed = SyntheticCamera(INTRINSICS, RenderEffects(marker_depth_holes=1.0), seed=0)
    _, depth = holed.render([([TRUNK], [marker])], 0.0)
    u, v = pixel
    assert (depth[v - 4 : v + 5, u - 4 : u + 5] == 0).all()  # the ~9 px marker and its rim
    assert (depth[v - 20 : v - 15, u - 20 : u - 15] > 0).all()  # the trunk around it
    assert holed.true_depth_m[v, u] == pytest.approx(marker.center[2], abs=1e-6)
    assert EFFECT_PRESETS["low_contrast"].marker_grey < 1.0
    with pytest.raises(RenderError, match="marker_grey"):
        RenderEffects(marker_grey=0.0)
    with pytest.raises(RenderError, match="probability"):
        RenderEffects(marker_depth_holes=1.5)
