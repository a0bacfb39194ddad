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


@pytest.fixture(scope="module")
def free_model():
    from biomech_pipeline.model import BiomechModel
    from biomech_pipeline.model_builder import ModelOptions

    return BiomechModel.default(ModelOptions(side="right", thorax="free"))


# every marker under another's label: no pose fits
SHUFFLED = np.array([7, 11, 0, 12, 9, 2, 4, 10, 1, 5, 3, 8, 6])


def free_motion(n, yaw):
    """The arm motion of `motion` on a free thorax turned by `yaw` (rad) about the vertical:
    (n, 16) with translations 0 and thorax rotations (0, 0, yaw)."""
    q_arm, _ = motion(n)
    thorax = np.zeros((n, 6))
    thorax[:, 5] = yaw
    return np.hstack([thorax, q_arm])


def rotation_steps_deg(states, model):
    """Largest change of each rotational DoF between consecutive output frames (deg)."""
    rotation = np.array(["_Rot" in n for n in model.names.dofs])
    q = np.array([s.q for s in states])
    return np.degrees(np.abs(np.diff(q[:, rotation], axis=0))).max(axis=0)


def test_a_fit_lands_on_the_turn_of_its_start(free_model):
    """A least-squares fit (restart, refit) may land on any of the equivalent angles; it
    must be the one within half a turn of where it started (before: wrapped into
    (-180, 180], so a subject facing the other way, thorax yaw 197 deg, got a 360 deg step
    at every restart)."""
    q = free_motion(1, np.radians(197.0))[0]
    ik = MarkerIK(free_model)
    markers = free_model.technical_markers(q)
    yaw = free_model.names.dofs.index("thorax_RotZ")
    for turns in (0, 1, -2):
        start = q + 0.05
        start[yaw] += 2 * np.pi * turns
        fitted = ik.fit_least_squares(markers, start, max_evaluations=60)
        assert np.degrees(fitted[yaw]) == pytest.approx(197.0 + 360.0 * turns, abs=1e-3)
    first = ik.fit_least_squares(markers)  # no state yet: rotations within (-180, 180]
    rotation = np.array(["_Rot" in n for n in free_model.names.dofs])
    assert (np.abs(first[rotation]) <= np.pi).all()


def test_lost_markers_restart_the_filter_and_it_finds_them_again(free_model):
    """The labels of the markers shuffled for 8 frames (no pose fits them; a marker set
    shifted as a whole is followed by the free thorax within frames): the filter restarts,
    says it is lost (residuals far above the model's), and once the markers are right again
    it finds them (restarting if need be) and goes on continuously at the model's residual."""
    q_true = free_motion(180, np.radians(197.0))
    rng = np.random.default_rng(11)
    ik = MarkerIK(free_model, IkSettings(rate_hz=RATE_HZ))
    states = []
    for i, q in enumerate(q_true):
        markers = free_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if 90 <= i < 98:
            markers = markers[SHUFFLED]
        states.append(ik.step(markers, i))
    assert ik.restarts >= 1  # lost; found again by the filter itself or by another restart
    assert all(s.diagnostics.residual_m > 0.05 for s in states[93:98])
    assert rotation_steps_deg(states[:90], free_model).max() < 10.0
    assert rotation_steps_deg(states[105:], free_model).max() < 10.0
    before = np.median([s.diagnostics.residual_m for s in states[:90]])
    after = np.median([s.diagnostics.residual_m for s in states[105:]])
    assert after < 1.5 * before < 0.015


def test_a_subject_unlike_the_model_does_not_restart_the_filter(free_model):
    """Every marker 3 cm from where the model puts it (a subject the model does not fit):
    the filter's own residual is 3 cm on every frame, which the former absolute 2 cm rule
    took for a lost filter (a restart every 5 frames). Restarts are judged against the
    residual the model reaches: none here, and the angles stay continuous; markers really
    lost (their labels shuffled for 10 frames) still restart it."""
    q_true = free_motion(420, np.radians(20.0))
    rng = np.random.default_rng(12)
    offsets = rng.normal(size=(13, 3))
    offsets *= 0.03 / np.linalg.norm(offsets, axis=1, keepdims=True)
    ik = MarkerIK(free_model, IkSettings(rate_hz=RATE_HZ))
    states = []
    for i, q in enumerate(q_true[:300]):
        markers = free_model.technical_markers(q) + offsets + rng.normal(0, NOISE_M, (13, 3))
        states.append(ik.step(markers, i))
    residual = np.median([s.diagnostics.residual_m for s in states])
    assert 0.015 < residual < 0.035  # what the model can reach on these markers
    assert ik.restarts == 0
    assert rotation_steps_deg(states, free_model).max() < 10.0
    for i, q in enumerate(q_true[300:], 300):
        markers = free_model.technical_markers(q) + offsets + rng.normal(0, NOISE_M, (13, 3))
        if 330 <= i < 340:
            markers = markers[SHUFFLED]
        ik.step(markers, i)
    assert ik.restarts >= 1


