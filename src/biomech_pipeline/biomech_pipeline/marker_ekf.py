"""An extended Kalman filter of a model's pose from its technical markers, held within
the model's joint ranges.

State x = (q, qdot, qddot) (rad or m, per s, per s^2), predicted over one camera frame
by constant acceleration; observation: the technical markers' lab positions (m), the
missing ones (NaN) left out. The noise model is biorbd's `KalmanReconsMarkers` (the
filter this project used before, and the paper's): process noise of a white jerk over
one frame period T (per DoF, the covariance of (q, qdot, qddot) is
[[T^5/20, T^4/8, T^3/6], [T^4/8, T^3/3, T^2/2], [T^3/6, T^2/2, T]]), measurement noise
`noise_factor` I (m^2), initial covariance `error_factor` I. Unlike biorbd's filter it
takes no 100-update warm-up on its first frame (the IK starts it at a least-squares fit)
and it knows the joint ranges.

Joint ranges: after an update that carried DoFs past their bounds, `constrain` projects
the state onto the box with the filter's own covariance (the estimate projection of
Simon & Chia 2002, "Kalman filtering with state equality constraints", IEEE TAES 38(1),
applied to the active bounds): x <- x - P D^T (D P D^T)^-1 (D x - d), D selecting the
DoFs past a bound, d their bounds. The correlated DoFs move with it (a clavicle held at
its bound lets the scapula and the humerus take up what the markers ask), where a plain
clip would leave the other DoFs where the out-of-range pose had put them (measured on
the real trial with a mapping the model cannot fit within its ranges: 192 mm RMS
marker residual clipped, 55 mm projected, 55 mm for the best per-frame fit within the
ranges).
"""

from __future__ import annotations

import numpy as np

from biomech_pipeline.model import BiomechModel


class MarkerEkf:
    """The filter of one model, started at pose q0 (at rest)."""

    def __init__(
        self,
        model: BiomechModel,
        rate_hz: float,
        noise_factor: float,
        error_factor: float,
        q0: np.ndarray,
    ) -> None:
        n = model.nq
        self.model = model
        self.noise_factor = float(noise_factor)
        period = 1.0 / float(rate_hz)
        eye = np.eye(n)
        self._transition = np.eye(3 * n)
        self._transition[:n, n : 2 * n] = period * eye
        self._transition[:n, 2 * n :] = 0.5 * period**2 * eye
        self._transition[n : 2 * n, 2 * n :] = period * eye
        jerk = np.array(
            [
                [period**5 / 20, period**4 / 8, period**3 / 6],
                [period**4 / 8, period**3 / 3, period**2 / 2],
                [period**3 / 6, period**2 / 2, period],
            ]
        )
        self._process_noise = np.kron(jerk, eye)
        self._covariance = float(error_factor) * np.eye(3 * n)
        self._x = np.zeros(3 * n)
        self._x[:n] = q0

    @property
    def q(self) -> np.ndarray:
        """Generalized coordinates (copy)."""
        return self._x[: self.model.nq].copy()

    @property
    def qdot(self) -> np.ndarray:
        """Generalized velocities (copy)."""
        n = self.model.nq
        return self._x[n : 2 * n].copy()

    @property
    def qddot(self) -> np.ndarray:
        """Generalized accelerations (copy)."""
        return self._x[2 * self.model.nq :].copy()

    def set_state(self, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray) -> None:
        """Go on from this state (the covariance kept)."""
        self._x = np.concatenate([q, qdot, qddot]).astype(float)

    def predict(self, frames: int = 1) -> None:
        """Advance the state and its covariance by `frames` frame periods, no markers."""
        for _ in range(frames):
            self._x = self._transition @ self._x
            self._covariance = (
                self._transition @ self._covariance @ self._transition.T + self._process_noise
            )

    def update(self, markers_m: np.ndarray, unobserved: np.ndarray | None = None) -> None:
        """One frame: prediction, then correction by the measured markers (n_technical, 3;
        NaN rows not measured; none measured: prediction only). DoFs in `unobserved`
        (mask, nq) are left to the prediction: their rows of the gain (q, qdot, qddot) are
        zero, the Schmidt-Kalman "consider" update (Schmidt 1966; the other rows are the
        full filter's, the Joseph form keeps the covariance exact for any gain), so markers
        that cannot tell such a DoF from the others do not pull it where the model's misfit
        of them is least."""
        self.predict()
        seen = ~np.isnan(markers_m).any(axis=1)
        if not seen.any():
            return
        n = self.model.nq
        q = self._x[:n]
        innovation = (markers_m[seen] - self.model.technical_markers(q)[seen]).reshape(-1)
        jacobian = self.model.technical_markers_jacobian(q)[seen].reshape(-1, n)
        covariance = self._covariance
        # K = P H^T (H P H^T + r I)^-1 with H = [J 0 0]; P H^T = P[:, :n] J^T, and
        # J^T (J P_qq J^T + r I)^-1 = (J^T J P_qq + r I)^-1 J^T: an n x n solve
        p_q = covariance[:, :n]
        normal = jacobian.T @ jacobian @ p_q[:n] + self.noise_factor * np.eye(n)
        gain = p_q @ np.linalg.solve(normal, jacobian.T)
        if unobserved is not None and unobserved.any():
            gain[np.tile(unobserved, 3)] = 0.0
        self._x = self._x + gain @ innovation
        # Joseph form: (I - K H) P (I - K H)^T + r K K^T
        keep = np.eye(3 * n)
        keep[:, :n] -= gain @ jacobian
        updated = keep @ covariance @ keep.T + self.noise_factor * (gain @ gain.T)
        self._covariance = 0.5 * (updated + updated.T)

    def constrain(self, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
        """Project the state onto the box lower <= q <= upper with the covariance (see the
        module docstring), the bound DoFs' velocity and acceleration away from the box
        removed; the covariance kept. Returns the mask of DoFs put on a bound."""
        n = self.model.nq
        active = np.zeros(n, dtype=bool)
        for _ in range(n):  # a projection can carry another DoF past its bound
            q = self._x[:n]
            outside = (q < lower) | (q > upper)
            if not outside.any():
                break
            active |= outside
            index = np.flatnonzero(active)
            target = np.clip(q[index], lower[index], upper[index])
            pd = self._covariance[:, index]  # P D^T
            self._x = self._x - pd @ np.linalg.solve(pd[index], q[index] - target)
            self._x[index] = target  # exact, against round-off
        if active.any():
            q = self._x[:n]
            below, above = active & (q <= lower), active & (q >= upper)
            for block in (slice(n, 2 * n), slice(2 * n, 3 * n)):
                rate = self._x[block]
                rate[(below & (rate < 0)) | (above & (rate > 0))] = 0.0
        return active
