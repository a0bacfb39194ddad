"""Generate the project's default upper-limb bioMod from published figures.

Segments: thorax, clavicle, scapula, humerus, ulna, radius (+hand) with
10 DoF: sternoclavicular 2 (`clavicle_RotY`, `clavicle_RotX`),
acromioclavicular 3 (`scapula_RotY/X/Z`), glenohumeral 3 (`humerus_RotZ/X/Y`),
elbow flexion (`ulna_RotZ`) and pronation/supination (`radius_RotY`); with
`thorax="free"`, 6 more thorax DoFs come first. Frames are ISB-like (X
anterior, Y up, Z right, see `model_data`); the lab frame has z up and the
subject faces lab +x. For the left side every position is mirrored (z -> -z):
rotations about Z (flexion) keep their anatomical sign, those about X and Y
change it.

Muscles are `hilldegroote` (affine in activation at fixed q, qdot, with rigid
tendons), so static optimization is an exact QP. Numbers and their sources:
`biomech_pipeline.model_data`.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biomech_pipeline import model_data as data

DOF_NAMES_ARM = (
    "clavicle_RotY",
    "clavicle_RotX",
    "scapula_RotY",
    "scapula_RotX",
    "scapula_RotZ",
    "humerus_RotZ",
    "humerus_RotX",
    "humerus_RotY",
    "ulna_RotZ",
    "radius_RotY",
)
# Model point (non-technical marker) where the pedal force is applied.
HAND_GRIP_MARKER = "hand_grip"
# Mid-cycle hand-cycling pose where fibres are set to their optimal length
# (rad, in DOF_NAMES_ARM order): shoulder flexed 45 deg, elbow flexed 70 deg.
REFERENCE_POSE_ARM = (0.0, 0.0, 0.0, 0.0, 0.0, 0.785, 0.26, 0.0, 1.22, 0.7)
# Joint ranges (deg, right side; the IK keeps every pose inside them). Signs, as measured
# on this model: clavicle_RotY + protraction, clavicle_RotX + depression; scapula_RotY +
# internal rotation, _RotX + downward rotation, _RotZ + anterior tilt; humerus_RotZ +
# flexion, _RotX + adduction, _RotY + internal rotation; ulna_RotZ + flexion; radius_RotY +
# pronation from the anatomical (supinated) position. Sources: sternoclavicular and
# acromioclavicular motion, Neumann, Kinesiology of the Musculoskeletal System, 2nd ed.
# 2010, ch. 5 (SC elevation ~45 deg, depression ~10, protraction / retraction 15-30;
# AC rotations of 10-30 deg), widened by 5-15 deg since the model's zero is not the
# subject's neutral (scapula internal rotation up to 60 deg: the shipped real trial's
# scapula, fitted to its three scapula landmarks, reaches 51 deg from the model's zero);
# shoulder, elbow and forearm: Boone & Azen 1979, J Bone Joint Surg Am 61:756-759
# (flexion 167, extension 62, abduction 184, medial rotation 69, lateral rotation 104,
# elbow flexion 143, pronation 76 and supination 82 from neutral).
RANGES_DEG = {
    "clavicle": ((-35.0, 35.0), (-50.0, 15.0)),
    "scapula": ((-40.0, 60.0), (-45.0, 30.0), (-40.0, 30.0)),
    "humerus": ((-65.0, 170.0), (-185.0, 45.0), (-105.0, 70.0)),
    "ulna": ((-5.0, 145.0),),
    "radius": ((-10.0, 165.0),),
}


class ModelBuildError(ValueError):
    """Options that cannot make a model (unknown side, non-positive size)."""


@dataclass(frozen=True)
class SegmentScales:
    """Per-segment scale factors applied on top of the stature scaling (1 = generic).

    thorax scales the thorax in every direction, thorax_depth its
    antero-posterior (x) extent in addition (from a C7-manubrium caliper
    measure); humerus and forearm scale the segment lengths (forearm also the hand).
    """

    thorax: float = 1.0
    thorax_depth: float = 1.0
    clavicle: float = 1.0
    scapula: float = 1.0
    humerus: float = 1.0
    forearm: float = 1.0

    def __post_init__(self) -> None:
        for name, value in self.__dict__.items():
            if not (0.5 <= value <= 2.0):
                raise ModelBuildError(
                    f"scale factor {name} = {value}; expected within [0.5, 2] of the generic model"
                )


@dataclass(frozen=True)
class ModelOptions:
    """What to build.

    side: "right" or "left"; height_m / mass_kg: the subject (stature in m,
    whole-body mass in kg, used for segment lengths and inertia);
    thorax: "fixed" (10 DoF, thorax placed at thorax_origin_m in the lab) or
    "free" (6 more DoFs, thorax translations then rotations xyz);
    muscles: include the muscles; excluded_muscles: names of
    `model_data.MUSCLES` to leave out (e.g. a smaller set to match another
    model); reference_markers: include C7, T10, ...; technical_reference_markers:
    make them technical too, so the IK uses them (a redundant optoelectronic set)
    """

    side: str = "right"
    height_m: float = data.REFERENCE_HEIGHT_M
    mass_kg: float = data.REFERENCE_MASS_KG
    thorax: str = "fixed"
    thorax_origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    muscles: bool = True
    excluded_muscles: tuple[str, ...] = ()
    reference_markers: bool = True
    technical_reference_markers: bool = False
    scales: SegmentScales = SegmentScales()

    def __post_init__(self) -> None:
        if isinstance(self.scales, dict):  # from YAML
            object.__setattr__(self, "scales", SegmentScales(**self.scales))
        if self.side not in ("right", "left"):
            raise ModelBuildError(f"side {self.side!r}; expected 'right' or 'left'")
        if self.thorax not in ("fixed", "free"):
            raise ModelBuildError(f"thorax {self.thorax!r}; expected 'fixed' or 'free'")
        known = {spec.name for spec in data.MUSCLES}
        unknown = sorted(set(self.excluded_muscles) - known)
        if unknown:
            raise ModelBuildError(
                f"excluded_muscles {unknown} are not default-model muscles: {sorted(known)}"
            )
        if not (0.5 < self.height_m < 2.5):
            raise ModelBuildError(f"height_m = {self.height_m}; expected a stature in metres")
        if not (10.0 < self.mass_kg < 300.0):
            raise ModelBuildError(f"mass_kg = {self.mass_kg}; expected a body mass in kg")

    @property
    def dof_names(self) -> tuple[str, ...]:
        """Generalized coordinates in model order."""
        thorax = ()
        if self.thorax == "free":
            thorax = tuple(f"thorax_Trans{a}" for a in "XYZ") + tuple(
                f"thorax_Rot{a}" for a in "XYZ"
            )
        return thorax + DOF_NAMES_ARM


class _Geometry:
    """Scales reference positions to the subject and mirrors them for the left side."""

    def __init__(self, options: ModelOptions) -> None:
        scales = options.scales
        self.stature_scale = options.height_m / data.REFERENCE_HEIGHT_M
        self.mirror = -1.0 if options.side == "left" else 1.0
        self.upper_arm_m = data.UPPER_ARM_LENGTH_RATIO * options.height_m * scales.humerus
        self.forearm_m = data.FOREARM_LENGTH_RATIO * options.height_m * scales.forearm
        self.hand_m = data.HAND_LENGTH_RATIO * options.height_m * scales.forearm
        self.segment_scale = {
            "thorax": scales.thorax,
            "clavicle": scales.clavicle,
            "scapula": scales.scapula,
            "humerus": 1.0,
            "ulna": 1.0,
            "radius": 1.0,
        }
        self.thorax_depth = scales.thorax_depth

    def point(self, segment: str, xyz: Iterable[float]) -> np.ndarray:
        """A reference position (m) in `segment`'s frame, for this subject."""
        x, y, z = xyz
        s = self.stature_scale * self.segment_scale[segment]
        if segment == "humerus":
            y = y * self.upper_arm_m / 0.2817
        elif segment in ("ulna", "radius"):
            y = y * self.forearm_m / 0.2689
        else:
            y = y * s
        if segment == "thorax":
            x = x * self.thorax_depth
        return np.array([x * s, y, z * s * self.mirror])


