"""The marker tracker on synthetic sessions, against their ground truth.

Scope: the thorax, shoulder and deltoid markers must be tracked within the
noise model, with and without the 3D tracking model; the elbow and forearm
markers, which the forearm and hand hide for part of every cycle, by their
availability and swaps (rigid groups), and the model's estimates of hidden
markers by a model-error bound.
"""

from dataclasses import replace

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.config import TrackerConfig, TrackingSettings
from marker_tracker.depth import DEPTH_EDGE_M
from marker_tracker.tracker import MarkerTracker, TrackingError
from marker_tracker.tracking_model import TrackingModelSettings
from rgbd_camera.frames import MARKER_DETECTED, RgbdFrame
from rgbd_camera.typestore import rgbd_typestore

UPPER = ("xiph", "ster", "clavsc", "M1", "M2", "M3", "clavac", "delt")
# Bounds from the noise model: depth SD 1 mm (easy) / 2 mm (hard) at 1 m, the
# median over the valid pixels of a ~7x7 px marker, 1 mm quantization; 2D
# centroids of 7-9 px squares with color noise: a few tenths of a pixel.
BOUNDS = {
    "easy": {"rmse_3d_mm": 2.0, "p95_2d_px": 1.0, "availability": 0.85},
    "hard": {"rmse_3d_mm": 3.0, "p95_2d_px": 1.5, "availability": 0.8},
}


# the paper's 3D correction: model reprojections seed the 2D filters, both model gatings
PAPER_TRACKING = TrackingSettings(
    model_reject_px=12.0, model_gate_px=15.0, model_seeds_filters=True
)


@pytest.fixture(scope="module", params=["easy", "hard", "easy_with_model", "easy_with_paper_model"])
def tracked(request, tmp_path_factory):
    preset = request.param.split("_")[0]
    out = tmp_path_factory.mktemp(f"track_{request.param}")
    write_session(
        out,
        SessionSettings(duration_s=2.0, preset=preset, seed=7, camera_topics=False),
        progress=False,
    )
    frames, truth = read_tracking_inputs(out)
    config = TrackerConfig.load(out / "tracker.yaml")
    if request.param.endswith("model"):
        config = replace(config, tracking_model=TrackingModelSettings())
    if request.param.endswith("paper_model"):
        config = replace(config, tracking=PAPER_TRACKING)
    content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]
    tracker = MarkerTracker(config, frames[0].intrinsics)
    tracker.label(frames[start], content["markers"])
    results = [(tracker.step(frame)[0], truth[frame.frame_number]) for frame in frames[start + 1 :]]
    return preset, tracker, results


def nearest_visible(truth, order, pixel):
    """Index (tracked order) of the visible true marker nearest to a pixel: a hidden
    marker has no blob to be swapped onto."""
    distances = np.linalg.norm(truth.pixels[order] - pixel, axis=1)
    return int(np.argmin(np.where(truth.status[order] == MARKER_DETECTED, distances, np.inf)))


def upper_errors(tracker, results):
    columns = [tracker.names.index(n) for n in UPPER]
    pixel_errors, point_errors, seen, detected, swaps = [], [], 0, 0, 0
    for markers, truth in results:
        order = [truth.names.index(n) for n in markers.names]
        true_pixels, true_points = truth.pixels[order], truth.positions_m[order]
        for i in columns:
            if truth.status[order[i]] != MARKER_DETECTED:
                continue
            seen += 1
            if markers.status[i] != MARKER_DETECTED:
                continue
            detected += 1
            swaps += int(nearest_visible(truth, order, markers.pixels[i]) != i)
            pixel_errors.append(np.linalg.norm(true_pixels[i] - markers.pixels[i]))
            if not np.isnan(markers.positions_m[i]).any():
                point_errors.append(markers.positions_m[i] - true_points[i])
    return np.array(pixel_errors), np.array(point_errors), detected / seen, swaps


