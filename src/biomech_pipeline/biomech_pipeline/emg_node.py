"""`biomech_pipeline emg`: raw EMG blocks to normalized muscle activations.

Subscribes to `emg/raw` (rgbd_msgs/EmgSamples blocks at the device rate),
keeps the mapped channels (`mapping_file`: channel -> model muscle),
filters causally with state across blocks (band-pass 10-425 Hz, rectify,
low-pass 5 Hz; `biomech_pipeline.emg.EmgProcessor`), divides by the MVC and
publishes the last sample of each block on `emg/activation`
(rgbd_msgs/MuscleActivation, named by model muscle, stamp of the block's
last sample). MVC values come from the mapping's `mvc_v` or from the
service `~/mvc_calibration` (rgbd_msgs/MvcCalibration: START collects
raw EMG, STOP computes the MVC per channel as the mean of the highest
envelope values over `mvc_window_s`, CANCEL discards). Without MVC values
nothing is published (logged once). Names are relative (`rgbd_camera.topics`).
The blocks are taken from DDS and worked in order by a worker thread
(`rgbd_camera.ros_node.InputLoop`; EMG_QUEUE blocks may wait), the executor
serving the MVC service and the parameters.

Channels are taken by name in every block: a block whose channels come in
another order, or with channels more, is mapped by its own names (a changed
channel list is logged); a block lacking a mapped channel, with NaN/inf
samples, or not newer than the previous block (an older or a duplicate
stamp) is skipped and counted (`bad_emg`, `out_of_order`), the filters'
state untouched. A change of sample rate restarts the filters.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from rclpy.node import Node

from biomech_pipeline.emg import EmgError, EmgProcessor, EnvelopeSettings, mvc_from_trials
from biomech_pipeline.mapping import MappingError, SessionMapping
from biomech_pipeline.model import ModelError
from rgbd_camera import conversions as conv
from rgbd_camera import topics
from rgbd_camera.frames import ActivationSample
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
    unused_callback,
)
from rgbd_camera.settings import setting

EMG_QUEUE = 120  # blocks held for the worker: 2 s at 60 blocks a second


@dataclass(frozen=True)
class EmgNodeSettings:
    """Parameters of the EMG node."""

    mapping_file: str = setting("", "session mapping YAML (EMG channels, MVC); empty: default")
    raw_topic: str = setting(topics.EMG_RAW, "input rgbd_msgs/EmgSamples topic")
    mvc_window_s: float = setting(1.0, "MVC: length of the highest-envelope window (s)")


class EmgNode(Node):
    """EMG blocks in, activations out."""

    def __init__(self) -> None:
        super().__init__("emg")
        s: EmgNodeSettings = declare_parameters(self, EmgNodeSettings())
        self.settings = s
        try:
            self.mapping = SessionMapping.load(s.mapping_file) if s.mapping_file else None
            self.mapping = self.mapping or SessionMapping.default()
        except (MappingError, ModelError, OSError) as err:
            raise NodeConfigError(str(err)) from err
        if not self.mapping.emg:
            raise NodeConfigError("the mapping has no EMG channels ('emg:' section)")
        self.channels = tuple(self.mapping.emg)
        self.muscles = self.mapping.informed_muscles
        mvc = self.mapping.mvc_v
        complete = set(mvc) >= set(self.channels)
        self.mvc_v = np.array([mvc[c] for c in self.channels]) if complete else None
        self.processor: EmgProcessor | None = None
        self._rows: np.ndarray | None = None
        self._names: tuple[str, ...] | None = None  # channel names the rows were made for
        self._rate_hz: float | None = None
        self._collecting: list[np.ndarray] | None = None
        self.problems = ProblemLog(self)
        self.order = InputOrder(self.problems, "EMG block stamp (ns)")
        self.counts = {"blocks": 0, "published": 0, "skipped": 0, "left_at_stop": 0}
        self._lock = threading.Lock()
        reliable = qos_profile(QosSpec.named("DEFAULT"))
        self.pub = output_publisher(
            self, message_class("rgbd_msgs/msg/MuscleActivation"), topics.EMG_ACTIVATION, reliable
        )
        # the blocks are taken by a worker thread itself (`InputLoop`), not through the
        # executor (which serves the MVC service and the parameters); serialized, read by
        # `emg_from_cdr`
        self.inputs = inputs_node(self)
        self.raw_sub = self.inputs.create_subscription(
            message_class("rgbd_msgs/msg/EmgSamples"),
            s.raw_topic,
            unused_callback,
            qos_profile(QosSpec.named("DEFAULT", depth=EMG_QUEUE)),
            raw=True,
        )
        self.inbox = InputLoop(self, self.raw_sub, self._on_blocks, "emg")
        self.workers, self.inboxes = [self.inbox.thread], [self.inbox]
        self.create_service(
            message_class("rgbd_msgs/srv/MvcCalibration"), topics.MVC_CALIBRATION, self._on_mvc
        )
        self.get_logger().info(
            f"processing {list(self.channels)} from {self.resolve_topic_name(s.raw_topic)}"
        )
        if self.mvc_v is None:
            self.get_logger().warning(
                "no MVC values yet: call"
                f" {self.resolve_service_name(topics.MVC_CALIBRATION)}"
                " (START, STOP)"
            )

    def _on_blocks(self, batch: list[tuple[bytes, int]]) -> None:
        """The blocks that waited, in order (the worker thread; the MVC service, on the
        executor, waits meanwhile)."""
        for raw, _ in batch:
            with self._lock:
                self._on_block(raw)

    def _on_block(self, raw: bytes) -> None:
        self.counts["blocks"] += 1
        try:
            block = conv.emg_from_cdr(raw)
            if self.order.check(block.stamp_ns, block.stamp_ns) == "stale":
                self.counts["skipped"] += 1
                return
            names = tuple(block.channel_names)
            rows = self._rows if names == self._names else self.mapping.emg_index(names)
            samples = block.samples_v[rows]
            if not np.isfinite(samples).all():
                raise EmgError("NaN or inf samples in the mapped channels")
            if names != self._names and self._names is not None:
                self.problems.report(
                    "channels_changed",
                    f"EMG channels now {list(names)} (were {list(self._names)}): mapped by name",
                )
            self._rows, self._names = rows, names
            if self._rate_hz != block.sample_rate_hz:
                self._rate_hz = block.sample_rate_hz
                self.processor = None
            self.order.take(block.stamp_ns, block.stamp_ns)
            if self._collecting is not None:
                self._collecting.append(samples)
            if self.mvc_v is None or samples.shape[1] == 0:
                return
            if self.processor is None:
                envelope = EnvelopeSettings(rate_hz=block.sample_rate_hz)
                self.processor = EmgProcessor(self.mvc_v, envelope)
            activation = self.processor.process(samples)[:, -1]
        except (conv.ConversionError, MappingError, EmgError) as err:
            self.counts["skipped"] += 1
            self.problems.report("bad_emg", f"EMG block skipped: {err}")
            return
        last_ns = block.stamp_ns + round((samples.shape[1] - 1) * 1e9 / block.sample_rate_hz)
        sample = ActivationSample(last_ns, self.muscles, activation, block.frame_id)
        self.pub.publish(conv.activation_to_cdr(sample))
        self.counts["published"] += 1

    def _on_mvc(self, request: object, response: object) -> object:
        with self._lock:  # not while a block is worked on
            return self._mvc_command(int(request.command), response)

    def _mvc_command(self, command: int, response: object) -> object:
        response.success = True
        if command == 0:  # START
            self._collecting = []
            response.message = "collecting EMG for the MVC"
        elif command == 2:  # CANCEL
            self._collecting = None
            response.message = "MVC collection discarded"
        elif command == 1:  # STOP
            if self._collecting is None or not self._collecting or self._rate_hz is None:
                response.success = False
                response.message = "STOP without a START and some EMG received"
                return response
            try:
                trial = np.concatenate(self._collecting, axis=1)
                mvc = mvc_from_trials(
                    [trial], EnvelopeSettings(rate_hz=self._rate_hz), self.settings.mvc_window_s
                )
                self.processor = EmgProcessor(mvc, EnvelopeSettings(rate_hz=self._rate_hz))
            except EmgError as err:
                response.success = False
                response.message = f"MVC not computed: {err}"
                return response
            self.mvc_v = mvc
            self._collecting = None
            response.channel_names = list(self.channels)
            response.mvc = [float(v) for v in mvc]
            response.message = f"MVC from {trial.shape[1]} samples"
        else:
            response.success = False
            response.message = f"unknown command {command}; expected START 0, STOP 1, CANCEL 2"
        return response

    def destroy_node(self) -> None:
        """Stop the worker, log the counts, then stop."""
        self.inbox.close()
        if not self.inbox.thread.is_alive():
            self.counts["left_at_stop"] = self.inbox.discard_waiting()
        self.inputs.destroy_node()
        log_final(self, f"emg counts: {self.counts}, problems: {self.problems.counts}")
        super().destroy_node()


def main(argv: list[str] | None = None) -> int:
    """`ros2 run biomech_pipeline emg [--ros-args -p mapping_file:=mapping.yaml]`."""
    return run_node(EmgNode, __doc__.splitlines()[0], argv, dataclass_parameters(EmgNodeSettings()))


if __name__ == "__main__":
    raise SystemExit(main())