def _fmt(values: Iterable[float]) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _segment_block(
    name: str,
    parent: str | None,
    rt: str,
    mass: float,
    com: np.ndarray,
    inertia: np.ndarray,
    translations: str = "",
    rotations: str = "",
    ranges: tuple[tuple[float, float], ...] = (),
) -> str:
    lines = [f"segment {name}"]
    if parent:
        lines.append(f"    parent {parent}")
    lines.append(f"    rt {rt}")
    if translations:
        lines.append(f"    translations {translations}")
    if rotations:
        lines.append(f"    rotations {rotations}")
    if ranges:
        lines.append("    ranges " + "\n        ".join(f"{lo:g} {hi:g}" for lo, hi in ranges))
    lines.append(f"    mass {mass:.6g}")
    lines.append(f"    com {_fmt(com)}")
    lines.append("    inertia\n" + "\n".join(f"        {_fmt(row)}" for row in inertia))
    lines.append("endsegment\n")
    return "\n".join(lines)


def _limb_inertia(segment: str, body_mass: float, length: float) -> tuple[float, np.ndarray]:
    fraction, _, (r_sag, r_trans, r_long) = data.SEGMENT_INERTIA[segment]
    mass = fraction * body_mass
    inertia = np.diag(
        [
            mass * (r_trans * length) ** 2,
            mass * (r_long * length) ** 2,
            mass * (r_sag * length) ** 2,
        ]
    )
    return mass, inertia


