"""EMG envelopes and MVC against scipy reference designs and known signals."""

import itertools

import numpy as np
import pytest
from scipy import signal

from biomech_pipeline.emg import (
    EmgError,
    EmgProcessor,
    EnvelopeSettings,
    envelope,
    mvc_from_trials,
)

RATE_HZ = 2160.0


def gain_at(sos, frequency_hz):
    _, response = signal.sosfreqz(sos, worN=[frequency_hz], fs=RATE_HZ)
    return abs(response[0])


def test_filters_are_the_papers_butterworth_designs():
    settings = EnvelopeSettings()
    band, low = settings.band_sos(), settings.lowpass_sos()
    # reference designs from transfer-function coefficients (independent of sos output)
    b, a = signal.butter(4, [10.0, 425.0], btype="bandpass", fs=RATE_HZ)
    for frequency in (3.0, 10.0, 100.0, 425.0, 900.0):
        _, reference = signal.freqz(b, a, worN=[frequency], fs=RATE_HZ)
        assert gain_at(band, frequency) == pytest.approx(abs(reference[0]), rel=1e-6)
    assert gain_at(band, 10.0) == pytest.approx(1 / np.sqrt(2), rel=1e-3)  # -3 dB corners
    assert gain_at(band, 425.0) == pytest.approx(1 / np.sqrt(2), rel=1e-3)
    assert gain_at(low, 5.0) == pytest.approx(1 / np.sqrt(2), rel=1e-3)
    assert gain_at(low, 50.0) < 1e-3
    # order-4 prototypes: the band-pass has 4 second-order sections, the low-pass 2
    assert band.shape == (4, 6) and low.shape == (2, 6)


def amplitude_modulated(seconds, amplitude_v, rng, modulation_hz=1.0):
    """White-noise 'EMG' whose envelope follows a known slow amplitude."""
    t = np.arange(int(seconds * RATE_HZ)) / RATE_HZ
    carrier = rng.normal(0, 1, t.size)
    carrier = signal.sosfiltfilt(EnvelopeSettings().band_sos(), carrier)
    carrier /= np.abs(carrier).mean()  # mean rectified value 1
    level = amplitude_v * (0.5 + 0.5 * np.sin(2 * np.pi * modulation_hz * t))
    return level * carrier


def test_streaming_blocks_equal_whole_signal_processing():
    rng = np.random.default_rng(0)
    emg = rng.normal(0, 1e-4, (3, 5000))
    settings = EnvelopeSettings()
    band = signal.sosfilt(settings.band_sos(), emg, axis=1)
    whole = signal.sosfilt(settings.lowpass_sos(), np.abs(band), axis=1)
    processor = EmgProcessor(np.ones(3), settings)
    cuts = [0, 1, 27, 27, 500, 2160, 4999, 5000]  # includes an empty block
    blocks = [processor.envelope(emg[:, a:b]) for a, b in itertools.pairwise(cuts)]
    np.testing.assert_allclose(np.concatenate(blocks, axis=1), whole, rtol=1e-10, atol=1e-18)


def test_mvc_is_the_mean_of_the_highest_second():
    rng = np.random.default_rng(1)
    trials = [amplitude_modulated(5.0, 2e-4, rng), amplitude_modulated(5.0, 3e-4, rng)]
    mvc = mvc_from_trials(trials)
    # top 1 s of a 1 Hz modulation between 0 and 3e-4 V sits near its peak
    assert 0.85 * 3e-4 < mvc[0] < 1.05 * 3e-4
    env = np.concatenate([envelope(trial) for trial in trials], axis=1)
    top = np.sort(env[0])[-int(RATE_HZ) :].mean()
    assert mvc[0] == pytest.approx(top)


def test_normalized_activation_is_clipped_to_unit_range():
    processor = EmgProcessor(np.array([1e-4, 1e-4]))
    out = processor.normalize(np.array([[-1e-5, 5e-5, 3e-4], [0.0, 1e-4, 1e-4]]))
    np.testing.assert_allclose(out, [[0.0, 0.5, 1.0], [0.0, 1.0, 1.0]])


def test_bad_input():
    with pytest.raises(EmgError, match="must be positive"):
        EmgProcessor(np.array([1e-4, 0.0]))
    processor = EmgProcessor(np.ones(2))
    with pytest.raises(EmgError, match=r"expected \(2, n\)"):
        processor.process(np.zeros((3, 10)))
    with pytest.raises(EmgError, match="NaN or inf"):
        processor.process(np.array([[np.nan] * 4, [0.0] * 4]))
    with pytest.raises(EmgError, match="Nyquist"):
        EnvelopeSettings(rate_hz=500.0)
    with pytest.raises(EmgError, match="are needed"):
        mvc_from_trials([np.zeros((1, 100))])
