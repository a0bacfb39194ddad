"""Marker depth from the aligned depth image, and each marker's memory of its depth.

`depth_at(frame, u, v, window_px, expected_m, in_hole)`: the median of the valid depth
pixels around a pixel, the marker's own surface at a depth edge, the skin around a depth
hole under a marker's blob (m; NaN when there is none to trust). `blob_positions`: depth
and 3D point of blob centres. `DepthMemory`: each marker's last detected depth and its
age in frames; only detections renew it (a predicted pixel may sit on an occluder), and
a depth that jumps more than `max_depth_jump_m` per frame from it is refused.
"""

from __future__ import annotations

import numpy as np

from marker_tracker.config import TrackingSettings
from rgbd_camera.camera_model import deproject_pixels
from rgbd_camera.frames import MARKER_DETECTED, MARKER_LOST, CameraIntrinsics, RgbdFrame

# depth spread (m) within a depth window above which the window straddles an edge
DEPTH_EDGE_M = 0.03
# pixels beyond the depth window of the ring whose surface a marker in a depth hole takes
# (a 2 cm marker is 8-14 px wide at 0.6-1 m, its hole a pixel wider)
HOLE_RING_PX = 8
# largest RMS distance (m) of those pixels from their plane for one surface (skin on a
# 4-13 cm radius limb over ~5 cm: a few mm; skin and a wall behind: tens of cm)
HOLE_SURFACE_RMS_M = 0.006
# largest distance (m) of that plane from the marker's expected depth (its last detected
# depth at most DEPTH_EXPECTATION_FRAMES old): motion since then and a thin marker's
# standoff
HOLE_AGREEMENT_M = 0.01
# largest angle (rad) around the marker's pixel without any of those pixels: a hole at a
# limb's rim has its surface on one side only, and a plane extrapolated from there put
# markers 16-18 mm in front of themselves (a steep rim; docs/tracker.md, Depth holes)
HOLE_LARGEST_GAP_RAD = 2 * np.pi / 3
# frames after which a marker's last detected depth no longer tells its surface at an
# edge (a 60 rpm arm moves up to ~1.5 cm in depth per frame; docs/tracker.md, Depth)
DEPTH_EXPECTATION_FRAMES = 4
# fastest a marker comes nearer the camera (m per frame: a 60 rpm arm, ~1.5 cm): a depth
# more than DEPTH_EDGE_M plus that (per frame since the expected depth) in front of it is
# an occluder's rim around a hole over the marker (on low_contrast sessions such depths
# one frame after a detection were 3-18 cm in front of the marker, every one of them;
# two or more frames after, the ones within this bound were the marker's own)
DEPTH_SPEED_M = 0.015
# valid pixels a depth window needs before it is used (one pixel cannot show an edge)
MIN_WINDOW_PIXELS = 2


