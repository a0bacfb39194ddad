"""ROS-free helpers of the nodes: QoS specs, replay schedule, stamp pairing, poses, profiles."""

import struct
import sys
import time

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from scipy.spatial.transform import Rotation

from rgbd_camera.camera_sources import SourceError, StreamProfile
from rgbd_camera.conversions import quaternion_from_matrix
from rgbd_camera.pairing import StampPairer
from rgbd_camera.playback import BagPlayback, PlaybackError, PlaybackSettings, set_header_stamp
from rgbd_camera.qos import QosError, QosSpec


def test_named_profiles_and_rosbags_round_trip():
    sensor = QosSpec.named("sensor_data")
    assert (sensor.reliability, sensor.depth) == ("best_effort", 5)
    assert QosSpec.named("DEFAULT", depth=50).depth == 50
    for spec in (sensor, QosSpec.named("LATCHED"), QosSpec()):
        assert QosSpec.from_profile(spec.to_rosbags()) == spec
    with pytest.raises(QosError, match="expected one of SENSOR_DATA"):
        QosSpec.named("FAST")
    with pytest.raises(QosError, match="reliability 'sometimes'"):
        QosSpec(reliability="sometimes")


@pytest.fixture
def bag(tmp_path):
    """A bag with two topics at known times: /a (stamped) at 0, 10, 20 ms; /b at 5, 15 ms."""
    store = get_typestore(Stores.ROS2_JAZZY)
    path = tmp_path / "bag"
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        latched = [QosSpec.named("LATCHED").to_rosbags()]
        a = writer.add_connection(
            "/a", "geometry_msgs/msg/PointStamped", typestore=store, offered_qos_profiles=latched
        )
        b = writer.add_connection("/b", "std_msgs/msg/String", typestore=store)
        start = 1_000_000_000
        for k, t in enumerate((0, 10, 20)):
            header = store.types["std_msgs/msg/Header"](
                store.types["builtin_interfaces/msg/Time"](1, k), f"f{k}"
            )
            msg = store.types["geometry_msgs/msg/PointStamped"](
                header, store.types["geometry_msgs/msg/Point"](float(k), 0.0, 0.0)
            )
            raw = store.serialize_cdr(msg, "geometry_msgs/msg/PointStamped")
            writer.write(a, start + t * 1_000_000, raw)
        for t in (5, 15):
            msg = store.types["std_msgs/msg/String"](f"s{t}")
            writer.write(b, start + t * 1_000_000, store.serialize_cdr(msg, "std_msgs/msg/String"))
    return path, store


def test_schedule_follows_bag_time_rate_and_offset(bag):
    path, _ = bag
    playback = BagPlayback(PlaybackSettings(bag=str(path), rate=2.0))
    schedule = [(topic, round(due * 1000, 3)) for topic, _, _, due in playback.messages()]
    assert schedule == [("/a", 0.0), ("/b", 2.5), ("/a", 5.0), ("/b", 7.5), ("/a", 10.0)]
    topics = {t.name: t for t in playback.topics}
    assert topics["/a"].qos == QosSpec.named("LATCHED")  # recorded QoS kept
    assert topics["/b"].qos == QosSpec.named("DEFAULT")  # none recorded: the default
    playback.close()
    offset = BagPlayback(PlaybackSettings(bag=str(path), start_offset_s=0.012, topics=("/a",)))
    # the bag from 12 ms on: only /a at 20 ms is left, due 8 ms after the start
    assert [round(d * 1000, 3) for _, _, _, d in offset.messages()] == [8.0]
    offset.close()


def test_restamp_sets_only_the_header_stamp(bag):
    path, store = bag
    playback = BagPlayback(PlaybackSettings(bag=str(path), restamp=True))
    assert playback.has_header("/a") and not playback.has_header("/b")
    kind = "geometry_msgs/msg/PointStamped"
    raws = [raw for topic, raw, _, _ in playback.messages() if topic == "/a"]
    playback.close()
    points = [store.deserialize_cdr(set_header_stamp(r, 7_000_000_123), kind) for r in raws]
    assert [(p.header.stamp.sec, p.header.stamp.nanosec) for p in points] == [(7, 123)] * 3
    assert [p.header.frame_id for p in points] == ["f0", "f1", "f2"]
    assert [p.point.x for p in points] == [0.0, 1.0, 2.0]


