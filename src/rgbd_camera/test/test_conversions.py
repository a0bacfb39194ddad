"""Round trips and error paths of rgbd_camera.conversions, on rclpy and rosbags messages."""

import dataclasses
import math
import sys

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from rgbd_camera import conversions as conv
from rgbd_camera.frames import (
    ActivationSample,
    CameraIntrinsics,
    EmgBlock,
    FrameError,
    JointSample,
    KinematicsSample,
    LabelledMarkers,
    MuscleSample,
    RgbdFrame,
    StageTiming,
    TorqueSample,
    Wrench,
)
from rgbd_camera.typestore import rgbd_typestore

# D455-like color intrinsics (original-implementation.md: color fx ~ 420.1).
D455_COLOR = CameraIntrinsics(
    width=848,
    height=480,
    fx=420.1,
    fy=419.7,
    ppx=421.3,
    ppy=243.9,
    distortion_model="inverse_brown_conrady",
    distortion_coeffs=(-0.055, 0.066, 0.0004, 0.0007, -0.021),
)
WRITABLE_ENCODINGS = {
    "bgr8": (np.uint8, (5, 7, 3)),
    "rgb8": (np.uint8, (5, 7, 3)),
    "mono8": (np.uint8, (5, 7)),
    "16UC1": (np.uint16, (5, 7)),
    "32FC1": (np.float32, (5, 7)),
}


@pytest.fixture(scope="module")
def typestore():
    return rgbd_typestore()


@pytest.fixture(params=["rclpy", "rosbags"])
def backend(request, typestore):
    if request.param == "rclpy":
        return conv.RclpyBackend()
    return conv.RosbagsBackend(typestore)


def random_image(encoding, rng, shape=None):
    dtype, default_shape = WRITABLE_ENCODINGS[encoding]
    shape = shape or default_shape
    if np.dtype(dtype).kind == "f":
        image = rng.normal(0, 10, size=shape).astype(dtype)
        image.flat[0] = np.nan  # NaN survives the round trip bit for bit
        return image
    info = np.iinfo(dtype)
    return rng.integers(info.min, info.max, size=shape, dtype=dtype, endpoint=True)


def serialized_round_trip(msg, typestore, type_name):
    """Serialize and decode again: rosbags messages via rosbags CDR into rclpy classes,
    rclpy messages via rclpy serialization.

    (rclpy -> rosbags bytes are checked on real DDS wire bytes in tests/: rclpy's
    `serialize_message` may append alignment surplus that rosbags rejects.)
    """
    if hasattr(msg, "__msgtype__"):
        raw = bytes(typestore.serialize_cdr(msg, type_name))
        return deserialize_message(raw, conv.RclpyBackend().message_class(type_name))
    return deserialize_message(serialize_message(msg), type(msg))


# ------------------------------------------------------------------ images


@pytest.mark.parametrize("encoding", sorted(WRITABLE_ENCODINGS))
def test_image_round_trip_is_exact(encoding, backend):
    rng = np.random.default_rng(1)
    image = random_image(encoding, rng)
    msg = conv.image_to_msg(
        image, encoding, backend, stamp_ns=1_700_000_000_123_456_789, frame_id="cam"
    )
    dtype = np.dtype(WRITABLE_ENCODINGS[encoding][0])
    channels = 3 if image.ndim == 3 else 1
    assert msg.encoding == encoding
    assert (msg.height, msg.width) == image.shape[:2]
    assert msg.step == image.shape[1] * channels * dtype.itemsize
    assert bool(msg.is_bigendian) == (sys.byteorder == "big" and dtype.itemsize > 1)
    assert conv.stamp_from_msg(msg) == 1_700_000_000_123_456_789
    back = conv.image_from_msg(msg)
    assert back.dtype == dtype and back.shape == image.shape
    assert back.tobytes() == image.tobytes()


@pytest.mark.parametrize("encoding", sorted(WRITABLE_ENCODINGS))
def test_image_survives_serialization_between_libraries(encoding, backend, typestore):
    rng = np.random.default_rng(2)
    image = random_image(encoding, rng)
    msg = conv.image_to_msg(image, encoding, backend)
    other = serialized_round_trip(msg, typestore, "sensor_msgs/msg/Image")
    assert conv.image_from_msg(other).tobytes() == image.tobytes()


def make_raw_image(typestore, **overrides):
    backend = conv.RosbagsBackend(typestore)
    fields = {
        "header": conv.header_to_msg(0, "", backend),
        "height": 2,
        "width": 3,
        "encoding": "16UC1",
        "is_bigendian": 0,
        "step": 6,
        "data": np.zeros(12, dtype=np.uint8),
    }
    fields.update(overrides)
    return backend.new("sensor_msgs/msg/Image", **fields)


