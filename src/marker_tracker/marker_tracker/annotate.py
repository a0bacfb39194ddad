"""Annotated color images: areas, markers with their status and names (OpenCV drawing).

`annotate(color_bgr, markers, areas)` returns a copy of a bgr8 image with each
area's rectangle and each marker as a circle coloured by status (green
detected, yellow predicted, cyan model-corrected; lost markers are not
drawn) and its name; `annotate_frame(frame, markers, areas)` the same on an
RGBD frame of either color encoding.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from marker_tracker.config import Area
from rgbd_camera.frames import (
    MARKER_DETECTED,
    MARKER_MODEL_CORRECTED,
    MARKER_PREDICTED,
    LabelledMarkers,
    RgbdFrame,
)

STATUS_COLORS_BGR = {
    MARKER_DETECTED: (0, 200, 0),
    MARKER_PREDICTED: (0, 220, 255),
    MARKER_MODEL_CORRECTED: (255, 200, 0),
}
AREA_COLOR_BGR = (200, 120, 40)


def annotate(
    color_bgr: np.ndarray, markers: LabelledMarkers, areas: Sequence[Area] = ()
) -> np.ndarray:
    """A bgr8 copy of `color_bgr` (h, w, 3) with areas and markers drawn."""
    image = np.ascontiguousarray(color_bgr).copy()
    for area in areas:
        x0, y0, x1, y1 = area.rect_px
        cv2.rectangle(image, (x0, y0), (x1, y1), AREA_COLOR_BGR, 1)
        cv2.putText(
            image,
            area.name,
            (x0 + 2, y0 + 12),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            AREA_COLOR_BGR,
            1,
            cv2.LINE_AA,
        )
    for name, (u, v), status in zip(markers.names, markers.pixels, markers.status, strict=True):
        color = STATUS_COLORS_BGR.get(int(status))
        if color is None or not (np.isfinite(u) and np.isfinite(v)):
            continue
        center = (round(float(u)), round(float(v)))
        cv2.circle(image, center, 6, color, 1, cv2.LINE_AA)
        cv2.putText(
            image,
            name,
            (center[0] + 7, center[1] - 5),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.35,
            color,
            1,
            cv2.LINE_AA,
        )
    return image


def annotate_frame(
    frame: RgbdFrame, markers: LabelledMarkers, areas: Sequence[Area] = ()
) -> np.ndarray:
    """`annotate` on a frame's color image (bgr8 or rgb8); returns bgr8."""
    return annotate(frame.color_bgr, markers, areas)
