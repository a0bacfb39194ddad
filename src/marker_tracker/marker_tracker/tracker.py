"""Per-frame marker tracking: 2D prediction and correction, depth and 3D positions.

`MarkerTracker(config, intrinsics)`:
- `label(frame, positions)`: initial labels from user pixel positions, each
  snapped to the nearest blob of its area within the gating radius;
- `step(frame)`: for every marker, two predictions — pyramidal Lucas-Kanade
  optical flow from the previous frame (rejected when LK's status fails or
  its error is large) and a constant-velocity Kalman filter; the markers are
  then assigned to distinct blobs of their areas jointly, the assignment of least
  total squared distance from each marker's nearer prediction to its blob within
  the gate (a marker without a blob costs the squared gate; `_assign`), so a
  marker whose optical flow slid onto a neighbour's blob (over dropped frames, most
  often) does not take it from the neighbour whose own prediction is near it. A marker
  on a blob is DETECTED; otherwise its prediction is kept (the flow's, else the
  Kalman's: PREDICTED, a pixel and no 3D position, since the depth at a predicted
  pixel is whatever covers the marker) until it has been unseen for `lost_after`
  frames (LOST, NaN). A blob that two markers' predictions find nearest and whose
  area is `merged_blob_ratio` times their usual ones is their two blobs merged: its
  centroid is neither marker's and its depth a mix of both surfaces, so both keep
  their predictions. Depth is the median of the valid
  aligned-depth pixels around the marker, those of the marker's own surface
  when the window straddles a depth edge (`depth_at`; the window grows from
  3x3 until it holds valid pixels); a depth more than `max_depth_jump_m` per
  frame away from the marker's last detected depth is refused (only detections
  renew that depth: a predicted pixel may sit on an occluder); 3D positions
  come from deprojection with the color intrinsics. After dropped frames (a jump in
  frame numbers: camera gaps, a loaded tracker taking the newest frame) the Kalman
  filters advance as many frames and every count — frames unseen, the age of a
  depth, `lost_after`, `confirm_after_unseen` — is in frames, not steps; the gate
  stays (growing it with the gap swapped more: docs/tracker.md, Dropped frames).

With rigid groups (`marker_tracker.rigidity`): a detection that breaks its
group's 3D distances is refused, and a marker unseen for
`confirm_after_unseen` frames that snaps onto a blob again is believed only
when another measured marker of its group agrees — alone, it may have
snapped onto a neighbour's blob (e.g. the lateral forearm marker onto the
ulnar styloid's after the forearm was hidden), so it stays PREDICTED until a
witness is back. Lost markers are then searched among the free blobs.

3D correction (paper §2.2.4), when the configuration has a tracking model:
the model is built from the first frame where every marker was detected
with a depth (it then calibrates its joint centres, `tracking_model`); every
frame its EKF takes the detected markers' 3D positions and forward
kinematics gives all markers. A hidden marker whose segment has at least two
detected markers (a determined pose, with the joint) and whose model position
keeps its rigid-group distances to the detected markers within twice the
tolerance is MODEL_CORRECTED: the model's 3D position and its reprojection.
Those estimates are outputs only by default: the Kalman filters and the optical
flow go on from blobs and 2D predictions, as a model estimate a centimetre or two
off can pull a marker onto a neighbour's blob (measured in an earlier version: 13
label swaps in 8 s instead of 1; with merged blobs left to nobody, seeding alone
changes neither swaps nor availability on the 8 s sessions of the README, and stays
an option, `model_seeds_filters`). The paper's two model gatings are options, off by
default because with the rigid groups they cost availability (measured, README):
`model_reject_px` refuses a detection farther than that from the model's
prediction while another detected marker of its segment agrees with the model;
`model_gate_px` snaps the reprojection of a hidden marker to a free blob within that
radius (DETECTED again). Detected markers without a
valid depth take the model's depth along their ray. If the model drifts from
a segment's detected markers (median distance above `model_reset_distance_m`)
its EKF restarts from a least-squares fit.

Returns `rgbd_camera.frames.LabelledMarkers` (camera optical frame) and
per-stage times (ms).
"""

from __future__ import annotations

import itertools
import statistics
import time

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from marker_tracker.config import TrackerConfig, TrackingSettings
from marker_tracker.detection import Blobs, detect_blobs, global_blob_ids
from marker_tracker.rigidity import RigidGroups
from marker_tracker.tracking_model import DETERMINED_MARKERS, TrackingModel
from rgbd_camera.camera_model import deproject_pixels, project_points
from rgbd_camera.frames import (
    MARKER_DETECTED,
    MARKER_LOST,
    MARKER_MODEL_CORRECTED,
    MARKER_PREDICTED,
    CameraIntrinsics,
    LabelledMarkers,
    RgbdFrame,
)

