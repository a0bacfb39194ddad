"""Pinhole camera model with lens distortion: project 3D points, deproject pixels.

Points are in the camera's optical frame (metres, x right, y down, z
forward); pixels (n, 2) are [u, v] (OpenCV convention). Distortion follows
OpenCV's `plumb_bob` (k1, k2, p1, p2, k3), applied with `cv2.projectPoints`
and inverted with `cv2.undistortPoints`. For aligned depth, use the *color*
stream's intrinsics (the depth was resampled into the color image).
"""

from __future__ import annotations

import cv2
import numpy as np

from rgbd_camera.frames import CameraIntrinsics


def project_points(points_m: np.ndarray, intrinsics: CameraIntrinsics) -> np.ndarray:
    """Pixels (n, 2) [u, v] of camera-frame points (n, 3) through the lens model."""
    points = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
    if points.shape[0] == 0:
        return np.zeros((0, 2))
    pixels, _ = cv2.projectPoints(
        points,
        np.zeros(3),
        np.zeros(3),
        intrinsics.matrix,
        np.asarray(intrinsics.distortion_coeffs),
    )
    return pixels.reshape(-1, 2)


def deproject_pixels(
    pixels: np.ndarray, depth_m: np.ndarray, intrinsics: CameraIntrinsics
) -> np.ndarray:
    """Camera-frame points (n, 3) of pixels (n, 2) at depths z (n,) m; NaN depth -> NaN."""
    pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    if pixels.shape[0] == 0:
        return np.zeros((0, 3))
    coefficients = np.asarray(intrinsics.distortion_coeffs)
    normalized = cv2.undistortPoints(pixels, intrinsics.matrix, coefficients).reshape(-1, 2)
    z = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    return np.column_stack([normalized[:, 0] * z, normalized[:, 1] * z, z])
