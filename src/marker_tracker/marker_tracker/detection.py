"""Blob detection of the white markers in one area of an RGBD frame.

Per area: pixels whose aligned depth is outside the area's depth range are
background (pixels without depth are kept); the grey image (the luminance, or the
least colour channel: `grey_image`) is blurred,
contrast-equalized (CLAHE) and thresholded, and with `local_contrast_px` a pixel
must also stand `min_contrast` grey levels above its local background (a white
top-hat: the image minus its grey opening by a disc of that diameter, which keeps
what is brighter than its surroundings and smaller than the disc: a grey marker on
lit skin, where no global grey level separates the markers from the brightest skin
under uneven light; the grey level keeps out darker small things, a handle's
highlight). Connected components are kept when their area, circularity
(4 pi A / P^2) and convexity (A / hull area) pass the area's limits. Centroids
are sub-pixel: over the blob grown by one pixel, weighted by brightness above
the local background, so partly covered edge pixels count in proportion to their
coverage. `cv2.SimpleBlobDetector` with the same
criteria on the same masked areas takes about half the time but gives
binary-moment centroids, 2.5x farther from the true marker pixels at the
median (0.20 instead of 0.08 px) and without the pixel counts that tell two
markers' merged blobs (measured: benchmarks/bench_tracker.py).

Pixels are (u, v) in the full color image (OpenCV convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from marker_tracker.config import Area, AreaFilters

_GROW = np.ones((3, 3), np.uint8)  # one-pixel growth of a blob (8-connected)
_GROW_TWICE = np.ones((5, 5), np.uint8)  # two pixels: the background ring's outer edge


@dataclass(frozen=True)
class Blobs:
    """Detected blobs: centers (n, 2) [u, v] px in the full image, areas (n,) px."""

    centers: np.ndarray
    areas: np.ndarray

    @staticmethod
    def empty() -> Blobs:
        """No blob."""
        return Blobs(np.zeros((0, 2)), np.zeros(0))


def _window(
    shape: tuple[int, ...], origin_px: tuple[int, int], depth_shape: tuple[int, ...], area: Area
) -> tuple[int, int, int, int]:
    """The area's rectangle (x0, y0, x1, y1), end exclusive, full-image pixels, clipped to
    an image of `shape` whose pixel [0, 0] is full-image pixel origin_px and to the depth."""
    ox, oy = origin_px
    x0, y0, x1, y1 = area.rect_px
    x0, y0 = max(x0, ox, 0), max(y0, oy, 0)
    x1 = min(x1 + 1, ox + shape[1], depth_shape[1])
    y1 = min(y1 + 1, oy + shape[0], depth_shape[0])
    return x0, y0, max(x1, x0), max(y1, y0)


@dataclass(frozen=True)
class FilteredArea:
    """An area's crop after the image filters, before the threshold: grey (uint8), its
    contrast above the local background (uint8; None without `local_contrast_px`) and
    the crop's top-left full-image pixel (x0, y0)."""

    gray: np.ndarray
    contrast: np.ndarray | None
    x0: int
    y0: int


def grey_image(color: np.ndarray, least_channel: bool, encoding: str = "bgr8") -> np.ndarray:
    """The grey image detection works on: the least of the three channels of a colour
    image (h, w, 3), or its luminance (bgr8 or rgb8 order)."""
    if least_channel:
        return cv2.min(cv2.min(color[:, :, 0], color[:, :, 1]), color[:, :, 2])
    code = cv2.COLOR_BGR2GRAY if encoding == "bgr8" else cv2.COLOR_RGB2GRAY
    return cv2.cvtColor(color, code)