def test_big_endian_16uc1_is_read_in_native_order(typestore):
    values = np.array([[1, 258, 65535], [4096, 0, 12345]], dtype=np.uint16)
    big_endian = np.frombuffer(values.astype(">u2").tobytes(), dtype=np.uint8).copy()
    back = conv.image_from_msg(make_raw_image(typestore, is_bigendian=1, data=big_endian))
    assert back.dtype == np.uint16 and back.dtype.isnative
    np.testing.assert_array_equal(back, values)


def test_padded_rows_are_dropped(typestore):
    image = np.arange(3 * 4 * 3, dtype=np.uint8).reshape(3, 4, 3)
    step = 4 * 3 + 4  # 4 bytes of padding per row
    rows = np.full((3, step), 99, dtype=np.uint8)
    rows[:, :12] = image.reshape(3, 12)
    msg = make_raw_image(
        typestore, height=3, width=4, encoding="rgb8", step=step, data=rows.ravel()
    )
    np.testing.assert_array_equal(conv.image_from_msg(msg), image)


def test_read_is_a_view_unless_copy_is_asked(typestore):
    image = np.full((4, 5), 7, dtype=np.uint16)
    msg = conv.image_to_msg(image, "16UC1", conv.RosbagsBackend(typestore))
    view = conv.image_from_msg(msg)
    copied = conv.image_from_msg(msg, copy=True)
    assert np.shares_memory(view, msg.data)
    assert not np.shares_memory(copied, msg.data)


@pytest.mark.parametrize(
    ("image", "encoding", "match"),
    [
        (np.zeros((4, 5), np.uint8), "bgr8", r"shape \(4, 5\); expected \(height, width, 3\)"),
        (np.zeros((4, 5, 3), np.uint8), "mono8", r"expected \(height, width\)"),
        (np.zeros((4, 5), np.uint8), "16UC1", "dtype uint8; expected uint16"),
        (np.zeros((4, 5), np.float64), "32FC1", "dtype float64; expected float32"),
        (np.zeros((4, 5, 4), np.uint8), "bgra8", "cannot write encoding 'bgra8'"),
    ],
)
def test_image_writer_rejects_mismatched_arrays(image, encoding, match, backend):
    with pytest.raises(conv.ConversionError, match=match):
        conv.image_to_msg(image, encoding, backend)


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"encoding": "yuv422"}, "encoding 'yuv422' is not supported"),
        ({"step": 4}, "step is 4 bytes; a 3-pixel row needs 6"),
        ({"data": np.zeros(11, dtype=np.uint8)}, "needs 12 bytes; received 11"),
        ({"height": 3}, "needs 18 bytes; received 12"),
    ],
)
def test_image_reader_rejects_inconsistent_messages(typestore, overrides, match):
    with pytest.raises(conv.ConversionError, match=match):
        conv.image_from_msg(make_raw_image(typestore, **overrides))


def test_image_reader_enforces_allowed_encodings(typestore):
    with pytest.raises(conv.ConversionError, match="expected bgr8, rgb8"):
        conv.image_from_msg(make_raw_image(typestore), encodings=conv.COLOR_ENCODINGS)


# ------------------------------------------------------------- camera info


def test_camera_info_layout_and_round_trip(backend):
    msg = conv.camera_info_to_msg(D455_COLOR, backend, stamp_ns=5, frame_id="cam")
    k = np.asarray(msg.k).reshape(3, 3)
    # K[0,2] is ppx and K[1,2] is ppy (the original tool swapped them).
    assert k[0, 0] == D455_COLOR.fx and k[1, 1] == D455_COLOR.fy
    assert k[0, 2] == D455_COLOR.ppx and k[1, 2] == D455_COLOR.ppy
    p = np.asarray(msg.p).reshape(3, 4)
    np.testing.assert_array_equal(p[:, :3], k)
    np.testing.assert_array_equal(p[:, 3], 0.0)
    np.testing.assert_array_equal(np.asarray(msg.r).reshape(3, 3), np.eye(3))
    assert list(msg.d) == list(D455_COLOR.distortion_coeffs)
    assert conv.intrinsics_from_camera_info(msg) == D455_COLOR


def test_camera_info_projection_matches_pinhole_formula(backend):
    point = np.array([0.12, -0.05, 0.95])  # metres, optical frame
    k = np.asarray(conv.camera_info_to_msg(D455_COLOR, backend).k).reshape(3, 3)
    u, v, w = k @ point
    assert math.isclose(u / w, D455_COLOR.fx * point[0] / point[2] + D455_COLOR.ppx)
    assert math.isclose(v / w, D455_COLOR.fy * point[1] / point[2] + D455_COLOR.ppy)