def _ranges(segment: str, rotations: str, side: str) -> tuple[tuple[float, float], ...]:
    """RANGES_DEG of a segment in rad; on the left side a rotation about X or Y changes
    sign (see the module docstring), so its range is mirrored."""
    out = []
    for axis, (lo, hi) in zip(rotations, RANGES_DEG[segment], strict=True):
        if side == "left" and axis in "xy":
            lo, hi = -hi, -lo
        out.append((round(math.radians(lo), 6), round(math.radians(hi), 6)))
    return tuple(out)


def _skeleton(options: ModelOptions, geo: _Geometry) -> str:
    blocks = []
    rt_lab = f"{math.pi / 2:.12g} 0 0 xyz {_fmt(options.thorax_origin_m)}"
    thorax_mass = data.THORAX_MASS_FRACTION * options.mass_kg
    free = options.thorax == "free"
    blocks.append(
        _segment_block(
            "thorax",
            None,
            rt_lab,
            thorax_mass,
            geo.point("thorax", (-0.06, -0.15, 0.0)),
            np.diag([thorax_mass * 0.12**2] * 3),
            translations="xyz" if free else "",
            rotations="xyz" if free else "",
        )
    )  # no ranges: the thorax goes anywhere in the lab
    blocks.append(
        _segment_block(
            "clavicle",
            "thorax",
            f"0 0 0 xyz {_fmt(geo.point('thorax', data.SC_JOINT_IN_THORAX))}",
            data.CLAVICLE_MASS_KG,
            geo.point("clavicle", (-0.012, 0.012, 0.075)),
            np.diag([data.CLAVICLE_MASS_KG * 0.045**2] * 3),
            rotations="yx",
            ranges=_ranges("clavicle", "yx", options.side),
        )
    )
    blocks.append(
        _segment_block(
            "scapula",
            "clavicle",
            f"0 0 0 xyz {_fmt(geo.point('clavicle', data.AC_JOINT_IN_CLAVICLE))}",
            data.SCAPULA_MASS_KG,
            geo.point("scapula", (-0.05, -0.06, -0.05)),
            np.diag([data.SCAPULA_MASS_KG * 0.06**2] * 3),
            rotations="yxz",
            ranges=_ranges("scapula", "yxz", options.side),
        )
    )
    mass, inertia = _limb_inertia("humerus", options.mass_kg, geo.upper_arm_m)
    com_ratio = data.SEGMENT_INERTIA["humerus"][1]
    blocks.append(
        _segment_block(
            "humerus",
            "scapula",
            f"0 0 0 xyz {_fmt(geo.point('scapula', data.GH_JOINT_IN_SCAPULA))}",
            mass,
            np.array([0.0, -com_ratio * geo.upper_arm_m, 0.0]),
            inertia,
            rotations="zxy",
            ranges=_ranges("humerus", "zxy", options.side),
        )
    )
    forearm_mass, forearm_inertia = _limb_inertia("forearm", options.mass_kg, geo.forearm_m)
    forearm_com = np.array([0.0, -data.SEGMENT_INERTIA["forearm"][1] * geo.forearm_m, 0.0])
    blocks.append(
        _segment_block(
            "ulna",
            "humerus",
            f"0 0 0 xyz 0 {-geo.upper_arm_m:.6g} 0",
            forearm_mass / 2,
            forearm_com,
            forearm_inertia / 2,
            rotations="z",
            ranges=_ranges("ulna", "z", options.side),
        )
    )
    # radius carries half the forearm and the hand (parallel-axis combination)
    hand_mass, hand_inertia = _limb_inertia("hand", options.mass_kg, geo.hand_m)
    hand_com = np.array([0.0, -geo.forearm_m - data.SEGMENT_INERTIA["hand"][1] * geo.hand_m, 0.0])
    half = forearm_mass / 2
    total = half + hand_mass
    com = (half * forearm_com + hand_mass * hand_com) / total
    inertia = forearm_inertia / 2 + hand_inertia
    for part_mass, part_com in ((half, forearm_com), (hand_mass, hand_com)):
        d = part_com - com
        inertia = inertia + part_mass * (np.dot(d, d) * np.eye(3) - np.outer(d, d))
    blocks.append(
        _segment_block(
            "radius",
            "ulna",
            "0 0 0 xyz 0 0 0",
            total,
            com,
            inertia,
            rotations="y",
            ranges=_ranges("radius", "y", options.side),
        )
    )
    return "\n".join(blocks)


