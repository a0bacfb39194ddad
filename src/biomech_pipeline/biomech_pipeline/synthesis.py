"""Synthetic hand-cycling motion and sensor signals with exact ground truth.

Motion: the hand (`hand_grip` point) follows a crank circle in the sagittal
plane of the lab (x forward, z up) at a constant cadence. The posture at
each crank angle is solved once per cycle by least squares (hand on the
circle; clavicle and scapula following the humerus with a fixed rhythm;
pronated grip), then fitted by a Fourier series in the crank angle, so
q(t), qdot(t) and qddot(t) are analytic and mutually exact. Markers come
from forward kinematics of the model.

Sensors: the pedal force on the hand opposes the crank motion with the
tangential force that gives the requested power (P = F_t * r * omega) plus
a radial component; the sensor reads the hand's load on it, in its own
frame (a fixed pose in the lab, stored). EMG of the 8 recorded muscles at
2160 Hz is a known activation pattern times the muscle's MVC amplitude,
carried by band-limited noise, plus baseline noise and optional powerline.
Ground-truth torques are inverse dynamics of the true motion and force.
Every random part is drawn from the given seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
from scipy import signal
from scipy.optimize import least_squares

from biomech_pipeline.c3d import C3dError, read_c3d_file
from biomech_pipeline.dynamics import HandForce, InverseDynamics
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import DOF_NAMES_ARM, HAND_GRIP_MARKER, REFERENCE_POSE_ARM
from biomech_pipeline.model_data import RECORDED_MUSCLES
from rgbd_camera.rigid import rigid_fit


class SynthesisError(ValueError):
    """Settings that cannot produce a motion (unreachable crank, bad rates)."""


@dataclass(frozen=True)
class CyclingSettings:
    """Hand-cycling task.

    cadence_rpm: crank speed; power_w: mechanical power at the crank (W);
    crank_radius_m; crank_center_m: crank axis in the lab frame (m), by default
    in front of and below the right shoulder of the default model;
    harmonics: Fourier terms of each DoF over a cycle.
    """

    cadence_rpm: float = 60.0
    power_w: float = 30.0
    crank_radius_m: float = 0.15
    crank_center_m: tuple[float, float, float] = (0.33, -0.19, -0.20)
    radial_force_ratio: float = 0.3
    harmonics: int = 10

    def __post_init__(self) -> None:
        if not (10.0 <= self.cadence_rpm <= 150.0):
            raise SynthesisError(f"cadence_rpm = {self.cadence_rpm}; expected 10-150")
        if not (0.0 <= self.power_w <= 300.0):
            raise SynthesisError(f"power_w = {self.power_w}; expected 0-300 W")
        if not (0.05 <= self.crank_radius_m <= 0.3):
            raise SynthesisError(f"crank_radius_m = {self.crank_radius_m}; expected 0.05-0.3 m")

    @property
    def omega_rad_s(self) -> float:
        """Crank angular speed (rad/s)."""
        return self.cadence_rpm / 60.0 * 2.0 * np.pi


# Coupling of the shoulder girdle to humeral flexion (rad per rad), a simple
# scapulohumeral rhythm: upward rotation is negative scapula_RotX on the right.
RHYTHM = {
    "clavicle_RotX": -0.12,
    "clavicle_RotY": 0.10,
    "scapula_RotX": -0.30,
    "scapula_RotY": 0.10,
    "scapula_RotZ": -0.08,
}
GRIP_PRONATION_RAD = 1.2
PRIMARY_DOFS = ("humerus_RotZ", "humerus_RotX", "humerus_RotY", "ulna_RotZ")


class Motion(Protocol):
    """What a session is written from: the subject's true motion over time (s), the hand's
    target (lab frame, m) and the hand force (N, lab frame); `CyclingMotion` (the crank)
    and `RecordedMotion` (a C3D's markers) are the two."""

    has_crank: bool

    def crank_angle(self, t_s: np.ndarray) -> np.ndarray:
        """Crank angle (rad) at times t, the EMG pattern's phase."""
        ...

    def state(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qdot, qddot (n_t, nq) at times t."""
        ...

    def hand_target(self, t_s: np.ndarray) -> np.ndarray:
        """Where the hand is held (n_t, 3) m, lab frame."""
        ...

    def hand_force(self, t_s: np.ndarray) -> np.ndarray:
        """Force on the hand (n_t, 3) N, lab frame."""
        ...


@dataclass(frozen=True)
class CyclingMotion:
    """Analytic motion: q = sum_k a_k cos(k theta) + b_k sin(k theta), theta = omega t + theta0."""

    model: BiomechModel
    settings: CyclingSettings
    cos_coefficients: np.ndarray  # (harmonics + 1, nq)
    sin_coefficients: np.ndarray  # (harmonics + 1, nq)
    theta0_rad: float = 0.0
    has_crank: bool = True

    def crank_angle(self, t_s: np.ndarray) -> np.ndarray:
        """Crank angle (rad) at times t (s); 0 = handle forward of the axis."""
        return self.settings.omega_rad_s * np.asarray(t_s, dtype=np.float64) + self.theta0_rad

    def state(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qdot, qddot, each (n, nq), at times t (s)."""
        theta = self.crank_angle(np.atleast_1d(t_s))
        k = np.arange(self.cos_coefficients.shape[0])
        w = self.settings.omega_rad_s
        c, s = np.cos(np.outer(theta, k)), np.sin(np.outer(theta, k))
        q = c @ self.cos_coefficients + s @ self.sin_coefficients
        qdot = (-s * k * w) @ self.cos_coefficients + (c * k * w) @ self.sin_coefficients
        qddot = (
            -(c * (k * w) ** 2) @ self.cos_coefficients - (s * (k * w) ** 2) @ self.sin_coefficients
        )
        return q, qdot, qddot

    def hand_target(self, t_s: np.ndarray) -> np.ndarray:
        """Where the crank handle is (n, 3) in the lab frame (m)."""
        theta = self.crank_angle(np.atleast_1d(t_s))
        r = self.settings.crank_radius_m
        center = np.asarray(self.settings.crank_center_m)
        return center + r * np.stack([np.cos(theta), np.zeros_like(theta), np.sin(theta)], axis=1)

    def hand_force(self, t_s: np.ndarray) -> np.ndarray:
        """External force on the hand (n, 3) N in the lab frame.

        The crank resists the motion: -F_t along the handle's velocity, with
        F_t = P / (omega r) modulated twice per cycle, and a radial pull.
        """
        theta = self.crank_angle(np.atleast_1d(t_s))
        s = self.settings
        mean_tangential = s.power_w / (s.omega_rad_s * s.crank_radius_m) if s.power_w else 0.0
        tangential = mean_tangential * (1.0 + 0.3 * np.sin(2.0 * theta))
        radial = s.radial_force_ratio * mean_tangential * np.cos(theta)
        t_hat = np.stack([-np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=1)
        r_hat = np.stack([np.cos(theta), np.zeros_like(theta), np.sin(theta)], axis=1)
        return -tangential[:, None] * t_hat - radial[:, None] * r_hat


def _grip_index(model: BiomechModel) -> int:
    return model.names.markers.index(HAND_GRIP_MARKER)


def _posture(model: BiomechModel, target: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Arm DoFs putting the grip on `target`, the girdle following the humerus."""
    grip = _grip_index(model)
    dof = {name: i for i, name in enumerate(DOF_NAMES_ARM)}

    def full(x: np.ndarray) -> np.ndarray:
        q = np.array(REFERENCE_POSE_ARM, dtype=np.float64)
        for name, value in zip(PRIMARY_DOFS, x, strict=True):
            q[dof[name]] = value
        flexion = q[dof["humerus_RotZ"]] - REFERENCE_POSE_ARM[dof["humerus_RotZ"]]
        for name, gain in RHYTHM.items():
            q[dof[name]] = gain * flexion
        q[dof["radius_RotY"]] = GRIP_PRONATION_RAD
        return q

    def residual(x: np.ndarray) -> np.ndarray:
        position = model.biorbd.marker(full(x), grip).to_array()
        # keep abduction and axial rotation near a comfortable posture
        # (the hand position dominates: 1 mm weighs as much as 0.1 rad of discomfort)
        comfort = 0.01 * np.array([x[1] - 0.25, x[2] - 0.2])
        return np.concatenate([10.0 * (position - target), comfort])

    fitted = least_squares(residual, start, method="lm")
    miss = np.linalg.norm(fitted.fun[:3]) / 10.0
    if miss > 0.002:
        raise SynthesisError(
            f"the crank handle at {np.round(target, 3).tolist()} m is out of the arm's reach"
            f" (misses by {miss * 1000:.0f} mm); move crank_center_m"
        )
    return full(fitted.x)


def cycling_motion(model: BiomechModel, settings: CyclingSettings | None = None) -> CyclingMotion:
    """Solve the posture over one cycle and fit its Fourier series."""
    settings = settings or CyclingSettings()
    if model.nq != len(DOF_NAMES_ARM) or model.names.dofs != DOF_NAMES_ARM:
        raise SynthesisError("cycling synthesis needs the default model with a fixed thorax")
    samples = 8 * (settings.harmonics + 1)
    theta = np.linspace(0.0, 2 * np.pi, samples, endpoint=False)
    draft = CyclingMotion(model, settings, np.zeros((1, model.nq)), np.zeros((1, model.nq)))
    targets = draft.hand_target(theta / settings.omega_rad_s)
    dof = {name: i for i, name in enumerate(DOF_NAMES_ARM)}
    start = np.array([REFERENCE_POSE_ARM[dof[n]] for n in PRIMARY_DOFS])
    postures = []
    for _ in range(2):  # a second lap starts from a converged posture
        postures = []
        for target in targets:
            q = _posture(model, target, start)
            start = np.array([q[dof[n]] for n in PRIMARY_DOFS])
            postures.append(q)
    postures = np.array(postures)
    k = np.arange(settings.harmonics + 1)
    basis = np.hstack([np.cos(np.outer(theta, k)), np.sin(np.outer(theta, k[1:]))])
    coefficients, *_ = np.linalg.lstsq(basis, postures, rcond=None)
    cos_c = coefficients[: k.size]
    sin_c = np.vstack([np.zeros((1, model.nq)), coefficients[k.size :]])
    return CyclingMotion(model, settings, cos_c, sin_c)


# ------------------------------------------------------------------- sensors


@dataclass(frozen=True)
class EmgSettings:
    """Synthetic EMG: rate, MVC amplitude per channel (V), noise and powerline."""

    rate_hz: float = 2160.0
    mvc_v: dict[str, float] = field(default_factory=lambda: dict.fromkeys(RECORDED_MUSCLES, 2.0e-4))
    baseline_noise_v: float = 5e-6
    powerline_hz: float = 0.0  # 0: none; 50 or 60 for mains interference
    powerline_v: float = 2e-5


# Activation pattern of each recorded channel over a crank cycle (paper Fig. 9
# shapes): rest level, burst amplitude at 30 W, burst phase (rad of crank angle).
ACTIVATION_PATTERN = {
    "pectoralis_major": (0.03, 0.20, 0.5),
    "biceps_long_head": (0.03, 0.15, 2.2),
    "triceps_long_head": (0.03, 0.18, 5.4),
    "latissimus_dorsi": (0.02, 0.12, 3.6),
    "upper_trapezius": (0.04, 0.14, 1.4),
    "deltoid_anterior": (0.03, 0.25, 0.2),
    "deltoid_medial": (0.03, 0.12, 1.0),
    "deltoid_posterior": (0.03, 0.22, 3.3),
}


def activation_pattern(theta_rad: np.ndarray, power_w: float) -> np.ndarray:
    """Normalized activation (8, n) of the recorded channels at crank angles theta."""
    theta = np.asarray(theta_rad, dtype=np.float64)
    scale = max(power_w, 0.0) / 30.0
    rows = []
    for rest, burst, phase in ACTIVATION_PATTERN.values():
        shape = np.maximum(0.0, np.cos(theta - phase)) ** 2
        rows.append(np.clip(rest + burst * scale * shape, 0.0, 1.0))
    return np.array(rows)


def _carrier(n: int, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """Band-limited noise (20-400 Hz) with a mean rectified value of 1."""
    sos = signal.butter(4, (20.0, 400.0), btype="bandpass", fs=rate_hz, output="sos")
    carrier = signal.sosfilt(sos, rng.normal(0.0, 1.0, n))
    return carrier / max(np.abs(carrier).mean(), 1e-12)


def synthesize_emg(
    activation: np.ndarray, settings: EmgSettings, rng: np.random.Generator
) -> np.ndarray:
    """Raw EMG (8, n) volts whose envelope follows `activation` (8, n) x MVC."""
    n = activation.shape[1]
    t = np.arange(n) / settings.rate_hz
    mvc = np.array([settings.mvc_v[c] for c in RECORDED_MUSCLES])
    emg = np.empty_like(activation)
    for i in range(activation.shape[0]):
        emg[i] = mvc[i] * activation[i] * _carrier(n, settings.rate_hz, rng)
    emg += rng.normal(0.0, settings.baseline_noise_v, emg.shape)
    if settings.powerline_hz:
        emg += settings.powerline_v * np.sin(2 * np.pi * settings.powerline_hz * t)
    return emg


def ground_truth_torques(
    model: BiomechModel,
    hand: HandForce,
    q: np.ndarray,
    qdot: np.ndarray,
    qddot: np.ndarray,
    force_on_hand_lab_n: np.ndarray,
) -> np.ndarray:
    """Inverse dynamics (n, nq) of the true motion with the true hand force."""
    solver = InverseDynamics(model, hand)
    return np.array(
        [
            solver.torques(a, b, c, f)
            for a, b, c, f in zip(q, qdot, qddot, force_on_hand_lab_n, strict=True)
        ]
    )


# ------------------------------------------------------------ recorded motion

THORAX_MARKERS = ("xiph", "ster", "clavsc", "C7", "T10")


@dataclass(frozen=True)
class RecordedMotion:
    """Motion reconstructed from recorded marker trajectories (e.g. a Vicon C3D).

    q per recorded frame by least squares on the model (after a rigid fit of
    the thorax markers into the model's lab frame), then a cubic spline in
    time, so q, qdot and qddot are consistent. There is no crank: the hand
    force is zero and the EMG pattern runs at `cadence_rpm`.
    """

    model: BiomechModel
    spline: object
    duration_s: float
    cadence_rpm: float = 60.0
    has_crank: bool = False

    def crank_angle(self, t_s: np.ndarray) -> np.ndarray:
        """Phase (rad) of the synthetic EMG pattern."""
        return self.cadence_rpm / 60.0 * 2 * np.pi * np.asarray(t_s, dtype=np.float64)

    def state(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, qdot, qddot (n, nq) at times t (s) within the recording."""
        t = np.clip(np.atleast_1d(t_s), 0.0, self.duration_s)
        return self.spline(t), self.spline(t, 1), self.spline(t, 2)

    def hand_target(self, t_s: np.ndarray) -> np.ndarray:
        """Hand grip positions (n, 3) in the lab (where a handle would be)."""
        grip = _grip_index(self.model)
        q, _, _ = self.state(t_s)
        return np.array([self.model.markers(qi)[grip] for qi in q])

    def hand_force(self, t_s: np.ndarray) -> np.ndarray:
        """No pedal: zero force (n, 3)."""
        return np.zeros((np.atleast_1d(t_s).size, 3))


def recorded_motion(
    model: BiomechModel, c3d_path: str, cadence_rpm: float = 60.0
) -> RecordedMotion:
    """Read a C3D (markers named as the model's) and reconstruct its motion."""
    from scipy.interpolate import CubicSpline

    from biomech_pipeline.kinematics import MarkerIK

    try:
        c3d = read_c3d_file(Path(c3d_path))
    except C3dError as err:
        raise SynthesisError(str(err)) from err
    labels, rate, points = c3d.labels, c3d.rate_hz, c3d.points_m  # (frames, markers, 3)
    names = model.names.technical_markers
    missing = [n for n in names if n not in labels]
    if len(missing) > len(names) - 6:
        raise SynthesisError(f"{c3d_path} lacks the model's markers {missing}")
    columns = [labels.index(n) if n in labels else -1 for n in names]
    markers = np.full((points.shape[0], len(names), 3), np.nan)
    for j, c in enumerate(columns):
        if c >= 0:
            markers[:, j] = points[:, c]
    reference = dict(zip(model.names.markers, model.markers(np.zeros(model.nq)), strict=True))
    thorax = [n for n in THORAX_MARKERS if n in labels and n in reference]
    if len(thorax) < 3:
        raise SynthesisError(f"{c3d_path} needs 3 thorax markers of {THORAX_MARKERS}")
    with np.errstate(invalid="ignore"):
        measured = np.nanmean(points[:, [labels.index(n) for n in thorax]], axis=0)
    rotation, translation = rigid_fit(measured, np.array([reference[n] for n in thorax]))
    markers = markers @ rotation.T + translation
    ik = MarkerIK(model)
    q = np.zeros(model.nq)
    solutions = []
    for frame in markers:
        q = ik.fit_least_squares(frame, q)
        solutions.append(q)
    times = np.arange(len(solutions)) / rate
    return RecordedMotion(
        model, CubicSpline(times, np.array(solutions), axis=0), times[-1], cadence_rpm
    )