def test_diagnostics_say_what_the_ik_did(right_model):
    """residual_m is the RMS distance of the measured markers from the model's at the output
    pose (computed here by forward kinematics); outliers, holds and refits are flagged on the
    frames they happen and add up to the counters."""
    q_true, _ = motion(200)
    rng = np.random.default_rng(13)
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    styl_r = right_model.names.technical_markers.index("styl_r")
    states = []
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if i == 50:
            markers[12] = markers[9] + 0.01  # a one-frame label swap: an outlier
        if 100 <= i < 110:
            markers[styl_r] = np.nan  # pronation held, then refitted on return
        state = ik.step(markers, i)
        states.append(state)
        if i in (20, 120):
            seen = ~np.isnan(markers[:, 0])
            distance = right_model.technical_markers(state.q)[seen] - markers[seen]
            expected = np.sqrt(np.mean(np.sum(distance**2, axis=1)))
            assert state.diagnostics.residual_m == pytest.approx(expected, rel=1e-9)
    d = [s.diagnostics for s in states]
    assert d[50].outliers >= 1 and sum(x.outliers for x in d) == ik.outliers
    assert [i for i, x in enumerate(d) if x.held_dofs] == list(range(102, 110))
    assert [i for i, x in enumerate(d) if x.refitted] == [110]
    assert sum(x.held_dofs for x in d) == ik.held_frames
    assert ik.counters() == {
        "frames": 200,
        "outliers": ik.outliers,
        "restarts": 0,
        "refits": 1,
        "held_frames": ik.held_frames,
        "at_bound_frames": 0,
    }


def test_a_dof_the_seen_markers_cannot_tell_apart_is_held(right_model):
    """Both ulna markers hidden for 20 frames: the radial styloid alone cannot say how much
    pronation and how much elbow flexion it sees (pronation's identifiability 0 m/rad),
    so pronation is held while the elbow, seen through the styloid, keeps following; the
    angles stay continuous. Compared with the same frames where pronation is observed."""
    q_true, _ = motion(200)
    q_true[:, DOF_NAMES_ARM.index("radius_RotY")] = 0.7  # constant: holding it is right
    rng = np.random.default_rng(9)
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    pronation, elbow = DOF_NAMES_ARM.index("radius_RotY"), DOF_NAMES_ARM.index("ulna_RotZ")
    names = right_model.names.technical_markers
    hidden = [names.index("larm_l"), names.index("styl_u")]
    states = []
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0, NOISE_M, (13, 3))
        if 80 <= i < 100:
            markers[hidden] = np.nan
        states.append(ik.step(markers, i))
    held = [s for s in states[83:100] if s.diagnostics.held_dofs]
    assert len(held) == 17
    assert all(s.q[pronation] == states[82].q[pronation] for s in held)
    errors = np.degrees([abs(states[i].q[elbow] - q_true[i, elbow]) for i in range(83, 100)])
    assert errors.max() < 5.0
    # no flip: every step within what 2 mm noise on the one styloid gives the elbow
    # (measured 5.7 deg; 4.9 when the two frames before the hold were updated rather than
    # predicted: pronation then held 1 deg nearer)
    assert rotation_steps_deg(states[60:], right_model).max() < 7.0
    assert all(not s.diagnostics.held_dofs for s in states[60:80])  # all markers: none held


