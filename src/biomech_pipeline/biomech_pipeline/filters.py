"""Causal, streaming marker smoothers (one sample in, one sample out).

Input and output of `step` are marker positions `(n_markers, 3)` in metres;
NaN marks a missing marker. Both filters keep per-marker state, so a missing
marker does not disturb the others.

- `MovingAverage`: mean of the last `window` samples (the paper's 14-sample
  filter); its delay is (window - 1) / 2 samples on a ramp (6.5 at 14).
- `ConstantAccelerationKalman`: per-coordinate Kalman filter on
  (position, velocity, acceleration); tracks ramps without lag once settled
  and recovers from steps within a few samples. A missing sample is a
  prediction step; its output is NaN (no invented markers) until measured
  again, and after `max_gap` missing samples the marker's state is reset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class FilterError(ValueError):
    """Bad filter settings or a sample of the wrong shape."""


def _check_sample(sample: np.ndarray, n_markers: int) -> np.ndarray:
    sample = np.asarray(sample, dtype=np.float64)
    if sample.shape != (n_markers, 3):
        raise FilterError(f"sample has shape {sample.shape}; expected ({n_markers}, 3)")
    return sample


class MovingAverage:
    """Mean of the last `window` valid samples of each marker."""

    def __init__(self, n_markers: int, window: int = 14) -> None:
        if window < 1:
            raise FilterError(f"window = {window}; expected at least 1 sample")
        self.window = window
        self.n_markers = n_markers
        self._buffer = np.full((window, n_markers, 3), np.nan)
        self._count = 0

    @property
    def delay_samples(self) -> float:
        """Group delay on a ramp, in samples."""
        return (self.window - 1) / 2

    def reset(self) -> None:
        """Forget every stored sample."""
        self._buffer[:] = np.nan
        self._count = 0

    def step(self, sample: np.ndarray) -> np.ndarray:
        """Add one sample (n_markers, 3) and return the smoothed one (NaN if none valid)."""
        sample = _check_sample(sample, self.n_markers)
        self._buffer[self._count % self.window] = sample
        self._count += 1
        valid = ~np.isnan(self._buffer[..., 0])
        counts = valid.sum(axis=0)
        total = np.where(valid[..., None], self._buffer, 0.0).sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(counts[:, None] > 0, total / counts[:, None], np.nan)


@dataclass(frozen=True)
class KalmanSettings:
    """Constant-acceleration Kalman settings.

    rate_hz: sample rate; measurement_noise_m: position noise SD (m);
    jerk_noise: process noise density of the jerk (m/s^3 per sqrt(Hz));
    max_gap: missing samples after which a marker restarts from its next measurement.
    """

    rate_hz: float = 60.0
    measurement_noise_m: float = 0.002
    jerk_noise: float = 60.0
    max_gap: int = 30

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or self.measurement_noise_m <= 0 or self.jerk_noise <= 0:
            raise FilterError(f"{self}: rate, noise and jerk noise must be positive")
        if self.max_gap < 1:
            raise FilterError(f"max_gap = {self.max_gap}; expected at least 1")


class ConstantAccelerationKalman:
    """Independent (p, v, a) Kalman filters for every marker coordinate, vectorized."""

    def __init__(self, n_markers: int, settings: KalmanSettings | None = None) -> None:
        self.settings = settings or KalmanSettings()
        self.n_markers = n_markers
        dt = 1.0 / self.settings.rate_hz
        self._f = np.array([[1.0, dt, dt * dt / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        q = self.settings.jerk_noise**2
        # discrete white-jerk process noise
        self._q = q * np.array(
            [
                [dt**5 / 20, dt**4 / 8, dt**3 / 6],
                [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                [dt**3 / 6, dt**2 / 2, dt],
            ]
        )
        self._r = self.settings.measurement_noise_m**2
        self._x = np.zeros((n_markers * 3, 3))
        self._p = np.zeros((n_markers * 3, 3, 3))
        self._started = np.zeros(n_markers * 3, dtype=bool)
        self._missing = np.zeros(n_markers * 3, dtype=int)

    def reset(self) -> None:
        """Forget every marker's state."""
        self._started[:] = False
        self._missing[:] = 0

    def step(self, sample: np.ndarray) -> np.ndarray:
        """Add one sample (n_markers, 3) and return the filtered positions."""
        z = _check_sample(sample, self.n_markers).reshape(-1)
        measured = ~np.isnan(z)
        # predict every started coordinate
        self._x = self._x @ self._f.T
        self._p = self._f @ self._p @ self._f.T + self._q
        # (re)start coordinates measured for the first time or after a long gap
        fresh = measured & ~self._started
        self._x[fresh] = 0.0
        self._x[fresh, 0] = z[fresh]
        self._p[fresh] = np.diag([self._r, 1.0, 100.0])
        self._started |= fresh
        # update
        update = measured & ~fresh
        if update.any():
            p = self._p[update]
            innovation = z[update] - self._x[update, 0]
            s = p[:, 0, 0] + self._r
            gain = p[:, :, 0] / s[:, None]
            self._x[update] += gain * innovation[:, None]
            self._p[update] = p - gain[:, :, None] * p[:, 0, None, :]
        self._missing = np.where(measured, 0, self._missing + 1)
        self._started &= self._missing <= self.settings.max_gap
        out = np.where(measured, self._x[:, 0], np.nan)
        return out.reshape(self.n_markers, 3)
