"""The live view: a session bring-up with `--view`, read by a real Foxglove WebSocket client.

The client speaks the Foxglove WebSocket protocol itself (the `websockets` library, over
loopback): it reads the server's channel advertisements, subscribes, and decodes every
message with the schema the server advertised (protobuf descriptors, JSON schemas), so
what the Foxglove app would show is checked, not the SDK's calls.
"""

from __future__ import annotations

import base64
import json
import shlex
import socket
import struct
import sys

import cv2
import numpy as np
import pytest
from conftest import WORKSPACE, Server

from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.scene import STATUS_COLOURS
from biomech_pipeline.simulate import SessionSettings, write_session

pytest.importorskip("foxglove", reason="the viewer needs foxglove-sdk (requirements.txt)")
websockets = pytest.importorskip("websockets.sync.client", reason="the test client: websockets")
from websockets.exceptions import ConnectionClosed  # noqa: E402

descriptor_pb2 = pytest.importorskip("google.protobuf.descriptor_pb2", reason="protobuf")

LOCAL_PROFILE = WORKSPACE / "config" / "fastdds_shm_localhost.xml"
CHANNELS = {"/view/image", "/view/scene", "/view/joint_angles", "/view/muscle_forces"}
MESSAGE_DATA = 0x01  # binary opcode of the protocol's message frames


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("view_session")
    write_session(out, SessionSettings(duration_s=3.0, preset="easy", seed=5, camera_topics=False),
                  progress=False)  # fmt: skip
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def protobuf_class(channel: dict) -> type:
    """The message class of a protobuf channel, from the descriptors it advertised."""
    from google.protobuf import descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


class FoxgloveClient:
    """A minimal client of the Foxglove WebSocket protocol on an open connection: subscribes
    to every channel as it is advertised; `messages[topic]` holds the decoded messages."""

    def __init__(self, ws: object) -> None:
        self.ws = ws
        self.closed = False
        self.server_info: dict = {}
        self.channels: dict[int, dict] = {}
        self.subscribed: dict[int, dict] = {}  # subscription id -> channel
        self.messages: dict[str, list] = {}
        self.decoders: dict[int, object] = {}

    def read(self, timeout_s: float) -> bool:
        """One frame of the server; False when none came within the timeout or the server
        closed the connection (`closed`)."""
        try:
            frame = self.ws.recv(timeout=timeout_s)
        except TimeoutError:
            return False
        except ConnectionClosed:
            self.closed = True
            return False
        if isinstance(frame, str):
            self._on_json(json.loads(frame))
        elif frame[0] == MESSAGE_DATA:
            subscription, _log_time = struct.unpack_from("<IQ", frame, 1)
            channel = self.subscribed[subscription]
            payload = frame[13:]
            decode = self.decoders[channel["id"]]
            self.messages.setdefault(channel["topic"], []).append(decode(payload))
        return True

    def _on_json(self, message: dict) -> None:
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            new = []
            for channel in message["channels"]:
                self.channels[channel["id"]] = channel
                if channel["encoding"] == "protobuf":
                    self.decoders[channel["id"]] = protobuf_class(channel).FromString
                else:
                    assert channel["encoding"] == "json", channel
                    self.decoders[channel["id"]] = json.loads
                sub = len(self.subscribed)
                self.subscribed[sub] = channel
                new.append({"id": sub, "channelId": channel["id"]})
            self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))