# confidence reported per status (LOST, DETECTED, PREDICTED, MODEL_CORRECTED): the share
# of that status's pixels within 10 px of the marker's true pixel, measured on the 2 s
# synthetic sessions of tests/test_tracker_on_session.py (default settings): a blob this
# frame 1.00; the articulated model's estimate 0.66; a 2D prediction only 0.38-0.48 (the
# demo: 0.23). 3D positions: DETECTED within 1 cm of the truth 99 %, MODEL_CORRECTED
# 46 %; PREDICTED has none (NaN).
CONFIDENCE = np.array([0.0, 1.0, 0.4, 0.6], dtype=np.float32)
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
# frames after which a marker's last detected depth no longer tells its surface at an
# edge (a 60 rpm arm moves up to ~1.5 cm in depth per frame; measured on 12 synthetic
# sessions: 2 leaves markers back from a merged blob, 3 frames unseen, 6 cm off, 4 and 8
# give the same detections)
DEPTH_EXPECTATION_FRAMES = 4
# weight of a new blob area in a marker's running mean of its own blob's area
BLOB_AREA_SMOOTHING = 0.2
# largest number of marker-to-blob assignments tried per rigid group and frame
MAX_ASSIGNMENTS = 256
# cost of a marker-blob pair outside the gate in the joint assignment (px^2)
UNASSIGNABLE = 1e12


class TrackingError(ValueError):
    """Labelling or frames that the tracker cannot use."""


def depth_at(
    frame: RgbdFrame,
    u: float,
    v: float,
    window_px: int,
    expected_m: float = float("nan"),
    in_hole: bool = False,
) -> float:
    """Median of the valid depth pixels (m) around (u, v), the window growing from 3x3
    up to (2 window_px + 1)^2; NaN outside the image or without valid pixels.

    With an expected depth (m, e.g. the marker's last one): a window straddling a depth
    edge (valid depths spread over more than DEPTH_EDGE_M — an occluder's rim, a
    neighbour marker in front) keeps only the pixels within DEPTH_EDGE_M of it, when
    there are any, so the median is the marker's surface and not a mix of two.

    With `in_hole` (a marker's own blob is at (u, v): a hole there is the marker's), a
    window without any valid pixel (a depth hole over the marker: reflective or dark
    patches return nothing to active stereo) takes the surface around the hole, with an
    expected depth only: a plane fitted to the valid pixels within DEPTH_EDGE_M of the
    expected depth in the ring up to HOLE_RING_PX beyond the window (the skin the flat
    marker is stuck on, seen obliquely), at the marker's pixel, when they lie on it
    within HOLE_SURFACE_RMS_M and it is within HOLE_AGREEMENT_M of the expected depth
    (a marker standing off the skin, a cluster's, has a surface centimetres behind it:
    NaN); otherwise NaN, never the background behind a limb's edge.
    """
    h, w = frame.depth.shape
    cu, cv = int(np.rint(u)), int(np.rint(v))
    if not (0 <= cu < w and 0 <= cv < h):
        return float("nan")
    edge = DEPTH_EDGE_M / frame.depth_scale_m
    for r in range(1, window_px + 1):
        window = frame.depth[max(cv - r, 0) : cv + r + 1, max(cu - r, 0) : cu + r + 1]
        valid = np.sort(window[window > 0])  # the median of a few values: sort beats np.median
        if valid.size:
            if float(valid[-1]) - float(valid[0]) > edge and np.isfinite(expected_m):
                near = valid[np.abs(valid - expected_m / frame.depth_scale_m) <= edge]
                valid = near if near.size else valid
            return _middle(valid) * frame.depth_scale_m
    if not in_hole:
        return float("nan")
    return _surface_around(frame, u, v, window_px + HOLE_RING_PX, expected_m)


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
    design = np.column_stack([cols + u0 - u, rows + v0 - v, np.ones(z.size)])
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
    `depth_at` each, deprojected with the color intrinsics; NaN without depth."""
    depth = np.array([depth_at(frame, u, v, window_px) for u, v in centers])
    if not depth.size:
        return np.zeros(0), np.zeros((0, 3))
    return depth, deproject_pixels(centers, depth, intrinsics).reshape(-1, 3)


class _PixelKalman:
    """Constant-velocity Kalman filters of all markers: state (u, v, du, dv) per frame."""

    def __init__(self, n: int, process_noise: float, measurement_noise: float) -> None:
        self.f = np.eye(4)
        self.f[0, 2] = self.f[1, 3] = 1.0
        self.q = np.eye(4) * process_noise
        self.r = np.eye(2) * measurement_noise
        self.x = np.zeros((n, 4))
        self.p = np.tile(np.eye(4), (n, 1, 1))

    def reset(self, index: int, pixel: np.ndarray) -> None:
        self.x[index] = (pixel[0], pixel[1], 0.0, 0.0)
        self.p[index] = np.eye(4)

    def predict(self, steps: int = 1) -> np.ndarray:
        """Advance `steps` frames (more than one after dropped frames); the pixels (n, 2)."""
        for _ in range(max(steps, 1)):
            self.x = self.x @ self.f.T
            self.p = self.f @ self.p @ self.f.T + self.q
        return self.x[:, :2].copy()

    def update(self, indices: np.ndarray, pixels: np.ndarray) -> None:
        """Correct the filters of markers `indices` (k,) with measured pixels (k, 2)."""
        p = self.p[indices]
        s = p[:, :2, :2] + self.r
        # inverse of the 2x2 innovation covariances in closed form
        det = s[:, 0, 0] * s[:, 1, 1] - s[:, 0, 1] * s[:, 1, 0]
        inverse = np.stack([np.stack([s[:, 1, 1], -s[:, 0, 1]], axis=1),
                            np.stack([-s[:, 1, 0], s[:, 0, 0]], axis=1)], axis=1)  # fmt: skip
        gain = p[:, :, :2] @ (inverse / det[:, None, None])
        innovation = pixels - self.x[indices, :2]
        self.x[indices] += np.einsum("kij,kj->ki", gain, innovation)
        self.p[indices] = p - gain @ p[:, :2, :]


def flow_window(
    config: TrackerConfig, intrinsics: CameraIntrinsics, settings: TrackingSettings
) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1), x1 and y1 exclusive, px: the bounding box of the areas grown by
    the reach of the LK pyramid (window times 2^levels) plus the gate, within the image."""
    margin = settings.flow_window_px * 2**settings.flow_levels + int(config.gating_radius_px)
    x0 = min(a.rect_px[0] for a in config.areas) - margin
    y0 = min(a.rect_px[1] for a in config.areas) - margin
    x1 = max(a.rect_px[2] for a in config.areas) + margin + 1
    y1 = max(a.rect_px[3] for a in config.areas) + margin + 1
    return max(x0, 0), max(y0, 0), min(x1, intrinsics.width), min(y1, intrinsics.height)


