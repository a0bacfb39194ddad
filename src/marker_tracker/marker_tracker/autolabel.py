"""Automatic initial labelling: the detected blobs matched to the marker-set layout.

The layout gives every marker's 3D position in one body pose (metres, any
frame); the rigid groups say which markers move together (one segment
each). For each group, every assignment of its markers to distinct blobs of
their areas (blobs with a valid depth, deprojected with the color
intrinsics) is fitted to the group's layout by a similarity transform
(rotation without reflection, translation, a scale within `scale_range` for
the subject's size); its cost is the RMS residual (m). The groups'
candidates are then combined — a marker of two groups on one blob, no blob
for two markers — to the lowest total cost. The labelling is accepted when
every group fits within `max_residual_m` and the best combination beats the
next different one clearly:

    confidence = 1 - (best + noise) / (second + noise)

with `noise_m` the fit residual that noise alone gives; below
`min_confidence` the labelling fails as ambiguous rather than guess. A
reflection-free fit tells mirror-image assignments apart (e.g. the acromion
cluster seen from the front or the back).

`DEFAULT_LAYOUT_M` is the 13-marker RGBD set on the project's default model
(`biomech_pipeline`, reference pose, lab frame; a test keeps them equal);
`DEFAULT_GROUPS` its segments. Measured on synthetic sessions (easy and
hard, seeds 0-2, every 4th frame): every frame showing all 13 markers
labelled right (confidence 0.33-0.47), no wrong labelling on any frame, the
frames with hidden markers refused with the reason.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from marker_tracker.config import TrackerConfig
from marker_tracker.depth import blob_positions
from marker_tracker.detection import Blobs, detect_blobs, global_blob_ids
from rgbd_camera.frames import RgbdFrame

DEFAULT_LAYOUT_M = {
    "xiph": (0.0450, -0.0000, -0.1750),
    "ster": (0.0120, -0.0000, -0.0100),
    "clavsc": (0.0180, -0.0320, 0.0080),
    "M1": (-0.0300, -0.1850, 0.0550),
    "M2": (-0.0350, -0.1400, 0.0570),
    "M3": (-0.0250, -0.1630, 0.0950),
    "clavac": (-0.0150, -0.1630, 0.0380),
    "delt": (0.0627, -0.2030, -0.0858),
    "arm_l": (0.0875, -0.1842, -0.1276),
    "epic_l": (0.1703, -0.1489, -0.2105),
    "larm_l": (0.2649, -0.1421, -0.1524),
    "styl_r": (0.4027, -0.1170, -0.0739),
    "styl_u": (0.4037, -0.0620, -0.0873),
}
DEFAULT_GROUPS = (
    ("xiph", "ster", "clavsc"),
    ("M1", "M2", "M3", "clavac"),
    ("delt", "arm_l", "epic_l"),
    ("epic_l", "larm_l", "styl_r", "styl_u"),
)
KEEP_PER_GROUP = 40  # candidate assignments kept per group for the combination


class AutoLabelError(ValueError):
    """No labelling, or no unambiguous one, for this frame (the message says why)."""


@dataclass(frozen=True)
class AutoLabelSettings:
    """max_residual_m: largest RMS fit residual of a group (m); noise_m: the residual noise
    alone gives (m); min_confidence in [0, 1]; scale_range: subject size / layout size;
    depth_window_px: half-size of the depth median window."""

    max_residual_m: float = 0.025
    noise_m: float = 0.003
    min_confidence: float = 0.25
    scale_range: tuple[float, float] = (0.8, 1.25)
    depth_window_px: int = 3


@dataclass(frozen=True)
class AutoLabels:
    """Pixel position (u, v) per marker, the confidence, each group's residual (m)."""

    positions: dict[str, tuple[float, float]]
    confidence: float
    residual_m: dict[tuple[str, ...], float]


def _similarity_costs(layout: np.ndarray, points: np.ndarray, scale_range: tuple) -> np.ndarray:
    """RMS residual (m) of the best similarity fit of layout (k, 3) onto each of points
    (n, k, 3): rotation without reflection, translation, scale clipped to scale_range."""
    a = layout - layout.mean(axis=0)
    b = points - points.mean(axis=1, keepdims=True)
    covariance = np.einsum("ki,nkj->nij", a, b)  # (n, 3, 3): sum a_k b_k^T
    u, s, vt = np.linalg.svd(covariance)
    sign = np.sign(np.linalg.det(np.einsum("nij,njk->nik", u, vt)))
    s[:, 2] *= sign
    flip = np.ones((points.shape[0], 3))
    flip[:, 2] = sign
    rotation = np.einsum("nji,nj,nkj->nik", vt, flip, u)  # V diag(flip) U^T
    scale = np.clip(s.sum(axis=1) / (a * a).sum(), *scale_range)
    fitted = scale[:, None, None] * np.einsum("nij,kj->nki", rotation, a)
    return np.sqrt(np.mean(np.sum((fitted - b) ** 2, axis=2), axis=1))


def blob_points(
    frame: RgbdFrame, config: TrackerConfig, depth_window_px: int = 3
) -> list[tuple[Blobs, np.ndarray]]:
    """Per area: its blobs and their 3D positions (n, 3) m in the camera frame (NaN rows
    for blobs without a valid depth)."""
    out = []
    for area in config.areas:
        blobs = detect_blobs(frame.color_bgr, frame.depth, frame.depth_scale_m, area)
        points = blob_positions(frame, blobs.centers, frame.intrinsics, depth_window_px)[1]
        out.append((blobs, points))
    return out


