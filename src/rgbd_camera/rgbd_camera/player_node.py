"""`rgbd_camera player`: replay a recorded session (rosbag2) into the ROS graph.

Publishes each recorded message's bytes unchanged, on its recorded topic,
type and QoS, at the recorded pace (scaled by `rate`), and every RGBD topic's frames
also on `<topic>_throttle` at `throttle_rate_hz` while subscribed (for live views, as
the camera node does), optionally looping,
from a start offset, for a topic selection, with `/clock` (bag time). It
can wait for subscribers on chosen topics first, so a freshly started graph
misses nothing. At the end of the bag (no loop) it logs the counts and exits 0.
A recorded topic is published relative to the node's namespace (`/camera/rgbd` of a bag
goes to /station1/camera/rgbd under `__ns:=/station1`, to /camera/rgbd in the root), so a
session replays into a namespaced graph; settings name topics as the bag does.
"""

from __future__ import annotations

import threading
import time

from rclpy.node import Node

from rgbd_camera.playback import (
    BagPlayback,
    PlaybackError,
    PlaybackSettings,
    set_header_stamp,
)
from rgbd_camera.ros_node import (
    GuardedThread,
    NodeConfigError,
    ThrottledCopy,
    dataclass_parameters,
    declare_parameters,
    flush_outputs,
    message_class,
    output_publisher,
    qos_profile,
    run_node,
)
from rgbd_camera.topics import THROTTLE_SUFFIX, relative

RGBD_TYPE = "rgbd_msgs/msg/RGBD"


class PlayerNode(Node):
    """Publishes a bag's messages on a background thread."""

    def __init__(self) -> None:
        super().__init__("player")
        self.settings: PlaybackSettings = declare_parameters(self, PlaybackSettings())
        try:
            self.playback = BagPlayback(self.settings)
        except PlaybackError as err:
            raise NodeConfigError(str(err)) from err
        self.publishers_by_topic = {
            t.name: output_publisher(
                self, message_class(t.msgtype), relative(t.name), qos_profile(t.qos)
            )
            for t in self.playback.topics
        }
        self.throttled = {
            t.name: ThrottledCopy(
                self,
                message_class(t.msgtype),
                relative(t.name),
                qos_profile(t.qos),
                self.settings.throttle_rate_hz,
            )
            for t in self.playback.topics
            if t.msgtype == RGBD_TYPE and self.settings.throttle_rate_hz > 0
        }
        self.clock_publisher = None
        if self.settings.publish_clock:
            from rosgraph_msgs.msg import Clock

            self.clock_publisher = output_publisher(self, Clock, "/clock", 10)
            self._clock_class = Clock
        self.published = dict.fromkeys(self.publishers_by_topic, 0)
        self._stop = threading.Event()
        self._thread = GuardedThread(self, self._play, "playback")
        self.workers = (self._thread,)
        self._thread.start()
        listed = ", ".join(f"{t.name} ({t.count})" for t in self.playback.topics)
        self.get_logger().info(f"playing {self.settings.bag}: {listed}")

    def _wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.settings.wait_timeout_s
        needed = self.settings.min_subscribers
        waiting = [t for t in self.settings.wait_for_topics if t in self.publishers_by_topic]
        while waiting and time.monotonic() < deadline and not self._stop.is_set():
            waiting = [
                t for t in waiting if self.publishers_by_topic[t].get_subscription_count() < needed
            ]
            time.sleep(0.05)
        if waiting:
            self.get_logger().warning(f"no subscriber on {waiting} after the wait; playing anyway")

    def _play(self) -> None:
        self._stop.wait(self.settings.delay_s)
        self._wait_for_subscribers()
        self.get_logger().info("publishing")
        while not self._stop.is_set():
            start = time.monotonic()
            restamp = {
                t.name: self.playback.has_header(t.name) and self.settings.restamp
                for t in self.playback.topics
            }
            for topic, raw, time_ns, due_s in self.playback.messages():
                delay = start + due_s - time.monotonic()
                if delay > 0 and self._stop.wait(delay):
                    return
                if restamp[topic]:
                    raw = set_header_stamp(raw, time.time_ns())
                if self.clock_publisher is not None:
                    clock = self._clock_class()
                    clock.clock.sec, clock.clock.nanosec = divmod(time_ns, 1_000_000_000)
                    self.clock_publisher.publish(clock)
                self.publishers_by_topic[topic].publish(raw)
                self.published[topic] += 1
                if topic in self.throttled:
                    self.throttled[topic].offer(raw)
            if not self.settings.loop:
                break
        if not self._stop.is_set():
            flush_outputs(self)  # the reliable topics' last messages reach their readers
            throttled = {t + THROTTLE_SUFFIX: c.published for t, c in self.throttled.items()}
            self.get_logger().info(
                f"end of bag; published {self.published}, for live views {throttled}"
            )
            self.context.try_shutdown()

    def destroy_node(self) -> None:
        """Stop the playback thread, close the bag."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        self.playback.close()
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run rgbd_camera player --ros-args -p bag:=SESSION`."""
    return run_node(
        PlayerNode, __doc__.splitlines()[0], argv, dataclass_parameters(PlaybackSettings())
    )


if __name__ == "__main__":
    raise SystemExit(main())
