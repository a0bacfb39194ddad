"""A synthetic hand-cycling session with ground truth, written to a folder
(`write_session(out_dir, SessionSettings(...))`; the command is
`biomech_pipeline.commands.simulate`).

DIR/ holds
- `session/`: rosbag2 (mcap; zstd chunks with --compress) with `/camera/rgbd` (rgbd_msgs/RGBD),
  the realsense2_camera topics (`/camera/camera/color/image_raw`,
  `.../color/camera_info`, `.../aligned_depth_to_color/image_raw`),
  `/pedal/wrench` (100 Hz, sensor frame, the hand's load on the sensor),
  `/emg/raw` (2160 Hz blocks) and ground truth: `/ground_truth/markers`
  (true 2D pixels and 3D camera-frame positions; status LOST when hidden),
  `/ground_truth/joint_states` (q, qdot, effort = torques),
  `/ground_truth/kinematics` (q, qdot, qddot), `/ground_truth/joint_torques`;
- `reference.c3d`: "optoelectronic" markers at 120 Hz (lab frame, z up, mm,
  RGBD + reference markers) with EMG and force analogs at 2160 Hz;
- `static.c3d` (anatomical pose for scaling, every marker), `mvc_1.c3d`,
  `mvc_2.c3d` (maximal-effort EMG);
- `static_rgbd/`: an RGBD static trial (rosbag2, `/camera/rgbd`, 0.5 s in the
  labelled frame's pose) with `static_labels.yaml` (the paper's way to scale the RGBD
  model);
- `calibration_rgbd/`: an RGBD calibration motion (rosbag2, `/camera/rgbd`, up to 1 s:
  one crank cycle at 60 RPM from the labelled frame's pose, recorded before the session;
  the poses of the session's frames from the labelled one, other sensor noise) with
  `calibration_labels.yaml`: what the demo scales the RGBD model from (a pair's median
  distance over many poses averages out the centroid bias a marker has in one pose;
  docs/validation.md);
- `labels.yaml` (pixel positions on the first frame showing every marker, and
  that frame's number: what a user clicks),
  `tracker.yaml` (areas around thorax / shoulder / arm with filter settings),
  `mapping.yaml` (the 13 RGBD markers, for the nodes and `biomech_pipeline analyze`),
  `mapping_redundant.yaml` (every reference marker, for the reference C3D),
  `session.json` (time base, camera-to-lab transform, intrinsics, settings,
  MVC values, the subject's true segment scales and a caliper C7 - manubrium
  distance).

The subject is the default model scaled by `--subject-scales` (the ground
truth of `biomech_pipeline scale`).

Time base: every stream is stamped from `start_ns` (in `session.json`); the
C3D frame i is at start_ns + i / 120 s. Dropped camera frames leave gaps in
frame numbers (a real D455 does the same). With `--motion FILE.c3d` the body
follows recorded markers (see `synthesis.RecordedMotion`): no crank, zero
hand force, the ground truth is the motion reconstructed from the file.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import yaml

from biomech_pipeline.c3d import write_c3d_file
from biomech_pipeline.dynamics import HandForce
from biomech_pipeline.model import BiomechModel
from biomech_pipeline.model_builder import HAND_GRIP_MARKER, ModelOptions, SegmentScales
from biomech_pipeline.model_data import RECORDED_MUSCLES, REFERENCE_MARKERS, RGBD_MARKERS
from biomech_pipeline.synthesis import (
    CyclingSettings,
    EmgSettings,
    Motion,
    activation_pattern,
    cycling_motion,
    ground_truth_torques,
    recorded_motion,
    synthesize_emg,
)
from rgbd_camera import conversions as conv
from rgbd_camera.camera_model import project_points
from rgbd_camera.frames import (
    MARKER_DETECTED,
    MARKER_LOST,
    EmgBlock,
    JointSample,
    KinematicsSample,
    LabelledMarkers,
    RgbdFrame,
    TorqueSample,
    Wrench,
)
from rgbd_camera.synthetic import (
    EFFECT_PRESETS,
    Capsule,
    MarkerPatch,
    SyntheticCamera,
    d455_color_intrinsics,
)
from rgbd_camera.topics import (
    COLOR_IMAGE,
    COLOR_INFO,
    DEPTH_IMAGE,
    EMG_RAW,
    GROUND_TRUTH_JOINT_STATES,
    GROUND_TRUTH_JOINT_TORQUES,
    GROUND_TRUTH_KINEMATICS,
    GROUND_TRUTH_MARKERS,
    RGBD,
    SESSION_INPUTS,
    TYPES,
    WRENCH,
    in_root,
)

CAMERA_RATE_HZ = 60.0
REFERENCE_RATE_HZ = 120.0
WRENCH_RATE_HZ = 100.0
EMG_BLOCK = 36  # samples per EMG message (60 blocks per second at 2160 Hz)
START_NS = 1_765_000_000_000_000_000
SKIN = (0.55, 0.66, 0.86)
CLOTH = (0.42, 0.30, 0.25)
METAL = (0.50, 0.50, 0.52)
# Markers that keep their mutual 3D distances, for the tracker's rigid-group check:
# one group per segment; the lateral epicondyle sits on the elbow's flexion axis, so
# it stays at a near-constant distance from the forearm markers too.
RIGID_GROUPS = (
    ("xiph", "ster", "clavsc"),
    ("M1", "M2", "M3", "clavac"),
    ("delt", "arm_l", "epic_l"),
    ("epic_l", "larm_l", "styl_r", "styl_u"),
)

# Marker areas of the tracker configuration (paper: thorax, shoulder, arm).
AREAS = {
    "thorax": ("xiph", "ster", "clavsc"),
    "shoulder": ("M1", "M2", "M3", "clavac"),
    "arm": ("delt", "arm_l", "epic_l", "larm_l", "styl_r", "styl_u"),
}


class SimulationError(ValueError):
    """Settings that cannot make a session."""


@dataclass(frozen=True)
class SessionSettings:
    """What to synthesize. camera_position_m: lens centre in the lab (m), in front
    of the subject, toward the arm and above the shoulder; camera_target_m: the
    point it looks at; drop_rate: fraction of camera frames lost (hard: 1 %);
    compress: zstd chunks in the bag (~20 % smaller, but 3-4 ms per frame to
    decompress on replay: off, so a session replays at camera rate);
    subject_scales: the subject's segment factors over the default model."""

    duration_s: float = 10.0
    preset: str = "easy"
    seed: int = 0
    cycling: CyclingSettings = field(default_factory=CyclingSettings)
    camera_position_m: tuple[float, float, float] = (0.95, -0.40, 0.30)
    camera_target_m: tuple[float, float, float] = (0.10, -0.15, -0.22)
    drop_rate: float | None = None
    camera_topics: bool = True
    compress: bool = False
    motion_c3d: Path | None = None
    soft_tissue_m: float = 0.0
    subject_scales: SegmentScales = field(default_factory=SegmentScales)

    def __post_init__(self) -> None:
        if self.preset not in EFFECT_PRESETS:
            raise SimulationError(f"preset {self.preset!r}; expected one of {list(EFFECT_PRESETS)}")
        if not (0.1 <= self.duration_s <= 600):
            raise SimulationError(f"duration_s = {self.duration_s}; expected 0.1-600 s")

    @property
    def frame_drop_rate(self) -> float:
        """Fraction of dropped camera frames."""
        if self.drop_rate is not None:
            return self.drop_rate
        return 0.01 if self.preset == "hard" else 0.0


