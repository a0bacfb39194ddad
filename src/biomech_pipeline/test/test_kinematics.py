"""EKF inverse kinematics on markers made by forward kinematics of a known motion."""

import numpy as np
import pytest

from biomech_pipeline.kinematics import IkSettings, KinematicsError, MarkerIK
from biomech_pipeline.model_builder import DOF_NAMES_ARM, REFERENCE_POSE_ARM

RATE_HZ = 60.0
NOISE_M = 0.002  # ~1-2 mm RMS RGBD depth noise at 1 m, plus 2D error
# Angular noise expected from marker noise: sigma / (lever arm * sqrt(markers)).
# Pronation is seen only through the radial styloid, ~3 cm from the axis:
# 2 mm / 3 cm ~ 4 deg per frame before filtering; other DoFs have 5-30 cm levers.
# Measured with the default settings: 0.3-1.8 deg, pronation 3.5 deg; bounds leave 2x.
RMSE_BOUND_DEG = {dof: 4.0 for dof in DOF_NAMES_ARM} | {"radius_RotY": 8.0}
AMPLITUDE = np.array([0.1, 0.1, 0.15, 0.15, 0.15, 0.5, 0.25, 0.25, 0.5, 0.5])


def motion(n, rate=RATE_HZ):
    """Hand-cycling-like periodic motion at 1 Hz (60 RPM), each DoF with its own phase."""
    t = np.arange(n) / rate
    phase = np.arange(10)
    q = REFERENCE_POSE_ARM + AMPLITUDE * np.sin(2 * np.pi * t[:, None] + phase)
    qdot = AMPLITUDE * 2 * np.pi * np.cos(2 * np.pi * t[:, None] + phase)
    return q, qdot


def reconstruct(model, q_true, rng, drop_every=0, skip_frames=()):
    ik = MarkerIK(model, IkSettings(rate_hz=RATE_HZ))
    results = {}
    for i, q in enumerate(q_true):
        if i in skip_frames:
            continue
        markers = model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if drop_every and i % drop_every == 0:
            markers[i % 13] = np.nan
        results[i] = ik.step(markers, i)
    return results


def rmse_deg(results, q_true, start=60):
    frames = [i for i in results if i >= start]
    errors = np.array([results[i].q - q_true[i] for i in frames])
    return dict(zip(DOF_NAMES_ARM, np.degrees(np.sqrt((errors**2).mean(axis=0))), strict=True))


def test_angles_are_recovered_within_the_noise_bound(right_model):
    q_true, qdot_true = motion(480)
    results = reconstruct(right_model, q_true, np.random.default_rng(1), drop_every=7)
    for dof, value in rmse_deg(results, q_true).items():
        assert value < RMSE_BOUND_DEG[dof], f"{dof}: {value:.2f} deg"
    # velocities are physical (rad/s): compare on the well-observed elbow
    elbow = DOF_NAMES_ARM.index("ulna_RotZ")
    qdot = np.array([results[i].qdot[elbow] for i in range(120, 480)])
    assert np.corrcoef(qdot, qdot_true[120:480, elbow])[0, 1] > 0.9


def test_noise_free_markers_give_the_true_angles(right_model):
    q_true, _ = motion(120)
    ik = MarkerIK(right_model)
    fitted = ik.fit_least_squares(right_model.technical_markers(q_true[0]), q0=q_true[0] * 0.8)
    np.testing.assert_allclose(fitted, q_true[0], atol=1e-6)


def test_dropped_camera_frames_keep_time_consistent(right_model):
    q_true, _ = motion(480)
    skipped = set(range(200, 206)) | set(range(300, 303))
    results = reconstruct(right_model, q_true, np.random.default_rng(2), skip_frames=skipped)
    assert not (set(results) & skipped)
    after_gap = [i for i in range(206, 216)]
    errors = np.degrees([np.abs(results[i].q - q_true[i]) for i in after_gap])
    elbow = DOF_NAMES_ARM.index("ulna_RotZ")
    assert errors[:, elbow].max() < 6.0  # no jump after the gap


def test_waits_for_enough_markers(right_model):
    ik = MarkerIK(right_model, IkSettings(min_markers=6))
    markers = right_model.technical_markers(np.array(REFERENCE_POSE_ARM))
    markers[:9] = np.nan
    assert ik.step(markers, 0) is None
    assert not ik.initialized


