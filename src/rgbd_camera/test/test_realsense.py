"""RealSense SDK recordings by `write_sdk_bag`, read back through pyrealsense2 playback."""

import numpy as np
import pytest

from rgbd_camera.frames import CameraIntrinsics, RgbdFrame
from rgbd_camera.realsense import CameraError, RealSenseSettings, RealSenseSource, write_sdk_bag

INTRINSICS = CameraIntrinsics(
    848, 480, 421.5, 420.75, 424.25, 239.5, "plumb_bob", (-0.05, 0.06, 0.0004, 0.0007, -0.02)
)


def frames(n=12, encoding="bgr8"):
    """Frames with a moving bright square and a tilted depth plane (independent truth)."""
    rng = np.random.default_rng(3)
    out = []
    v, u = np.mgrid[0:480, 0:848]
    for i in range(n):
        color = rng.integers(0, 120, (480, 848, 3), dtype=np.uint8)
        color[200:220, 300 + 5 * i : 320 + 5 * i] = 255
        depth = (800 + u // 4 + v // 8 + i).astype(np.uint16)
        out.append(RgbdFrame(i, i, color, depth, 0.001, INTRINSICS, color_encoding=encoding))
    return out


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = tmp_path_factory.mktemp("rs") / "session.bag"
    originals = frames()
    assert write_sdk_bag(path, originals) == len(originals)
    return path, originals


def read_all(path, **settings):
    source = RealSenseSource(RealSenseSettings(file=str(path), real_time=False, **settings))
    try:
        got = []
        while (frame := source.read()) is not None:
            got.append(frame)
        return source, got
    finally:
        source.close()


def test_playback_returns_every_frame_with_the_recorded_metadata(recording):
    path, originals = recording
    source, got = read_all(path, align_depth=False)
    assert [f.frame_number for f in got] == [f.frame_number for f in originals]
    assert source.depth_scale_m == pytest.approx(0.001, rel=1e-6)
    assert source.color_encoding == "bgr8"
    i = source.intrinsics
    assert (i.width, i.height) == (848, 480)
    np.testing.assert_allclose(
        [i.fx, i.fy, i.ppx, i.ppy], [421.5, 420.75, 424.25, 239.5], rtol=1e-6
    )
    np.testing.assert_allclose(i.distortion_coeffs, INTRINSICS.distortion_coeffs, atol=1e-7)
    for frame, original in zip(got, originals, strict=True):
        np.testing.assert_array_equal(frame.color, original.color)
        np.testing.assert_array_equal(frame.depth, original.depth)
    stamps = np.diff([f.stamp_ns for f in got])
    np.testing.assert_allclose(stamps, 1e9 / 60, rtol=1e-3)  # 60 Hz timestamps


def test_alignment_to_color_keeps_already_aligned_depth(recording):
    path, originals = recording
    _, got = read_all(path, align_depth=True)
    by_number = {f.frame_number: f for f in originals}
    # the SDK's playback may drop a frameset while aligning on a busy machine
    assert len(got) >= len(originals) - 2
    for frame in got:
        original = by_number[frame.frame_number]
        valid = frame.depth > 0
        assert valid.mean() > 0.95
        # identical intrinsics and extrinsics: the depth stays where it was, to 1 unit
        difference = np.abs(frame.depth[valid].astype(int) - original.depth[valid].astype(int))
        assert np.percentile(difference, 99) <= 1


def test_rgb8_recordings_stay_rgb8(tmp_path):
    path = tmp_path / "rgb.bag"
    write_sdk_bag(path, frames(3, "rgb8"))
    source, got = read_all(path, align_depth=False)
    assert source.color_encoding == "rgb8" and len(got) == 3


def test_missing_file_and_existing_output(tmp_path, recording):
    with pytest.raises(CameraError, match="does not exist"):
        RealSenseSource(RealSenseSettings(file=str(tmp_path / "none.bag")))
    with pytest.raises(CameraError, match="exists"):
        write_sdk_bag(recording[0], frames(1))
