"""rgbd_msgs across libraries and processes: rclpy <-> DDS <-> rosbags.

Samples come from tests/message_samples.py (field types walked from the
rosidl-generated classes, values from a seeded generator), so the expected
messages do not depend on the code under test.
"""

import numpy as np
import pytest
from conftest import spin_until
from message_samples import (
    camera_frame,
    cdr_layout,
    interface_types,
    message_class,
    sample,
    to_rclpy,
    to_rosbags,
)
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message

from rgbd_camera.conversions import rgbd_from_msg
from rgbd_camera.typestore import rgbd_typestore

MESSAGE_TYPES = interface_types("msg")
SERVICE_TYPES = interface_types("srv")
SEEDS = 4  # samples per message type over DDS
# Standard types the conversions write into bags, checked like the custom ones.
STANDARD_TYPES = [
    "sensor_msgs/msg/Image",
    "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/WrenchStamped",
]
LATCHED = QoSProfile(
    depth=SEEDS, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
)


@pytest.fixture(scope="module")
def typestore():
    return rgbd_typestore()


def test_every_interface_of_the_design_exists():
    required = {
        "RGBD",
        "Marker",
        "MarkerArray",
        "JointKinematics",
        "JointTorques",
        "MuscleForces",
        "EmgSamples",
        "MuscleActivation",
    }
    assert required <= {t.rsplit("/", 1)[1] for t in MESSAGE_TYPES}
    assert len(SERVICE_TYPES) >= 3


@pytest.mark.parametrize("type_name", MESSAGE_TYPES + STANDARD_TYPES)
@pytest.mark.parametrize("seed", range(6))
def test_rosbags_cdr_equals_rclpy_serialization(type_name, seed, typestore):
    """Same bytes wherever CDR defines them; rosbags pads with zeros.

    rclpy's serialize_message (rmw_serialize) leaves alignment padding
    uninitialized and may append up to 4 surplus bytes per empty sequence, so
    padding bytes are compared through an independent CDR layout instead.
    """
    tree = sample(type_name, seed)
    ours = bytes(typestore.serialize_cdr(to_rosbags(tree, typestore), type_name))
    theirs = bytes(serialize_message(to_rclpy(tree)))
    length, is_data = cdr_layout(tree)
    assert len(ours) == length
    assert len(theirs) >= length
    assert [i for i in range(length) if is_data[i] and ours[i] != theirs[i]] == []
    assert all(ours[i] == 0 for i in range(length) if not is_data[i])
    # and each library decodes the other's bytes to the same message
    assert deserialize_message(ours, message_class(type_name)) == to_rclpy(tree)


@pytest.mark.parametrize("type_name", MESSAGE_TYPES + STANDARD_TYPES)
def test_type_hash_equals_the_one_rclpy_reports(type_name, typestore, ros_context):
    node = ros_context_node(ros_context, "hash_probe")
    topic = "/hash_probe"
    node.create_publisher(message_class(type_name), topic, 1)
    info = node.get_publishers_info_by_topic(topic)
    assert len(info) == 1
    assert str(info[0].topic_type_hash) == typestore.hash_rihs01(type_name)
    node.destroy_node()


def ros_context_node(context, name):
    from rclpy.node import Node

    return Node(name, context=context)


def test_messages_and_services_cross_processes_intact(typestore, ros_context, start_node):
    publisher = start_node("sample_publisher.py", str(SEEDS))
    node = ros_context_node(ros_context, "sample_subscriber")
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    received = {t: [] for t in MESSAGE_TYPES}
    wire = {t: [] for t in MESSAGE_TYPES}
    frames = []
    for type_name in MESSAGE_TYPES:
        topic = f"/samples/{type_name.rsplit('/', 1)[1]}"
        cls = message_class(type_name)
        node.create_subscription(cls, topic, received[type_name].append, LATCHED)
        node.create_subscription(cls, topic, wire[type_name].append, LATCHED, raw=True)
    node.create_subscription(
        message_class("rgbd_msgs/msg/RGBD"),
        "/camera/rgbd",
        frames.append,
        QoSProfile(
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        ),
    )

    def complete():
        return frames and all(
            len(received[t]) == SEEDS and len(wire[t]) == SEEDS for t in MESSAGE_TYPES
        )

    try:
        spin_until(executor, lambda: complete() or publisher.process.poll() is not None, 60)
        if not complete():
            counts = {t: (len(received[t]), len(wire[t])) for t in MESSAGE_TYPES}
            code = publisher.stop()
            pytest.fail(
                f"received {counts}, {len(frames)} frames; publisher ({code}):\n{publisher.output}"
            )
        for type_name in MESSAGE_TYPES:
            for seed in range(SEEDS):
                tree = sample(type_name, seed)
                assert received[type_name][seed] == to_rclpy(tree), (type_name, seed)
                # the DDS wire bytes are what rosbags writes into a bag, plus the
                # zero padding of the RTPS payload to a multiple of 4 bytes
                ours = bytes(typestore.serialize_cdr(to_rosbags(tree, typestore), type_name))
                raw = bytes(wire[type_name][seed])
                assert raw[: len(ours)] == ours, (type_name, seed)
                assert len(raw) % 4 == 0 and raw[len(ours) :] == bytes(len(raw) - len(ours))
                decoded = typestore.deserialize_cdr(raw, type_name)
                assert bytes(typestore.serialize_cdr(decoded, type_name)) == ours

        expected = camera_frame(0)
        got = rgbd_from_msg(frames[0])
        assert got.stamp_ns == expected.stamp_ns and got.intrinsics == expected.intrinsics
        np.testing.assert_array_equal(got.color, expected.color)
        np.testing.assert_array_equal(got.depth, expected.depth)

        for type_name in SERVICE_TYPES:
            name = type_name.rsplit("/", 1)[1]
            client = node.create_client(message_class(type_name), f"/samples/{name}")
            assert client.wait_for_service(timeout_sec=20), name
            future = client.call_async(to_rclpy(sample(f"{type_name}_Request", 0)))
            assert spin_until(executor, future.done, timeout_s=20), name
            assert future.result() == to_rclpy(sample(f"{type_name}_Response", 0)), name
    finally:
        executor.shutdown()
        node.destroy_node()
        code = publisher.stop()
    assert code == 0, publisher.output
