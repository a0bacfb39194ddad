"""Articulated tracking model for the 3D correction (paper §2.2.4), in the camera frame.

Built once from one frame's 3D marker positions (camera optical frame, m):
every segment's frame is parallel to the camera axes with its origin at the
segment's joint, and q = 0 reproduces that frame exactly. The root segment
is free (3 translations + 3 rotations); the others turn about a joint
placed at a marker of an ancestor segment (e.g. the forearm about the
lateral epicondyle). Per frame, biorbd's marker EKF (KalmanReconsMarkers)
turns the measured markers (NaN = not measured) into q, and forward
kinematics gives every marker's 3D position — the occluded ones included.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np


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


@dataclass(frozen=True)
class TrackingModelSettings:
    """Segments and EKF settings: rate (Hz), biorbd noise and error factors,
    min_markers: fewest measured markers for a model update."""

    segments: tuple[SegmentSpec, ...] = DEFAULT_SEGMENTS
    rate_hz: float = 60.0
    noise_factor: float = 1e-8
    error_factor: float = 1e-5
    min_markers: int = 4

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

    @property
    def marker_names(self) -> tuple[str, ...]:
        """Markers of the model, segment by segment."""
        return tuple(m for s in self.segments for m in s.markers)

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
            extra = {k: content[k] for k in ("rate_hz", "noise_factor", "error_factor",
                                             "min_markers") if k in content}  # fmt: skip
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
            "rate_hz": self.rate_hz,
            "noise_factor": self.noise_factor,
            "error_factor": self.error_factor,
            "min_markers": self.min_markers,
        }


def _fmt(v: np.ndarray) -> str:
    return " ".join(f"{x:.9g}" for x in v)


def build_biomod(settings: TrackingModelSettings, positions_m: dict[str, np.ndarray]) -> str:
    """bioMod text of the model whose q = 0 puts every marker at `positions_m` (camera frame)."""
    segment_of = {m: s.name for s in settings.segments for m in s.markers}
    by_name = {s.name: s for s in settings.segments}
    origin: dict[str, np.ndarray] = {}
    lines = ["version 4", "", "// marker_tracker tracking model, camera optical frame", ""]
    for segment in settings.segments:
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
        origin[segment.name] = np.asarray(positions_m[joint_marker], dtype=np.float64)
        offset = origin[segment.name] - (origin[segment.parent] if segment.parent else 0.0)
        lines += [f"segment {segment.name}"]
        if segment.parent:
            lines += [f"    parent {segment.parent}"]
        lines += [f"    RT 0 0 0 xyz {_fmt(offset)}"]
        if segment.translations:
            lines += [f"    translations {segment.translations}"]
        if segment.rotations:
            lines += [f"    rotations {segment.rotations}"]
        lines += ["    mass 1", "    com 0 0 0", "    inertia 0.01 0 0 0 0.01 0 0 0 0.01",
                  "endsegment", ""]  # fmt: skip
        for marker in segment.markers:
            local = np.asarray(positions_m[marker], dtype=np.float64) - origin[segment.name]
            lines += [f"marker {marker}", f"    parent {segment.name}",
                      f"    position {_fmt(local)}", "endmarker", ""]  # fmt: skip
    return "\n".join(lines)


class TrackingModel:
    """The EKF on one built model; markers in `settings.marker_names` order."""

    def __init__(self, settings: TrackingModelSettings, positions_m: np.ndarray) -> None:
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
        text = build_biomod(settings, dict(zip(names, positions_m, strict=True)))
        with tempfile.TemporaryDirectory() as folder:
            path = Path(folder) / "tracking_model.bioMod"
            path.write_text(text, encoding="utf-8")
            self.biorbd = biorbd.Model(str(path))
        order = [m.to_string() for m in self.biorbd.markerNames()]
        if tuple(order) != names:
            raise TrackingModelError(f"biorbd reordered the markers: {order}")
        self.nq = self.biorbd.nbQ()
        self._q = biorbd.GeneralizedCoordinates(self.biorbd)
        self._qdot = biorbd.GeneralizedVelocity(self.biorbd)
        self._qddot = biorbd.GeneralizedAcceleration(self.biorbd)
        self._kalman = biorbd.KalmanReconsMarkers(
            self.biorbd,
            biorbd.KalmanParam(settings.rate_hz, settings.noise_factor, settings.error_factor),
        )
        zeros = np.zeros(self.nq)
        self._kalman.setInitState(zeros, zeros, zeros)

    @property
    def q(self) -> np.ndarray:
        """Current generalized coordinates (m, rad)."""
        return self._q.to_array().copy()

    def predicted_markers(self) -> np.ndarray:
        """Markers (n, 3) at the EKF's constant-acceleration prediction for the next frame."""
        dt = 1.0 / self.settings.rate_hz
        q, qdot, qddot = self._q.to_array(), self._qdot.to_array(), self._qddot.to_array()
        return self.markers(q + qdot * dt + 0.5 * qddot * dt * dt)

    def markers(self, q: np.ndarray | None = None) -> np.ndarray:
        """Forward kinematics (n, 3) m, camera frame, at q (default: the current state)."""
        q = self._q if q is None else q
        return np.array([m.to_array() for m in self.biorbd.markers(q)])

    def fit(self, measured_m: np.ndarray) -> np.ndarray:
        """Least-squares q (nq,) to the measured markers (n, 3), NaN ignored, from the state."""
        from scipy.optimize import least_squares

        valid = ~np.isnan(measured_m).any(axis=1)
        target = measured_m[valid].reshape(-1)
        model = self.biorbd

        def residual(q: np.ndarray) -> np.ndarray:
            return self.markers(q)[valid].reshape(-1) - target

        def jacobian(q: np.ndarray) -> np.ndarray:
            rows = np.array([j.to_array() for j in model.markersJacobian(q)])
            return rows[valid].reshape(-1, self.nq)

        return least_squares(residual, self.q, jac=jacobian, method="lm").x

    def restart(self, measured_m: np.ndarray) -> None:
        """Restart the EKF at rest from a least-squares fit to the measured markers."""
        import biorbd

        measured_m = np.asarray(measured_m, dtype=np.float64)
        q0 = self.fit(measured_m)
        s = self.settings
        self._kalman = biorbd.KalmanReconsMarkers(
            self.biorbd, biorbd.KalmanParam(s.rate_hz, s.noise_factor, s.error_factor)
        )
        zeros = np.zeros(self.nq)
        self._kalman.setInitState(q0, zeros, zeros)
        self._kalman.reconstructFrame(
            self.biorbd, measured_m.reshape(-1), self._q, self._qdot, self._qddot
        )

    def step(self, measured_m: np.ndarray) -> tuple[np.ndarray, bool]:
        """EKF update from measured markers (n, 3) (NaN: not measured).

        Returns the model markers (n, 3) and whether the update used
        measurements (False: fewer than min_markers, the state only predicted).
        """
        measured_m = np.asarray(measured_m, dtype=np.float64)
        valid = ~np.isnan(measured_m).any(axis=1)
        updated = int(valid.sum()) >= self.settings.min_markers
        values = measured_m if updated else np.full_like(measured_m, np.nan)
        self._kalman.reconstructFrame(
            self.biorbd, values.reshape(-1), self._q, self._qdot, self._qddot
        )
        return self.markers(), updated
