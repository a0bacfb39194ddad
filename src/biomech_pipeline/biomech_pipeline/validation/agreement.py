"""Agreement statistics against an optoelectronic reference (paper §2.3, §2.6), ROS-free.

Shapes: marker trajectories are (n_frames, n_markers, 3) in metres; NaN is a
missing value everywhere and is left out of every statistic.

- `rigid_registration(source, target)`: the rotation R and translation t
  minimizing sum |R s + t - r|^2 over the finite marker pairs (Kabsch with
  a reflection guard); `apply(R, t, points)` and its inverse move points
  between the RGBD camera frame and the reference lab frame.
- `fill_frame_gaps(frame_numbers, values)`: a regular series at the camera
  rate from frame numbers with gaps (linear interpolation inside gaps, NaN
  kept at the ends and where a gap is longer than `max_gap` frames).
- `resample(times_s, values, new_times_s)`: linear resampling (e.g. 60 Hz RGBD
  to the 120 Hz reference), NaN outside the data.
- `time_offset(a, b, rate_hz, max_lag_s)`: the lag (s) that best aligns two
  signals by normalized cross-correlation (when no trigger is shared).
- `bland_altman(a, b)`: bias, SD and 95 % limits of agreement of a - b.
- `rmse(a, b)`: root mean square of a - b.
- `distribution(values, unit)`: median, p95, mean and count of the finite values (the one
  summary of timings, latencies and errors that `analyze` and `validate` write).
- `cycles(signal, rate_hz)`: cycle starts from the upward mean crossings of a
  periodic signal; `cycle_profiles` resamples each cycle to 0..100 %.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from rgbd_camera.rigid import rigid_fit


class ValidationError(ValueError):
    """Inputs that cannot be compared (too few common points, empty series)."""


def rigid_registration(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3), t (3,) with target ~ R source + t from paired points (..., 3); NaN skipped."""
    s = np.asarray(source, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(target, dtype=np.float64).reshape(-1, 3)
    valid = np.isfinite(s).all(axis=1) & np.isfinite(r).all(axis=1)
    if valid.sum() < 3:
        raise ValidationError(f"{int(valid.sum())} common points; at least 3 are needed")
    return rigid_fit(s[valid], r[valid])


def apply(rotation: np.ndarray, translation: np.ndarray, points: np.ndarray) -> np.ndarray:
    """R p + t for points (..., 3)."""
    return np.asarray(points) @ rotation.T + translation


def apply_inverse(rotation: np.ndarray, translation: np.ndarray, points: np.ndarray) -> np.ndarray:
    """R^T (p - t) for points (..., 3): back from the target frame to the source frame."""
    return (np.asarray(points) - translation) @ rotation


def fill_frame_gaps(
    frame_numbers: np.ndarray, values: np.ndarray, max_gap: int = 30
) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive frame numbers (m,) and values (m, ...) with gaps linearly interpolated.

    A gap (missing frame numbers, or NaN values) longer than `max_gap` frames stays NaN.
    """
    numbers = np.asarray(frame_numbers, dtype=np.int64)
    data = np.asarray(values, dtype=np.float64)
    if numbers.size == 0:
        raise ValidationError("no frames")
    order = np.argsort(numbers, kind="stable")
    numbers, data = numbers[order], data[order]
    full = np.arange(numbers[0], numbers[-1] + 1)
    flat = data.reshape(len(numbers), -1)
    out = np.full((full.size, flat.shape[1]), np.nan)
    for column in range(flat.shape[1]):
        known = np.isfinite(flat[:, column])
        if known.sum() < 1:
            continue
        x, y = numbers[known], flat[known, column]
        filled = np.interp(full, x, y, left=np.nan, right=np.nan)
        # frames farther than max_gap from a known neighbour on either side stay NaN
        right = np.searchsorted(x, full)
        left = np.clip(right - 1, 0, x.size - 1)
        right = np.clip(right, 0, x.size - 1)
        span = x[right] - x[left]
        exact = np.isin(full, x)
        filled[~exact & (span > max_gap + 1)] = np.nan
        out[:, column] = filled
    return full, out.reshape((full.size, *data.shape[1:]))


def resample(times_s: np.ndarray, values: np.ndarray, new_times_s: np.ndarray) -> np.ndarray:
    """Linear interpolation of values (n, ...) at new times; NaN outside or next to NaN."""
    t = np.asarray(times_s, dtype=np.float64)
    flat = np.asarray(values, dtype=np.float64).reshape(t.size, -1)
    new = np.asarray(new_times_s, dtype=np.float64)
    out = np.full((new.size, flat.shape[1]), np.nan)
    index = np.clip(np.searchsorted(t, new), 1, t.size - 1)
    inside = (new >= t[0]) & (new <= t[-1])
    t0, t1 = t[index - 1], t[index]
    w = np.where(t1 > t0, (new - t0) / np.where(t1 > t0, t1 - t0, 1.0), 0.0)
    for column in range(flat.shape[1]):
        y0, y1 = flat[index - 1, column], flat[index, column]
        out[:, column] = np.where(inside, y0 + w * (y1 - y0), np.nan)
    return out.reshape((new.size, *np.asarray(values).shape[1:]))


def time_offset(a: np.ndarray, b: np.ndarray, rate_hz: float, max_lag_s: float = 1.0) -> float:
    """Lag (s) to add to b's times so that it matches a (normalized cross-correlation)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    max_lag = round(max_lag_s * rate_hz)
    best, best_lag = -np.inf, 0
    for lag in range(-max_lag, max_lag + 1):
        x = a[max(lag, 0) : len(a) + min(lag, 0)]
        y = b[max(-lag, 0) : len(b) - max(lag, 0)]
        n = min(len(x), len(y))
        x, y = x[:n], y[:n]
        valid = np.isfinite(x) & np.isfinite(y)
        if valid.sum() < 10:
            continue
        xv, yv = x[valid] - x[valid].mean(), y[valid] - y[valid].mean()
        score = float(xv @ yv / (np.linalg.norm(xv) * np.linalg.norm(yv) + 1e-300))
        if score > best:
            best, best_lag = score, lag
    if not np.isfinite(best):
        raise ValidationError("the signals have too few common samples to align")
    return best_lag / rate_hz


@dataclass(frozen=True)
class Agreement:
    """Bland-Altman statistics of a - b: bias, SD and 95 % limits (same unit), n pairs."""

    bias: float
    sd: float
    lower: float
    upper: float
    n: int

    def as_dict(self, scale: float = 1.0) -> dict[str, float]:
        """The statistics multiplied by `scale` (e.g. 1000 for mm), n unscaled."""
        return {
            "bias": self.bias * scale,
            "sd": self.sd * scale,
            "loa_lower": self.lower * scale,
            "loa_upper": self.upper * scale,
            "n": self.n,
        }


def bland_altman(a: np.ndarray, b: np.ndarray) -> Agreement:
    """Bias (mean of a - b), SD (ddof 1) and bias -/+ 1.96 SD over the finite pairs."""
    d = (np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)).reshape(-1)
    d = d[np.isfinite(d)]
    if d.size < 2:
        raise ValidationError(f"{d.size} finite pairs; at least 2 are needed")
    bias, sd = float(d.mean()), float(d.std(ddof=1))
    return Agreement(bias, sd, bias - 1.96 * sd, bias + 1.96 * sd, int(d.size))


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    """Root mean square of a - b over the finite pairs (NaN when there is none)."""
    d = (np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)).reshape(-1)
    d = d[np.isfinite(d)]
    return float(np.sqrt(np.mean(d**2))) if d.size else float("nan")