def forearm_hidden_run(model, offsets_m, settings):
    """The motion with humeral rotation constant, markers `offsets_m` (13, 3) from the
    model's (a subject unlike the model) plus noise, the forearm hidden on frames 80-109:
    (humeral rotation error deg, held DoFs) per frame."""
    axial = DOF_NAMES_ARM.index("humerus_RotY")
    q_true, _ = motion(200)
    q_true[:, axial] = q_true[0, axial]
    rng = np.random.default_rng(12)
    ik = MarkerIK(model, settings)
    errors, held = [], []
    for i, q in enumerate(q_true):
        markers = model.technical_markers(q) + offsets_m + rng.normal(0, NOISE_M, (13, 3))
        if 80 <= i < 110:
            markers[list(FOREARM)] = np.nan
        state = ik.step(markers, i)
        errors.append(np.degrees(state.q[axial] - q[axial]))
        held.append(state.diagnostics.held_dofs)
    return np.array(errors), np.array(held)


def test_a_dof_the_models_misfit_would_turn_is_held(right_model):
    """The forearm hidden: the arm's markers alone see humeral rotation at 1.5 cm/rad, 0.42
    of what the forearm's add. On a subject ~14 mm per marker unlike the model the misfit
    turned it by 34 deg within the occlusion (the former rule, `observable_share` 0); now
    it is held with elbow and pronation. On markers the model fits, it is not held (its
    estimate from the arm's markers stays within a few degrees: the refit test above)."""
    offsets = np.random.default_rng(11).normal(0, 0.008, (13, 3))
    settings = IkSettings(rate_hz=RATE_HZ)
    errors, held = forearm_hidden_run(right_model, offsets, settings)
    drift = np.abs(errors[82:110] - errors[81])
    assert (held[82:110] == 3).all() and drift.max() < 1e-9
    former = IkSettings(rate_hz=RATE_HZ, observable_share=0.0)
    errors, former_held = forearm_hidden_run(right_model, offsets, former)
    assert (former_held[82:110] == 2).all() and np.abs(errors[82:110] - errors[81]).max() > 20
    _, fitting_held = forearm_hidden_run(right_model, np.zeros((13, 3)), settings)
    assert (fitting_held[82:110] == 2).all()


def test_fit_pose_stays_within_the_joint_ranges(right_model):
    """Markers of a pose with the elbow hyperextended 40 deg (outside [-5, 145] deg): the
    bounded fit puts the elbow on its bound and fits the rest; unbounded, it follows."""
    from biomech_pipeline.kinematics import fit_pose

    elbow = DOF_NAMES_ARM.index("ulna_RotZ")
    q = np.array(REFERENCE_POSE_ARM)
    q[elbow] = np.radians(-40.0)
    markers = right_model.technical_markers(q)
    start = np.array(REFERENCE_POSE_ARM)
    start[elbow] = 0.0  # the elbow extended, between the two poses
    bounded = fit_pose(right_model, markers, start)
    assert np.degrees(bounded[elbow]) == pytest.approx(-5.0, abs=0.01)
    assert (bounded >= right_model.q_lower).all() and (bounded <= right_model.q_upper).all()
    free = fit_pose(right_model, markers, start, within_ranges=False)
    assert np.degrees(free[elbow]) == pytest.approx(-40.0, abs=0.1)


