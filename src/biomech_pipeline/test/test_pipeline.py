"""The per-frame pipeline on a known motion and hand force; bad frames mid-stream."""

import numpy as np
import pytest
from biomech_motion import known_motion

from biomech_pipeline.dynamics import HandForce, InverseDynamics
from biomech_pipeline.model_builder import HAND_GRIP_MARKER, REFERENCE_POSE_ARM
from biomech_pipeline.model_data import RECORDED_MUSCLES
from biomech_pipeline.pipeline import BiomechPipeline, PipelineInputError, PipelineSettings

RATE_HZ = 60.0
INFORMED = tuple(RECORDED_MUSCLES.values())


@pytest.mark.parametrize("smoothing", ["kalman", "moving_average"])
def test_torques_follow_the_true_dynamics(right_model, smoothing):
    n = 360
    q, qdot, qddot, force = known_motion(n, RATE_HZ)
    hand = HandForce.at_marker(right_model, HAND_GRIP_MARKER)
    pipeline = BiomechPipeline(right_model, hand, INFORMED, PipelineSettings(smoothing=smoothing))
    truth = InverseDynamics(right_model, hand)
    rng = np.random.default_rng(0)
    errors, results = [], []
    for i in range(n):
        markers = right_model.technical_markers(q[i]) + rng.normal(0, 0.001, (13, 3))
        result = pipeline.step(i, i * 16_666_667, markers, force[i], np.full(8, 0.1))
        if result is None:
            continue
        results.append(result)
        if i >= 120:
            expected = truth.torques(q[i], qdot[i], qddot[i], force[i])
            errors.append(result.torques - expected)
    rmse = np.sqrt((np.array(errors) ** 2).mean(axis=0))
    shoulder_elbow = rmse[5:9]
    # the hand force dominates these torques; lag of the moving average shows
    bound = 1.0 if smoothing == "kalman" else 4.0
    assert shoulder_elbow.max() < bound, rmse
    angles = np.array([r.kinematics.q for r in results[120:]])
    assert np.abs(angles - q[-len(angles) :]).max() < 0.5  # no 2 pi branch jumps
    last = results[-1]
    assert set(last.timings_ms) == {"smoothing", "ik", "id", "so"}
    assert last.muscles.activation.shape == (right_model.n_muscles,)
    assert last.stamp_ns == (n - 1) * 16_666_667


def test_bad_frame_raises_and_the_stream_goes_on(right_model):
    pipeline = BiomechPipeline(right_model, informed_muscles=INFORMED)
    q = np.array(REFERENCE_POSE_ARM)
    markers = right_model.technical_markers(q)
    assert pipeline.step(0, 0, markers) is not None
    with pytest.raises(PipelineInputError, match=r"frame 1: .*millimetres"):
        pipeline.step(1, 1, markers * 1000)
    with pytest.raises(PipelineInputError, match="frame 2: markers contain inf"):
        pipeline.step(2, 2, np.full((13, 3), np.inf))
    result = pipeline.step(3, 3, markers, np.array([np.nan, 0.0, 0.0]))  # bad force: no force
    np.testing.assert_allclose(result.kinematics.q, q, atol=0.02)
