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
  their predictions. Depth comes from `marker_tracker.depth` (the marker's own surface
  around its pixel, checked against its last detected depth); 3D positions from
  deprojection with the color intrinsics. After dropped frames (a jump in
  frame numbers: camera gaps, a loaded tracker taking the newest frame) the Kalman
  filters advance as many frames and every count — frames unseen, the age of a
  depth, `lost_after`, `confirm_after_unseen` — is in frames, not steps; the gate
  stays (growing it with the gap swapped more: docs/tracker.md, Dropped frames).

With rigid groups (`marker_tracker.rigidity`), learned from the labelled frame
(else the first frame showing a group whole): a detection that breaks its group's
3D distances or triangle heights is refused (of markers that disagree, the group's
largest consistent subset is kept; two lone markers disagreeing with nothing else
known are both refused, and a marker whose only witness was refused while agreeing
with it goes too: swapped markers keep their mutual distance). A marker unseen for
`confirm_after_unseen` frames — those dropped since the last step count, so after a
stall every marker is back from one, and refusals count as unseen — that snaps onto a
blob again is believed only when its groups witness it: one marker tracked all along,
or two measured ones (alone, or with one other marker back with it, it may have
snapped onto a neighbour's blob, e.g. the lateral forearm marker onto the ulnar
styloid's), so it stays PREDICTED until witnesses are back. Lost markers are then
searched among the free blobs (every height of their triangles held; a group with no
detected member only when its markers are not on a line: the arm's match any row of
blobs with their spacing), and the groups judged again with the markers found.
Markers a group cannot confirm stay lost: every `place_stuck_every` frames a group
with a LOST member is placed again whole from its learned distances alone
(`_place_stuck_groups`; docs/tracker.md, Dropped frames).

3D correction (paper §2.2.4), when the configuration has a tracking model:
the model is built once every segment has been seen whole, each in a frame of its
own (`tracking_model.ReferenceAssembly`: no frame need show all markers; it then
calibrates its joint centres, `tracking_model`); every
frame its EKF takes the detected markers' 3D positions and forward
kinematics gives all markers. A hidden marker whose segment has at least two
detected markers (a determined pose, with the joint) and whose model position
keeps its rigid-group distances to the detected markers within twice the
tolerance is MODEL_CORRECTED: the model's 3D position and its reprojection.
Those estimates are outputs only by default: the Kalman filters and the optical
flow go on from blobs and 2D predictions, as a model estimate a centimetre or two
off can pull a marker onto a neighbour's blob (seeding is an option,
`model_seeds_filters`; docs/tracker.md). The paper's two model gatings are options, off
by default (docs/tracker.md):
`model_reject_px` refuses a detection farther than that from the model's
prediction while another detected marker of its segment agrees with the model;
`model_gate_px` snaps the reprojection of a hidden marker to a free blob within that
radius (DETECTED again). A detected marker without a valid depth stays without a
3D position: the model's depth along its ray, tried before, put such markers 15-20 mm
off on low-contrast sessions as measurements (docs/tracker.md). If the model drifts from
a segment's detected markers (median distance above `model_reset_distance_m`)
its EKF restarts from a least-squares fit.

Returns `rgbd_camera.frames.LabelledMarkers` (camera optical frame) and
per-stage times (ms).
"""

from __future__ import annotations

import itertools
import statistics
import time
from typing import NamedTuple

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from marker_tracker.config import TrackerConfig, TrackingSettings
from marker_tracker.depth import DepthMemory, blob_positions
from marker_tracker.detection import Blobs, detect_blobs, global_blob_ids, grey_image
from marker_tracker.rigidity import RigidGroups, group_placements, has_shape, shape_kept
from marker_tracker.tracking_model import DETERMINED_MARKERS, ReferenceAssembly, TrackingModel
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

# confidence reported per status (LOST, DETECTED, PREDICTED, MODEL_CORRECTED): about the
# share of that status's pixels within 10 px of the truth (docs/tracker.md, Confidence)
CONFIDENCE = np.array([0.0, 1.0, 0.4, 0.6], dtype=np.float32)
# weight of a new blob area in a marker's running mean of its own blob's area
BLOB_AREA_SMOOTHING = 0.2
# largest number of marker-to-blob assignments tried per rigid group and frame
MAX_ASSIGNMENTS = 256
# cost of a marker-blob pair outside the gate in the joint assignment (px^2)
UNASSIGNABLE = 1e12
# Placing a stuck group again (`_place_stuck_groups`): the placements tried per group, the
# residual noise alone gives (m) and the least confidence of the best placement over the
# next one, as `marker_tracker.autolabel` rates its labellings.
PLACEMENTS_PER_GROUP = 8
PLACEMENT_NOISE_M = 0.003
PLACEMENT_MIN_CONFIDENCE = 0.25


class BlobCandidate(NamedTuple):
    """A free blob a lost marker may be found again on: its global id, centre (px), 3D
    point (m, camera frame) and depth (m)."""

    blob_id: int
    pixel: np.ndarray
    point_m: np.ndarray
    depth_m: float


class _StageClock:
    """Wall time per stage (ms) from one lap to the next; a stage timed twice adds up."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.ms[stage] = self.ms.get(stage, 0.0) + (now - self._last) * 1e3
        self._last = now


