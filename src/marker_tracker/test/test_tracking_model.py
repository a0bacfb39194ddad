"""The articulated tracking model: construction, forward kinematics, EKF with hidden markers."""

from dataclasses import replace

import numpy as np
import pytest

from marker_tracker.tracking_model import (
    DEFAULT_SEGMENTS,
    JointCalibration,
    SegmentSpec,
    TrackingModel,
    TrackingModelError,
    TrackingModelSettings,
)

# A plausible first frame (camera optical frame, m): trunk ~1 m in front of the camera.
FIRST_FRAME = {
    "xiph": (0.12, -0.08, 1.08),
    "ster": (0.12, -0.24, 1.03),
    "clavsc": (0.09, -0.25, 1.01),
    "M1": (-0.05, -0.27, 1.02),
    "M2": (-0.07, -0.25, 1.05),
    "M3": (-0.04, -0.26, 1.07),
    "clavac": (-0.03, -0.27, 1.00),
    "delt": (-0.08, -0.20, 0.98),
    "arm_l": (-0.10, -0.10, 0.96),
    "epic_l": (-0.10, 0.00, 0.94),
    "larm_l": (-0.05, 0.05, 0.85),
    "styl_r": (0.02, 0.08, 0.75),
    "styl_u": (0.03, 0.10, 0.77),
}


def first_frame(settings):
    return np.array([FIRST_FRAME[n] for n in settings.marker_names])


@pytest.fixture(scope="module")
def settings():
    return TrackingModelSettings()


def test_zero_pose_reproduces_the_build_frame(settings):
    model = TrackingModel(settings, first_frame(settings))
    assert model.nq == 6 + 3 + 3 + 3
    np.testing.assert_allclose(model.markers(np.zeros(model.nq)), first_frame(settings), atol=1e-9)


def test_joints_sit_on_the_configured_markers(settings):
    model = TrackingModel(settings, first_frame(settings))
    q = np.zeros(model.nq)
    q[-3:] = (0.4, -0.3, 0.2)  # turn the forearm only
    moved = model.markers(q)
    names = settings.marker_names
    forearm = [names.index(m) for m in ("larm_l", "styl_r", "styl_u")]
    others = [i for i in range(len(names)) if i not in forearm]
    np.testing.assert_allclose(moved[others], first_frame(settings)[others], atol=1e-12)
    pivot = np.array(FIRST_FRAME["epic_l"])
    for i in forearm:  # rotation about epic_l keeps distances to it
        assert np.linalg.norm(moved[i] - pivot) == pytest.approx(
            np.linalg.norm(first_frame(settings)[i] - pivot), abs=1e-12
        )


def test_ekf_places_a_hidden_marker_from_its_segment(settings):
    """Markers by FK of a known smooth q(t); styl_u hidden throughout: the EKF puts it
    within 2 mm once converged (its segment keeps two measured markers and the joint)."""
    model = TrackingModel(settings, first_frame(settings))
    truth_model = TrackingModel(settings, first_frame(settings))
    hidden = settings.marker_names.index("styl_u")
    t = np.arange(180) / 60.0
    amplitude = np.array(
        [0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1, 0.3, 0.2, 0.2, 0.6, 0.3, 0.3]
    )
    errors = []
    for k, tk in enumerate(t):
        q = amplitude * np.sin(2 * np.pi * 0.5 * tk + np.arange(model.nq))
        q -= amplitude * np.sin(np.arange(model.nq))  # start at q = 0
        truth = truth_model.markers(q)
        measured = truth.copy()
        measured[hidden] = np.nan
        estimate, updated = model.step(measured)
        assert updated
        if k >= 30:
            errors.append(np.linalg.norm(estimate[hidden] - truth[hidden]))
    assert np.max(errors) < 0.002, np.max(errors)


def test_too_few_markers_only_predict(settings):
    model = TrackingModel(settings, first_frame(settings))
    measured = np.full((len(settings.marker_names), 3), np.nan)
    measured[:3] = first_frame(settings)[:3]
    _, updated = model.step(measured)
    assert not updated


def test_restart_fits_the_measured_markers(settings):
    model = TrackingModel(settings, first_frame(settings))
    shifted = first_frame(settings) + np.array([0.05, -0.02, 0.03])  # the whole body moved
    model.restart(shifted)
    np.testing.assert_allclose(model.markers(), shifted, atol=1e-3)


