"""Blob detection of the white markers in one area of an RGBD frame.

Per area: pixels whose aligned depth is outside the area's depth range are
background (pixels without depth are kept); the grey image is blurred, contrast-equalized
(CLAHE) and thresholded; connected components are kept when their area,
circularity (4 pi A / P^2) and convexity (A / hull area) pass the area's
limits. Centroids are sub-pixel: over the blob grown by one pixel, weighted
by brightness above the local background, so partly covered edge pixels count
in proportion to their coverage. Connected components
replace `cv2.SimpleBlobDetector`, which re-thresholds the image many times
(measured: benchmarks/bench_tracker.py).

Pixels are (u, v) in the full color image (OpenCV convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from marker_tracker.config import Area

_GROW = np.ones((3, 3), np.uint8)  # one-pixel growth of a blob (8-connected)


@dataclass(frozen=True)
class Blobs:
    """Detected blobs: centers (n, 2) [u, v] px in the full image, areas (n,) px."""

    centers: np.ndarray
    areas: np.ndarray

    @staticmethod
    def empty() -> Blobs:
        """No blob."""
        return Blobs(np.zeros((0, 2)), np.zeros(0))


def _crop(image: np.ndarray, rect: tuple[int, int, int, int]) -> tuple[np.ndarray, int, int]:
    x0, y0, x1, y1 = rect
    h, w = image.shape[:2]
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, w - 1), min(y1, h - 1)
    return image[y0 : y1 + 1, x0 : x1 + 1], x0, y0


def area_mask(
    color_bgr: np.ndarray, depth: np.ndarray, depth_scale_m: float, area: Area
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The area's filtered grey image and binary mask (crop of the area) and the crop's
    top-left pixel (x0, y0): what blob detection sees (and the set-up page previews)."""
    f = area.filters
    color, x0, y0 = _crop(color_bgr, area.rect_px)
    if color.size == 0:
        empty = np.zeros((0, 0), np.uint8)
        return empty, empty, x0, y0
    depth_crop, _, _ = _crop(depth, area.rect_px)
    gray = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    near, far = (int(d / depth_scale_m) for d in f.depth_range_m)
    # pixels without depth (0) are unknown, not background: a marker keeps its dropouts
    background = (depth_crop > 0) & ((depth_crop < near) | (depth_crop > far))
    gray = gray.copy()
    gray[background] = 0
    if f.blur_kernel_px:
        gray = cv2.GaussianBlur(gray, (f.blur_kernel_px, f.blur_kernel_px), 0)
    if f.clahe_clip:
        clahe = cv2.createCLAHE(clipLimit=f.clahe_clip, tileGridSize=(f.clahe_tile, f.clahe_tile))
        gray = clahe.apply(gray)
    low, high = f.threshold
    mask = ((gray >= low) & (gray <= high)).astype(np.uint8)
    return gray, mask, x0, y0


def detect_blobs(
    color_bgr: np.ndarray, depth: np.ndarray, depth_scale_m: float, area: Area
) -> Blobs:
    """Blobs of one area (see the module docstring)."""
    f = area.filters
    gray, mask, x0, y0 = area_mask(color_bgr, depth, depth_scale_m, area)
    if mask.size == 0:
        return Blobs.empty()
    # labels without statistics and one contour pass: on these small areas OpenCV's
    # statistics cost 5x the labelling itself (measured: benchmarks/bench_tracker.py)
    count, labels = cv2.connectedComponents(mask, connectivity=8)
    if count <= 1:
        return Blobs.empty()
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    centers, areas, kept = [], [], []
    min_area, max_area = f.blob_area_px
    shapes = f.circularity > 0 or f.convexity > 0
    for contour, (_, _, _, parent) in zip(contours, hierarchy[0], strict=True):
        if parent >= 0:
            continue  # a hole's boundary; every component has one outer boundary
        left, top, width, height = cv2.boundingRect(contour)
        label = labels[contour[0, 0, 1], contour[0, 0, 0]]
        pixels = np.count_nonzero(labels[top : top + height, left : left + width] == label)
        if not (min_area <= pixels <= max_area):
            continue
        if shapes:
            perimeter = cv2.arcLength(contour, True)
            contour_area = max(cv2.contourArea(contour), float(pixels))
            circularity = 4 * np.pi * contour_area / max(perimeter * perimeter, 1e-9)
            hull = cv2.contourArea(cv2.convexHull(contour))
            convexity = contour_area / hull if hull > 0 else 1.0
            if circularity < f.circularity or convexity < f.convexity:
                continue
        centers.append(_subpixel_center(gray, labels, label, left, top, width, height))
        areas.append(float(pixels))
        kept.append(label)
    if not centers:
        return Blobs.empty()
    order = np.argsort(kept)  # label order: raster order of each blob's first pixel
    centers = np.array(centers, dtype=np.float64)[order] + np.array([x0, y0])
    return Blobs(centers, np.array(areas)[order])


def _subpixel_center(
    gray: np.ndarray, labels: np.ndarray, label: int, left: int, top: int, width: int, height: int
) -> tuple[float, float]:
    """Centroid of a blob weighted by brightness above the local background.

    The blob grows by one pixel so that partly covered edge pixels, darker
    than the threshold, count in proportion to their coverage.
    """
    h, w = gray.shape
    r0, r1 = max(top - 2, 0), min(top + height + 2, h)
    c0, c1 = max(left - 2, 0), min(left + width + 2, w)
    patch = gray[r0:r1, c0:c1].astype(np.float64)
    grown = cv2.dilate((labels[r0:r1, c0:c1] == label).view(np.uint8), _GROW).view(bool)
    outside = ~grown
    ring_size = np.count_nonzero(outside)
    background = patch[outside].sum() / ring_size if ring_size else patch.min()
    weights = patch - background
    weights[outside | (weights < 0.0)] = 0.0
    total = weights.sum()
    u = weights.sum(axis=0) @ np.arange(c0, c1, dtype=np.float64)
    v = weights.sum(axis=1) @ np.arange(r0, r1, dtype=np.float64)
    return float(u / total), float(v / total)


def global_blob_ids(blobs: list[Blobs], tolerance_px: float = 1.0) -> list[np.ndarray]:
    """An id per blob of each area's Blobs; blobs within tolerance_px (the same physical
    blob seen by two overlapping areas) share one id, the first one's."""
    centers = np.concatenate([b.centers for b in blobs]) if blobs else np.zeros((0, 2))
    ids = np.arange(centers.shape[0])
    if centers.shape[0] > 1:
        close = np.linalg.norm(centers[:, None] - centers[None], axis=2) <= tolerance_px
        ids = np.argmax(close, axis=1)  # the first blob within the tolerance (maybe itself)
    return np.split(ids, np.cumsum([b.centers.shape[0] for b in blobs])[:-1])