def test_camera_info_rejects_skewed_or_empty_matrix(backend):
    msg = conv.camera_info_to_msg(D455_COLOR, backend)
    skewed = np.asarray(msg.k, dtype=np.float64).copy()
    skewed[1] = 0.5
    msg.k = skewed
    with pytest.raises(conv.ConversionError, match="not a pinhole matrix"):
        conv.intrinsics_from_camera_info(msg)
    msg.k = np.zeros(9)
    with pytest.raises(conv.ConversionError, match="not a pinhole matrix"):
        conv.intrinsics_from_camera_info(msg)


def test_intrinsics_reject_non_positive_focal_length():
    with pytest.raises(FrameError, match=r"fx = 0\.0; expected a positive focal length"):
        CameraIntrinsics(width=848, height=480, fx=0.0, fy=1.0, ppx=0.0, ppy=0.0)


# -------------------------------------------------------------------- RGBD


def make_frame(rng, intrinsics=D455_COLOR, **overrides):
    fields = {
        "stamp_ns": 1_765_000_000_000_000_123,
        "frame_number": 2**40 + 3,
        "color": rng.integers(0, 256, (intrinsics.height, intrinsics.width, 3), dtype=np.uint8),
        "depth": rng.integers(0, 65536, (intrinsics.height, intrinsics.width), dtype=np.uint16),
        "depth_scale_m": 0.0010000000474974513,
        "intrinsics": intrinsics,
    }
    fields.update(overrides)
    return RgbdFrame(**fields)


def test_rgbd_round_trip_is_exact(backend, typestore):
    frame = make_frame(np.random.default_rng(3))
    msg = conv.rgbd_to_msg(frame, backend)
    for decoded in (msg, serialized_round_trip(msg, typestore, "rgbd_msgs/msg/RGBD")):
        back = conv.rgbd_from_msg(decoded)
        assert back.stamp_ns == frame.stamp_ns and back.frame_number == frame.frame_number
        assert back.intrinsics == frame.intrinsics and back.depth_scale_m == frame.depth_scale_m
        assert back.frame_id == frame.frame_id and back.color_encoding == "bgr8"
        np.testing.assert_array_equal(back.color, frame.color)
        np.testing.assert_array_equal(back.depth, frame.depth)
        assert decoded.color.header.stamp.nanosec == 123  # every part carries the frame stamp


@pytest.mark.parametrize("frame_id", ["", "cam", "camera_color_optical_frame", "x" * 13])
def test_stamp_and_frame_number_are_read_from_the_bytes(typestore, frame_id):
    """Every frame_id length (so every alignment padding), an RGBD frame and a marker
    array: the stamp and number read from the CDR bytes equal the decoded ones."""
    backend = conv.RosbagsBackend(typestore)
    small = dataclasses.replace(D455_COLOR, width=8, height=4)
    frame = make_frame(np.random.default_rng(5), small, frame_id=frame_id)
    raw = bytes(typestore.serialize_cdr(conv.rgbd_to_msg(frame, backend), "rgbd_msgs/msg/RGBD"))
    assert conv.stamp_and_number_from_cdr(raw) == (frame.stamp_ns, 2**40 + 3)
    markers = LabelledMarkers(
        stamp_ns=frame.stamp_ns,
        frame_number=7,
        names=("a",),
        pixels=np.zeros((1, 2)),
        positions_m=np.zeros((1, 3)),
        status=np.ones(1, np.uint8),
        confidence=np.ones(1, np.float32),
        frame_id=frame_id,
    )
    msg = conv.markers_to_msg(markers, backend)
    raw_markers = bytes(typestore.serialize_cdr(msg, "rgbd_msgs/msg/MarkerArray"))
    assert conv.stamp_and_number_from_cdr(raw_markers) == (frame.stamp_ns, 7)
    # bytes that end before the frame number are no frame (before: a number made up of
    # whatever was there, or an IndexError)
    for short in (raw[:1], raw[:15], raw[: 8 + len(frame_id) + 16]):
        with pytest.raises(conv.ConversionError, match="bytes"):
            conv.stamp_and_number_from_cdr(short)