@pytest.mark.parametrize(
    ("segments", "match"),
    [
        ((DEFAULT_SEGMENTS[1], DEFAULT_SEGMENTS[0]), "the first segment must be the only root"),
        ((DEFAULT_SEGMENTS[0], SegmentSpec("arm", ("delt",), "shoulder")), "must be defined"),
        ((DEFAULT_SEGMENTS[0], SegmentSpec("arm", ("xiph",), "thorax")), "on several segments"),
    ],
)
def test_bad_segment_lists(segments, match):
    with pytest.raises(TrackingModelError, match=match):
        TrackingModelSettings(segments=segments)


def test_bad_axes_and_joints():
    with pytest.raises(TrackingModelError, match="distinct axes"):
        SegmentSpec("arm", ("delt",), "thorax", rotations="xxz")
    settings = TrackingModelSettings(
        segments=(DEFAULT_SEGMENTS[0], SegmentSpec("arm", ("delt",), "thorax", joint_at="delt"))
    )
    positions = np.array([FIRST_FRAME[n] for n in settings.marker_names])
    with pytest.raises(TrackingModelError, match="not a marker of an ancestor"):
        TrackingModel(settings, positions)
    with pytest.raises(TrackingModelError, match="finite positions"):
        TrackingModel(settings, np.full_like(positions, np.nan))


# The subject's true joint centres, off the skin markers like real ones: the SC joint
# behind the SC marker, the glenohumeral centre ~4 cm below the acromion marker, the
# elbow centre ~2 cm medial of the lateral epicondyle marker (camera frame, m).
TRUE_CENTRES = {
    "shoulder": np.add(FIRST_FRAME["clavsc"], (0.0, 0.0, 0.02)),
    "arm": np.add(FIRST_FRAME["clavac"], (-0.01, 0.04, 0.01)),
    "forearm": np.add(FIRST_FRAME["epic_l"], (0.02, 0.0, 0.005)),
}
AMPLITUDE = np.array(
    [0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.1, 0.1, 0.1, 0.5, 0.4, 0.4, 0.8, 0.4, 0.4]
)


def moving(nq, frames, rate_hz=60.0):
    """q(t) for `frames` frames: every DoF a sine of its own phase, q(0) = 0."""
    t = np.arange(frames)[:, None] / rate_hz
    phases = np.arange(nq)
    return AMPLITUDE * (np.sin(2 * np.pi * 0.7 * t + phases) - np.sin(phases))


def test_calibration_finds_joint_centres_off_the_markers(settings):
    """Markers of a subject whose joints are not on the markers, 1 mm noise, 90 frames:
    the arm and forearm joints, which turn by 0.4-0.8 rad, are found within 6 mm (the
    marker-based ones are 2-4 cm off); the shoulder turns by 0.1 rad only, which with 1 mm
    noise reveals its centre to about a centimetre: the prior holds it, no worse than the
    marker."""
    truth = TrackingModel(settings, first_frame(settings), joint_centres_m=TRUE_CENTRES)
    rng = np.random.default_rng(1)
    calibration = JointCalibration(settings, first_frame(settings))
    for q in moving(truth.nq, 90):
        calibration.add(truth.markers(q) + rng.normal(0.0, 0.001, (len(truth.names), 3)))
    assert (calibration.frames_used == 90).all()
    centres = calibration.centres()
    for name in ("arm", "forearm"):
        error = np.linalg.norm(centres[name] - TRUE_CENTRES[name])
        assert error < 0.006, (name, error)
        assert np.linalg.norm(calibration.priors[name] - TRUE_CENTRES[name]) > 0.015
    prior_error = np.linalg.norm(calibration.priors["shoulder"] - TRUE_CENTRES["shoulder"])
    assert np.linalg.norm(centres["shoulder"] - TRUE_CENTRES["shoulder"]) <= prior_error


def test_the_model_recentres_itself_and_then_places_hidden_markers_better(settings):
    """The same subject through the EKF, styl_u hidden after calibration: the calibrated
    model places it closer to the truth than one with joints on the markers."""
    truth = TrackingModel(settings, first_frame(settings), joint_centres_m=TRUE_CENTRES)
    hidden = settings.marker_names.index("styl_u")
    errors = {}
    for frames in (0, 90):
        model = TrackingModel(replace(settings, calibration_frames=frames), first_frame(settings))
        found = []
        for k, q in enumerate(moving(truth.nq, 240)):
            measured = truth.markers(q)
            if k >= 120:
                measured[hidden] = np.nan
            estimate, _ = model.step(measured)
            if k >= 150:
                found.append(np.linalg.norm(estimate[hidden] - truth.markers(q)[hidden]))
        assert model.calibrated == (frames > 0)
        errors[frames] = np.sqrt(np.mean(np.square(found)))
    assert errors[90] < 0.004 < errors[0], errors


