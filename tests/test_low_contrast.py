"""A session the default filters cannot see: grey markers, a lamp's falloff, depth holes
(the synthetic `low_contrast` preset), tracked with filters tuned on its labelled frame."""

import numpy as np
import pytest
import yaml
from rosbags.highlevel import AnyReader

from biomech_pipeline.synthetic_session import SessionSettings, read_tracking_inputs, write_session
from marker_tracker.commands import track
from marker_tracker.config import TrackerConfig
from rgbd_camera import conversions as conv
from rgbd_camera.frames import MARKER_DETECTED
from rgbd_camera.typestore import rgbd_typestore


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("low_contrast") / "session"
    write_session(
        out,
        SessionSettings(duration_s=3.0, preset="low_contrast", seed=3, camera_topics=False),
        progress=False,
    )
    return out


def tracked_markers(bag):
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == "/markers"]
        return [
            conv.markers_from_msg(reader.deserialize(raw, c.msgtype))
            for c, _, raw in reader.messages(connections=connections)
        ]


def availability_and_swaps(session, markers):
    """(DETECTED marker-frames within 3 px of their truth / marker-frames visible in the
    truth, label swaps: DETECTED markers whose nearest visible true marker is another,
    3D errors (m) of the visible DETECTED markers with a position), from the renderer's
    own visibility, pixels and positions, not the tracker's."""
    _, truth = read_tracking_inputs(session)
    visible = found = swaps = 0
    errors = []
    for m in markers:
        true = truth[m.frame_number]
        order = [true.names.index(n) for n in m.names]
        seen = true.status[order] == MARKER_DETECTED
        near = np.linalg.norm(m.pixels - true.pixels[order], axis=1) < 3.0
        visible += int(seen.sum())
        found += int((seen & near & (m.status == MARKER_DETECTED)).sum())
        pixels = true.pixels[order]
        for i in np.flatnonzero((m.status == MARKER_DETECTED) & seen):
            distance = np.where(seen, np.linalg.norm(pixels - m.pixels[i], axis=1), np.inf)
            swaps += int(np.argmin(distance) != i)
            if np.isfinite(m.positions_m[i]).all():
                errors.append(np.linalg.norm(m.positions_m[i] - true.positions_m[order][i]))
    return found / visible, swaps, np.array(errors)


def far_positions(session, markers, limit_m=0.03):
    """(frame, marker, error m) of every published 3D position, of a marker visible in the
    truth or not, farther than `limit_m` from its truth."""
    _, truth = read_tracking_inputs(session)
    far = []
    for m in markers:
        true = truth[m.frame_number]
        points = true.positions_m[[true.names.index(n) for n in m.names]]
        error = np.linalg.norm(m.positions_m - points, axis=1)
        far += [
            (m.frame_number, m.names[i], round(float(error[i]), 3))
            for i in np.flatnonzero(error > limit_m)
        ]  # NaN compares False
    return far


def test_tuned_filters_find_the_markers_the_default_ones_miss(session, tmp_path, capsys):
    common = [
        str(session / "session"),
        "--config",
        str(session / "tracker.yaml"),
        "--labels",
        str(session / "labels.yaml"),
        "--quiet",
    ]
    assert track.main([*common, "--out", str(tmp_path / "given")]) == 0
    assert track.main([*common, "--out", str(tmp_path / "tuned"), "--auto-filters"]) == 0
    printed = capsys.readouterr().out
    assert "filters tuned (labelled markers found: thorax 3 of 3, shoulder 4 of 4" in printed
    given, _, _ = availability_and_swaps(session, tracked_markers(tmp_path / "given"))
    tuned, swaps, errors = availability_and_swaps(session, tracked_markers(tmp_path / "tuned"))
    assert given < 0.05 and tuned > 0.9 and swaps == 0, (given, tuned, swaps)
    rmse = np.sqrt(np.mean(errors**2))
    assert errors.size > 1000 and rmse < 0.0025, (errors.size, rmse)  # issue 16: 2.5 mm
    # a marker partly behind the shoulder, its own pixels a depth hole, took the shoulder's
    # rim 3 cm in front of it (before the rim rules of marker_tracker.depth)
    far = far_positions(session, tracked_markers(tmp_path / "tuned"))
    assert not far, far
    written = tmp_path / "tuned.tracker.yaml"
    config = TrackerConfig.load(written)  # the tuned configuration, as the tracker reads it
    source = yaml.safe_load((session / "tracker.yaml").read_text(encoding="utf-8"))
    assert config.rigid_groups == tuple(tuple(g) for g in source["rigid_groups"])
    assert any(a.filters.local_contrast_px for a in config.areas)