# Markers on bone with little skin motion (thorax landmarks, cluster, epicondyle, styloids).
BONY_MARKERS = {"xiph", "ster", "clavsc", "M1", "M2", "M3", "clavac", "epic_l", "styl_r", "styl_u"}


def soft_tissue(
    settings: SessionSettings, crank_angle: float, axes: np.ndarray
) -> np.ndarray | None:
    """Skin displacement (13, 3) m of the RGBD markers at a crank angle, or None.

    Soft-tissue markers (deltoid, lateral arm, lateral forearm) move by
    soft_tissue_m along their own seeded direction, bony ones by a fifth of it,
    once per crank cycle with a marker-specific phase.
    """
    if not settings.soft_tissue_m:
        return None
    gains = np.array([0.2 if m.name in BONY_MARKERS else 1.0 for m in RGBD_MARKERS])
    phases = np.arange(len(RGBD_MARKERS)) * 0.7
    return (settings.soft_tissue_m * gains * np.sin(crank_angle + phases))[:, None] * axes


def camera_to_lab(settings: SessionSettings) -> np.ndarray:
    """4x4 pose of the camera optical frame in the lab (p_lab = R p_cam + t).

    The camera at camera_position_m looks at camera_target_m with the image
    upright (image down is as close to lab -z as the view allows).
    """
    position = np.asarray(settings.camera_position_m, dtype=np.float64)
    forward = np.asarray(settings.camera_target_m, dtype=np.float64) - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    transform = np.eye(4)
    transform[:3, :3] = np.column_stack([right, down, forward])
    transform[:3, 3] = position
    return transform


def _to_camera(points_lab: np.ndarray, lab_to_camera: np.ndarray) -> np.ndarray:
    return points_lab @ lab_to_camera[:3, :3].T + lab_to_camera[:3, 3]