def test_upper_markers_within_the_noise_model(tracked):
    preset, tracker, results = tracked
    pixel_errors, point_errors, availability, swaps = upper_errors(tracker, results)
    bounds = BOUNDS[preset]
    assert swaps == 0
    assert availability >= bounds["availability"]
    assert np.percentile(pixel_errors, 95) < bounds["p95_2d_px"]
    rmse = 1000 * np.sqrt(np.mean(np.sum(point_errors**2, axis=1)))
    assert rmse < bounds["rmse_3d_mm"], rmse


def test_every_marker_has_a_status_and_nan_only_when_unknown(tracked):
    _, tracker, results = tracked
    for markers, _ in results:
        assert set(np.unique(markers.status)) <= {0, 1, 2, 3}
        lost = markers.status == 0
        assert np.isnan(markers.pixels[lost]).all()
        assert len(markers.names) == len(tracker.names)


def test_bad_frames_do_not_crash_the_tracker(tracked):
    _, tracker, results = tracked
    frame = results[-1][0]
    intrinsics = tracker.intrinsics
    black = RgbdFrame(
        frame.stamp_ns + 1,
        frame.frame_number + 1,
        np.zeros((480, 848, 3), np.uint8),
        np.zeros((480, 848), np.uint16),
        0.001,
        intrinsics,
    )
    markers, _ = tracker.step(black)  # nothing visible, no depth
    assert (markers.status != MARKER_DETECTED).all()
    assert np.isnan(markers.positions_m).all()


def test_the_tracking_model_is_built_from_the_labelled_frame(tracked):
    _, tracker, results = tracked
    if tracker.config.tracking_model is None:
        assert tracker.model is None
        return
    assert tracker.model is not None  # the labelled frame shows every marker
    assert any((markers.status == 3).any() for markers, _ in results)  # model-placed markers


def test_tracker_refuses_unlabelled_use_and_incomplete_labels(tracked):
    _, tracker, _ = tracked
    fresh = MarkerTracker(tracker.config, tracker.intrinsics)
    frame = RgbdFrame(
        0,
        0,
        np.zeros((480, 848, 3), np.uint8),
        np.zeros((480, 848), np.uint16),
        0.001,
        tracker.intrinsics,
    )
    with pytest.raises(TrackingError, match="no labels yet"):
        fresh.step(frame)
    with pytest.raises(TrackingError, match=r"labels miss markers \['ster'"):
        fresh.label(frame, {"xiph": (0.0, 0.0)})


def test_offline_tool_writes_markers_the_analysis_can_use(tmp_path, capsys):
    from biomech_pipeline.commands import analyze
    from marker_tracker.commands import track
    from rgbd_camera import conversions as conv

    out = tmp_path / "session"
    write_session(
        out,
        SessionSettings(duration_s=1.0, preset="easy", seed=2, camera_topics=False),
        progress=False,
    )
    tracked = tmp_path / "tracked"
    arguments = [
        str(out / "session"),
        "--config",
        str(out / "tracker.yaml"),
        "--labels",
        str(out / "labels.yaml"),
        "--out",
        str(tracked),
        "--quiet",
    ]
    code = track.main(arguments)
    assert code == 0
    with AnyReader([tracked], default_typestore=rgbd_typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    start = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))["frame_number"]
    tracked_frames = 60 - start - 1  # frames after the labelled one
    assert counts == {"/markers": tracked_frames, "/tracker/timing": tracked_frames}
    # the summary's shares are those of the written markers
    with AnyReader([tracked], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == "/markers"]
        messages = reader.messages(connections=connections)
        statuses = np.concatenate(
            [
                conv.markers_from_msg(reader.deserialize(raw, c.msgtype)).status
                for c, _, raw in messages
            ]
        )
    detected = 100 * np.mean(statuses == MARKER_DETECTED)
    assert f"markers: {detected:.1f} % detected" in capsys.readouterr().out
    results = tmp_path / "analysis"
    assert (
        analyze.main(
            [str(tracked), "--out", str(results), "--mapping", str(out / "mapping.yaml"), "--quiet"]
        )
        == 0
    )
    assert (results / "q.csv").exists()