def distribution(values: list[float] | np.ndarray, unit: str = "") -> dict[str, float]:
    """{median, p95, mean}`unit` (e.g. `median_ms` with unit "_ms") and `n` of the finite
    values; NaN (and n 0) when there is none."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    v = v[np.isfinite(v)]
    nan = float("nan")
    median, p95, mean = (
        (float(np.median(v)), float(np.percentile(v, 95)), float(v.mean()))
        if v.size
        else (nan, nan, nan)
    )
    return {f"median{unit}": median, f"p95{unit}": p95, f"mean{unit}": mean, "n": int(v.size)}


def cycles(signal: np.ndarray, rate_hz: float, min_period_s: float = 0.3) -> np.ndarray:
    """Sample indices where the signal crosses its mean upwards (cycle starts)."""
    x = np.asarray(signal, dtype=np.float64)
    centered = x - np.nanmean(x)
    crossing = np.flatnonzero((centered[:-1] < 0) & (centered[1:] >= 0)) + 1
    starts: list[int] = []
    for index in crossing:
        if not starts or index - starts[-1] >= min_period_s * rate_hz:
            starts.append(int(index))
    return np.array(starts, dtype=int)


def cycle_profiles(values: np.ndarray, starts: np.ndarray, points: int = 101) -> np.ndarray:
    """Each complete cycle of values (n, k) resampled to `points` samples: (n_cycles, points, k)."""
    data = np.asarray(values, dtype=np.float64)
    data = data.reshape(data.shape[0], -1)
    out = []
    for begin, end in itertools.pairwise(starts):
        segment = data[begin : end + 1]
        phase = np.linspace(0.0, 1.0, segment.shape[0])
        out.append(resample(phase, segment, np.linspace(0.0, 1.0, points)))
    return np.array(out).reshape(len(out), points, data.shape[1])
