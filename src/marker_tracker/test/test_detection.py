"""Blob detection on rendered RGBD frames: sub-pixel centres, depth and size filters."""

import numpy as np
import pytest

from marker_tracker.config import Area, AreaFilters
from marker_tracker.detection import detect_blobs
from rgbd_camera.camera_model import project_points
from rgbd_camera.synthetic import (
    EFFECT_PRESETS,
    Capsule,
    MarkerPatch,
    SyntheticCamera,
    d455_color_intrinsics,
)

INTRINSICS = d455_color_intrinsics()
TRUNK = Capsule(np.array([0.0, -0.25, 1.0]), np.array([0.0, 0.25, 1.0]), 0.13, (0.3, 0.3, 0.35))
FACING = np.array([0.0, 0.0, -1.0])
CENTERS = np.array([[0.0, 0.0, 0.866], [0.05, -0.1, 0.872], [-0.06, 0.12, 0.88]])
FILTERS = AreaFilters(threshold=(215, 255), blob_area_px=(3, 200), clahe_clip=0.0, blur_kernel_px=0)
AREA = Area("thorax", (300, 100, 550, 400), ("a", "b", "c"), FILTERS)


def render(markers, preset="easy", capsules=(TRUNK,)):
    camera = SyntheticCamera(INTRINSICS, EFFECT_PRESETS[preset], seed=1)
    return camera.render([(list(capsules), markers)], 0.0)


@pytest.mark.parametrize("preset", ["ideal", "easy", "hard"])
def test_every_marker_is_found_at_its_projection(preset):
    color, depth = render([MarkerPatch(str(i), c, FACING) for i, c in enumerate(CENTERS)], preset)
    blobs = detect_blobs(color, depth, 0.001, AREA)
    expected = project_points(CENTERS, INTRINSICS)
    assert blobs.centers.shape == (3, 2)
    for center in expected:
        distances = np.linalg.norm(blobs.centers - center, axis=1)
        assert distances.min() < 0.3  # px; intensity-weighted sub-pixel centroid


def test_depth_range_removes_the_background():
    far = MarkerPatch("far", np.array([0.3, -0.2, 2.3]), FACING)  # on the back wall
    near = MarkerPatch("near", CENTERS[0], FACING)
    color, depth = render([far, near])
    area = Area("all", (0, 0, 847, 479), ("near",), FILTERS)
    blobs = detect_blobs(color, depth, 0.001, area)
    assert blobs.centers.shape[0] == 1
    np.testing.assert_allclose(
        blobs.centers[0], project_points(near.center[None], INTRINSICS)[0], atol=0.3
    )


def test_blob_size_limits():
    big = MarkerPatch("big", CENTERS[0], FACING, size_m=0.08)  # a white patch, not a marker
    color, depth = render([big, MarkerPatch("ok", CENTERS[1], FACING)])
    assert detect_blobs(color, depth, 0.001, AREA).centers.shape[0] == 1


def test_empty_and_black_frames():
    black = np.zeros((480, 848, 3), np.uint8)
    no_depth = np.zeros((480, 848), np.uint16)
    assert detect_blobs(black, no_depth, 0.001, AREA).centers.shape == (0, 2)
    outside = Area("outside", (900, 500, 950, 600), ("x",), FILTERS)
    assert detect_blobs(black, no_depth, 0.001, outside).centers.shape == (0, 2)


def test_a_grey_window_of_the_frame_gives_the_same_blobs():
    import cv2

    color, depth = render([MarkerPatch(str(i), c, FACING) for i, c in enumerate(CENTERS)], "easy")
    from_color = detect_blobs(color, depth, 0.001, AREA)
    gray = cv2.cvtColor(color, cv2.COLOR_BGR2GRAY)
    window = gray[80:420, 290:560]  # holds the area (300..550, 100..400); origin (290, 80)
    from_window = detect_blobs(window, depth, 0.001, AREA, origin_px=(290, 80))
    np.testing.assert_array_equal(from_window.centers, from_color.centers)
    np.testing.assert_array_equal(from_window.areas, from_color.areas)
    # a window that holds only part of the area (up to column 411, between the markers
    # at u 396 and 425): only the blobs inside it
    left = detect_blobs(gray[:, :412], depth, 0.001, AREA)
    np.testing.assert_array_equal(left.centers, from_color.centers[from_color.centers[:, 0] < 411])


def test_an_area_of_noise_with_more_components_than_16_bit_labels():
    """A checkerboard of single white pixels: ~90000 components, more than 16-bit labels
    hold; all below the blob size limit, so no blob and no error."""
    color = np.zeros((480, 848, 3), np.uint8)
    color[::2, ::2] = 255
    depth = np.full((480, 848), 900, np.uint16)
    area = Area("all", (0, 0, 847, 479), ("x",), FILTERS)
    assert detect_blobs(color, depth, 0.001, area).centers.shape == (0, 2)
    color[96:114, 96:114] = 0
    color[100:110, 100:110] = 255  # one marker-sized square among the noise
    blobs = detect_blobs(color, depth, 0.001, area)
    np.testing.assert_allclose(blobs.centers, [[104.5, 104.5]], atol=0.05)