def test_set_header_stamp_handles_both_byte_orders():
    little = b"\x00\x01\x00\x00" + struct.pack("<iI", 3, 999_999_999) + b"rest"
    stamped = set_header_stamp(little, 4_000_000_001)
    assert type(stamped) is bytes  # what rclpy publishes as serialized bytes
    assert struct.unpack_from("<iI", stamped, 4) == (4, 1) and stamped.endswith(b"rest")
    assert set_header_stamp(memoryview(little), 4_000_000_001) == stamped
    big = b"\x00\x00\x00\x00" + struct.pack(">iI", 3, 5)
    assert struct.unpack_from(">iI", set_header_stamp(big, 3_000_000_000), 4) == (3, 0)
    with pytest.raises(PlaybackError, match="negative"):
        set_header_stamp(big, -1)


def test_bad_playback_settings(bag, tmp_path):
    path, _ = bag
    with pytest.raises(PlaybackError, match="does not exist"):
        BagPlayback(PlaybackSettings(bag=str(tmp_path / "none")))
    with pytest.raises(PlaybackError, match=r"topics \['/c'\] are not in"):
        BagPlayback(PlaybackSettings(bag=str(path), topics=("/c",)))
    with pytest.raises(PlaybackError, match="rate"):
        PlaybackSettings(rate=0.0)


def test_pairer_completes_frames_and_drops_stale_parts():
    pairer = StampPairer(max_pending=2)
    assert pairer.add("color", 10, "c10") is None
    assert pairer.add("depth", 20, "d20") is None
    assert pairer.add("depth", 10, "d10") is None
    assert pairer.add("info", 10, "i10") == {"color": "c10", "depth": "d10", "info": "i10"}
    assert pairer.add("color", 5, "c5") is None  # older than a complete frame
    assert pairer.dropped == 1
    for stamp in (30, 40, 50):  # more incomplete stamps than max_pending
        pairer.add("color", stamp, stamp)
    assert len(pairer.pending) == 2 and pairer.dropped == 3


def test_quaternion_matches_an_independent_implementation():
    rotations = Rotation.random(200, random_state=1)
    for rotation in rotations:
        q = quaternion_from_matrix(rotation.as_matrix())
        expected = rotation.as_quat()  # (x, y, z, w)
        expected = -expected if expected[3] < 0 else expected
        np.testing.assert_allclose(q, expected, atol=1e-12)
    np.testing.assert_allclose(
        quaternion_from_matrix(np.diag([1.0, -1.0, -1.0])), [1, 0, 0, 0], atol=1e-12
    )


def test_stream_profiles_parse_like_realsense2_camera():
    assert StreamProfile.parse("848,480,60") == StreamProfile(848, 480, 60)
    assert StreamProfile.parse("640x360x30") == StreamProfile(640, 360, 30)
    with pytest.raises(SourceError, match="W,H,FPS"):
        StreamProfile.parse("848,480")


MALLINFO_PROBE = """
import ctypes, sys
from rgbd_camera.ros_node import keep_frames_in_heap

class Info(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd",
                "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = Info
if sys.argv[1] == "on":
    assert keep_frames_in_heap()
before = libc.mallinfo2().hblks
frame = bytearray(2_000_000)  # an RGBD frame's size
print(libc.mallinfo2().hblks - before)
"""