def test_offline_tool_errors(tmp_path, capsys):
    from marker_tracker.commands import track

    assert (
        track.main(
            [
                str(tmp_path),
                "--config",
                str(tmp_path / "none.yaml"),
                "--labels",
                str(tmp_path / "l.yaml"),
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    assert "cannot read tracker configuration" in capsys.readouterr().err


FOREARM = ("epic_l", "larm_l", "styl_r", "styl_u")


def forearm_counts(tracker, results):
    """(availability, swaps) of the elbow and forearm markers while they are visible."""
    columns = [tracker.names.index(n) for n in FOREARM]
    seen = detected = swaps = 0
    for markers, truth in results:
        order = [truth.names.index(n) for n in markers.names]
        for i in columns:
            if truth.status[order[i]] != MARKER_DETECTED:
                continue
            seen += 1
            if markers.status[i] != MARKER_DETECTED:
                continue
            if nearest_visible(truth, order, markers.pixels[i]) == i:
                detected += 1
            else:
                swaps += 1
    return detected / seen, swaps


@pytest.fixture(scope="module")
def easy_session(tmp_path_factory):
    out = tmp_path_factory.mktemp("rigid")
    write_session(
        out,
        SessionSettings(duration_s=4.0, preset="easy", seed=7, camera_topics=False),
        progress=False,
    )
    return out, read_tracking_inputs(out)


def track(out, frames, truth, config):
    content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]
    tracker = MarkerTracker(config, frames[0].intrinsics)
    tracker.label(frames[start], content["markers"])
    return tracker, [(tracker.step(f)[0], truth[f.frame_number]) for f in frames[start + 1 :]]


def test_rigid_groups_recover_the_forearm_markers_with_fewer_swaps(easy_session):
    """The rigid-group check, confirmation and re-acquisition against the same tracker
    without them: forearm availability must at least double, with no swap at all (measured:
    0.26/0.20/0.19/0.09 and 61 swaps without, 0.92/0.96/0.92/0.98 and 0 with)."""
    out, (frames, truth) = easy_session
    config = TrackerConfig.load(out / "tracker.yaml")
    assert config.rigid_groups  # the session's configuration has the four segments
    with_groups, results = track(out, frames, truth, config)
    without, plain = track(out, frames, truth, replace(config, rigid_groups=()))
    availability, swaps = forearm_counts(with_groups, results)
    plain_availability, plain_swaps = forearm_counts(without, plain)
    assert availability >= max(2 * plain_availability, 0.5), (availability, plain_availability)
    assert swaps == 0 < plain_swaps, (swaps, plain_swaps)
    assert with_groups.reacquired > 0
    _, _, upper_availability, upper_swaps = upper_errors(with_groups, results)
    assert upper_swaps == 0 and upper_availability >= BOUNDS["easy"]["availability"]


def test_rgb8_frames_track_like_their_bgr8_twins(easy_session):
    """realsense2_camera publishes rgb8 by default: the same images in rgb8 order must give
    the same markers (detection converts to OpenCV's bgr order first)."""
    out, (frames, truth) = easy_session
    config = TrackerConfig.load(out / "tracker.yaml")
    twins = [replace(f, color=f.color[..., ::-1].copy(), color_encoding="rgb8") for f in frames]
    _, bgr = track(out, frames, truth, config)
    _, rgb = track(out, twins, truth, config)
    assert bgr
    for (a, _), (b, _) in zip(bgr, rgb, strict=True):
        np.testing.assert_array_equal(a.status, b.status)
        np.testing.assert_allclose(a.pixels, b.pixels, atol=1e-9)


def test_the_3d_model_places_hidden_markers_without_costing_detections(easy_session):
    """With the articulated model (calibrated joint centres, no model gatings): the
    detections are those of the tracker without it (same forearm availability, no swap)
    and hidden markers of a segment with two detected markers get the model's estimate,
    flagged MODEL_CORRECTED. Their 3D error is a model error, not a noise one: measured
    8-20 mm RMS per marker, 15 mm overall, on this session (skin markers on a
    four-segment ball-joint model, the radial styloid turning with pronation on a rigid
    forearm); bounded here at 25 mm RMS, and every estimate within 8 cm (twice the
    rigid-group tolerance from each detected group member, plus the model's own error)."""
    out, (frames, truth) = easy_session
    config = TrackerConfig.load(out / "tracker.yaml")
    modelled = replace(config, tracking_model=TrackingModelSettings())
    with_model, results = track(out, frames, truth, modelled)
    without, plain = track(out, frames, truth, config)
    assert with_model.model is not None and with_model.model.calibrated
    availability, swaps = forearm_counts(with_model, results)
    plain_availability, _ = forearm_counts(without, plain)
    assert swaps == 0
    assert availability >= plain_availability - 0.02, (availability, plain_availability)
    errors = []
    for markers, true in results:
        order = [true.names.index(n) for n in markers.names]
        placed = np.flatnonzero(markers.status == 3)
        errors += list(
            np.linalg.norm(markers.positions_m[placed] - true.positions_m[order][placed], axis=1)
        )
        assert np.isfinite(markers.pixels[placed]).all()
    assert len(errors) > 50
    assert np.sqrt(np.mean(np.square(errors))) < 0.025, np.sqrt(np.mean(np.square(errors)))
    assert max(errors) < 0.08, max(errors)


def test_functional_joint_centres_fit_the_true_markers_better(easy_session):
    """The model's own error, free of tracking: fitted to the session's true markers
    (every frame, least squares), the model with joints on the markers misses the arm and
    shoulder markers by up to 4-7 mm RMS (measured); with joint centres calibrated on the
    first 90 true frames, by at most 1.5 mm (measured <= 1.3)."""
    from marker_tracker.tracking_model import JointCalibration, TrackingModel

    out, (frames, truth) = easy_session
    start = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))["frame_number"]
    settings = TrackingModelSettings(calibration_frames=0)
    series = []
    for frame in frames[start:]:
        true = truth[frame.frame_number]
        series.append(true.positions_m[[true.names.index(n) for n in settings.marker_names]])
    calibration = JointCalibration(settings, series[0])
    for points in series[:90]:
        calibration.add(points)
    rms = {}
    for label, centres in (("markers", None), ("functional", calibration.centres())):
        model = TrackingModel(settings, series[0], joint_centres_m=centres)
        errors = []
        for k, points in enumerate(series):
            model.restart(points)  # the least-squares pose, from the previous frame's
            if k >= 90:  # frames the calibration has not seen
                errors.append(np.linalg.norm(model.markers() - points, axis=1))
        rms[label] = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms["functional"].max() < 0.0015, rms["functional"]
    assert rms["markers"].max() > 0.004, rms["markers"]


