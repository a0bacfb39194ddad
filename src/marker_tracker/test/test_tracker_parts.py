"""Parts of the tracker: the pixel Kalman filters against the textbook update, the
optical-flow window."""

import numpy as np

from marker_tracker.config import Area, TrackerConfig, TrackingSettings
from marker_tracker.tracker import _PixelKalman, flow_window
from rgbd_camera.synthetic import d455_color_intrinsics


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
    assert flow_window(config, intrinsics, settings) == (300 - margin, 100 - margin,
                                                         501 + margin, 301 + margin)  # fmt: skip
    edge = TrackerConfig((Area("c", (0, 0, 847, 479), ("m3",)),))
    assert flow_window(edge, intrinsics, settings) == (0, 0, 848, 480)  # clipped to the image
