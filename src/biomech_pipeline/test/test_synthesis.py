"""Synthetic hand cycling: the motion, force and EMG are consistent with each other."""

import numpy as np
import pytest

from biomech_pipeline.dynamics import HandForce
from biomech_pipeline.emg import envelope, mvc_from_trials
from biomech_pipeline.model_builder import HAND_GRIP_MARKER
from biomech_pipeline.model_data import RECORDED_MUSCLES
from biomech_pipeline.synthesis import (
    CyclingSettings,
    EmgSettings,
    SynthesisError,
    activation_pattern,
    cycling_motion,
    ground_truth_torques,
    synthesize_emg,
)

T = np.arange(0, 3.0, 1 / 120)


@pytest.fixture(scope="module")
def motion(right_model):
    return cycling_motion(right_model, CyclingSettings(cadence_rpm=60, power_w=30))


def test_hand_follows_the_crank_circle(right_model, motion):
    q, _, _ = motion.state(T)
    grip = right_model.names.markers.index(HAND_GRIP_MARKER)
    hand = np.array([right_model.markers(qi)[grip] for qi in q])
    assert np.abs(hand - motion.hand_target(T)).max() < 0.002  # m


def test_velocities_and_accelerations_are_the_derivatives(motion):
    q, qdot, qddot = motion.state(T)
    h = 1e-5
    q_plus, qdot_plus, _ = motion.state(T + h)
    np.testing.assert_allclose((q_plus - q) / h, qdot, atol=1e-3)
    np.testing.assert_allclose((qdot_plus - qdot) / h, qddot, atol=1e-2)


def test_motion_is_periodic_at_the_cadence(motion):
    q0, _, _ = motion.state(np.array([0.3]))
    q1, _, _ = motion.state(np.array([1.3]))  # one crank turn later at 60 RPM
    np.testing.assert_allclose(q0, q1, atol=1e-9)


def test_mean_crank_power_is_the_requested_power(motion):
    t = np.arange(0, 1.0, 1e-3)
    force = motion.hand_force(t)
    velocity = np.gradient(motion.hand_target(t), t, axis=0)
    # the hand does work on the crank against the force the crank puts on it
    assert np.mean(-(force * velocity).sum(axis=1)) == pytest.approx(30.0, rel=0.01)


def test_ground_truth_torques_are_the_equations_of_motion(right_model, motion):
    hand = HandForce.at_marker(right_model, HAND_GRIP_MARKER)
    q, qdot, qddot = motion.state(T[:40])
    force = motion.hand_force(T[:40])
    tau = ground_truth_torques(right_model, hand, q, qdot, qddot, force)
    b = right_model.biorbd
    grip = right_model.names.markers.index(HAND_GRIP_MARKER)
    for i in range(0, 40, 7):
        jacobian = b.markersJacobian(q[i])[grip].to_array()
        expected = (
            b.massMatrix(q[i]).to_array() @ qddot[i]
            + b.NonLinearEffect(q[i], qdot[i]).to_array()
            - jacobian.T @ force[i]
        )
        np.testing.assert_allclose(tau[i], expected, atol=1e-8)


def test_emg_envelope_follows_the_activation_and_mvc_recovers_the_amplitude(motion):
    settings = EmgSettings()
    rng = np.random.default_rng(0)
    t = np.arange(0, 4.0, 1 / settings.rate_hz)
    activation = activation_pattern(motion.crank_angle(t), 30.0)
    emg = synthesize_emg(activation, settings, rng)
    env = envelope(emg)
    mvc = np.array(list(settings.mvc_v.values()))
    for k in range(len(RECORDED_MUSCLES)):
        core = slice(2160, -2160)
        assert np.corrcoef(env[k, core], activation[k, core])[0, 1] > 0.9
        # the envelope of a*MVC*carrier is ~ a*MVC (carrier: unit mean rectified value)
        assert np.median(env[k, core] / (activation[k, core] * mvc[k])) == pytest.approx(
            1, abs=0.15
        )
    sprint = synthesize_emg(np.full((8, 5 * 2160), 1.0), settings, rng)
    np.testing.assert_allclose(mvc_from_trials([sprint]), mvc, rtol=0.15)


def test_powerline_option_adds_mains_interference():
    rng = np.random.default_rng(1)
    quiet = synthesize_emg(np.zeros((8, 2160)), EmgSettings(), rng)
    noisy = synthesize_emg(np.zeros((8, 2160)), EmgSettings(powerline_hz=50.0), rng)
    spectrum = np.abs(np.fft.rfft(noisy[0] - quiet[0]))
    assert np.argmax(spectrum) == 50  # 1 s of signal: bin k is k Hz


def test_unreachable_crank_is_reported(right_model):
    with pytest.raises(SynthesisError, match="out of the arm's reach"):
        cycling_motion(right_model, CyclingSettings(crank_center_m=(0.9, -0.19, -0.2)))
    with pytest.raises(SynthesisError, match="cadence_rpm"):
        CyclingSettings(cadence_rpm=500)