def test_markers_are_found_again_within_frames_of_reappearing(easy_session):
    """Every occlusion of a marker ends with its correct detection (nearest visible true
    marker), measured from the frame its true marker is visible again (the report's
    `recovery_frames`): median 0, at most 4 frames on this session (measured; 4-7 on 8 s
    sessions, easy and hard). A marker unseen for 3 or more frames waits for a witness of
    its rigid group, and a blob partly covered as it comes back fails the shape filters for
    a frame or two; bounded at a median of 1 and 10 frames (1/6 s), none unrecovered."""
    from types import SimpleNamespace

    from biomech_pipeline.validation.metrics import recovery_frames

    out, (frames, truth) = easy_session
    _, results = track(out, frames, truth, TrackerConfig.load(out / "tracker.yaml"))
    markers = {m.frame_number: (m.stamp_ns, m) for m, _ in results}
    recovery = recovery_frames(SimpleNamespace(markers=markers, truth_markers=truth))
    assert recovery.episodes >= 10  # the forearm and hand hide markers every cycle
    assert recovery.unrecovered == 0
    assert recovery.median <= 1 and recovery.max <= 10, recovery


def track_with_steps(session, largest_step: int, seed: int) -> dict[str, float]:
    """The session tracked from its labels with each step advancing 1 to `largest_step`
    frames at random: steps, label swaps (visible DETECTED markers nearer another visible
    marker), positions more than 3 cm from the truth, visible markers on their own blob
    per visible marker."""
    out, (frames, truth) = session
    config = TrackerConfig.load(out / "tracker.yaml")
    content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]
    rng = np.random.default_rng(seed)
    tracker = MarkerTracker(config, frames[0].intrinsics)
    tracker.label(frames[start], content["markers"])
    index, steps, swaps, far, on_own, visible = start, 0, 0, 0, 0, 0
    while (index := index + int(rng.integers(1, largest_step + 1))) < len(frames):
        markers, _ = tracker.step(frames[index])
        true = truth[frames[index].frame_number]
        order = [true.names.index(n) for n in markers.names]
        seen = true.status[order] == MARKER_DETECTED
        visible += int(seen.sum())
        steps += 1
        for i in np.flatnonzero(seen & (markers.status == MARKER_DETECTED)):
            own = nearest_visible(true, order, markers.pixels[i]) == i
            on_own, swaps = on_own + int(own), swaps + int(not own)
        off = np.linalg.norm(markers.positions_m - true.positions_m[order], axis=1)
        far += int((off > 0.03).sum())  # NaN (no position) is never off
    share = steps / (len(frames) - start)
    return {"steps": share, "swaps": swaps, "far": far, "measured": on_own / visible}


