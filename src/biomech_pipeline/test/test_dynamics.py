"""Inverse dynamics against the equations of motion; force resampling."""

import numpy as np
import pytest

from biomech_pipeline.dynamics import HandForce, InverseDynamics, WrenchResampler
from biomech_pipeline.model import ModelError
from biomech_pipeline.model_builder import HAND_GRIP_MARKER


def rotation_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("seed", range(5))
def test_torques_equal_mass_matrix_form(right_model, seed):
    rng = np.random.default_rng(seed)
    sensor_to_lab = np.eye(4)
    sensor_to_lab[:3, :3] = rotation_z(rng.uniform(-np.pi, np.pi))
    sensor_to_lab[:3, 3] = rng.normal(0, 1, 3)
    hand = HandForce.at_marker(right_model, HAND_GRIP_MARKER, sensor_to_lab)
    q, qdot, qddot = rng.normal(0, 0.5, 10), rng.normal(0, 2, 10), rng.normal(0, 10, 10)
    force_sensor = rng.normal(0, 40, 3)
    force_lab = hand.force_in_lab(force_sensor)
    tau = InverseDynamics(right_model, hand).torques(q, qdot, qddot, force_lab)
    # independent terms: M qddot + N(q, qdot) (Coriolis + gravity) - J^T F at the grip point
    m = right_model.biorbd
    mass_matrix = m.massMatrix(q).to_array()
    nonlinear = m.NonLinearEffect(q, qdot).to_array()
    jacobian = m.markersJacobian(q)[right_model.names.markers.index(HAND_GRIP_MARKER)].to_array()
    # the sensor reads the hand's load on it: the model gets the opposite force
    expected = mass_matrix @ qddot + nonlinear + jacobian.T @ sensor_to_lab[:3, :3] @ force_sensor
    np.testing.assert_allclose(tau, expected, atol=1e-8)
    np.testing.assert_allclose(hand.sensor_reading(force_lab), force_sensor, atol=1e-12)


def test_no_force_and_nan_force_mean_free_hand(right_model):
    q, qdot, qddot = np.full(10, 0.2), np.zeros(10), np.zeros(10)
    solver = InverseDynamics(right_model)
    free = solver.torques(q, qdot, qddot, None)
    np.testing.assert_allclose(solver.torques(q, qdot, qddot, np.full(3, np.nan)), free)
    gravity_only = right_model.biorbd.NonLinearEffect(q, qdot).to_array()
    np.testing.assert_allclose(free, gravity_only, atol=1e-10)


def test_unknown_segment_and_marker(right_model):
    with pytest.raises(ModelError, match="segment 'hand' is not in the model"):
        InverseDynamics(right_model, HandForce(segment="hand"))
    with pytest.raises(ModelError, match="marker 'grip' is not in the model"):
        HandForce.at_marker(right_model, "grip")


def test_sensor_on_hand_convention_keeps_the_sign():
    hand = HandForce(measures="sensor_on_hand")
    np.testing.assert_allclose(hand.force_in_lab(np.array([1.0, 2.0, 3.0])), [1.0, 2.0, 3.0])
    with pytest.raises(ModelError, match="measures 'push'"):
        HandForce(measures="push")


def test_sensor_transform_must_be_rigid():
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(ModelError, match="not a rotation matrix"):
        HandForce(sensor_to_lab=bad)


def test_resampler_interpolates_holds_and_expires():
    resampler = WrenchResampler(max_age_s=0.05)
    period = 10_000_000  # 100 Hz
    for i in range(5):
        resampler.add(i * period, np.array([i * 1.0, 0.0, 0.0]))
    # camera frame between two force samples: linear interpolation
    np.testing.assert_allclose(resampler.at(int(2.5 * period)), [2.5, 0, 0])
    # newer than the newest sample: held, never extrapolated
    np.testing.assert_allclose(resampler.at(4 * period + 30_000_000), [4.0, 0, 0])
    # too old: no force
    assert resampler.at(4 * period + 60_000_000) is None
    # out of order arrival is sorted
    resampler.add(int(3.5 * period), np.array([100.0, 0, 0]))
    np.testing.assert_allclose(resampler.at(int(3.5 * period)), [100.0, 0, 0])
    assert WrenchResampler().at(0) is None