def test_bad_settings():
    with pytest.raises(KinematicsError, match="must be positive"):
        IkSettings(noise_factor=0)


FOREARM = (9, 10, 11, 12)  # epic_l, larm_l, styl_r, styl_u in technical-marker order


def test_forearm_hidden_for_half_a_cycle_is_recovered(right_model):
    """The elbow and forearm markers vanish for 0.5 s (occlusion), then return: the EKF,
    which drifts meanwhile, must be back on the true angles within 0.5 s."""
    q_true, _ = motion(240)
    rng = np.random.default_rng(5)
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    errors = []
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if 60 <= i < 90:
            markers[list(FOREARM)] = np.nan
        state = ik.step(markers, i)
        if i >= 120:
            errors.append(np.degrees(state.q - q))
    rmse = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rmse.max() < 8.0, dict(zip(DOF_NAMES_ARM, rmse.round(1), strict=True))


def test_markers_back_after_a_hold_restart_the_pose_at_a_fit(right_model):
    """The forearm markers hidden for 0.5 s: elbow and pronation are held (56 and 26 deg
    from the truth by then) while the filter's own state for them drifts. Without the
    refit the returning markers were refused as outliers and the update then flipped
    pronation (measured: 12 refusals, a restart, elbow 121 and pronation 385 deg off
    within 0.5 s). Now the pose restarts from a least-squares fit to the returning
    markers: on the frame they are back every angle is within the noise bounds (a fit to
    one frame's 2 mm markers), and stays within 10 deg for the next 0.5 s (measured: 0.8
    elbow, 8.1 pronation at most)."""
    q_true, _ = motion(240)
    rng = np.random.default_rng(5)
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    errors = {}
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if 60 <= i < 90:
            markers[list(FOREARM)] = np.nan
        errors[i] = np.abs(np.degrees(ik.step(markers, i).q - q))
    elbow = DOF_NAMES_ARM.index("ulna_RotZ")
    assert errors[89][elbow] > 20  # held while hidden: the motion went on without it
    assert (ik.refits, ik.restarts, ik.outliers) == (1, 0, 0)
    bounds = np.array([RMSE_BOUND_DEG[d] for d in DOF_NAMES_ARM])
    assert (errors[90] < bounds).all(), errors[90].round(1)
    assert max(errors[i].max() for i in range(90, 120)) < 10.0


def test_a_mislabelled_marker_is_left_out(right_model):
    """A wrist marker put on the elbow for 3 frames is refused (counted) and does not
    throw the angles off."""
    q_true, _ = motion(120)
    rng = np.random.default_rng(6)
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    worst = 0.0
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if 70 <= i < 73:
            markers[12] = markers[9] + 0.01  # styl_u where epic_l is: a label swap
        state = ik.step(markers, i)
        if i >= 60:
            worst = max(worst, float(np.abs(np.degrees(state.q - q)).max()))
    assert ik.outliers >= 3
    assert worst < 8.0


def test_a_dof_without_observing_markers_is_held(right_model):
    """The radial styloid (the only marker on the radius) hidden for 30 frames: from the
    third frame pronation is held at its last observed value with zero velocity and
    acceleration, every other DoF keeps following; the angle is recovered afterwards."""
    q_true, _ = motion(200)
    rng = np.random.default_rng(8)
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ, hold_after_frames=3))
    pronation = DOF_NAMES_ARM.index("radius_RotY")
    styl_r = right_model.names.technical_markers.index("styl_r")
    states = {}
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if 80 <= i < 110:
            markers[styl_r] = np.nan
        states[i] = ik.step(markers, i)
    held = [states[i] for i in range(82, 110)]
    assert all(s.q[pronation] == states[81].q[pronation] for s in held)
    assert all(s.qdot[pronation] == 0.0 and s.qddot[pronation] == 0.0 for s in held)
    assert all(np.abs(np.delete(s.qdot, pronation)).max() > 0 for s in held)
    assert states[80].q[pronation] != states[81].q[pronation]  # still the EKF's for 2 frames
    assert ik.held_frames == len(held)
    after = np.degrees([states[i].q[pronation] - q_true[i][pronation] for i in range(140, 200)])
    assert np.sqrt(np.mean(np.square(after))) < RMSE_BOUND_DEG["radius_RotY"]
