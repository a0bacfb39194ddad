"""`rgbd_camera camera`: RGBD frames from a RealSense, a RealSense SDK file, a PNG folder
or a synthetic test double, on `/camera/rgbd` and realsense2_camera's topic names.

Publishes `/camera/rgbd` (rgbd_msgs/RGBD: color, depth aligned to color,
depth scale, color CameraInfo, the source's frame number), `/camera/rgbd_throttle`
(the same frames at `throttle_rate_hz`, 15, for live views; only while subscribed) and, with
`publish_compat_topics`, what realsense2_camera publishes for the same data:
`/camera/camera/color/image_raw`, `/camera/camera/color/camera_info`,
`/camera/camera/aligned_depth_to_color/image_raw` and `.../camera_info`
(frame `camera_color_optical_frame`, encodings bgr8/rgb8 and 16UC1), so
either driver can be swapped in. realsense2_camera's parameters
`rgb_camera.color_profile` / `depth_module.depth_profile` ("848,480,60"),
`align_depth.enable` and `color_qos` / `depth_qos` (SENSOR_DATA, DEFAULT)
are understood. Names are relative (`rgbd_camera.topics`): in a namespace they follow it.
With no device connected the node logs it and retries every `retry_period_s`; a finite
source ends with a summary and exit code 0.
Counts: frames published and source frame-number gaps (drops).
"""

from __future__ import annotations

import threading
import time

from rclpy.node import Node

from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.camera_sources import (
    CameraSettings,
    SourceError,
    StreamProfile,
    open_source,
    stamped_now,
)
from rgbd_camera.qos import QosError, QosSpec
from rgbd_camera.realsense import CameraError
from rgbd_camera.ros_node import (
    GuardedThread,
    NodeConfigError,
    ProblemLog,
    ThrottledCopy,
    dataclass_parameters,
    declare_parameters,
    log_final,
    message_class,
    output_publisher,
    qos_profile,
    run_node,
)

REALSENSE_PARAMETERS = (
    ("rgb_camera.color_profile", "848,480,60", "color stream W,H,FPS"),
    ("depth_module.depth_profile", "848,480,60", "depth stream W,H,FPS"),
    ("align_depth.enable", True, "align depth to color"),
    ("color_qos", "SENSOR_DATA", "QoS of the color topics and camera/rgbd"),
    ("depth_qos", "SENSOR_DATA", "QoS of the depth topics"),
    ("publish_compat_topics", True, "also publish realsense2_camera's topics"),
)


