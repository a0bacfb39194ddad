"""`rgbd_camera camera` for real: RealSense SDK file through pyrealsense2, synthetic, no device.

The RealSense recording is written by the test (`write_sdk_bag`) from known
frames; what the node publishes is compared with those frames.
"""

import re
import time
from typing import ClassVar

import numpy as np
import pytest
from conftest import spin_until
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data

from rgbd_camera import conversions as conv
from rgbd_camera.frames import CameraIntrinsics, RgbdFrame
from rgbd_camera.realsense import write_sdk_bag

INTRINSICS = CameraIntrinsics(848, 480, 420.0, 419.5, 424.0, 240.0, "plumb_bob", (0.0,) * 5)
N_FRAMES = 20


def known_frames():
    v, u = np.mgrid[0:480, 0:848]
    out = []
    for i in range(N_FRAMES):
        color = np.zeros((480, 848, 3), np.uint8)
        color[..., 0] = (u + 3 * i) % 256
        color[..., 2] = v % 256
        depth = (900 + u // 2 + i).astype(np.uint16)
        out.append(RgbdFrame(i, i, color, depth, 0.001, INTRINSICS))
    return out


class Collector:
    """Subscribes to the camera topics (sensor-data QoS) in the test process."""

    TOPICS: ClassVar[dict[str, str]] = {
        "/camera/rgbd": "rgbd_msgs/msg/RGBD",
        "/camera/camera/color/image_raw": "sensor_msgs/msg/Image",
        "/camera/camera/color/camera_info": "sensor_msgs/msg/CameraInfo",
        "/camera/camera/aligned_depth_to_color/image_raw": "sensor_msgs/msg/Image",
    }

    def __init__(self, context):
        self.node = Node("camera_probe", context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.messages = {t: [] for t in self.TOPICS}
        backend = conv.RclpyBackend()
        for topic, kind in self.TOPICS.items():
            self.node.create_subscription(
                backend.message_class(kind), topic, self._store(topic), qos_profile_sensor_data
            )

    def _store(self, topic):
        def store(msg):
            self.messages[topic].append(msg)

        return store

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()


@pytest.fixture
def collector(ros_context):
    c = Collector(ros_context)
    yield c
    c.close()


def test_realsense_file_through_pyrealsense2(tmp_path, collector, start_executable):
    bag = tmp_path / "recording.bag"
    originals = known_frames()
    write_sdk_bag(bag, originals)
    camera = start_executable(
        "rgbd_camera",
        "camera",
        "--ros-args",
        "-p",
        "source:=realsense_file",
        "-p",
        f"path:={bag}",
        "-p",
        "rate_hz:=20.0",
        "-p",
        "wait_for_subscriber_s:=20.0",
    )
    spin_until(collector.executor, lambda: camera.process.poll() is not None, 90.0)
    spin_until(collector.executor, lambda: False, 0.5)
    assert camera.stop() == 0, camera.output[-2000:]
    frames = [conv.rgbd_from_msg(m, copy=True) for m in collector.messages["/camera/rgbd"]]
    # pyrealsense2's pipeline can drop a file's first frameset on a busy machine (measured
    # with both cores loaded: 1 of 15-20 playbacks, even with the playback device set to
    # non-real-time before the pipeline starts); every later frame must arrive, in order
    numbers = [f.frame_number for f in frames]
    complete = list(range(N_FRAMES))
    assert numbers in (complete, complete[1:]), (numbers, camera.output[-2000:])
    by_number = {f.frame_number: f for f in originals}
    for frame in frames:
        original = by_number[frame.frame_number]
        np.testing.assert_array_equal(frame.color, original.color)
        valid = frame.depth > 0
        assert valid.mean() > 0.95
        difference = np.abs(frame.depth[valid].astype(int) - original.depth[valid].astype(int))
        assert np.percentile(difference, 99) <= 1
        assert frame.depth_scale_m == pytest.approx(0.001, rel=1e-6)
        assert (frame.intrinsics.fx, frame.intrinsics.ppy) == pytest.approx((420.0, 240.0))
        assert frame.frame_id == "camera_color_optical_frame"
        assert abs(frame.stamp_ns - time.time_ns()) < 120e9  # live stamps (restamp default)
    color = collector.messages["/camera/camera/color/image_raw"]
    depth = collector.messages["/camera/camera/aligned_depth_to_color/image_raw"]
    assert color and depth and collector.messages["/camera/camera/color/camera_info"]
    assert color[0].encoding == "bgr8" and depth[0].encoding == "16UC1"
    assert color[0].header.frame_id == "camera_color_optical_frame"
    assert f"'published': {len(frames)}" in camera.output


def test_synthetic_source_streams_at_its_rate(collector, start_executable):
    camera = start_executable(
        "rgbd_camera",
        "camera",
        "--ros-args",
        "-p",
        "source:=synthetic",
        "-p",
        "rate_hz:=30.0",
        "-p",
        "publish_compat_topics:=false",
    )
    spin_until(collector.executor, lambda: len(collector.messages["/camera/rgbd"]) >= 30, 90.0)
    assert camera.stop() == 0
    msgs = collector.messages["/camera/rgbd"]
    numbers = [int(m.frame_number) for m in msgs]
    assert numbers == sorted(numbers) and len(msgs) >= 30
    stamps = np.array([conv.stamp_from_msg(m) for m in msgs[-20:]])
    assert np.median(np.diff(stamps)) == pytest.approx(1e9 / 30, rel=0.2)
    assert not collector.messages["/camera/camera/color/image_raw"]
    assert "'sent_for_live_views': 0" in camera.output  # no one subscribed to the copy


def test_the_throttled_copy_carries_some_frames_at_its_rate(collector, start_executable):
    """`/camera/rgbd_throttle` while subscribed: frames of `/camera/rgbd` (the same content),
    at `throttle_rate_hz`, a third of the 30 frames per second here."""
    backend = conv.RclpyBackend()
    throttled = []
    collector.node.create_subscription(
        backend.message_class("rgbd_msgs/msg/RGBD"),
        "/camera/rgbd_throttle",
        throttled.append,
        qos_profile_sensor_data,
    )
    camera = start_executable(
        "rgbd_camera",
        "camera",
        "--ros-args",
        "-p",
        "source:=synthetic",
        "-p",
        "rate_hz:=30.0",
        "-p",
        "throttle_rate_hz:=10.0",
        "-p",
        "publish_compat_topics:=false",
    )
    spin_until(collector.executor, lambda: len(collector.messages["/camera/rgbd"]) >= 90, 90.0)
    assert camera.stop() == 0
    full = {int(m.frame_number): m for m in collector.messages["/camera/rgbd"]}
    numbers = [int(m.frame_number) for m in throttled]
    assert numbers == sorted(set(numbers)) and set(numbers) <= set(full), numbers
    window = [n for n in full if numbers and numbers[0] <= n <= numbers[-1]]
    assert 0.25 <= len(numbers) / len(window) <= 0.4, (len(numbers), len(window))
    stamps = np.array([conv.stamp_from_msg(m) for m in throttled])
    assert np.median(np.diff(stamps)) == pytest.approx(1e8, rel=0.25)  # 10 Hz
    for msg in throttled[:3]:
        copy, original = conv.rgbd_from_msg(msg), conv.rgbd_from_msg(full[int(msg.frame_number)])
        np.testing.assert_array_equal(copy.color, original.color)
        np.testing.assert_array_equal(copy.depth, original.depth)
    sent = int(re.search(r"'sent_for_live_views': (\d+)", camera.output).group(1))
    assert sent >= len(throttled)  # counted by the camera (it ran on after the last taken)


def test_no_device_is_reported_and_retried_until_ctrl_c(start_executable):
    camera = start_executable(
        "rgbd_camera",
        "camera",
        "--ros-args",
        "-p",
        "source:=realsense",
        "-p",
        "retry_period_s:=0.5",
    )
    camera.wait_for(r"no RealSense device is connected.*\(no_device: [2-9]", 60.0)
    assert camera.process.poll() is None  # still running, waiting for a camera
    assert camera.stop() == 0
    attempts = re.search(r"'connection_attempts': (\d+)", camera.output)
    assert attempts and int(attempts.group(1)) >= 2, camera.output


def test_bad_camera_parameters_fail_at_start_up(start_executable):
    camera = start_executable("rgbd_camera", "camera", "--ros-args", "-p", "source:=kinect")
    assert camera.process.wait(timeout=30) == 2
    camera.stop()
    assert "source 'kinect'" in camera.output
    camera = start_executable(
        "rgbd_camera",
        "camera",
        "--ros-args",
        "-p",
        "source:=synthetic",
        "-p",
        "wait_for_topic:=/markers",
    )
    assert camera.process.wait(timeout=30) == 2
    camera.stop()
    assert "wait_for_topic '/markers' is not an output" in camera.output


def test_tracker_on_realsense_topics_from_an_sdk_recording(tmp_path, collector, start_executable):
    """A synthetic session as a RealSense recording -> camera node (realsense2_camera topics)
    -> tracker paired by stamp -> /markers with the upper markers detected."""
    import yaml
    from rosbags.highlevel import AnyReader

    from biomech_pipeline.synthetic_session import SessionSettings, write_session
    from rgbd_camera.typestore import rgbd_typestore

    out = tmp_path / "session"
    write_session(
        out,
        SessionSettings(duration_s=1.5, preset="easy", seed=4, camera_topics=False),
        progress=False,
    )
    labels = yaml.safe_load((out / "labels.yaml").read_text(encoding="utf-8"))
    with AnyReader([out / "session"], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if c.topic == "/camera/rgbd"]
        frames = [
            conv.rgbd_from_msg(reader.deserialize(raw, c.msgtype), copy=True)
            for c, _, raw in reader.messages(connections=connections)
        ]
    frames = [f for f in frames if f.frame_number >= labels["frame_number"]]
    write_sdk_bag(tmp_path / "session.bag", frames)
    first_frame_labels = tmp_path / "labels.yaml"  # the recording starts at the labelled frame
    first_frame_labels.write_text(yaml.safe_dump({"markers": labels["markers"]}), encoding="utf-8")
    tracker = start_executable(
        "marker_tracker",
        "tracker",
        "--ros-args",
        "-p",
        f"config_file:={out / 'tracker.yaml'}",
        "-p",
        f"labels_file:={first_frame_labels}",
        "-p",
        "input_mode:=separate",
    )
    markers = []
    backend = conv.RclpyBackend()
    collector.node.create_subscription(
        backend.message_class("rgbd_msgs/msg/MarkerArray"), "/markers", markers.append, 10
    )
    spin_until(collector.executor, lambda: collector.node.count_publishers("/markers") > 0, 30.0)
    # streaming starts once both the collector and the tracker subscribe to the color topic
    camera = start_executable(
        "rgbd_camera",
        "camera",
        "--ros-args",
        "-p",
        "source:=realsense_file",
        "-p",
        f"path:={tmp_path / 'session.bag'}",
        "-p",
        "rate_hz:=15.0",
        "-p",
        "wait_for_subscriber_s:=30.0",
        "-p",
        "wait_for_topic:=/camera/camera/color/image_raw",
        "-p",
        "wait_for_count:=2",
    )
    spin_until(collector.executor, lambda: camera.process.poll() is not None, 120.0)
    spin_until(collector.executor, lambda: False, 1.0)
    assert camera.stop() == 0 and tracker.stop() == 0, tracker.output[-2000:]
    color_stamps = {
        conv.stamp_from_msg(m) for m in collector.messages["/camera/camera/color/image_raw"]
    }
    assert len(markers) >= 0.8 * (len(frames) - 1), tracker.output[-2000:]
    upper = ("xiph", "ster", "clavsc", "clavac", "delt")
    for msg in markers:
        assert conv.stamp_from_msg(msg) in color_stamps  # stamped like the frame it came from
        status = {m.name: m.status for m in msg.markers}
        assert all(status[n] == 1 for n in upper), status