def grey_markers_on_skin(centers: np.ndarray):
    """Grey markers (72 % of white) at `centers` (m) on a skin-coloured limb across the
    image under a lamp's falloff, facing away from the limb's axis: (color, depth, their
    projections, an area holding them named "0", "1", ...)."""
    from rgbd_camera.synthetic import RenderEffects

    skin = Capsule(np.array([-0.25, -0.2, 1.0]), np.array([0.25, 0.2, 1.0]), 0.16)
    normals = centers - np.array([[0.0, 0.0, 1.0]])
    markers = [
        MarkerPatch(str(i), c, n / np.linalg.norm(n))
        for i, (c, n) in enumerate(zip(centers, normals, strict=True))
    ]
    effects = RenderEffects(color_noise=2.0, marker_grey=0.72, uneven_light=0.35)
    color, depth = SyntheticCamera(INTRINSICS, effects, seed=2).render([([skin], markers)], 0.0)
    area = Area("trunk", (150, 20, 700, 460), tuple(m.name for m in markers), FILTERS)
    return color, depth, project_points(centers, INTRINSICS), area


def test_grey_markers_on_skin_under_uneven_light_are_found_by_local_contrast():
    """Grey markers (72 % of white) on a skin-coloured limb across the image under a
    lamp's falloff (markers at grey 124-158, the skin up to 149): no global grey
    threshold keeps every marker without keeping skin, while a least
    contrast above the local background (a top-hat by a disc twice the markers' size)
    with a loose grey level finds exactly the markers, at their projections."""
    from dataclasses import replace

    centers = np.array(
        [
            [-0.25, -0.2, 0.85],
            [0.0, 0.0, 0.842],
            [0.2, 0.16, 0.855],
            [0.12, 0.05, 0.845],
            [-0.1, -0.1, 0.845],
        ]
    )
    color, depth, expected, area = grey_markers_on_skin(centers)
    markers = area.markers

    def found(filters):
        blobs = detect_blobs(color, depth, 0.001, replace(area, filters=filters))
        hits = sum(
            np.linalg.norm(blobs.centers - e, axis=1).min() < 0.5
            for e in expected
            if len(blobs.centers)
        )
        return hits, len(blobs.centers) - hits

    for level in range(60, 250, 5):  # every global level misses a marker or keeps skin
        hits, extra = found(replace(FILTERS, threshold=(level, 255)))
        assert hits < len(markers) or extra > 0, level
    local = replace(FILTERS, threshold=(100, 255), local_contrast_px=19, min_contrast=16)
    assert found(local) == (len(markers), 0)


def test_the_least_colour_channel_lifts_grey_markers_off_skin():
    """The same grey markers on lit skin, seen in the least of the three colour channels
    (`least_channel`): skin's blue is below its red while a grey marker's channels are
    equal, so each marker stands 1.5x as far above its local background as in the
    luminance, and a least contrast of 32 levels still finds exactly the three markers
    where the luminance keeps one of them."""
    from dataclasses import replace

    from marker_tracker.detection import filter_area, grey_image

    centers = np.array([[-0.25, -0.2, 0.85], [0.0, 0.0, 0.842], [0.2, 0.16, 0.855]])
    color, depth, expected, area = grey_markers_on_skin(centers)
    markers = area.markers
    local = replace(FILTERS, threshold=(60, 255), local_contrast_px=19, min_contrast=32)

    def contrast_and_hits(least: bool) -> tuple[np.ndarray, int, int]:
        filters = replace(local, least_channel=least)
        filtered = filter_area(color, depth, 0.001, replace(area, filters=filters))
        at = np.round(expected - [filtered.x0, filtered.y0]).astype(int)
        blobs = detect_blobs(color, depth, 0.001, replace(area, filters=filters))
        hits = sum(
            len(blobs.centers) > 0 and np.linalg.norm(blobs.centers - e, axis=1).min() < 0.5
            for e in expected
        )
        return filtered.contrast[at[:, 1], at[:, 0]].astype(float), hits, len(blobs.centers)

    luminance, lum_hits, _ = contrast_and_hits(False)
    least, hits, blobs = contrast_and_hits(True)
    assert (least >= 1.5 * luminance).all(), (least, luminance)
    assert lum_hits < len(markers) and (hits, blobs) == (len(markers), len(markers))
    # the channel order does not matter; the luminance's does
    np.testing.assert_array_equal(grey_image(color, True), grey_image(color[..., ::-1], True))
    assert not np.array_equal(grey_image(color, False), grey_image(color, False, "rgb8"))
