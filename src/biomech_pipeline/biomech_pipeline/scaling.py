"""Scale any bioMod to a subject from a static trial, as a YAML configuration declares.

Configuration (`ScalingConfig.load`; the default model's is `default_scaling.yaml`
beside this module, the present method):

    factors:                          # named factors, solved together
      thorax:
        pairs: [[xiph, ster], [xiph, clavsc]]   # model marker pairs measuring it
        scales: {thorax: xyz}                    # segment -> axes of its frame it scales
      thorax_depth:                   # factors on one axis multiply: thorax x = T * D
        pairs: [[C7, ster]]
        scales: {thorax: x}
      clavicle: {pairs: [[clavsc, clavac]], scales: {clavicle: xyz}, otherwise: thorax}
      hand: {value: 1.0, scales: {hand: xyz}}   # a fixed factor
    distances_m: {C7-ster: 0.152}     # caliper distances for pairs a trial lacks (m)
    mass: {rule: fixed}               # or {rule: volume, total_kg: 70.0}
    place_markers: false              # move the model's markers onto the static trial
    static_pose_deg: {humerus_RotX: 0.0}   # the pose expected in the static trial

Factors. A pair's subject distance is the median over the trial's frames of
its per-frame distance (frames missing a marker left out), so it depends
neither on the pose nor on the frame the markers are in, and a short dynamic
trial scales like a static one. The model's distance for factors f is the
pair's distance at q = 0 in the model scaled by f. Every factor with a
measured pair is solved at once by least squares on the relative distance
errors (one factor, one pair: the exact ratio). A factor without a measured
pair takes its `otherwise` factor's value (1 without one) and is reported as
not measured. Segments that no factor names keep their size.

Scaling (`scale_model`): a segment's per-axis factor (the product of the
factors on that axis) scales, in its frame, its markers, contacts, centre of
mass and the muscle origins, insertions and via points on it; its
origin offset, in its parent's frame, scales with the parent's factors. The
inertia scales as a mass distribution (second moments about the centre of
mass times the squared axis factors). Masses: `fixed` keeps every segment's
mass (the default model's masses are fractions of body mass, which a segment's
size does not change); `volume` makes each mass proportional to the original
times sx*sy*sz, renormalized to `total_kg` (default: the model's total).
Optimal fibre and tendon slack lengths keep their ratio to the musculotendon
length at q = 0 (OpenSim's Scale tool does the same; biobuddy writes them to
0.1 mm). Meshes are not written.

Placement (`place_markers`): the mean position of every measured marker over
the static frames; the scaled model's pose that fits them (least squares,
within the model's joint ranges, pulled towards `static_pose_deg` by 1 cm per
radian, with a Cauchy loss of 1 cm so that a badly placed marker does not pull the
pose; the root's rotations tried from every quarter turn); each measured
technical marker then moved, in its segment's frame, onto its mean. This
removes what a factor cannot: markers placed elsewhere on the subject than on
the model (soft tissue, a cluster mapped onto landmarks).

biobuddy (`BiomechanicalModelReal`) reads the bioMod and writes the scaled
one. Its own `ScaleTool` is not used: it needs every model marker in the
static trial, averages frames instead of distances (a moving trial then gives
wrong factors), takes square roots of off-diagonal inertia terms, and its
static pose has no joint ranges.

Markers of a trial: `(n_frames, n_markers, 3)` metres with their names
(model marker names); NaN marks missing samples.
"""

from __future__ import annotations

from copy import deepcopy
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from scipy.optimize import least_squares

from biomech_pipeline.kinematics import KinematicsError, fit_pose
from biomech_pipeline.model import BiomechModel
from rgbd_camera import atomic

DEFAULT_CONFIG = Path(__file__).with_name("default_scaling.yaml")
MASS_RULES = ("fixed", "volume")
# Placement's pull towards the declared static pose: metres of marker residual per radian.
STATIC_POSE_WEIGHT_M_PER_RAD = 0.01
# Static fit's robust (Cauchy) loss scale (m): a marker placed elsewhere on the subject than
# on the model (a cluster mapped onto landmarks) must not pull the static pose.
STATIC_FIT_SCALE_M = 0.01
AXES = "xyz"


