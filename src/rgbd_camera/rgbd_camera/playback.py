"""Session replay without ROS: which messages of a rosbag2 to publish, and when.

`BagPlayback(settings)` opens a rosbag2 (mcap or sqlite3) with rosbags,
selects topics, and yields `(topic, raw_cdr_bytes, bag_time_ns,
due_s)` in bag-time order, where `due_s` is the time to publish it in
seconds after the start of playback (bag time scaled by 1 / rate, starting
at the start offset). Raw bytes are passed through unchanged — a player
publishes exactly what was recorded — except with `restamp`, where only the
top-level header stamp is shifted (live-like stamps, for latency figures).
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
    wait_for_topics: tuple[str, ...] = setting(
        (), "topics that need a subscriber before playback starts"
    )
    wait_timeout_s: float = setting(15.0, "longest wait for those subscribers (s)")
    restamp: bool = setting(
        False, "shift top-level header stamps so the bag's start is the playback start"
    )

    def __post_init__(self) -> None:
        if not self.rate > 0:
            raise PlaybackError(f"rate = {self.rate}; expected > 0")
        if self.start_offset_s < 0:
            raise PlaybackError(f"start_offset_s = {self.start_offset_s}; expected >= 0")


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


def shift_header_stamp(cdr: bytes, shift_ns: int) -> bytes:
    """CDR bytes of a message whose first field is a std_msgs/Header, stamp + shift_ns.

    The stamp (int32 sec, uint32 nanosec) follows the 4-byte encapsulation
    header; its byte order is given by the encapsulation (0x0001 little endian).
    """
    order = "<" if cdr[1] == 1 else ">"
    sec, nanosec = struct.unpack_from(order + "iI", cdr, 4)
    total = sec * 1_000_000_000 + nanosec + int(shift_ns)
    if total < 0:
        raise PlaybackError(f"a shifted stamp would be negative ({total} ns)")
    out = bytearray(cdr)
    struct.pack_into(order + "iI", out, 4, *divmod(total, 1_000_000_000))
    return bytes(out)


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
            c for c in self._reader.connections
            if (not wanted or c.topic in wanted) and c.topic not in settings.exclude_topics
        ]  # fmt: skip
        topics: dict[str, PlaybackTopic] = {}
        for c in self._connections:
            profiles = c.ext.offered_qos_profiles
            qos = QosSpec.from_rosbags(profiles[0]) if profiles else default_qos(c.topic)
            previous = topics.get(c.topic)
            count = c.msgcount + (previous.count if previous else 0)
            topics[c.topic] = PlaybackTopic(c.topic, c.msgtype, qos, count)
        self.topics = tuple(topics.values())
        self._with_header = {
            c.id for c in self._connections
            if c.msgdef.data.lstrip().startswith(("std_msgs/Header header", "Header header"))
        }  # fmt: skip
        self.start_ns = self._reader.start_time
        self.duration_ns = self._reader.duration

    def messages(self, playback_start_ns: int = 0) -> Iterator[tuple[str, bytes, int, float]]:
        """(topic, raw bytes, bag time ns, due s after start) of one pass (see module doc).

        With `restamp`, messages starting with a std_msgs/Header get that stamp
        shifted by (playback_start_ns - bag time of the first played message);
        the pace is unchanged only at rate 1.
        """
        offset_ns = round(self.settings.start_offset_s * 1e9)
        first = self.start_ns + offset_ns
        if not self._connections:
            return
        scale = 1e-9 / self.settings.rate
        shift_ns = playback_start_ns - first
        for connection, time_ns, raw in self._reader.messages(self._connections, start=first):
            data = bytes(raw)
            if self.settings.restamp and connection.id in self._with_header:
                data = shift_header_stamp(data, shift_ns)
            yield connection.topic, data, time_ns, (time_ns - first) * scale

    def close(self) -> None:
        """Close the bag."""
        self._reader.close()
