"""Session replay without ROS: which messages of a rosbag2 to publish, and when.

`BagPlayback(settings)` opens a rosbag2 (mcap or sqlite3) with rosbags,
selects topics, and yields `(topic, raw_cdr_bytes, bag_time_ns,
due_s)` in bag-time order, where `due_s` is the time to publish it in
seconds after the start of playback (bag time scaled by 1 / rate, starting
at the start offset). Raw bytes are passed through unchanged — a player
publishes exactly what was recorded — except with `restamp`, where a player
sets the top-level header stamp to the publish time (`set_header_stamp`), as
a live driver stamps its frames (for latency figures).
Topics keep their recorded QoS (`offered_qos_profiles`; SENSOR_DATA for
camera topics and DEFAULT for the others when the bag does not say).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from rgbd_camera.qos import QosSpec
from rgbd_camera.settings import setting


class PlaybackError(ValueError):
    """A bag or a playback setting that cannot be used."""


@dataclass(frozen=True)
class PlaybackSettings:
    """What to replay and how."""

    bag: str = setting("", "rosbag2 folder to replay (mcap or sqlite3)")
    rate: float = setting(1.0, "playback speed factor (2.0 = twice as fast)")
    loop: bool = setting(False, "start again at the end")
    start_offset_s: float = setting(0.0, "skip this much of the bag (s)")
    topics: tuple[str, ...] = setting((), "topics to replay (empty: all)")
    exclude_topics: tuple[str, ...] = setting((), "topics never replayed")
    publish_clock: bool = setting(False, "publish /clock with the bag time")
    delay_s: float = setting(0.0, "wait this long before playing (s)")
    wait_for_topics: tuple[str, ...] = setting(
        (), "topics that need a subscriber before playback starts"
    )
    min_subscribers: int = setting(1, "subscribers each of those topics needs")
    wait_timeout_s: float = setting(15.0, "longest wait for those subscribers (s)")
    restamp: bool = setting(
        False, "stamp top-level headers with the publish time (live-like replay, latency)"
    )
    throttle_rate_hz: float = setting(
        15.0,
        "rate of <topic>_throttle for each rgbd_msgs/RGBD"
        " topic, a copy of some frames for live views, sent only"
        " while subscribed (Hz; 0: none)",
    )

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise PlaybackError(f"rate = {self.rate}; expected > 0")
        if self.start_offset_s < 0:
            raise PlaybackError(f"start_offset_s = {self.start_offset_s}; expected >= 0")
        if self.delay_s < 0:
            raise PlaybackError(f"delay_s = {self.delay_s}; expected >= 0")
        if self.throttle_rate_hz < 0:
            raise PlaybackError(f"throttle_rate_hz = {self.throttle_rate_hz}; expected >= 0")


@dataclass(frozen=True)
class PlaybackTopic:
    """A topic of the bag: message type, QoS to publish it with, message count."""

    name: str
    msgtype: str
    qos: QosSpec
    count: int


def default_qos(topic: str) -> QosSpec:
    """QoS for a topic whose bag connection recorded none."""
    sensor = topic.startswith("/camera") or topic.endswith(("image_raw", "annotated_image"))
    return QosSpec.named("SENSOR_DATA" if sensor else "DEFAULT")


def set_header_stamp(cdr: bytes, stamp_ns: int) -> bytes:
    """CDR bytes of a message whose first field is a std_msgs/Header, with a new stamp (ns).

    The stamp (int32 sec, uint32 nanosec) follows the 4-byte encapsulation
    header; its byte order is given by the encapsulation (0x0001 little endian).
    One copy of the message (a 2 MB frame: 0.05 ms, half of a bytearray's two).
    """
    if stamp_ns < 0:
        raise PlaybackError(f"stamp {stamp_ns} ns is negative")
    order = "<" if cdr[1] == 1 else ">"
    stamp = struct.pack(order + "iI", *divmod(int(stamp_ns), 1_000_000_000))
    return b"".join((cdr[:4], stamp, memoryview(cdr)[12:]))


class BagPlayback:
    """The replay schedule of one bag."""

    def __init__(self, settings: PlaybackSettings) -> None:
        from rosbags.rosbag2 import Reader

        if not settings.bag:
            raise PlaybackError("no bag given (parameter 'bag')")
        path = Path(settings.bag)
        if not path.exists():
            raise PlaybackError(f"bag {path} does not exist")
        self.settings = settings
        try:
            self._reader = Reader(path)
            self._reader.open()
        except Exception as err:  # rosbags raises several unrelated types for bad bags
            raise PlaybackError(f"cannot open bag {path}: {err}") from err
        wanted = set(settings.topics)
        available = {c.topic for c in self._reader.connections}
        missing = sorted(wanted - available)
        if missing:
            self._reader.close()
            raise PlaybackError(f"topics {missing} are not in {path}; it has {sorted(available)}")
        self._connections = [
            c
            for c in self._reader.connections
            if (not wanted or c.topic in wanted) and c.topic not in settings.exclude_topics
        ]
        topics: dict[str, PlaybackTopic] = {}
        for c in self._connections:
            profiles = c.ext.offered_qos_profiles
            qos = QosSpec.from_profile(profiles[0]) if profiles else default_qos(c.topic)
            previous = topics.get(c.topic)
            count = c.msgcount + (previous.count if previous else 0)
            topics[c.topic] = PlaybackTopic(c.topic, c.msgtype, qos, count)
        self.topics = tuple(topics.values())
        self._with_header = {
            c.topic
            for c in self._connections
            if c.msgdef.data.lstrip().startswith(("std_msgs/Header header", "Header header"))
        }
        self.start_ns = self._reader.start_time
        self.duration_ns = self._reader.duration

    def messages(self) -> Iterator[tuple[str, bytes, int, float]]:
        """(topic, raw bytes, bag time ns, due s after start) of one pass (see module doc)."""
        offset_ns = round(self.settings.start_offset_s * 1e9)
        first = self.start_ns + offset_ns
        if not self._connections:
            return
        scale = 1e-9 / self.settings.rate
        for connection, time_ns, raw in self._reader.messages(self._connections, start=first):
            yield connection.topic, bytes(raw), time_ns, (time_ns - first) * scale

    def has_header(self, topic: str) -> bool:
        """True when the topic's messages start with a std_msgs/Header (restampable)."""
        return topic in self._with_header

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()