def _markers(options: ModelOptions, geo: _Geometry) -> str:
    specs = data.RGBD_MARKERS + (data.REFERENCE_MARKERS if options.reference_markers else ())
    # the pedal handle is gripped mid-hand: where the hand force is applied
    grip = np.array([0.0, -(geo.forearm_m + 0.5 * geo.hand_m), 0.0])
    blocks = [
        f"marker {HAND_GRIP_MARKER}\n    parent radius\n    position {_fmt(grip)}\n"
        "    technical 0\nendmarker\n"
    ]
    for spec in specs:
        blocks.append(
            f"marker {spec.name}\n    parent {spec.segment}\n"
            f"    position {_fmt(geo.point(spec.segment, spec.position))}\n"
            f"    technical {int(spec.technical or options.technical_reference_markers)}\n"
            "endmarker\n"
        )
    return "\n".join(blocks)


def _muscles(
    geo: _Geometry, tendon_slack: dict[str, tuple[float, float]], excluded: tuple[str, ...]
) -> str:
    groups: dict[tuple[str, str], str] = {}
    blocks = []
    for spec in data.MUSCLES:
        if spec.name in excluded:
            continue
        key = (spec.origin[0], spec.insertion[0])
        group = groups.setdefault(key, f"{key[0]}_to_{key[1]}")
        optimal, slack = tendon_slack.get(spec.name, (spec.optimal_length_m, 0.05))
        blocks.append(
            f"muscle {spec.name}\n    type hilldegroote\n    statetype degroote\n"
            f"    musclegroup {group}\n"
            f"    OriginPosition {_fmt(geo.point(*spec.origin))}\n"
            f"    InsertionPosition {_fmt(geo.point(*spec.insertion))}\n"
            f"    optimalLength {optimal:.6g}\n    maximalForce {spec.max_force_n:.6g}\n"
            f"    tendonSlackLength {slack:.6g}\n    pennationAngle {spec.pennation_rad:.6g}\n"
            "endmuscle\n"
        )
        for i, (segment, xyz) in enumerate(spec.via):
            blocks.append(
                f"viapoint {spec.name}_via{i}\n    parent {segment}\n    muscle {spec.name}\n"
                f"    musclegroup {group}\n    position {_fmt(geo.point(segment, xyz))}\n"
                "endviapoint\n"
            )
    group_blocks = [
        f"musclegroup {name}\n    OriginParent {origin}\n    InsertionParent {insertion}\n"
        "endmusclegroup\n"
        for (origin, insertion), name in groups.items()
    ]
    return "\n".join(group_blocks + blocks)


def _fit_tendon_slack(text: str, options: ModelOptions) -> dict[str, tuple[float, float]]:
    """(optimal fibre length, tendon slack length) per muscle from this geometry.

    In the reference pose, musculotendon length = l_opt cos(alpha) + l_ts. The
    published l_opt is kept unless the tendon would be shorter than 10 % of
    the musculotendon length; then the fibre takes the rest.
    """
    import biorbd

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "geometry.bioMod"
        path.write_text(text, encoding="utf-8")
        model = biorbd.Model(str(path))
    q = np.zeros(model.nbQ())
    q[-len(REFERENCE_POSE_ARM) :] = REFERENCE_POSE_ARM
    model.updateMuscles(q, True)
    specs = {spec.name: spec for spec in data.MUSCLES}
    result = {}
    for i in range(model.nbMuscles()):  # biorbd orders muscles by muscle group
        spec = specs[model.muscle(i).name().to_string()]
        length = model.muscle(i).musculoTendonLength(model, q, False)
        cos_alpha = math.cos(spec.pennation_rad)
        slack = length - spec.optimal_length_m * cos_alpha
        optimal = spec.optimal_length_m
        if slack < 0.1 * length:
            slack = 0.1 * length
            optimal = (length - slack) / cos_alpha
        result[spec.name] = (optimal, slack)
    return result


def build_biomod(options: ModelOptions | None = None) -> str:
    """The bioMod text of the default model for `options`."""
    options = options or ModelOptions()
    geo = _Geometry(options)
    header = (
        "version 4\n\n"
        "// RGBD upper-limb default model, generated by biomech_pipeline.model_builder\n"
        f"// side {options.side}, stature {options.height_m:g} m, mass {options.mass_kg:g} kg,"
        f" thorax {options.thorax}\n"
        "// sources: see biomech_pipeline/model_data.py\n\n"
        "gravity 0 0 -9.81\n\n"
    )
    body = header + _skeleton(options, geo) + "\n" + _markers(options, geo)
    if not options.muscles:
        return body
    excluded = tuple(options.excluded_muscles)
    slack = _fit_tendon_slack(body + "\n" + _muscles(geo, {}, excluded), options)
    return body + "\n" + _muscles(geo, slack, excluded)


def write_default_model(path: Path, options: ModelOptions | None = None) -> Path:
    """Write `build_biomod(options)` to `path` and return it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(build_biomod(options), encoding="utf-8")
    return path
