"""Live frames for the set-up page: the newest frames of an `rgbd_msgs/RGBD` topic.

`LiveFrames(topic, keep)` subscribes (sensor-data QoS, serialized: a frame is
decoded only when the page asks for it), keeps the newest `keep` frames
(their frame numbers read from the bytes), and
offers the page the same interface as a bag (`numbers`, `frame(n)`,
`close()`); `python -m marker_tracker.commands.setup_gui --live` uses it. A message
too short to hold a frame number is skipped and counted (`skipped`); if the
subscription's thread fails all the same, the page is told why (`numbers`
raises) instead of showing old frames as if the camera had stopped.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions

from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.ros_node import message_class


class LiveFrames:
    """The newest frames of a topic, by frame number."""

    def __init__(self, topic: str = topics.in_root(topics.RGBD), keep: int = 30) -> None:
        self._context = rclpy.Context()
        # the page's server handles Ctrl-C itself (KeyboardInterrupt, then close()); rclpy's
        # own signal handling thread, left running at exit, aborted the process
        rclpy.init(context=self._context, signal_handler_options=SignalHandlerOptions.NO)
        self._node = rclpy.create_node("setup_gui", context=self._context)
        self._class = message_class("rgbd_msgs/msg/RGBD")
        self._raw: OrderedDict[int, bytes] = OrderedDict()
        self._keep = keep
        self._lock = threading.Lock()
        self._node.create_subscription(
            self._class, topic, self._on_frame, qos_profile_sensor_data, raw=True
        )
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self._node)
        self.skipped = 0
        self.error: BaseException | None = None
        self._closing = False
        self._thread = threading.Thread(target=self._spin, name="live-frames", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            self._executor.spin()
        except Exception as err:  # the page says it; nothing else would
            if not self._closing:
                self.error = err

    def _on_frame(self, raw: bytes) -> None:
        try:
            number = conv.stamp_and_number_from_cdr(raw)[1]
        except conv.ConversionError:
            self.skipped += 1
            return
        with self._lock:
            self._raw[number] = raw
            while len(self._raw) > self._keep:
                self._raw.popitem(last=False)

    @property
    def numbers(self) -> list[int]:
        """Frame numbers held, oldest first (empty until the first frame arrives)."""
        if self.error is not None:
            from marker_tracker.setup_app import SetupError

            raise SetupError(f"live frames stopped: {self.error!r}")
        with self._lock:
            return list(self._raw)

    def frame(self, number: int) -> object:
        """The decoded frame with this number (ValueError once it is no longer held)."""
        with self._lock:
            raw = self._raw.get(number)
        if raw is None:
            raise ValueError(f"frame {number} is no longer held; choose a newer one")
        return conv.rgbd_from_msg(deserialize_message(raw, self._class), copy=True)

    def close(self) -> None:
        """Stop the subscription and the ROS context."""
        self._closing = True
        self._executor.shutdown()
        self._thread.join(timeout=5.0)
        self._node.destroy_node()
        rclpy.try_shutdown(context=self._context)