def test_frames_dropped_at_random_cost_no_identity(easy_session):
    """A loaded tracker node skips to the newest frame: it sees the session with gaps.
    Three patterns of steps of 1 to 3 frames (a third of the frames or more dropped):
    no visible DETECTED marker nearer another visible marker, and the visible markers
    on their own blobs as often as without gaps (measured: 0 swaps, 0.982-0.985, as
    every frame gives 0.986; the former nearest-claim rule and counts per step instead
    of per frame: 55, 90 and 3 swaps, availability 0.71-0.98)."""
    for seed in range(3):
        run = track_with_steps(easy_session, 3, seed)
        assert run["steps"] < 0.6  # frames were dropped
        assert run["swaps"] == 0, (seed, run)
        assert run["measured"] >= 0.95, (seed, run)


def test_longer_gaps_cost_measured_markers_not_identities(easy_session):
    """Steps of 1 to 6 frames (up to 5 dropped in a row): markers are lost more often,
    but none is DETECTED on another's blob and no published position is more than 3 cm
    from the truth (measured, three patterns: 0 and 0; the rules before the triangle
    heights, the two witnesses and the re-check after re-acquisition: up to 7 swaps and
    15 positions off); the visible markers measured stay above 0.7 (measured 0.78-0.81)."""
    for seed in range(3):
        run = track_with_steps(easy_session, 6, seed)
        assert run["swaps"] == 0 and run["far"] == 0, (seed, run)
        assert run["measured"] > 0.7, (seed, run)