class CameraNode(Node):
    """Reads the source on a thread and publishes every frame."""

    def __init__(self) -> None:
        super().__init__("camera")
        try:
            self.settings: CameraSettings = declare_parameters(self, CameraSettings())
            values = {
                name: self.declare_parameter(name, default).value
                for name, default, _ in REALSENSE_PARAMETERS
            }
            self.profile = StreamProfile.parse(values["rgb_camera.color_profile"])
            depth_profile = StreamProfile.parse(values["depth_module.depth_profile"])
            color_qos = qos_profile(QosSpec.named(values["color_qos"]))
            depth_qos = qos_profile(QosSpec.named(values["depth_qos"]))
        except (SourceError, QosError) as err:
            raise NodeConfigError(str(err)) from err
        if depth_profile != self.profile:
            self.get_logger().warning(
                f"depth profile {depth_profile} differs from color {self.profile}; aligned depth"
                " follows the color profile"
            )
        self.align = bool(values["align_depth.enable"])
        self.compat = bool(values["publish_compat_topics"])
        image, info = (
            message_class("sensor_msgs/msg/Image"),
            message_class("sensor_msgs/msg/CameraInfo"),
        )
        self.rgbd_pub = output_publisher(
            self, message_class("rgbd_msgs/msg/RGBD"), topics.RGBD, color_qos
        )
        self.throttled = None
        if self.settings.throttle_rate_hz > 0:
            self.throttled = ThrottledCopy(
                self,
                message_class("rgbd_msgs/msg/RGBD"),
                topics.RGBD,
                color_qos,
                self.settings.throttle_rate_hz,
            )
        self.compat_pubs = {}
        if self.compat:
            self.compat_pubs = {
                "color": output_publisher(self, image, topics.COLOR_IMAGE, color_qos),
                "color_info": output_publisher(self, info, topics.COLOR_INFO, color_qos),
                "depth": output_publisher(self, image, topics.DEPTH_IMAGE, depth_qos),
                "depth_info": output_publisher(self, info, topics.DEPTH_INFO, depth_qos),
            }
        outputs = {p.topic_name: p for p in (self.rgbd_pub, *self.compat_pubs.values())}
        try:
            watched = self.resolve_topic_name(self.settings.wait_for_topic)
        except RuntimeError as err:  # rcl's RCLError: the rule the name breaks
            raise NodeConfigError(f"wait_for_topic: {err}") from err
        if watched not in outputs:
            raise NodeConfigError(
                f"wait_for_topic {self.settings.wait_for_topic!r} is not an"
                f" output; outputs: {', '.join(outputs)}"
            )
        self._watched = outputs[watched]
        self.backend = conv.RclpyBackend()
        self.problems = ProblemLog(self)
        self.counts = {"published": 0, "source_gaps": 0, "connection_attempts": 0}
        self._stop = threading.Event()
        self._thread = GuardedThread(self, self._run, "camera")
        self.workers = (self._thread,)
        self._thread.start()
        self.get_logger().info(f"camera source {self.settings.source} {self.settings.path}".strip())

    def _open(self) -> object | None:
        """The source, retrying a missing device; None when stopping."""
        while not self._stop.is_set():
            self.counts["connection_attempts"] += 1
            try:
                return open_source(self.settings, self.profile, self.align)
            except (CameraError, SourceError) as err:
                if self.settings.source != "realsense":
                    self.get_logger().error(f"cannot open the source: {err}")
                    return None
                self.problems.report(
                    "no_device", f"{err}; retrying every {self.settings.retry_period_s} s"
                )
                self._stop.wait(self.settings.retry_period_s)
        return None

    def _run(self) -> None:
        source = self._open()
        if source is None:
            if not self._stop.is_set():
                self.context.try_shutdown()
            return
        deadline = time.monotonic() + self.settings.wait_for_subscriber_s
        while (
            self._watched.get_subscription_count() < self.settings.wait_for_count
            and time.monotonic() < deadline
        ):
            if self._stop.wait(0.05):
                source.close()
                return
        period = 1.0 / source.rate_hz if self.settings.source != "realsense" else 0.0
        live_stamps = self.settings.source in ("realsense", "synthetic") or self.settings.restamp
        last_number = None
        next_due = time.monotonic()
        try:
            while not self._stop.is_set():
                try:
                    frame = source.read()
                except (CameraError, SourceError) as err:
                    self.problems.report("read_error", f"frame not read: {err}")
                    continue
                if frame is None:
                    self.get_logger().info(f"end of the source; counts {self.counts}")
                    self.context.try_shutdown()
                    return
                if last_number is not None and frame.frame_number > last_number + 1:
                    self.counts["source_gaps"] += frame.frame_number - last_number - 1
                last_number = frame.frame_number
                if period:
                    next_due += period
                    delay = next_due - time.monotonic()
                    if delay > 0 and self._stop.wait(delay):
                        return
                if live_stamps:
                    frame = stamped_now(frame, self.settings.frame_id)
                self._publish(frame)
        finally:
            source.close()

    def _publish(self, frame: object) -> None:
        message = conv.rgbd_to_msg(frame, self.backend)
        self.rgbd_pub.publish(message)
        if self.throttled is not None:
            self.throttled.offer(message)
        if self.compat:
            b, stamp, fid = self.backend, frame.stamp_ns, frame.frame_id
            info = conv.camera_info_to_msg(frame.intrinsics, b, stamp_ns=stamp, frame_id=fid)
            self.compat_pubs["color"].publish(
                conv.image_to_msg(
                    frame.color, frame.color_encoding, b, stamp_ns=stamp, frame_id=fid
                )
            )
            self.compat_pubs["color_info"].publish(info)
            self.compat_pubs["depth"].publish(
                conv.image_to_msg(frame.depth, "16UC1", b, stamp_ns=stamp, frame_id=fid)
            )
            self.compat_pubs["depth_info"].publish(info)
        self.counts["published"] += 1

    def destroy_node(self) -> None:
        """Stop reading, release the source."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=3.0)
        if self.throttled is not None:
            self.counts["sent_for_live_views"] = self.throttled.published
        log_final(self, f"camera counts: {self.counts}, problems: {self.problems.counts}")
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run rgbd_camera camera --ros-args -p source:=realsense_file -p path:=X.bag`."""
    rows = dataclass_parameters(CameraSettings()) + list(REALSENSE_PARAMETERS)
    return run_node(CameraNode, __doc__.splitlines()[0], argv, rows)


if __name__ == "__main__":
    raise SystemExit(main())
