"""Inverse dynamics with the hand force of an instrumented pedal.

tau = M(q) qddot + N(q, qdot) + G(q) - J(q)^T F_hand, computed by biorbd
with the measured force applied at the hand (`addTranslationalForce`: lab-frame
force at a point given in the hand segment's frame). The sensor reports its
wrench in its own frame; `HandForce` rotates it to the lab frame with the
sensor-to-lab transform (R, t: p_lab = R p_sensor + t). A force sensor
measures the load the hand puts on it (`measures="hand_on_sensor"`, the
default): the model's external force is its opposite. Only the force is
applied: the pedal handle is gripped, so the hand transmits no free moment.

`WrenchResampler` turns the force stream (e.g. 100 Hz) into values at the
camera frame times: linear interpolation between the two samples around the
frame time, or the newest sample held when the frame is newer than it
(never extrapolated, so it is causal).
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from biomech_pipeline.model import BiomechModel, InPlaceVector, ModelError


@dataclass(frozen=True)
class HandForce:
    """Where the pedal force enters the model.

    segment: model segment holding the hand; point_m: application point in
    that segment's frame (m); sensor_to_lab: 4x4 homogeneous transform.
    """

    segment: str = "radius"
    point_m: tuple[float, float, float] = (0.0, -0.31, 0.0)
    sensor_to_lab: np.ndarray = field(default_factory=lambda: np.eye(4))
    measures: str = "hand_on_sensor"

    def __post_init__(self) -> None:
        if self.measures not in ("hand_on_sensor", "sensor_on_hand"):
            raise ModelError(
                f"measures {self.measures!r}; expected 'hand_on_sensor' or 'sensor_on_hand'"
            )
        transform = np.asarray(self.sensor_to_lab, dtype=np.float64)
        if transform.shape != (4, 4):
            raise ModelError(f"sensor_to_lab has shape {transform.shape}; expected (4, 4)")
        rotation = transform[:3, :3]
        if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or not np.isclose(
            np.linalg.det(rotation), 1.0, atol=1e-6
        ):
            raise ModelError("sensor_to_lab[:3, :3] is not a rotation matrix")
        object.__setattr__(self, "sensor_to_lab", transform)

    @classmethod
    def at_marker(
        cls,
        model: BiomechModel,
        marker: str,
        sensor_to_lab: np.ndarray | None = None,
        measures: str = "hand_on_sensor",
    ) -> HandForce:
        """Apply the force at a model marker (e.g. the default model's `hand_grip`)."""
        try:
            index = model.names.markers.index(marker)
        except ValueError as err:
            raise ModelError(f"marker {marker!r} is not in the model {model.path}") from err
        node = model.biorbd.marker(index)
        return cls(
            segment=node.parent().to_string(),
            point_m=tuple(float(c) for c in node.to_array()),
            sensor_to_lab=np.eye(4) if sensor_to_lab is None else sensor_to_lab,
            measures=measures,
        )

    def force_in_lab(self, force_sensor_n: np.ndarray) -> np.ndarray:
        """External force on the hand (3,) N in the lab frame, from a sensor reading."""
        force = self.sensor_to_lab[:3, :3] @ np.asarray(force_sensor_n, dtype=np.float64)
        return -force if self.measures == "hand_on_sensor" else force

    def sensor_reading(self, force_on_hand_lab_n: np.ndarray) -> np.ndarray:
        """The sensor-frame reading (3,) N that `force_in_lab` maps to this hand force."""
        force = np.asarray(force_on_hand_lab_n, dtype=np.float64)
        if self.measures == "hand_on_sensor":
            force = -force
        return self.sensor_to_lab[:3, :3].T @ force


class InverseDynamics:
    """Joint torques for one model and hand-force definition."""

    def __init__(self, model: BiomechModel, hand: HandForce | None = None) -> None:
        self.model = model
        self.hand = hand or HandForce()
        model.segment_index(self.hand.segment)  # clear error for an unknown segment
        self._forces = model.biorbd.externalForceSet()
        import biorbd

        self._force = InPlaceVector(biorbd.Vector3d, 3, inline=True)
        self._point = InPlaceVector(biorbd.Vector3d, 3, inline=True)
        self._point.fill(np.asarray(self.hand.point_m, dtype=np.float64))

    def torques(
        self, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray, force_lab_n: np.ndarray | None
    ) -> np.ndarray:
        """Generalized forces (nq,) N m / N; force_lab_n None or NaN means no hand force."""
        self._forces.setZero()
        if force_lab_n is not None and not np.isnan(force_lab_n).any():
            force = self._force.fill(force_lab_n)
            self._forces.addTranslationalForce(force, self.hand.segment, self._point.vector)
        m = self.model
        vectors = m.q_vector.fill(q), m.qdot_vector.fill(qdot), m.qddot_vector.fill(qddot)
        return m.biorbd.InverseDynamics(*vectors, self._forces).to_array()


class WrenchResampler:
    """Force samples in, force at any requested time out (causal)."""

    def __init__(self, max_age_s: float = 0.1, capacity: int = 256) -> None:
        self.max_age_ns = int(max_age_s * 1e9)
        self.capacity = capacity
        self._stamps: list[int] = []
        self._forces: list[np.ndarray] = []

    def add(self, stamp_ns: int, force_n: np.ndarray) -> None:
        """Store one sample; out-of-order samples are inserted in time order."""
        index = bisect.bisect(self._stamps, stamp_ns)
        self._stamps.insert(index, int(stamp_ns))
        self._forces.insert(index, np.asarray(force_n, dtype=np.float64))
        if len(self._stamps) > self.capacity:
            del self._stamps[0], self._forces[0]

    def at(self, stamp_ns: int) -> np.ndarray | None:
        """Force at `stamp_ns`; None without a sample within max_age of it."""
        if not self._stamps:
            return None
        index = bisect.bisect(self._stamps, stamp_ns)
        if index == 0:
            return self._forces[0] if self._stamps[0] - stamp_ns <= self.max_age_ns else None
        if index == len(self._stamps):
            latest = self._stamps[-1]
            return self._forces[-1] if stamp_ns - latest <= self.max_age_ns else None
        t0, t1 = self._stamps[index - 1], self._stamps[index]
        w = (stamp_ns - t0) / (t1 - t0)
        return (1 - w) * self._forces[index - 1] + w * self._forces[index]
