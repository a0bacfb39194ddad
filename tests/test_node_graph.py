"""The live node graph for real: player -> tracker -> biomech (+ emg) -> recorder.

Every node runs as its own process from install/ (as `ros2 run` starts it),
on this test's ROS domain with loopback discovery; the graph is brought up
by `python -m rgbd_bringup.commands.bringup`, as users do without `ros2 launch`.
Expected values come from the input bag (frame numbers, stamps, counts).
"""

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from conftest import LOCAL_FASTDDS_PROFILE, WORKSPACE, spin_until
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader

from biomech_pipeline.model_builder import SegmentScales
from biomech_pipeline.synthetic_session import SessionSettings, write_session
from rgbd_camera import conversions as conv
from rgbd_camera.typestore import rgbd_typestore

# a quarter speed: every frame is tracked on a slow 2-core VM too (at half speed one with
# 20 % of its CPU stolen by the host tracked 56-66 of 74)
RATE = 0.25
SUBJECT = SegmentScales(
    thorax=1.05, thorax_depth=0.96, clavicle=1.08, scapula=1.1, humerus=0.95, forearm=1.04
)
# The tracker must track at least this share of the frames after the labelled one
# at half speed (a frame is dropped only when tracking falls behind).
MIN_TRACKED_SHARE = 0.9
TYPES = {  # what the graph records: ARCHITECTURE.md §3's names in the root namespace
    "/markers": "rgbd_msgs/msg/MarkerArray",
    "/tracker/timing": "rgbd_msgs/msg/StageTimings",
    "/emg/activation": "rgbd_msgs/msg/MuscleActivation",
    "/biomech/joint_states": "sensor_msgs/msg/JointState",
    "/biomech/kinematics": "rgbd_msgs/msg/JointKinematics",
    "/biomech/joint_torques": "rgbd_msgs/msg/JointTorques",
    "/biomech/muscle_forces": "rgbd_msgs/msg/MuscleForces",
    "/biomech/timing": "rgbd_msgs/msg/StageTimings",
}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("graph_session")
    write_session(
        out,
        SessionSettings(
            duration_s=2.0, preset="easy", seed=7, camera_topics=False, subject_scales=SUBJECT
        ),
        progress=False,
    )
    return out


def read_bag(path, topics=None):
    """{topic: [(bag time, raw bytes, message)]} of a bag."""
    out = {}
    with AnyReader([path], default_typestore=rgbd_typestore()) as reader:
        connections = [c for c in reader.connections if topics is None or c.topic in topics]
        for connection, time_ns, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            out.setdefault(connection.topic, []).append((time_ns, bytes(raw), msg))
    return out


def bringup(session, ros_env, *extra, timeout_s=240):
    command = [
        sys.executable,
        "-m",
        "rgbd_bringup.commands.bringup",
        "--session",
        str(session),
        "--fastdds-profile",
        str(LOCAL_FASTDDS_PROFILE),
        "--rate",
        str(RATE),
        *extra,
    ]
    return subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=timeout_s)


@pytest.fixture(scope="module")
def graph_run(session, tmp_path_factory):
    """One bring-up over the session, recording every output topic."""
    import os

    from conftest import claimed_domain

    record = tmp_path_factory.mktemp("graph_out") / "results"
    with claimed_domain() as domain:
        env = dict(
            os.environ,
            ROS_DOMAIN_ID=str(domain),
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_PYTHON_CHECK_FIELDS="1",
        )
        result = bringup(session, env, "--record", str(record))
    return result, record


def test_bringup_exits_cleanly(graph_run):
    result, _ = graph_run
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for node in ("tracker", "biomech", "emg", "recorder", "player"):
        assert f"[{node}]" in result.stdout
    # the CPU time of every node, from the kernel's accounting of the reaped processes
    line = next(x for x in result.stdout.splitlines() if x.startswith("bringup: CPU s per node"))
    parts = (p.split() for p in line.split("running): ")[1].split(", "))
    cpu = {k: tuple(float(x) for x in v.split("+")) for k, v in parts}
    assert set(cpu) == {"tracker", "biomech", "emg", "recorder", "player"}, line
    assert all(start > 0.0 and running > 0.0 for start, running in cpu.values()), line
    up = next(x for x in result.stdout.splitlines() if x.startswith("bringup: graph up for"))
    assert 0.0 < float(up.split()[-2]) < 600.0, up
    # no live view here: the player's copy of frames for one was never sent
    assert "for live views {'/camera/rgbd_throttle': 0}" in result.stdout
    # the EMG node's activations reach the biomech node in time for every frame
    final = next(x for x in result.stdout.splitlines() if "biomech counts: " in x)
    assert "stale_emg" not in final, final


def test_every_output_topic_arrives_with_its_type(graph_run):
    _, record = graph_run
    with Reader(record) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert types == TYPES
    assert all(counts[t] > 0 for t in TYPES), counts


def test_markers_carry_the_camera_frames_stamps_and_numbers(session, graph_run):
    _, record = graph_run
    frames = {}
    for _, _, msg in read_bag(session / "session", {"/camera/rgbd"})["/camera/rgbd"]:
        frames[int(msg.frame_number)] = conv.stamp_from_msg(msg)
    labelled = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    expected = [n for n in sorted(frames) if n > labelled["frame_number"]]
    outputs = read_bag(record)
    numbers = [int(m.frame_number) for _, _, m in outputs["/markers"]]
    assert numbers == sorted(set(numbers))  # one output per frame, in order
    assert set(numbers) <= set(expected)
    assert len(numbers) >= MIN_TRACKED_SHARE * len(expected), (len(numbers), len(expected))
    for _, _, msg in outputs["/markers"]:
        assert conv.stamp_from_msg(msg) == frames[int(msg.frame_number)]
        assert len(msg.markers) == 13


def test_biomech_outputs_follow_the_marker_frames(graph_run):
    _, record = graph_run
    outputs = read_bag(record)
    marker_stamps = {conv.stamp_from_msg(m) for _, _, m in outputs["/markers"]}
    per_topic = {}
    for topic in (
        "/biomech/joint_states",
        "/biomech/kinematics",
        "/biomech/joint_torques",
        "/biomech/muscle_forces",
    ):
        stamps = [conv.stamp_from_msg(m) for _, _, m in outputs[topic]]
        assert set(stamps) <= marker_stamps, topic
        per_topic[topic] = stamps
    assert len({tuple(v) for v in per_topic.values()}) == 1  # the same frames on every topic
    # the IK starts on the first marker frame with enough markers: at most a few wait
    assert len(per_topic["/biomech/muscle_forces"]) >= len(marker_stamps) - 3
    for _, _, msg in outputs["/biomech/muscle_forces"]:
        activation = np.array(msg.activation)
        assert ((activation >= 0) & (activation <= 1)).all()
        assert len(msg.name) == 34