def test_after_a_stall_nothing_is_guessed_and_lost_groups_are_placed_again(easy_session):
    """A stall of the tracker (20 frames never seen, as a node held up by the machine skips
    them) at a fifth and at half of this session: every marker is back from 20 unseen
    frames and none is believed on a blob that two witnesses of its rigid groups (or one
    tracked all along) do not confirm: no label swap, with or without placing groups
    again (measured before those rules: 6-10 swaps and up to 21 positions more than 3 cm
    off after one stall). The groups left without a confirmed member stay lost unless
    placed again whole from their learned distances: visible markers measured on their
    own blob in the last second, measured 0.62 without, 0.98 with. At most one position
    is more than 3 cm off: a partly hidden styloid's depth, the same with or without."""
    out, (frames, truth) = easy_session
    config = TrackerConfig.load(out / "tracker.yaml")
    content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]

    def after_stall(share: float, every: int) -> tuple[int, int, float, int]:
        settings = replace(config.tracking, place_stuck_every=every)
        tracker = MarkerTracker(config, frames[0].intrinsics, settings)
        tracker.label(frames[start], content["markers"])
        stall = start + round(share * (len(frames) - start))
        index, swaps, far, late_visible, late_own = start, 0, 0, 0, 0
        while (index := index + (21 if index == stall else 1)) < len(frames):
            markers, _ = tracker.step(frames[index])
            true = truth[frames[index].frame_number]
            order = [true.names.index(n) for n in markers.names]
            visible = true.status[order] == MARKER_DETECTED
            late = index >= len(frames) - 60
            late_visible += int(visible.sum()) if late else 0
            for i in np.flatnonzero(visible & (markers.status == MARKER_DETECTED)):
                own = nearest_visible(true, order, markers.pixels[i]) == i
                swaps += int(not own)
                late_own += int(own and late)
            off = np.linalg.norm(markers.positions_m - true.positions_m[order], axis=1)
            far += int((off > 0.03).sum())  # NaN (no position) is never off
        return swaps, far, late_own / late_visible, tracker.counters()["groups_placed"]

    for share in (0.2, 0.5):
        swaps, far, late_without, _ = after_stall(share, 0)
        assert swaps == 0 and far <= 1, (share, swaps, far)
        swaps, far, late, placed = after_stall(share, config.tracking.place_stuck_every)
        assert swaps == 0 and far <= 1, (share, swaps, far)
        assert placed >= 1 and late >= 0.9 and late_without < late - 0.15, (
            share,
            late_without,
            late,
            placed,
        )


def test_an_8_s_session_has_no_label_swap_and_no_detection_far_off(tmp_path):
    """Every cycle the lateral epicondyle's blob and the forearm marker's, 11 cm nearer the
    camera, touch and merge: the merged centroid is neither marker's and its depth a mix of
    both (measured before merged blobs were left to nobody and depth windows kept the
    marker's own surface: 4 swaps and detections 67 mm off on this session). Now no
    marker, visible and DETECTED, sits nearer another visible marker, and none is farther
    from its true position than DEPTH_EDGE_M + 5 mm (a partly covered marker's depth
    window keeps the depths within DEPTH_EDGE_M of its own; measured: 7.1 mm at most; 30 mm
    on other seeds)."""
    write_session(
        tmp_path,
        SessionSettings(duration_s=8.0, preset="easy", seed=4, camera_topics=False),
        progress=False,
    )
    frames, truth = read_tracking_inputs(tmp_path)
    tracker, results = track(tmp_path, frames, truth, TrackerConfig.load(tmp_path / "tracker.yaml"))
    assert tracker.counters()["merged_blobs"] > 0  # the case this test is about happened
    swaps, errors = 0, []
    for markers, true in results:
        order = [true.names.index(n) for n in markers.names]
        shown = (markers.status == MARKER_DETECTED) & (true.status[order] == MARKER_DETECTED)
        for i in np.flatnonzero(shown):
            swaps += int(nearest_visible(true, order, markers.pixels[i]) != i)
            errors.append(np.linalg.norm(markers.positions_m[i] - true.positions_m[order[i]]))
    assert swaps == 0
    assert np.nanmax(errors) <= DEPTH_EDGE_M + 0.005, np.nanmax(errors)


