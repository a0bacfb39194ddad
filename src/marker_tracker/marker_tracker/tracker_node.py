"""`marker_tracker tracker`: labelled 2D/3D markers from the RGBD stream.

Subscribes to `camera/rgbd` (rgbd_msgs/RGBD) — or, with `input_mode:
separate`, to realsense2_camera's color, aligned-depth and camera-info
topics, paired by stamp — tracks with
`marker_tracker.tracker.MarkerTracker` configured by `config_file`, and
publishes `markers` (rgbd_msgs/MarkerArray, the camera frame's stamp and
frame number), `tracker/annotated_image` (sensor_msgs/Image, every
`annotated_every`-th frame) and `tracker/timing` (rgbd_msgs/StageTimings); the names
are relative (`rgbd_camera.topics`), so they follow the node's namespace.

Labelling: from `labels_file` on the first frame at or after its
`frame_number`; with `auto_label`, by `marker_tracker.autolabel` on the
first frame it labels unambiguously (tried every `auto_label_every`-th
frame until then); or through the service `~/label_markers`
(rgbd_msgs/LabelMarkers on the latest frame: pixel positions, or
`automatic`, which answers with the labels and their confidence or the
reason of the refusal). `~/reset`
(rgbd_msgs/ResetTracker) restarts tracking, keeping the labels (from the
last positions) or not, on the next frame (labels and resets are applied by
the tracking thread, between two frames). Frames are tracked on a worker
thread that takes them from DDS itself (`rgbd_camera.ros_node.InputLoop`; with
`input_mode: separate`, from the pairer through a one-frame `Inbox`): when
tracking falls behind, the older frames are dropped and counted
(`dropped_behind`), so the node always works on the newest frame and never
blocks the executor (which serves the services and parameters). Bad frames
are logged (throttled), counted and skipped.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from rclpy.node import Node

from marker_tracker.annotate import annotate_frame
from marker_tracker.autolabel import AutoLabelError, auto_label
from marker_tracker.config import ConfigError, TrackerConfig
from marker_tracker.labels import Labels, labels_for, read_labels
from marker_tracker.tracker import MarkerTracker, TrackingError
from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.frames import FrameError, RgbdFrame, StageTiming
from rgbd_camera.pairing import StampPairer
from rgbd_camera.qos import QosError, QosSpec
from rgbd_camera.ros_node import (
    OPENCV_THREADS_HELP,
    Inbox,
    InputLoop,
    InputOrder,
    NodeConfigError,
    ProblemLog,
    dataclass_parameters,
    declare_parameters,
    inputs_node,
    log_final,
    message_class,
    output_publisher,
    qos_profile,
    run_node,
    set_opencv_threads,
    unused_callback,
)
from rgbd_camera.settings import setting


@dataclass(frozen=True)
class TrackerNodeSettings:
    """Parameters of the tracker node."""

    config_file: str = setting("", "tracker YAML (or the original tool's project JSON)")
    labels_file: str = setting("", "labels YAML applied automatically (empty: use the service)")
    auto_label: bool = setting(False, "without labels_file: label automatically when possible")
    auto_label_every: int = setting(10, "auto_label: try every n-th frame until labelled")
    input_mode: str = setting("rgbd", "rgbd (one RGBD topic) or separate (color/depth/info)")
    rgbd_topic: str = setting(topics.RGBD, "input rgbd_msgs/RGBD topic")
    color_topic: str = setting(topics.COLOR_IMAGE, "separate: color image")
    depth_topic: str = setting(topics.DEPTH_IMAGE, "separate: depth aligned to color")
    camera_info_topic: str = setting(topics.COLOR_INFO, "separate: color info")
    depth_scale_m: float = setting(0.001, "separate: metres per depth unit (16UC1 in mm)")
    input_qos: str = setting("SENSOR_DATA", "QoS profile of the input: SENSOR_DATA or DEFAULT")
    publish_annotated: bool = setting(True, "publish tracker/annotated_image")
    annotated_every: int = setting(6, "publish the annotated image every n-th frame")
    opencv_threads: int = setting(1, OPENCV_THREADS_HELP)


class TrackerNode(Node):
    """RGBD frames in, labelled markers out."""

    def __init__(self) -> None:
        super().__init__("tracker")
        self.settings: TrackerNodeSettings = declare_parameters(self, TrackerNodeSettings())
        s = self.settings
        try:
            self.config = TrackerConfig.load(s.config_file) if s.config_file else None
            if self.config is None:
                raise ConfigError("parameter 'config_file' is empty; give a tracker YAML")
            self.labels: Labels | None = (
                read_labels(s.labels_file, s.config_file) if s.labels_file else None
            )
            input_qos = QosSpec.named(s.input_qos)
        except (ConfigError, TrackingError, QosError) as err:
            raise NodeConfigError(str(err)) from err
        set_opencv_threads(s.opencv_threads)
        self.backend = conv.RclpyBackend()
        self.problems = ProblemLog(self)
        self.tracker: MarkerTracker | None = None
        # every received frame ends in one of: tracked, labelled (the frame labels were
        # set on), before_labels, skipped, dropped_behind, left_at_stop
        self.counts = {
            "received": 0,
            "tracked": 0,
            "labelled": 0,
            "before_labels": 0,
            "skipped": 0,
            "dropped_behind": 0,
            "left_at_stop": 0,
            "camera_gaps": 0,
        }
        self.order = InputOrder(self.problems, "frame")
        self._dropped_at_last = 0
        self._latest: RgbdFrame | None = None
        self._pending_labels: dict[str, tuple[float, float]] | None = None
        self._pending_reset: bool | None = None  # a reset asked for: keep the labels?
        self._lock = threading.Lock()
        reliable = QosSpec.named("DEFAULT")
        sensor = QosSpec.named("SENSOR_DATA")
        self.markers_pub = output_publisher(
            self, message_class("rgbd_msgs/msg/MarkerArray"), topics.MARKERS, qos_profile(reliable)
        )
        self.timing_pub = output_publisher(
            self,
            message_class("rgbd_msgs/msg/StageTimings"),
            topics.TRACKER_TIMING,
            qos_profile(reliable),
        )
        self.image_pub = output_publisher(
            self,
            message_class("sensor_msgs/msg/Image"),
            topics.ANNOTATED_IMAGE,
            qos_profile(sensor),
        )
        self.inputs: Node | None = None
        if s.input_mode == "rgbd":  # serialized: only the frame that is tracked is read
            # taken by the tracking thread itself (`InputLoop`), not through the executor
            self.inputs = inputs_node(self)
            self.frame_sub = self.inputs.create_subscription(
                message_class("rgbd_msgs/msg/RGBD"),
                s.rgbd_topic,
                unused_callback,
                qos_profile(input_qos),
                raw=True,
            )
        elif s.input_mode == "separate":
            self.pairer = StampPairer()
            self._separate_count = 0
            image = message_class("sensor_msgs/msg/Image")
            info = message_class("sensor_msgs/msg/CameraInfo")
            parts = (
                ("color", s.color_topic, image),
                ("depth", s.depth_topic, image),
                ("info", s.camera_info_topic, info),
            )
            for kind, topic, cls in parts:
                self.create_subscription(
                    cls, topic, self._part_callback(kind), qos_profile(input_qos)
                )
        else:
            raise NodeConfigError(f"input_mode {s.input_mode!r}; expected rgbd or separate")
        self.create_service(
            message_class("rgbd_msgs/srv/LabelMarkers"), topics.LABEL_MARKERS, self._on_label
        )
        self.create_service(
            message_class("rgbd_msgs/srv/ResetTracker"), topics.RESET_TRACKER, self._on_reset
        )
        if self.inputs is not None:
            self.inbox = InputLoop(self, self.frame_sub, self._on_frames, "tracking")
        else:
            self.inbox = Inbox(self, self._work, 1, "tracking")
        self.workers, self.inboxes = [self.inbox.thread], [self.inbox]
        self.get_logger().info(
            f"tracking {len(self.config.marker_names)} markers from"
            f" {self.resolve_topic_name(s.rgbd_topic)}"
            + (f", labels from {s.labels_file}" if self.labels else ", waiting for labels")
        )

    # ------------------------------------------------------------- input

    def _part_callback(self, kind: str) -> Callable[[object], None]:
        def on_part(msg: object) -> None:
            parts = self.pairer.add(kind, conv.stamp_from_msg(msg), msg)
            if parts is None:
                return
            try:
                frame = RgbdFrame(
                    stamp_ns=conv.stamp_from_msg(parts["color"]),
                    frame_number=self._separate_count,
                    color=conv.image_from_msg(parts["color"], encodings=("bgr8", "rgb8")),
                    depth=conv.image_from_msg(parts["depth"], encodings=("16UC1",)),
                    depth_scale_m=self.settings.depth_scale_m,
                    intrinsics=conv.intrinsics_from_camera_info(parts["info"]),
                    frame_id=str(parts["color"].header.frame_id),
                    color_encoding=str(parts["color"].encoding),
                )
            except (conv.ConversionError, FrameError) as err:
                self.counts["skipped"] += 1
                self.problems.report("bad_frame", f"frame skipped: {err}")
                return
            self._separate_count += 1
            self._on_frame(frame)

        return on_part

    def _on_frame(self, frame: RgbdFrame) -> None:
        """A frame from the pairer into the mailbox."""
        self.counts["received"] += 1
        if not self.inbox.put(frame):
            self.counts["dropped_behind"] += 1

    def _on_frames(self, batch: list[tuple[bytes, int]]) -> None:
        """The serialized frames that waited (the tracking thread): the newest is tracked."""
        self.counts["received"] += len(batch)
        self.counts["dropped_behind"] += len(batch) - 1
        self._work(batch[-1][0])

    def _work(self, msg: object) -> None:
        try:
            self._track(msg)
        except (conv.ConversionError, TrackingError) as err:
            self.counts["skipped"] += 1
            self.problems.report("bad_frame", f"frame skipped: {err}")
        except Exception as err:  # a bad frame must not stop the node
            self.counts["skipped"] += 1
            self.problems.report("tracking_error", f"tracking failed on a frame: {err!r}")

    def _track(self, msg: object) -> None:
        frame = msg if isinstance(msg, RgbdFrame) else conv.rgbd_from_cdr(msg)
        order = self.order.check(frame.frame_number, frame.stamp_ns)
        if order == "stale":
            self.counts["skipped"] += 1
            return
        last = self.order.number if order == "new" else None
        if last is not None:  # jumps not explained by our own drops
            dropped = self.counts["dropped_behind"] - self._dropped_at_last
            jump = frame.frame_number - last - 1
            self.counts["camera_gaps"] += max(jump - dropped, 0)
        self._dropped_at_last = self.counts["dropped_behind"]
        self.order.take(frame.frame_number, frame.stamp_ns)
        self._latest = frame
        if self.tracker is None:
            self.tracker = MarkerTracker(self.config, frame.intrinsics)
        with self._lock:
            pending, self._pending_labels = self._pending_labels, None
            keep_labels, self._pending_reset = self._pending_reset, None
        if keep_labels is not None:
            restart = None
            if keep_labels and self.labels is not None:
                restart = {**self.labels.positions, **self.tracker.last_pixels()}
            self.tracker.reset()
            pending = restart if pending is None else pending
        if pending is not None:
            self.tracker.label(frame, pending)
            self.counts["labelled"] += 1
            return
        if not self.tracker.labelled:
            self.counts["before_labels"] += 1
            if self.labels is not None or self._auto_label_due():
                positions, confidence, refusal = labels_for(frame, self.config, self.labels)
                if positions is None:
                    if self.labels is None:  # given labels for a later frame: no problem
                        self.problems.report("not_labelled", refusal)
                    return
                self.tracker.label(frame, positions)
                if self.labels is None:
                    self.labels = Labels(positions, frame.frame_number)
                    self.get_logger().info(
                        f"labelled automatically on frame"
                        f" {frame.frame_number} (confidence"
                        f" {confidence:.2f})"
                    )
            if self.tracker.labelled:
                self.counts["before_labels"] -= 1
                self.counts["labelled"] += 1
            return
        start = time.perf_counter()
        markers, timings = self.tracker.step(frame)
        total_ms = (time.perf_counter() - start) * 1e3
        self.markers_pub.publish(conv.markers_to_cdr(markers))
        stages = (*timings, "total")
        durations = np.array([*timings.values(), total_ms])
        timing = StageTiming(frame.stamp_ns, frame.frame_number, stages, durations, frame.frame_id)
        self.timing_pub.publish(conv.timing_to_cdr(timing))
        self.counts["tracked"] += 1
        s = self.settings
        if s.publish_annotated and self.counts["tracked"] % max(s.annotated_every, 1) == 0:
            image = annotate_frame(frame, markers, self.config.areas)
            self.image_pub.publish(
                conv.image_to_msg(
                    image, "bgr8", self.backend, stamp_ns=frame.stamp_ns, frame_id=frame.frame_id
                )
            )

    # ---------------------------------------------------------- services

    def _on_label(self, request: object, response: object) -> object:
        if request.automatic:
            return self._label_automatically(response)
        names, u, v = list(request.names), list(request.u), list(request.v)
        if not (len(names) == len(u) == len(v)) or not names:
            response.success = False
            response.message = f"names/u/v have lengths {len(names)}/{len(u)}/{len(v)}"
            return response
        missing = [n for n in self.config.marker_names if n not in names]
        if missing:
            response.success = False
            response.message = f"labels miss markers {missing}"
            return response
        positions = {n: (float(a), float(b)) for n, a, b in zip(names, u, v, strict=True)}
        with self._lock:
            self._pending_labels = positions
        self.labels = Labels(positions)
        response.success = True
        response.message = "labels applied on the next frame"
        response.confidence = 1.0
        response.names, response.u, response.v = (
            names,
            [p[0] for p in positions.values()],
            [p[1] for p in positions.values()],
        )
        return response

    def _auto_label_due(self) -> bool:
        s = self.settings
        return s.auto_label and self.counts["received"] % max(s.auto_label_every, 1) == 0

    def _label_automatically(self, response: object) -> object:
        """Automatic labels of the latest frame, applied on the next one."""
        frame = self._latest
        if frame is None:
            response.success = False
            response.message = "no frame received yet"
            return response
        try:
            result = auto_label(frame, self.config)
        except AutoLabelError as err:
            response.success = False
            response.message = f"automatic labelling refused frame {frame.frame_number}: {err}"
            return response
        with self._lock:
            self._pending_labels = result.positions
        self.labels = Labels(result.positions, frame.frame_number)
        response.success = True
        response.confidence = result.confidence
        response.message = (
            f"labelled frame {frame.frame_number} automatically (confidence"
            f" {result.confidence:.2f}); applied on the next frame"
        )
        response.names = list(result.positions)
        response.u = [p[0] for p in result.positions.values()]
        response.v = [p[1] for p in result.positions.values()]
        return response

    def _on_reset(self, request: object, response: object) -> object:
        """Ask the tracking thread for a reset before its next frame (no race with a step)."""
        if self.tracker is None:
            response.success = True
            response.message = "nothing to reset: no frame yet"
            return response
        keep = bool(request.keep_labels) and self.labels is not None
        with self._lock:
            self._pending_reset = keep
            self._pending_labels = None
        if not keep:
            self.labels = None
        response.success = True
        response.message = "reset on the next frame; " + (
            "labels kept" if keep else "waiting for new labels"
        )
        return response

    def destroy_node(self) -> None:
        """Stop the worker, log the counts."""
        self.inbox.close()
        if isinstance(self.inbox, InputLoop):
            self.counts["left_at_stop"] = self.inbox.discard_waiting()
            self.counts["received"] += self.counts["left_at_stop"]  # taken only now
            self.inputs.destroy_node()
        else:
            self.counts["left_at_stop"] = self.inbox.pending
        checks = self.tracker.counters() if self.tracker is not None else {}
        log_final(
            self,
            f"tracker counts: {self.counts}, checks: {checks}, problems: {self.problems.counts}",
        )
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run marker_tracker tracker --ros-args -p config_file:=tracker.yaml`."""
    return run_node(
        TrackerNode, __doc__.splitlines()[0], argv, dataclass_parameters(TrackerNodeSettings())
    )


if __name__ == "__main__":
    raise SystemExit(main())