def test_emg_activation_per_block(session, graph_run):
    _, record = graph_run
    blocks = len(read_bag(session / "session", {"/emg/raw"})["/emg/raw"])
    activation = read_bag(record, {"/emg/activation"})["/emg/activation"]
    assert len(activation) == blocks  # reliable QoS end to end: every block
    for _, _, msg in activation:
        assert len(msg.name) == 8
        assert all(0.0 <= a <= 1.0 for a in msg.activation)


def test_recorder_stores_exactly_the_published_bytes(session, tmp_path, ros_env, start_executable):
    """player -> recorder: every recorded message is byte-identical to the bag's, and the
    reliable topics arrive complete, each at its reception time (taken every poll period,
    written in reception order); the recorded bag plays again with the player."""
    record = tmp_path / "copy"
    started_ns = time.time_ns()
    topics = ["/pedal/wrench", "/emg/raw", "/camera/rgbd"]
    listed = f"[{','.join(topics)}]"
    recorder = start_executable(
        "rgbd_camera",
        "recorder",
        "--ros-args",
        "-p",
        f"output:={record}",
        "-p",
        f"topics:={listed}",
    )
    player = start_executable(
        "rgbd_camera",
        "player",
        "--ros-args",
        "-p",
        f"bag:={session / 'session'}",
        "-p",
        f"topics:={listed}",
        "-p",
        "wait_for_topics:=[/pedal/wrench,/emg/raw,/camera/rgbd]",
        "-p",
        f"rate:={RATE}",
    )
    assert player.process.wait(timeout=120) == 0  # it waited for its readers' acknowledgements
    assert recorder.stop() == 0, recorder.output[-2000:]  # and the recorder drains its queues
    original = read_bag(session / "session", set(topics))
    copy = read_bag(record)
    stopped_ns = time.time_ns()
    for topic in topics:
        times = [t for t, _, _ in copy[topic]]
        assert times == sorted(times) and started_ns < times[0] and times[-1] < stopped_ns, topic
        # a message is received after the player sent it: its place in the replay
        replay_s = [t - times[0] for t in times]
        bag_s = [(t - original[topic][0][0]) / RATE for t, _, _ in original[topic]]
        if topic != "/camera/rgbd":
            assert max(abs(np.array(replay_s) - np.array(bag_s))) < 0.5e9, topic
        raw_original = [raw for _, raw, _ in original[topic]]
        raw_copy = [raw for _, raw, _ in copy[topic]]
        assert set(raw_copy) <= set(raw_original), topic
        if topic != "/camera/rgbd":  # reliable: nothing may be missing
            assert raw_copy == raw_original, topic
    assert len(copy["/camera/rgbd"]) >= MIN_TRACKED_SHARE * len(original["/camera/rgbd"])
    with Reader(record) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert qos["/camera/rgbd"][0].reliability.value == 2  # best effort, as the player offered
    assert qos["/emg/raw"][0].reliability.value == 1
    replay = start_executable(
        "rgbd_camera", "player", "--ros-args", "-p", f"bag:={record}", "-p", "rate:=4.0"
    )
    assert replay.process.wait(timeout=120) == 0, replay.output