def test_the_ik_output_stays_on_a_bound_and_the_rest_still_converges(right_model):
    """Markers that carry the elbow from 20 deg of flexion to 30 deg of hyperextension
    (range [-5, 145] deg) while the shoulder moves: the output's elbow stops on its bound
    with no velocity away from the box, the other DoFs converge to the best fit within
    the ranges (bounded least squares on the same markers: the shoulder takes up part of
    what the elbow cannot), the residual is the output pose's own, and every DoF-frame on
    a bound is counted."""
    from biomech_pipeline.kinematics import fit_pose

    elbow = DOF_NAMES_ARM.index("ulna_RotZ")
    flexion = DOF_NAMES_ARM.index("humerus_RotZ")
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    truth, states = [], []
    for i, angle in enumerate(np.radians(np.linspace(20.0, -30.0, 90))):
        q = np.array(REFERENCE_POSE_ARM)
        q[elbow] = angle
        q[flexion] += 0.3 * np.sin(i / 15)  # the shoulder keeps moving
        truth.append(q)
        states.append(ik.step(right_model.technical_markers(q), i))
    lower = right_model.q_lower[elbow]
    assert all(
        (s.q >= right_model.q_lower).all() and (s.q <= right_model.q_upper).all() for s in states
    )
    past = [k for k, q in enumerate(truth) if q[elbow] < lower - np.radians(3.0)]
    assert past and all(states[k].q[elbow] == lower for k in past)
    assert all(states[k].qdot[elbow] >= 0.0 and states[k].qddot[elbow] >= 0.0 for k in past)
    late = past[len(past) // 2 :]  # the filter has settled on the bounded optimum
    best = {
        k: fit_pose(right_model, right_model.technical_markers(truth[k]), truth[k]) for k in late
    }
    assert max(abs(states[k].q - best[k]).max() for k in late) < np.radians(1.0)
    assert max(abs(best[k][flexion] - truth[k][flexion]) for k in late) > np.radians(2.0)
    k = past[-1]
    distance = right_model.technical_markers(states[k].q) - right_model.technical_markers(truth[k])
    assert states[k].diagnostics.residual_m == pytest.approx(
        np.sqrt(np.mean(np.sum(distance**2, axis=1))), rel=1e-9
    )
    counted = [s.diagnostics.at_bound_dofs for s in states]
    on_bound = [
        int(((s.q == right_model.q_lower) | (s.q == right_model.q_upper)).sum()) for s in states
    ]
    assert counted[0] == 0 and counted == on_bound and all(counted[k] >= 1 for k in past)
    assert ik.counters()["at_bound_frames"] == sum(counted)


@pytest.mark.parametrize("offset_m", [0.055, 0.15])
def test_a_marker_the_model_never_fits_is_reported_not_refused_frame_after_frame(
    right_model, offset_m
):
    """The lateral forearm marker measured `offset_m` from where the model carries it on
    every frame (a mapping onto another landmark), 2 mm noise: it is not an outlier frame
    after frame (refusing and retaking a marker near the outlier distance moved the pose
    at each change), the angles stay continuous, and the summary names the marker with
    its mean distance."""
    from biomech_pipeline.kinematics import ik_summary, ik_summary_text

    q_true, _ = motion(300)
    rng = np.random.default_rng(8)
    names = right_model.names.technical_markers
    moved = names.index("larm_l")
    ik = MarkerIK(right_model, IkSettings(rate_hz=RATE_HZ))
    states = []
    for i, q in enumerate(q_true):
        markers = right_model.technical_markers(q) + rng.normal(0.0, NOISE_M, (13, 3))
        markers[moved] += [0.0, offset_m, 0.0]
        states.append(ik.step(markers, i))
    assert ik.outliers <= 3 and ik.restarts == 0
    assert rotation_steps_deg(states, right_model).max() < 10.0
    misfit = ik.marker_misfit_m()
    assert misfit["larm_l"] > 0.5 * offset_m
    assert max(v for k, v in misfit.items() if k != "larm_l") < 0.5 * misfit["larm_l"]
    summary = ik_summary(ik.counters(), [s.diagnostics.residual_m for s in states], misfit)
    assert list(summary["unfitted"]) == (["larm_l"] if misfit["larm_l"] > 0.05 else [])
    if summary["unfitted"]:
        assert f"larm_l {misfit['larm_l'] * 1e3:.0f} mm" in ik_summary_text(summary)


def test_a_runs_residual_statistics_take_bounded_memory_and_match_the_exact_ones():
    """Residuals of a long run in a histogram of 0.1 mm bins: its median and p95 are
    numpy's within a bin, whatever the number of frames (its size does not grow), NaN
    frames are left out, and beyond 1 m counts in the last bin."""
    from biomech_pipeline.kinematics import ResidualHistogram, ik_summary

    rng = np.random.default_rng(2)
    residuals = np.abs(rng.normal(0.03, 0.01, 50_000))
    histogram = ResidualHistogram()
    size = histogram.counts.nbytes
    for r in [*residuals, float("nan"), 3.0]:
        histogram.add(float(r))
    assert histogram.counts.nbytes == size and histogram.counts[-1] == 1
    summary = ik_summary({"restarts": 0}, histogram)
    exact = ik_summary({"restarts": 0}, [*residuals.tolist(), float("nan"), 3.0])
    assert summary["residual_median_mm"] == pytest.approx(exact["residual_median_mm"], abs=0.1)
    assert summary["residual_p95_mm"] == pytest.approx(exact["residual_p95_mm"], abs=0.1)
    assert np.isnan(ResidualHistogram().percentile_mm(50.0))
