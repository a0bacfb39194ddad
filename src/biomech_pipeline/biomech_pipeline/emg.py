"""EMG processing: envelopes, maximal voluntary contraction (MVC), normalization.

Arrays are `(n_channels, n_samples)` volts at `rate_hz` (2160 Hz for the
paper's Delsys system). The envelope (paper §2.5.4) is: band-pass 10-425 Hz,
full-wave rectification, low-pass 5 Hz, all 4th-order Butterworth.

- `envelope` / `mvc_from_trials`: offline, zero-phase (forward-backward);
  the MVC of a channel is the mean of its highest envelope values over 1 s
  (the `window_s * rate_hz` largest samples) across the maximal trials.
- `EmgProcessor`: streaming and causal; blocks of any length go in, the
  normalized activation of each block's last sample (and of every sample)
  comes out; filter state carries over blocks, so block-wise output equals
  processing the whole signal at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


class EmgError(ValueError):
    """Bad EMG settings or blocks (rate, channel count, MVC values)."""


@dataclass(frozen=True)
class EnvelopeSettings:
    """Filter design: band-pass corners (Hz), low-pass corner (Hz), Butterworth order."""

    rate_hz: float = 2160.0
    band_hz: tuple[float, float] = (10.0, 425.0)
    lowpass_hz: float = 5.0
    order: int = 4

    def __post_init__(self) -> None:
        nyquist = self.rate_hz / 2
        low, high = self.band_hz
        if not (0 < low < high < nyquist):
            raise EmgError(
                f"band {self.band_hz} Hz must satisfy 0 < low < high < Nyquist ({nyquist} Hz)"
            )
        if not (0 < self.lowpass_hz < nyquist):
            raise EmgError(f"low-pass {self.lowpass_hz} Hz must be in (0, {nyquist}) Hz")

    def band_sos(self) -> np.ndarray:
        """Second-order sections of the band-pass filter."""
        return signal.butter(
            self.order, self.band_hz, btype="bandpass", fs=self.rate_hz, output="sos"
        )

    def lowpass_sos(self) -> np.ndarray:
        """Second-order sections of the envelope low-pass filter."""
        return signal.butter(
            self.order, self.lowpass_hz, btype="lowpass", fs=self.rate_hz, output="sos"
        )


def envelope(emg_v: np.ndarray, settings: EnvelopeSettings | None = None) -> np.ndarray:
    """Zero-phase envelope (n_channels, n_samples) of raw EMG (offline)."""
    settings = settings or EnvelopeSettings()
    emg = np.atleast_2d(np.asarray(emg_v, dtype=np.float64))
    band = signal.sosfiltfilt(settings.band_sos(), emg, axis=1)
    return signal.sosfiltfilt(settings.lowpass_sos(), np.abs(band), axis=1)


def mvc_from_trials(
    trials_v: list[np.ndarray], settings: EnvelopeSettings | None = None, window_s: float = 1.0
) -> np.ndarray:
    """MVC per channel: mean of the highest envelope values over `window_s` (volts)."""
    settings = settings or EnvelopeSettings()
    if not trials_v:
        raise EmgError("no MVC trial given")
    envelopes = np.concatenate([envelope(t, settings) for t in trials_v], axis=1)
    count = round(window_s * settings.rate_hz)
    if envelopes.shape[1] < count:
        raise EmgError(
            f"MVC trials hold {envelopes.shape[1]} samples; {count} ({window_s} s) are needed"
        )
    highest = np.partition(envelopes, envelopes.shape[1] - count, axis=1)[:, -count:]
    return highest.mean(axis=1)


class EmgProcessor:
    """Causal envelope and MVC normalization of EMG blocks, with filter state."""

    def __init__(self, mvc_v: np.ndarray, settings: EnvelopeSettings | None = None) -> None:
        self.settings = settings or EnvelopeSettings()
        self.mvc_v = np.asarray(mvc_v, dtype=np.float64).reshape(-1)
        if not (np.isfinite(self.mvc_v).all() and (self.mvc_v > 0).all()):
            raise EmgError(f"MVC values {self.mvc_v.tolist()} must be positive and finite")
        self.n_channels = self.mvc_v.size
        self._band = self.settings.band_sos()
        self._low = self.settings.lowpass_sos()
        self.reset()

    def reset(self) -> None:
        """Zero the filter states (as at the start of a recording)."""
        self._band_zi = np.zeros((self._band.shape[0], self.n_channels, 2))
        self._low_zi = np.zeros((self._low.shape[0], self.n_channels, 2))

    def envelope(self, block_v: np.ndarray) -> np.ndarray:
        """Causal envelope (n_channels, n) of one block (n may be 0)."""
        block = np.asarray(block_v, dtype=np.float64)
        if block.ndim != 2 or block.shape[0] != self.n_channels:
            raise EmgError(f"block has shape {block.shape}; expected ({self.n_channels}, n)")
        if block.shape[1] == 0:
            return block.copy()
        if not np.isfinite(block).all():
            raise EmgError("block contains NaN or inf samples")
        band, self._band_zi = signal.sosfilt(self._band, block, axis=1, zi=self._band_zi)
        low, self._low_zi = signal.sosfilt(self._low, np.abs(band), axis=1, zi=self._low_zi)
        return low

    def normalize(self, envelope_v: np.ndarray) -> np.ndarray:
        """Envelope / MVC, clipped to [0, 1]."""
        return np.clip(envelope_v / self.mvc_v[:, None], 0.0, 1.0)

    def process(self, block_v: np.ndarray) -> np.ndarray:
        """Normalized activation (n_channels, n) of one block."""
        return self.normalize(self.envelope(block_v))