@pytest.mark.parametrize("frame_id", ["", "cam", "camera_color_optical_frame", "x" * 13])
@pytest.mark.parametrize("count", [0, 1, 13])
def test_markers_are_read_from_and_written_to_bytes(typestore, frame_id, count):
    """Every frame_id length and names of every length (every alignment padding), NaN
    positions and every status: the markers read from the CDR bytes equal those of the
    deserialized message; bytes cut short anywhere are refused; the bytes written from
    the arrays decode (rclpy, rosbags) to the message `markers_to_msg` builds."""
    backend = conv.RosbagsBackend(typestore)
    rng = np.random.default_rng(count)
    positions = rng.normal(size=(count, 3))
    positions[::3] = np.nan
    markers = LabelledMarkers(
        stamp_ns=1_700_000_000_123_456_789,
        frame_number=2**33 + count,
        names=tuple("m" * (i % 5) + str(i) for i in range(count)),
        pixels=rng.uniform(0, 848, (count, 2)),
        positions_m=positions,
        status=np.arange(count, dtype=np.uint8) % 4,
        confidence=rng.uniform(0, 1, count).astype(np.float32),
        frame_id=frame_id,
    )
    msg = conv.markers_to_msg(markers, backend)
    raw = bytes(typestore.serialize_cdr(msg, "rgbd_msgs/msg/MarkerArray"))
    expected = conv.markers_from_msg(typestore.deserialize_cdr(raw, "rgbd_msgs/msg/MarkerArray"))
    got = conv.markers_from_cdr(raw)
    assert (got.stamp_ns, got.frame_number, got.names, got.frame_id) == (
        expected.stamp_ns,
        expected.frame_number,
        expected.names,
        expected.frame_id,
    )
    for field in ("pixels", "positions_m", "status", "confidence"):
        np.testing.assert_array_equal(getattr(got, field), getattr(expected, field))
        assert getattr(got, field).dtype == getattr(expected, field).dtype
    for short in (raw[:3], raw[: len(raw) - 1] if count else raw[:20]):
        with pytest.raises(conv.ConversionError, match="bytes"):
            conv.markers_from_cdr(short)
    # written from the arrays: rosbags' bytes, and rclpy decodes them to the same markers
    from rclpy.serialization import deserialize_message

    from rgbd_msgs.msg import MarkerArray

    written = conv.markers_to_cdr(markers)
    assert written == raw  # rosbags' serializer, byte for byte
    decoded = conv.markers_from_msg(deserialize_message(written, MarkerArray))
    assert (decoded.names, decoded.frame_number, decoded.frame_id) == (
        markers.names,
        markers.frame_number,
        markers.frame_id,
    )
    for field in ("pixels", "positions_m", "status", "confidence"):
        np.testing.assert_array_equal(getattr(decoded, field), getattr(markers, field))


@pytest.mark.parametrize("frame_id", ["", "cam", "camera_color_optical_frame", "x" * 13])
@pytest.mark.parametrize("encoding", ["bgr8", "rgb8"])
def test_the_color_image_is_read_from_the_bytes(typestore, frame_id, encoding):
    """Every frame_id length (every alignment padding) and both encodings: stamp, number,
    frame id and pixels read from the CDR bytes equal the decoded frame's; bytes cut short
    anywhere are refused."""
    backend = conv.RosbagsBackend(typestore)
    small = dataclasses.replace(D455_COLOR, width=8, height=4)
    frame = make_frame(np.random.default_rng(5), small, frame_id=frame_id, color_encoding=encoding)
    raw = bytes(typestore.serialize_cdr(conv.rgbd_to_msg(frame, backend), "rgbd_msgs/msg/RGBD"))
    stamp, number, got_id, color, got_encoding = conv.rgbd_color_from_cdr(raw)
    assert (stamp, number, got_id, got_encoding) == (
        frame.stamp_ns,
        frame.frame_number,
        frame.frame_id,
        encoding,
    )
    np.testing.assert_array_equal(color, frame.color)
    end_of_color = raw.find(frame.color.tobytes()) + frame.color.size
    for short in (raw[:3], raw[:20], raw[: end_of_color - 1]):
        with pytest.raises(conv.ConversionError, match="bytes"):
            conv.rgbd_color_from_cdr(short)