OPENCV_THREADS_PROBE = """
import os, sys
import cv2
import numpy as np
from rgbd_camera.ros_node import set_opencv_threads

before = len(os.listdir("/proc/self/task"))
print(set_opencv_threads(int(sys.argv[1])))
image = np.random.default_rng(0).integers(0, 255, (960, 1696, 3), dtype=np.uint8)
for _ in range(5):  # parallel calls: OpenCV starts its pool at the first
    cv2.GaussianBlur(image, (9, 9), 0)
    cv2.resize(image, (848, 480), interpolation=cv2.INTER_AREA)
print(len(os.listdir("/proc/self/task")) - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="counts threads in /proc")
def test_opencv_runs_on_the_nodes_own_thread_with_one_thread():
    """set_opencv_threads(1) (the tracker's and viewer's default): OpenCV's parallel calls
    start no thread of their own; 0 restores its pool (one thread per core, started by the
    first parallel call); a negative count is refused."""
    import os
    import subprocess

    from rgbd_camera.ros_node import NodeConfigError, set_opencv_threads

    def run(threads):
        out = subprocess.run(
            [sys.executable, "-c", OPENCV_THREADS_PROBE, str(threads)],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
        return int(out[0]), int(out[1])

    assert run(1) == (1, 0)
    if (os.cpu_count() or 1) >= 2:
        used, started = run(0)
        assert used == os.cpu_count() and started >= 1, (used, started)
    with pytest.raises(NodeConfigError, match="opencv_threads"):
        set_opencv_threads(-1)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt is Linux-only")
def test_frames_are_kept_in_the_heap_not_mapped():
    """After keep_frames_in_heap a 2 MB buffer comes from the heap (no new mmapped block);
    without it glibc maps it (each new frame then page-faults in again)."""
    import subprocess

    def mapped_blocks(mode):
        run = subprocess.run(
            [sys.executable, "-c", MALLINFO_PROBE, mode], capture_output=True, text=True, check=True
        )
        return int(run.stdout.split()[-1])

    assert mapped_blocks("off") == 1
    assert mapped_blocks("on") == 0


def test_input_order_takes_newer_inputs_and_restarted_sources_only():
    import rclpy
    from rclpy.context import Context

    from rgbd_camera.ros_node import InputOrder, ProblemLog

    context = Context()
    rclpy.init(context=context)  # the run's domain (make test sets it and LOCALHOST)
    node = rclpy.create_node("order_probe", context=context)
    try:
        problems = ProblemLog(node)
        order = InputOrder(problems, "frame")
        seen = []
        for number, stamp in ((5, 100), (6, 110), (6, 110), (4, 105), (8, 130), (2, 140), (3, 150)):
            verdict = order.check(number, stamp)
            seen.append(verdict)
            if verdict != "stale":
                order.take(number, stamp)
        # a duplicate and an older frame refused; a lower number with a newer stamp: restart
        assert seen == ["new", "new", "stale", "stale", "new", "restart", "new"]
        assert problems.counts == {"out_of_order": 2, "source_restart": 1}
        assert (order.number, order.stamp_ns) == (3, 150)
    finally:
        node.destroy_node()
        context.try_shutdown()


def test_inbox_works_in_order_drops_the_oldest_and_a_failure_stops_the_node():
    import threading

    import rclpy
    from rclpy.context import Context

    from rgbd_camera.ros_node import Inbox, NodeConfigError

    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("inbox_probe", context=context)
    try:
        with pytest.raises(NodeConfigError, match="capacity"):
            Inbox(node, print, 0, "none")
        release, worked = threading.Event(), []

        def handle(item):
            release.wait(5.0)  # the worker is busy until released
            worked.append(item)
            if item == "fail":
                raise RuntimeError("broken input")

        inbox = Inbox(node, handle, 3, "probe")
        kept = [inbox.put(i) for i in range(6)]
        # item 0 is in hand or queued; whatever the timing, at most 3 wait and the oldest went
        assert kept[:3] == [True, True, True] and not kept[-1]
        waiting = inbox.pending
        assert waiting == 3
        release.set()
        expected = 6 - kept.count(False)
        deadline = time.monotonic() + 5.0
        while len(worked) < expected and time.monotonic() < deadline:
            time.sleep(0.01)
        assert worked[-3:] == [3, 4, 5] and worked == sorted(worked)
        assert len(worked) == 6 - kept.count(False)
        assert context.ok() and inbox.thread.error is None

        def slowly(item):
            time.sleep(0.02)  # a closing worker would stop after the item in hand
            worked.append(item)

        finishing = Inbox(node, slowly, 10, "finishing")
        for k in range(10):
            finishing.put(("queued", k))
        finishing.finish()  # what was queued is worked before the worker stops
        assert [w for w in worked if isinstance(w, tuple)] == [("queued", k) for k in range(10)]
        assert not finishing.thread.is_alive() and finishing.pending == 0
        inbox.put("fail")
        inbox.thread.join(5.0)
        assert isinstance(inbox.thread.error, RuntimeError) and not context.ok()
        inbox.close()
    finally:
        node.destroy_node()
        context.try_shutdown()


def test_input_loop_works_batches_in_order_finishes_and_a_failure_stops_the_node():
    """Real messages over DDS (loopback, the test run's domain) to a subscription of a node
    no executor spins: the loop's thread works every one in order, in batches when it falls
    behind, each with a reception time; `finish` works what waits; what is left after
    `close` is counted; an exception in the handler stops the node."""
    import threading

    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import UInt32

    from rgbd_camera.ros_node import InputLoop, output_publisher, unused_callback

    context = Context()
    rclpy.init(context=context)
    sender = rclpy.create_node("loop_sender", context=context)
    node = rclpy.create_node("loop_probe", context=context)
    inputs = rclpy.create_node("loop_probe_inputs", context=context, start_parameter_services=False)
    try:
        publisher = output_publisher(sender, UInt32, "/loop_probe", 100)
        subscription = inputs.create_subscription(UInt32, "/loop_probe", unused_callback, 100)
        deadline = time.monotonic() + 10.0
        while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.05)
        release, batches = threading.Event(), []

        def handle(batch):
            release.wait(5.0)  # busy on the first batch until released: the rest waits
            batches.append([(m.data, received) for m, received in batch])
            if any(m.data == 999 for m, _ in batch):
                raise RuntimeError("broken input")

        loop = InputLoop(node, subscription, handle, "probe")
        sent_ns = time.time_ns()
        for k in range(20):
            publisher.publish(UInt32(data=k))
        time.sleep(0.3)
        release.set()
        deadline = time.monotonic() + 5.0
        while sum(map(len, batches)) < 20 and time.monotonic() < deadline:
            time.sleep(0.01)
        values = [v for batch in batches for v, _ in batch]
        assert values == list(range(20)) and len(batches) < 20  # in order, some batched
        received = [r for batch in batches for _, r in batch]
        assert all(0 <= r - sent_ns < 5e9 for r in received) and received == sorted(received)
        assert context.ok() and loop.thread.error is None
        release.clear()
        threading.Timer(0.2, release.set).start()
        for k in range(20, 25):
            publisher.publish(UInt32(data=k))
        time.sleep(0.1)
        loop.finish()  # what waits is worked before the thread stops
        assert [v for batch in batches for v, _ in batch][-5:] == list(range(20, 25))
        assert not loop.thread.is_alive()
        for k in range(3):  # after the thread stopped: counted as left
            publisher.publish(UInt32(data=100 + k))
        time.sleep(0.3)
        assert loop.discard_waiting() == 3
        failing = InputLoop(node, subscription, handle, "failing")
        publisher.publish(UInt32(data=999))
        failing.thread.join(5.0)
        assert isinstance(failing.thread.error, RuntimeError) and not context.ok()
        failing.close()
    finally:
        for each in (inputs, node, sender):
            each.destroy_node()
        context.try_shutdown()


def test_recording_every_topic_leaves_out_the_graphs_own_and_the_live_view_copies():
    """`all_topics`: not /rosout, /parameter_events or a `*_throttle` copy of frames (it
    would store a quarter of the frames twice); listed topics are taken as listed."""
    from rgbd_camera.recorder_node import RecorderSettings, wanted_topics

    available = (
        "/camera/rgbd",
        "/camera/rgbd_throttle",
        "/markers",
        "/rosout",
        "/parameter_events",
        "/biomech/joint_states",
    )
    every = wanted_topics(RecorderSettings(output="x", all_topics=True), available)
    assert every == ("/camera/rgbd", "/markers", "/biomech/joint_states")
    listed = RecorderSettings(output="x", topics=("/camera/rgbd_throttle", "/markers"))
    assert wanted_topics(listed, available) == ("/camera/rgbd_throttle", "/markers")