def burst_into_recorder(record, count, ros_context, start_executable):
    """A recorder of `/burst` into `record`, and `count` reliable WrenchStamped messages
    (frame_id k, force.x k) published to it at once and acknowledged by its reader: the
    recorder process and the values sent."""
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    recorder = start_executable(
        "rgbd_camera",
        "recorder",
        "--ros-args",
        "-p",
        f"output:={record}",
        "-p",
        "topics:=[/burst]",
        "-p",
        f"depth:={count}",
    )
    node = Node("burster", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    wrench = conv.RclpyBackend().message_class("geometry_msgs/msg/WrenchStamped")
    publisher = node.create_publisher(
        wrench, "/burst", QoSProfile(depth=count, reliability=ReliabilityPolicy.RELIABLE)
    )
    assert spin_until(executor, lambda: publisher.get_subscription_count() > 0, 30.0)
    for k in range(count):
        msg = wrench()
        msg.header.frame_id = str(k)
        msg.wrench.force.x = float(k)
        publisher.publish(msg)
    assert publisher.wait_for_all_acked(Duration(seconds=30))
    executor.shutdown()
    node.destroy_node()
    return recorder, [(str(k), float(k)) for k in range(count)]


def recorded_burst(record):
    """(frame_id, force.x) of every /burst message of a bag, in order."""
    return [(m.header.frame_id, m.wrench.force.x) for _, _, m in read_bag(record)["/burst"]]


def test_the_bags_decode_with_an_independent_mcap_reader(session, graph_run):
    """The simulated session and the recorded run read with `mcap` + `mcap-ros2-support`
    (not rosbags, which wrote them): every message of every topic decodes from the
    definitions the bag itself carries, the same messages rosbags reads (frame numbers,
    marker names)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    _, record = graph_run
    for bag in (session / "session", record):
        ours = read_bag(bag)
        theirs: dict[str, list] = {}
        for path in sorted(bag.glob("*.mcap")):
            with path.open("rb") as handle:
                reader = make_reader(handle, decoder_factories=[DecoderFactory()])
                for _, channel, _, decoded in reader.iter_decoded_messages(log_time_order=False):
                    theirs.setdefault(channel.topic, []).append(decoded)
        assert {t: len(m) for t, m in theirs.items()} == {t: len(m) for t, m in ours.items()}
        for topic in ("/camera/rgbd", "/markers", "/biomech/muscle_forces"):
            if topic in ours:
                assert [int(m.frame_number) for m in theirs[topic]] == [
                    int(m.frame_number) for _, _, m in ours[topic]
                ], topic
        if "/markers" in ours:
            assert theirs["/markers"][0].markers[0].name == ours["/markers"][0][2].markers[0].name


def test_a_stopped_recorder_writes_everything_it_was_sent(tmp_path, ros_context, start_executable):
    """3000 reliable messages published in a burst, acknowledged by the recorder's reader,
    and the recorder stopped at once (Ctrl-C): every one of them is in the bag, in order.
    Its executor had taken a few; before, the rest was lost with the process."""
    record = tmp_path / "burst"
    recorder, sent = burst_into_recorder(record, 3000, ros_context, start_executable)
    assert recorder.stop() == 0, recorder.output[-2000:]
    assert recorded_burst(record) == sent


def test_a_killed_recorders_bag_is_repaired_with_everything_written_before(
    tmp_path, ros_context, ros_env, start_executable
):
    """The recorder killed hard (SIGKILL) after 400 messages: its bag has no MCAP footer and
    no metadata.yaml, and `bag_info` says it cannot read it and how to repair it;
    `bag_info --repair` makes it readable with every message the recorder had put on disk
    (it does so every 0.5 s), in order, the original kept beside it."""
    import shutil

    from rgbd_camera.bag_repair import RepairError, needs_repair, repair_bag

    record = tmp_path / "killed"
    recorder, sent = burst_into_recorder(record, 400, ros_context, start_executable)

    def on_disk() -> int:  # messages a repair of a copy of the bag finds now
        probe = tmp_path / "probe"
        shutil.rmtree(probe, ignore_errors=True)
        shutil.rmtree(tmp_path / "probe.killed", ignore_errors=True)
        shutil.copytree(record, probe)
        try:
            return repair_bag(probe).messages.get("/burst", 0)
        except RepairError:
            return 0

    deadline = time.monotonic() + 20.0
    while on_disk() < len(sent) and time.monotonic() < deadline:
        time.sleep(0.1)
    recorder.process.kill()
    recorder.process.wait()
    assert needs_repair(record)
    command = [sys.executable, "-m", "rgbd_camera.commands.bag_info", str(record)]
    refused = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2 and "--repair" in refused.stderr, refused.stderr
    repaired = subprocess.run(
        [*command, "--repair"], env=ros_env, capture_output=True, text=True, timeout=60
    )
    assert repaired.returncode == 0, repaired.stderr
    assert "repaired" in repaired.stdout and (tmp_path / "killed.killed").is_dir()
    assert not needs_repair(record)
    assert recorded_burst(record) == sent


def test_outputs_reach_a_sensor_data_subscriber(session, ros_context, ros_env, start_executable):
    """QoS: a best-effort (sensor data) subscriber gets the camera frames and /markers."""
    tracker = start_executable(
        "marker_tracker",
        "tracker",
        "--ros-args",
        "-p",
        f"config_file:={session / 'tracker.yaml'}",
        "-p",
        f"labels_file:={session / 'labels.yaml'}",
    )
    node = Node("sensor_subscriber", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received = {"/camera/rgbd": 0, "/markers": 0}
    rgbd_class = conv.RclpyBackend().message_class("rgbd_msgs/msg/RGBD")
    markers_class = conv.RclpyBackend().message_class("rgbd_msgs/msg/MarkerArray")

    def counter(topic):
        def count(_msg):
            received[topic] += 1

        return count

    for topic, cls in (("/camera/rgbd", rgbd_class), ("/markers", markers_class)):
        node.create_subscription(cls, topic, counter(topic), qos_profile_sensor_data)
    spin_until(executor, lambda: node.count_publishers("/markers") > 0, 30.0)
    player = start_executable(
        "rgbd_camera",
        "player",
        "--ros-args",
        "-p",
        f"bag:={session / 'session'}",
        "-p",
        "topics:=[/camera/rgbd]",
        "-p",
        "wait_for_topics:=[/camera/rgbd]",
        "-p",
        "min_subscribers:=2",
    )  # tracker + this test
    spin_until(executor, lambda: player.process.poll() is not None, 120.0)
    spin_until(executor, lambda: False, 1.0)
    executor.shutdown()
    node.destroy_node()
    assert tracker.stop() == 0
    assert received["/camera/rgbd"] > 0 and received["/markers"] > 0, received


def start_bringup_mid_session(session, record, ros_env):
    """A session bring-up recording into `record`, returned once the pipeline's results flow
    (the first joint angles seen)."""
    import shlex

    from conftest import Server, wait_for_message
    from sensor_msgs.msg import JointState

    command = [
        sys.executable,
        "-m",
        "rgbd_bringup.commands.bringup",
        "--session",
        str(session),
        "--fastdds-profile",
        str(LOCAL_FASTDDS_PROFILE),
        "--rate",
        "0.25",
        "--record",
        str(record),
    ]
    server = Server("exec " + shlex.join(command), WORKSPACE, ros_env)
    server.wait_for(r"\[player\]: publishing", 120.0)
    domain = int(ros_env["ROS_DOMAIN_ID"])
    assert wait_for_message(domain, "/biomech/joint_states", JointState, 60.0), server.output
    return server


@pytest.mark.parametrize(
    "stop", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=["Ctrl-C", "SIGTERM", "SIGHUP"]
)
def test_a_stop_signal_stops_every_node(session, ros_env, ros_domain_id, tmp_path, stop):
    """Ctrl-C, a supervisor's or `kill`'s SIGTERM, a closed terminal's SIGHUP to the bring-up
    mid-session: every node exits (no ROS process of the run is left), the recording is
    closed and readable (before: SIGTERM and SIGHUP left the five nodes running and the bag
    without metadata)."""
    from conftest import ros_processes

    record = tmp_path / "interrupted"
    server = start_bringup_mid_session(session, record, ros_env)
    server.process.send_signal(stop)
    try:
        code = server.process.wait(timeout=90)
    finally:
        if server.process.poll() is None:
            server.interrupt()
    output = server.output
    assert code == 0, output[-3000:]
    assert "end of bag" not in output  # it really was interrupted
    assert not ros_processes(ros_domain_id), "a node outlived the bring-up"
    with Reader(record) as reader:  # closed properly: metadata and messages readable
        assert sum(c.msgcount for c in reader.connections) > 0


def test_a_node_killed_mid_session_is_named_and_the_rest_stop(
    session, ros_env, ros_domain_id, tmp_path
):
    """SIGKILL of the biomech node mid-session: the bring-up says which node died and how,
    stops the others cleanly (the recording closed and readable) and exits with 1."""
    from conftest import ros_processes

    record = tmp_path / "killed"
    server = start_bringup_mid_session(session, record, ros_env)
    biomech = [
        pid
        for pid, command in ros_processes(ros_domain_id).items()
        if "lib/biomech_pipeline/biomech " in command
    ]
    assert len(biomech) == 1
    os.kill(biomech[0], signal.SIGKILL)
    try:
        code = server.process.wait(timeout=90)
    finally:
        if server.process.poll() is None:
            server.interrupt()
    assert code == 1, server.output[-3000:]
    assert "bringup: biomech_pipeline/biomech exited with -9" in server.output
    assert not ros_processes(ros_domain_id)
    with Reader(record) as reader:
        assert sum(c.msgcount for c in reader.connections) > 0


def bad_rgbd_messages(template):
    """RGBD messages that must be refused: wrong encoding, truncated data, zero depth scale."""
    import copy

    wrong_encoding = copy.deepcopy(template)
    wrong_encoding.color.encoding = "32FC1"
    truncated = copy.deepcopy(template)
    truncated.depth.data = truncated.depth.data[:1000]
    no_scale = copy.deepcopy(template)
    no_scale.depth_scale = 0.0
    return [wrong_encoding, truncated, no_scale]


def biomech_and_a_node(mapping, name, ros_context, start_executable):
    """The biomech node started on `mapping`, and a test node `name` with its executor."""
    biomech = start_executable(
        "biomech_pipeline", "biomech", "--ros-args", "-p", f"mapping_file:={mapping}"
    )
    node = Node(name, context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    return biomech, node, executor


def test_the_biomech_node_describes_its_model_as_a_robot(session, ros_context, start_executable):
    """A subscriber that comes after the node started still gets `robot_description`
    (transient local): the URDF of the session's model, its joints named as the
    joint states the node publishes."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from biomech_pipeline.mapping import SessionMapping
    from biomech_pipeline.urdf import urdf_text

    mapping = session / "mapping.yaml"
    biomech, node, executor = biomech_and_a_node(
        mapping, "robot_viewer", ros_context, start_executable
    )
    assert spin_until(
        executor, lambda: "/biomech/joint_states" in dict(node.get_topic_names_and_types()), 30.0
    )
    received = []
    node.create_subscription(
        conv.RclpyBackend().message_class("std_msgs/msg/String"),
        "/robot_description",
        received.append,
        QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        ),
    )
    assert spin_until(executor, lambda: bool(received), 30.0)
    assert received[0].data == urdf_text(SessionMapping.load(mapping).model)
    executor.shutdown()
    node.destroy_node()
    assert biomech.stop() == 0


