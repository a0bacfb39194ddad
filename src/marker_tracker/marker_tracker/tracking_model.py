"""Articulated tracking model for the 3D correction (paper §2.2.4), in the camera frame.

Built once from one frame's 3D marker positions (camera optical frame, m):
every segment's frame is parallel to the camera axes with its origin at the
segment's joint, and q = 0 reproduces that frame exactly. The root segment
is free (3 translations + 3 rotations); the others turn about a joint, first
placed at a marker of an ancestor segment (e.g. the forearm about the lateral
epicondyle). Skin markers are not joint centres (the glenohumeral centre is
centimetres from the acromion marker), so over its first `calibration_frames`
updates the model also collects every segment's pose (rigid fit of its
markers to the build frame) and then moves each joint to its functional
centre — the point fixed in both the parent's and the child's frame (SCoRE,
Ehrig et al. 2006, J Biomech 39:2798), regularized toward the marker so that
a direction the motion does not reveal (along a hinge axis) stays there —
and rebuilds itself, keeping its state. Per frame, biorbd's marker EKF
(KalmanReconsMarkers) turns the measured markers (NaN = not measured) into q,
and forward kinematics gives every marker's 3D position — the occluded ones
included.
"""

from __future__ import annotations

import itertools
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbd_camera.rigid import rigid_fit

# measured markers that, with its joint, determine a segment's pose; a segment with fewer
# is held (TrackingModel.step) and its hidden markers get no estimate (the tracker)
DETERMINED_MARKERS = 2


class TrackingModelError(ValueError):
    """A tracking-model definition that cannot be built."""


@dataclass(frozen=True)
class SegmentSpec:
    """One rigid segment: its markers, parent (None for the root), joint and DoFs.

    joint_at: a marker of an ancestor segment the joint sits on (None: the
    segment's own first marker); translations / rotations: axes among "xyz"
    (camera axes at the build frame), the root needs all six to be free.
    """

    name: str
    markers: tuple[str, ...]
    parent: str | None = None
    joint_at: str | None = None
    translations: str = ""
    rotations: str = "xyz"

    def __post_init__(self) -> None:
        for label, axes in (("translations", self.translations), ("rotations", self.rotations)):
            if any(a not in "xyz" for a in axes) or len(set(axes)) != len(axes):
                raise TrackingModelError(
                    f"segment {self.name}: {label} {axes!r}; expected distinct axes among 'xyz'"
                )
        if not self.markers:
            raise TrackingModelError(f"segment {self.name} has no markers")


# The paper's four segments for the 13-marker set: thorax free, shoulder
# (acromion cluster + AC) about the sternoclavicular marker, arm about the AC
# marker, forearm about the lateral epicondyle.
DEFAULT_SEGMENTS = (
    SegmentSpec("thorax", ("xiph", "ster", "clavsc"), translations="xyz"),
    SegmentSpec("shoulder", ("M1", "M2", "M3", "clavac"), "thorax", joint_at="clavsc"),
    SegmentSpec("arm", ("delt", "arm_l", "epic_l"), "shoulder", joint_at="clavac"),
    SegmentSpec("forearm", ("larm_l", "styl_r", "styl_u"), "arm", joint_at="epic_l"),
)


SCALAR_SETTINGS = (
    "rate_hz",
    "noise_factor",
    "error_factor",
    "min_markers",
    "calibration_frames",
    "joint_prior_sd_m",
    "marker_noise_m",
    "refine_iterations",
    "refine_damping",
)


