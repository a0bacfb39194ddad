"""rigid_fit against a known rotation and translation."""

import numpy as np
import pytest

from rgbd_camera.rigid import rigid_fit


def rotation_about(axis, angle):
    """Rodrigues' formula, independent of the SVD fit."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * cross + (1 - np.cos(angle)) * cross @ cross


def test_recovers_a_known_transform_and_never_reflects():
    rng = np.random.default_rng(0)
    source = rng.normal(0, 0.1, (5, 3))
    rotation, translation = rotation_about((1, 2, -0.5), 2.4), np.array([0.3, -0.1, 1.2])
    r, t = rigid_fit(source, source @ rotation.T + translation)
    np.testing.assert_allclose(r, rotation, atol=1e-12)
    np.testing.assert_allclose(t, translation, atol=1e-12)
    mirrored = source * (1, 1, -1)  # the best proper rotation, not the mirror
    r, _ = rigid_fit(source, mirrored)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_refuses_too_few_or_unpaired_points():
    with pytest.raises(ValueError, match="at least 3"):
        rigid_fit(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="paired"):
        rigid_fit(np.zeros((4, 3)), np.zeros((3, 3)))