@pytest.mark.parametrize("frame_id", ["", "cam", "x" * 13])
@pytest.mark.parametrize("distortion", [(), (0.1, -0.2, 0.0, 0.001, 0.03)])
def test_the_whole_frame_is_read_from_the_bytes(typestore, frame_id, distortion):
    """`rgbd_from_cdr` gives the frame that rosbags' deserializer and `rgbd_from_msg` give,
    for every padding (frame id lengths, an empty or a 5-value distortion sequence); its
    images are read-only views; bytes cut short anywhere are refused."""
    backend = conv.RosbagsBackend(typestore)
    model = "plumb_bob" if distortion else ""
    small = dataclasses.replace(
        D455_COLOR, width=8, height=4, distortion_model=model, distortion_coeffs=distortion
    )
    frame = make_frame(np.random.default_rng(7), small, frame_id=frame_id)
    raw = bytes(typestore.serialize_cdr(conv.rgbd_to_msg(frame, backend), "rgbd_msgs/msg/RGBD"))
    got = conv.rgbd_from_cdr(raw)
    want = conv.rgbd_from_msg(typestore.deserialize_cdr(raw, "rgbd_msgs/msg/RGBD"))
    for field in ("stamp_ns", "frame_number", "depth_scale_m", "intrinsics", "frame_id"):
        assert getattr(got, field) == getattr(want, field) == getattr(frame, field), field
    assert got.color_encoding == want.color_encoding == "bgr8"
    np.testing.assert_array_equal(got.color, frame.color)
    np.testing.assert_array_equal(got.depth, frame.depth)
    assert not got.color.flags.writeable and not got.depth.flags.writeable
    end_of_k = raw.find(np.asarray(small.matrix, "<f8").tobytes()) + 72
    for short in (
        raw[:3],
        raw[:20],
        raw[: raw.find(frame.depth.tobytes()) + 5],
        raw[: end_of_k - 1],
    ):
        with pytest.raises(conv.ConversionError, match="bytes"):
            conv.rgbd_from_cdr(short)


def test_color_bgr_reorders_rgb_frames_only():
    small = dataclasses.replace(D455_COLOR, width=8, height=4)
    bgr = make_frame(np.random.default_rng(6), small)
    assert bgr.color_bgr is bgr.color
    rgb = dataclasses.replace(bgr, color=bgr.color[..., ::-1].copy(), color_encoding="rgb8")
    np.testing.assert_array_equal(rgb.color_bgr, bgr.color)


def test_rgbd_rejects_depth_not_aligned_to_color(backend):
    small = CameraIntrinsics(width=8, height=6, fx=5.0, fy=5.0, ppx=4.0, ppy=3.0)
    msg = conv.rgbd_to_msg(make_frame(np.random.default_rng(4), small), backend)
    msg.depth = conv.image_to_msg(np.zeros((3, 4), np.uint16), "16UC1", backend)
    with pytest.raises(conv.ConversionError, match=r"depth is \(3, 4\), color is \(6, 8\)"):
        conv.rgbd_from_msg(msg)


def test_rgbd_rejects_color_depth_mixup(backend):
    small = CameraIntrinsics(width=8, height=6, fx=5.0, fy=5.0, ppx=4.0, ppy=3.0)
    msg = conv.rgbd_to_msg(make_frame(np.random.default_rng(5), small), backend)
    msg.depth, msg.color = msg.color, msg.depth
    with pytest.raises(conv.ConversionError, match="encoding '16UC1' is not supported"):
        conv.rgbd_from_msg(msg)


def test_rgbd_frame_rejects_centimetre_depth_scale():
    small = CameraIntrinsics(width=8, height=6, fx=5.0, fy=5.0, ppx=4.0, ppy=3.0)
    with pytest.raises(FrameError, match=r"depth_scale_m = 10\.0"):
        make_frame(np.random.default_rng(6), small, depth_scale_m=10.0)


# ----------------------------------------------------------------- markers


def make_markers(n):
    rng = np.random.default_rng(n)
    positions = rng.normal(0, 0.3, (n, 3))
    if n:
        positions[0] = np.nan  # a marker without depth
    return LabelledMarkers(
        stamp_ns=42,
        frame_number=9,
        names=tuple(f"m{i}" for i in range(n)),
        pixels=rng.uniform(0, 800, (n, 2)),
        positions_m=positions,
        status=rng.integers(0, 4, n).astype(np.uint8),
        confidence=rng.uniform(0, 1, n).astype(np.float32),
    )


@pytest.mark.parametrize("n", [0, 1, 13])
def test_markers_round_trip(n, backend, typestore):
    markers = make_markers(n)
    msg = conv.markers_to_msg(markers, backend)
    for decoded in (msg, serialized_round_trip(msg, typestore, "rgbd_msgs/msg/MarkerArray")):
        back = conv.markers_from_msg(decoded)
        assert back.names == markers.names and back.frame_number == 9 and back.stamp_ns == 42
        np.testing.assert_array_equal(back.pixels, markers.pixels)
        np.testing.assert_array_equal(back.positions_m, markers.positions_m)  # NaN == NaN here
        np.testing.assert_array_equal(back.status, markers.status)
        np.testing.assert_array_equal(back.confidence, markers.confidence)


