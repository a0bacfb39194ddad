"""A rosbag2 (mcap or sqlite3) summarized like `ros2 bag info`, without ROS (the command:
`python -m rgbd_camera.commands.bag_info`).

`summarize(path, decode=...)`: duration, start/end and, per topic, type, message count
and mean rate; with `decode`, every message deserialized with the project's typestore
(rgbd_msgs included) and the ones that fail counted. `format_summary` prints it,
`format_ros2cli` as `ros2 bag info` does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rosbags.highlevel import AnyReader

from rgbd_camera.typestore import rgbd_typestore


@dataclass(frozen=True)
class TopicSummary:
    """Per-topic counts of a bag; rate_hz is NaN with fewer than two messages."""

    topic: str
    msgtype: str
    count: int
    rate_hz: float
    decode_failures: int


@dataclass(frozen=True)
class BagSummary:
    """What `summarize` found in a bag; first and last message times in nanoseconds."""

    path: Path
    start_ns: int
    end_ns: int
    topics: tuple[TopicSummary, ...]

    @property
    def duration_s(self) -> float:
        """Time between first and last message (s)."""
        return (self.end_ns - self.start_ns) / 1e9


def summarize(path: Path, *, decode: bool = False) -> BagSummary:
    """Read a bag and count its messages per topic (optionally decoding each)."""
    typestore = rgbd_typestore()
    counts: dict[str, list[int]] = {}
    failures: dict[str, int] = {}
    with AnyReader([Path(path)], default_typestore=typestore) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            counts.setdefault(connection.topic, []).append(timestamp)
            if decode:
                try:
                    reader.deserialize(raw, connection.msgtype)
                except Exception:  # any decoding error counts as a failure of that message
                    failures[connection.topic] = failures.get(connection.topic, 0) + 1
    topics = []
    for topic in sorted(types):
        stamps = counts.get(topic, [])
        span = (max(stamps) - min(stamps)) / 1e9 if len(stamps) > 1 else 0.0
        rate = (len(stamps) - 1) / span if span > 0 else float("nan")
        topics.append(TopicSummary(topic, types[topic], len(stamps), rate, failures.get(topic, 0)))
    stamps = [s for per_topic in counts.values() for s in per_topic]
    start, end = (min(stamps), max(stamps)) if stamps else (0, 0)
    return BagSummary(Path(path), start, end, tuple(topics))


def format_ros2cli(summary: BagSummary) -> str:
    """A `BagSummary` in the layout of `ros2 bag info` (files, size and storage from the
    bag folder's metadata.yaml when there is one)."""
    import time

    import yaml

    path = Path(summary.path)
    files, storage = [path], path.suffix.lstrip(".").replace("db3", "sqlite3")
    if path.is_dir():
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        info = meta["rosbag2_bagfile_information"]
        files = [path / name for name in info.get("relative_file_paths", [])]
        storage = info.get("storage_identifier", "")
    size = sum(f.stat().st_size for f in files if f.exists())
    units = ((2**30, "GiB"), (2**20, "MiB"), (2**10, "KiB"), (1, "B"))
    scale, unit = next((s, u) for s, u in units if size >= s or s == 1)

    def stamp(ns: int) -> str:
        clock = time.strftime("%b %e %Y %H:%M:%S", time.localtime(ns / 1e9))
        return f"{clock}.{ns % 10**9:09d} ({ns // 10**9}.{ns % 10**9:09d})"

    pad = " " * 19
    lines = [
        f"Files:             {(chr(10) + pad).join(f.name for f in files)}",
        f"Bag size:          {size / scale:.1f} {unit}",
        f"Storage id:        {storage}",
        f"Duration:          {summary.duration_s:.9f}s",
        f"Start:             {stamp(summary.start_ns)}",
        f"End:               {stamp(summary.end_ns)}",
        f"Messages:          {sum(t.count for t in summary.topics)}",
    ]
    for k, t in enumerate(summary.topics):
        lead = "Topic information: " if k == 0 else pad
        lines.append(
            f"{lead}Topic: {t.topic} | Type: {t.msgtype} | Count: {t.count} |"
            " Serialization Format: cdr"
        )
    return "\n" + "\n".join(lines)


def format_summary(summary: BagSummary) -> str:
    """Human-readable table of a `BagSummary`."""
    lines = [
        f"bag:      {summary.path}",
        f"duration: {summary.duration_s:.3f} s",
        f"messages: {sum(t.count for t in summary.topics)}",
        "",
        f"{'topic':40s} {'type':36s} {'count':>7s} {'rate Hz':>8s} {'bad':>4s}",
    ]
    for t in summary.topics:
        lines.append(
            f"{t.topic:40s} {t.msgtype:36s} {t.count:7d} {t.rate_hz:8.2f} {t.decode_failures:4d}"
        )
    return "\n".join(lines)
