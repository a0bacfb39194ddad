"""`rgbd_camera camera` for real: RealSense SDK file through pyrealsense2, synthetic, no device.

The RealSense recording is written by the test (`write_sdk_bag`) from known
frames; what the node publishes is compared with those frames.
"""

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
            self.node.create_subscription(backend.message_class(kind), topic,
                                          self._store(topic), qos_profile_sensor_data)  # fmt: skip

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
    camera = start_executable("rgbd_camera", "camera", "--ros-args", "-p",
                              "source:=realsense_file", "-p", f"path:={bag}",
                              "-p", "rate_hz:=20.0",
                              "-p", "wait_for_subscriber_s:=20.0")  # fmt: skip
    spin_until(collector.executor, lambda: camera.process.poll() is not None, 90.0)
    spin_until(collector.executor, lambda: False, 0.5)
    assert camera.stop() == 0, camera.output[-2000:]
    frames = [conv.rgbd_from_msg(m, copy=True) for m in collector.messages["/camera/rgbd"]]
    assert len(frames) == N_FRAMES, camera.output[-2000:]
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
    assert "'published': 20" in camera.output


def test_synthetic_source_streams_at_its_rate(collector, start_executable):
    camera = start_executable("rgbd_camera", "camera", "--ros-args", "-p", "source:=synthetic",
                              "-p", "rate_hz:=30.0",
                              "-p", "publish_compat_topics:=false")  # fmt: skip
    spin_until(collector.executor, lambda: len(collector.messages["/camera/rgbd"]) >= 30, 90.0)
    assert camera.stop() == 0
    msgs = collector.messages["/camera/rgbd"]
    numbers = [int(m.frame_number) for m in msgs]
    assert numbers == sorted(numbers) and len(msgs) >= 30
    stamps = np.array([conv.stamp_from_msg(m) for m in msgs[-20:]])
    assert np.median(np.diff(stamps)) == pytest.approx(1e9 / 30, rel=0.2)
    assert not collector.messages["/camera/camera/color/image_raw"]


def test_no_device_is_reported_and_retried_until_ctrl_c(start_executable):
    camera = start_executable("rgbd_camera", "camera", "--ros-args", "-p", "source:=realsense",
                              "-p", "retry_period_s:=0.5")  # fmt: skip
    time.sleep(4.0)
    assert camera.process.poll() is None  # still running, waiting for a camera
    assert camera.stop() == 0
    assert "no RealSense device is connected" in camera.output
    assert "'connection_attempts': " in camera.output


def test_bad_camera_parameters_fail_at_start_up(start_executable):
    camera = start_executable("rgbd_camera", "camera", "--ros-args", "-p", "source:=kinect")
    assert camera.process.wait(timeout=30) == 2
    camera.stop()
    assert "source 'kinect'" in camera.output
