"""`biomech_pipeline biomech`: joint angles, torques and muscle forces from the live markers.

Subscribes to `markers` (rgbd_msgs/MarkerArray, camera frame),
`pedal/wrench` (geometry_msgs/WrenchStamped in the sensor frame, resampled
to each marker frame's stamp) and `emg/activation`
(rgbd_msgs/MuscleActivation, named by model muscle; the latest is used); the force
and the activations through a second node of the process, `biomech_inputs`, that no
executor spins: the worker reads them at each marker frame (`_take_inputs`).
Per marker frame it runs `biomech_pipeline.pipeline.BiomechPipeline` and
publishes, stamped with the camera frame's stamp: `biomech/joint_states`
(sensor_msgs/JointState: q, qdot, tau), `biomech/kinematics`,
`biomech/joint_torques`, `biomech/muscle_forces`, `biomech/timing`,
and for robots the lab-frame pose of each segment in `pose_segments` on
`biomech/pose/<segment>` (geometry_msgs/PoseStamped) and on `tf` where
tf2_msgs is installed (a full Jazzy install; not on PyPI), each computed and published
only while someone subscribes to it. The model as a
robot (`biomech_pipeline.urdf`, joints named as the joint states) is on
`robot_description` (std_msgs/String, transient local): robot_state_publisher
and RViz show the arm with no other set-up. At `scene_rate_hz` (15 Hz), after a
frame's results are out, and only while someone subscribes, the 3D scene on `biomech/scene`
(visualization_msgs/MarkerArray, lab frame; `biomech_pipeline.scene`): the
tracked markers coloured by status, the model's markers, the skeleton and every
muscle's path coloured and widened by its force. All names are relative
(`rgbd_camera.topics`): in the root namespace /markers, /biomech/joint_states, /tf, ...

The model, marker/EMG names, force sensor and camera-to-lab transform come
from `mapping_file` (biomech_pipeline.mapping); `camera_to_lab` (16 values,
row-major 4x4, points camera -> lab) overrides the mapping's transform.
Marker frames are worked in order on a worker thread that takes them from DDS
itself (`rgbd_camera.ros_node.InputLoop`, the markers subscription on
`biomech_inputs` too; the executor serves the parameters and the IK log timer
only): when the pipeline falls more than `max_backlog_frames` behind, the
oldest frames are dropped and counted (`dropped_behind`; the IK predicts over
the gap), so the delay stays bounded; the subscription holds MARKER_QUEUE
frames, so nothing is lost uncounted short of a stall that long. Frames before the IK starts are
counted; unusable frames are logged (throttled), counted and skipped, and so
are frames not newer than the last one taken (an older or a duplicate frame
number and stamp: `out_of_order`; a lower number with a newer stamp is a
restarted source and goes on). Every
`ik_log_period_s` the IK's state is logged: its marker residual (median /
p95 mm over the period's frames) and the restarts, refits, outliers left
out and held DoF-frames of the period;
the final log has the same over the whole run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from rclpy.node import Node

from biomech_pipeline.dynamics import WrenchResampler
from biomech_pipeline.kinematics import ResidualHistogram, ik_summary, ik_summary_text
from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.model import ModelError
from biomech_pipeline.pipeline import (
    BiomechPipeline,
    PipelineInputError,
    PipelineSettings,
    result_cdr,
)
from biomech_pipeline.scene import SceneBuilder, scene_to_cdr
from biomech_pipeline.static_optimization import OptimizationError, SoSettings
from biomech_pipeline.urdf import urdf_text
from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.frames import (
    MEASURED_MARKER_STATUS,
    StageTiming,
)
from rgbd_camera.qos import QosSpec
from rgbd_camera.ros_node import (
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
    take_waiting,
    unused_callback,
)
from rgbd_camera.settings import setting

LAB_FRAME = "lab"


@dataclass(frozen=True)
class BiomechNodeSettings:
    """Parameters of the biomech node."""

    mapping_file: str = setting("", "session mapping YAML (empty: default model and names)")
    camera_to_lab: tuple[float, ...] = setting(
        (), "camera-to-lab 4x4 transform, 16 values row-major (empty: the mapping's)"
    )
    smoothing: str = setting("kalman", "marker smoothing: kalman, moving_average or none")
    solver: str = setting("daqp", "static-optimization solver: daqp or osqp")
    rate_hz: float = setting(60.0, "camera frame rate (Hz) for smoothing and IK")
    markers_topic: str = setting(topics.MARKERS, "input rgbd_msgs/MarkerArray topic")
    wrench_topic: str = setting(topics.WRENCH, "input geometry_msgs/WrenchStamped topic")
    activation_topic: str = setting(topics.EMG_ACTIVATION, "input rgbd_msgs/MuscleActivation topic")
    pose_segments: tuple[str, ...] = setting(
        ("thorax", "humerus", "radius"), "segments whose lab-frame pose is published"
    )
    lab_frame: str = setting(LAB_FRAME, "frame id of the lab frame")
    ik_log_period_s: float = setting(10.0, "period of the IK summary log (s); 0: at shutdown only")
    max_backlog_frames: int = setting(
        30, "marker frames waiting for the pipeline at most; beyond, the oldest is dropped"
    )
    scene_rate_hz: float = setting(
        15.0, "rate of the 3D scene on biomech/scene (visualization_msgs/MarkerArray); 0: none"
    )
    max_activation_age_ms: float = setting(
        100.0, "oldest EMG activation (ms before a marker frame) not counted as stale_emg"
    )


WRENCH_QUEUE = 200  # force samples held for the worker: 2 s at 100 Hz
MARKER_QUEUE = 300  # marker frames held for the worker: 5 s at 60 Hz


class BiomechNode(Node):
    """Markers, force and EMG in; kinematics, torques and muscle forces out."""

    def __init__(self) -> None:
        super().__init__("biomech")
        s: BiomechNodeSettings = declare_parameters(self, BiomechNodeSettings())
        self.settings = s
        try:
            mapping = SessionMapping.load(s.mapping_file) if s.mapping_file else None
            mapping = mapping or SessionMapping.default()
            camera_to_lab = mapping.camera_to_lab
            if s.camera_to_lab:
                if len(s.camera_to_lab) != 16:
                    raise MappingError(f"camera_to_lab has {len(s.camera_to_lab)} values; need 16")
                camera_to_lab = np.array(s.camera_to_lab, dtype=np.float64).reshape(4, 4)
            base = PipelineSettings()
            settings = PipelineSettings(
                smoothing=s.smoothing,
                kalman=type(base.kalman)(**{**base.kalman.__dict__, "rate_hz": s.rate_hz}),
                ik=type(base.ik)(**{**base.ik.__dict__, "rate_hz": s.rate_hz}),
                so=mapping.so_settings(SoSettings(solver=s.solver)),
            )
            self.informed = mapping.informed_muscles
            self.pipeline = BiomechPipeline(mapping.model, mapping.hand, self.informed, settings)
            self.pose_segments = [(n, mapping.model.segment_index(n)) for n in s.pose_segments]
        except (MappingError, ModelError, OptimizationError, OSError) as err:
            raise NodeConfigError(str(err)) from err
        self.mapping = mapping
        self.camera_to_lab = camera_to_lab
        self.names = mapping.model.names
        self.backend = conv.RclpyBackend()
        self.problems = ProblemLog(self)
        self.resampler = WrenchResampler()
        self.activation: np.ndarray | None = None
        self.counts = {
            "frames_in": 0,
            "processed": 0,
            "waiting_ik": 0,
            "skipped": 0,
            "dropped_behind": 0,
            "left_at_stop": 0,
        }
        self.activation_stamp_ns: int | None = None
        self.order = InputOrder(self.problems, "marker frame")
        # residuals (m) per processed frame: of the period (the periodic IK log empties
        # it) and of the whole run in bounded memory (a node may run for days)
        self.residuals_m: list[float] = []
        self.run_residuals = ResidualHistogram()
        self._logged = self.pipeline.ik.counters()  # the counters at the last log
        if s.ik_log_period_s > 0:
            self.create_timer(s.ik_log_period_s, self._log_ik)
        reliable = qos_profile(QosSpec.named("DEFAULT"))
        self.pubs = {
            name: output_publisher(self, message_class(topics.TYPES[name]), name, reliable)
            for name in (*topics.BIOMECH_OUTPUTS, topics.BIOMECH_TIMING)
        }
        pose_class = message_class("geometry_msgs/msg/PoseStamped")
        self.pose_pubs = {
            n: output_publisher(self, pose_class, f"{topics.POSE_PREFIX}/{n}", reliable)
            for n, _ in self.pose_segments
        }
        # the model as a robot (biomech_pipeline.urdf): robot_state_publisher and RViz show
        # the arm from /biomech/joint_states; latched, so a late subscriber gets it
        description = message_class("std_msgs/msg/String")
        latched = qos_profile(QosSpec.named("LATCHED"))
        self.description_pub = output_publisher(
            self, description, topics.ROBOT_DESCRIPTION, latched
        )
        robot = urdf_text(mapping.model, lab_frame=s.lab_frame)
        self.description_pub.publish(description(data=robot))
        self.tf_pub = None
        try:
            from tf2_msgs.msg import TFMessage

            self.tf_pub = output_publisher(self, TFMessage, topics.TF, 100)
            self._tf_class = TFMessage
        except ImportError:
            self.get_logger().info("tf2_msgs is not installed: segment poses on biomech/pose only")
        self.scene = SceneBuilder(mapping.model, camera_to_lab) if s.scene_rate_hz > 0 else None
        self.scene_pub = output_publisher(
            self, message_class("visualization_msgs/msg/MarkerArray"), topics.SCENE, reliable
        )
        self._scene_due = 0.0  # perf_counter time of the next scene
        if s.max_backlog_frames < 1:
            raise NodeConfigError(f"max_backlog_frames is {s.max_backlog_frames}; at least 1")
        # every input on a node no executor spins: the markers taken by the worker itself
        # (`InputLoop`), the force (100 Hz) and the activations at each marker frame
        # (`_take_inputs`); an executor would wake ~220 times a second, each wake
        # rebuilding its wait set (~0.15 ms) and running a task per message
        self.inputs = inputs_node(self)
        deep = qos_profile(QosSpec.named("DEFAULT", depth=max(MARKER_QUEUE, s.max_backlog_frames)))
        self.markers_sub = self.inputs.create_subscription(
            message_class("rgbd_msgs/msg/MarkerArray"),
            s.markers_topic,
            unused_callback,
            deep,
            raw=True,  # read by `markers_from_cdr`
        )
        self.inbox = InputLoop(self, self.markers_sub, self._on_markers, "pipeline")
        self.workers, self.inboxes = [self.inbox.thread], [self.inbox]
        forces = qos_profile(QosSpec.named("SENSOR_DATA", depth=WRENCH_QUEUE))
        newest = qos_profile(QosSpec.named("DEFAULT", depth=1))
        self.wrench_sub = self.inputs.create_subscription(
            message_class("geometry_msgs/msg/WrenchStamped"),
            s.wrench_topic,
            unused_callback,
            forces,
        )
        self.activation_sub = self.inputs.create_subscription(
            message_class("rgbd_msgs/msg/MuscleActivation"),
            s.activation_topic,
            unused_callback,
            newest,
        )
        self.get_logger().info(
            f"model {mapping.model.path.name}: {mapping.model.nq} DoF, "
            f"{mapping.model.n_muscles} muscles, EMG-informed {list(self.informed)}"
        )

    # ------------------------------------------------------------ inputs

    def _take_inputs(self) -> None:
        """The force samples and the newest activations that came since the last frame."""
        for msg in take_waiting(self.wrench_sub):
            self._on_wrench(msg)
        for msg in take_waiting(self.activation_sub):
            self._on_activation(msg)

    def _on_wrench(self, msg: object) -> None:
        try:
            wrench = conv.wrench_from_msg(msg)
        except conv.ConversionError as err:
            self.problems.report("bad_wrench", f"wrench skipped: {err}")
            return
        if not np.isfinite(wrench.force_n).all():
            self.problems.report("bad_wrench", "wrench with NaN/inf skipped")
            return
        self.resampler.add(wrench.stamp_ns, self.mapping.hand.force_in_lab(wrench.force_n))

    def _on_activation(self, msg: object) -> None:
        try:
            sample = conv.activation_from_msg(msg)
            index = [sample.names.index(m) for m in self.informed]
        except (conv.ConversionError, ValueError) as err:
            self.problems.report("bad_activation", f"activation skipped: {err}")
            return
        self.activation = sample.activation[index]
        self.activation_stamp_ns = sample.stamp_ns

    def _on_markers(self, batch: list[tuple[object, int]]) -> None:
        """The marker frames that waited (the worker thread), worked in order; beyond
        `max_backlog_frames`, the oldest are dropped."""
        self.counts["frames_in"] += len(batch)
        excess = len(batch) - self.settings.max_backlog_frames
        if excess > 0:
            self.counts["dropped_behind"] += excess
            self.problems.report(
                "dropped_behind",
                f"the pipeline fell {len(batch)} frames behind: the {excess} oldest dropped",
            )
            batch = batch[excess:]
        for item in batch:
            self._work(item)

    def _work(self, item: tuple[object, int]) -> None:
        """One marker frame through the pipeline (the worker thread); its timing message
        says how long it waited since DDS received it (`queued`) and how long it took
        (`total`)."""
        msg, received_ns = item
        start = time.perf_counter()
        queued_ms = max(time.time_ns() - received_ns, 0) / 1e6
        try:
            markers = conv.markers_from_cdr(msg)
            if self.order.check(markers.frame_number, markers.stamp_ns) == "stale":
                self.counts["skipped"] += 1
                return
            measured = np.isin(markers.status, MEASURED_MARKER_STATUS)
            lab = self.mapping.lab_markers(
                markers.names, markers.positions_m, measured, self.camera_to_lab
            )
            self._take_inputs()
            force = self.resampler.at(markers.stamp_ns)
            result = self.pipeline.step(
                markers.frame_number, markers.stamp_ns, lab, force, self.activation
            )
        except (conv.ConversionError, PipelineInputError) as err:
            self.counts["skipped"] += 1
            self.problems.report("bad_markers", f"marker frame skipped: {err}")
            return
        self.order.take(markers.frame_number, markers.stamp_ns)
        if result is None:
            self.counts["waiting_ik"] += 1
            return
        self._publish(result, markers.frame_id, queued_ms, (time.perf_counter() - start) * 1e3)
        self.counts["processed"] += 1
        if self.informed:
            self._check_activation_age(markers.stamp_ns)
        if self.scene is not None and time.perf_counter() >= self._scene_due:
            self._scene_due = time.perf_counter() + 1.0 / self.settings.scene_rate_hz
            if self.scene_pub.get_subscription_count() > 0:  # asked at the scene rate only
                self._publish_scene(result, markers)
        self.residuals_m.append(result.kinematics.diagnostics.residual_m)
        self.run_residuals.add(result.kinematics.diagnostics.residual_m)

    def _log_ik(self) -> None:
        """The IK's residual and counters since the previous log."""
        before, counters = self._logged, self.pipeline.ik.counters()
        if not self.residuals_m:
            return
        residuals, self.residuals_m = self.residuals_m, []  # the worker appends to the new one
        period = ik_summary({k: v - before[k] for k, v in counters.items()}, residuals)
        self.get_logger().info(f"IK over {len(residuals)} frames: {ik_summary_text(period)}")
        self._logged = counters

    # ----------------------------------------------------------- outputs

    def _check_activation_age(self, stamp_ns: int) -> None:
        """Count (problem `stale_emg`) and log a frame whose EMG-informed optimization had
        no activation, or one older than `max_activation_age_ms`: its forces are not the
        EMG-informed ones of that moment (an EMG stream late, stopped or never started)."""
        limit_ns = self.settings.max_activation_age_ms * 1e6
        if self.activation_stamp_ns is None:
            reason = "no EMG activation yet"
        elif stamp_ns - self.activation_stamp_ns > limit_ns:
            age_ms = (stamp_ns - self.activation_stamp_ns) / 1e6
            reason = f"the newest EMG activation is {age_ms:.0f} ms older than the frame"
        else:
            return
        self.problems.report("stale_emg", f"muscle forces of a frame with {reason}")

    def _publish(
        self, result: object, camera_frame: str, queued_ms: float, total_ms: float
    ) -> None:
        names, k = self.names, result.kinematics
        stamp, frame, lab = result.stamp_ns, result.frame_number, self.settings.lab_frame
        for topic, raw in result_cdr(result, names.dofs, names.muscles, lab).items():
            self.pubs[topic].publish(raw)
        self._publish_poses(k.q, stamp)
        stages = (*result.timings_ms, "queued", "total")
        durations = np.array([*result.timings_ms.values(), queued_ms, total_ms])
        self.pubs[topics.BIOMECH_TIMING].publish(
            conv.timing_to_cdr(StageTiming(stamp, frame, stages, durations, camera_frame))
        )

    def _publish_scene(self, result: object, markers: object) -> None:
        """The scene at this frame, after its results are out (it never delays them): the
        tracked markers in the lab frame, the model, its muscles."""
        scene = self.scene.build(
            result.kinematics.q,
            result.stamp_ns,
            markers.positions_m,
            markers.names,
            markers.status,
            result.muscles.force_n,
        )
        self.scene_pub.publish(scene_to_cdr(scene, self.settings.lab_frame))

    def _publish_poses(self, q: np.ndarray, stamp_ns: int) -> None:
        """The segments' lab-frame poses to those who subscribe (PoseStamped, tf)."""
        model = self.mapping.model
        to_tf = self.tf_pub is not None and self.tf_pub.get_subscription_count() > 0
        transforms = []
        for name, index in self.pose_segments:
            publisher = self.pose_pubs[name]
            to_pose = publisher.get_subscription_count() > 0
            if not (to_pose or to_tf):
                continue
            matrix = model.segment_frame(q, index)
            if to_pose:
                publisher.publish(conv.pose_to_cdr(matrix, stamp_ns, self.settings.lab_frame))
            if to_tf:
                transforms.append(
                    conv.transform_stamped_to_msg(
                        matrix, stamp_ns, self.settings.lab_frame, name, self.backend
                    )
                )
        if transforms:
            self.tf_pub.publish(self._tf_class(transforms=transforms))

    def destroy_node(self) -> None:
        """Stop the worker, log the counts, then stop."""
        self.inbox.close()
        if not self.inbox.thread.is_alive():  # the worker's subscriptions are free now
            left = self.inbox.discard_waiting()
            self.counts["frames_in"] += left
            self.counts["left_at_stop"] = left
            self._take_inputs()  # what came after the last frame is counted too
        self.inputs.destroy_node()
        ik = self.pipeline.ik
        run = ik_summary(ik.counters(), self.run_residuals, ik.marker_misfit_m())
        log_final(
            self,
            f"biomech counts: {self.counts}, problems: {self.problems.counts};"
            f" IK over the run: {ik_summary_text(run)}",
        )
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run biomech_pipeline biomech [--ros-args -p mapping_file:=mapping.yaml]`."""
    return run_node(
        BiomechNode, __doc__.splitlines()[0], argv, dataclass_parameters(BiomechNodeSettings())
    )


if __name__ == "__main__":
    raise SystemExit(main())