def test_marker_status_constants_match_the_interface(typestore):
    from rgbd_camera import frames
    from rgbd_msgs.msg import Marker

    rosbags_marker = typestore.types["rgbd_msgs/msg/Marker"]
    for suffix in ("LOST", "DETECTED", "PREDICTED", "MODEL_CORRECTED"):
        value = getattr(frames, f"MARKER_{suffix}")
        assert getattr(Marker, f"STATUS_{suffix}") == value
        assert getattr(rosbags_marker, f"STATUS_{suffix}") == value
    assert (
        len(
            {
                Marker.STATUS_LOST,
                Marker.STATUS_DETECTED,
                Marker.STATUS_PREDICTED,
                Marker.STATUS_MODEL_CORRECTED,
            }
        )
        == 4
    )


def test_markers_reject_mismatched_lengths():
    with pytest.raises(FrameError, match=r"pixels has shape \(2, 2\); expected \(3, 2\)"):
        LabelledMarkers(
            stamp_ns=0,
            frame_number=0,
            names=("a", "b", "c"),
            pixels=np.zeros((2, 2)),
            positions_m=np.zeros((3, 3)),
            status=np.zeros(3, np.uint8),
            confidence=np.zeros(3, np.float32),
        )


# ------------------------------------------------- joint state, wrench, EMG


def test_joint_state_round_trip_with_partial_fields(backend, typestore):
    sample = JointSample(
        stamp_ns=3_000_000_001,
        names=("clav_rot_y", "clav_rot_z", "elbow_flex"),
        position=np.array([0.1, -0.2, 1.5]),
        velocity=np.array([]),
        effort=np.array([0.0, 2.5, -7.25]),
        frame_id="thorax",
    )
    msg = conv.joint_state_to_msg(sample, backend)
    for decoded in (msg, serialized_round_trip(msg, typestore, "sensor_msgs/msg/JointState")):
        back = conv.joint_state_from_msg(decoded)
        assert back.names == sample.names and back.stamp_ns == sample.stamp_ns
        np.testing.assert_array_equal(back.position, sample.position)
        assert back.velocity.size == 0
        np.testing.assert_array_equal(back.effort, sample.effort)


def test_joint_state_rejects_length_mismatch(backend):
    msg = conv.joint_state_to_msg(
        JointSample(0, ("a", "b"), np.zeros(2), np.zeros(0), np.zeros(0)), backend
    )
    msg.name = ["a", "b", "c"]
    with pytest.raises(conv.ConversionError, match=r"position has shape \(2,\); expected \(3,\)"):
        conv.joint_state_from_msg(msg)


def test_wrench_round_trip(backend, typestore):
    wrench = Wrench(
        stamp_ns=10**9 + 7,
        force_n=np.array([12.5, -3.0, 40.25]),
        torque_nm=np.array([0.5, 0.0, -1.75]),
        frame_id="pedal_sensor",
    )
    msg = conv.wrench_to_msg(wrench, backend)
    for decoded in (msg, serialized_round_trip(msg, typestore, "geometry_msgs/msg/WrenchStamped")):
        back = conv.wrench_from_msg(decoded)
        assert back.stamp_ns == wrench.stamp_ns and back.frame_id == "pedal_sensor"
        np.testing.assert_array_equal(back.force_n, wrench.force_n)
        np.testing.assert_array_equal(back.torque_nm, wrench.torque_nm)


def test_emg_round_trip_keeps_channel_major_layout(backend, typestore):
    samples = np.arange(8 * 27, dtype=np.float64).reshape(8, 27) * 1e-6
    block = EmgBlock(
        stamp_ns=5_000,
        sample_rate_hz=2160.0,
        channel_names=tuple(f"ch{i}" for i in range(8)),
        samples_v=samples,
    )
    msg = conv.emg_to_msg(block, backend)
    assert msg.samples_per_channel == 27
    assert msg.samples[27] == samples[1, 0]  # samples[c * n + i]
    for decoded in (msg, serialized_round_trip(msg, typestore, "rgbd_msgs/msg/EmgSamples")):
        back = conv.emg_from_msg(decoded)
        assert back.channel_names == block.channel_names and back.sample_rate_hz == 2160.0
        np.testing.assert_array_equal(back.samples_v, samples)


def test_empty_emg_block_is_valid(backend):
    block = EmgBlock(0, 2160.0, ("a", "b"), np.zeros((2, 0)))
    back = conv.emg_from_msg(conv.emg_to_msg(block, backend))
    assert back.samples_v.shape == (2, 0)


def test_emg_rejects_wrong_sample_count(backend):
    msg = conv.emg_to_msg(EmgBlock(0, 2160.0, ("a", "b"), np.zeros((2, 4))), backend)
    msg.samples_per_channel = 5
    with pytest.raises(conv.ConversionError, match="expected 2 channels x 5 samples = 10"):
        conv.emg_from_msg(msg)