class TrackingError(ValueError):
    """Labelling or frames that the tracker cannot use."""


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
        inverse = np.stack(
            [
                np.stack([s[:, 1, 1], -s[:, 0, 1]], axis=1),
                np.stack([-s[:, 1, 0], s[:, 0, 0]], axis=1),
            ],
            axis=1,
        )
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
        self._members_of_area = [
            np.flatnonzero(np.array(self._area_of) == k) for k in range(len(config.areas))
        ]
        n = len(self.names)
        self._kalman = _PixelKalman(n, config.kalman.process_noise, config.kalman.measurement_noise)
        self._pixels = np.full((n, 2), np.nan)
        self._depth = DepthMemory(n, self.settings)
        self._unseen = np.zeros(n, dtype=int)  # frames since each marker's last blob
        self._elapsed = 1  # frames between the last two steps (more after dropped ones)
        self._gray: np.ndarray | None = None
        self.labelled = False
        spec = config.tracking_model
        self._model: TrackingModel | None = None
        self._assembly = ReferenceAssembly(spec) if spec else None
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
        self._last_accepted = np.zeros(n, dtype=np.int64)  # frame number of those positions
        self.rigidity_refusals = 0
        self.reacquired = 0
        self.groups_placed = 0
        self._placement_due = 0  # frames until stuck groups are looked at again
        self._frame_number: int | None = None
        self._blob_id = np.full(n, -1)
        self._blob_area = np.full(n, np.nan)  # px, running mean of each marker's own blob
        self._blob_share = np.full(n, np.nan)  # this frame's blob area over that mean
        self.merged_blobs = 0
        self._merged_ids: set[int] = set()

    # ------------------------------------------------------------ helpers

    def _blobs(self, frame: RgbdFrame, gray: np.ndarray) -> list[Blobs]:
        """Every area's blobs, from the grey image of the flow window (`_gray_image`), or
        its least colour channel for the areas that ask for it."""
        origin = self._flow_rect[:2]
        least = None
        if any(a.filters.least_channel for a in self.config.areas):
            x0, y0, x1, y1 = self._flow_rect
            least = grey_image(frame.color[y0:y1, x0:x1], True)
        return [
            detect_blobs(
                least if a.filters.least_channel else gray,
                frame.depth,
                frame.depth_scale_m,
                a,
                origin,
            )
            for a in self.config.areas
        ]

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
        return grey_image(frame.color[y0:y1, x0:x1], False, frame.color_encoding)

    def _check(self, frame: RgbdFrame) -> None:
        if (frame.intrinsics.width, frame.intrinsics.height) != (
            self.intrinsics.width,
            self.intrinsics.height,
        ):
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
        blob with a depth, otherwise once every segment has been seen whole.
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
        self._depth.forget()
        self._blob_area[:] = np.nan
        self._gray = gray
        self._model = None
        self._forget_rigidity()
        self._frame_number = frame.frame_number
        self.labelled = True
        # the labelled markers, placed by the user, are the first 3D reference: of the
        # rigid groups (all of whose markers are on blobs with a depth) and of the model
        status = np.where(self._unseen == 0, MARKER_DETECTED, MARKER_LOST).astype(np.uint8)
        depth_m = self._depth.lookup(frame, self._pixels, status)
        positions = deproject_pixels(self._pixels, depth_m, self.intrinsics)
        if self._rigid is not None:
            measured = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
            self._rigid.learn(positions, measured)
            self._last_positions[measured] = positions[measured]
            self._last_accepted[measured] = frame.frame_number
        if self._model_order is not None:  # the model's configuration starts from here
            self._assembly = ReferenceAssembly(self.config.tracking_model)
            self._build_model(positions[self._model_order])
        return self._pixels.copy()

    def _build_model(self, measured_m: np.ndarray) -> None:
        """The tracking model, once every segment has been seen whole
        (`tracking_model.ReferenceAssembly`); measured_m: this frame's model markers (k, 3),
        NaN where not measured. A configuration assembled from earlier frames is not this
        frame's pose: the filter then starts from a least-squares fit to this frame."""
        reference = self._assembly.add(measured_m)
        if reference is None:
            return
        self._model = TrackingModel(self.config.tracking_model, reference)
        if not np.isfinite(measured_m).all():
            self._model.restart(measured_m)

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
        return {
            n: (float(u), float(v))
            for n, (u, v) in zip(self.names, self._pixels, strict=True)
            if np.isfinite(u) and np.isfinite(v)
        }

    def counters(self) -> dict[str, int]:
        """What the checks did so far: detections refused by the rigid groups, markers found
        again among the free blobs, blobs left to nobody as two markers' merged blobs,
        3D-model restarts, whether the model calibrated (0/1)."""
        return {
            "rigidity_refusals": self.rigidity_refusals,
            "merged_blobs": self.merged_blobs,
            "reacquired": self.reacquired,
            "groups_placed": self.groups_placed,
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
        clock = _StageClock()
        gray = self._gray_image(frame)
        blobs = self._blobs(frame, gray)
        clock.lap("detection")
        kalman = self._advance(frame.frame_number)
        flow = self._optical_flow(gray)
        clock.lap("prediction")
        # blobs of overlapping areas are the same physical blob: one global list of ids
        global_id = global_blob_ids(blobs)
        unseen_before = self._unseen.copy()
        status = self._correct_2d(blobs, global_id, flow, kalman)
        self._gray = gray
        clock.lap("correction")
        positions = self._positions_3d(frame, blobs, global_id, status, flow, kalman, unseen_before)
        clock.lap("depth_3d")
        pixels = self._pixels.copy()
        if self._model_order is not None:
            positions = self._correct_3d(frame, blobs, global_id, status, positions, pixels)
            clock.lap("model_3d")
        self._update_filters(status)
        clock.lap("correction")
        return self._output(frame, pixels, positions, status), clock.ms

    def _advance(self, frame_number: int) -> np.ndarray:
        """Frames elapsed since the last step (a jump in frame numbers after dropped frames,
        at most `lost_after + 1`); the Kalman filters advanced as many: their pixels (n, 2)."""
        gap = frame_number - self._frame_number if self._frame_number is not None else 1
        self._elapsed = min(max(gap, 1), self.settings.lost_after + 1)
        self._frame_number = frame_number
        return self._kalman.predict(self._elapsed)

    def _optical_flow(self, gray: np.ndarray) -> np.ndarray:
        """Pyramidal Lucas-Kanade from the previous frame's grey image: each known marker's
        pixel now (n, 2), NaN where LK's status fails or its error is large."""
        s = self.settings
        flow = np.full_like(self._pixels, np.nan)
        known = ~np.isnan(self._pixels).any(axis=1)
        if known.any() and self._gray is not None:
            origin = np.array(self._flow_rect[:2], dtype=np.float64)
            points = (self._pixels[known] - origin).astype(np.float32).reshape(-1, 1, 2)
            moved, status, error = cv2.calcOpticalFlowPyrLK(
                self._gray,
                gray,
                points,
                None,
                winSize=(s.flow_window_px, s.flow_window_px),
                maxLevel=s.flow_levels,
                criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 10, 0.03),
            )
            good = (status.reshape(-1) == 1) & (error.reshape(-1) < s.flow_max_error)
            values = moved.reshape(-1, 2).astype(np.float64) + origin
            values[~good] = np.nan
            flow[known] = values
        return flow

    def _correct_2d(
        self,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        flow: np.ndarray,
        kalman: np.ndarray,
    ) -> np.ndarray:
        """Markers on their assigned blobs (DETECTED), else on their prediction (the flow's,
        else the Kalman's: PREDICTED) until unseen for more than `lost_after` frames
        (LOST); the status (n,), the tracker's pixels and unseen counts updated."""
        detected, estimate = self._assign(
            blobs, global_id, flow, kalman, self.config.gating_radius_px
        )
        status = np.full(len(self.names), MARKER_LOST, dtype=np.uint8)
        for i in range(len(self.names)):
            if detected[i]:
                self._pixels[i] = estimate[i]
                self._unseen[i] = 0
                status[i] = MARKER_DETECTED
                continue
            self._unseen[i] += self._elapsed
            if self._unseen[i] > self.settings.lost_after:
                self._pixels[i] = np.nan
                continue
            self._pixels[i] = flow[i] if not np.isnan(flow[i]).any() else kalman[i]
            status[i] = MARKER_PREDICTED
        return status

    def _positions_3d(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        status: np.ndarray,
        flow: np.ndarray,
        kalman: np.ndarray,
        unseen_before: np.ndarray,
    ) -> np.ndarray:
        """3D positions (n, 3) m of the markers' pixels from their depth, checked by the
        rigid groups, with markers found again among the free blobs (updates status)."""
        self._depth.advance(self._elapsed)
        depth_m = self._depth.lookup(frame, self._pixels, status, partial=self._partial(status))
        positions = deproject_pixels(self._pixels, depth_m, self.intrinsics)
        if self._rigid is not None:
            positions = self._check_rigidity(frame, status, positions, flow, kalman, unseen_before)
        # a depth nearer than the marker can have come is no position (`DepthMemory`): the
        # rigid groups have judged the blob with it, nothing after uses it
        positions[(status == MARKER_DETECTED) & self._depth.implausible] = np.nan
        if self._rigid is not None:
            area_points: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # per area, this frame
            before = status == MARKER_DETECTED
            positions = self._reacquire(frame, blobs, global_id, status, positions, area_points)
            positions = self._place_stuck_groups(
                frame, blobs, global_id, status, positions, area_points
            )
            if ((status == MARKER_DETECTED) & ~before).any():
                self._recheck_rigidity(status, positions, flow, kalman, unseen_before)
            accepted = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
            self._last_positions[accepted] = positions[accepted]
            self._last_accepted[accepted] = frame.frame_number
        return positions

    def _partial(self, status: np.ndarray) -> np.ndarray:
        """Detected markers whose blob is under `partial_blob_share` of its usual area: a
        sliver of a marker at an occluder's rim."""
        share = self.settings.partial_blob_share
        return (status == MARKER_DETECTED) & (self._blob_share < share)

    def _update_filters(self, status: np.ndarray) -> None:
        """The Kalman filters corrected with the detected pixels (and the model's, with
        `model_seeds_filters`)."""
        seeding = (
            MARKER_DETECTED,
            MARKER_MODEL_CORRECTED if self.settings.model_seeds_filters else -1,
        )
        corrected = np.flatnonzero(np.isin(status, seeding))
        self._kalman.update(corrected, self._pixels[corrected])

    def _output(
        self, frame: RgbdFrame, pixels: np.ndarray, positions: np.ndarray, status: np.ndarray
    ) -> LabelledMarkers:
        """The frame's markers; a PREDICTED marker has a pixel and no 3D position (the depth
        at a predicted pixel is whatever covers the marker there)."""
        positions[status == MARKER_PREDICTED] = np.nan
        return LabelledMarkers(
            stamp_ns=frame.stamp_ns,
            frame_number=frame.frame_number,
            names=self.names,
            pixels=pixels,
            positions_m=positions,
            status=status,
            confidence=CONFIDENCE[status],
            frame_id=frame.frame_id,
        )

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
        self._blob_share[:] = np.nan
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
            self._blob_share[i] = area_px / usual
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
        implausible = self._depth.implausible
        self._rigid.learn(positions, measured & ~implausible)
        refused = self._rigid.violators(
            positions, measured, self._last_positions, self._frame_number - self._last_accepted
        )
        refused += self._rigid.accomplices(refused, positions, measured)
        kept = measured.copy()
        kept[refused] = False
        # frames without a sight of the marker: those it was not found on, and those
        # dropped since the last step (after a stall every marker is back from one)
        returning = (status == MARKER_DETECTED) & (
            unseen_before + self._elapsed - 1 >= self.settings.confirm_after_unseen
        )
        returning[refused] = False
        steady = kept & ~returning
        unconfirmed = []
        for i in np.flatnonzero(returning):
            verdict = self._rigid.confirmed(int(i), kept, steady)
            if verdict is not None and not (kept[i] and verdict):  # no depth, or no witness
                unconfirmed.append(int(i))
        kept[unconfirmed] = False
        if refused or unconfirmed:
            which = np.array(refused + unconfirmed)
            self._refuse(which, status, flow, kalman, unseen_before)
            depth = self._depth.lookup(frame, self._pixels, status, which)
            positions[which] = deproject_pixels(self._pixels[which], depth[which], self.intrinsics)
        return positions

    def _recheck_rigidity(
        self,
        status: np.ndarray,
        positions: np.ndarray,
        flow: np.ndarray,
        kalman: np.ndarray,
        unseen_before: np.ndarray,
    ) -> None:
        """The rigid groups judged again once markers were found again: a marker back on
        its blob is a witness the first check lacked (a neighbour's marker that took its
        blob while it was gone now breaks its distances); the refused lose their 3D
        position."""
        measured = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
        age = self._frame_number - self._last_accepted
        refused = np.array(self._rigid.violators(positions, measured, self._last_positions, age))
        if refused.size:
            self._refuse(refused, status, flow, kalman, unseen_before)
            positions[refused] = np.nan

    def _refuse(
        self,
        which: np.ndarray,
        status: np.ndarray,
        flow: np.ndarray,
        kalman: np.ndarray,
        unseen_before: np.ndarray,
    ) -> None:
        """Detections the rigid groups refuse: PREDICTED, back on their prediction (the
        flow's, else the Kalman's), their depth memory back to the previous frame's (a
        refused detection's depth is no reference), unseen on their own blob since
        before (a marker refused frame after frame is coming back when it passes, and
        needs its witnesses then)."""
        status[which] = MARKER_PREDICTED
        self._unseen[which] = unseen_before[which] + self._elapsed
        for i in which:
            self._pixels[i] = flow[i] if np.isfinite(flow[i]).all() else kalman[i]
        self.rigidity_refusals += len(which)
        self._depth.restore(which)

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
            self._build_model(measured[order])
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
        wanted = bool((placed & (status != MARKER_DETECTED)).any())
        fk_model, updated = self._model.step(measured[order], refine=wanted)
        if not updated:
            return positions
        fk = np.full((len(self.names), 3), np.nan)
        fk[order] = fk_model
        distance = np.linalg.norm(fk - measured, axis=1)
        determined = [
            m[valid[m]] for m in self._segment_members if valid[m].sum() >= DETERMINED_MARKERS
        ]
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
            depth_m = self._depth.lookup(frame, self._pixels, status, np.array(refound))
            positions[refound] = deproject_pixels(
                self._pixels[refound], depth_m[refound], self.intrinsics
            )
        return positions

    def _reacquire(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        status: np.ndarray,
        positions: np.ndarray,
        area_points: dict[int, tuple[np.ndarray, np.ndarray]],
    ) -> np.ndarray:
        """Markers of a rigid group without a blob this frame, found again among the free
        blobs of their areas: the assignment (markers -> distinct free blobs) that keeps
        every learned distance to the group's detected markers and between the assigned
        ones within the tolerance, each assigned marker anchored by at least two such
        distances and keeping every height over its anchors (`rigidity.shape_kept`);
        with no detected member, only a shape (`rigidity.has_shape`) identifies the
        markers; the most markers, then the smallest mean error, win."""
        rigid = self._rigid
        claimed: set[int] | None = None  # found once a group needs it: most frames do not
        for k, group in enumerate(rigid.groups):
            reference = rigid.reference[k]
            if reference is None or len(group) < 3:
                continue
            usable = (status == MARKER_DETECTED) & np.isfinite(positions).all(axis=1)
            found = [b for b, j in enumerate(group) if usable[j]]
            # a marker on its own blob without a depth (a hole) is not missing: moved to
            # another blob whose depth fits, it would take a neighbour's
            missing = [b for b, j in enumerate(group) if status[j] != MARKER_DETECTED]
            if not missing:
                continue
            if claimed is None:
                claimed = self._claimed_blobs(status)
            candidates = self._free_blobs(
                frame, blobs, global_id, claimed, group, missing, area_points
            )
            best = self._best_assignment(reference, positions[group], found, missing, candidates)
            for b, candidate in best.items():
                claimed.add(candidate.blob_id)
                self._put_on_blob(int(group[b]), candidate, status, positions)
                self.reacquired += 1
        return positions

    def _put_on_blob(
        self, i: int, candidate: BlobCandidate, status: np.ndarray, positions: np.ndarray
    ) -> None:
        """Marker i found on a blob by its group's geometry: DETECTED there, its filters
        started again from it."""
        self._blob_id[i] = candidate.blob_id
        status[i] = MARKER_DETECTED
        self._pixels[i] = candidate.pixel
        self._kalman.reset(i, candidate.pixel)
        self._unseen[i] = 0
        self._depth.renew(i, candidate.depth_m)
        positions[i] = candidate.point_m

    def _place_stuck_groups(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        global_id: list[np.ndarray],
        status: np.ndarray,
        positions: np.ndarray,
        area_points: dict[int, tuple[np.ndarray, np.ndarray]],
    ) -> np.ndarray:
        """A way out of a wrong state: every `place_stuck_every` frames, the rigid groups with
        a LOST member are placed again whole, from their learned distances alone. A wrong
        anchor (a marker on a neighbour's blob after a stall) keeps `_reacquire` from
        finding the group's lost members for good; here every placement of all of their
        members on the blobs of their areas (those that markers of other groups sit on
        left out) is searched, groups sharing a marker placed together, and the best one
        taken when it is clearly better than the next (the confidence of
        `marker_tracker.autolabel`); members already on their blob are left alone."""
        every = self.settings.place_stuck_every
        self._placement_due -= self._elapsed
        lost = self._unseen > self.settings.lost_after
        if not every or self._placement_due > 0 or not lost.any():
            return positions
        self._placement_due = every
        rigid = self._rigid
        stuck = [
            k
            for k, g in enumerate(rigid.groups)
            if rigid.reference[k] is not None and len(g) >= 3 and lost[g].any()
        ]
        if not stuck:
            return positions
        members = sorted({int(m) for k in stuck for m in rigid.groups[k]})
        others = np.setdiff1d(np.flatnonzero(status == MARKER_DETECTED), members)
        taken = {int(g) for g in self._blob_id[others]} | self._merged_ids
        pool: dict[int, BlobCandidate] = {}  # global blob id -> the blob, once per blob
        area_of_blob: dict[int, set[int]] = {}
        for area in sorted({self._area_of[m] for m in members}):
            depth, points = self._blob_points(frame, blobs, area, area_points)
            for index, center in enumerate(blobs[area].centers):
                blob = int(global_id[area][index])
                if blob in taken or not np.isfinite(depth[index]):
                    continue
                pool.setdefault(blob, BlobCandidate(blob, center, points[index], depth[index]))
                area_of_blob.setdefault(blob, set()).add(area)
        ids = list(pool)
        if len(ids) < 3:
            return positions
        points = np.array([pool[b].point_m for b in ids])
        distances = np.linalg.norm(points[:, None] - points[None], axis=2)
        placements = {}  # the stuck groups that can be placed on this frame
        for k in stuck:
            choices = [
                [j for j, b in enumerate(ids) if self._area_of[m] in area_of_blob[b]]
                for m in rigid.groups[k]
            ]
            found = group_placements(rigid.reference[k], choices, distances, rigid.tolerance_m)
            if found:
                placements[k] = found[:PLACEMENTS_PER_GROUP]
        stuck = list(placements)
        if not stuck:
            return positions
        combined = []
        for choice in itertools.product(*placements.values()):
            blob_of: dict[int, int] = {}
            for k, (_, where) in zip(stuck, choice, strict=True):
                for m, j in zip(rigid.groups[k], where, strict=True):
                    if blob_of.setdefault(int(m), j) != j:
                        break
                else:
                    continue
                break
            else:
                if len(set(blob_of.values())) == len(blob_of):
                    combined.append((max(c for c, _ in choice), blob_of))
        if not combined:
            return positions
        combined.sort(key=lambda item: item[0])
        best, blob_of = combined[0]
        if len(combined) > 1:
            second = combined[1][0]
            confidence = 1.0 - (best + PLACEMENT_NOISE_M) / (second + PLACEMENT_NOISE_M)
            if confidence < PLACEMENT_MIN_CONFIDENCE:
                return positions  # ambiguous: guessing could make it worse
        moved = False
        for m, j in blob_of.items():
            candidate = pool[ids[j]]
            if status[m] == MARKER_DETECTED and self._blob_id[m] == candidate.blob_id:
                continue
            moved = True
            self._put_on_blob(m, candidate, status, positions)
        # a marker of a group not placed on this frame that sat on a placed blob was on
        # another's: it loses the blob (PREDICTED, no 3D position), as a wrong anchor should
        placed = {pool[ids[j]].blob_id for j in blob_of.values()}
        for i in np.flatnonzero(status == MARKER_DETECTED):
            if int(i) not in blob_of and int(self._blob_id[i]) in placed:
                status[i], positions[i], self._blob_id[i] = MARKER_PREDICTED, np.nan, -1
                self._unseen[i] = self._elapsed
        self.groups_placed += int(moved)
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
    ) -> dict[int, list[BlobCandidate]]:
        """For each missing marker, its area's free blobs with a depth."""
        out: dict[int, list[BlobCandidate]] = {}
        for b in missing:
            area = self._area_of[group[b]]
            depth, points = self._blob_points(frame, blobs, area, area_points)
            out[b] = [
                BlobCandidate(int(global_id[area][index]), center, points[index], depth[index])
                for index, center in enumerate(blobs[area].centers)
                if int(global_id[area][index]) not in claimed and np.isfinite(depth[index])
            ]
        return out

    def _blob_points(
        self,
        frame: RgbdFrame,
        blobs: list[Blobs],
        area: int,
        area_points: dict[int, tuple[np.ndarray, np.ndarray]],
    ) -> tuple[np.ndarray, np.ndarray]:
        """(depth (k,), camera-frame points (k, 3)) m of an area's blobs (`blob_positions`),
        computed once per frame: `area_points` is the frame's cache."""
        if area not in area_points:
            area_points[area] = blob_positions(
                frame, blobs[area].centers, self.intrinsics, self.settings.depth_window_px
            )
        return area_points[area]

    def _best_assignment(
        self,
        reference: np.ndarray,
        group_positions: np.ndarray,
        found: list[int],
        missing: list[int],
        candidates: dict[int, list[BlobCandidate]],
    ) -> dict[int, BlobCandidate]:
        """The consistent assignment of missing markers to candidate blobs (see _reacquire)."""
        tolerance = self._rigid.tolerance_m

        def fits_found(b: int, candidate: BlobCandidate) -> bool:
            return all(
                abs(np.linalg.norm(candidate.point_m - group_positions[o]) - reference[b, o])
                <= tolerance
                for o in found
            )

        # candidates must already keep the distances to the detected markers
        options = {b: [None, *(c for c in candidates[b] if fits_found(b, c))] for b in missing}
        if np.prod([len(o) for o in options.values()]) > MAX_ASSIGNMENTS:
            return {}  # too ambiguous this frame: leave the markers as they are
        best: dict[int, BlobCandidate] = {}
        best_key = (0, 0.0)
        shaped: dict[tuple[int, ...], bool] = {}  # has_shape per set of picked members
        for choice in itertools.product(*(options[b] for b in missing)):
            picked = {b: c for b, c in zip(missing, choice, strict=True) if c is not None}
            if len(picked) < best_key[0]:
                continue
            ids = [c.blob_id for c in picked.values()]
            if not picked or len(set(ids)) != len(ids):
                continue
            if not found:  # from nothing, only a shape identifies the markers
                members = tuple(picked)
                if members not in shaped:
                    shaped[members] = has_shape(reference, list(members), tolerance)
                if not shaped[members]:
                    continue
            points = {b: group_positions[b] for b in found} | {
                b: c.point_m for b, c in picked.items()
            }
            distances = np.zeros_like(reference)
            for a, o in itertools.combinations(points, 2):
                distances[a, o] = distances[o, a] = np.linalg.norm(points[a] - points[o])
            errors, consistent = [], True
            for b in picked:
                others = [o for o in points if o != b]
                anchors = [abs(distances[b, o] - reference[b, o]) for o in others]
                if (
                    len(anchors) < 2
                    or max(anchors) > tolerance
                    or not shape_kept(reference, distances, b, others, tolerance)
                ):
                    consistent = False
                    break
                errors.extend(anchors)
            if not consistent:
                continue
            key = (len(picked), -float(np.mean(errors)))
            if key > best_key or not best:
                best, best_key = picked, key
        return best
