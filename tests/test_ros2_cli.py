"""The pip-only `ros2` command (scripts/pip_ros2/ros2, rgbd_camera.ros2_cli) against a real
graph: subprocesses, real DDS on loopback, a bag written here from rclpy-serialized
messages (the bytes every replay and recording is compared with)."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
import yaml
from conftest import WORKSPACE, Server
from message_samples import sample, to_rclpy
from rosbags.highlevel import AnyReader

from rgbd_camera.qos import QosSpec
from rgbd_camera.recording import BagRecorder
from rgbd_camera.typestore import rgbd_typestore

ROS2 = WORKSPACE / "scripts" / "pip_ros2" / "ros2"
RATE_HZ = 60.0
FRAMES = 240  # 4 s of /markers


def ros2(env, *args, timeout=60) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(ROS2), *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout
    )


def read_bag(path):
    """(topic, raw bytes) of every message, in bag order."""
    with AnyReader([path], default_typestore=rgbd_typestore()) as reader:
        return [(c.topic, bytes(raw)) for c, _, raw in reader.messages()]


@pytest.fixture(scope="module")
def markers_bag(tmp_path_factory):
    """/markers (rgbd_msgs/MarkerArray) at 60 Hz and /pedal/wrench at 30 Hz, 4 s; the messages
    are random samples, serialized by rclpy."""
    from rclpy.serialization import serialize_message

    path = tmp_path_factory.mktemp("ros2_cli") / "markers"
    recorder = BagRecorder(path)
    reliable = (QosSpec("reliable", "volatile", "keep_last", 10),)
    recorder.add_topic("/markers", "rgbd_msgs/msg/MarkerArray", reliable)
    recorder.add_topic("/pedal/wrench", "geometry_msgs/msg/WrenchStamped", reliable)
    rng = np.random.default_rng(0)
    for k in range(FRAMES):
        stamp = 1_000_000_000 + int(k * 1e9 / RATE_HZ)
        message = to_rclpy(sample("rgbd_msgs/msg/MarkerArray", rng))
        recorder.write("/markers", serialize_message(message), stamp)
        if k % 2 == 0:
            wrench = to_rclpy(sample("geometry_msgs/msg/WrenchStamped", rng))
            recorder.write("/pedal/wrench", serialize_message(wrench), stamp)
    recorder.close()
    return path


def test_env_sh_puts_ros2_on_path_and_unknown_verbs_are_refused(tmp_path):
    script = f"source {WORKSPACE / 'env.sh'} >/dev/null && command -v ros2 && ros2 doctor"
    result = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60)
    assert result.stdout.splitlines()[0] == str(ROS2)
    assert result.returncode == 2
    assert "'doctor' is not in this pip-only ros2" in result.stderr
    assert "topic list|echo|hz|info" in result.stderr


def test_run_and_bag_info(ros_env, markers_bag):
    result = ros2(ros_env, "run", "rgbd_camera", "bag_info", "--help")
    assert result.returncode == 0 and "usage: bag_info" in result.stdout
    result = ros2(ros_env, "run", "rgbd_camera", "no_such_tool")
    assert result.returncode == 2 and "available: " in result.stderr and "player" in result.stderr
    result = ros2(ros_env, "bag", "info", markers_bag)
    assert result.returncode == 0, result.stderr
    counts = {}
    for topic, _ in read_bag(markers_bag):
        counts[topic] = counts.get(topic, 0) + 1
    assert "Storage id:        mcap" in result.stdout
    assert f"Messages:          {sum(counts.values())}" in result.stdout
    for topic, count in counts.items():
        assert re.search(rf"Topic: {topic} \| Type: \S+ \| Count: {count} \|", result.stdout)
    assert "Duration:          3.98" in result.stdout  # 239 frames of 1/60 s


def test_launch_refuses_what_it_cannot_run(ros_env):
    result = ros2(ros_env, "launch", "biomech_pipeline", "other.launch.py")
    assert result.returncode == 2 and "session_replay.launch.py" in result.stderr
    result = ros2(ros_env, "launch", "rgbd_bringup", "session_replay.launch.py")
    assert result.returncode == 2 and "needs session:=" in result.stderr
    result = ros2(ros_env, "launch", "rgbd_bringup", "session_replay.launch.py", "speed:=2")
    assert result.returncode == 2 and "no argument ['speed']" in result.stderr
    result = ros2(ros_env, "bag", "record", "-o", "x")
    assert result.returncode == 2 and "give topics or -a" in result.stderr


def test_topics_nodes_echo_and_hz_of_a_playing_bag(ros_env, markers_bag, tmp_path):
    """`ros2 bag play --loop` publishes the bag; list, info, node list, echo --once (YAML
    equal to one of the bag's messages) and hz (the bag's 60 Hz within 5 %) see it."""
    from rclpy.serialization import deserialize_message

    from rgbd_camera.ros_node import message_class

    player = Server(f"exec {ROS2} bag play {markers_bag} --loop", tmp_path, ros_env)
    try:
        player.wait_for("publishing", 30)
        listed = ros2(ros_env, "topic", "list", "-t").stdout
        assert "/markers [rgbd_msgs/msg/MarkerArray]" in listed
        assert "/pedal/wrench [geometry_msgs/msg/WrenchStamped]" in listed
        info = ros2(ros_env, "topic", "info", "/markers").stdout
        assert "Type: rgbd_msgs/msg/MarkerArray" in info and "Publisher count: 1" in info
        assert "/player" in ros2(ros_env, "node", "list").stdout.split()
        echoed = ros2(ros_env, "topic", "echo", "--once", "/markers")
        assert echoed.returncode == 0 and echoed.stdout.endswith("---\n")
        shown = yaml.safe_load(echoed.stdout.split("---")[0])
        cls = message_class("rgbd_msgs/msg/MarkerArray")
        stamps = [
            deserialize_message(raw, cls).header.stamp
            for topic, raw in read_bag(markers_bag)
            if topic == "/markers"
        ]
        assert {
            "sec": shown["header"]["stamp"]["sec"],
            "nanosec": shown["header"]["stamp"]["nanosec"],
        } in [{"sec": s.sec, "nanosec": s.nanosec} for s in stamps]
        hz = Server(f"exec {ROS2} topic hz /markers", tmp_path, ros_env)
        hz.wait_for(r"(average rate: [\d.]+[^\n]*\n[^\n]*\n){3}", 30)
        assert hz.interrupt() == 0, hz.output
        rates = [float(r) for r in re.findall(r"average rate: ([\d.]+)", hz.output)]
        assert rates[-1] == pytest.approx(RATE_HZ, rel=0.05), hz.output
    finally:
        player.interrupt()


PLAY_DELAY_S = 6.0  # `ros2 bag play --delay`: the recorder subscribes within it (checked)


def play_into(recorder: Server, source, tmp_path, env, topics=("/markers", "/pedal/wrench")):
    """`ros2 bag play --delay` of `source` once `recorder` is up; returns when the player has
    published everything and its readers acknowledged it (the player waits for that). The
    recorder must have subscribed to every topic before the first message goes."""
    player = Server(f"exec {ROS2} bag play {source} --delay {PLAY_DELAY_S}", tmp_path, env)
    for topic in topics:
        recorder.wait_for(rf"recording {topic} \(", 60)
    assert "publishing" not in player.output, "the recorder subscribed after the first message"
    assert player.process.wait(timeout=120) == 0, player.output


def test_record_then_play_round_trips_every_byte(ros_env, markers_bag, tmp_path):
    """`ros2 bag record` of `ros2 bag play` holds every message of the bag byte for byte;
    recording that recording's replay gives it back again."""
    first, second = tmp_path / "first", tmp_path / "second"
    for source, target in ((markers_bag, first), (first, second)):
        recorder = Server(
            f"exec {ROS2} bag record -o {target} /markers /pedal/wrench", tmp_path, ros_env
        )
        recorder.wait_for(r"recording \[", 30)
        play_into(recorder, source, tmp_path, ros_env)
        assert recorder.interrupt() == 0  # play ends once its readers acknowledged all
        expected = read_bag(source)
        got = read_bag(target)
        for topic in ("/markers", "/pedal/wrench"):
            assert [raw for t, raw in got if t == topic] == [
                raw for t, raw in expected if t == topic
            ], topic


