"""Projection and deprojection invert each other and match the pinhole formula."""

import numpy as np

from rgbd_camera.camera_model import deproject_pixels, project_points
from rgbd_camera.frames import CameraIntrinsics
from rgbd_camera.synthetic import d455_color_intrinsics


def test_round_trip_through_the_distorted_lens():
    intrinsics = d455_color_intrinsics()
    rng = np.random.default_rng(0)
    points = np.column_stack(
        [rng.uniform(-0.5, 0.5, 50), rng.uniform(-0.3, 0.3, 50), rng.uniform(0.5, 2.0, 50)]
    )
    pixels = project_points(points, intrinsics)
    np.testing.assert_allclose(
        deproject_pixels(pixels, points[:, 2], intrinsics), points, atol=1e-6
    )


def test_without_distortion_it_is_the_pinhole_formula():
    intrinsics = CameraIntrinsics(848, 480, 420.0, 410.0, 424.0, 240.0)
    point = np.array([[0.1, -0.05, 0.8]])
    u, v = project_points(point, intrinsics)[0]
    assert np.isclose(u, 420.0 * 0.1 / 0.8 + 424.0) and np.isclose(v, 410.0 * -0.05 / 0.8 + 240.0)


def test_missing_depth_gives_nan_and_empty_input_gives_empty_output():
    intrinsics = d455_color_intrinsics()
    out = deproject_pixels(np.array([[400.0, 200.0]]), np.array([np.nan]), intrinsics)
    assert np.isnan(out).all()
    assert deproject_pixels(np.zeros((0, 2)), np.zeros(0), intrinsics).shape == (0, 3)
    assert project_points(np.zeros((0, 3)), intrinsics).shape == (0, 2)
