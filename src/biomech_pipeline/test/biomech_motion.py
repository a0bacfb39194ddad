"""Known motion for pipeline tests: 60 RPM hand-cycling-like q(t) and a rotating hand force."""

import numpy as np

from biomech_pipeline.model_builder import REFERENCE_POSE_ARM

AMPLITUDE_RAD = np.array([0.05, 0.05, 0.1, 0.1, 0.1, 0.4, 0.2, 0.2, 0.4, 0.3])


def known_motion(n, rate_hz):
    """q, qdot, qddot (n, 10) of a 1 Hz motion with a phase per DoF; force (n, 3) N in the lab."""
    t = np.arange(n) / rate_hz
    omega = 2 * np.pi
    phase = np.arange(10)
    q = REFERENCE_POSE_ARM + AMPLITUDE_RAD * np.sin(omega * t[:, None] + phase)
    qdot = AMPLITUDE_RAD * omega * np.cos(omega * t[:, None] + phase)
    qddot = -AMPLITUDE_RAD * omega**2 * np.sin(omega * t[:, None] + phase)
    force = np.stack([20 * np.cos(omega * t), 10 * np.sin(omega * t), -15 + 0 * t], axis=1)
    return q, qdot, qddot, force