class ScalingError(ValueError):
    """A configuration, model or trial that cannot scale (names, missing pairs)."""


@dataclass(frozen=True)
class Factor:
    """One scale factor: the marker pairs measuring it, the segment axes it scales
    (segment -> axis indices), a fixed value, or the factor it copies when unmeasured."""

    name: str
    pairs: tuple[tuple[str, str], ...]
    scales: dict[str, tuple[int, ...]]
    value: float | None = None
    otherwise: str | None = None


@dataclass(frozen=True)
class ScalingConfig:
    """A parsed scaling configuration (see the module docstring)."""

    factors: dict[str, Factor]
    distances_m: dict[tuple[str, str], float] = field(default_factory=dict)
    mass_rule: str = "fixed"
    total_mass_kg: float | None = None
    place_markers: bool = False
    static_pose_rad: dict[str, float] = field(default_factory=dict)
    source: Path | None = None

    @classmethod
    def load(cls, path: Path | str | None = None) -> ScalingConfig:
        """Read a configuration file (default: the default model's)."""
        path = Path(path) if path is not None else DEFAULT_CONFIG
        try:
            content = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as err:
            raise ScalingError(f"cannot read scaling configuration {path}: {err}") from err
        return cls.from_dict(content, source=path)

    @classmethod
    def from_dict(cls, content: Any, source: Path | None = None) -> ScalingConfig:
        """Build from parsed YAML; every key and value checked."""
        where = f"scaling configuration {source}" if source else "scaling configuration"
        if not isinstance(content, dict) or not isinstance(content.get("factors"), dict):
            raise ScalingError(f"{where}: expected a mapping with a `factors` mapping")
        known = {"factors", "distances_m", "mass", "place_markers", "static_pose_deg"}
        if set(content) - known:
            raise ScalingError(f"{where}: unknown keys {sorted(set(content) - known)}")
        factors = {str(n): _factor(str(n), e, where) for n, e in content["factors"].items()}
        for factor in factors.values():
            if factor.otherwise is not None and factor.otherwise not in factors:
                raise ScalingError(
                    f"{where}: factor {factor.name} falls back on unknown {factor.otherwise!r}"
                )
        _fallback_order(factors, where)
        distances = {}
        for key, value in (content.get("distances_m") or {}).items():
            pair = tuple(str(key).split("-"))
            if len(pair) != 2 or not float(value) > 0:
                raise ScalingError(f"{where}: distances_m entry {key}: {value}; expected A-B: m")
            distances[pair] = float(value)
        mass = content.get("mass") or {}
        rule = str(mass.get("rule", "fixed"))
        if rule not in MASS_RULES or set(mass) - {"rule", "total_kg"}:
            raise ScalingError(
                f"{where}: mass {mass}; expected rule {' or '.join(MASS_RULES)}"
                " and optionally total_kg"
            )
        total = mass.get("total_kg")
        if total is not None and not float(total) > 0:
            raise ScalingError(f"{where}: mass.total_kg = {total}; expected kg > 0")
        pose = {
            str(k): float(np.radians(float(v)))
            for k, v in (content.get("static_pose_deg") or {}).items()
        }
        return cls(
            factors,
            distances,
            rule,
            None if total is None else float(total),
            bool(content.get("place_markers", False)),
            pose,
            source,
        )

    def with_distance(self, pair: tuple[str, str], distance_m: float) -> ScalingConfig:
        """A copy with a caliper distance (m) added for `pair`."""
        return ScalingConfig(
            self.factors,
            {**self.distances_m, pair: float(distance_m)},
            self.mass_rule,
            self.total_mass_kg,
            self.place_markers,
            self.static_pose_rad,
            self.source,
        )


