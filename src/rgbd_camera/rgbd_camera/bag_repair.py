"""A bag whose recorder was killed (SIGKILL, power loss) made readable again, without ROS.

A rosbag2 MCAP file is closed by a data-end record, a summary and a footer,
and the bag folder gets its `metadata.yaml` on close: a recorder killed hard
leaves neither, and no reader opens the bag. `repair_bag(BAG)` keeps every
complete record of the file (the last, cut, record dropped), ends it as MCAP
requires, and writes the messages it holds into a new bag with its metadata
(the same topics, types, message definitions and offered QoS, the bytes
unchanged); the original folder is kept beside it as `BAG.killed`. The
recorder closes a chunk every `flush_period_s`, so what is lost is at most
that period's messages (`rgbd_camera.recorder_node`).

    python -m rgbd_camera.commands.bag_info BAG --repair
"""

from __future__ import annotations

import struct
import tempfile
from dataclasses import dataclass
from pathlib import Path

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_DATA_END = 0x01, 0x02, 0x0F


class RepairError(ValueError):
    """A bag that cannot be repaired (not an MCAP bag, nothing complete in it)."""


@dataclass(frozen=True)
class RepairReport:
    """What `repair_bag` did: the repaired bag, the original kept, the bytes kept and cut
    off the MCAP file, the messages per topic in the repaired bag."""

    bag: Path
    original: Path
    kept_bytes: int
    cut_bytes: int
    messages: dict[str, int]


def needs_repair(bag: Path) -> bool:
    """Whether `bag` (a folder) lacks its metadata or its MCAP file lacks its footer."""
    files = sorted(Path(bag).glob("*.mcap"))
    if not (Path(bag) / "metadata.yaml").is_file():
        return True
    return any(not _ends_properly(f) for f in files)


def _ends_properly(path: Path) -> bool:
    with path.open("rb") as handle:
        size = handle.seek(0, 2)
        if size < 2 * len(MAGIC):
            return False
        handle.seek(-len(MAGIC), 2)
        return handle.read(len(MAGIC)) == MAGIC


def complete_records_end(data: bytes) -> int:
    """Offset just past the last complete record of an MCAP file's data section (after a
    valid magic and header; records: opcode u8, length u64 little-endian, payload)."""
    if not data.startswith(MAGIC) or len(data) < len(MAGIC) + 9 or data[8] != OP_HEADER:
        raise RepairError("not an MCAP file (no magic and header record)")
    offset = len(MAGIC)
    while offset + 9 <= len(data):
        opcode = data[offset]
        (length,) = struct.unpack_from("<Q", data, offset + 1)
        end = offset + 9 + length
        if end > len(data) or opcode in (OP_DATA_END, OP_FOOTER):
            break
        offset = end
    return offset


def _closed(data: bytes, end: int) -> bytes:
    """The first `end` bytes of an MCAP file, then a data-end record, a footer without a
    summary and the closing magic (what a reader needs to scan the records)."""
    data_end = bytes([OP_DATA_END]) + struct.pack("<QI", 4, 0)
    footer = bytes([OP_FOOTER]) + struct.pack("<QQQI", 20, 0, 0, 0)
    return data[:end] + data_end + footer + MAGIC


def repair_bag(bag: Path | str) -> RepairReport:
    """Repair the MCAP bag folder `bag` in place (see the module docstring)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.storage_mcap import McapReader

    from rgbd_camera.typestore import rgbd_typestore

    typestore = rgbd_typestore()
    bag = Path(bag)
    files = sorted(bag.glob("*.mcap"))
    if not files:
        raise RepairError(f"{bag} holds no .mcap file (sqlite3 bags need no repair here)")
    if len(files) > 1:
        raise RepairError(f"{bag} holds {len(files)} .mcap files; one expected")
    data = files[0].read_bytes()
    end = complete_records_end(data)
    original = bag.with_name(bag.name + ".killed")
    if original.exists():
        raise RepairError(f"{original} exists: a repair was started before; move it away")
    counts: dict[str, int] = {}
    with tempfile.TemporaryDirectory(prefix=".repair_", dir=bag.parent) as folder:
        scratch = Path(folder) / files[0].name
        scratch.write_bytes(_closed(data, end))
        reader = McapReader(scratch)
        reader.open()
        repaired = Path(folder) / bag.name
        writer = Writer(repaired, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        try:
            connections = {}
            for connection in reader.connections:
                # the file's own definition and hash where it has both, else the typestore's
                known = bool(connection.msgdef.data and connection.digest)
                connections[connection.id] = writer.add_connection(
                    connection.topic,
                    connection.msgtype,
                    typestore=typestore,
                    msgdef=connection.msgdef.data if known else None,
                    rihs01=connection.digest if known else None,
                    offered_qos_profiles=connection.ext.offered_qos_profiles,
                )
                counts.setdefault(connection.topic, 0)
            for connection, timestamp, raw in reader.messages_scan(reader.connections):
                writer.write(connections[connection.id], timestamp, raw)
                counts[connection.topic] += 1
        finally:
            writer.close()
            reader.close()
        if not counts:
            raise RepairError(f"{files[0]} holds no complete channel record: nothing to keep")
        bag.rename(original)
        repaired.rename(bag)
    return RepairReport(bag, original, end, len(data) - end, counts)