@dataclass(frozen=True)
class TrackingModelSettings:
    """Segments and EKF settings: rate (Hz), biorbd noise and error factors,
    min_markers: fewest measured markers for a model update; calibration_frames:
    updates over which the joint centres are estimated (0: they stay on the
    markers); joint_prior_sd_m: how far (SD, m) a centre may move from its marker
    without evidence; marker_noise_m: SD of a measured marker (m); refine_iterations,
    refine_damping: Gauss-Newton steps after each EKF update and their damping (m^2 per
    rad^2 or m^2), `TrackingModel.step`."""

    segments: tuple[SegmentSpec, ...] = DEFAULT_SEGMENTS
    rate_hz: float = 60.0
    noise_factor: float = 1e-8
    error_factor: float = 1e-5
    min_markers: int = 4
    calibration_frames: int = 90
    joint_prior_sd_m: float = 0.05
    marker_noise_m: float = 0.002
    refine_iterations: int = 2
    refine_damping: float = 1e-5

    def __post_init__(self) -> None:
        names = [s.name for s in self.segments]
        if len(set(names)) != len(names):
            raise TrackingModelError(f"segment names {names} are not unique")
        roots = [s.name for s in self.segments if s.parent is None]
        if len(roots) != 1 or self.segments[0].parent is not None:
            raise TrackingModelError(f"the first segment must be the only root; roots: {roots}")
        seen: set[str] = set()
        for segment in self.segments:
            if segment.parent is not None and segment.parent not in seen:
                raise TrackingModelError(
                    f"segment {segment.name}: parent {segment.parent!r} must be defined before it"
                )
            seen.add(segment.name)
        markers = [m for s in self.segments for m in s.markers]
        duplicates = sorted({m for m in markers if markers.count(m) > 1})
        if duplicates:
            raise TrackingModelError(f"markers {duplicates} are on several segments")
        if self.min_markers < 3:
            raise TrackingModelError("min_markers must be >= 3 to place the root segment")
        if self.calibration_frames < 0:
            raise TrackingModelError(f"calibration_frames = {self.calibration_frames}; >= 0")
        if self.joint_prior_sd_m <= 0 or self.marker_noise_m <= 0 or self.refine_damping <= 0:
            raise TrackingModelError(
                "joint_prior_sd_m, marker_noise_m and refine_damping must be > 0"
            )
        if self.refine_iterations < 0:
            raise TrackingModelError(f"refine_iterations = {self.refine_iterations}; >= 0")

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Markers of the model, segment by segment."""
        return tuple(m for s in self.segments for m in s.markers)

    def segment_indices(self) -> list[np.ndarray]:
        """Per segment, the indices of its markers in `marker_names`."""
        bounds = np.cumsum([0] + [len(s.markers) for s in self.segments])
        return [np.arange(a, b) for a, b in itertools.pairwise(bounds)]

    @classmethod
    def from_dict(cls, content: dict) -> TrackingModelSettings:
        """From the `tracking_model` section of a tracker YAML."""
        try:
            segments = (
                tuple(
                    SegmentSpec(
                        name=str(s["name"]),
                        markers=tuple(str(m) for m in s["markers"]),
                        parent=s.get("parent"),
                        joint_at=s.get("joint_at"),
                        translations=str(s.get("translations", "")),
                        rotations=str(s.get("rotations", "xyz")),
                    )
                    for s in content.get("segments", [])
                )
                or DEFAULT_SEGMENTS
            )
            extra = {k: content[k] for k in SCALAR_SETTINGS if k in content}
            return cls(segments, **extra)
        except (KeyError, TypeError, AttributeError) as err:
            raise TrackingModelError(f"invalid tracking_model section: {err!r}") from err

    def to_dict(self) -> dict:
        """The YAML form (inverse of `from_dict`)."""
        return {
            "segments": [
                {
                    "name": s.name,
                    "markers": list(s.markers),
                    "parent": s.parent,
                    "joint_at": s.joint_at,
                    "translations": s.translations,
                    "rotations": s.rotations,
                }
                for s in self.segments
            ],
        } | {k: getattr(self, k) for k in SCALAR_SETTINGS}


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def joint_priors(
    settings: TrackingModelSettings, positions_m: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """Each non-root segment's joint at its marker (`joint_at`, or its own first marker),
    camera frame (m); checks that `joint_at` is a marker of an ancestor segment."""
    segment_of = {m: s.name for s in settings.segments for m in s.markers}
    by_name = {s.name: s for s in settings.segments}
    priors = {}
    for segment in settings.segments[1:]:
        joint_marker = segment.joint_at or segment.markers[0]
        if segment.joint_at is not None:
            ancestors, parent = set(), segment.parent
            while parent is not None:
                ancestors.add(parent)
                parent = by_name[parent].parent
            if segment_of.get(joint_marker) not in ancestors:
                raise TrackingModelError(
                    f"segment {segment.name}: joint_at {joint_marker!r} is not a marker of an"
                    " ancestor segment"
                )
        priors[segment.name] = np.asarray(positions_m[joint_marker], dtype=np.float64)
    return priors


def build_biomod(
    settings: TrackingModelSettings,
    positions_m: dict[str, np.ndarray],
    joint_centres_m: dict[str, np.ndarray] | None = None,
) -> str:
    """bioMod text of the model whose q = 0 puts every marker at `positions_m` (camera
    frame); joints at `joint_centres_m` (segment name -> camera-frame point, m) where
    given, else at their markers (`joint_priors`)."""
    joints = joint_priors(settings, positions_m) | (joint_centres_m or {})
    origin: dict[str, np.ndarray] = {}
    lines = ["version 4", "", "// marker_tracker tracking model, camera optical frame", ""]
    for segment in settings.segments:
        if segment.parent is None:
            origin[segment.name] = np.asarray(positions_m[segment.markers[0]], dtype=np.float64)
        else:
            origin[segment.name] = np.asarray(joints[segment.name], dtype=np.float64)
        offset = origin[segment.name] - (origin[segment.parent] if segment.parent else 0.0)
        lines += [f"segment {segment.name}"]
        if segment.parent:
            lines += [f"    parent {segment.parent}"]
        lines += [f"    RT 0 0 0 xyz {_fmt(offset)}"]
        if segment.translations:
            lines += [f"    translations {segment.translations}"]
        if segment.rotations:
            lines += [f"    rotations {segment.rotations}"]
        lines += [
            "    mass 1",
            "    com 0 0 0",
            "    inertia 0.01 0 0 0 0.01 0 0 0 0.01",
            "endsegment",
            "",
        ]
        for marker in segment.markers:
            local = np.asarray(positions_m[marker], dtype=np.float64) - origin[segment.name]
            lines += [
                f"marker {marker}",
                f"    parent {segment.name}",
                f"    position {_fmt(local)}",
                "endmarker",
                "",
            ]
    return "\n".join(lines)


class JointCalibration:
    """Functional joint centres from segment poses (module docstring).

    For a joint between parent p and child c, with (R, t) each segment's rigid
    fit from the build frame to a frame, the centre is the pair of build-frame
    points (a, b) minimizing sum_frames |R_p a + t_p - R_c b - t_c|^2 / noise^2
    + (|a - prior|^2 + |b - prior|^2) / prior_sd^2; the centre is (a + b) / 2.
    Only the 6x6 normal equations are kept per joint.
    """

    def __init__(self, settings: TrackingModelSettings, reference_m: np.ndarray) -> None:
        """reference_m: the build frame's markers (n, 3), `settings.marker_names` order."""
        names = settings.marker_names
        self.settings = settings
        self.reference_m = np.asarray(reference_m, dtype=np.float64)
        self._members = settings.segment_indices()
        index = {s.name: k for k, s in enumerate(settings.segments)}
        self._joints = [(index[s.parent], k) for k, s in enumerate(settings.segments) if s.parent]
        self._normal = np.zeros((len(self._joints), 6, 6))
        self._rhs = np.zeros((len(self._joints), 6))
        self.frames_used = np.zeros(len(self._joints), dtype=int)
        self.frames = 0
        self.priors = joint_priors(settings, dict(zip(names, self.reference_m, strict=True)))

    def add(self, measured_m: np.ndarray) -> None:
        """One frame's markers (n, 3) m, NaN = not measured; a segment needs 3 measured
        markers for its pose, a joint both of its segments' poses."""
        self.frames += 1
        poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for k, members in enumerate(self._members):
            valid = members[np.isfinite(measured_m[members]).all(axis=1)]
            if valid.size >= 3:
                poses[k] = rigid_fit(self.reference_m[valid], measured_m[valid])
        for j, (parent, child) in enumerate(self._joints):
            if parent in poses and child in poses:
                (rp, tp), (rc, tc) = poses[parent], poses[child]
                rows = np.hstack([rp, -rc])
                self._normal[j] += rows.T @ rows
                self._rhs[j] += rows.T @ (tc - tp)
                self.frames_used[j] += 1

    def centres(self) -> dict[str, np.ndarray]:
        """Joint centre per non-root segment name, build (camera) frame, m."""
        s = self.settings
        weight = (s.marker_noise_m / s.joint_prior_sd_m) ** 2
        out = {}
        for j, (_, child) in enumerate(self._joints):
            name = s.segments[child].name
            prior = np.tile(self.priors[name], 2)
            solution = np.linalg.solve(
                self._normal[j] + weight * np.eye(6), self._rhs[j] + weight * prior
            )
            out[name] = 0.5 * (solution[:3] + solution[3:])
        return out