def _factor(name: str, entry: Any, where: str) -> Factor:
    if not isinstance(entry, dict) or not isinstance(entry.get("scales"), dict):
        raise ScalingError(f"{where}: factor {name} needs `scales: {{segment: axes}}`")
    if set(entry) - {"pairs", "scales", "value", "otherwise"}:
        raise ScalingError(f"{where}: factor {name}: unknown keys {sorted(set(entry))}")
    scales = {}
    for segment, axes in entry["scales"].items():
        axes = str(axes).lower()
        if not axes or set(axes) - set(AXES) or len(set(axes)) != len(axes):
            raise ScalingError(f"{where}: factor {name}: axes {axes!r} of {segment}; use x, y, z")
        scales[str(segment)] = tuple(AXES.index(a) for a in axes)
    pairs = []
    for pair in entry.get("pairs") or []:
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise ScalingError(f"{where}: factor {name}: pair {pair}; expected [marker, marker]")
        pairs.append((str(pair[0]), str(pair[1])))
    value = entry.get("value")
    if value is not None and not (0.2 < float(value) < 5.0):
        raise ScalingError(f"{where}: factor {name}: value {value}; expected a factor near 1")
    if value is None and not pairs and entry.get("otherwise") is None:
        raise ScalingError(f"{where}: factor {name} has no pairs, no value and no otherwise")
    otherwise = entry.get("otherwise")
    return Factor(
        name,
        tuple(pairs),
        scales,
        None if value is None else float(value),
        None if otherwise is None else str(otherwise),
    )


def _fallback_order(factors: dict[str, Factor], where: str) -> list[str]:
    """Factor names so that each comes after the factor it falls back on."""
    order: list[str] = []
    for name in factors:
        chain = [name]
        while factors[chain[-1]].otherwise is not None:
            chain.append(factors[chain[-1]].otherwise)
            if chain[-1] in chain[:-1]:
                raise ScalingError(f"{where}: factors fall back in a cycle: {' -> '.join(chain)}")
        order += [n for n in reversed(chain) if n not in order]
    return order


@dataclass(frozen=True)
class FactorResult:
    """Solved factors: value per factor, which were measured, each pair's subject and model
    distances (m), and the per-axis scale of every scaled segment."""

    factors: dict[str, float]
    measured: dict[str, bool]
    pairs: dict[str, dict[str, dict[str, float]]]
    segment_scales: dict[str, tuple[float, float, float]]


def pair_distances(
    markers_m: np.ndarray, names: list[str], pairs: list[tuple[str, str]]
) -> dict[tuple[str, str], float]:
    """Median over frames of each pair's distance (m); pairs never seen together left out."""
    markers = np.asarray(markers_m, dtype=np.float64)
    if markers.ndim != 3 or markers.shape[1:] != (len(names), 3):
        raise ScalingError(
            f"static trial has shape {markers.shape}; expected (n_frames, {len(names)}, 3)"
        )
    out = {}
    for a, b in pairs:
        if a in names and b in names:
            d = np.linalg.norm(markers[:, names.index(a)] - markers[:, names.index(b)], axis=1)
            d = d[np.isfinite(d)]
            if d.size:
                out[(a, b)] = float(np.median(d))
    return out


def read_model(path: Path | str) -> Any:
    """A bioMod file as a biobuddy `BiomechanicalModelReal`."""
    from biobuddy import BiomechanicalModelReal

    path = Path(path)
    if not path.is_file():
        raise ScalingError(f"model file {path} does not exist")
    try:
        return BiomechanicalModelReal().from_biomod(str(path))
    except Exception as err:  # biobuddy raises plain exceptions of several kinds
        raise ScalingError(f"biobuddy cannot read {path}: {err}") from err