def auto_label(
    frame: RgbdFrame, config: TrackerConfig, settings: AutoLabelSettings | None = None
) -> AutoLabels:
    """Labels of every configured marker on this frame (see the module docstring).

    The layout is the config's `marker_layout_m` (default `DEFAULT_LAYOUT_M`), the
    groups its `rigid_groups` (default `DEFAULT_GROUPS`); raises AutoLabelError when a
    group cannot be placed or the result is ambiguous.
    """
    s = settings or AutoLabelSettings()
    layout = config.marker_layout_m or DEFAULT_LAYOUT_M
    groups = config.rigid_groups or DEFAULT_GROUPS
    names = config.marker_names
    missing = [n for n in names if n not in layout]
    if missing:
        raise AutoLabelError(f"the marker layout has no position for {missing}")
    ungrouped = sorted(set(names) - {m for g in groups for m in g})
    if ungrouped:
        raise AutoLabelError(f"markers {ungrouped} are in no rigid group: they cannot be matched")
    area_of = {m: k for k, a in enumerate(config.areas) for m in a.markers}
    per_area = blob_points(frame, config, s.depth_window_px)
    ids = global_blob_ids([blobs for blobs, _ in per_area])  # one id per physical blob
    candidates = [_group_candidates(g, layout, area_of, per_area, ids, s) for g in groups]
    for group, found in zip(groups, candidates, strict=True):
        if not found:
            seen = len(
                {
                    int(i)
                    for m in group
                    for i, p in zip(ids[area_of[m]], per_area[area_of[m]][1], strict=True)
                    if np.isfinite(p).all()
                }
            )
            raise AutoLabelError(
                f"group {list(group)}: {len(group)} markers but {seen} blobs with a depth in"
                " their areas (a marker hidden? label on a frame showing every marker)"
            )
    best, second = _combine(groups, candidates)
    if best is None:
        raise AutoLabelError("the groups cannot be placed on distinct blobs together")
    cost, choice = best
    residual = {g: candidates[k][choice[k]][0] for k, g in enumerate(groups)}
    worst = max(residual, key=residual.get)
    if residual[worst] > s.max_residual_m:
        raise AutoLabelError(
            f"group {list(worst)} fits the layout only within {residual[worst] * 1000:.0f} mm"
            f" (limit {s.max_residual_m * 1000:.0f} mm): a marker hidden or a blob missing?"
        )
    second_cost = np.inf if second is None else second[0]
    confidence = float(1.0 - (cost + s.noise_m) / (second_cost + s.noise_m))
    if confidence < s.min_confidence:
        raise AutoLabelError(
            f"ambiguous: the best labelling costs {cost * 1000:.1f} mm, the next"
            f" {second_cost * 1000:.1f} mm (confidence {confidence:.2f} < {s.min_confidence})"
        )
    blob_pixel = {
        int(i): p
        for area_ids, (blobs, _) in zip(ids, per_area, strict=True)
        for i, p in zip(area_ids, blobs.centers, strict=True)
    }
    positions = {}
    for k, group in enumerate(groups):
        for marker, blob in zip(group, candidates[k][choice[k]][1], strict=True):
            u, v = blob_pixel[blob]
            positions[marker] = (float(u), float(v))
    return AutoLabels(positions, confidence, residual)


def _group_candidates(
    group: tuple[str, ...],
    layout: dict,
    area_of: dict[str, int],
    per_area: list[tuple[Blobs, np.ndarray]],
    ids: list[np.ndarray],
    s: AutoLabelSettings,
) -> list[tuple[float, tuple[int, ...]]]:
    """The group's best assignments: (RMS residual m, blob id per marker), lowest first."""
    options = []
    for marker in group:
        area = area_of[marker]
        points = per_area[area][1]
        usable = np.isfinite(points).all(axis=1)
        options.append([(int(ids[area][j]), points[j]) for j in np.flatnonzero(usable)])
    assignments = [
        a for a in itertools.product(*options) if len({blob for blob, _ in a}) == len(group)
    ]
    if not assignments:
        return []
    points = np.array([[p for _, p in a] for a in assignments])
    costs = _similarity_costs(
        np.array([layout[m] for m in group], dtype=np.float64), points, s.scale_range
    )
    order = np.argsort(costs)[:KEEP_PER_GROUP]
    return [(float(costs[i]), tuple(blob for blob, _ in assignments[i])) for i in order]


def _combine(
    groups: tuple[tuple[str, ...], ...], candidates: list[list[tuple[float, tuple[int, ...]]]]
) -> tuple[tuple[float, tuple[int, ...]] | None, tuple[float, tuple[int, ...]] | None]:
    """The lowest-cost consistent choice of one candidate per group and the next lowest
    (any other choice labels some marker differently): (total cost, index per group).
    Branch and bound: candidates are sorted, so a branch stops once it cannot beat the
    second best found so far."""
    if any(not c for c in candidates):
        return None, None
    floor = np.cumsum([min(c for c, _ in cands) for cands in candidates][::-1])[::-1].tolist()
    floor.append(0.0)
    top: list[tuple[float, tuple[int, ...]]] = []  # the two best, lowest first

    def search(k: int, cost: float, chosen: tuple[int, ...], labels: dict[str, int]) -> None:
        if k == len(groups):
            top.append((cost, chosen))
            top.sort(key=lambda t: t[0])
            del top[2:]
            return
        taken = {b: m for m, b in labels.items()}
        for index, (c, blobs) in enumerate(candidates[k]):
            if len(top) == 2 and cost + c + floor[k + 1] >= top[1][0]:
                break  # sorted: no later candidate of this group does better
            pairs = list(zip(groups[k], blobs, strict=True))
            if any(labels.get(m, b) != b or taken.get(b, m) != m for m, b in pairs):
                continue
            search(k + 1, cost + c, (*chosen, index), {**labels, **dict(pairs)})

    search(0, 0.0, (), {})
    return (top[0] if top else None), (top[1] if len(top) > 1 else None)