def test_segment_poses_are_the_models_frames_for_a_subscriber(
    session, ros_context, start_executable
):
    """`biomech/pose/<segment>` (PoseStamped, lab frame), computed only while someone
    subscribes: fed the session's true markers, each pose a subscriber gets is the model's
    segment frame at the joint angles published with the same stamp (1e-9), for every
    segment in `pose_segments`; a segment no one subscribes to still has its publisher."""
    from biomech_pipeline.mapping import SessionMapping

    mapping = session / "mapping.yaml"
    biomech, node, executor = biomech_and_a_node(
        mapping, "pose_viewer", ros_context, start_executable
    )
    backend = conv.RclpyBackend()
    poses: dict[str, dict[int, object]] = {"thorax": {}, "radius": {}}
    joints: dict[int, object] = {}
    for segment, received in poses.items():
        node.create_subscription(
            backend.message_class("geometry_msgs/msg/PoseStamped"),
            f"/biomech/pose/{segment}",
            lambda msg, received=received: received.setdefault(conv.stamp_from_msg(msg), msg),
            100,
        )
    node.create_subscription(
        backend.message_class("sensor_msgs/msg/JointState"),
        "/biomech/joint_states",
        lambda msg: joints.setdefault(conv.stamp_from_msg(msg), msg),
        100,
    )
    markers = node.create_publisher(
        backend.message_class("rgbd_msgs/msg/MarkerArray"), "/markers", 100
    )
    assert spin_until(
        executor,
        lambda: (
            markers.get_subscription_count() > 0
            and all(node.count_publishers(f"/biomech/pose/{s}") > 0 for s in poses)
        ),
        30.0,
    )
    assert node.count_publishers("/biomech/pose/humerus") > 0  # nobody listens to it here
    with AnyReader([session / "session"], default_typestore=rgbd_typestore()) as reader:
        truth = [c for c in reader.connections if c.topic == "/ground_truth/markers"]
        frames = [bytes(raw) for _, _, raw in reader.messages(connections=truth)][:40]
    for raw in frames:  # the true markers, as a tracker would publish them (camera frame)
        markers.publish(raw)
        spin_until(executor, lambda: False, 0.02)
    assert spin_until(
        executor, lambda: all(len(r) >= 20 for r in poses.values()) and len(joints) >= 20, 30.0
    ), ({s: len(r) for s, r in poses.items()}, len(joints))
    executor.shutdown()
    node.destroy_node()
    assert biomech.stop() == 0
    from scipy.spatial.transform import Rotation

    model = SessionMapping.load(mapping).model.biorbd  # biorbd's own frames
    segments = [model.segment(i).name().to_string() for i in range(model.nbSegment())]
    for segment, received in poses.items():
        stamps = sorted(set(received) & set(joints))
        assert len(stamps) >= 20, segment
        for stamp in stamps:
            q = np.array(joints[stamp].position)
            expected = model.globalJCS(q, segments.index(segment)).to_array()
            pose = received[stamp]
            assert pose.header.frame_id == "lab"
            position = pose.pose.position
            np.testing.assert_allclose(
                [position.x, position.y, position.z], expected[:3, 3], atol=1e-9
            )
            o = pose.pose.orientation
            rotation = Rotation.from_quat([o.x, o.y, o.z, o.w]).as_matrix()
            np.testing.assert_allclose(rotation, expected[:3, :3], atol=1e-9)


