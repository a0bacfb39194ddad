"""The validation's figures as frozen dataclasses; `as_dict()` is their metrics.json form.

Markers in mm (camera frame: x, y image plane, z depth), angles in deg, torques in N m,
forces in N, times in ms; a figure without data is NaN (an empty section `{}`).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from biomech_pipeline.c3d import read_c3d_file
from biomech_pipeline.validation.agreement import (
    ValidationError,
    apply,
    apply_inverse,
    bland_altman,
    distribution,
    fill_frame_gaps,
    resample,
    rigid_registration,
    rmse,
    time_offset,
)
from biomech_pipeline.validation.reading import QUANTITIES, RunData, Series, session_info

MAX_FILLED_GAP = 3  # camera frames interpolated at most (50 ms at 60 Hz)
TIMING_STAGES = {  # metrics.json's timing_ms key: the node's timing stage
    "tracking_2d": "tracker.total",
    "correction_3d": "tracker.model_3d",
    "ik": "biomech.ik",
    "id": "biomech.id",
    "so": "biomech.so",
}


def _plain(value: object) -> object:
    """JSON-ready: records as their dicts, containers element by element."""
    if hasattr(value, "as_dict"):
        return value.as_dict()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


class _Record:
    """`as_dict()`: the fields in their order, those marked `json=False` left out."""

    def as_dict(self) -> dict:
        return {
            f.name: _plain(getattr(self, f.name))
            for f in fields(self)
            if f.metadata.get("json", True)
        }


KEPT_OUT = {"json": False}  # field metadata: not in metrics.json (rows for a CSV, arrays)


@dataclass(frozen=True)
class Recovery(_Record):
    """Frames from a marker's reappearance to its first correct detection (median, p95,
    max); an occlusion that ends before the marker is found counts as unrecovered."""

    episodes: int
    median: float
    p95: float
    max: int
    unrecovered: int


@dataclass(frozen=True)
class MarkerTruth(_Record):
    """Tracked markers vs the ground truth (synthetic sessions), visible markers only."""

    marker_rmse_3d_mm: dict[str, float]  # all, image_plane, depth, without_swaps
    pixel_error_px: dict[str, float]
    bland_altman_mm: dict[str, dict[str, float]]  # per camera axis
    label_swaps: int
    availability: dict[str, float]  # per marker: detected correctly / visible
    recovery_frames: Recovery
    rows: tuple[dict, ...] = field(default=(), metadata=KEPT_OUT)  # markers.csv


@dataclass(frozen=True)
class ReferenceComparison(_Record):
    """RGBD markers vs the reference C3D, after registration, in the camera frame."""

    markers: tuple[str, ...]
    time_offset_s: float
    registration_frames: int
    registration_residual_mm: float
    rmse_mm: dict[str, float]  # all, image_plane, depth
    bland_altman_mm: dict[str, dict[str, float]]
    rmse_by_depth_mm: dict[str, float]
    errors_m: np.ndarray = field(
        default=None, metadata=KEPT_OUT
    )  # (n_ref, n_markers, 3) RGBD - reference


@dataclass(frozen=True)
class JointTruth(_Record):
    """Joint angles and torques vs the ground truth, start-up left out."""

    frames_compared: int
    joint_angle_rmsd_deg: float
    joint_torque_rmsd_nm: float
    joint_angle_bland_altman_deg: dict[str, float]
    rows: tuple[dict, ...] = field(default=(), metadata=KEPT_OUT)  # joints.csv


@dataclass(frozen=True)
class Comparison(_Record):
    """One quantity of two runs: RMSD over every sample and column, rmsd_sd the SD of the
    per-column RMSDs (the paper's SD), Bland-Altman of the pooled differences."""

    quantity: str
    unit: str
    rmsd: float
    rmsd_sd: float
    bias: float
    sd: float
    loa_lower: float
    loa_upper: float
    n: int
    frames: int


@dataclass(frozen=True)
class MethodComparison(_Record):
    """Every pair of runs, and each run against the ground truth: {name: {quantity: ...}}."""

    pairs: dict[str, dict[str, Comparison]]
    vs_ground_truth: dict[str, dict[str, Comparison]]


@dataclass(frozen=True)
class FrameCounts:
    """Frames after labelling (in), with markers (tracked), with muscle forces (processed)."""

    frames_in: int
    tracked: int
    processed: int

    def as_dict(self) -> dict[str, int]:
        return {
            "in": self.frames_in,
            "tracked": self.tracked,
            "processed": self.processed,
            "dropped": self.frames_in - self.tracked,
        }


@dataclass(frozen=True)
class Metrics:
    """Everything a validation reports (metrics.json: ARCHITECTURE.md §6 keys)."""

    frames: FrameCounts
    markers_vs_ground_truth: MarkerTruth | None
    markers_vs_reference: ReferenceComparison
    joints_vs_ground_truth: JointTruth | None
    method_comparison: MethodComparison
    scaling_factors: dict
    ik_of_runs: dict[str, dict]
    stage_timing_ms: dict[str, dict[str, float]]
    latency_ms: dict[str, dict[str, float]] | None  # None: the run was not stamped live

    @property
    def timing_ms(self) -> dict[str, dict[str, float]]:
        """The paper's stages (2D tracking, 3D correction, IK, ID, SO)."""
        return {k: self.stage_timing_ms.get(v, distribution([])) for k, v in TIMING_STAGES.items()}

    def as_dict(self, paper: dict) -> dict:
        """metrics.json's content, with the paper's figures (`report.paper_table()`)."""
        return {
            "frames": self.frames.as_dict(),
            "markers_vs_ground_truth": _plain(self.markers_vs_ground_truth or {}),
            "markers_vs_reference": self.markers_vs_reference.as_dict(),
            "joints_vs_ground_truth": _plain(self.joints_vs_ground_truth or {}),
            "method_comparison": self.method_comparison.as_dict(),
            "scaling_factors": self.scaling_factors,
            "ik_of_runs": self.ik_of_runs,
            "timing_ms": self.timing_ms,
            "stage_timing_ms": self.stage_timing_ms,
            "latency_ms": self.latency_ms,
            "paper": paper,
        }


def _is_itself(truth: object, order: list[int], pixel: np.ndarray, i: int) -> bool:
    """Whether the visible true marker nearest to a tracked marker's pixel is marker i
    (truth markers in the tracked order); a hidden marker has no blob to be mistaken for."""
    distances = np.linalg.norm(truth.pixels[order] - pixel, axis=1)
    return int(np.argmin(np.where(truth.status[order] == 1, distances, np.inf))) == i


def _rmse_3d_mm(errors: np.ndarray) -> float:
    """RMS of the 3D error vectors (m), in mm; NaN without any."""
    if not errors.size:
        return float("nan")
    return 1000 * float(np.sqrt(np.mean(np.sum(errors**2, axis=1))))


def marker_truth_metrics(run: RunData) -> MarkerTruth | None:
    """Tracked markers vs the ground truth. The 3D RMSE counts every DETECTED position
    against its own marker's truth, swapped labels included (`all`, and its image-plane and
    depth parts); `without_swaps` leaves out the positions whose pixel sits nearest another
    visible marker (counted: `label_swaps`). None without a ground truth."""
    errors, clean, per_marker, swaps, pixel_errors = [], [], {}, 0, []
    for number, (_, markers) in sorted(run.markers.items()):
        truth = run.truth_markers.get(number)
        if truth is None:
            continue
        order = [truth.names.index(n) for n in markers.names]
        for i, name in enumerate(markers.names):
            if truth.status[order[i]] != 1:
                continue
            entry = per_marker.setdefault(name, {"seen": 0, "found": 0, "errors": []})
            entry["seen"] += 1
            if markers.status[i] != 1:
                continue
            error = markers.positions_m[i] - truth.positions_m[order[i]]
            measured = np.isfinite(error).all()
            if measured:
                entry["errors"].append(error)
                errors.append(error)
            if not _is_itself(truth, order, markers.pixels[i], i):
                swaps += 1
                continue
            entry["found"] += 1
            pixel_errors.append(float(np.linalg.norm(truth.pixels[order[i]] - markers.pixels[i])))
            if measured:
                clean.append(error)
    if not errors:
        return None
    e = np.array(errors)
    rows = tuple(
        {
            "marker": name,
            "availability": entry["found"] / max(entry["seen"], 1),
            "rmse_3d_mm": _rmse_3d_mm(np.array(entry["errors"]).reshape(-1, 3)),
        }
        for name, entry in per_marker.items()
    )
    return MarkerTruth(
        marker_rmse_3d_mm={
            "all": _rmse_3d_mm(e),
            "image_plane": 1000 * float(np.sqrt(np.mean(np.sum(e[:, :2] ** 2, axis=1)))),
            "depth": 1000 * float(np.sqrt(np.mean(e[:, 2] ** 2))),
            "without_swaps": _rmse_3d_mm(np.array(clean).reshape(-1, 3)),
        },
        pixel_error_px=distribution(pixel_errors),
        bland_altman_mm={
            axis: bland_altman(e[:, k], np.zeros(len(e))).as_dict(1000)
            for k, axis in enumerate("xyz")
        },
        label_swaps=swaps,
        availability={r["marker"]: r["availability"] for r in rows},
        recovery_frames=recovery_frames(run),
        rows=rows,
    )


def recovery_frames(run: RunData) -> Recovery:
    """Frames from a marker's reappearance (ground truth: hidden, then visible again) to
    its first correct detection (DETECTED, nearest visible true marker); an occlusion that
    ends before the marker is found again counts as unrecovered."""
    pending: dict[str, int] = {}
    was_visible: dict[str, bool] = {}
    recoveries: list[int] = []
    unrecovered = 0
    for number, (_, markers) in sorted(run.markers.items()):
        truth = run.truth_markers.get(number)
        if truth is None:
            continue
        order = [truth.names.index(n) for n in markers.names]
        visible_truth = truth.status[order] == 1
        for i, name in enumerate(markers.names):
            visible = bool(visible_truth[i])
            if visible and was_visible.get(name) is False:
                pending[name] = number  # back in view
            if not visible and name in pending:
                del pending[name]
                unrecovered += 1
            was_visible[name] = visible
            back = name in pending and markers.status[i] == 1
            if back and _is_itself(truth, order, markers.pixels[i], i):
                recoveries.append(number - pending.pop(name))
    values = np.array(recoveries, dtype=np.float64)
    return Recovery(
        episodes=len(recoveries) + unrecovered + len(pending),
        median=float(np.median(values)) if values.size else float("nan"),
        p95=float(np.percentile(values, 95)) if values.size else float("nan"),
        max=int(values.max()) if values.size else 0,
        unrecovered=unrecovered + len(pending),
    )


def reference_comparison(
    run: RunData, session: Path, frames: int, offset: str
) -> ReferenceComparison:
    """RGBD markers vs the reference C3D: gaps of up to MAX_FILLED_GAP frames filled,
    resampled to the reference rate, aligned by the trigger (or `offset="auto"`: by
    cross-correlation), registered on the first `frames` synchronized frames."""
    c3d = read_c3d_file(session / "reference.c3d")
    labels, reference, rate = c3d.labels, c3d.points_m, c3d.rate_hz
    names = next(iter(run.markers.values()))[1].names
    common = [n for n in names if n in labels]
    if len(common) < 3:
        raise ValidationError(f"the reference has {len(common)} of the RGBD markers")
    numbers = np.array(sorted(run.markers))
    positions = np.array(
        [
            np.where(
                (run.markers[n][1].status == 1)[:, None], run.markers[n][1].positions_m, np.nan
            )
            for n in numbers
        ]
    )
    index = [names.index(n) for n in common]
    # dropped frames and short detection gaps only: a wrist hidden for 0.3 s is not a line
    full, filled = fill_frame_gaps(numbers, positions[:, index], max_gap=MAX_FILLED_GAP)
    rgbd_t = run.stamps_s(full, int(session_info(session)["start_ns"]))
    ref_t = np.arange(reference.shape[0]) / rate
    rgbd_at_ref = resample(rgbd_t, filled, ref_t)  # (n_ref, n_common, 3), camera frame
    ref_points = reference[:, [labels.index(n) for n in common]]
    lag = 0.0
    if offset == "auto":  # align by cross-correlation of the distance between two markers
        span_rgbd = np.linalg.norm(rgbd_at_ref[:, -1] - rgbd_at_ref[:, 0], axis=1)
        span_ref = np.linalg.norm(ref_points[:, -1] - ref_points[:, 0], axis=1)
        lag = time_offset(span_ref, span_rgbd, rate, max_lag_s=0.5)
        rgbd_at_ref = resample(rgbd_t + lag, filled, ref_t)
    usable = np.isfinite(rgbd_at_ref).all(axis=2) & np.isfinite(ref_points).all(axis=2)
    synced = np.flatnonzero(usable.sum(axis=1) >= 6)[:frames]  # frames with 6+ common markers
    if synced.size == 0:
        raise ValidationError("no reference frame overlaps the RGBD run")
    rotation, translation = rigid_registration(rgbd_at_ref[synced], ref_points[synced])
    ref_in_camera = apply_inverse(rotation, translation, ref_points)
    residual = apply(rotation, translation, rgbd_at_ref[synced]) - ref_points[synced]
    error = rgbd_at_ref - ref_in_camera  # camera frame: x, y image plane, z depth
    depth = ref_in_camera[..., 2]
    bins = {}
    for low in np.arange(0.6, 1.6, 0.2):
        inside = (depth >= low) & (depth < low + 0.2) & np.isfinite(error).all(axis=-1)
        if inside.sum() > 10:
            bins[f"{low:.1f}-{low + 0.2:.1f} m"] = 1000 * rmse(
                np.linalg.norm(error[inside], axis=1), 0.0
            )
    return ReferenceComparison(
        markers=tuple(common),
        time_offset_s=lag,
        registration_frames=int(synced.size),
        registration_residual_mm=1000 * rmse(np.linalg.norm(residual, axis=-1), 0.0),
        rmse_mm={
            "all": 1000 * rmse(np.linalg.norm(error, axis=-1), 0.0),
            "image_plane": 1000 * rmse(np.linalg.norm(error[..., :2], axis=-1), 0.0),
            "depth": 1000 * rmse(error[..., 2], 0.0),
        },
        bland_altman_mm={
            axis: bland_altman(rgbd_at_ref[..., k], ref_in_camera[..., k]).as_dict(1000)
            for k, axis in enumerate("xyz")
        },
        rmse_by_depth_mm=bins,
        errors_m=error,
    )


def wrapped(q: np.ndarray, q_ref: np.ndarray, dofs: tuple[str, ...]) -> np.ndarray:
    """q with each rotation moved by whole turns to within pi of q_ref (translations kept)."""
    rotation = np.array(["Trans" not in d for d in dofs])
    turns = np.round((q - q_ref) / (2 * np.pi)) * 2 * np.pi
    return np.where(rotation, q - turns, q)


def joint_truth_metrics(run: RunData) -> JointTruth | None:
    """Joint angles (deg) and torques (N m) vs the ground truth, per DoF and pooled; None
    without a ground truth."""
    settle = run.settle_frame()
    numbers = [n for n in sorted(run.kinematics) if n in run.truth_kinematics and n >= settle]
    if not numbers:
        return None
    dofs = run.kinematics[numbers[0]].names
    q = np.array([run.kinematics[n].q for n in numbers])
    q_true = np.array([run.truth_kinematics[n].q for n in numbers])
    q = wrapped(q, q_true, dofs)  # an EKF angle may sit a whole turn away
    tau_numbers = [n for n in numbers if n in run.torques and n in run.truth_torques]
    tau = np.array([run.torques[n].effort for n in tau_numbers])
    tau_true = np.array([run.truth_torques[n].effort for n in tau_numbers])
    rows = tuple(
        {
            "dof": d,
            "angle_rmsd_deg": float(np.degrees(rmse(q[:, k], q_true[:, k]))),
            "torque_rmsd_nm": rmse(tau[:, k], tau_true[:, k]) if tau.size else float("nan"),
        }
        for k, d in enumerate(dofs)
    )
    return JointTruth(
        frames_compared=len(numbers),
        joint_angle_rmsd_deg=float(np.degrees(rmse(q, q_true))),
        joint_torque_rmsd_nm=rmse(tau, tau_true) if tau.size else float("nan"),
        joint_angle_bland_altman_deg=bland_altman(np.degrees(q), np.degrees(q_true)).as_dict(),
        rows=rows,
    )


def compare_series(a: Series, b: Series) -> dict[str, Comparison]:
    """a vs b for each quantity both have: b interpolated at a's times (overlap only)."""
    out = {}
    for key, (label, unit, scale) in QUANTITIES.items():
        if key not in a.quantities or key not in b.quantities:
            continue
        t, mine, names = a.quantities[key]
        tb, theirs, names_b = b.quantities[key]
        if names != names_b:
            raise ValidationError(f"{a.name} and {b.name} have different {label}: {names_b}")
        theirs = resample(tb, theirs, t)
        if key == "q":
            mine = wrapped(mine, theirs, names)
        usable = np.isfinite(theirs).all(axis=1) & np.isfinite(mine).all(axis=1)
        if usable.sum() < 2:
            continue
        x, y = mine[usable] * scale, theirs[usable] * scale
        per_column = np.sqrt(np.mean((x - y) ** 2, axis=0))
        agreement = bland_altman(x, y)
        out[key] = Comparison(
            quantity=label,
            unit=unit,
            rmsd=rmse(x, y),
            rmsd_sd=float(per_column.std()),
            bias=agreement.bias,
            sd=agreement.sd,
            loa_lower=agreement.lower,
            loa_upper=agreement.upper,
            n=agreement.n,
            frames=int(usable.sum()),
        )
    return out


def method_comparison(series: list[Series], truth: Series | None) -> MethodComparison:
    """Every pair of runs (paper Table 2: RGBD vs redundant, minimal vs redundant, RGBD vs
    minimal; the second of a pair interpolated at the first's times), and each run
    against the ground truth."""
    pairs = {}
    for i, a in enumerate(series):
        for b in series[i + 1 :]:
            pairs[f"{a.name} vs {b.name}"] = compare_series(a, b)
    versus_truth = {s.name: compare_series(s, truth) for s in series} if truth else {}
    return MethodComparison(pairs, versus_truth)


def latency(run: RunData) -> dict[str, dict[str, float]] | None:
    """Receive time minus camera stamp per output (ms); None when the stamps are not live
    (a replay keeps the session's stamps: any median outside 0..10 s)."""
    by_output = {k: distribution(v) for k, v in run.latency_ms.items()}
    live = all(0 < s["median"] < 10_000 for s in by_output.values() if s["n"])
    return by_output if live else None
