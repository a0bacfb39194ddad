"""`biomech_pipeline viewer`: the running session live in the Foxglove app, no ROS desktop needed.

A Foxglove SDK WebSocket server (`host`:`port`, loopback by default: only this computer
connects) streams, at `rate_hz` (15 Hz; the image as often as its source sends a frame,
up to twice that):

- `/view/image` (foxglove.CompressedImage, JPEG): the camera's colour image (at
  `image_scale`, half size by default) with the tracked markers of the same frame drawn
  by status (`marker_tracker.annotate`);
- `/view/scene` (foxglove.SceneUpdate, lab frame): the tracked markers, the model's
  markers, skeleton and muscles coloured by force (`biomech_pipeline.scene`, built here
  from the joint angles, on the model of `mapping_file`, as the biomech node's
  `/biomech/scene` for RViz);
- `/view/joint_angles` and `/view/muscle_forces` (JSON, one number per DoF, degrees, or
  per muscle, N): for the Plot panel.

In the Foxglove app (desktop or web): Open connection > Foxglove WebSocket >
`ws://localhost:8765`. The frames come from `camera/rgbd_throttle`, the copy of 15
frames per second that the camera and player nodes send only while someone subscribes
(`camera_topic:=camera/rgbd` beside a source without it: DDS then hands the viewer
every 2 MB frame, more CPU). The inputs are read at each send, not as they come: the
frames with a queue of one (only the newest is copied out of DDS, only its colour image
read, from the bytes, and none while no client shows the image), the others with short
queues; so the viewer's work follows its own rate, not the camera's, and the pipeline's
nodes do none for it. A frame whose markers have not come yet is shown at the next
send, with them (one send later; without them when the tracker never gives them).
Counts of what was sent are logged at the end; a frame that cannot be decoded is
counted and skipped.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np
from rclpy.node import Node

from biomech_pipeline import live_view
from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.model import ModelError
from biomech_pipeline.scene import SceneBuilder
from marker_tracker.annotate import annotate
from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.frames import LabelledMarkers
from rgbd_camera.qos import QosSpec
from rgbd_camera.ros_node import (
    OPENCV_THREADS_HELP,
    GuardedThread,
    NodeConfigError,
    ProblemLog,
    dataclass_parameters,
    declare_parameters,
    inputs_node,
    log_final,
    message_class,
    qos_profile,
    run_node,
    set_opencv_threads,
    take_waiting,
)
from rgbd_camera.settings import setting


class ColourFrame(NamedTuple):
    """A camera frame's colour image (H, W, 3) uint8, as `rgbd_color_from_cdr` reads it."""

    stamp_ns: int
    frame_number: int
    frame_id: str
    color: np.ndarray
    encoding: str


CHANNELS = ("/view/image", "/view/scene", "/view/joint_angles", "/view/muscle_forces")
MARKERS_QUEUE = 30  # marker frames kept between two sends (0.5 s at 60 Hz), matched by frame
NEWEST_QUEUE = 2  # joint states and forces kept: the newest (one has its markers, its forces)


@dataclass(frozen=True)
class ViewerSettings:
    """Parameters of the viewer node."""

    host: str = setting(
        "127.0.0.1",
        "address the WebSocket server binds to (loopback: only"
        " this computer; 0.0.0.0 opens it to the network)",
    )
    port: int = setting(8765, "its port (the Foxglove app's default connection)")
    rate_hz: float = setting(15.0, "rate of the image, scene and plots sent (Hz)")
    jpeg_quality: int = setting(80, "JPEG quality of the image (0-100)")
    image_scale: float = setting(
        0.5,
        "size of the image sent, of the camera's (0-1]: half"
        " (424x240 of a D455's 848x480) costs a quarter",
    )
    mapping_file: str = setting("", "session mapping YAML of the model shown (empty: default)")
    camera_topic: str = setting(
        topics.RGBD_THROTTLE,
        "input rgbd_msgs/RGBD topic (the camera's copy for live views; camera/rgbd: all)",
    )
    markers_topic: str = setting(topics.MARKERS, "input rgbd_msgs/MarkerArray topic")
    joint_states_topic: str = setting(topics.JOINT_STATES, "input sensor_msgs/JointState")
    muscle_forces_topic: str = setting(topics.MUSCLE_FORCES, "input rgbd_msgs/MuscleForces")
    lab_frame: str = setting("lab", "frame id of the scene")
    opencv_threads: int = setting(1, OPENCV_THREADS_HELP)


