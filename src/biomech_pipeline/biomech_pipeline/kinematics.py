"""Inverse kinematics per frame with biorbd's extended Kalman filter.

Markers come in as `(n_markers, 3)` metres in the model's lab frame, in the
model's technical-marker order; NaN marks a missing marker. The first frame
with enough markers is fitted by least squares (scipy, analytic Jacobian)
and seeds the EKF, which then runs one step per camera frame. A jump in frame
numbers (dropped camera frames) advances the EKF by prediction steps, so
velocities and accelerations stay in physical units.

Robustness: before each update, a marker farther than `outlier_m` from where
the EKF's prediction puts it is left out of that update (a mislabelled
marker must not drag the model away); when the markers are `restart_m` (RMS,
outliers included) away from that prediction for `restart_frames` frames in
a row, the filter restarts from a least-squares fit. Both are
counted (`outliers`, `restarts`).

A DoF that no measured marker observes (none on its segment or the segments
it carries, e.g. pronation while the radial styloid is hidden) is held at
its last observed value with zero velocity and acceleration once that lasts
`hold_after_frames` frames: the EKF alone would extrapolate the last velocity
through the whole occlusion (counted: `held_frames`, DoF-frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from biomech_pipeline.model import BiomechModel


class KinematicsError(ValueError):
    """Unusable settings or marker input (shape, units)."""


@dataclass(frozen=True)
class IkSettings:
    """EKF settings: rate_hz of the camera; noise_factor (biorbd's measurement noise
    factor); error_factor = initial state variance; min_markers to initialize;
    outlier_m: largest distance (m) of a marker from its predicted position, for at
    most outlier_frames frames in a row;
    restart_m / restart_frames: prediction error RMS (m) and run length that restart the EKF;
    hold_after_frames: frames without an observing marker before a DoF is held.

    noise_factor 1e-8 gave the lowest angle error on 60 RPM motion with 2 mm
    marker noise (mean RMSE 1.2 deg vs 1.4 at 1e-10, 2.0 at 1e-7, 4.7 at 1e-6):
    larger values make the filter lag behind fast arm motion.
    """

    rate_hz: float = 60.0
    noise_factor: float = 1e-8
    error_factor: float = 1e-5
    min_markers: int = 6
    outlier_m: float = 0.05
    outlier_frames: int = 3
    restart_m: float = 0.02
    restart_frames: int = 5
    hold_after_frames: int = 3

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or self.noise_factor <= 0 or self.error_factor <= 0:
            raise KinematicsError(f"{self}: rate and factors must be positive")


@dataclass(frozen=True)
class JointState:
    """Generalized coordinates of one frame: q (rad or m), qdot, qddot (per s, per s^2)."""

    frame_number: int
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    markers_used: int


class MarkerIK:
    """Streaming EKF inverse kinematics on one model."""

    def __init__(self, model: BiomechModel, settings: IkSettings | None = None) -> None:
        import biorbd

        self.model = model
        self.settings = settings or IkSettings()
        self._biorbd = biorbd
        self._kalman = None
        self._q = biorbd.GeneralizedCoordinates(model.biorbd)
        self._qdot = biorbd.GeneralizedVelocity(model.biorbd)
        self._qddot = biorbd.GeneralizedAcceleration(model.biorbd)
        self._last_frame: int | None = None
        self._diverging = 0
        self._innovation_rms: float | None = None
        self._refused = np.zeros(len(model.names.technical_markers), dtype=int)
        self._observers = _dof_observers(model)
        self._unobserved = np.zeros(model.nq, dtype=int)
        self._held = np.zeros(model.nq)
        self.outliers = 0
        self.restarts = 0
        self.held_frames = 0
        self.refits = 0

    @property
    def initialized(self) -> bool:
        """True once a frame had enough markers to start the EKF."""
        return self._kalman is not None

    def reset(self) -> None:
        """Start again from a least-squares fit on the next frame."""
        self._kalman = None
        self._last_frame = None

    def fit_least_squares(self, markers_m: np.ndarray, q0: np.ndarray | None = None) -> np.ndarray:
        """q minimizing the distance between model and measured markers (NaN ignored)."""
        valid = ~np.isnan(markers_m).any(axis=1)
        target = markers_m[valid].reshape(-1)
        model = self.model

        def residual(q: np.ndarray) -> np.ndarray:
            return model.technical_markers(q)[valid].reshape(-1) - target

        def jacobian(q: np.ndarray) -> np.ndarray:
            return model.technical_markers_jacobian(q)[valid].reshape(-1, model.nq)

        start = np.zeros(model.nq) if q0 is None else q0
        fitted = least_squares(residual, start, jac=jacobian, method="lm").x
        # the same pose, with every rotation in (-pi, pi]
        rotation = np.array(["_Rot" in name for name in model.names.dofs])
        wrapped = np.pi - np.mod(np.pi - fitted, 2 * np.pi)
        return np.where(rotation, wrapped, fitted)

    def step(self, markers_m: np.ndarray, frame_number: int) -> JointState | None:
        """One camera frame; None until a frame has `min_markers` markers."""
        markers_m = self.model.check_markers(markers_m)
        valid = int((~np.isnan(markers_m).any(axis=1)).sum())
        if self._kalman is None:
            if valid < self.settings.min_markers:
                return None
            self._start(markers_m)
        elif self._last_frame is not None and frame_number > self._last_frame + 1:
            missing = np.full_like(markers_m, np.nan).reshape(-1)
            for _ in range(min(frame_number - self._last_frame - 1, 60)):
                self._kalman.reconstructFrame(
                    self.model.biorbd, missing, self._q, self._qdot, self._qddot
                )
        measured = markers_m
        self._innovation_rms = None
        if self._kalman is not None and self._last_frame is not None:
            self._refit_returning(markers_m)
            markers_m = self._without_outliers(markers_m)
        self._kalman.reconstructFrame(
            self.model.biorbd, markers_m.reshape(-1), self._q, self._qdot, self._qddot
        )
        self._last_frame = frame_number
        self._check_divergence(measured)
        q = self._q.to_array().copy()
        qdot = self._qdot.to_array().copy()
        qddot = self._qddot.to_array().copy()
        seen = ~np.isnan(markers_m[:, 0])
        hold = None
        if seen.all():  # the usual frame: every DoF observed
            self._unobserved.fill(0)
        else:
            observed = self._observers @ seen  # markers seen per DoF
            self._unobserved = np.where(observed, 0, self._unobserved + 1)
            hold = self._unobserved >= self.settings.hold_after_frames
        if hold is None or not hold.any():
            self._held = q.copy()
        else:
            self._held[~hold] = q[~hold]
            q[hold], qdot[hold], qddot[hold] = self._held[hold], 0.0, 0.0
            self.held_frames += int(hold.sum())
        return JointState(frame_number=frame_number, q=q, qdot=qdot, qddot=qddot,
                          markers_used=valid)  # fmt: skip

    def _refit_returning(self, markers_m: np.ndarray) -> None:
        """Markers back on held DoFs: the pose restarts from a least-squares fit.

        While DoFs were held, the filter's own state for them went where its
        constant-acceleration prediction carried it, and the DoFs that carry them
        (humeral rotation while the forearm was hidden) drifted, weakly observed: an
        update from there refuses the returning markers as outliers and can flip a
        joint into another solution (measured on the demo session: elbow and humeral
        rotation 150-250 deg off for a second after a 10-frame forearm occlusion). So
        the pose is fitted to this frame's markers (`fit_least_squares`), the held DoFs
        starting from their held values, and the filter goes on from it, those DoFs
        with zero velocity and acceleration (counted: `refits`).
        """
        held = self._unobserved >= self.settings.hold_after_frames
        if not held.any():
            return
        seen = ~np.isnan(markers_m[:, 0])
        if not (held & (self._observers @ seen > 0)).any():
            return
        start = self._q.to_array().copy()
        start[held] = self._held[held]
        q = self.fit_least_squares(markers_m, start)
        qdot, qddot = self._qdot.to_array().copy(), self._qddot.to_array().copy()
        qdot[held], qddot[held] = 0.0, 0.0
        self._kalman.setInitState(q, qdot, qddot)
        biorbd = self._biorbd
        self._q = biorbd.GeneralizedCoordinates(q)
        self._qdot = biorbd.GeneralizedVelocity(qdot)
        self._qddot = biorbd.GeneralizedAcceleration(qddot)
        self._held = q.copy()
        self._unobserved[:] = 0
        self.refits += 1

    def _without_outliers(self, markers_m: np.ndarray) -> np.ndarray:
        """The markers with those far from the EKF's predicted positions set to NaN."""
        dt = 1.0 / self.settings.rate_hz
        step = self._qdot.to_array() + (0.5 * dt) * self._qddot.to_array()
        predicted = self.model.technical_markers(self._q.to_array() + dt * step)
        difference = markers_m - predicted
        squared = np.einsum("ij,ij->i", difference, difference)
        seen = squared[~np.isnan(squared)]
        enough = seen.size >= self.settings.min_markers
        self._innovation_rms = float(np.sqrt(seen.mean())) if enough else None
        distance = np.sqrt(squared)
        far = distance > self.settings.outlier_m  # NaN distances compare False
        # a marker refused a few frames in a row is right and the model wrong (e.g. a
        # segment that drifted while its markers were hidden): take it again
        self._refused = np.where(far, self._refused + 1, 0)
        far &= self._refused <= self.settings.outlier_frames
        if far.any():
            markers_m = markers_m.copy()
            markers_m[far] = np.nan
            self.outliers += int(far.sum())
        return markers_m

    def _check_divergence(self, markers_m: np.ndarray) -> None:
        """Restart from a least-squares fit after `restart_frames` frames in a row whose
        markers (all of them, outliers included) were far from the EKF's prediction."""
        if self._innovation_rms is None:
            return
        self._diverging = (
            self._diverging + 1 if self._innovation_rms > self.settings.restart_m else 0
        )
        if self._diverging >= self.settings.restart_frames:
            self._start(markers_m, self._q.to_array().copy())
            self._kalman.reconstructFrame(
                self.model.biorbd, markers_m.reshape(-1), self._q, self._qdot, self._qddot
            )
            self._diverging = 0
            self.restarts += 1

    def _start(self, markers_m: np.ndarray, q_guess: np.ndarray | None = None) -> None:
        self._unobserved[:] = 0
        biorbd = self._biorbd
        s = self.settings
        q0 = self.fit_least_squares(markers_m, q_guess)
        self._kalman = biorbd.KalmanReconsMarkers(
            self.model.biorbd, biorbd.KalmanParam(s.rate_hz, s.noise_factor, s.error_factor)
        )
        zeros = np.zeros(self.model.nq)
        self._kalman.setInitState(q0, zeros, zeros)


def _dof_observers(model: BiomechModel) -> np.ndarray:
    """(nq, n_technical) 0/1: the technical markers on each DoF's segment or on the
    segments it carries."""
    b = model.biorbd
    segments = [b.segment(i) for i in range(b.nbSegment())]
    parent = {s.name().to_string(): s.parent().to_string() for s in segments}

    def carried_by(segment: str, ancestor: str) -> bool:
        while segment in parent:
            if segment == ancestor:
                return True
            segment = parent[segment]
        return False

    technical = [b.marker(i) for i in range(b.nbMarkers()) if b.marker(i).isTechnical()]
    rows = []
    for s in segments:
        name = s.name().to_string()
        row = [int(carried_by(m.parent().to_string(), name)) for m in technical]
        rows += [row] * s.nbDof()
    return np.array(rows, dtype=np.int64).reshape(-1, len(technical))