class _ZeroPose:
    """Marker positions at q = 0 of a biobuddy model whose segment axes are scaled."""

    def __init__(self, model: Any) -> None:
        self.segments = list(model.segment_names)
        self.parent = {s: model.segments[s].parent_name for s in self.segments}
        self.local = {
            s: np.array(model.segments[s].segment_coordinate_system.scs.rt_matrix)
            for s in self.segments
        }
        self.marker_segment = {}
        self.marker_local = {}
        for s in self.segments:
            for marker in model.segments[s].markers:
                self.marker_segment[marker.name] = s
                self.marker_local[marker.name] = np.asarray(marker.position, float).ravel()[:3]

    def positions(self, scales: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
        """(n, 3) global positions of `names` with per-segment axis scales (3,)."""
        frames: dict[str, np.ndarray] = {}
        one = np.ones(3)
        for s in self.segments:
            local = self.local[s].copy()
            local[:3, 3] *= scales.get(self.parent[s], one)
            frames[s] = frames[self.parent[s]] @ local if self.parent[s] in frames else local
        out = []
        for name in names:
            s = self.marker_segment[name]
            out.append(
                frames[s][:3, :3] @ (self.marker_local[name] * scales.get(s, one))
                + frames[s][:3, 3]
            )
        return np.array(out)


def segment_scales(config: ScalingConfig, factors: dict[str, float]) -> dict[str, np.ndarray]:
    """Per-axis scale (3,) of each segment a factor names: the product of its factors."""
    out: dict[str, np.ndarray] = {}
    for name, factor in config.factors.items():
        for segment, axes in factor.scales.items():
            scale = out.setdefault(segment, np.ones(3))
            scale[list(axes)] *= factors[name]
    return out


def solve_factors(
    config: ScalingConfig, model: Any, static_markers_m: np.ndarray, marker_names: list[str]
) -> FactorResult:
    """Factors of a biobuddy model for a subject's trial (see the module docstring)."""
    names = list(marker_names)
    zero = _ZeroPose(model)
    segments = set(zero.segments)
    for factor in config.factors.values():
        unknown = sorted(set(factor.scales) - segments)
        if unknown:
            raise ScalingError(
                f"factor {factor.name} scales {unknown}, which are not model"
                f" segments; segments: {', '.join(zero.segments)}"
            )
        missing = sorted({m for p in factor.pairs for m in p} - set(zero.marker_segment))
        if missing:
            raise ScalingError(
                f"factor {factor.name}: {missing} are not model markers;"
                f" markers: {', '.join(zero.marker_segment)}"
            )
    wanted = [p for f in config.factors.values() for p in f.pairs]
    measured = pair_distances(static_markers_m, names, wanted)
    for pair, distance in config.distances_m.items():
        if pair in wanted and pair not in measured:
            measured[pair] = distance
    unknowns = [
        n
        for n, f in config.factors.items()
        if f.value is None and any(p in measured for p in f.pairs)
    ]
    if not unknowns:
        raise ScalingError(
            "no marker pair of the configuration is in the static trial; trial"
            f" markers: {', '.join(names)}"
        )
    pairs = [p for n in unknowns for p in config.factors[n].pairs if p in measured]
    targets = np.array([measured[p] for p in pairs])
    ends = [m for p in pairs for m in p]

    def values(log_factors: np.ndarray) -> dict[str, float]:
        out = dict(zip(unknowns, np.exp(log_factors), strict=True))
        for name in _fallback_order(config.factors, "configuration"):
            factor = config.factors[name]
            if name not in out:
                fallback = out.get(factor.otherwise, 1.0) if factor.otherwise else 1.0
                out[name] = factor.value if factor.value is not None else fallback
        return out

    def model_distances(log_factors: np.ndarray) -> np.ndarray:
        points = zero.positions(segment_scales(config, values(log_factors)), ends)
        return np.linalg.norm(points[0::2] - points[1::2], axis=1)

    fit = least_squares(lambda u: model_distances(u) / targets - 1.0, np.zeros(len(unknowns)))
    singular = np.linalg.svd(fit.jac, compute_uv=False)
    if singular.size < len(unknowns) or singular.min() < 1e-6 * max(singular.max(), 1e-12):
        weak = [
            n
            for n, column in zip(unknowns, fit.jac.T, strict=True)
            if np.linalg.norm(column) < 1e-6
        ]
        raise ScalingError(
            f"the pairs cannot tell the factors {weak or unknowns} apart: give"
            " each factor a pair along the axes it scales"
        )
    solved = {n: values(fit.x)[n] for n in config.factors}  # in configuration order
    model_d = model_distances(fit.x)
    generic_d = model_distances(np.zeros(len(unknowns)))
    report: dict[str, dict[str, dict[str, float]]] = {n: {} for n in config.factors}
    k = 0
    for name in unknowns:
        for pair in config.factors[name].pairs:
            if pair in measured:
                report[name][f"{pair[0]}-{pair[1]}"] = {
                    "subject_m": measured[pair],
                    "generic_m": float(generic_d[k]),
                    "scaled_m": float(model_d[k]),
                }
                k += 1
    scales = {s: tuple(float(v) for v in a) for s, a in segment_scales(config, solved).items()}
    return FactorResult(solved, {n: n in unknowns for n in config.factors}, report, scales)


def _scaled_inertia(inertia: np.ndarray, mass: float, new_mass: float, s: np.ndarray) -> np.ndarray:
    """Inertia (3, 3) about the centre of mass of a body stretched by s (3,) per axis."""
    if mass <= 0:
        return inertia * 0.0
    second = 0.5 * np.trace(inertia) / mass * np.eye(3) - inertia / mass  # int x x^T dm / m
    second = second * np.outer(s, s)
    return new_mass * (np.trace(second) * np.eye(3) - second)


def scale_model(model: Any, config: ScalingConfig, result: FactorResult) -> Any:
    """A scaled deep copy of a biobuddy model (geometry, inertia, masses, muscles)."""
    scaled = deepcopy(model)
    one = np.ones(3)
    scales = {s: np.array(v) for s, v in result.segment_scales.items()}
    masses = {
        seg.name: (seg.inertia_parameters.mass if seg.inertia_parameters else 0.0)
        for seg in model.segments
    }
    new_masses = dict(masses)
    if config.mass_rule == "volume":
        volume = {s: masses[s] * float(np.prod(scales.get(s, one))) for s in masses}
        total = config.total_mass_kg if config.total_mass_kg is not None else sum(masses.values())
        ratio = total / max(sum(volume.values()), 1e-12)
        new_masses = {s: v * ratio for s, v in volume.items()}
    elif config.total_mass_kg is not None:
        raise ScalingError("mass.total_kg needs mass.rule volume (fixed keeps every mass)")
    for segment in scaled.segments:
        name = segment.name
        s = scales.get(name, one)
        parent = scales.get(segment.parent_name, one)
        rt = np.array(segment.segment_coordinate_system.scs.rt_matrix)
        rt[:3, 3] *= parent
        segment.segment_coordinate_system.scs = type(
            segment.segment_coordinate_system.scs
        ).from_rt_matrix(rt)
        for marker in segment.markers:
            marker.position = _scaled_point(marker.position, s)
        for contact in segment.contacts:
            contact.position = _scaled_point(contact.position, s)
        inertia = segment.inertia_parameters
        if inertia is not None:
            tensor = np.array(inertia.inertia)[:3, :3]
            mass = masses[name]
            inertia.center_of_mass = _scaled_point(inertia.center_of_mass, s)
            inertia.inertia = _scaled_inertia(tensor, mass, new_masses[name], s)
            inertia.mass = new_masses[name]
    for group in scaled.muscle_groups:
        for muscle in group.muscles:
            for point in (muscle.origin_position, muscle.insertion_position, *muscle.via_points):
                if point.movement is not None:
                    raise ScalingError(
                        f"muscle {muscle.name} has a moving path point: not"
                        " scaled here (fix the via points first)"
                    )
                point.position = _scaled_point(point.position, scales.get(point.parent_name, one))
    for group in scaled.muscle_groups:
        for muscle in group.muscles:
            ratio = (
                scaled.muscle_tendon_length(muscle.name)[0]
                / model.muscle_tendon_length(muscle.name)[0]
            )
            muscle.optimal_length = float(muscle.optimal_length) * float(ratio)
            muscle.tendon_slack_length = float(muscle.tendon_slack_length) * float(ratio)
    return scaled


def _scaled_point(position: Any, s: np.ndarray) -> np.ndarray:
    point = np.array(position, dtype=float).reshape(-1, 1).copy()
    point[:3, 0] *= s
    return point


def write_model(model: Any, path: Path) -> None:
    """Write a biobuddy model as a bioMod file (meshes are not written)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic.replace_with(path, lambda partial: model.to_biomod(str(partial), with_mesh=False))
    except (RuntimeError, ValueError) as err:  # biobuddy's checks of the model
        raise ScalingError(f"biobuddy cannot write the scaled model: {err}") from err


@dataclass(frozen=True)
class Placement:
    """Marker placement: the static pose (rad or m, model DoF order), the RMS marker
    residual (m) of that pose before the markers moved (0 after, by construction), each
    moved marker's displacement (m), and how far markers moved over the static frames
    (largest, m)."""

    q: np.ndarray
    residual_m: float
    moved_m: dict[str, float]
    static_motion_m: float


def place_markers(
    real_model: Any,
    model: BiomechModel,
    static_markers_m: np.ndarray,
    marker_names: list[str],
    prior_rad: dict[str, float],
    max_motion_m: float = 0.02,
    max_move_m: float = 0.15,
) -> Placement:
    """Move the technical markers of `real_model` (biobuddy, the same model as `model`)
    onto their mean over a static trial, at the static pose (see the module docstring).
    A marker that would move more than `max_move_m` is refused: the static pose is wrong,
    or the mapping feeds the marker from another landmark."""
    markers = np.asarray(static_markers_m, dtype=float)
    seen = np.isfinite(markers).all(axis=2).any(axis=0)  # markers the static frames have
    mean = np.full(markers.shape[1:], np.nan)
    mean[seen] = np.nanmean(markers[:, seen], axis=0)
    motion = np.zeros(markers.shape[1])
    motion[seen] = np.nanmax(np.linalg.norm(markers[:, seen] - mean[seen], axis=2), axis=0)
    worst = int(np.argmax(motion))
    if motion[worst] > max_motion_m:
        raise ScalingError(
            f"marker {marker_names[worst]} moves {motion[worst] * 1e3:.0f} mm over the static"
            f" frames (at most {max_motion_m * 1e3:.0f} mm): choose frames where the subject"
            " holds still"
        )
    technical = list(model.names.technical_markers)
    targets = np.full((len(technical), 3), np.nan)
    for name, position in zip(marker_names, mean, strict=True):
        if name in technical and np.isfinite(position).all():
            targets[technical.index(name)] = position
    try:
        q = fit_pose(
            model,
            targets,
            prior_rad=prior_rad,
            prior_weight_m_per_rad=STATIC_POSE_WEIGHT_M_PER_RAD,
            robust_m=STATIC_FIT_SCALE_M,
        )
    except KinematicsError as err:
        raise ScalingError(f"static_pose_deg: {err}") from err
    before = model.technical_markers(q)
    valid = np.isfinite(targets).all(axis=1)
    zero = _ZeroPose(real_model)
    moved = {}
    for k in np.flatnonzero(valid):
        name = technical[k]
        segment = zero.marker_segment[name]
        frame = model.segment_frame(q, model.segment_index(segment))
        local = frame[:3, :3].T @ (targets[k] - frame[:3, 3])
        for marker in real_model.segments[segment].markers:
            if marker.name == name:
                marker.position = np.append(local, 1.0).reshape(4, 1)
        moved[name] = float(np.linalg.norm(before[k] - targets[k]))
        if moved[name] > max_move_m:
            raise ScalingError(
                f"marker placement would move {name} by {moved[name] * 1e3:.0f} mm (at most"
                f" {max_move_m * 1e3:.0f}): the static pose fit is wrong, or the mapping feeds"
                f" {name} from another landmark"
            )
    rms = float(np.sqrt(np.mean(np.sum((before[valid] - targets[valid]) ** 2, axis=1))))
    return Placement(q, rms, moved, float(motion[worst]))