def test_the_live_view_streams_what_the_session_computes(session, ros_env):
    """Through `bringup --session --view`: the server binds loopback, advertises the image,
    scene and plot channels, and every message decodes to the session's content: JPEG
    frames of the camera's size, scenes with the 13 tracked markers, the skeleton and one
    path per muscle, joint angles per DoF in degrees and forces per muscle; at most the
    view's rate, fewer than the camera's frames."""
    port = free_port()
    command = [sys.executable, "-m", "biomech_pipeline.bringup", "--session", str(session),
               "--fastdds-profile", str(LOCAL_PROFILE), "--rate", "0.5", "--view",
               "--view-port", str(port)]  # fmt: skip
    bringup = Server("exec " + shlex.join(command), WORKSPACE, ros_env)
    try:
        bringup.wait_for(rf"\[viewer\]: live view on ws://127\.0\.0\.1:{port} ", 120.0)
        url = f"ws://127.0.0.1:{port}"
        with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            client = FoxgloveClient(ws)
            assert ws.subprotocol == "foxglove.sdk.v1"
            while not client.closed and (bringup.process.poll() is None or client.read(1.0)):
                client.read(1.0)  # until the session ends and the server closes
    finally:
        code = bringup.interrupt() if bringup.process.poll() is None else bringup.process.wait()
    assert code == 0, bringup.output[-3000:]
    assert client.server_info["name"] == "rgbd upper limb"
    assert {c["topic"] for c in client.channels.values()} == CHANNELS
    got = client.messages
    assert all(got.get(t) for t in CHANNELS), {t: len(got.get(t, [])) for t in CHANNELS}

    frames = 3.0 * 60  # the session's camera frames; replayed at half speed over ~6 s
    view_rate_bound = 15.0 * (3.0 / 0.5) * 1.5  # 15 Hz over the replay, and start-up slack
    for topic in CHANNELS:
        assert len(got[topic]) <= min(frames, view_rate_bound), (topic, len(got[topic]))

    image = got["/view/image"][-1]
    assert image.format == "jpeg"
    pixels = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
    assert pixels.shape == (240, 424, 3)  # half the camera's 848x480 (image_scale)

    model = SessionMapping.load(session / "mapping.yaml").model
    scene = got["/view/scene"][-1]
    entities = {e.id: e for e in scene.entities}
    assert {f"muscles/{i}" for i in range(model.n_muscles)} <= set(entities)
    tracked = [len({e.id: e for e in u.entities}["tracked/0"].spheres) for u in got["/view/scene"]]
    assert max(tracked) == 13 and min(tracked) >= 7, tracked  # those with a position
    palette = {tuple(np.float32(c)) for c in STATUS_COLOURS.values()}
    for sphere in entities["tracked/0"].spheres:
        c = sphere.color
        assert tuple(np.float32((c.r, c.g, c.b, c.a))) in palette
    assert len(entities["model_markers/0"].spheres) == len(model.names.markers)
    assert entities["skeleton/0"].lines and all(e.frame_id == "lab" for e in entities.values())
    muscle_points = [len(entities[f"muscles/{i}"].lines[0].points) for i in range(model.n_muscles)]
    assert min(muscle_points) >= 2 and max(muscle_points) > 2  # origin, via points, insertion

    angles = got["/view/joint_angles"][-1]
    assert set(angles) == {"stamp_ns", *model.names.dofs}
    values = np.array([angles[d] for d in model.names.dofs], dtype=float)
    assert np.isfinite(values).all() and np.abs(values).max() < 360.0
    assert np.abs(values).max() > 3.0  # degrees, not radians: the arm moves
    forces = got["/view/muscle_forces"][-1]
    assert set(forces) == {"stamp_ns", *model.names.muscles}
    assert "[viewer]: viewer sent:" in bringup.output


def test_the_biomech_node_publishes_the_scene_for_ros_tools(session, ros_env, ros_context):
    """A ROS subscriber on `/biomech/scene` (as RViz) gets the scene at no more than the
    scene rate, fewer than the frames: the tracked markers, the model's markers, the
    skeleton and a strip per muscle, in the lab frame, stamped as a processed frame."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from rgbd_camera.conversions import RclpyBackend, stamp_from_msg

    backend = RclpyBackend()
    node = Node("scene_viewer", context=ros_context)
    scenes, joints = [], []
    node.create_subscription(backend.message_class("visualization_msgs/msg/MarkerArray"),
                             "/biomech/scene", scenes.append, 100)  # fmt: skip
    node.create_subscription(backend.message_class("sensor_msgs/msg/JointState"),
                             "/biomech/joint_states", joints.append, 1000)  # fmt: skip
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    command = [sys.executable, "-m", "biomech_pipeline.bringup", "--session", str(session),
               "--fastdds-profile", str(LOCAL_PROFILE), "--rate", "0.5"]  # fmt: skip
    bringup = Server("exec " + shlex.join(command), WORKSPACE, ros_env)
    try:
        while bringup.process.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        for _ in range(40):  # what is still in flight
            executor.spin_once(timeout_sec=0.05)
    finally:
        code = bringup.interrupt() if bringup.process.poll() is None else bringup.process.wait()
        executor.shutdown()
        node.destroy_node()
    assert code == 0, bringup.output[-3000:]
    assert scenes and joints
    replay_s = 3.0 / 0.5
    assert len(scenes) <= 15.0 * replay_s * 1.2 and len(scenes) < 0.75 * len(joints), (
        len(scenes), len(joints))  # fmt: skip
    model = SessionMapping.load(session / "mapping.yaml").model
    processed = {stamp_from_msg(j) for j in joints}
    for scene in scenes:
        by_ns: dict[str, list] = {}
        for marker in scene.markers:
            by_ns.setdefault(marker.ns, []).append(marker)
            assert marker.header.frame_id == "lab"
        assert {stamp_from_msg(m) for m in scene.markers} <= processed
        assert len(by_ns["muscles"]) == model.n_muscles
        assert len(by_ns["model_markers"][0].points) == len(model.names.markers)
        assert 7 <= len(by_ns["tracked"][0].points) <= 13
        assert by_ns["skeleton"][0].points
