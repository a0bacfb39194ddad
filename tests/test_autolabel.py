"""Automatic labelling on synthetic sessions: right on every frame that shows all markers,
never a wrong labelling, clear refusals; the offline tool with --auto and annotated images."""

import dataclasses

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import REFERENCE_POSE_ARM
from biomech_pipeline.synthetic_session import SessionSettings, write_session
from marker_tracker import offline_tracking
from marker_tracker.autolabel import DEFAULT_LAYOUT_M, AutoLabelError, auto_label
from marker_tracker.commands import track
from marker_tracker.config import TrackerConfig
from rgbd_camera import conversions as conv
from rgbd_camera.typestore import rgbd_typestore

SESSIONS = {("easy", 0), ("easy", 1), ("hard", 2)}
GATE_PX = 10.0  # the tracker's gating radius: a label farther than this from its marker is lost


def is_right(name, pixel, truth):
    """The true marker nearest to a label is the labelled one, within the gate (a partly
    hidden marker's blob centre may sit a few pixels off its true centre)."""
    distances = np.linalg.norm(truth.pixels - np.asarray(pixel), axis=1)
    nearest = int(np.argmin(distances))
    return truth.names[nearest] == name and distances[nearest] < GATE_PX


def read(bag, topic):
    with AnyReader([bag], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        return [
            reader.deserialize(raw, c.msgtype)
            for c, _, raw in reader.messages(connections=connections)
        ]


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    out = {}
    for preset, seed in sorted(SESSIONS):
        folder = tmp_path_factory.mktemp(f"auto_{preset}_{seed}")
        write_session(
            folder,
            SessionSettings(duration_s=2.0, preset=preset, seed=seed, camera_topics=False),
            progress=False,
        )
        out[(preset, seed)] = folder
    return out


def test_the_default_layout_is_the_default_model():
    model = BiomechModel.default()
    positions = dict(
        zip(model.names.markers, model.markers(np.array(REFERENCE_POSE_ARM)), strict=True)
    )
    for name, position in DEFAULT_LAYOUT_M.items():
        np.testing.assert_allclose(position, positions[name], atol=1e-4, err_msg=name)


def test_labels_are_right_or_refused_over_seeds(sessions):
    """Frames showing all 13 markers (ground truth) must be labelled right (success rate 1
    measured; >= 0.9 required), and no frame, with hidden markers or not (every 4th), may
    ever be labelled wrong (a swap would be tracked for the whole session)."""
    complete, right, wrong = 0, 0, []
    for (preset, seed), folder in sessions.items():
        config = TrackerConfig.load(folder / "tracker.yaml")
        truth = {
            m.frame_number: conv.markers_from_msg(m)
            for m in read(folder / "session", "/ground_truth/markers")
        }
        for msg in read(folder / "session", "/camera/rgbd"):
            gt = truth[msg.frame_number]
            visible = bool((gt.status == 1).all())
            if not visible and msg.frame_number % 4:
                continue  # every frame showing all markers, every 4th of the others
            frame = conv.rgbd_from_msg(msg)
            complete += visible
            try:
                result = auto_label(frame, config)
            except AutoLabelError:
                continue
            if not all(is_right(n, p, gt) for n, p in result.positions.items()):
                wrong.append((preset, seed, frame.frame_number, result.confidence))
            elif visible:
                right += 1
    assert not wrong
    assert complete >= 10 and right / complete >= 0.9, (right, complete)


def test_bad_frames_and_configs_are_refused_clearly(sessions):
    folder = sessions[("easy", 0)]
    config = TrackerConfig.load(folder / "tracker.yaml")
    frame = conv.rgbd_from_msg(read(folder / "session", "/camera/rgbd")[0])
    black = dataclasses.replace(frame, color=np.zeros_like(frame.color))
    with pytest.raises(AutoLabelError, match="blobs with a depth"):
        auto_label(black, config)
    no_depth = dataclasses.replace(frame, depth=np.zeros_like(frame.depth))
    with pytest.raises(AutoLabelError, match="blobs with a depth"):
        auto_label(no_depth, config)
    partial = dataclasses.replace(config, marker_layout_m={"xiph": (0.0, 0.0, 0.0)})
    with pytest.raises(AutoLabelError, match="no position for"):
        auto_label(frame, partial)
    ungrouped = dataclasses.replace(config, rigid_groups=(("xiph", "ster", "clavsc"),))
    with pytest.raises(AutoLabelError, match="in no rigid group"):
        auto_label(frame, ungrouped)


def test_track_tool_labels_automatically_and_writes_annotated_images(sessions, tmp_path, capsys):
    folder = sessions[("easy", 1)]
    out = tmp_path / "tracked"
    arguments = [str(folder / "session"), "--config", str(folder / "tracker.yaml"), "--auto"]
    assert track.main([*arguments, "--annotate-every", "5", "--out", str(out), "--quiet"]) == 0
    assert "labelled automatically" in capsys.readouterr().out
    markers = [conv.markers_from_msg(m) for m in read(out, "/markers")]
    images = read(out, "/tracker/annotated_image")
    assert markers and len(images) == -(-len(markers) // 5)
    assert (images[0].height, images[0].width, images[0].encoding) == (480, 848, "bgr8")
    truth = {
        m.frame_number: conv.markers_from_msg(m)
        for m in read(folder / "session", "/ground_truth/markers")
    }
    first = markers[0]  # the frame after the automatically labelled one
    gt = truth[first.frame_number]
    for i, name in enumerate(first.names):
        if first.status[i] == 1:
            assert is_right(name, first.pixels[i], gt), name
    partial = dataclasses.replace(
        TrackerConfig.load(folder / "tracker.yaml"), marker_layout_m={"xiph": (0.0, 0.0, 0.0)}
    )
    with pytest.raises(
        offline_tracking.TrackingError, match=r"no frame was labelled.*no position for"
    ):
        offline_tracking.track_bag(
            folder / "session", partial, None, tmp_path / "never", progress=False
        )
