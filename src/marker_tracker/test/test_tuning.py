"""Automatic filter tuning on rendered frames whose markers no default filter finds."""

import numpy as np

from marker_tracker.config import Area, AreaFilters, TrackerConfig, areas_as_dicts
from marker_tracker.detection import detect_blobs
from marker_tracker.tuning import tune_filters
from rgbd_camera.camera_model import project_points
from rgbd_camera.frames import RgbdFrame
from rgbd_camera.synthetic import (
    Capsule,
    MarkerPatch,
    RenderEffects,
    SyntheticCamera,
    d455_color_intrinsics,
)

INTRINSICS = d455_color_intrinsics()
SKIN = Capsule(np.array([-0.25, -0.2, 1.0]), np.array([0.25, 0.2, 1.0]), 0.16)
CENTERS = np.array(
    [
        [-0.25, -0.2, 0.85],
        [0.0, 0.0, 0.842],
        [0.2, 0.16, 0.855],
        [0.12, 0.05, 0.845],
        [-0.1, -0.1, 0.845],
    ]
)
NAMES = tuple(f"m{i}" for i in range(len(CENTERS)))
EFFECTS = RenderEffects(
    color_noise=2.0,
    depth_noise_at_1m_m=0.001,
    marker_grey=0.72,
    uneven_light=0.35,
    lighting_drift=0.05,
    lighting_period_s=1.0,
)


def frames(n: int) -> tuple[list[RgbdFrame], list[np.ndarray]]:
    """n frames of the markers on the limb moving 2 mm per frame to the right, and their
    true pixels."""
    camera = SyntheticCamera(INTRINSICS, EFFECTS, seed=4)
    out, pixels = [], []
    for i in range(n):
        shift = np.array([0.002 * i, 0.0, 0.0])
        skin = Capsule(SKIN.p0 + shift, SKIN.p1 + shift, SKIN.radius_m)
        centers = CENTERS + shift
        normals = centers - (np.array([0.0, 0.0, 1.0]) + shift)
        markers = [
            MarkerPatch(n, c, v / np.linalg.norm(v))
            for n, c, v in zip(NAMES, centers, normals, strict=True)
        ]
        color, depth = camera.render([([skin], markers)], i / 60.0)
        out.append(RgbdFrame(i, i, color, depth, 0.001, INTRINSICS))
        pixels.append(project_points(centers, INTRINSICS))
    return out, pixels


def test_tuning_finds_exactly_the_labelled_markers_on_every_frame():
    """The default filters (grey 150) find skin, the simulator's (215) nothing; tuned on
    the labelled frame and the 8 after it, the area's filters find every marker and
    nothing else on all 12 frames (lighting changing by +-5 %), and survive the YAML."""
    rendered, pixels = frames(12)
    area = Area("limb", (150, 20, 700, 460), NAMES, AreaFilters())
    config = TrackerConfig((area,))
    labels = {n: tuple(p) for n, p in zip(NAMES, pixels[0], strict=True)}

    def errors(filters: AreaFilters) -> tuple[int, int]:
        """(markers without a blob within 1 px, blobs without a marker) over every frame."""
        missed = extra = 0
        for frame, truth in zip(rendered, pixels, strict=True):
            blobs = detect_blobs(
                frame.color, frame.depth, 0.001, Area("a", area.rect_px, NAMES, filters)
            )
            near = [
                np.linalg.norm(blobs.centers - p, axis=1).min() < 1.0
                if len(blobs.centers)
                else False
                for p in truth
            ]
            missed += len(truth) - sum(near)
            extra += len(blobs.centers) - sum(near)
        return missed, extra

    assert errors(AreaFilters()) != (0, 0)
    assert errors(AreaFilters(threshold=(215, 255)))[0] == 12 * len(NAMES)
    tuned, report = tune_filters(config, rendered[0], labels, rendered[1:9])
    assert (report[0].found, report[0].labelled, report[0].extra_blobs) == (5, 5, 0)
    assert (report[0].missed_following, report[0].extra_following) == (0, 0)
    filters = tuned.areas[0].filters
    assert errors(filters) == (0, 0)
    again = TrackerConfig.from_dict({"areas": areas_as_dicts(tuned.areas)})
    assert errors(again.areas[0].filters) == (0, 0)