def test_bad_input_is_counted_and_the_nodes_keep_running(session, ros_context, start_executable):
    """Malformed frames, duplicate frame numbers, empty and NaN marker arrays, NaN wrenches:
    logged and counted; the nodes then still process good input and exit cleanly."""
    from rclpy.serialization import deserialize_message

    from biomech_pipeline.model import BiomechModel
    from biomech_pipeline.model_builder import REFERENCE_POSE_ARM
    from rgbd_camera.frames import LabelledMarkers

    tracker = start_executable(
        "marker_tracker",
        "tracker",
        "--ros-args",
        "-p",
        f"config_file:={session / 'tracker.yaml'}",
        "-p",
        f"labels_file:={session / 'labels.yaml'}",
    )
    biomech = start_executable("biomech_pipeline", "biomech")
    backend = conv.RclpyBackend()
    node = Node("bad_input", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    reliable = 10
    pubs = {
        "/camera/rgbd": node.create_publisher(
            backend.message_class("rgbd_msgs/msg/RGBD"), "/camera/rgbd", reliable
        ),
        "/markers": node.create_publisher(
            backend.message_class("rgbd_msgs/msg/MarkerArray"), "/markers", reliable
        ),
        "/pedal/wrench": node.create_publisher(
            backend.message_class("geometry_msgs/msg/WrenchStamped"), "/pedal/wrench", reliable
        ),
    }
    outputs = {"/biomech/muscle_forces": 0}

    def count(_msg):
        outputs["/biomech/muscle_forces"] += 1

    node.create_subscription(
        backend.message_class("rgbd_msgs/msg/MuscleForces"),
        "/biomech/muscle_forces",
        count,
        reliable,
    )
    assert spin_until(
        executor,
        lambda: (
            all(p.get_subscription_count() > 0 for p in pubs.values())
            and node.count_publishers("/biomech/muscle_forces") > 0
        ),
        60.0,
    )
    frames = read_bag(session / "session", {"/camera/rgbd"})["/camera/rgbd"]
    rgbd_class = backend.message_class("rgbd_msgs/msg/RGBD")
    template = deserialize_message(frames[0][1], rgbd_class)
    for msg in bad_rgbd_messages(template):
        pubs["/camera/rgbd"].publish(msg)
        # apart enough that a tracker starved for a moment (a VM's host taking its CPU)
        # does not take the next one as the newest and drop this one behind (0.1 s did)
        spin_until(executor, lambda: False, 0.5)
    labelled = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))["frame_number"]
    good = [raw for _, raw, msg in frames if msg.frame_number >= labelled][:6]
    for raw in [*good, good[-1]]:  # the last one twice: out of order
        pubs["/camera/rgbd"].publish(deserialize_message(raw, rgbd_class))
        spin_until(executor, lambda: False, 0.2)
    # biomech: empty and NaN marker arrays, a NaN wrench, then good frames
    model = BiomechModel.default()
    names = model.names.technical_markers
    first = 10_000  # after the tracker's frames, which reach the biomech node too
    empty = LabelledMarkers(
        1,
        first - 2,
        (),
        np.zeros((0, 2)),
        np.zeros((0, 3)),
        np.zeros(0, np.uint8),
        np.zeros(0, np.float32),
    )
    pubs["/markers"].publish(conv.markers_to_msg(empty, backend))
    nan = LabelledMarkers(
        2,
        first - 1,
        names,
        np.zeros((13, 2)),
        np.full((13, 3), np.nan),
        np.ones(13, np.uint8),
        np.ones(13, np.float32),
    )
    pubs["/markers"].publish(conv.markers_to_msg(nan, backend))
    wrench = backend.message_class("geometry_msgs/msg/WrenchStamped")()
    wrench.wrench.force.x = float("nan")
    pubs["/pedal/wrench"].publish(wrench)
    q = np.array(REFERENCE_POSE_ARM)
    for k in range(10):
        position = model.technical_markers(q + 0.01 * k)  # default mapping: camera = lab
        markers = LabelledMarkers(
            10 + k * 16_666_667,
            first + k,
            names,
            np.zeros((13, 2)),
            position,
            np.ones(13, np.uint8),
            np.ones(13, np.float32),
        )
        pubs["/markers"].publish(conv.markers_to_msg(markers, backend))
        spin_until(executor, lambda: False, 0.05)
    assert spin_until(executor, lambda: outputs["/biomech/muscle_forces"] >= 8, 30.0), outputs
    # an older frame and a duplicate of the newest: skipped, no output
    spin_until(executor, lambda: False, 1.0)
    before = outputs["/biomech/muscle_forces"]
    for k in (5, 9):  # the numbers and stamps sent before
        stale = LabelledMarkers(
            10 + k * 16_666_667,
            first + k,
            names,
            np.zeros((13, 2)),
            model.technical_markers(q),
            np.ones(13, np.uint8),
            np.ones(13, np.float32),
        )
        pubs["/markers"].publish(conv.markers_to_msg(stale, backend))
    spin_until(executor, lambda: outputs["/biomech/muscle_forces"] > before, 2.0)
    assert outputs["/biomech/muscle_forces"] == before
    executor.shutdown()
    node.destroy_node()
    assert tracker.process.poll() is None and biomech.process.poll() is None  # still running
    assert tracker.stop() == 0 and biomech.stop() == 0
    # every frame the tracker received is counted: tracked, labelled or skipped with its
    # reason; its camera subscription keeps only the newest frame, so on a starved machine
    # a frame may be overwritten before the tracker takes it (never received, not hidden)
    counts, problems = tracker_final_counts(tracker.output)
    bad, out_of_order = problems.get("bad_frame", 0), problems.get("out_of_order", 0)
    sent_bad, sent = 3, len(good) + 1 + 3
    lost = sent - counts["received"]
    assert 0 <= lost <= 1, (counts, tracker.output[-2000:])
    worked = ("tracked", "labelled", "before_labels", "skipped", "dropped_behind", "left_at_stop")
    assert counts["received"] == sum(counts[k] for k in worked), counts
    assert counts["skipped"] == bad + out_of_order, (counts, problems)
    assert sent_bad - lost <= bad <= sent_bad and 1 - lost <= out_of_order <= 1, problems
    assert bad + out_of_order >= sent_bad + 1 - lost, (lost, problems)
    assert "'bad_markers': 2" in biomech.output, biomech.output[-2000:]
    assert "'bad_wrench': 1" in biomech.output, biomech.output[-2000:]
    assert "'out_of_order': 2" in biomech.output, biomech.output[-2000:]
    # no EMG was sent to this EMG-informed node: every frame's forces are counted as such
    stale = re.search(r"'stale_emg': (\d+)", biomech.output)
    assert stale and int(stale.group(1)) >= 8, biomech.output[-2000:]
    assert "muscle forces of a frame with no EMG activation yet" in biomech.output


def tracker_final_counts(output: str) -> tuple[dict, dict]:
    """The counts and problems dicts of the tracker's final log line."""
    import ast
    import re

    line = next(x for x in output.splitlines() if "tracker counts: " in x)
    counts = ast.literal_eval(re.search(r"counts: (\{[^}]*\})", line).group(1))
    problems = ast.literal_eval(re.search(r"problems: (\{[^}]*\})", line).group(1))
    return counts, problems