def depth_at(
    frame: RgbdFrame,
    u: float,
    v: float,
    window_px: int,
    expected_m: float = float("nan"),
    in_hole: bool = False,
    partial: bool = False,
) -> float:
    """Median of the valid depth pixels (m) around (u, v), the window growing from 3x3
    up to (2 window_px + 1)^2 until it holds MIN_WINDOW_PIXELS of them (a single pixel
    cannot show an edge); NaN outside the image or without valid pixels.

    With an expected depth (m, e.g. the marker's last one): a window straddling a depth
    edge (valid depths spread over more than DEPTH_EDGE_M — an occluder's rim, a
    neighbour marker in front) keeps only the pixels within DEPTH_EDGE_M of it, when
    there are any, so the median is the marker's surface and not a mix of two.

    With `partial` (the marker's blob this frame is a sliver of its usual area: the rest is
    covered by an occluder in front) and an expected depth, only pixels within DEPTH_EDGE_M
    of it count, the window growing until it holds some (else NaN), and at an edge the
    farther half of them: the marker's surface is behind the occluder's rim (a median of
    the window put such markers ~3 cm in front of themselves, on the occluder).

    With `in_hole` (a marker's own blob is at (u, v): a hole there is the marker's), a
    window without any valid pixel (a depth hole over the marker: reflective or dark
    patches return nothing to active stereo), or with one more than HOLE_AGREEMENT_M from
    the expected depth (the hole's rim: 3 cm off at a limb's edge), takes the surface
    around the hole, with an
    expected depth only: a plane fitted to the valid pixels within DEPTH_EDGE_M of the
    expected depth in the ring up to HOLE_RING_PX beyond the window (the skin the flat
    marker is stuck on, seen obliquely), at the marker's pixel, when they surround it (no
    angle around it wider than HOLE_LARGEST_GAP_RAD without any), lie on the plane
    within HOLE_SURFACE_RMS_M and it is within HOLE_AGREEMENT_M of the expected depth
    (a marker standing off the skin, a cluster's, has a surface centimetres behind it:
    NaN); otherwise NaN, never the background behind a limb's edge. A window whose
    centre (3x3) is a hole holds the hole's rim, the marker's depth only within
    HOLE_AGREEMENT_M of the expected one (an occluder's surface ~3 cm in front of a
    marker partly behind it is within an edge's DEPTH_EDGE_M: taken, it then became the
    expectation), else the surface around as above; without an expected depth such a
    centre has no depth of its own (NaN), and neither has a sliver's over a hole.
    """
    h, w = frame.depth.shape
    cu, cv = int(np.rint(u)), int(np.rint(v))
    if not (0 <= cu < w and 0 <= cv < h):
        return float("nan")
    edge = DEPTH_EDGE_M / frame.depth_scale_m
    centre = frame.depth[max(cv - 1, 0) : cv + 2, max(cu - 1, 0) : cu + 2]
    if in_hole and np.count_nonzero(centre) < MIN_WINDOW_PIXELS:
        if not np.isfinite(expected_m):
            return float("nan")  # the hole's rim, an occluder's or the skin's: no telling
        partial = False  # a sliver over a hole: what shows of it has no depth of its own
    if partial and np.isfinite(expected_m):
        return _sliver_depth(frame, cu, cv, window_px, expected_m)
    for r in range(1, window_px + 1):
        window = frame.depth[max(cv - r, 0) : cv + r + 1, max(cu - r, 0) : cu + r + 1]
        valid = np.sort(window[window > 0])  # the median of a few values: sort beats np.median
        lone = valid.size == 1 and r == window_px
        if in_hole and np.isfinite(expected_m) and valid.size and (lone or r > 1):
            # the centre a hole: its rim, or the marker's? (a hole's rim in front of the
            # marker is an occluder's)
            agree = abs(_middle(valid) * frame.depth_scale_m - expected_m) <= HOLE_AGREEMENT_M
            if r > 1 and not agree and valid.size >= MIN_WINDOW_PIXELS:
                break
            lone = lone and agree
        if valid.size >= MIN_WINDOW_PIXELS or lone:
            if float(valid[-1]) - float(valid[0]) > edge and np.isfinite(expected_m):
                near = valid[np.abs(valid - expected_m / frame.depth_scale_m) <= edge]
                valid = near if near.size else valid
            return _middle(valid) * frame.depth_scale_m
    if not in_hole:
        return float("nan")
    return _surface_around(frame, u, v, window_px + HOLE_RING_PX, expected_m)


def _sliver_depth(frame: RgbdFrame, cu: int, cv: int, window_px: int, expected_m: float) -> float:
    """Depth (m) of a marker seen as a sliver (the rest behind an occluder): the pixels
    within DEPTH_EDGE_M of its expected depth, the window growing until it holds some; at
    an edge the farther half of them; NaN when the window holds none."""
    edge = DEPTH_EDGE_M / frame.depth_scale_m
    expected = expected_m / frame.depth_scale_m
    for r in range(1, window_px + 1):
        window = frame.depth[max(cv - r, 0) : cv + r + 1, max(cu - r, 0) : cu + r + 1]
        valid = np.sort(window[window > 0])
        near = valid[np.abs(valid - expected) <= edge]
        if near.size >= MIN_WINDOW_PIXELS:
            if float(valid[-1]) - float(valid[0]) > edge:
                near = near[near.size // 2 :]
            return _middle(near) * frame.depth_scale_m
    return float("nan")


def _surface_around(frame: RgbdFrame, u: float, v: float, r: int, expected_m: float) -> float:
    """Depth (m) at (u, v) of the plane through the valid depth pixels within r pixels
    (see `depth_at`); NaN without one surface."""
    if not np.isfinite(expected_m):
        return float("nan")  # nothing to tell the marker's surface from another
    cu, cv = int(np.rint(u)), int(np.rint(v))
    v0, u0 = max(cv - r, 0), max(cu - r, 0)
    ring = frame.depth[v0 : cv + r + 1, u0 : cu + r + 1]
    rows, cols = np.nonzero(ring)
    z = ring[rows, cols].astype(np.float64) * frame.depth_scale_m
    keep = np.abs(z - expected_m) <= DEPTH_EDGE_M
    rows, cols, z = rows[keep], cols[keep], z[keep]
    if z.size < 12:
        return float("nan")
    du, dv = cols + u0 - u, rows + v0 - v
    angles = np.sort(np.arctan2(dv, du))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2 * np.pi]))
    if gaps.max() > HOLE_LARGEST_GAP_RAD:
        return float("nan")  # the surface on one side only: a plane extrapolated to it
    design = np.column_stack([du, dv, np.ones(z.size)])
    plane, *_ = np.linalg.lstsq(design, z, rcond=None)
    misfit = np.sqrt(np.mean((design @ plane - z) ** 2))
    depth = float(plane[2])
    if misfit > HOLE_SURFACE_RMS_M or abs(depth - expected_m) > HOLE_AGREEMENT_M:
        return float("nan")
    return depth