@dataclass(frozen=True)
class BodyLayout:
    """Capsules of the body surface in segment frames (m) and where markers face."""

    thorax: tuple = (
        ((-0.09, -0.02, 0.0), (-0.09, -0.27, 0.0), 0.11, CLOTH),
        ((-0.06, 0.00, -0.14), (-0.06, 0.00, 0.14), 0.075, CLOTH),
        ((-0.05, 0.08, 0.0), (-0.05, 0.17, 0.0), 0.05, SKIN),  # neck
    )


def body_scene(
    model: BiomechModel,
    q: np.ndarray,
    lab_to_camera: np.ndarray,
    crank_center_m: np.ndarray | None,
    handle_m: np.ndarray,
    skin_offsets_m: np.ndarray | None = None,
) -> tuple[list[Capsule], list[MarkerPatch], np.ndarray]:
    """Capsules, marker patches and true marker centres (n, 3), all in the camera frame.

    crank_center_m None: no hand cycle in the scene (recorded motion);
    skin_offsets_m (13, 3): soft-tissue displacement of the RGBD markers in the lab (m).
    """
    b = model.biorbd
    frames = {model.names.segments[i]: rt.to_array() for i, rt in enumerate(b.allGlobalJCS(q))}
    names = model.names.markers
    markers_lab = model.markers(q)
    position = dict(zip(names, markers_lab, strict=True))

    def lab(segment: str, point: tuple[float, float, float]) -> np.ndarray:
        rt = frames[segment]
        return rt[:3, :3] @ np.asarray(point, dtype=np.float64) + rt[:3, 3]

    side = 1.0 if position["epic_l"][1] < 0 else -1.0  # right arm: lab -y
    shoulder = frames["humerus"][:3, 3]
    elbow = frames["ulna"][:3, 3]
    styl_local = b.marker(names.index("styl_r")).to_array()  # in the radius frame
    wrist = lab("radius", (0.0, styl_local[1], 0.0))
    grip = position[HAND_GRIP_MARKER]
    hand_end = grip + (grip - wrist) * 0.6
    capsules_lab = [
        (lab("thorax", p0), lab("thorax", p1), r, albedo)
        for p0, p1, r, albedo in BodyLayout().thorax
    ]
    capsules_lab += [
        (frames["clavicle"][:3, 3], frames["scapula"][:3, 3], 0.03, CLOTH),
        (shoulder + np.array([0.0, 0.0, 0.02]), elbow, 0.045, SKIN),
        (elbow, wrist, 0.034, SKIN),
        (wrist, hand_end, 0.028, SKIN),
    ]
    if crank_center_m is not None:  # crank arm, handle and axle housing
        capsules_lab += [
            (crank_center_m, handle_m, 0.012, METAL),
            (
                handle_m - side * np.array([0.0, 0.06, 0.0]),
                handle_m + side * np.array([0.0, 0.05, 0.0]),
                0.016,
                METAL,
            ),
            (
                crank_center_m + np.array([0.0, 0.05 * side, 0.0]),
                crank_center_m + np.array([0.0, 0.3 * side, 0.0]),
                0.03,
                METAL,
            ),
        ]
    capsules = [
        Capsule(
            _to_camera(p0[None], lab_to_camera)[0],
            _to_camera(p1[None], lab_to_camera)[0],
            r,
            albedo,
        )
        for p0, p1, r, albedo in capsules_lab
    ]
    # marker normals: away from the segment's axis, turned half-way toward the camera
    camera_position = np.linalg.inv(lab_to_camera)[:3, 3]
    axis_points = {
        "thorax": (lab("thorax", (-0.09, 0.0, 0.0)), lab("thorax", (-0.09, -0.27, 0.0))),
        "clavicle": (frames["clavicle"][:3, 3], frames["scapula"][:3, 3]),
        "scapula": (
            frames["scapula"][:3, 3] - np.array([0.0, 0.0, 0.05]),
            frames["scapula"][:3, 3],
        ),
        "humerus": (shoulder, elbow),
        "ulna": (elbow, wrist),
        "radius": (elbow, wrist),
    }
    patches = []
    for spec in RGBD_MARKERS:
        center = position[spec.name]
        if skin_offsets_m is not None:
            center = center + skin_offsets_m[len(patches)]
        a, b_ = axis_points[spec.segment]
        axis = b_ - a
        foot = a + np.clip((center - a) @ axis / (axis @ axis), 0.0, 1.0) * axis
        outward = center - foot
        outward /= max(np.linalg.norm(outward), 1e-9)
        to_camera = camera_position - center
        to_camera /= np.linalg.norm(to_camera)
        normal_lab = outward + to_camera
        normal_lab /= np.linalg.norm(normal_lab)
        normal = lab_to_camera[:3, :3] @ normal_lab
        patches.append(MarkerPatch(spec.name, _to_camera(center[None], lab_to_camera)[0], normal))
    centers = np.array([p.center for p in patches])
    return capsules, patches, centers


