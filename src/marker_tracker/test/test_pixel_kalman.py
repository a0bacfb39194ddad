"""The per-marker constant-velocity Kalman filters, against the textbook update."""

import numpy as np

from marker_tracker.tracker import _PixelKalman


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