def filter_area(
    image: np.ndarray,
    depth: np.ndarray,
    depth_scale_m: float,
    area: Area,
    origin_px: tuple[int, int] = (0, 0),
) -> FilteredArea:
    """The area's crop through depth range, blur, CLAHE and local contrast (what every
    threshold level of these filters starts from).

    image: bgr8 color (h, w, 3) or its grey image (h, w; `grey_image` with the area's
    `least_channel`), whose pixel [0, 0] is full-image pixel origin_px (a window of the
    frame); depth: the whole aligned depth image.
    """
    f = area.filters
    x0, y0, x1, y1 = _window(image.shape, origin_px, depth.shape, area)
    if x1 <= x0 or y1 <= y0:
        return FilteredArea(np.zeros((0, 0), np.uint8), None, x0, y0)
    crop = image[y0 - origin_px[1] : y1 - origin_px[1], x0 - origin_px[0] : x1 - origin_px[0]]
    gray = crop if crop.ndim == 2 else grey_image(crop, f.least_channel)
    depth_crop = depth[y0:y1, x0:x1]
    near, far = (int(d / depth_scale_m) for d in f.depth_range_m)
    # pixels without depth (0) are unknown, not background: a marker keeps its dropouts
    kept = cv2.inRange(depth_crop, near, far) | cv2.inRange(depth_crop, 0, 0)
    gray = cv2.bitwise_and(gray, kept)
    if f.blur_kernel_px:
        gray = cv2.GaussianBlur(gray, (f.blur_kernel_px, f.blur_kernel_px), 0)
    if f.clahe_clip:
        clahe = cv2.createCLAHE(clipLimit=f.clahe_clip, tileGridSize=(f.clahe_tile, f.clahe_tile))
        gray = clahe.apply(gray)
    contrast = None
    if f.local_contrast_px:
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (f.local_contrast_px,) * 2)
        contrast = cv2.morphologyEx(gray, cv2.MORPH_TOPHAT, disc)
    return FilteredArea(gray, contrast, x0, y0)


def threshold_mask(filtered: FilteredArea, filters: AreaFilters) -> np.ndarray:
    """The binary mask (0/255) of a filtered crop: grey within `threshold` and, with a
    contrast image, at least `min_contrast` above the local background."""
    low, high = filters.threshold
    if high >= 255:  # a plain threshold: 3x faster than a range
        mask = cv2.threshold(filtered.gray, low - 1, 255, cv2.THRESH_BINARY)[1]
    else:
        mask = cv2.inRange(filtered.gray, low, high)
    if filtered.contrast is not None and filters.min_contrast:
        mask &= cv2.threshold(filtered.contrast, filters.min_contrast - 1, 255, cv2.THRESH_BINARY)[
            1
        ]
    return mask


def area_mask(
    image: np.ndarray,
    depth: np.ndarray,
    depth_scale_m: float,
    area: Area,
    origin_px: tuple[int, int] = (0, 0),
) -> tuple[np.ndarray, np.ndarray, int, int]:
    """The area's filtered grey image and binary mask (0/255; crop of the area) and the
    crop's top-left pixel (x0, y0): what blob detection sees (and the set-up page previews);
    arguments as `filter_area`."""
    filtered = filter_area(image, depth, depth_scale_m, area, origin_px)
    if filtered.gray.size == 0:
        return filtered.gray, filtered.gray, filtered.x0, filtered.y0
    return filtered.gray, threshold_mask(filtered, area.filters), filtered.x0, filtered.y0


def detect_blobs(
    image: np.ndarray,
    depth: np.ndarray,
    depth_scale_m: float,
    area: Area,
    origin_px: tuple[int, int] = (0, 0),
) -> Blobs:
    """Blobs of one area (see the module docstring); image and origin_px as `area_mask`."""
    filtered = filter_area(image, depth, depth_scale_m, area, origin_px)
    return blobs_of(filtered, area.filters)