@pytest.mark.parametrize("frame_id", ["", "emg", "x" * 13])
@pytest.mark.parametrize("shape", [(8, 27), (3, 1), (2, 0), (0, 0)])
def test_emg_is_read_from_the_bytes(typestore, frame_id, shape):
    """Every padding (frame ids, channel names of every length, empty blocks): the block
    read from the CDR bytes equals the one of the deserialized message; bytes cut short
    are refused."""
    rng = np.random.default_rng(shape[1])
    names = tuple("c" * (i % 4) + str(i) for i in range(shape[0]))
    block = EmgBlock(1_700_000_000_000_000_007, 2160.0, names, rng.normal(size=shape), frame_id)
    msg = conv.emg_to_msg(block, conv.RosbagsBackend(typestore))
    raw = bytes(typestore.serialize_cdr(msg, "rgbd_msgs/msg/EmgSamples"))
    got = conv.emg_from_cdr(raw)
    want = conv.emg_from_msg(typestore.deserialize_cdr(raw, "rgbd_msgs/msg/EmgSamples"))
    for field in ("stamp_ns", "sample_rate_hz", "channel_names", "frame_id"):
        assert getattr(got, field) == getattr(want, field) == getattr(block, field), field
    np.testing.assert_array_equal(got.samples_v, block.samples_v)
    assert got.samples_v.shape == shape and got.samples_v.flags.writeable
    for short in (raw[:3], raw[:20], raw[: len(raw) - 1] if block.samples_v.size else raw[:9]):
        with pytest.raises(conv.ConversionError, match="bytes"):
            conv.emg_from_cdr(short)


@pytest.mark.parametrize("frame_id", ["", "emg", "x" * 13])
@pytest.mark.parametrize("count", [0, 1, 8])
def test_activations_are_written_as_bytes(typestore, frame_id, count):
    """The bytes written from the arrays are rosbags' serialization of `activation_to_msg`,
    byte for byte, and rclpy decodes them to the same activations."""
    from rclpy.serialization import deserialize_message

    from rgbd_msgs.msg import MuscleActivation

    names = tuple("m" * (i % 5) + str(i) for i in range(count))
    sample = ActivationSample(1_700_000_000_000_000_009, names, np.linspace(0, 1, count), frame_id)
    msg = conv.activation_to_msg(sample, conv.RosbagsBackend(typestore))
    written = conv.activation_to_cdr(sample)
    assert written == bytes(typestore.serialize_cdr(msg, "rgbd_msgs/msg/MuscleActivation"))
    back = conv.activation_from_msg(deserialize_message(written, MuscleActivation))
    assert (back.stamp_ns, back.names, back.frame_id) == (sample.stamp_ns, names, frame_id)
    np.testing.assert_array_equal(back.activation, sample.activation)


# ----------------------------------------------------------------- headers


def test_header_stamp_is_split_exactly(backend):
    stamp = 1_765_432_109_987_654_321
    header = conv.header_to_msg(stamp, "f", backend)
    assert (header.stamp.sec, header.stamp.nanosec) == (1_765_432_109, 987_654_321)


@pytest.mark.parametrize("stamp", [-1, 2**31 * 10**9])
def test_header_rejects_stamps_outside_ros_time(stamp, backend):
    with pytest.raises(conv.ConversionError, match="outside the ROS time range"):
        conv.header_to_msg(stamp, "", backend)


def test_unknown_message_type_gives_a_clear_error(typestore):
    with pytest.raises(conv.ConversionError, match="not in the typestore"):
        conv.RosbagsBackend(typestore).new("rgbd_msgs/msg/Nope")
    with pytest.raises(conv.ConversionError, match="not importable"):
        conv.RclpyBackend().new("rgbd_msgs/msg/Nope")


# ------------------------------------------------- biomechanics outputs

DOFS = ("clavicle_RotY", "humerus_RotZ", "ulna_RotZ")
MUSCLES = ("DELT1", "BIClong")


def biomech_samples():
    rng = np.random.default_rng(11)
    kinematics = KinematicsSample(
        7, 3, DOFS, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), "lab"
    )
    torques = TorqueSample(7, 3, DOFS, rng.normal(size=3), np.zeros(3), "lab")
    muscles = MuscleSample(
        7,
        3,
        MUSCLES,
        np.array([0.1, 0.9]),
        np.array([100.0, 400.0]),
        DOFS,
        np.array([0.5, -5.0, 0.0]),
        0,
        12.5,
        4,
        "lab",
    )
    return kinematics, torques, muscles


