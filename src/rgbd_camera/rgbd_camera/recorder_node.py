"""`rgbd_camera recorder`: record chosen topics of the graph into a rosbag2.

Subscribes (serialized, no deserialization) to each topic in `topics` as
soon as discovery shows a publisher for it, with a QoS compatible with all
its publishers (best effort if any publisher is best effort), and stores
the received bytes with their receive time (DDS's reception stamp, system
clock) and the publishers' QoS (Jazzy metadata; the bag plays with
`rgbd_camera player` and `ros2 bag play`). The subscriptions belong to a second
node, `recorder_inputs`, that no executor spins: every `poll_period_s` the
recorder takes what each holds (its `depth` bounds what may wait) and writes it
in reception order. A message that wakes a process costs more CPU on these
machines than writing it (~0.1-0.2 ms after an idle 16 ms, ~0.01 ms warm), and the
graph's outputs come at ~500 messages a second. Ctrl-C or SIGTERM closes the bag
properly, after writing what DDS had delivered and was not yet taken
(`rgbd_camera.ros_node.finish`): nothing received is lost. Every `flush_period_s`
what was written goes to disk, so a recorder killed hard (SIGKILL, power loss)
leaves a bag that `python -m rgbd_camera.commands.bag_info BAG --repair` makes
readable with every message written up to that period before the kill. Relative
names in `topics` follow the node's namespace (`markers` under `__ns:=/station1`
records /station1/markers); the bag keeps the full names.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from rclpy.node import Node

from rgbd_camera.qos import QosSpec
from rgbd_camera.recording import BagRecorder, RecordingError
from rgbd_camera.ros_node import (
    NodeConfigError,
    dataclass_parameters,
    declare_parameters,
    inputs_node,
    log_final,
    message_class,
    qos_profile,
    run_node,
    take_waiting_received,
    unused_callback,
)
from rgbd_camera.settings import setting
from rgbd_camera.topics import THROTTLE_SUFFIX

# topics of every node, not of the session: left out of `all_topics`
GRAPH_TOPICS = ("/rosout", "/parameter_events")


@dataclass(frozen=True)
class RecorderSettings:
    """What to record, where."""

    output: str = setting("", "rosbag2 folder to create")
    topics: tuple[str, ...] = setting((), "topics to record (relative: in the namespace)")
    all_topics: bool = setting(
        False,
        "record every topic that appears (but /rosout, /parameter_events and the"
        " *_throttle copies for live views)",
    )
    storage: str = setting("mcap", "bag storage: mcap or sqlite3")
    discovery_period_s: float = setting(0.5, "how often to look for new publishers (s)")
    depth: int = setting(100, "subscription queue depth (messages; hold a poll period's)")
    poll_period_s: float = setting(0.05, "how often the messages that arrived are written (s)")
    flush_period_s: float = setting(
        0.5, "how often what was written is put on disk (s): a killed recorder loses at most this"
    )


def wanted_topics(settings: RecorderSettings, available: tuple[str, ...]) -> tuple[str, ...]:
    """The topics to record of those `available`: the listed ones, or with `all_topics`
    every one but the graph's own and the throttled copies for live views."""
    if not settings.all_topics:
        return settings.topics
    return tuple(t for t in available if t not in GRAPH_TOPICS and not t.endswith(THROTTLE_SUFFIX))


class RecorderNode(Node):
    """Subscribes to topics as they appear and writes what arrives."""

    def __init__(self) -> None:
        super().__init__("recorder")
        settings: RecorderSettings = declare_parameters(self, RecorderSettings())
        try:  # rcl's RCLError (a RuntimeError) names the rule a topic name breaks
            resolved = tuple(map(self.resolve_topic_name, settings.topics))
        except RuntimeError as err:
            raise NodeConfigError(f"topics {list(settings.topics)}: {err}") from err
        self.settings = replace(settings, topics=resolved)
        if not self.settings.output or not (self.settings.topics or self.settings.all_topics):
            raise NodeConfigError(
                "set 'output' (a new bag folder) and 'topics' (a list) or 'all_topics'"
            )
        try:
            self.recorder = BagRecorder(self.settings.output, self.settings.storage)
        except RecordingError as err:
            raise NodeConfigError(str(err)) from err
        if not 0 < self.settings.poll_period_s <= 1.0:
            raise NodeConfigError(f"poll_period_s is {self.settings.poll_period_s}; 0 < it <= 1")
        self.inputs = inputs_node(self)
        self._recorded: dict[str, object] = {}
        self._discover()
        self.create_timer(self.settings.discovery_period_s, self._discover)
        self.create_timer(self.settings.poll_period_s, self._write_waiting)
        self.drains = [self._write_waiting]  # what arrives while it stops (`finish`)
        if self.settings.flush_period_s > 0:
            self.create_timer(self.settings.flush_period_s, self.recorder.flush)
        wanted = "every topic" if self.settings.all_topics else list(self.settings.topics)
        self.get_logger().info(f"recording {wanted} into {self.settings.output}")

    def _discover(self) -> None:
        types = dict(self.get_topic_names_and_types())
        for topic in wanted_topics(self.settings, tuple(types)):
            if topic in self._recorded or topic not in types:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            msgtype = types[topic][0]
            offered = tuple(QosSpec.from_profile(p.qos_profile) for p in publishers)
            try:
                self.recorder.add_topic(topic, msgtype, offered)
            except RecordingError as err:
                self.get_logger().error(f"not recording {topic}: {err}")
                self._recorded[topic] = None
                continue
            best_effort = any(q.reliability == "best_effort" for q in offered)
            latched = all(q.durability == "transient_local" for q in offered)
            qos = QosSpec(
                "best_effort" if best_effort else "reliable",
                "transient_local" if latched else "volatile",
                "keep_last",
                self.settings.depth,
            )
            self._recorded[topic] = self.inputs.create_subscription(
                message_class(msgtype), topic, unused_callback, qos_profile(qos), raw=True
            )
            self.get_logger().info(f"recording {topic} ({msgtype}, {qos.reliability})")

    def _write_waiting(self) -> int:
        """Every message that arrived since the last poll, in reception order; how many."""
        batch = [
            (received_ns, topic, raw)
            for topic, subscription in self._recorded.items()
            if subscription is not None
            for raw, received_ns in take_waiting_received(subscription)
        ]
        batch.sort(key=lambda item: item[0])
        for received_ns, topic, raw in batch:
            self.recorder.write(topic, raw, received_ns)
        return len(batch)

    def destroy_node(self) -> None:
        """Close the bag, then the node."""
        self.recorder.close()
        self.inputs.destroy_node()
        log_final(self, f"closed {self.settings.output}: {self.recorder.counts}")
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run rgbd_camera recorder --ros-args -p output:=OUT -p topics:=[...]`."""
    return run_node(
        RecorderNode, __doc__.splitlines()[0], argv, dataclass_parameters(RecorderSettings())
    )


if __name__ == "__main__":
    raise SystemExit(main())
