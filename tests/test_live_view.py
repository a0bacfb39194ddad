"""The live view: a session bring-up with `--view`, read by a real Foxglove WebSocket client.

The client (`biomech_pipeline.view_client`) speaks the Foxglove WebSocket protocol itself
(the `websockets` library, over loopback): it reads the server's channel advertisements,
subscribes, and decodes every message with the schema the server advertised (protobuf
descriptors, JSON schemas), so what the Foxglove app would show is checked, not the
SDK's calls.
"""

from __future__ import annotations

import shlex
import socket
import sys

import cv2
import numpy as np
import pytest
from conftest import LOCAL_FASTDDS_PROFILE, WORKSPACE, Server

from biomech_pipeline.mapping import SessionMapping
from biomech_pipeline.scene import STATUS_COLOURS
from biomech_pipeline.synthetic_session import SessionSettings, write_session

pytest.importorskip("foxglove", reason="the viewer needs foxglove-sdk (requirements.txt)")
pytest.importorskip("websockets.sync.client", reason="the snapshot client: websockets")
pytest.importorskip("google.protobuf", reason="the test client decodes protobuf")
from biomech_pipeline import view_snapshot
from biomech_pipeline.commands import view_snapshot as view_snapshot_command
from biomech_pipeline.view_client import SUBPROTOCOL

CHANNELS = {"/view/image", "/view/scene", "/view/joint_angles", "/view/muscle_forces"}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    out = tmp_path_factory.mktemp("view_session")
    write_session(
        out,
        SessionSettings(duration_s=3.0, preset="easy", seed=5, camera_topics=False),
        progress=False,
    )
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_live_view_streams_what_the_session_computes(session, ros_env, tmp_path):
    """Through `bringup --session --view`: the server binds loopback, advertises the image,
    scene and plot channels, and every message decodes to the session's content: JPEG
    frames of the camera's size, scenes with the 13 tracked markers, the skeleton and one
    path per muscle, joint angles per DoF in degrees and forces per muscle; at most the
    view's rate, fewer than the camera's frames."""
    port = free_port()
    command = [
        sys.executable,
        "-m",
        "rgbd_bringup.commands.bringup",
        "--session",
        str(session),
        "--fastdds-profile",
        str(LOCAL_FASTDDS_PROFILE),
        "--rate",
        "0.5",
        "--view",
        "--view-port",
        str(port),
    ]
    bringup = Server("exec " + shlex.join(command), WORKSPACE, ros_env)
    try:
        bringup.wait_for(rf"\[viewer\]: live view on ws://127\.0\.0\.1:{port} ", 120.0)
        # connected until the session ends and the server closes (the snapshot's client)
        client = view_snapshot.collect(f"ws://127.0.0.1:{port}", 300.0)
    finally:
        code = bringup.interrupt() if bringup.process.poll() is None else bringup.process.wait()
    assert code == 0, bringup.output[-3000:]
    assert client.ws.subprotocol == SUBPROTOCOL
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
    assert min(tracked) >= 7 and max(tracked) <= 13, tracked  # those with a position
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
    # the player sent the viewer a copy of some frames (their rate: test_camera_node's), and
    # each image shown is one of them
    copies = int(bringup.output.split("for live views {'/camera/rgbd_throttle': ")[1].split("}")[0])
    assert len(got["/view/image"]) <= copies < frames, (copies, len(got["/view/image"]))

    # the snapshot of what was received: the four panels, the newest image among them
    picture = cv2.imread(str(view_snapshot.draw(got, tmp_path / "view.png")), cv2.IMREAD_COLOR)
    assert picture.shape == (800, 1300, 3)
    top_left = picture[:400, :650].reshape(-1, 3)
    assert len(np.unique(top_left, axis=0)) > 1000  # a camera image, not an empty panel


def test_the_snapshot_says_when_no_viewer_runs(capsys):
    """No server at the address: exit code 2 and what to start, no picture."""
    url = f"ws://127.0.0.1:{free_port()}"
    assert view_snapshot_command.main(["--url", url, "--wait", "0.5", "--out", "never.png"]) == 2
    assert "no live view at" in capsys.readouterr().err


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
    node.create_subscription(
        backend.message_class("visualization_msgs/msg/MarkerArray"),
        "/biomech/scene",
        scenes.append,
        100,
    )
    node.create_subscription(
        backend.message_class("sensor_msgs/msg/JointState"),
        "/biomech/joint_states",
        joints.append,
        1000,
    )
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    command = [
        sys.executable,
        "-m",
        "rgbd_bringup.commands.bringup",
        "--session",
        str(session),
        "--fastdds-profile",
        str(LOCAL_FASTDDS_PROFILE),
        "--rate",
        "0.5",
    ]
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
        len(scenes),
        len(joints),
    )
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