def _middle(values: np.ndarray) -> float:
    """The median of sorted values (a few: indexing beats np.median)."""
    return (float(values[(values.size - 1) // 2]) + float(values[values.size // 2])) / 2


def blob_positions(
    frame: RgbdFrame, centers: np.ndarray, intrinsics: CameraIntrinsics, window_px: int
) -> tuple[np.ndarray, np.ndarray]:
    """Depth (n,) m and 3D position (n, 3) m, camera frame, of blob centres (n, 2) px:
    `depth_at` each (a blob is a marker's: a hole at its centre is the marker's, NaN),
    deprojected with the color intrinsics; NaN without depth."""
    depth = np.array([depth_at(frame, u, v, window_px, in_hole=True) for u, v in centers])
    if not depth.size:
        return np.zeros(0), np.zeros((0, 3))
    return depth, deproject_pixels(centers, depth, intrinsics).reshape(-1, 3)


class DepthMemory:
    """Each marker's last detected depth (m), its age (frames since it was measured) and
    the depth jumps refused in a row; `lookup` is the only place that measures and renews."""

    def __init__(self, n: int, settings: TrackingSettings) -> None:
        self.settings = settings
        self.depth = np.full(n, np.nan)
        self.age = np.zeros(n, dtype=int)
        self._rejected = np.zeros(n, dtype=int)
        self.implausible = np.zeros(n, dtype=bool)  # this frame's depth: nearer than it can be
        self._before = (self.depth.copy(), self.age.copy())

    def forget(self) -> None:
        """No depth known (new labels)."""
        self.depth[:] = np.nan
        self.age[:] = 0

    def advance(self, frames: int) -> None:
        """`frames` more frames since each depth (more than one after dropped frames);
        remembers the depths as they were, for `restore`."""
        self.age += frames
        self._before = (self.depth.copy(), self.age.copy())

    def restore(self, which: np.ndarray) -> None:
        """Markers `which` back to their depth before this frame (a refused detection's
        depth is no reference)."""
        self.depth[which] = self._before[0][which]
        self.age[which] = self._before[1][which]

    def renew(self, i: int, depth_m: float) -> None:
        """Marker i measured on its blob at `depth_m` this frame."""
        self.depth[i], self.age[i], self._rejected[i] = depth_m, 0, 0
        self.implausible[i] = False

    def lookup(
        self,
        frame: RgbdFrame,
        pixels: np.ndarray,
        status: np.ndarray,
        which: np.ndarray | range | None = None,
        partial: np.ndarray | None = None,
    ) -> np.ndarray:
        """Depth (n,) m at the markers' pixels (`which`, default all; `depth_at`, expecting
        a marker's last detected depth while it is at most DEPTH_EXPECTATION_FRAMES old);
        NaN without one or after a jump of more than `max_depth_jump_m` per frame since
        that depth (at most `max_rejected_depths` in a row). A detected marker's depth
        farther in front of that expectation than it can have come (DEPTH_SPEED_M) is
        returned but flagged `implausible` and renews nothing: the rigid groups judge the
        blob with it, and the tracker then gives the marker no 3D position. DETECTED
        markers renew their depth."""
        s = self.settings
        out = np.full(len(self.depth), np.nan)
        for i in range(len(self.depth)) if which is None else which:
            self.implausible[i] = False
            u, v = pixels[i]
            if status[i] == MARKER_LOST or np.isnan(u):
                continue
            last, age = self.depth[i], max(int(self.age[i]), 1)
            expected = last if age <= DEPTH_EXPECTATION_FRAMES else float("nan")
            detected = status[i] == MARKER_DETECTED
            # a hole under a marker's own blob only: at a predicted pixel, the surface
            # around may be an occluder's or a neighbour's
            sliver = partial is not None and bool(partial[i])
            depth = depth_at(frame, u, v, s.depth_window_px, expected, detected, sliver)
            if np.isnan(depth):
                continue
            if detected and expected - depth > DEPTH_EDGE_M + DEPTH_SPEED_M * (age - 1):
                # an occluder's rim in front of a marker whose own depth is a hole, or
                # another marker's blob: returned for the rigid groups to judge the blob,
                # never the marker's position nor its reference
                self.implausible[i] = True
                out[i] = depth
                continue
            jump = not np.isnan(last) and abs(depth - last) > s.max_depth_jump_m * age
            if jump and self._rejected[i] < s.max_rejected_depths:
                if detected:  # a jump: probably the background or an occluder
                    self._rejected[i] += 1
                continue
            out[i] = depth
            if detected:
                self.renew(i, depth)
        return out