class MarkerTracker:
    """Labelled 2D/3D markers from RGBD frames."""

    def __init__(
        self,
        config: TrackerConfig,
        intrinsics: CameraIntrinsics,
        settings: TrackingSettings | None = None,
    ) -> None:
        self.config = config
        self.intrinsics = intrinsics
        self.settings = settings or config.tracking
        self._flow_rect = flow_window(config, intrinsics, self.settings)
        self.names = config.marker_names
        self._area_of = [i for i, a in enumerate(config.areas) for _ in a.markers]
        self._members_of_area = [np.flatnonzero(np.array(self._area_of) == k)
                                 for k in range(len(config.areas))]  # fmt: skip
        n = len(self.names)
        self._kalman = _PixelKalman(n, config.kalman.process_noise,
                                    config.kalman.measurement_noise)  # fmt: skip
        self._pixels = np.full((n, 2), np.nan)
        self._depth = np.full(n, np.nan)  # m, each marker's last detected depth
        self._depth_age = np.zeros(n, dtype=int)  # frames since it was measured
        self._depth_before = self._depth.copy()  # both as they were before this frame
        self._age_before = self._depth_age.copy()
        self._unseen = np.zeros(n, dtype=int)  # frames since each marker's last blob
        self._elapsed = 1  # frames between the last two steps (more after dropped ones)
        self._rejected = np.zeros(n, dtype=int)
        self._gray: np.ndarray | None = None
        self.labelled = False
        spec = config.tracking_model
        self._model: TrackingModel | None = None
        self._model_order = (
            np.array([self.names.index(m) for m in spec.marker_names]) if spec else None
        )
        self._segment_members = (
            [np.array([self.names.index(m) for m in seg.markers]) for seg in spec.segments]
            if spec
            else []
        )
        self._in_model = np.zeros(n, dtype=bool)  # markers of the tracking model
        if spec:
            self._in_model[self._model_order] = True
        self.model_resets = 0
        groups = [np.array([self.names.index(m) for m in g]) for g in config.rigid_groups]
        self._rigid = RigidGroups(groups, config.rigid_tolerance_m) if groups else None
        self._last_positions = np.full((n, 3), np.nan)
        self.rigidity_refusals = 0
        self.reacquired = 0
        self._frame_number: int | None = None
        self._blob_id = np.full(n, -1)
        self._blob_area = np.full(n, np.nan)  # px, running mean of each marker's own blob
        self.merged_blobs = 0
        self._merged_ids: set[int] = set()

    # ------------------------------------------------------------ helpers

    def _blobs(self, frame: RgbdFrame, gray: np.ndarray) -> list[Blobs]:
        """Every area's blobs, from the grey image of the flow window (`_gray_image`)."""
        origin = self._flow_rect[:2]
        return [detect_blobs(gray, frame.depth, frame.depth_scale_m, a, origin)
                for a in self.config.areas]  # fmt: skip

    def _snap(
        self, estimate: np.ndarray, blobs: Blobs, gate_px: float | None = None
    ) -> tuple[int, float]:
        """Index of the nearest blob within the gate (default: the configured gating
        radius; -1: none) and its distance."""
        if blobs.centers.shape[0] == 0 or np.isnan(estimate).any():
            return -1, np.inf
        distances = np.linalg.norm(blobs.centers - estimate, axis=1)
        best = int(np.argmin(distances))
        if distances[best] > (gate_px or self.config.gating_radius_px):
            return -1, np.inf
        return best, float(distances[best])

    def _gray_image(self, frame: RgbdFrame) -> np.ndarray:
        """Grey image of the flow window (`flow_window`): the areas' bounding box grown by
        what LK's pyramid can reach, so the flow never works on the rest of the image."""
        x0, y0, x1, y1 = self._flow_rect
        code = cv2.COLOR_BGR2GRAY if frame.color_encoding == "bgr8" else cv2.COLOR_RGB2GRAY
        return cv2.cvtColor(frame.color[y0:y1, x0:x1], code)

    def _check(self, frame: RgbdFrame) -> None:
        if (frame.intrinsics.width, frame.intrinsics.height) != (
            self.intrinsics.width, self.intrinsics.height
        ):  # fmt: skip
            raise TrackingError(
                f"frame is {frame.intrinsics.width}x{frame.intrinsics.height}; the tracker was"
                f" set up for {self.intrinsics.width}x{self.intrinsics.height}"
            )

    # ----------------------------------------------------------- labelling

    def label(self, frame: RgbdFrame, positions: dict[str, tuple[float, float]]) -> np.ndarray:
        """Set the labels from pixel positions; returns the snapped pixels (n, 2).

        Every marker of the configuration needs a position; one that finds no
        blob within the gate keeps the given position (status PREDICTED next frame).
        The tracking model is built from this frame when every marker found a
        blob with a depth, otherwise from the first frame where all are detected.
        """
        self._check(frame)
        missing = [n for n in self.names if n not in positions]
        if missing:
            raise TrackingError(f"labels miss markers {missing}; every configured marker needs one")
        gray = self._gray_image(frame)
        blobs = self._blobs(frame, gray)
        for i, name in enumerate(self.names):
            given = np.asarray(positions[name], dtype=np.float64)
            index, _ = self._snap(given, blobs[self._area_of[i]])
            pixel = blobs[self._area_of[i]].centers[index] if index >= 0 else given
            self._pixels[i] = pixel
            self._kalman.reset(i, pixel)
            self._unseen[i] = 0 if index >= 0 else 1
        self._depth[:] = np.nan
        self._depth_age[:] = 0
        self._blob_area[:] = np.nan
        self._gray = gray
        self._model = None
        self._forget_rigidity()
        self._frame_number = frame.frame_number
        self.labelled = True
        if self._model_order is not None:  # the tracking model from this frame, if complete
            status = np.where(self._unseen == 0, MARKER_DETECTED, MARKER_LOST).astype(np.uint8)
            positions = deproject_pixels(self._pixels, self._lookup_depth(frame, status),
                                         self.intrinsics)  # fmt: skip
            if np.isfinite(positions[self._model_order]).all():
                self._model = TrackingModel(self.config.tracking_model,
                                            positions[self._model_order])  # fmt: skip
        return self._pixels.copy()

    def _forget_rigidity(self) -> None:
        if self._rigid is not None:
            self._rigid = RigidGroups(self._rigid.groups, self._rigid.tolerance_m)
        self._last_positions[:] = np.nan

    def reset(self) -> None:
        """Forget labels, filters, optical flow and the 3D model; `label()` starts again."""
        self._forget_rigidity()
        self._pixels[:] = np.nan
        self._gray = None
        self._model = None
        self.labelled = False

    def last_pixels(self) -> dict[str, tuple[float, float]]:
        """The last pixel of every marker that has one (labels to start again from)."""
        return {n: (float(u), float(v)) for n, (u, v) in zip(self.names, self._pixels,
                strict=True) if np.isfinite(u) and np.isfinite(v)}  # fmt: skip

    def counters(self) -> dict[str, int]:
        """What the checks did so far: detections refused by the rigid groups, markers found
        again among the free blobs, blobs left to nobody as two markers' merged blobs,
        3D-model restarts, whether the model calibrated (0/1)."""
        return {
            "rigidity_refusals": self.rigidity_refusals,
            "merged_blobs": self.merged_blobs,
            "reacquired": self.reacquired,
            "model_resets": self.model_resets,
            "model_calibrated": int(self._model is not None and self._model.calibrated),
        }

    @property
    def model(self) -> TrackingModel | None:
        """The 3D tracking model once built (None before, or without one configured)."""
        return self._model

    # --------------------------------------------------------------- step

    def step(self, frame: RgbdFrame) -> tuple[LabelledMarkers, dict[str, float]]:
        """Track one frame; returns the markers and per-stage times (ms)."""
        if not self.labelled:
            raise TrackingError("the tracker has no labels yet: call label() first")
        self._check(frame)
        s = self.settings
        t0 = time.perf_counter()
        gray = self._gray_image(frame)
        blobs = self._blobs(frame, gray)
        t1 = time.perf_counter()
        # dropped frames (a jump in frame numbers): the filters advance as many frames
        gap = frame.frame_number - self._frame_number if self._frame_number is not None else 1
        self._elapsed = min(max(gap, 1), s.lost_after + 1)  # frames since the last step
        kalman = self._kalman.predict(self._elapsed)
        self._frame_number = frame.frame_number
        flow = np.full_like(self._pixels, np.nan)
        known = ~np.isnan(self._pixels).any(axis=1)
        if known.any() and self._gray is not None:
            origin = np.array(self._flow_rect[:2], dtype=np.float64)
            points = (self._pixels[known] - origin).astype(np.float32).reshape(-1, 1, 2)
            moved, status, error = cv2.calcOpticalFlowPyrLK(
                self._gray, gray, points, None, winSize=(s.flow_window_px, s.flow_window_px),
                maxLevel=s.flow_levels,
                criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03),
            )  # fmt: skip
            good = (status.reshape(-1) == 1) & (error.reshape(-1) < s.flow_max_error)
            values = moved.reshape(-1, 2).astype(np.float64) + origin
            values[~good] = np.nan
            flow[known] = values
        t2 = time.perf_counter()
        n = len(self.names)
        # blobs of overlapping areas are the same physical blob: one global list of ids
        global_id = global_blob_ids(blobs)
        detected, estimate = self._assign(blobs, global_id, flow, kalman,
                                          self.config.gating_radius_px)  # fmt: skip
        status = np.full(n, MARKER_LOST, dtype=np.uint8)
        unseen_before = self._unseen.copy()
        for i in range(n):
            if detected[i]:
                self._pixels[i] = estimate[i]
                self._unseen[i] = 0
                status[i] = MARKER_DETECTED
                continue
            self._unseen[i] += self._elapsed
            if self._unseen[i] > s.lost_after:
                self._pixels[i] = np.nan
                continue
            prediction = flow[i] if not np.isnan(flow[i]).any() else kalman[i]
            self._pixels[i] = prediction
            status[i] = MARKER_PREDICTED
        self._gray = gray
        t3 = time.perf_counter()
        self._depth_age += self._elapsed
        self._depth_before, self._age_before = self._depth.copy(), self._depth_age.copy()
        depth_m = self._lookup_depth(frame, status)
        positions = deproject_pixels(self._pixels, depth_m, self.intrinsics)
        if self._rigid is not None:
            positions = self._check_rigidity(frame, status, positions, flow, kalman,
                                             unseen_before)  # fmt: skip
            positions = self._reacquire(frame, blobs, global_id, status, positions)
        t4 = time.perf_counter()
        pixels = self._pixels.copy()
        if self._model_order is not None:
            positions = self._correct_3d(frame, blobs, global_id, status, positions, pixels)
        t5 = time.perf_counter()
        seeding = (MARKER_DETECTED, MARKER_MODEL_CORRECTED if s.model_seeds_filters else -1)
        corrected = np.flatnonzero(np.isin(status, seeding))  # these pixels correct the Kalman
        self._kalman.update(corrected, self._pixels[corrected])
        t6 = time.perf_counter()
        confidence = CONFIDENCE[status]
        # a predicted pixel's depth is whatever covers the marker there (measured on the
        # demo: 233 mm RMSE from the truth): such a marker has a pixel, no 3D position
        positions[status == MARKER_PREDICTED] = np.nan
        markers = LabelledMarkers(
            stamp_ns=frame.stamp_ns, frame_number=frame.frame_number, names=self.names,
            pixels=pixels, positions_m=positions, status=status,
            confidence=confidence, frame_id=frame.frame_id,
        )  # fmt: skip
        timings = {
            "detection": (t1 - t0) * 1e3,
            "prediction": (t2 - t1) * 1e3,
            "correction": (t3 - t2 + t6 - t5) * 1e3,
            "depth_3d": (t4 - t3) * 1e3,
        }
        if self._model_order is not None:
            timings["model_3d"] = (t5 - t4) * 1e3
        return markers, timings

    def _assign(
        self,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        flow: np.ndarray,
        kalman: np.ndarray,
        gate_px: float,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Markers to distinct blobs of their areas, jointly: the assignment of least total
        squared distance (each marker's nearer guess, optical flow or Kalman, to the blob;
        a marker left without a blob costs the squared gate), so a marker whose guess
        lands on a neighbour's blob does not take it from the neighbour whose own guess
        is near it. A blob that two markers' guesses find nearest and whose area is both
        their blobs merged (`_merged`) is nobody's. Returns (detected (n,) bool, the
        pixel of each detected marker's blob (n, 2), NaN otherwise); sets `_blob_id`,
        `_merged_ids` and the markers' running blob areas."""
        n = len(self.names)
        center_of: dict[int, np.ndarray] = {}
        area_of_blob: dict[int, float] = {}
        pairs: dict[tuple[int, int], float] = {}  # (marker, global id) -> distance, px
        for area, members in enumerate(self._members_of_area):
            centers = blobs[area].centers
            if not centers.shape[0]:
                continue
            guesses = np.stack([flow[members], kalman[members]])  # (2, k, 2)
            distances = np.linalg.norm(guesses[:, :, None] - centers[None, None], axis=3)
            distances = np.fmin(distances[0], distances[1])  # NaN guesses: the other one
            for k, index in zip(*np.nonzero(distances <= gate_px), strict=True):
                gid = int(global_id[area][index])
                center_of[gid], area_of_blob[gid] = centers[index], blobs[area].areas[index]
                key = (int(members[k]), gid)
                pairs[key] = min(pairs.get(key, np.inf), float(distances[k, index]))
        self._blob_id = np.full(n, -1)  # global id of each detected marker's blob
        self._merged_ids = set()  # blobs of two markers merged: nobody's
        nearest: dict[int, tuple[float, int]] = {}
        for (i, gid), distance in pairs.items():
            if distance < nearest.get(i, (np.inf, -1))[0]:
                nearest[i] = (distance, gid)
        contenders: dict[int, list[tuple[float, int]]] = {}
        for i, (distance, gid) in nearest.items():
            contenders.setdefault(gid, []).append((distance, i))
        for gid, claims in contenders.items():
            if len(claims) > 1 and self._merged(area_of_blob[gid], sorted(claims)):
                self._merged_ids.add(gid)
                self.merged_blobs += 1
        pairs = {key: d for key, d in pairs.items() if key[1] not in self._merged_ids}
        detected = np.zeros(n, dtype=bool)
        estimate = np.full((n, 2), np.nan)
        if not pairs:
            return detected, estimate
        rows = sorted({i for i, _ in pairs})
        columns = sorted({gid for _, gid in pairs})
        row_of = {i: r for r, i in enumerate(rows)}
        column_of = {gid: c for c, gid in enumerate(columns)}
        # a column per blob, then one "no blob" column per marker at the gate's cost
        cost = np.full((len(rows), len(columns) + len(rows)), UNASSIGNABLE)
        cost[:, len(columns) :][np.diag_indices(len(rows))] = gate_px**2
        for (i, gid), distance in pairs.items():
            cost[row_of[i], column_of[gid]] = distance**2
        for r, c in zip(*linear_sum_assignment(cost), strict=True):
            if c >= len(columns):
                continue
            i, gid = rows[r], columns[c]
            detected[i], estimate[i], self._blob_id[i] = True, center_of[gid], gid
            usual, area_px = self._blob_area[i], area_of_blob[gid]
            self._blob_area[i] = (
                area_px if np.isnan(usual) else usual + BLOB_AREA_SMOOTHING * (area_px - usual)
            )
        return detected, estimate

    def _merged(self, area_px: float, contenders: list[tuple[float, int]]) -> bool:
        """Whether a blob the two nearest contenders claim is both their blobs merged: its
        area at least `merged_blob_ratio` times the larger of their usual areas."""
        usual = self._blob_area[[contenders[0][1], contenders[1][1]]]
        ratio = self.settings.merged_blob_ratio
        return bool(np.isfinite(usual).all() and area_px >= ratio * usual.max())

    def _check_rigidity(
        self,
        frame: RgbdFrame,
        status: np.ndarray,
        positions: np.ndarray,
        flow: np.ndarray,
        kalman: np.ndarray,
        unseen_before: np.ndarray,
    ) -> np.ndarray:
        """Refuse detections that break their rigid group's 3D distances, and markers back
        from an occlusion that no measured group member confirms (module doc)."""
        measured = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
        self._rigid.learn(positions, measured)
        refused = self._rigid.violators(positions, measured, self._last_positions)
        kept = measured.copy()
        kept[refused] = False
        returning = (status == MARKER_DETECTED) & (
            unseen_before >= self.settings.confirm_after_unseen
        )
        returning[refused] = False
        unconfirmed = []
        for i in np.flatnonzero(returning):
            verdict = self._rigid.confirmed(int(i), kept)
            if verdict is not None and not (kept[i] and verdict):  # no depth, or no witness
                unconfirmed.append(int(i))
        kept[unconfirmed] = False
        for i in refused + unconfirmed:
            status[i] = MARKER_PREDICTED
            self._unseen[i] = self._elapsed + (unseen_before[i] if i in unconfirmed else 0)
            self._pixels[i] = flow[i] if np.isfinite(flow[i]).all() else kalman[i]
            self.rigidity_refusals += 1
        if refused or unconfirmed:
            which = np.array(refused + unconfirmed)
            # a refused detection's depth is no reference: back to the previous one
            self._depth[which] = self._depth_before[which]
            self._depth_age[which] = self._age_before[which]
            depth = self._lookup_depth(frame, status, which)
            positions[which] = deproject_pixels(self._pixels[which], depth[which],
                                                self.intrinsics)  # fmt: skip
        self._last_positions[kept] = positions[kept]
        return positions

    def _claimed_blobs(self, status: np.ndarray) -> set[int]:
        """Global ids of the blobs the detected markers sit on, and of the merged ones."""
        return {int(g) for g in self._blob_id[status == MARKER_DETECTED]} | self._merged_ids

    def _correct_3d(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        status: np.ndarray,
        positions: np.ndarray,
        pixels: np.ndarray,
    ) -> np.ndarray:
        """The 3D correction (module docstring); updates status, the tracker's pixels and
        the output `pixels` (model reprojections of MODEL_CORRECTED markers) in place."""
        s = self.settings
        order = self._model_order
        measured = positions.copy()
        measured[status != MARKER_DETECTED] = np.nan
        if self._model is None:
            if np.isfinite(measured[order]).all():
                self._model = TrackingModel(self.config.tracking_model, measured[order])
            return positions
        gating = s.model_reject_px is not None or s.model_gate_px is not None
        claimed = self._claimed_blobs(status) if gating else set()
        # innovation gate: a detection far from the model's prediction, while another
        # detected marker of its segment agrees with the model, is probably another
        # marker's blob; it neither feeds the model nor counts as detected. When no
        # detected marker of a segment agrees, the model has lost the segment: the
        # detections (already checked by the rigid groups) stand and the model follows.
        detected = status == MARKER_DETECTED
        if s.model_reject_px is not None:
            predicted = np.full((len(self.names), 2), np.nan)
            predicted[order] = project_points(self._model.predicted_markers(), self.intrinsics)
            far = np.linalg.norm(self._pixels - predicted, axis=1) > s.model_reject_px
            if self._rigid is not None:  # a detection that keeps its rigid groups is the
                # marker, and the model the one off: refused, it would stay refused (the
                # filters then follow the model) while the marker is in plain view
                with_depth = detected & np.isfinite(positions).all(axis=1)
                for i in np.flatnonzero(far & with_depth):
                    deviation = self._rigid.deviation(int(i), positions[i], positions, with_depth)
                    far[i] = deviation > self._rigid.tolerance_m
            for members in self._segment_members:
                refused = members[detected[members] & far[members]]
                if refused.size == 0 or not (detected[members] & ~far[members]).any():
                    continue
                for i in refused:
                    claimed.discard(int(self._blob_id[i]))
                    status[i] = MARKER_PREDICTED
                    self._unseen[i] = self._elapsed
                    measured[i] = np.nan
        # a segment with two measured markers (and its joint) has a determined pose:
        # only its hidden markers are re-found near their reprojection or placed there
        valid = np.isfinite(measured).all(axis=1)
        placed = np.zeros(len(self.names), dtype=bool)
        for members in self._segment_members:
            if valid[members].sum() >= DETERMINED_MARKERS:
                placed[members] = True
        no_depth = self._in_model & (status == MARKER_DETECTED) & np.isnan(positions).any(axis=1)
        wanted = bool((placed & (status != MARKER_DETECTED)).any() or no_depth.any())
        fk_model, updated = self._model.step(measured[order], refine=wanted)
        if not updated:
            return positions
        fk = np.full((len(self.names), 3), np.nan)
        fk[order] = fk_model
        distance = np.linalg.norm(fk - measured, axis=1)
        determined = [m[valid[m]] for m in self._segment_members
                      if valid[m].sum() >= DETERMINED_MARKERS]  # fmt: skip
        worst = max((statistics.median(distance[m].tolist()) for m in determined), default=0.0)
        if worst > s.model_reset_distance_m:  # the model lost a determined segment
            self._model.restart(measured[order])
            self.model_resets += 1
            fk[order] = self._model.markers()
        fk_pixels = np.full((len(self.names), 2), np.nan)
        fk_pixels[order] = project_points(fk[order], self.intrinsics)
        refound = []
        detected_3d = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
        for i in np.flatnonzero(placed & (status != MARKER_DETECTED)):
            area = self._area_of[i]
            index = -1
            if s.model_gate_px is not None:
                index, _ = self._snap(fk_pixels[i], blobs[area], s.model_gate_px)
            if index >= 0 and global_id[area][index] not in claimed:
                claimed.add(global_id[area][index])
                self._blob_id[i] = global_id[area][index]
                self._pixels[i] = pixels[i] = blobs[area].centers[index]
                status[i] = MARKER_DETECTED
                self._unseen[i] = 0
                refound.append(i)
            elif (
                self._rigid is None
                or self._rigid.deviation(int(i), fk[i], positions, detected_3d)
                <= 2 * self._rigid.tolerance_m
            ):  # an estimate must keep its rigid groups
                pixels[i] = fk_pixels[i]
                if s.model_seeds_filters:
                    self._pixels[i] = fk_pixels[i]
                status[i] = MARKER_MODEL_CORRECTED
                positions[i] = fk[i]
        if refound:
            depth_m = self._lookup_depth(frame, status, np.array(refound))
            positions[refound] = deproject_pixels(self._pixels[refound], depth_m[refound],
                                                  self.intrinsics)  # fmt: skip
        # detected markers without a usable depth: the model's depth along their ray
        if no_depth.any():
            positions[no_depth] = deproject_pixels(self._pixels[no_depth], fk[no_depth, 2],
                                                   self.intrinsics)  # fmt: skip
        return positions

    def _lookup_depth(
        self, frame: RgbdFrame, status: np.ndarray, which: np.ndarray | None = None
    ) -> np.ndarray:
        """Depth (m) around markers (`which`, default all; `depth_at`, expecting the
        marker's last detected depth while it is at most DEPTH_EXPECTATION_FRAMES old);
        NaN without one or after a jump of more than `max_depth_jump_m` per frame since
        that depth. Only DETECTED markers renew their reference depth: a predicted pixel
        may sit on an occluder or the background."""
        s = self.settings
        out = np.full(len(self.names), np.nan)
        for i in range(len(self.names)) if which is None else which:
            u, v = self._pixels[i]
            if status[i] == MARKER_LOST or np.isnan(u):
                continue
            last, age = self._depth[i], max(int(self._depth_age[i]), 1)
            expected = last if age <= DEPTH_EXPECTATION_FRAMES else float("nan")
            detected = status[i] == MARKER_DETECTED
            # a hole under a marker's own blob only: at a predicted pixel, the surface
            # around may be an occluder's or a neighbour's
            depth = depth_at(frame, u, v, s.depth_window_px, expected, in_hole=detected)
            if np.isnan(depth):
                continue
            jump = not np.isnan(last) and abs(depth - last) > s.max_depth_jump_m * age
            if jump and self._rejected[i] < s.max_rejected_depths:
                if detected:  # a jump: probably the background or an occluder
                    self._rejected[i] += 1
                continue
            out[i] = depth
            if detected:
                self._rejected[i] = 0
                self._depth[i], self._depth_age[i] = depth, 0
        return out

    def _reacquire(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        status: np.ndarray,
        positions: np.ndarray,
    ) -> np.ndarray:
        """Markers of a rigid group without a blob this frame, found again among the free
        blobs of their areas: the assignment (markers -> distinct free blobs) that keeps
        every learned distance to the group's detected markers and between the assigned
        ones within the tolerance, each assigned marker anchored by at least two such
        distances; the most markers, then the smallest mean error, win."""
        rigid = self._rigid
        claimed: set[int] | None = None  # found once a group needs it: most frames do not
        area_points: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # per area, this frame
        for k, group in enumerate(rigid.groups):
            reference = rigid.reference[k]
            if reference is None or len(group) < 3:
                continue
            usable = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
            found = [b for b, j in enumerate(group) if usable[j]]
            missing = [b for b in range(len(group)) if b not in found]
            if not missing:
                continue
            if claimed is None:
                claimed = self._claimed_blobs(status)
            candidates = self._free_blobs(frame, blobs, global_id, claimed, group, missing,
                                          area_points)  # fmt: skip
            best = self._best_assignment(reference, positions[group], found, missing, candidates)
            for b, (gid, center, point, depth) in best.items():
                i = group[b]
                claimed.add(gid)
                self._blob_id[i] = gid
                status[i] = MARKER_DETECTED
                self._pixels[i] = center
                self._kalman.reset(i, center)
                self._unseen[i] = 0
                self._depth[i], self._depth_age[i] = depth, 0
                self._rejected[i] = 0
                positions[i] = point
                self._last_positions[i] = point
                self.reacquired += 1
        return positions

    def _free_blobs(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        claimed: set[int],
        group: np.ndarray,
        missing: list[int],
        area_points: dict[int, tuple[np.ndarray, np.ndarray]],
    ) -> dict[int, list[tuple]]:
        """For each missing marker, (global id, pixel, 3D point, depth) of its area's free
        blobs; each area's blob depths and points are computed once per frame (area_points)."""
        out: dict[int, list[tuple]] = {}
        for b in missing:
            area = self._area_of[group[b]]
            if area not in area_points:
                area_points[area] = blob_positions(frame, blobs[area].centers, self.intrinsics,
                                                   self.settings.depth_window_px)  # fmt: skip
            depth, points = area_points[area]
            out[b] = [(int(global_id[area][index]), center, points[index], depth[index])
                      for index, center in enumerate(blobs[area].centers)
                      if int(global_id[area][index]) not in claimed
                      and np.isfinite(depth[index])]  # fmt: skip
        return out

    def _best_assignment(
        self,
        reference: np.ndarray,
        group_positions: np.ndarray,
        found: list[int],
        missing: list[int],
        candidates: dict[int, list[tuple]],
    ) -> dict[int, tuple]:
        """The consistent assignment of missing markers to candidate blobs (see _reacquire)."""
        tolerance = self._rigid.tolerance_m

        def fits_found(b: int, candidate: tuple) -> bool:
            return all(abs(np.linalg.norm(candidate[2] - group_positions[o]) - reference[b, o])
                       <= tolerance for o in found)  # fmt: skip

        # candidates must already keep the distances to the detected markers
        options = {b: [None, *(c for c in candidates[b] if fits_found(b, c))] for b in missing}
        if np.prod([len(o) for o in options.values()]) > MAX_ASSIGNMENTS:
            return {}  # too ambiguous this frame: leave the markers as they are
        best: dict[int, tuple] = {}
        best_key = (0, 0.0)
        for choice in itertools.product(*(options[b] for b in missing)):
            picked = {b: c for b, c in zip(missing, choice, strict=True) if c is not None}
            if len(picked) < best_key[0]:
                continue
            ids = [c[0] for c in picked.values()]
            if not picked or len(set(ids)) != len(ids):
                continue
            points = {b: group_positions[b] for b in found} | {b: c[2] for b, c in picked.items()}
            errors, consistent = [], True
            for b in picked:
                anchors = [abs(np.linalg.norm(points[b] - points[o]) - reference[b, o])
                           for o in points if o != b]  # fmt: skip
                if len(anchors) < 2 or max(anchors) > tolerance:
                    consistent = False
                    break
                errors.extend(anchors)
            if not consistent:
                continue
            key = (len(picked), -float(np.mean(errors)))
            if key > best_key or not best:
                best, best_key = picked, key
        return best