@pytest.mark.parametrize(
    ("index", "to_msg", "from_msg", "type_name"),
    [
        (0, conv.kinematics_to_msg, conv.kinematics_from_msg, "rgbd_msgs/msg/JointKinematics"),
        (1, conv.torques_to_msg, conv.torques_from_msg, "rgbd_msgs/msg/JointTorques"),
        (2, conv.muscles_to_msg, conv.muscles_from_msg, "rgbd_msgs/msg/MuscleForces"),
    ],
)
def test_biomech_outputs_round_trip(index, to_msg, from_msg, type_name, backend, typestore):
    sample = biomech_samples()[index]
    msg = to_msg(sample, backend)
    for decoded in (msg, serialized_round_trip(msg, typestore, type_name)):
        back = from_msg(decoded)
        for field, value in sample.__dict__.items():
            got = getattr(back, field)
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(got, value)
            else:
                assert got == value, field


@pytest.mark.parametrize("frame_id", ["", "lab", "x" * 13])
def test_biomech_outputs_are_written_as_bytes(typestore, frame_id):
    """Joint states, kinematics, torques, muscle forces, stage timings and poses written
    from the arrays are rosbags' serialization of the `*_to_msg` messages, byte for byte
    (every padding: frame ids and names of every length, NaN, empty arrays)."""
    backend = conv.RosbagsBackend(typestore)
    kinematics, torques, muscles = (
        dataclasses.replace(sample, frame_id=frame_id) for sample in biomech_samples()
    )
    names = kinematics.names
    joints = JointSample(7, names, kinematics.q, kinematics.qdot, torques.effort, frame_id)
    empty = JointSample(8, (), np.zeros(0), np.zeros(0), np.zeros(0), frame_id)
    timing = StageTiming(9, 2**35, ("ik", "so", "total"), np.array([0.5, np.nan, 1.25]), frame_id)
    axis, angle = np.array([0.3, -1.2, 2.0]) / np.linalg.norm([0.3, -1.2, 2.0]), 2.1
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    pose = np.eye(4)  # Rodrigues' rotation formula
    pose[:3, :3] = np.eye(3) + math.sin(angle) * skew + (1 - math.cos(angle)) * skew @ skew
    pose[:3, 3] = (0.1, -2.0, 3.5)
    cases = [
        (conv.joint_state_to_cdr(joints), conv.joint_state_to_msg(joints, backend), "JointState"),
        (conv.joint_state_to_cdr(empty), conv.joint_state_to_msg(empty, backend), "JointState"),
        (conv.kinematics_to_cdr(kinematics), conv.kinematics_to_msg(kinematics, backend), "J"),
        (conv.torques_to_cdr(torques), conv.torques_to_msg(torques, backend), "JointTorques"),
        (conv.muscles_to_cdr(muscles), conv.muscles_to_msg(muscles, backend), "MuscleForces"),
        (conv.timing_to_cdr(timing), conv.timing_to_msg(timing, backend), "StageTimings"),
        (
            conv.pose_to_cdr(pose, 10, frame_id),
            conv.pose_to_msg(pose, 10, frame_id, backend),
            "PoseStamped",
        ),
    ]
    types = {
        "JointState": "sensor_msgs/msg/JointState",
        "J": "rgbd_msgs/msg/JointKinematics",
        "PoseStamped": "geometry_msgs/msg/PoseStamped",
    }
    for written, msg, kind in cases:
        type_name = types.get(kind, f"rgbd_msgs/msg/{kind}")
        assert written == bytes(typestore.serialize_cdr(msg, type_name)), type_name


def test_biomech_outputs_reject_length_mismatch(backend):
    msg = conv.torques_to_msg(biomech_samples()[1], backend)
    msg.name = ["a"]
    with pytest.raises(conv.ConversionError, match=r"effort has shape \(3,\); expected \(1,\)"):
        conv.torques_from_msg(msg)


@pytest.mark.parametrize("frame_id", ["", "cam", "camera_color_optical_frame"])
def test_cdr_writer_writes_what_rclpy_reads(frame_id):
    """A geometry_msgs/PolygonStamped written field by field (header, a sequence of float32
    points after a string of any length: every padding) decodes with rclpy's deserializer."""
    from geometry_msgs.msg import PolygonStamped
    from rclpy.serialization import deserialize_message

    points = np.arange(12, dtype=np.float32).reshape(4, 3) * 0.5
    cdr = conv.CdrWriter()
    cdr.header(3_000_000_123, frame_id)
    cdr.uint32(len(points))
    cdr.float32s(points.reshape(-1))
    msg = deserialize_message(cdr.data(), PolygonStamped)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 123)
    assert msg.header.frame_id == frame_id
    np.testing.assert_array_equal([(p.x, p.y, p.z) for p in msg.polygon.points], points)