class ViewerNode(Node):
    """The pipeline's topics in, a Foxglove WebSocket stream out."""

    def __init__(self) -> None:
        super().__init__("viewer")
        s: ViewerSettings = declare_parameters(self, ViewerSettings())
        self.settings = s
        if not s.rate_hz > 0 or not 0 <= s.jpeg_quality <= 100 or not 0 < s.image_scale <= 1:
            raise NodeConfigError(
                f"rate_hz {s.rate_hz} must be > 0, jpeg_quality"
                f" {s.jpeg_quality} within 0-100 and image_scale"
                f" {s.image_scale} within (0, 1]"
            )
        set_opencv_threads(s.opencv_threads)
        try:
            mapping = SessionMapping.load(s.mapping_file) if s.mapping_file else None
            mapping = mapping or SessionMapping.default()
        except (MappingError, ModelError, OSError) as err:
            raise NodeConfigError(str(err)) from err
        self.scene = SceneBuilder(mapping.model, mapping.camera_to_lab)
        import foxglove
        from foxglove.channels import CompressedImageChannel
        from foxglove.messages import SceneUpdate

        try:
            self.server = foxglove.start_server(name="rgbd upper limb", host=s.host, port=s.port)
        except Exception as err:  # the SDK raises RuntimeError from Rust (port taken, ...)
            raise NodeConfigError(
                f"cannot serve the live view on {s.host}:{s.port}: {err}"
                " (another viewer or program on that port? -p port:=...)"
            ) from err
        self.image_channel = CompressedImageChannel("/view/image")
        self.scene_channel = foxglove.Channel(
            "/view/scene", schema=SceneUpdate.get_schema(), message_encoding="protobuf"
        )
        self.plot_channels = {
            "/view/joint_angles": foxglove.Channel(
                "/view/joint_angles", schema=live_view.plot_schema(mapping.model.names.dofs)
            ),
            "/view/muscle_forces": foxglove.Channel(
                "/view/muscle_forces", schema=live_view.plot_schema(mapping.model.names.muscles)
            ),
        }
        self.problems = ProblemLog(self)
        self.counts = dict.fromkeys(CHANNELS, 0)
        # inputs on a node no executor spins: read at each send (take_waiting)
        self.inputs = inputs_node(self)
        newest = qos_profile(QosSpec.named("SENSOR_DATA", depth=1))
        markers = qos_profile(QosSpec.named("DEFAULT", depth=MARKERS_QUEUE))
        results = qos_profile(QosSpec.named("DEFAULT", depth=NEWEST_QUEUE))

        def subscribe(kind: str, topic: str, qos: object, raw: bool = False) -> object:
            return self.inputs.create_subscription(
                message_class(kind), topic, lambda _: None, qos, raw=raw
            )

        self.frames = subscribe("rgbd_msgs/msg/RGBD", s.camera_topic, newest, raw=True)
        self.markers = subscribe("rgbd_msgs/msg/MarkerArray", s.markers_topic, markers, raw=True)
        self.joints = subscribe("sensor_msgs/msg/JointState", s.joint_states_topic, results)
        self.forces = subscribe("rgbd_msgs/msg/MuscleForces", s.muscle_forces_topic, results)
        self._markers_by_frame: dict[int, tuple[int, bytes]] = {}  # number -> (stamp, bytes)
        self._pending: object | None = None  # a decoded frame waiting for its markers
        # paced on a thread of its own: rclpy's executor would rebuild its wait set at
        # every timer tick, costing as much CPU as the sends themselves (cProfile)
        self._stop = threading.Event()
        self._thread = GuardedThread(self, self._run, "view")
        self.workers = (self._thread,)
        self._thread.start()
        self.get_logger().info(
            f"live view on ws://{s.host}:{s.port} ({', '.join(CHANNELS)} at {s.rate_hz:g} Hz):"
            " in the Foxglove app, Open connection > Foxglove WebSocket > this address"
        )

    def _run(self) -> None:
        """Until stopped, twice per 1 / rate_hz s (no catching up after a stall): the newest
        frame if a new one came (so the image follows its source's rate, up to twice the
        view's, rather than beating against it), and every second time the results."""
        period = 0.5 / self.settings.rate_hz
        due, tick = time.monotonic(), 0
        while not self._stop.wait(max(0.0, due - time.monotonic())):
            self._send(results=tick % 2 == 0)
            due, tick = max(due + period, time.monotonic()), tick + 1

    def _send(self, results: bool) -> None:
        """What came since the last send, the newest of each, to the clients that subscribe
        to it (a channel no one looks at costs nothing): the image, and with `results` the
        scene and plots."""
        for raw in take_waiting(self.markers):  # kept serialized: decoded when shown
            try:
                stamp_ns, number = conv.stamp_and_number_from_cdr(raw)
            except conv.ConversionError as err:
                self.problems.report("bad_markers", f"marker frame not shown: {err}")
                continue
            self._markers_by_frame[number] = (stamp_ns, raw)
        while len(self._markers_by_frame) > MARKERS_QUEUE:
            del self._markers_by_frame[next(iter(self._markers_by_frame))]
        self._send_image()
        if not results:
            return
        joints, forces = take_waiting(self.joints), take_waiting(self.forces)
        if self.scene_channel.has_sinks():
            by_stamp = dict(self._markers_by_frame.values())
            # the newest joint angles whose frame's markers are here (the markers' copy to
            # this node can come after the results computed from them: then the next send)
            complete = [j for j in joints if conv.stamp_from_msg(j) in by_stamp]
            if complete:
                raw = by_stamp[conv.stamp_from_msg(complete[-1])]
                self._send_scene(complete[-1], self._markers(raw), forces)
        if joints:
            self._plot("/view/joint_angles", live_view.joint_angles, joints[-1])
        if forces:
            self._plot("/view/muscle_forces", live_view.muscle_forces, forces[-1])

    def _markers(self, raw: bytes) -> LabelledMarkers | None:
        """A marker frame decoded (None, counted, when it does not decode)."""
        try:
            return conv.markers_from_cdr(raw)
        except conv.ConversionError as err:
            self.problems.report("bad_markers", f"marker frame not shown: {err}")
            return None

    def _markers_of(self, frame_number: int) -> tuple[bool, LabelledMarkers | None]:
        """(whether the frame's markers came, the markers decoded)."""
        kept = self._markers_by_frame.get(frame_number)
        return (False, None) if kept is None else (True, self._markers(kept[1]))

    def _send_image(self) -> None:
        """The pending frame with its markers (or without, a send late), then the newest."""
        if not self.image_channel.has_sinks():  # the queue of one keeps only the newest
            self._pending = None
            return
        raws = take_waiting(self.frames)
        frame = None
        if raws:
            try:  # the colour image only, read from the bytes (no depth, no message objects)
                frame = ColourFrame(*conv.rgbd_color_from_cdr(raws[-1]))
            except conv.ConversionError as err:
                self.problems.report("bad_frame", f"camera frame not shown: {err}")
        pending, self._pending = self._pending, None
        if pending is not None:
            self._log_image(pending, self._markers_of(pending.frame_number)[1])
        if frame is None:
            return
        came, markers = self._markers_of(frame.frame_number)
        if came:
            self._log_image(frame, markers)
        else:
            self._pending = frame

    def _log_image(self, frame: ColourFrame, markers: LabelledMarkers | None) -> None:
        image = frame.color if frame.encoding == "bgr8" else frame.color[..., ::-1]
        scale = self.settings.image_scale
        if scale < 1:  # the markers drawn after, at their scaled pixels: crisp at any size
            size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
            if markers is not None:
                markers = dataclasses.replace(markers, pixels=markers.pixels * scale)
        if markers is not None:
            image = annotate(image, markers)
        quality = [cv2.IMWRITE_JPEG_QUALITY, self.settings.jpeg_quality]
        ok, jpeg = cv2.imencode(".jpg", image, quality)
        if not ok:
            self.problems.report("not_encoded", "a frame could not be JPEG-encoded")
            return
        self.image_channel.log(
            live_view.image_message(jpeg.tobytes(), frame.stamp_ns, frame.frame_id)
        )
        self.counts["/view/image"] += 1

    def _send_scene(
        self, joint_state: object, tracked: LabelledMarkers | None, forces: list
    ) -> None:
        """The scene at these joint angles, with their frame's markers and forces."""
        try:
            sample = conv.joint_state_from_msg(joint_state)
        except conv.ConversionError as err:
            self.problems.report("bad_joint_state", f"joint state not shown: {err}")
            return
        if sample.position.shape != (self.scene.model.nq,):
            self.problems.report(
                "bad_joint_state",
                f"{sample.position.size} joint angles for {self.scene.model.nq} DoFs: not shown",
            )
            return
        if tracked is None:
            return
        solved = [m for m in forces if conv.stamp_from_msg(m) == sample.stamp_ns]
        n = self.scene.model.n_muscles
        force = np.array(solved[-1].force, dtype=np.float64) if solved else np.full(n, np.nan)
        if force.shape != (n,):
            force = np.full(n, np.nan)
        scene = self.scene.build(
            sample.position,
            sample.stamp_ns,
            tracked.positions_m,
            tracked.names,
            tracked.status,
            force,
        )
        self.scene_channel.log(live_view.scene_update(scene, self.settings.lab_frame))
        self.counts["/view/scene"] += 1

    def _plot(self, topic: str, convert: object, msg: object) -> None:
        channel = self.plot_channels[topic]
        if channel.has_sinks():
            channel.log(convert(msg))
            self.counts[topic] += 1

    def destroy_node(self) -> None:
        """Stop sending, stop the server, log what was sent."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=2.0)
        self.server.stop()
        self.inputs.destroy_node()
        log_final(self, f"viewer sent: {self.counts}, problems: {self.problems.counts}")
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run biomech_pipeline viewer [--ros-args -p port:=8765]`."""
    return run_node(
        ViewerNode, __doc__.splitlines()[0], argv, dataclass_parameters(ViewerSettings())
    )


if __name__ == "__main__":
    raise SystemExit(main())