class ReferenceAssembly:
    """The model's build configuration from what a session shows: each segment's markers
    from a frame where all of them were measured, not one frame with every marker (a real
    session may have none: the deltoid marker seen 15 % of the time). The root keeps its
    markers where they were; a segment turning about all three axes at an ancestor's
    marker (`joint_at`) is placed by its markers' offsets from that marker in their frame
    (the model starts with its joint there anyway), any other segment by the rigid motion
    of its parent's markers between its frame and the parent's placed ones (which needs
    three of them in that frame). The segments' relative orientations are those of their
    frames; the joints turn them to every later pose."""

    def __init__(self, settings: TrackingModelSettings) -> None:
        self.settings = settings
        self._members = settings.segment_indices()
        names = settings.marker_names
        index = {s.name: k for k, s in enumerate(settings.segments)}
        self._parent = [index.get(s.parent) for s in settings.segments]
        self._joint = [
            names.index(s.joint_at)
            if s.joint_at is not None and s.parent is not None and len(s.rotations) == 3
            else None
            for s in settings.segments
        ]
        self._parts: list[np.ndarray | None] = [None] * len(settings.segments)

    @property
    def missing(self) -> list[str]:
        """The segments no frame has shown whole yet."""
        return [
            s.name for s, p in zip(self.settings.segments, self._parts, strict=True) if p is None
        ]

    def add(self, measured_m: np.ndarray) -> np.ndarray | None:
        """One frame's markers (n, 3) m, `marker_names` order, NaN = not measured. Returns
        the assembled configuration (n, 3) once every segment has been seen, else None."""
        valid = np.isfinite(measured_m).all(axis=1)
        for k, members in enumerate(self._members):
            if self._parts[k] is not None or not valid[members].all():
                continue
            parent, joint = self._parent[k], self._joint[k]
            if parent is None or (joint is not None and valid[joint]):
                self._parts[k] = measured_m.copy()  # the frame: placed when assembling
            elif joint is None and valid[self._members[parent]].sum() >= 3:
                self._parts[k] = measured_m.copy()
        if any(p is None for p in self._parts):
            return None
        return self._assemble()

    def _assemble(self) -> np.ndarray:
        out = np.full((len(self.settings.marker_names), 3), np.nan)
        for k, members in enumerate(self._members):  # parents before children
            frame, parent, joint = self._parts[k], self._parent[k], self._joint[k]
            if parent is None:
                out[members] = frame[members]
            elif joint is not None:
                out[members] = frame[members] - frame[joint] + out[joint]
            else:
                shared = self._members[parent][
                    np.isfinite(frame[self._members[parent]]).all(axis=1)
                ]
                rotation, translation = rigid_fit(frame[shared], out[shared])
                out[members] = frame[members] @ rotation.T + translation
        return out