def _marker_visible(patch: MarkerPatch, pixel: np.ndarray, true_depth_m: np.ndarray) -> bool:
    """A marker counts as seen when the scene's depth at its centre pixel, before any
    sensor effect (`SyntheticCamera.true_depth_m`), is its own (within 1.5 cm): nothing
    in front of it, whatever the depth camera returns there."""
    u, v = int(np.rint(pixel[0])), int(np.rint(pixel[1]))
    h, w = true_depth_m.shape
    if not (0 <= u < w and 0 <= v < h) or patch.normal @ patch.center >= 0:
        return False
    return abs(float(true_depth_m[v, u]) - patch.center[2]) < 0.015


SENSOR_TO_LAB = np.array(
    [[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)  # the force sensor, pitched 90 deg
EXPOSURE_S = 0.008  # a frame's exposure, over which motion blur samples the motion


@dataclass
class RenderedFrames:
    """What the camera frames of a session showed: the labelled frame (the first showing
    every marker) and its pixels, every frame's true pixels (n_frames, n_markers, 2) and
    visibility (n_frames, n_markers), the marker names."""

    label_frame: int = 0
    labels: dict[str, list[float]] = field(default_factory=dict)
    pixels: list[np.ndarray] = field(default_factory=list)
    visibility: list[np.ndarray] = field(default_factory=list)
    names: tuple[str, ...] = ()


class SessionWriter:
    """One synthetic session (module docstring), written in steps: the sensor streams, the
    camera frames with their truth, the trials, the set-up files, `session.json`. The
    random draws keep one order (the subject's skin axes, dropped frames, EMG, the static
    trial, the calibration motion, MVC trials, the caliper), so a seed gives the same session."""

    def __init__(self, out_dir: Path, settings: SessionSettings, progress: bool = True) -> None:
        self.out_dir = Path(out_dir)
        if (self.out_dir / "session").exists():
            raise SimulationError(
                f"{self.out_dir / 'session'} exists; choose another --out or remove it"
            )
        self.settings, self.progress = settings, progress
        self.rng = np.random.default_rng(settings.seed)
        self.model = BiomechModel.default(
            ModelOptions(side="right", scales=settings.subject_scales)
        )
        self.motion = self._motion()
        self.hand = HandForce.at_marker(self.model, HAND_GRIP_MARKER, SENSOR_TO_LAB)
        self.cam_to_lab = camera_to_lab(settings)
        self.lab_to_cam = np.linalg.inv(self.cam_to_lab)
        self.intrinsics = d455_color_intrinsics()
        self.effects = EFFECT_PRESETS[settings.preset]
        self.camera = SyntheticCamera(self.intrinsics, self.effects, seed=settings.seed)
        self.emg_settings = EmgSettings()
        self.channels = tuple(RECORDED_MUSCLES)
        self.center = np.asarray(settings.cycling.crank_center_m) if self.motion.has_crank else None
        axes = self.rng.normal(size=(len(RGBD_MARKERS), 3))
        self.sta_axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        n_frames = round(settings.duration_s * CAMERA_RATE_HZ)
        drops = self.rng.random(n_frames) < settings.frame_drop_rate
        self.dropped = set(np.nonzero(drops)[0].tolist()) - {0}
        self.frame_times = np.arange(n_frames) / CAMERA_RATE_HZ

    def write(self) -> dict:
        """Every file of the session; the session.json content."""
        from rgbd_camera.recording import BagRecorder

        self.out_dir.mkdir(parents=True, exist_ok=True)
        bag = BagRecorder(self.out_dir / "session", compress=self.settings.compress)
        self.backend = conv.RosbagsBackend(bag.typestore)
        names = [
            *SESSION_INPUTS,
            GROUND_TRUTH_MARKERS,
            GROUND_TRUTH_JOINT_STATES,
            GROUND_TRUTH_KINEMATICS,
            GROUND_TRUTH_JOINT_TORQUES,
        ]
        if self.settings.camera_topics:
            names += [COLOR_IMAGE, COLOR_INFO, DEPTH_IMAGE]
        for name in names:  # as a root graph's bag names them
            bag.add_topic(in_root(name), TYPES[name])
        # sensor streams first (known in advance; bag readers sort by time)
        emg = self._write_sensor_streams(bag)
        frames = self._write_camera_frames(bag)
        bag.close()
        self._write_trials(emg, frames)
        self._write_set_up_files(frames)
        return self._write_info(frames)

    def _motion(self) -> Motion:
        """The cycling motion, or the recorded one of `motion_c3d` (long enough)."""
        s = self.settings
        if s.motion_c3d is None:
            return cycling_motion(self.model, s.cycling)
        motion = recorded_motion(self.model, str(s.motion_c3d), s.cycling.cadence_rpm)
        if motion.duration_s < s.duration_s:
            raise SimulationError(
                f"{s.motion_c3d} lasts {motion.duration_s:.2f} s; --duration"
                f" asks for {s.duration_s} s"
            )
        return motion

    def _write_sensor_streams(self, bag: object) -> np.ndarray:
        """The force sensor at 100 Hz and the EMG in blocks; the EMG (channels, samples)."""
        s, b = self.settings, self.backend
        wrench_times = np.arange(int(s.duration_s * WRENCH_RATE_HZ)) / WRENCH_RATE_HZ
        for t_s, force in zip(wrench_times, self.motion.hand_force(wrench_times), strict=True):
            stamp = START_NS + round(t_s * 1e9)
            reading = Wrench(stamp, self.hand.sensor_reading(force), np.zeros(3), "pedal_sensor")
            bag.write_message(in_root(WRENCH), conv.wrench_to_msg(reading, b), stamp)
        rate = self.emg_settings.rate_hz
        n_emg = int(s.duration_s * rate)
        times = np.arange(n_emg) / rate
        activation = activation_pattern(self.motion.crank_angle(times), s.cycling.power_w)
        emg = synthesize_emg(activation, self.emg_settings, self.rng)
        for start in range(0, n_emg - EMG_BLOCK + 1, EMG_BLOCK):
            stamp = START_NS + round(start / rate * 1e9)
            block = EmgBlock(stamp, rate, self.channels, emg[:, start : start + EMG_BLOCK])
            bag.write_message(in_root(EMG_RAW), conv.emg_to_msg(block, b), stamp)
        return emg

    def _write_camera_frames(self, bag: object) -> RenderedFrames:
        """Every camera frame (but the dropped ones) and its truth."""
        from tqdm import tqdm

        q, qdot, qddot = self.motion.state(self.frame_times)
        force_hand = self.motion.hand_force(self.frame_times)
        torques = ground_truth_torques(self.model, self.hand, q, qdot, qddot, force_hand)
        rendered = RenderedFrames()
        for i in tqdm(
            range(len(self.frame_times)),
            disable=not self.progress,
            unit="frame",
            desc="render",
            mininterval=2.0,
        ):
            stamp = START_NS + round(self.frame_times[i] * 1e9)
            color, depth, patches = self._render(self.frame_times[i])
            centers = np.array([p.center for p in patches])
            pixels = project_points(centers, self.intrinsics)
            seen = np.array(
                [
                    _marker_visible(p, px, self.camera.true_depth_m)
                    for p, px in zip(patches, pixels, strict=True)
                ]
            )
            rendered.names = tuple(p.name for p in patches)
            rendered.pixels.append(pixels)
            rendered.visibility.append(seen)
            if not rendered.labels and (seen.all() or i == len(self.frame_times) - 1):
                rendered.label_frame = i  # the first frame showing every marker
                rendered.labels = {
                    n: [round(float(u), 2), round(float(v), 2)]
                    for n, (u, v) in zip(rendered.names, pixels, strict=True)
                }
            status = np.where(seen, MARKER_DETECTED, MARKER_LOST).astype(np.uint8)
            truth = LabelledMarkers(
                stamp, i, rendered.names, pixels, centers, status, np.ones(len(patches), np.float32)
            )
            self._write_truth(bag, truth, q[i], qdot[i], qddot[i], torques[i])
            if i not in self.dropped:
                self._write_frame(bag, RgbdFrame(stamp, i, color, depth, 0.001, self.intrinsics))
        return rendered

    def _render(self, t_s: float) -> tuple[np.ndarray, np.ndarray, list[MarkerPatch]]:
        """Color, depth and the marker patches (at mid-exposure) of the frame at `t_s`,
        motion-blurred over the exposure by the preset's samples."""
        blur = self.effects.motion_blur_samples
        offsets = np.linspace(-EXPOSURE_S / 2, EXPOSURE_S / 2, blur) if blur > 1 else [0.0]
        scenes = []
        for dt in offsets:
            t = np.array([t_s + dt])
            pose = self.motion.state(t)[0][0]
            skin = soft_tissue(self.settings, self.motion.crank_angle(t)[0], self.sta_axes)
            capsules, patches, _ = body_scene(
                self.model, pose, self.lab_to_cam, self.center, self.motion.hand_target(t)[0], skin
            )
            scenes.append((capsules, patches))
        color, depth = self.camera.render(scenes, t_s)
        return color, depth, scenes[len(scenes) // 2][1]

    def _write_truth(
        self,
        bag: object,
        truth: LabelledMarkers,
        q: np.ndarray,
        qdot: np.ndarray,
        qddot: np.ndarray,
        torques: np.ndarray,
    ) -> None:
        """One frame's true markers, joint states, kinematics and torques (lab frame)."""
        stamp, i, dofs, b = truth.stamp_ns, truth.frame_number, self.model.names.dofs, self.backend
        zeros = np.zeros(self.model.nq)
        bag.write_message(in_root(GROUND_TRUTH_MARKERS), conv.markers_to_msg(truth, b), stamp)
        bag.write_message(
            in_root(GROUND_TRUTH_JOINT_STATES),
            conv.joint_state_to_msg(JointSample(stamp, dofs, q, qdot, torques, "lab"), b),
            stamp,
        )
        bag.write_message(
            in_root(GROUND_TRUTH_KINEMATICS),
            conv.kinematics_to_msg(KinematicsSample(stamp, i, dofs, q, qdot, qddot, "lab"), b),
            stamp,
        )
        bag.write_message(
            in_root(GROUND_TRUTH_JOINT_TORQUES),
            conv.torques_to_msg(TorqueSample(stamp, i, dofs, torques, zeros, "lab"), b),
            stamp,
        )

    def _write_frame(self, bag: object, frame: RgbdFrame) -> None:
        """One camera frame on camera/rgbd and, with `camera_topics`, realsense2_camera's."""
        stamp, b = frame.stamp_ns, self.backend
        bag.write_message(in_root(RGBD), conv.rgbd_to_msg(frame, b), stamp)
        if not self.settings.camera_topics:
            return
        fid = "camera_color_optical_frame"
        bag.write_message(
            in_root(COLOR_IMAGE),
            conv.image_to_msg(frame.color, "bgr8", b, stamp_ns=stamp, frame_id=fid),
            stamp,
        )
        bag.write_message(
            in_root(COLOR_INFO),
            conv.camera_info_to_msg(self.intrinsics, b, stamp_ns=stamp, frame_id=fid),
            stamp,
        )
        bag.write_message(
            in_root(DEPTH_IMAGE),
            conv.image_to_msg(frame.depth, "16UC1", b, stamp_ns=stamp, frame_id=fid),
            stamp,
        )

    def _write_trials(self, emg: np.ndarray, frames: RenderedFrames) -> None:
        """The RGBD static trial, the reference, static and MVC C3D trials."""
        times = self.frame_times[frames.label_frame : frames.label_frame + 1]
        handle = self.motion.hand_target(times)[0]
        _write_static_rgbd(
            self.out_dir,
            self.camera,
            self.motion.state(times)[0][0],
            lambda qs: body_scene(self.model, qs, self.lab_to_cam, self.center, handle),
            frames.labels,
            self.settings.duration_s,
        )
        self._write_calibration_rgbd(frames)
        _write_reference_c3d(
            self.out_dir / "reference.c3d",
            self.model,
            self.motion,
            self.settings,
            emg,
            self.hand,
            self.sta_axes,
        )
        _write_static_c3d(self.out_dir / "static.c3d", self.model, self.rng)
        for k in (1, 2):
            sprint = np.clip(
                0.8 + 0.2 * np.abs(np.sin(np.arange(5 * 2160) / 2160 * np.pi * 2)), 0, 1
            )
            trial = synthesize_emg(np.tile(sprint, (8, 1)), self.emg_settings, self.rng)
            _write_analog_c3d(
                self.out_dir / f"mvc_{k}.c3d", self.channels, trial, self.emg_settings.rate_hz
            )

    def _write_calibration_rgbd(self, frames: RenderedFrames) -> None:
        """`calibration_rgbd/` (module docstring) and `calibration_labels.yaml`."""
        from rgbd_camera.recording import BagRecorder

        times = self.frame_times[frames.label_frame : frames.label_frame + CALIBRATION_FRAMES]
        bag = BagRecorder(self.out_dir / "calibration_rgbd")
        backend = conv.RosbagsBackend(bag.typestore)
        bag.add_topic(in_root(RGBD), TYPES[RGBD])
        start = START_NS - round(30e9)  # recorded half a minute before the session
        for i, t_s in enumerate(times):
            stamp = start + round(i * 1e9 / CAMERA_RATE_HZ)
            color, depth, _ = self._render(t_s)
            frame = RgbdFrame(stamp, i, color, depth, 0.001, self.intrinsics)
            bag.write_message(in_root(RGBD), conv.rgbd_to_msg(frame, backend), stamp)
        bag.close()
        (self.out_dir / "calibration_labels.yaml").write_text(
            yaml.safe_dump({"frame_number": 0, "markers": frames.labels}, sort_keys=False),
            encoding="utf-8",
        )

    def _write_set_up_files(self, frames: RenderedFrames) -> None:
        """labels.yaml, tracker.yaml, mapping.yaml and mapping_redundant.yaml."""

        def dump(name: str, content: dict) -> None:
            (self.out_dir / name).write_text(
                yaml.safe_dump(content, sort_keys=False), encoding="utf-8"
            )

        dump("labels.yaml", {"frame_number": frames.label_frame, "markers": frames.labels})
        dump("tracker.yaml", _tracker_config(frames.names, np.array(frames.pixels)))
        mapping = {
            "model": "default",
            "model_options": {"side": "right"},
            "markers": {m.name: m.name for m in RGBD_MARKERS},
            "emg": dict(RECORDED_MUSCLES),
            "mvc_v": {c: float(self.emg_settings.mvc_v[c]) for c in self.channels},
            "force_sensor": {
                "marker": HAND_GRIP_MARKER,
                "sensor_to_lab": SENSOR_TO_LAB.tolist(),
                "measures": "hand_on_sensor",
            },
            "camera_to_lab": self.cam_to_lab.tolist(),
        }
        dump("mapping.yaml", mapping)
        dump(
            "mapping_redundant.yaml",
            {
                **mapping,
                "model_options": {"side": "right", "technical_reference_markers": True},
                "markers": {m.name: m.name for m in RGBD_MARKERS + REFERENCE_MARKERS},
            },
        )

    def _write_info(self, frames: RenderedFrames) -> dict:
        """session.json: time base, transforms, intrinsics, settings, MVC values, the true
        segment scales, a caliper C7 - manubrium distance, each marker's visible share."""
        s, model = self.settings, self.model
        positions = dict(zip(model.names.markers, model.markers(np.zeros(model.nq)), strict=True))
        caliper = float(
            np.linalg.norm(positions["C7"] - positions["ster"]) + self.rng.normal(0, 0.001)
        )
        visibility = np.array(frames.visibility)
        info = {
            "start_ns": START_NS,
            "camera_rate_hz": CAMERA_RATE_HZ,
            "reference_rate_hz": REFERENCE_RATE_HZ,
            "frames": len(self.frame_times),
            "dropped_frames": sorted(self.dropped),
            "camera_to_lab": self.cam_to_lab.tolist(),
            "sensor_to_lab": SENSOR_TO_LAB.tolist(),
            "intrinsics": asdict(self.intrinsics),
            "depth_scale_m": 0.001,
            "preset": s.preset,
            "effects": asdict(self.effects),
            "seed": s.seed,
            "cadence_rpm": s.cycling.cadence_rpm,
            "power_w": s.cycling.power_w,
            "mvc_v": {c: float(self.emg_settings.mvc_v[c]) for c in self.channels},
            "subject_scales": asdict(s.subject_scales),
            "caliper_c7_manubrium_m": round(caliper, 4),
            "marker_visibility": {
                n: float(visibility[:, j].mean()) for j, n in enumerate(frames.names)
            },
        }
        (self.out_dir / "session.json").write_text(
            json.dumps(info, indent=2) + "\n", encoding="utf-8"
        )
        return info


def write_session(out_dir: Path, settings: SessionSettings, progress: bool = True) -> dict:
    """Synthesize and write every file of a session (`SessionWriter`); returns the
    session.json content."""
    return SessionWriter(out_dir, settings, progress).write()


def read_tracking_inputs(out_dir: Path) -> tuple[list[RgbdFrame], dict[int, LabelledMarkers]]:
    """The camera frames of a written session (`out_dir/session`, in order) and its true
    markers by camera frame number: what a tracker is run and judged on."""
    from rosbags.highlevel import AnyReader

    from rgbd_camera.typestore import rgbd_typestore

    frames, truth = [], {}
    with AnyReader([Path(out_dir) / "session"], default_typestore=rgbd_typestore()) as reader:
        wanted = (in_root(RGBD), in_root(GROUND_TRUTH_MARKERS))
        connections = [c for c in reader.connections if c.topic in wanted]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            if connection.topic == wanted[0]:
                frames.append(conv.rgbd_from_msg(msg, copy=True))
            else:
                markers = conv.markers_from_msg(msg)
                truth[markers.frame_number] = markers
    return frames, truth


STATIC_RGBD_FRAMES = 30
CALIBRATION_FRAMES = round(CAMERA_RATE_HZ)  # 1 s: one crank cycle at the default 60 RPM


def _write_static_rgbd(
    out_dir: Path,
    camera: SyntheticCamera,
    q: np.ndarray,
    scene: object,
    labels: dict[str, list[float]],
    t0_s: float,
) -> None:
    """`static_rgbd/` (the subject holding pose q, camera noise per frame) and its labels."""
    from rgbd_camera.recording import BagRecorder

    bag = BagRecorder(out_dir / "static_rgbd")
    backend = conv.RosbagsBackend(bag.typestore)
    capsules, patches, _ = scene(q)
    bag.add_topic(in_root(RGBD), TYPES[RGBD])
    start = START_NS - round(60e9)  # recorded a minute before the session
    for i in range(STATIC_RGBD_FRAMES):
        stamp = start + round(i * 1e9 / CAMERA_RATE_HZ)
        color, depth = camera.render([(capsules, patches)], t0_s + 1.0 + i / CAMERA_RATE_HZ)
        frame = RgbdFrame(stamp, i, color, depth, 0.001, camera.intrinsics)
        bag.write_message(in_root(RGBD), conv.rgbd_to_msg(frame, backend), stamp)
    bag.close()
    (out_dir / "static_labels.yaml").write_text(
        yaml.safe_dump({"frame_number": 0, "markers": labels}, sort_keys=False), encoding="utf-8"
    )


def _tracker_config(names: tuple[str, ...], pixels: np.ndarray) -> dict:
    """Areas around where each marker group moves during the session (what a user draws
    after watching the motion), with filter settings for these images.

    pixels: (n_frames, n_markers, 2) true pixel positions.
    """
    areas = []
    for name, members in AREAS.items():
        columns = [names.index(m) for m in members]
        points = pixels[:, columns].reshape(-1, 2)
        margin = 25.0
        x0, y0 = (points.min(axis=0) - margin).tolist()
        x1, y1 = (points.max(axis=0) + margin).tolist()
        areas.append(
            {
                "name": name,
                "rect_px": [max(0, int(x0)), max(0, int(y0)), min(847, int(x1)), min(479, int(y1))],
                "markers": list(members),
                # tuned on these images: skin reaches grey ~190, markers ~235-255;
                # CLAHE would lift the skin above the threshold
                "filters": {
                    "threshold": [215, 255],
                    "blob_area_px": [3, 200],
                    "circularity": 0.1,
                    "convexity": 0.1,
                    "depth_range_m": [0.3, 1.6],
                    "clahe_clip": 0.0,
                    "clahe_tile": 4,
                    "blur_kernel_px": 0,
                },
            }
        )
    return {
        "areas": areas,
        "gating_radius_px": 10.0,
        "rigid_groups": [list(g) for g in RIGID_GROUPS],
        "rigid_tolerance_m": 0.02,
    }


def _write_reference_c3d(
    path: Path,
    model: BiomechModel,
    motion: Motion,
    settings: SessionSettings,
    emg: np.ndarray,
    hand: HandForce,
    sta_axes: np.ndarray,
) -> None:
    """Markers at 120 Hz (the white squares' centres, skin motion included) + analogs."""
    n = round(settings.duration_s * REFERENCE_RATE_HZ)
    times = np.arange(n) / REFERENCE_RATE_HZ
    q = motion.state(times)[0]
    names = list(model.names.markers)
    points = np.array([model.markers(qi) for qi in q])
    rgbd = [names.index(m.name) for m in RGBD_MARKERS]
    for i, theta in enumerate(motion.crank_angle(times)):
        skin = soft_tissue(settings, theta, sta_axes)
        if skin is not None:
            points[i, rgbd] += skin
    per_frame = int(2160 / REFERENCE_RATE_HZ)
    emg = emg[:, : n * per_frame]
    analog_t = np.arange(emg.shape[1]) / 2160.0
    reading = np.array([hand.sensor_reading(f) for f in motion.hand_force(analog_t)]).T
    analogs = np.vstack([emg, reading])
    write_c3d_file(
        path, names, points, REFERENCE_RATE_HZ, (*RECORDED_MUSCLES, "Fx", "Fy", "Fz"), analogs
    )


def _write_static_c3d(path: Path, model: BiomechModel, rng: np.random.Generator) -> None:
    q = np.zeros(model.nq)
    q[model.names.dofs.index("ulna_RotZ")] = 0.2
    names = list(model.names.markers)
    points = model.markers(q)[None] + rng.normal(0.0, 0.0005, (240, len(names), 3))
    write_c3d_file(path, names, points, REFERENCE_RATE_HZ)


def _write_analog_c3d(path: Path, channels: tuple[str, ...], emg: np.ndarray, rate: float) -> None:
    write_c3d_file(
        path,
        ["none"],
        np.zeros((emg.shape[1] // 18, 1, 3)),
        rate / 18,
        channels,
        emg[:, : (emg.shape[1] // 18) * 18],
        rate,
    )
