"""Per-frame musculoskeletal pipeline: smoothing -> IK -> ID -> static optimization.

`BiomechPipeline.step(frame_number, stamp_ns, markers_m, force_lab_n, emg)`
takes one camera frame's markers (n_technical, 3) in metres in the model's
lab frame (NaN = missing), the hand force in the lab frame (N, or None), and
normalized EMG of the informed muscles ((n_informed,) in [0, 1], or None),
and returns kinematics, torques, muscle forces and per-stage times (ms).
Frames before the IK has started return None; frames whose input is
unusable (shape, units, inf, fewer measured markers than the IK's
`min_markers`) raise `PipelineInputError` and leave the state untouched, so
a stream can log, count and go on (the IK predicts across the gap).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from biomech_pipeline.dynamics import HandForce, InverseDynamics
from biomech_pipeline.filters import ConstantAccelerationKalman, KalmanSettings, MovingAverage
from biomech_pipeline.kinematics import IkSettings, JointState, MarkerIK
from biomech_pipeline.model import BiomechModel, ModelError
from biomech_pipeline.static_optimization import SoResult, SoSettings, StaticOptimization


class PipelineInputError(ValueError):
    """A frame that cannot be processed (shape, units, inf); the pipeline state is unchanged."""


@dataclass(frozen=True)
class PipelineSettings:
    """smoothing: "kalman" (zero lag), "moving_average" (paper, 14 samples) or "none"."""

    smoothing: str = "kalman"
    moving_average_window: int = 14
    kalman: KalmanSettings = field(default_factory=KalmanSettings)
    ik: IkSettings = field(default_factory=IkSettings)
    so: SoSettings = field(default_factory=SoSettings)

    def __post_init__(self) -> None:
        if self.smoothing not in ("kalman", "moving_average", "none"):
            raise ModelError(
                f"smoothing {self.smoothing!r}; expected 'kalman', 'moving_average' or 'none'"
            )


@dataclass(frozen=True)
class FrameResult:
    """Everything computed for one camera frame; timings_ms per stage."""

    frame_number: int
    stamp_ns: int
    kinematics: JointState
    torques: np.ndarray
    muscles: SoResult
    timings_ms: dict[str, float]


def result_cdr(
    result: FrameResult, dofs: tuple[str, ...], muscles: tuple[str, ...], frame_id: str
) -> dict[str, bytes]:
    """{topic: serialized message} of one frame's results (topics.BIOMECH_OUTPUTS: relative
    names), stamped with the camera frame's stamp: for the node to publish and a bag to
    store, with no message objects (`rgbd_camera.conversions.*_to_cdr`)."""
    from rgbd_camera import conversions as conv
    from rgbd_camera import topics
    from rgbd_camera.frames import JointSample, KinematicsSample, MuscleSample, TorqueSample

    k, m = result.kinematics, result.muscles
    stamp, frame = result.stamp_ns, result.frame_number
    return {
        topics.JOINT_STATES: conv.joint_state_to_cdr(
            JointSample(stamp, dofs, k.q, k.qdot, result.torques, frame_id)
        ),
        topics.KINEMATICS: conv.kinematics_to_cdr(
            KinematicsSample(stamp, frame, dofs, k.q, k.qdot, k.qddot, frame_id)
        ),
        topics.JOINT_TORQUES: conv.torques_to_cdr(
            TorqueSample(stamp, frame, dofs, result.torques, m.residual, frame_id)
        ),
        topics.MUSCLE_FORCES: conv.muscles_to_cdr(
            MuscleSample(
                stamp,
                frame,
                muscles,
                m.activation,
                m.force_n,
                dofs,
                m.residual,
                m.status,
                m.cost,
                m.iterations,
                frame_id,
            )
        ),
    }


class BiomechPipeline:
    """The streaming pipeline on one model."""

    def __init__(
        self,
        model: BiomechModel,
        hand: HandForce | None = None,
        informed_muscles: tuple[str, ...] = (),
        settings: PipelineSettings | None = None,
    ) -> None:
        self.model = model
        self.settings = settings or PipelineSettings()
        n = len(model.names.technical_markers)
        if self.settings.smoothing == "kalman":
            self.smoother = ConstantAccelerationKalman(n, self.settings.kalman)
        elif self.settings.smoothing == "moving_average":
            self.smoother = MovingAverage(n, self.settings.moving_average_window)
        else:
            self.smoother = None
        self.ik = MarkerIK(model, self.settings.ik)
        self.id = InverseDynamics(model, hand)
        self.so = StaticOptimization(model, informed_muscles, self.settings.so)

    def step(
        self,
        frame_number: int,
        stamp_ns: int,
        markers_m: np.ndarray,
        force_lab_n: np.ndarray | None = None,
        emg: np.ndarray | None = None,
    ) -> FrameResult | None:
        """Process one frame (see module docstring)."""
        try:
            markers = self.model.check_markers(markers_m)
        except ModelError as err:
            raise PipelineInputError(f"frame {frame_number}: {err}") from err
        valid = int((~np.isnan(markers).any(axis=1)).sum())
        if valid < self.settings.ik.min_markers:
            raise PipelineInputError(
                f"frame {frame_number}: {valid} of {markers.shape[0]} markers measured;"
                f" the IK needs at least {self.settings.ik.min_markers}"
            )
        if force_lab_n is not None and not np.isfinite(force_lab_n).all():
            force_lab_n = None  # a bad force sample: torques without hand force this frame
        t0 = time.perf_counter()
        smoothed = markers if self.smoother is None else self.smoother.step(markers)
        t1 = time.perf_counter()
        state = self.ik.step(smoothed, frame_number)
        t2 = time.perf_counter()
        if state is None:
            return None
        tau = self.id.torques(state.q, state.qdot, state.qddot, force_lab_n)
        t3 = time.perf_counter()
        muscles = self.so.solve(state.q, state.qdot, tau, emg)
        t4 = time.perf_counter()
        return FrameResult(
            frame_number=frame_number,
            stamp_ns=stamp_ns,
            kinematics=state,
            torques=tau,
            muscles=muscles,
            timings_ms={
                "smoothing": (t1 - t0) * 1e3,
                "ik": (t2 - t1) * 1e3,
                "id": (t3 - t2) * 1e3,
                "so": (t4 - t3) * 1e3,
            },
        )
