"""bag_info summarizes bags written with rosbags, custom rgbd_msgs types included."""

import math

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from rgbd_camera import bag_summary
from rgbd_camera import conversions as conv
from rgbd_camera.commands import bag_info
from rgbd_camera.frames import CameraIntrinsics, RgbdFrame, Wrench
from rgbd_camera.typestore import rgbd_typestore

# What the fixture writes: topic -> (type, count, period in ns)
CONTENT = {
    "/camera/rgbd": ("rgbd_msgs/msg/RGBD", 12, 16_666_667),
    "/pedal/wrench": ("geometry_msgs/msg/WrenchStamped", 21, 10_000_000),
}
START_NS = 1_765_000_000_000_000_000


def write_bag(path, storage, corrupt_last_wrench=False):
    typestore = rgbd_typestore()
    backend = conv.RosbagsBackend(typestore)
    intrinsics = CameraIntrinsics(width=8, height=6, fx=5.0, fy=5.0, ppx=4.0, ppy=3.0)
    rng = np.random.default_rng(0)
    with Writer(path, version=9, storage_plugin=storage) as writer:
        for topic, (msgtype, count, period) in CONTENT.items():
            connection = writer.add_connection(topic, msgtype, typestore=typestore)
            for i in range(count):
                stamp = START_NS + i * period
                if topic == "/camera/rgbd":
                    frame = RgbdFrame(
                        stamp_ns=stamp,
                        frame_number=i,
                        color=rng.integers(0, 256, (6, 8, 3), dtype=np.uint8),
                        depth=rng.integers(0, 2000, (6, 8), dtype=np.uint16),
                        depth_scale_m=0.001,
                        intrinsics=intrinsics,
                    )
                    msg = conv.rgbd_to_msg(frame, backend)
                else:
                    msg = conv.wrench_to_msg(Wrench(stamp, np.ones(3), np.zeros(3)), backend)
                raw = bytes(typestore.serialize_cdr(msg, msgtype))
                if corrupt_last_wrench and topic == "/pedal/wrench" and i == count - 1:
                    raw = raw[:10]
                writer.write(connection, stamp, raw)


@pytest.mark.parametrize("storage", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_summary_counts_and_rates(tmp_path, storage):
    write_bag(tmp_path / "bag", storage)
    summary = bag_summary.summarize(tmp_path / "bag", decode=True)
    by_topic = {t.topic: t for t in summary.topics}
    assert set(by_topic) == set(CONTENT)
    for topic, (msgtype, count, period) in CONTENT.items():
        assert by_topic[topic].msgtype == msgtype
        assert by_topic[topic].count == count
        assert math.isclose(by_topic[topic].rate_hz, 1e9 / period, rel_tol=1e-6)
        assert by_topic[topic].decode_failures == 0
    assert summary.start_ns == START_NS
    assert math.isclose(summary.duration_s, 20 * 0.01)


def test_cli_reports_undecodable_messages(tmp_path, capsys):
    write_bag(tmp_path / "bag", StoragePlugin.MCAP, corrupt_last_wrench=True)
    assert bag_info.main([str(tmp_path / "bag")]) == 0  # counting does not decode
    capsys.readouterr()
    assert bag_info.main([str(tmp_path / "bag"), "--decode"]) == 1
    out = capsys.readouterr().out
    line = next(x for x in out.splitlines() if x.startswith("/pedal/wrench"))
    assert line.split()[-1] == "1"  # one bad message


def test_cli_missing_bag(tmp_path, capsys):
    assert bag_info.main([str(tmp_path / "nope")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_cli_unreadable_bag(tmp_path, capsys):
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / "metadata.yaml").write_text("not: a bag\n", encoding="utf-8")
    assert bag_info.main([str(tmp_path / "junk")]) == 2
    assert "cannot read" in capsys.readouterr().err
