"""Automatic filter tuning: per area, the filters that find exactly the labelled markers.

On the labelled frame, every filter of a grid is tried per area: a grey threshold alone
(global), or with a least contrast above the local background (`local_contrast_px`, two
disc sizes from the markers' size; `min_contrast`), each with and without CLAHE and
blur, loose or strict on circularity (0.1 or 0.5: a square marker is 0.79, a highlight
along a limb's edge far less), on the luminance or the least colour channel
(`least_channel`: grey markers on skin), over every grey level. At each level, blobs
under `SMALLEST_SHARE` of the smallest labelled marker's blob are no markers (the least
blob area of those filters: a highlight's speck beside a marker would otherwise push the
level up to the markers' own). Scored: most labelled markers with their own blob within
`match_px` (a blob serves one marker), then fewest other blobs; among a family's levels
that score best, the middle of their first run (so that a lighting change moves neither
end past the markers). The families' choices then compete on the frames that follow,
where no label says where the markers are: each labelled marker is carried from frame to
frame to the nearest blob within `follow_px`. A family whose run spans fewer than
`NARROWEST_RUN` grey levels only wins when no other is left (the markers' level moves that
much over a session: it once chose a threshold 5 levels under a marker, which lost it for
40 % of a session); then the fewest marker-frames without a blob plus blobs without a
marker win (filters that lose a marker, or pass the skin, under the light of the next
poses), then a local-contrast family before a global one, then the longer run, then fewer
of CLAHE and blur (whose reshaped intensities move the sub-pixel centroids). Blob areas
follow from the markers' size at their depth: a 2 cm marker (`MARKER_SIZE_M`) is
fx * 0.02 / z pixels wide.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import product

import numpy as np

from marker_tracker.config import Area, AreaFilters, TrackerConfig
from marker_tracker.detection import Blobs, FilteredArea, blobs_of, filter_area
from rgbd_camera.frames import RgbdFrame

MARKER_SIZE_M = 0.02
FOLLOWING_FRAMES = 30  # frames after the labelled one that tuning checks the filters on
GREY_STEP = 5
GREY_LEVELS = tuple(range(60, 251, GREY_STEP))  # grey levels
# a family whose best levels span fewer grey levels than this is fragile: the markers' own
# level moves that much over a session (light, pose), so it competes only without others
NARROWEST_RUN = 20
CONTRASTS = (8, 16, 24, 32, 48, 64)  # grey levels above the local background
# a blob under this share of the smallest labelled marker's blob (at the same filters) is
# no marker: the least blob area each level of the grid gets
SMALLEST_SHARE = 0.3


@dataclass(frozen=True)
class AreaTuning:
    """What the chosen filters of one area do: labelled markers found / labelled and other
    blobs on the labelled frame; over the following frames, marker-frames without a blob
    (`missed_following`) and blobs followed by no marker (`extra_following`)."""

    area: str
    filters: AreaFilters
    found: int
    labelled: int
    extra_blobs: int
    missed_following: int
    extra_following: int


def _marker_width_px(frame: RgbdFrame, pixels: np.ndarray) -> np.ndarray:
    """Expected width (px) of a 2 cm marker at each labelled pixel's depth (the median
    valid depth within 7 px; 1 m without one)."""
    widths = []
    for u, v in pixels:
        cu, cv = round(u), round(v)
        window = frame.depth[max(cv - 7, 0) : cv + 8, max(cu - 7, 0) : cu + 8]
        valid = window[window > 0]
        z = float(np.median(valid)) * frame.depth_scale_m if valid.size else 1.0
        widths.append(frame.intrinsics.fx * MARKER_SIZE_M / max(z, 0.1))
    return np.array(widths)


def _matched(centers: np.ndarray, pixels: np.ndarray, match_px: float) -> list[int]:
    """The blobs (indices into centers) of labelled pixels with a blob of their own within
    match_px (nearest pairs first)."""
    if not len(centers) or not len(pixels):
        return []
    distance = np.linalg.norm(pixels[:, None] - centers[None], axis=2)
    pairs = sorted(zip(*np.nonzero(distance <= match_px), strict=True), key=lambda p: distance[p])
    used_label, used_blob = set(), []
    for i, j in pairs:
        if i not in used_label and j not in used_blob:
            used_label.add(i)
            used_blob.append(int(j))
    return used_blob


def _candidates(base: AreaFilters, width_px: np.ndarray) -> list[tuple[AreaFilters, tuple]]:
    """Filter families (all threshold levels of one family share the last tuple)."""
    smallest = float(width_px.min()) if width_px.size else 8.0
    largest = float(width_px.max()) if width_px.size else 8.0
    areas = (max(2.0, 0.25 * smallest**2), max(8.0, 2.5 * largest**2))
    windows = sorted({int(2 * np.ceil(k * largest / 2) + 1) for k in (1.3, 1.8)})
    families = []
    local = [(0, 0)] + [(w, c) for w in windows for c in CONTRASTS]
    for (window, contrast), clahe, blur, round_, least in product(
        local, (0.0, 2.0), (0, 3), (0.1, 0.5), (False, True)
    ):
        for level in GREY_LEVELS:
            filters = replace(
                base,
                threshold=(level, 255),
                blob_area_px=areas,
                local_contrast_px=window,
                min_contrast=contrast,
                clahe_clip=clahe,
                blur_kernel_px=blur,
                circularity=round_,
                least_channel=least,
            )
            families.append((filters, (window, contrast, clahe, blur, round_, least)))
    return families


def _filtered(area: Area, frame: RgbdFrame, cache: dict) -> FilteredArea:
    """`filter_area` of the area on the frame, once per frame and image filters."""
    f = area.filters
    key = (id(frame), f.local_contrast_px, f.clahe_clip, f.blur_kernel_px, f.least_channel)
    if key not in cache:
        cache[key] = filter_area(frame.color_bgr, frame.depth, frame.depth_scale_m, area)
    return cache[key]


def _follow(
    area: Area, pixels: np.ndarray, frames: list[RgbdFrame], follow_px: float, cache: dict
) -> tuple[int, int]:
    """Marker-frames without a blob and blobs without a marker when each labelled marker
    is carried from frame to frame to the nearest blob within follow_px (a marker without
    one stays where it was)."""
    positions = pixels.copy()
    missed = extra = 0
    for frame in frames:
        centers = blobs_of(_filtered(area, frame, cache), area.filters).centers
        free = np.ones(len(centers), dtype=bool)
        moved = np.zeros(len(positions), dtype=bool)
        if len(centers) and len(positions):
            distance = np.linalg.norm(positions[:, None] - centers[None], axis=2)
            for i, j in sorted(
                zip(*np.nonzero(distance <= follow_px), strict=True), key=lambda p: distance[p]
            ):
                if free[j] and not moved[i]:
                    positions[i] = centers[j]
                    free[j], moved[i] = False, True
        missed += int((~moved).sum())
        extra += int(free.sum())
    return missed, extra


def tune_area(
    area: Area,
    labelled: RgbdFrame,
    pixels: np.ndarray,
    following: list[RgbdFrame],
    match_px: float = 3.0,
    others: np.ndarray | None = None,
    follow_px: float = 12.0,
) -> AreaTuning:
    """The best filters of one area (module docstring); pixels: (k, 2) labels of its
    markers inside it; others: (m, 2) labels of other areas' markers (their blobs, where
    areas overlap, are not extra); following: the frames after the labelled one."""
    others = np.zeros((0, 2)) if others is None else others
    width = _marker_width_px(labelled, pixels)
    scored: dict[tuple, list[tuple[tuple[int, int], AreaFilters]]] = {}
    cache: dict = {}
    for filters, family in _candidates(area.filters, width):
        blobs = blobs_of(_filtered(replace(area, filters=filters), labelled, cache), filters)
        own = _matched(blobs.centers, pixels, match_px)
        if own:  # blobs far smaller than the markers' own at this level are not markers
            smallest = max(filters.blob_area_px[0], SMALLEST_SHARE * float(blobs.areas[own].min()))
            filters = replace(filters, blob_area_px=(smallest, filters.blob_area_px[1]))
            keep = blobs.areas >= smallest
            blobs = Blobs(blobs.centers[keep], blobs.areas[keep])
        found = len(_matched(blobs.centers, pixels, match_px))
        extra = len(blobs.centers) - found - len(_matched(blobs.centers, others, match_px))
        scored.setdefault(family, []).append(((found, -extra), filters))
    best = max(max(score for score, _ in runs) for runs in scored.values())
    finalists = []
    for runs in scored.values():
        top = [i for i, (score, _) in enumerate(runs) if score == best]
        if not top:
            continue
        first = last = top[0]  # the first run of best levels, its middle
        while last + 1 < len(runs) and runs[last + 1][0] == best:
            last += 1
        filters = runs[(first + last) // 2][1]
        trial = replace(area, filters=filters)
        missed, extra = _follow(trial, pixels, following, follow_px, cache)
        simple = (filters.clahe_clip > 0) + (filters.blur_kernel_px > 0)
        narrow = GREY_STEP * (last - first) < NARROWEST_RUN
        key = (narrow, missed + extra, filters.local_contrast_px == 0, first - last, simple)
        finalists.append((key, filters, missed, extra))
    _, filters, missed, extra = min(finalists, key=lambda f: f[0])
    return AreaTuning(area.name, filters, best[0], len(pixels), -best[1], missed, extra)


def tune_filters(
    config: TrackerConfig,
    labelled: RgbdFrame,
    labels: dict[str, tuple[float, float]],
    following: list[RgbdFrame] = (),
    match_px: float = 3.0,
) -> tuple[TrackerConfig, list[AreaTuning]]:
    """`config` with each area's filters tuned on the labelled frame (labels: marker
    name -> [u, v] px) and the `following` frames (consecutive, after the labelled one);
    and what each area's filters do."""
    areas, report = [], []
    for area in config.areas:
        x0, y0, x1, y1 = area.rect_px
        own = np.array([labels[m] for m in area.markers if m in labels], dtype=float)
        own = own.reshape(-1, 2)
        inside = (own[:, 0] >= x0) & (own[:, 0] <= x1) & (own[:, 1] >= y0) & (own[:, 1] <= y1)
        others = [p for m, p in labels.items() if m not in area.markers]
        others = np.array(others, dtype=float).reshape(-1, 2)
        tuning = tune_area(area, labelled, own[inside], list(following), match_px, others)
        areas.append(replace(area, filters=tuning.filters))
        report.append(tuning)
    return replace(config, areas=tuple(areas)), report