def test_a_hidden_segment_is_held_instead_of_carried_away(settings):
    """The forearm speeds up to 2 rad/s, then all its markers vanish for a second while
    nothing else moves: held, its markers stay within 5 mm of where they were last seen
    (measured < 1 mm); the EKF alone, on the same input, carries them 19-38 cm away
    (measured)."""
    model = TrackingModel(replace(settings, calibration_frames=0), first_frame(settings))
    forearm = [settings.marker_names.index(m) for m in ("larm_l", "styl_r", "styl_u")]
    q = np.zeros(model.nq)
    for k in range(30):
        q[-3] = 0.5 * (k / 30) ** 2
        model.step(model.markers(q))
    last_seen = model.markers(q)[forearm]
    for _ in range(60):
        measured = model.markers(q)
        measured[forearm] = np.nan
        estimate, updated = model.step(measured)
        assert updated
    drift = np.linalg.norm(estimate[forearm] - last_seen, axis=1)
    assert drift.max() < 0.005, drift


def test_forward_kinematics_matches_biorbd_marker_by_marker(settings):
    model = TrackingModel(settings, first_frame(settings), joint_centres_m=TRUE_CENTRES)
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, model.nq)
        expected = np.array([m.to_array() for m in model.biorbd.markers(q)])
        np.testing.assert_allclose(model.markers(q), expected, atol=1e-12)


def test_the_model_is_assembled_from_frames_that_each_show_some_segments(settings):
    """Frames of a moving arm (FK of a model built on FIRST_FRAME, at poses turned up to
    ~0.6 rad per joint) where every frame hides a marker: no frame shows all 13, but each
    segment is whole in one of them. The assembly waits until the last segment has been
    seen, then gives a configuration whose model reproduces every pose of the motion,
    hidden markers included, within 1e-6 m (the generating model's kinematics, found
    again), and a filter started from the last frame sits on its measured markers."""
    from marker_tracker.tracking_model import ReferenceAssembly

    truth_model = TrackingModel(settings, first_frame(settings))
    names = settings.marker_names
    rng = np.random.default_rng(5)
    poses = [rng.uniform(-0.6, 0.6, truth_model.nq) for _ in range(4)]
    # every frame hides a marker: the forearm is whole only in the last one, where the
    # thorax is not; the other segments come from the first frame, in another pose
    hidden = ["styl_u", "styl_r", "epic_l", "xiph"]
    assembly = ReferenceAssembly(settings)
    results = []
    for q, name in zip(poses, hidden, strict=True):
        measured = truth_model.markers(q)
        measured[names.index(name)] = np.nan
        results.append(assembly.add(measured))
    assert [r is None for r in results] == [True, True, True, False]
    assert assembly.missing == []
    model = TrackingModel(settings, results[-1])
    for q in [*poses, rng.uniform(-0.6, 0.6, truth_model.nq)]:
        truth = truth_model.markers(q)
        _, fitted = model.fit(truth, iterations=100)
        np.testing.assert_allclose(fitted, truth, atol=1e-6)
    measured = truth_model.markers(poses[-1])  # the frame it completed on, xiph hidden
    measured[names.index("xiph")] = np.nan  # (and undetermined: two thorax markers left)
    model.restart(measured)
    seen = np.isfinite(measured).all(axis=1)
    np.testing.assert_allclose(model.markers()[seen], measured[seen], atol=1e-5)


def test_an_assembly_waits_for_a_segment_with_its_joint_marker(settings):
    """A forearm seen whole but never with the epicondyle it turns about cannot be placed:
    the assembly says which segment it still waits for."""
    from marker_tracker.tracking_model import ReferenceAssembly

    names = settings.marker_names
    assembly = ReferenceAssembly(settings)
    frame = first_frame(settings)
    frame[names.index("epic_l")] = np.nan
    assert assembly.add(frame) is None
    assert assembly.missing == ["arm", "forearm"]