def test_emg_blocks_are_mapped_by_channel_name_or_skipped(tmp_path, ros_context, start_executable):
    """EMG blocks whose channel list changes: reordered or with an extra channel, they are
    mapped by name (the activations equal those of the same samples in mapping order, filtered
    here by the core on its own); lacking a mapped channel, with NaN samples, older or
    duplicated, they are skipped and counted; the node keeps running (before: the index of the
    first block was kept, so a reordered block went to the wrong muscles and a shorter one
    raised IndexError in the callback)."""
    from biomech_pipeline.emg import EmgProcessor, EnvelopeSettings
    from biomech_pipeline.model_data import RECORDED_MUSCLES
    from rgbd_camera.frames import EmgBlock

    channels = list(RECORDED_MUSCLES)
    mvc = {c: 0.5 + 0.1 * i for i, c in enumerate(channels)}
    mapping = tmp_path / "mapping.yaml"
    from biomech_pipeline.model_data import RGBD_MARKERS

    content = {
        "model": "default",
        "markers": {m.name: m.name for m in RGBD_MARKERS},
        "emg": dict(RECORDED_MUSCLES),
        "mvc_v": mvc,
    }
    mapping.write_text(yaml.safe_dump(content), encoding="utf-8")
    emg = start_executable(
        "biomech_pipeline", "emg", "--ros-args", "-p", f"mapping_file:={mapping}"
    )
    backend = conv.RclpyBackend()
    node = Node("emg_probe", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    pub = node.create_publisher(backend.message_class("rgbd_msgs/msg/EmgSamples"), "/emg/raw", 10)
    received = []
    node.create_subscription(
        backend.message_class("rgbd_msgs/msg/MuscleActivation"),
        "/emg/activation",
        received.append,
        10,
    )
    assert spin_until(
        executor,
        lambda: pub.get_subscription_count() > 0 and node.count_publishers("/emg/activation") > 0,
        60.0,
    )
    rate, n = 2000.0, 200
    rng = np.random.default_rng(3)
    data = [rng.normal(0, 0.2, (8, n)) for _ in range(3)]  # in mapping order

    def block(k, order, samples, stamp_k=None):
        stamp = round((k if stamp_k is None else stamp_k) * n * 1e9 / rate)
        names = [channels[i] if i < 8 else "spare" for i in order]
        values = np.array([samples[i] if i < 8 else np.zeros(n) for i in order])
        return conv.emg_to_msg(EmgBlock(stamp, rate, tuple(names), values), backend)

    nan_samples = data[0].copy()
    nan_samples[2, 5] = np.nan
    sent = [
        block(0, list(range(8)), data[0]),  # mapping order
        block(1, list(range(8))[::-1], data[1]),  # reversed: mapped by name
        block(2, [0, 1, 2, 3, 4], data[0]),  # a mapped channel missing: skipped
        block(1, list(range(8)), data[1]),  # duplicate stamp: skipped
        block(3, list(range(8)), nan_samples),  # NaN: skipped
        block(4, [8, 3, 1, 0, 7, 2, 6, 5, 4], data[2]),  # an extra channel, shuffled
    ]
    for msg in sent:
        pub.publish(msg)
        spin_until(executor, lambda: False, 0.1)
    assert spin_until(executor, lambda: len(received) >= 3, 20.0), len(received)
    spin_until(executor, lambda: len(received) > 3, 1.0)
    executor.shutdown()
    node.destroy_node()
    assert emg.process.poll() is None  # still running
    assert emg.stop() == 0
    processor = EmgProcessor(np.array([mvc[c] for c in channels]), EnvelopeSettings(rate_hz=rate))
    expected = [processor.process(samples)[:, -1] for samples in data]
    assert len(received) == 3
    muscle_of = dict(RECORDED_MUSCLES)
    for msg, activation in zip(received, expected, strict=True):
        by_muscle = dict(zip(msg.name, msg.activation, strict=True))
        assert set(by_muscle) == set(muscle_of.values())
        np.testing.assert_allclose(
            [by_muscle[muscle_of[c]] for c in channels], activation, rtol=1e-5, atol=1e-7
        )
    assert "'bad_emg': 2" in emg.output and "'out_of_order': 1" in emg.output, emg.output[-2000:]


def call(executor, client, request, timeout_s=20.0):
    assert client.wait_for_service(timeout_sec=timeout_s), client.srv_name
    future = client.call_async(request)
    assert spin_until(executor, future.done, timeout_s)
    return future.result()


def test_tracker_labelling_and_reset_services(session, ros_context, start_executable):
    from rclpy.serialization import deserialize_message

    tracker = start_executable(
        "marker_tracker", "tracker", "--ros-args", "-p", f"config_file:={session / 'tracker.yaml'}"
    )
    backend = conv.RclpyBackend()
    node = Node("labeller", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    rgbd_class = backend.message_class("rgbd_msgs/msg/RGBD")
    frames_pub = node.create_publisher(rgbd_class, "/camera/rgbd", 10)
    markers = []
    node.create_subscription(
        backend.message_class("rgbd_msgs/msg/MarkerArray"), "/markers", markers.append, 10
    )
    label = node.create_client(
        backend.message_class("rgbd_msgs/srv/LabelMarkers"), "/tracker/label_markers"
    )
    reset = node.create_client(
        backend.message_class("rgbd_msgs/srv/ResetTracker"), "/tracker/reset"
    )
    content = yaml.safe_load((session / "labels.yaml").read_text(encoding="utf-8"))
    frames = [
        raw
        for _, raw, m in read_bag(session / "session", {"/camera/rgbd"})["/camera/rgbd"]
        if m.frame_number >= content["frame_number"]
    ][:9]
    assert spin_until(executor, lambda: frames_pub.get_subscription_count() > 0, 30.0)

    def publish(raws):
        for raw in raws:
            frames_pub.publish(deserialize_message(raw, rgbd_class))
            spin_until(executor, lambda: False, 0.15)

    request = label.srv_type.Request(automatic=True)
    response = call(executor, label, request)
    assert not response.success and "no frame received yet" in response.message
    publish(frames[:1])  # the frame showing every marker: labelled automatically
    response = call(executor, label, request)
    assert response.success and response.confidence >= 0.25, response.message
    for name, u, v in zip(response.names, response.u, response.v, strict=True):
        assert np.hypot(u - content["markers"][name][0], v - content["markers"][name][1]) < 2.0
    request = label.srv_type.Request(names=["xiph"], u=[1.0], v=[2.0])
    response = call(executor, label, request)
    assert not response.success and "miss markers" in response.message
    names = list(content["markers"])
    request = label.srv_type.Request(
        names=names,
        u=[content["markers"][n][0] for n in names],
        v=[content["markers"][n][1] for n in names],
    )
    assert call(executor, label, request).success
    publish(frames[1:5])  # labelled on the first, tracked on the next three
    assert spin_until(executor, lambda: len(markers) == 3, 10.0), len(markers)
    assert call(executor, reset, reset.srv_type.Request(keep_labels=True)).success
    publish(frames[5:7])  # re-labelled from the last positions, then tracked
    assert spin_until(executor, lambda: len(markers) == 4, 10.0), len(markers)
    assert call(executor, reset, reset.srv_type.Request(keep_labels=False)).success
    publish(frames[7:9])
    spin_until(executor, lambda: False, 1.0)
    assert len(markers) == 4  # no labels any more: nothing tracked
    executor.shutdown()
    node.destroy_node()
    assert tracker.stop() == 0


def test_emg_mvc_calibration_service(session, tmp_path, ros_context, start_executable):
    from rgbd_camera.frames import EmgBlock

    mapping = yaml.safe_load((session / "mapping.yaml").read_text(encoding="utf-8"))
    mapping.pop("mvc_v", None)  # no MVC: the node must wait for a calibration
    path = tmp_path / "mapping.yaml"
    path.write_text(yaml.safe_dump(mapping, sort_keys=False), encoding="utf-8")
    emg = start_executable("biomech_pipeline", "emg", "--ros-args", "-p", f"mapping_file:={path}")
    backend = conv.RclpyBackend()
    node = Node("calibrator", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    raw_pub = node.create_publisher(
        backend.message_class("rgbd_msgs/msg/EmgSamples"), "/emg/raw", 50
    )
    activations = []
    node.create_subscription(
        backend.message_class("rgbd_msgs/msg/MuscleActivation"),
        "/emg/activation",
        activations.append,
        50,
    )
    mvc = node.create_client(
        backend.message_class("rgbd_msgs/srv/MvcCalibration"), "/emg/mvc_calibration"
    )
    assert spin_until(executor, lambda: raw_pub.get_subscription_count() > 0, 30.0)
    channels = tuple(mapping["emg"])
    rng = np.random.default_rng(0)
    amplitude = np.linspace(1e-4, 8e-4, len(channels))[:, None]  # V, one level per channel

    def send(blocks, start):
        for k in range(blocks):
            samples = amplitude * rng.normal(0.0, 1.0, (len(channels), 216))
            stamp = (start + k) * 100_000_000
            raw_pub.publish(conv.emg_to_msg(EmgBlock(stamp, 2160.0, channels, samples), backend))
            spin_until(executor, lambda: False, 0.01)

    send(5, 0)
    spin_until(executor, lambda: False, 0.5)
    assert activations == []  # no MVC yet
    request = mvc.srv_type.Request(command=mvc.srv_type.Request.STOP)
    assert not call(executor, mvc, request).success  # STOP without START
    assert call(executor, mvc, mvc.srv_type.Request(command=mvc.srv_type.Request.START)).success
    send(30, 5)  # 3 s of EMG
    spin_until(executor, lambda: False, 1.0)
    response = call(executor, mvc, request)
    assert response.success, response.message
    assert list(response.channel_names) == list(channels)
    values = np.array(response.mvc)
    assert (values > 0).all() and (np.diff(values) > 0).all()  # ordered like the amplitudes
    send(5, 35)
    assert spin_until(executor, lambda: len(activations) >= 5, 10.0)
    assert all(0.0 <= a <= 1.0 for msg in activations for a in msg.activation)
    executor.shutdown()
    node.destroy_node()
    assert emg.stop() == 0


def test_a_dead_publisher_and_a_restarted_source(session, ros_context, start_executable):
    """The player is killed mid-session (no goodbye), then a new one starts the session again
    (frame numbers restart, stamps newer): tracker and biomech keep running and follow."""
    tracker = start_executable(
        "marker_tracker",
        "tracker",
        "--ros-args",
        "-p",
        f"config_file:={session / 'tracker.yaml'}",
        "-p",
        f"labels_file:={session / 'labels.yaml'}",
    )
    biomech = start_executable(
        "biomech_pipeline",
        "biomech",
        "--ros-args",
        "-p",
        f"mapping_file:={session / 'mapping.yaml'}",
    )
    backend = conv.RclpyBackend()
    node = Node("watcher", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    outputs = []
    node.create_subscription(
        backend.message_class("rgbd_msgs/msg/MuscleForces"),
        "/biomech/muscle_forces",
        outputs.append,
        100,
    )
    assert spin_until(executor, lambda: node.count_publishers("/biomech/muscle_forces") > 0, 30)
    player_args = (
        "--ros-args",
        "-p",
        f"bag:={session / 'session'}",
        "-p",
        "restamp:=true",
        "-p",
        "topics:=[/camera/rgbd,/pedal/wrench]",
        "-p",
        "wait_for_topics:=[/camera/rgbd,/pedal/wrench]",
        "-p",
        "rate:=0.5",
    )
    first = start_executable("rgbd_camera", "player", *player_args)
    assert spin_until(executor, lambda: len(outputs) >= 10, 60.0), tracker.output[-2000:]
    first.process.kill()  # a dead publisher: no clean shutdown
    first.stop()
    before = len(outputs)
    spin_until(executor, lambda: False, 2.0)
    assert tracker.process.poll() is None and biomech.process.poll() is None
    second = start_executable("rgbd_camera", "player", *player_args)
    assert spin_until(executor, lambda: len(outputs) >= before + 10, 60.0), tracker.output[-2000:]
    second.process.kill()
    second.stop()
    executor.shutdown()
    node.destroy_node()
    assert tracker.stop() == 0 and biomech.stop() == 0
    assert "source_restart" in tracker.output


def test_validation_of_the_recorded_run_agrees_with_an_independent_recount(
    session, graph_run, tmp_path
):
    """`biomech_pipeline validate` on the graph's recording: metrics.json against values
    recomputed here from the bags (frame counts, marker errors vs ground truth, latency off)."""
    import json

    from biomech_pipeline.commands import validate

    _, record = graph_run
    assert validate.main([str(record), "--session", str(session), "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text(encoding="utf-8"))
    outputs = read_bag(record, {"/markers", "/biomech/muscle_forces"})
    truth = {
        int(m.frame_number): conv.markers_from_msg(m)
        for _, _, m in read_bag(session / "session", {"/ground_truth/markers"})[
            "/ground_truth/markers"
        ]
    }
    assert metrics["frames"]["tracked"] == len(outputs["/markers"])
    assert metrics["frames"]["processed"] == len(outputs["/biomech/muscle_forces"])
    errors, clean, swaps = [], [], 0
    for _, _, msg in outputs["/markers"]:
        markers = conv.markers_from_msg(msg)
        gt = truth[markers.frame_number]
        for i, name in enumerate(markers.names):
            j = gt.names.index(name)
            if gt.status[j] != 1 or markers.status[i] != 1:
                continue
            distances = np.linalg.norm(gt.pixels - markers.pixels[i], axis=1)
            nearest = int(np.argmin(np.where(gt.status == 1, distances, np.inf)))
            swapped = nearest != j
            swaps += swapped
            if np.isfinite(markers.positions_m[i]).all():
                errors.append(markers.positions_m[i] - gt.positions_m[j])
                if not swapped:
                    clean.append(errors[-1])

    def rmse(values):
        return 1000 * np.sqrt(np.mean(np.sum(np.array(values) ** 2, axis=1)))

    reported = metrics["markers_vs_ground_truth"]
    # every detected position counts, swapped labels included; the swap-free figure beside
    assert reported["marker_rmse_3d_mm"]["all"] == pytest.approx(rmse(errors), rel=1e-9)
    assert reported["marker_rmse_3d_mm"]["without_swaps"] == pytest.approx(rmse(clean), rel=1e-9)
    assert reported["label_swaps"] == swaps
    assert metrics["latency_ms"] is None  # the run was not stamped live: no latency claimed
    report = (tmp_path / "report.md").read_text(encoding="utf-8")
    assert "markers_agreement.png" in report and (tmp_path / "markers_agreement.png").exists()


def test_three_methods_scaling_and_comparison(session, graph_run, tmp_path):
    """The paper's three methods: a model scaled per method (RGBD: the calibration motion
    through the tracker, and the paper's static trial for comparison; minimal and redundant
    reference sets from static.c3d), the pipeline on the
    reference C3D with each reference set, and the validation's Tables 1 and 2; one
    comparison recomputed here from the analyze CSVs. (2 s: too short for cycle plots.)"""
    import csv
    import json

    from biomech_pipeline.commands import analyze, scale, validate
    from marker_tracker.commands import track

    _, record = graph_run
    info = json.loads((session / "session.json").read_text(encoding="utf-8"))
    caliper = str(info["caliper_c7_manubrium_m"])
    tracked = {}
    for trial, labels in (
        ("static_rgbd", "static_labels"),
        ("calibration_rgbd", "calibration_labels"),
    ):
        tracked[trial] = tmp_path / f"{trial}_markers"
        arguments = [str(session / trial), "--config", str(session / "tracker.yaml")]
        arguments += ["--labels", str(session / f"{labels}.yaml"), "--out", str(tracked[trial])]
        assert track.main([*arguments, "--quiet"]) == 0
    trials = {
        "rgbd": (tracked["calibration_rgbd"], "mapping.yaml", ["--c7-manubrium", caliper]),
        "rgbd static": (tracked["static_rgbd"], "mapping.yaml", ["--c7-manubrium", caliper]),
        "minimal": (session / "static.c3d", "mapping.yaml", ["--c7-manubrium", caliper]),
        "redundant": (session / "static.c3d", "mapping_redundant.yaml", []),
    }
    for name, (trial, mapping, extra) in trials.items():
        assert (
            scale.main(
                [
                    str(trial),
                    "--mapping",
                    str(session / mapping),
                    "--out",
                    str(tmp_path / "scale" / name),
                    "--quiet",
                    *extra,
                ]
            )
            == 0
        )
    for name in ("minimal", "redundant"):
        assert (
            analyze.main(
                [
                    str(session / "reference.c3d"),
                    "--out",
                    str(tmp_path / name),
                    "--start-ns",
                    str(info["start_ns"]),
                    "--mapping",
                    str(tmp_path / "scale" / name / "mapping.yaml"),
                    "--force-channels",
                    "Fx,Fy,Fz",
                    "--quiet",
                ]
            )
            == 0
        )
    out = tmp_path / "report"
    assert (
        validate.main(
            [
                str(record),
                "--session",
                str(session),
                "--out",
                str(out),
                "--run",
                f"minimal={tmp_path / 'minimal'}",
                "--run",
                f"redundant={tmp_path / 'redundant'}",
                *[f"--scaling={n}={tmp_path / 'scale' / n}" for n in trials],
            ]
        )
        == 0
    )
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))

    table = metrics["scaling_factors"]
    assert table["ground truth"]["scales"] == SUBJECT.__dict__
    for segment, value in SUBJECT.__dict__.items():
        # every marker: 0.5 mm noise on >= 8 cm pairs; the caliper has 1 mm noise
        assert table["redundant"]["scales"][segment] == pytest.approx(value, rel=0.015), segment
        if table["minimal"]["measured"][segment]:
            assert table["minimal"]["scales"][segment] == pytest.approx(value, rel=0.015)
        if table["rgbd"]["measured"][segment]:
            # tracked markers over a crank cycle's poses: ~1 mm per marker on the same pairs
            assert table["rgbd"]["scales"][segment] == pytest.approx(value, rel=0.015), segment
            # one pose keeps each marker's centroid bias in it (a marker cut by the
            # limb's silhouette: ~1 px, ~3 mm): the paper's static trial scales worse
            assert table["rgbd static"]["scales"][segment] == pytest.approx(value, rel=0.04)
    errors = {
        name: sum(
            abs(np.log(table[name]["scales"][s] / v))
            for s, v in SUBJECT.__dict__.items()
            if table[name]["measured"][s]
        )
        for name in ("rgbd", "rgbd static")
    }
    assert errors["rgbd"] < errors["rgbd static"], errors
    assert not table["minimal"]["measured"]["scapula"] and table["redundant"]["measured"]["scapula"]

    pairs = metrics["method_comparison"]["pairs"]
    assert set(pairs) == {"rgbd vs minimal", "rgbd vs redundant", "minimal vs redundant"}
    assert set(pairs["rgbd vs minimal"]) == {"q", "tau", "force"}
    truth = metrics["method_comparison"]["vs_ground_truth"]
    assert truth["redundant"]["q"]["rmsd"] < 2.0 and truth["minimal"]["q"]["rmsd"] < 3.0

    def table_of(name, file):
        with (tmp_path / name / file).open(encoding="utf-8") as handle:
            rows = list(csv.reader(handle))[1:]
        t = (np.array([int(r[1]) for r in rows]) - info["start_ns"]) / 1e9
        return t, np.array([[float(v) for v in r[3:]] for r in rows])

    t_min, q_min = table_of("minimal", "q.csv")
    t_red, q_red = table_of("redundant", "q.csv")
    keep = t_min >= t_min[0] + 0.5
    inside = keep & (t_min <= t_red[-1]) & (t_min >= t_red[0])
    red_at = np.column_stack([np.interp(t_min[inside], t_red, q_red[:, k]) for k in range(10)])
    recount = np.degrees(np.sqrt(np.mean((q_min[inside] - red_at) ** 2)))
    assert pairs["minimal vs redundant"]["q"]["rmsd"] == pytest.approx(recount, rel=1e-6)
    report = (out / "report.md").read_text(encoding="utf-8")
    assert "Scaling factors (paper Table 1)" in report and "Runs compared (paper Table 2)" in report
    for name in ("minimal", "redundant"):  # the offline runs' IK, as their timing.json says
        timing = json.loads((tmp_path / name / "timing.json").read_text(encoding="utf-8"))
        assert metrics["ik_of_runs"][name] == timing["ik"]
        assert f"| {name} | {timing['ik']['residual_median_mm']:.2f} / " in report
    with (out / "method_comparison.csv").open(encoding="utf-8") as handle:
        assert len(list(csv.DictReader(handle))) == 9  # 3 pairs x (angles, torques, forces)


def test_a_bag_that_breaks_mid_playback_stops_the_player_with_the_reason(
    session, tmp_path, ros_env
):
    """The bag is cut short while the player reads it (a disk gone, a file overwritten): the
    playback thread's error is logged with its traceback and the player exits with 1 (before:
    the thread died silently and the player spun on, so a session bring-up never ended)."""
    import shlex
    import shutil

    from conftest import Server, installed_executable

    bag = tmp_path / "bag"
    shutil.copytree(session / "session", bag)
    player = installed_executable("rgbd_camera", "player")
    server = Server(
        "exec " + shlex.join([str(player), "--ros-args", "-p", f"bag:={bag}", "-p", "rate:=0.25"]),
        tmp_path,
        ros_env,
    )
    try:
        server.wait_for(r"\[player\]: publishing", 60.0)
        (data,) = bag.glob("*.mcap")
        with data.open("r+b") as handle:
            handle.truncate(data.stat().st_size // 3)
        assert server.process.wait(timeout=60) == 1, server.output[-3000:]
    finally:
        if server.process.poll() is None:
            server.interrupt()
    assert "playback thread failed, stopping" in server.output
    assert "Traceback" in server.output
