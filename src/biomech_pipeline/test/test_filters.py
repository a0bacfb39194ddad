"""Lag and noise of the streaming marker smoothers, measured on ramps and steps."""

import numpy as np
import pytest

from biomech_pipeline.filters import (
    ConstantAccelerationKalman,
    FilterError,
    KalmanSettings,
    MovingAverage,
)

RATE_HZ = 60.0
SPEED_M_S = 0.5  # hand speed of 60 RPM cycling on a 16 cm crank is ~0.5 m/s


def run(smoother, signal_m):
    return np.array([smoother.step(np.array([[x, 0.0, 0.0]]))[0, 0] for x in signal_m])


def ramp_lag_samples(smoother, n=240):
    ramp = SPEED_M_S * np.arange(n) / RATE_HZ
    out = run(smoother, ramp)
    return (ramp[-1] - out[-1]) / (SPEED_M_S / RATE_HZ)


def test_moving_average_lag_is_half_its_window():
    smoother = MovingAverage(1, window=14)
    assert ramp_lag_samples(smoother) == pytest.approx(smoother.delay_samples)
    assert smoother.delay_samples == 6.5  # the paper's ~54 ms at 120 Hz


def test_kalman_has_no_lag_on_a_ramp():
    assert abs(ramp_lag_samples(ConstantAccelerationKalman(1))) < 0.05


def settle_samples(output, level, tolerance):
    bad = np.nonzero(np.abs(output - level) > tolerance)[0]
    return int(bad[-1] + 1) if bad.size else 0


def test_kalman_settles_on_a_step_faster_than_the_moving_average():
    step = np.where(np.arange(120) >= 20, 0.05, 0.0)
    tolerance = 0.1 * 0.05
    kalman = settle_samples(run(ConstantAccelerationKalman(1), step)[20:], 0.05, tolerance)
    average = settle_samples(run(MovingAverage(1), step)[20:], 0.05, tolerance)
    assert average == int(np.ceil(0.9 * 14)) - 1  # 90 % of the window must hold the new level
    assert kalman < average / 2


def test_kalman_attenuates_measurement_noise():
    rng = np.random.default_rng(0)
    noise_m = 0.002
    truth = SPEED_M_S * np.arange(600) / RATE_HZ
    out = run(
        ConstantAccelerationKalman(1, KalmanSettings(measurement_noise_m=noise_m)),
        truth + rng.normal(0, noise_m, truth.size),
    )
    residual = out[60:] - truth[60:]
    assert abs(residual.mean()) < noise_m / 5  # unbiased on a ramp
    assert residual.std() < noise_m  # quieter than the input


def test_missing_samples_give_nan_and_do_not_disturb_other_markers():
    smoother = ConstantAccelerationKalman(2)
    for i in range(30):
        smoother.step(np.array([[i * 0.01, 0, 0], [1.0, 1.0, 1.0]]))
    out = smoother.step(np.array([[np.nan] * 3, [1.0, 1.0, 1.0]]))
    assert np.isnan(out[0]).all()
    np.testing.assert_allclose(out[1], 1.0, atol=1e-6)
    # the prediction kept the first marker's motion through the gap
    after = smoother.step(np.array([[0.31, 0, 0], [1.0, 1.0, 1.0]]))
    assert after[0, 0] == pytest.approx(0.31, abs=0.002)


def test_moving_average_ignores_missing_samples():
    smoother = MovingAverage(1, window=3)
    outs = [smoother.step(np.array([[v, 0, 0]]))[0, 0] for v in (1.0, np.nan, 3.0)]
    assert outs == [1.0, 1.0, 2.0]


def test_bad_settings_and_shapes():
    with pytest.raises(FilterError, match="window = 0"):
        MovingAverage(3, window=0)
    with pytest.raises(FilterError, match=r"expected \(3, 3\)"):
        MovingAverage(3).step(np.zeros((2, 3)))
    with pytest.raises(FilterError, match="must be positive"):
        KalmanSettings(rate_hz=0)
