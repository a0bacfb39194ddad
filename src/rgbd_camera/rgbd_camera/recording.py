"""Session recording without ROS: received CDR bytes into a rosbag2 (rosbags Writer).

`BagRecorder(path, storage, compress)` creates the bag (mcap default, or sqlite3;
`compress`: zstd-compressed MCAP chunks, what the offline writers use for big frames);
`add_topic(topic, msgtype, qos)` declares a connection with the
publishers' QoS as offered_qos_profiles (Jazzy metadata, readable by
`ros2 bag play`); `write(topic, raw, time_ns)` stores the bytes exactly as
received (no re-serialization), `write_message(topic, msg, time_ns)` a rosbags
message (serialized with `typestore`: what the offline commands write); `flush()`
puts them on disk (a killed recorder's bag is then repairable with everything
written before); `close()` finishes the bag. Message types
come from `rgbd_camera.typestore.rgbd_typestore()` (the Jazzy standard
types plus rgbd_msgs); a type it does not know raises `RecordingError`.
"""

from __future__ import annotations

from pathlib import Path

from rgbd_camera.qos import QosSpec


class RecordingError(ValueError):
    """A recording that cannot be made (path exists, unknown type, closed bag)."""


class BagRecorder:
    """One rosbag2 being written."""

    def __init__(self, path: Path | str, storage: str = "mcap", compress: bool = False) -> None:
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        from rgbd_camera.typestore import rgbd_typestore

        plugins = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
        if storage not in plugins:
            raise RecordingError(f"storage {storage!r}; expected mcap or sqlite3")
        if compress and storage != "mcap":
            raise RecordingError("compression is for mcap storage")
        self.path = Path(path)
        if self.path.exists():
            raise RecordingError(f"{self.path} exists; choose another output")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.typestore = rgbd_typestore()
        self._msgtypes: dict[str, str] = {}
        self._writer = Writer(self.path, version=9, storage_plugin=plugins[storage])
        if compress:
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._writer.open()
        self._connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    @property
    def topics(self) -> tuple[str, ...]:
        """Topics declared so far."""
        return tuple(self._connections)

    def add_topic(self, topic: str, msgtype: str, qos: tuple[QosSpec, ...] = ()) -> None:
        """Declare a topic before writing to it."""
        if topic in self._connections:
            return
        if msgtype not in self.typestore.fielddefs:
            raise RecordingError(f"{topic}: message type {msgtype} is unknown to the typestore")
        self._connections[topic] = self._writer.add_connection(
            topic,
            msgtype,
            typestore=self.typestore,
            offered_qos_profiles=[q.to_rosbags() for q in qos],
        )
        self._msgtypes[topic] = msgtype
        self.counts[topic] = 0

    def write(self, topic: str, raw: bytes, time_ns: int) -> None:
        """Store one message's CDR bytes at bag time `time_ns`."""
        if self.closed:
            raise RecordingError(f"{self.path} is closed")
        self._writer.write(self._connections[topic], int(time_ns), bytes(raw))
        self.counts[topic] += 1

    def write_message(self, topic: str, msg: object, time_ns: int) -> None:
        """Store one rosbags message (of the topic's type) at bag time `time_ns`."""
        self.write(topic, self.typestore.serialize_cdr(msg, self._msgtypes[topic]), time_ns)

    def flush(self) -> None:
        """Put what was written on disk: the MCAP chunk being filled is closed and the file
        flushed, so that a recorder killed after this loses nothing written before it
        (`rgbd_camera.bag_repair`); rosbags closes a chunk only once it holds 1 MB. Uses
        rosbags' MCAP writer's own `close_chunk` (tested with the pinned rosbags)."""
        storage = getattr(self._writer, "storage", None)
        chunk = getattr(storage, "chunk", None)
        if self.closed or chunk is None:
            return  # sqlite3 commits as it goes
        if chunk.bio.tell():
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> None:
        """Finish the bag (metadata written); safe to call twice."""
        if not self.closed:
            self._writer.close()
            self.closed = True