def blobs_of(filtered: FilteredArea, filters: AreaFilters) -> Blobs:
    """The blobs of a filtered crop under `filters`' threshold and shape limits."""
    f = filters
    if filtered.gray.size == 0:
        return Blobs.empty()
    gray, x0, y0 = filtered.gray, filtered.x0, filtered.y0
    mask = threshold_mask(filtered, f)
    # labels without statistics and one contour pass: on these small areas OpenCV's
    # statistics cost 5x the labelling itself (measured: benchmarks/bench_tracker.py)
    try:  # 16-bit labels: OpenCV dilates them (the centroids' rings)
        count, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_16U)
    except cv2.error:  # more than 65535 components (a noisy area): 32-bit labels
        count, labels = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    if count <= 1:
        return Blobs.empty()
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    sizes = np.bincount(labels.reshape(-1), minlength=count)  # pixels per label
    min_area, max_area = f.blob_area_px
    shapes = f.circularity > 0 or f.convexity > 0
    kept = []
    for contour, (_, _, _, parent) in zip(contours, hierarchy[0], strict=True):
        if parent >= 0:
            continue  # a hole's boundary; every component has one outer boundary
        label = int(labels[contour[0, 0, 1], contour[0, 0, 0]])
        pixels = int(sizes[label])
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
        kept.append(label)
    if not kept:
        return Blobs.empty()
    kept.sort()  # label order: raster order of each blob's first pixel
    centers = _subpixel_centers(gray, labels, count)[kept] + np.array([x0, y0])
    return Blobs(centers, sizes[kept].astype(np.float64))


def _subpixel_centers(gray: np.ndarray, labels: np.ndarray, count: int) -> np.ndarray:
    """Centroid (count, 2) [u, v] px in the crop of every label, weighted by brightness
    above the label's local background (the mean of the ring two pixels out).

    Each blob grows by one pixel so that partly covered edge pixels, darker than the
    threshold, count in proportion to their coverage. All labels at once: one dilation
    per ring and weighted counts, instead of a patch per blob.
    """
    dilatable = labels if labels.dtype == np.uint16 else labels.astype(np.float32)
    outer = cv2.dilate(dilatable, _GROW_TWICE)
    points = cv2.findNonZero(outer)  # only the blobs and their rings: a few % of the area
    u, v = points[:, 0, 0], points[:, 0, 1]
    grown = cv2.dilate(dilatable, _GROW)[v, u].astype(np.intp)
    values = gray[v, u].astype(np.float64)
    ring = grown == 0
    ring_labels = outer[v, u][ring].astype(np.intp)
    ring_sizes = np.maximum(np.bincount(ring_labels, minlength=count), 1)
    background = np.bincount(ring_labels, weights=values[ring], minlength=count) / ring_sizes
    weights = np.maximum(values - background[grown], 0.0)
    weights[ring] = 0.0
    total = np.bincount(grown, weights=weights, minlength=count)
    flat = total <= 0.0  # no pixel brighter than the ring: the plain centroid
    weights[flat[grown] & ~ring] = 1.0
    total = np.bincount(grown, weights=weights, minlength=count)
    with np.errstate(invalid="ignore", divide="ignore"):  # label 0: the background
        center_u = np.bincount(grown, weights=weights * u, minlength=count) / total
        center_v = np.bincount(grown, weights=weights * v, minlength=count) / total
    return np.column_stack([center_u, center_v])


def global_blob_ids(blobs: list[Blobs], tolerance_px: float = 1.0) -> list[np.ndarray]:
    """An id per blob of each area's Blobs; blobs within tolerance_px (the same physical
    blob seen by two overlapping areas) share one id, the first one's."""
    centers = np.concatenate([b.centers for b in blobs]) if blobs else np.zeros((0, 2))
    ids = np.arange(centers.shape[0])
    if centers.shape[0] > 1:
        close = np.linalg.norm(centers[:, None] - centers[None], axis=2) <= tolerance_px
        ids = np.argmax(close, axis=1)  # the first blob within the tolerance (maybe itself)
    return np.split(ids, np.cumsum([b.centers.shape[0] for b in blobs])[:-1])