def test_record_all_and_service_call(ros_env, markers_bag, tmp_path):
    """`-a` records every topic that appears (not /rosout); `ros2 service call` reaches the
    EMG node's calibration service and prints the response."""
    emg = Server(f"exec {ROS2} run biomech_pipeline emg", tmp_path, ros_env)
    try:
        emg.wait_for(r"\[emg\]", 30)
        called = ros2(
            ros_env,
            "service",
            "call",
            "/emg/mvc_calibration",
            "rgbd_msgs/srv/MvcCalibration",
            "{command: 0}",
        )
        assert called.returncode == 0, called.stderr
        assert "requester: making request: rgbd_msgs.srv.MvcCalibration_Request(command=0)" in (
            called.stdout
        )
        assert re.search(
            r"response:\nrgbd_msgs\.srv\.MvcCalibration_Response\(success=True", called.stdout
        ), called.stdout
        bad = ros2(
            ros_env,
            "service",
            "call",
            "/emg/mvc_calibration",
            "rgbd_msgs/srv/MvcCalibration",
            "{speed: 1}",
        )
        assert bad.returncode == 2 and "has no field 'speed'" in bad.stderr
    finally:
        emg.interrupt()
    everything = tmp_path / "all"
    recorder = Server(f"exec {ROS2} bag record -a -o {everything}", tmp_path, ros_env)
    recorder.wait_for("recording every topic", 30)
    play_into(recorder, markers_bag, tmp_path, ros_env)
    assert recorder.interrupt() == 0
    topics = {t for t, _ in read_bag(everything)}
    assert {"/markers", "/pedal/wrench"} <= topics and "/rosout" not in topics