def test_a_predicted_marker_has_no_3d_position_and_confidence_is_what_it_says(tracked):
    """A marker without a blob keeps its predicted pixel but gets no 3D position (the
    depth there is whatever covers it: 233 mm RMSE on the demo before). `confidence` is
    the share of a status's pixels within 10 px of the truth: measured here within 0.2 of
    the stated value for every status with 30 samples, and, with the default settings,
    ordered like the median pixel error (the paper's seeding makes predictions better)."""
    from marker_tracker.tracker import CONFIDENCE

    _, tracker, results = tracked
    errors: dict[int, list[float]] = {}
    for markers, truth in results:
        order = [truth.names.index(n) for n in markers.names]
        predicted = markers.status == 2
        assert np.isnan(markers.positions_m[predicted]).all()
        assert np.isfinite(markers.pixels[predicted]).all()
        assert (markers.confidence == CONFIDENCE[markers.status]).all()
        distance = np.linalg.norm(markers.pixels - truth.pixels[order], axis=1)
        for status, error in zip(markers.status, distance, strict=True):
            errors.setdefault(int(status), []).append(float(error))
    sampled = {s: np.array(e) for s, e in errors.items() if s != 0 and len(e) >= 30}
    for status, error in sampled.items():
        assert abs(np.mean(error < 10.0) - CONFIDENCE[status]) <= 0.2, status
    if tracker.config.tracking.model_seeds_filters:
        return
    ranked = sorted(sampled, key=lambda s: -CONFIDENCE[s])
    medians = [np.median(sampled[s]) for s in ranked]
    assert medians == sorted(medians), dict(zip(ranked, medians, strict=True))


def erased(frame: RgbdFrame, pixel: np.ndarray, radius_px: int = 7) -> RgbdFrame:
    """The frame with the marker at `pixel` painted over in the median colour of the ring
    around it (no blob left there; the depth stays)."""
    color = frame.color.copy()
    v, u = np.mgrid[: color.shape[0], : color.shape[1]]
    distance = np.hypot(u - pixel[0], v - pixel[1])
    ring = (distance > radius_px + 2) & (distance < radius_px + 5)
    color[distance <= radius_px] = np.median(color[ring], axis=0).astype(color.dtype)
    return replace(frame, color=color)


def test_the_3d_model_starts_without_a_frame_showing_every_marker(easy_session):
    """The xiphoid marker painted over on even frames and the deltoid's on odd ones: no
    frame shows all 13 markers (the model used to wait for one, and never started), but
    each segment is whole on every other frame. The model starts within frames of the
    labels and places the painted-over markers where they are (model error: under 3 cm
    RMS)."""
    out, (frames, truth) = easy_session
    config = replace(
        TrackerConfig.load(out / "tracker.yaml"), tracking_model=TrackingModelSettings()
    )
    painted = []
    for frame in frames:
        true = truth[frame.frame_number]
        name = "xiph" if frame.frame_number % 2 == 0 else "delt"
        painted.append((erased(frame, true.pixels[true.names.index(name)]), name))
    content = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    start = content["frame_number"]
    tracker = MarkerTracker(config, frames[0].intrinsics)
    tracker.label(painted[start][0], content["markers"])
    started, errors = None, []
    for k, (frame, name) in enumerate(painted[start + 1 :]):
        markers, _ = tracker.step(frame)
        if tracker.model is not None and started is None:
            started = k
        i = markers.names.index(name)
        assert markers.status[i] != MARKER_DETECTED, (frame.frame_number, name)
        if markers.status[i] == 3:  # MODEL_CORRECTED
            true = truth[frame.frame_number]
            errors.append(
                np.linalg.norm(markers.positions_m[i] - true.positions_m[true.names.index(name)])
            )
    assert started is not None and started <= 5, started
    assert len(errors) > 100, len(errors)
    assert np.sqrt(np.mean(np.square(errors))) < 0.03, np.sqrt(np.mean(np.square(errors)))