class TrackingModel:
    """The EKF on one built model; markers in `settings.marker_names` order.

    joint_centres_m: joint centres to build with (segment name -> camera-frame
    point at the build frame, m); None: at the markers, then calibrated over the
    first `settings.calibration_frames` updates (`calibrated` tells when done).
    """

    def __init__(
        self,
        settings: TrackingModelSettings,
        positions_m: np.ndarray,
        joint_centres_m: dict[str, np.ndarray] | None = None,
    ) -> None:
        """positions_m: (n, 3) camera-frame positions of `settings.marker_names`, all finite."""
        import biorbd

        positions_m = np.asarray(positions_m, dtype=np.float64)
        names = settings.marker_names
        if positions_m.shape != (len(names), 3) or not np.isfinite(positions_m).all():
            raise TrackingModelError(
                f"the model needs finite positions of all {len(names)} markers {names}"
            )
        self.settings = settings
        self.names = names
        self.reference_m = positions_m
        self.biorbd = self._load(joint_centres_m)
        self.nq = self.biorbd.nbQ()
        zeros = np.zeros(self.nq)
        self._q = biorbd.GeneralizedCoordinates(zeros)
        self._qdot = biorbd.GeneralizedVelocity(zeros)
        self._qddot = biorbd.GeneralizedAcceleration(zeros)
        self._kalman = biorbd.KalmanReconsMarkers(
            self.biorbd,
            biorbd.KalmanParam(settings.rate_hz, settings.noise_factor, settings.error_factor),
        )
        self._kalman.setInitState(zeros, zeros, zeros)
        self.estimate_q = zeros.copy()
        self._damping = settings.refine_damping * np.eye(self.nq)
        self._held: dict[int, np.ndarray] = {}  # hidden segment -> its held joint angles
        self._calibration = (
            JointCalibration(settings, positions_m)
            if joint_centres_m is None and settings.calibration_frames > 0
            else None
        )
        self.calibrated = joint_centres_m is not None
        self._members = settings.segment_indices()
        sizes = [len(g.translations) + len(g.rotations) for g in settings.segments]
        bounds = np.cumsum([0, *sizes])
        self._dofs = [slice(a, b) for a, b in itertools.pairwise(bounds)]

    def _load(self, joint_centres_m: dict[str, np.ndarray] | None):  # noqa: ANN202 (biorbd.Model)
        import biorbd

        positions = dict(zip(self.names, self.reference_m, strict=True))
        self.joint_centres_m = joint_priors(self.settings, positions) | (joint_centres_m or {})
        text = build_biomod(self.settings, positions, self.joint_centres_m)
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "tracking_model.bioMod"
            path.write_text(text, encoding="utf-8")
            model = biorbd.Model(str(path))
        order = tuple(m.to_string() for m in model.markerNames())
        if order != self.names:
            raise TrackingModelError(f"biorbd reordered the markers: {order}")
        # forward kinematics from the segments' frames: markers in their segment's frame
        segments = [model.segment(k).name().to_string() for k in range(model.nbSegment())]
        nodes = [model.marker(i) for i in range(model.nbMarkers())]
        self._marker_segment = np.array([segments.index(n.parent().to_string()) for n in nodes])
        self._marker_local = np.array([n.to_array() for n in nodes])
        return model

    def _predicted_q(self) -> np.ndarray:
        """The EKF's constant-acceleration prediction of q for the next frame."""
        dt = 1.0 / self.settings.rate_hz
        q, qdot, qddot = self._q.to_array(), self._qdot.to_array(), self._qddot.to_array()
        return q + qdot * dt + 0.5 * qddot * dt * dt

    def predicted_markers(self) -> np.ndarray:
        """Markers (n, 3) at the EKF's prediction for the next frame."""
        return self.markers(self._predicted_q())

    def markers(self, q: np.ndarray | None = None) -> np.ndarray:
        """Forward kinematics (n, 3) m, camera frame, at q (default: the current state):
        every segment's frame from biorbd, then its markers (one call instead of one per
        marker)."""
        q = self._q if q is None else q
        frames = np.array([f.to_array() for f in self.biorbd.allGlobalJCS(q)])
        frames = frames[self._marker_segment]
        return np.einsum("nij,nj->ni", frames[:, :3, :3], self._marker_local) + frames[:, :3, 3]

    def fit(self, measured_m: np.ndarray, iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares q (nq,) to the measured markers (n, 3), NaN ignored, by
        Gauss-Newton from the EKF state, damped by `refine_damping` so that DoFs the
        markers hardly see stay where they are; returns q and its markers (n, 3)."""
        valid = ~np.isnan(measured_m).any(axis=1)
        target = measured_m[valid].reshape(-1)
        q = self._q.to_array().copy()
        damping = self._damping
        markers = self.markers(q)
        for _ in range(iterations):
            residual = markers[valid].reshape(-1) - target
            rows = np.array([j.to_array() for j in self.biorbd.markersJacobian(q)])
            jacobian = rows[valid].reshape(-1, self.nq)
            step = np.linalg.solve(jacobian.T @ jacobian + damping, -jacobian.T @ residual)
            q = q + step
            markers = self.markers(q)
            if np.abs(step).max() < 1e-9:
                break
        return q, markers

    def restart(self, measured_m: np.ndarray) -> None:
        """Restart the EKF at rest from a least-squares fit to the measured markers; the
        filter object stays (a new one would spend its first update iterating to converge)."""
        import biorbd

        q0, _ = self.fit(np.asarray(measured_m, dtype=np.float64))
        zeros = np.zeros(self.nq)
        self._kalman.setInitState(q0, zeros, zeros)
        self._q = biorbd.GeneralizedCoordinates(q0)
        self._qdot = biorbd.GeneralizedVelocity(zeros)
        self._qddot = biorbd.GeneralizedAcceleration(zeros)
        self.estimate_q = q0.copy()
        self._held.clear()

    def step(self, measured_m: np.ndarray, refine: bool = True) -> tuple[np.ndarray, bool]:
        """EKF update from measured markers (n, 3) (NaN: not measured).

        Returns the model markers (n, 3) and whether the update used
        measurements (False: fewer than min_markers, the state only predicted).
        A segment with fewer than two measured markers is held in joint space:
        its estimate keeps the joint angles it had when it was last seen, and the
        EKF takes its other markers as measured where the predicted pose with the
        segment's current angles puts them (no further motion; a fixed target
        makes this EKF oscillate), so that its constant-acceleration prediction
        does not carry a hidden segment away.
        During calibration the measured markers also feed the joint centres;
        the model is rebuilt on them after `calibration_frames` updates. The
        returned markers are those of `estimate_q` (m, rad): the EKF state refined by
        `refine_iterations` damped Gauss-Newton steps on this frame's measured
        markers, held segments at their held angles (the EKF's constant-acceleration
        model lags fast motion: on an 8 s session, hidden markers 25.2 mm RMS off with
        the EKF alone, 15.9 mm refined); refine=False skips the refinement (a caller
        that needs no estimate this frame).
        """
        measured_m = np.asarray(measured_m, dtype=np.float64)
        valid = ~np.isnan(measured_m).any(axis=1)
        updated = int(valid.sum()) >= self.settings.min_markers
        values = measured_m if updated else np.full_like(measured_m, np.nan)
        hidden = [
            k
            for k, members in enumerate(self._members)
            if valid[members].sum() < DETERMINED_MARKERS
        ]
        for k in [k for k in self._held if k not in hidden]:
            del self._held[k]  # seen again
        if updated and hidden:
            held = self._predicted_q()
            for k in hidden:  # the EKF: no motion of the segment's joints from now on
                self._held.setdefault(k, self.estimate_q[self._dofs[k]].copy())
                held[self._dofs[k]] = self._q.to_array()[self._dofs[k]]
            placed = self.markers(held)
            values = measured_m.copy()
            for k in hidden:
                members = self._members[k][~valid[self._members[k]]]
                values[members] = placed[members]
        self._kalman.reconstructFrame(
            self.biorbd, values.reshape(-1), self._q, self._qdot, self._qddot
        )
        if updated and self._calibration is not None:
            self._calibration.add(measured_m)
            if self._calibration.frames >= self.settings.calibration_frames:
                self.recentre(self._calibration.centres())
        if updated and refine and self.settings.refine_iterations:
            estimate, markers = self.fit(measured_m, self.settings.refine_iterations)
        else:
            estimate, markers = self._q.to_array().copy(), None
        for k, angles in self._held.items():
            estimate[self._dofs[k]] = angles
        self.estimate_q = estimate
        if markers is None or self._held:
            markers = self.markers(estimate)
        return markers, updated

    def recentre(self, joint_centres_m: dict[str, np.ndarray]) -> None:
        """Rebuild with these joint centres (build frame, m); the EKF goes on with its
        state and covariance (it takes the model at every update): the rotations mean
        the same in both models (segment axes parallel to the camera's at q = 0) and the
        root's origin does not move."""
        self.biorbd = self._load(joint_centres_m)
        self._calibration = None
        self.calibrated = True
