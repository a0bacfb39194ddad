"""OpenSim models in: a `.osim` converted to a bioMod by biobuddy, checked against OpenSim.

The command: `python -m biomech_pipeline.commands.osim MODEL.osim --out MODEL.bioMod`.

biobuddy reads the `.osim` and writes the bioMod; OpenSim itself (the `opensim`
package from PyPI, needed for the check only, never by the nodes) then moves
every coordinate alone through its range (all others at 0) and the converted
model must put every marker where OpenSim puts it, within `tolerance_m`: a
conversion that maps an axis, a sign or an offset differently is refused, with
the coordinates it breaks. The musculotendon lengths are compared the same way;
a muscle whose length differs (a wrapping surface biorbd does not have, say) is
listed and warned about, since its force would not be OpenSim's.

Known biobuddy (0.3.2) faults this check found, and what is done about them:
- a CustomJoint with three orthogonal rotation axes in a left-handed order
  (e.g. y, x, z: y x x = -z) gets its third rotation reversed (biobuddy takes the
  rotation matrix closest to the axes, which flips one): such an axis is tilted
  by 1e-6 rad before conversion, so biobuddy builds one segment per axis with the
  exact axes (markers move by < 1 um); the joints are listed in the report;
- for non-orthogonal axes biobuddy completes each axis with a random basis:
  numpy's global generator is seeded during the conversion, so the same
  `.osim` always gives the same bioMod.

The report (`OsimConversion`, written as JSON beside the bioMod) maps each
OpenSim coordinate to its bioMod DoF (biobuddy names DoFs after segments).

The other way, `write_osim(model, path)` writes a bioMod's skeleton and
markers as an `.osim` (bodies, one joint per segment with the DoFs as
coordinates named like the bioMod's and its ranges as clamped coordinate
ranges; no muscles), for OpenSim's tools on the same model (the IK benchmark);
`check_conversion` holds it to the bioMod the same way.
"""

from __future__ import annotations

import json
import tempfile
import xml.etree.ElementTree as ElementTree
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rgbd_camera import atomic

TILT_RAD = 1e-6  # how far a left-handed third axis is tilted (see the module docstring)
CHECK_FRACTIONS = (0.1, 0.5, 0.9)  # where in its range each coordinate is checked
UNBOUNDED_CHECK = (-0.5, 0.5)  # values (rad or m) for a coordinate without a finite range
COMBINED_POSES = 5  # random poses with every coordinate set at once (order of the rotations)


class OsimError(ValueError):
    """A `.osim` that cannot be converted, or whose conversion OpenSim contradicts."""


@dataclass(frozen=True)
class CoordinateCheck:
    """One OpenSim coordinate: its bioMod DoF and the largest marker distance (m)
    between OpenSim and the bioMod over the checked values."""

    coordinate: str
    dof: str
    values: tuple[float, ...]
    max_marker_error_m: float


@dataclass(frozen=True)
class OsimConversion:
    """What `convert_osim` did and measured."""

    osim: str
    biomod: str
    coordinates: tuple[CoordinateCheck, ...]
    zero_pose_error_m: float
    combined_pose_error_m: float  # the largest over COMBINED_POSES random poses
    tilted_joints: tuple[str, ...]
    muscle_length_errors_m: dict[str, float]  # muscles beyond the tolerance only
    tolerance_m: float

    def to_json(self) -> str:
        """The report as JSON (lengths in m)."""
        return json.dumps(asdict(self), indent=2) + "\n"


def _opensim() -> Any:
    try:
        import opensim
    except ImportError as err:
        raise OsimError(
            "checking a .osim conversion needs OpenSim's Python package: pip install opensim"
            " (a conversion-check and benchmark dependency; the nodes never import it)"
        ) from err
    return opensim


def _vector(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()], dtype=np.float64)


def tilt_left_handed_axes(osim_text: str) -> tuple[str, tuple[str, ...]]:
    """The `.osim` text with the third rotation axis of every CustomJoint whose three
    coordinate axes are orthogonal and left-handed tilted by `TILT_RAD` toward its
    first axis; and the names of those joints."""
    root = ElementTree.fromstring(osim_text)
    tilted = []
    for joint in root.iter("CustomJoint"):
        axes = []
        for transform in joint.iter("TransformAxis"):
            if not transform.get("name", "").startswith("rotation"):
                continue
            if (transform.findtext("coordinates") or "").strip():
                axes.append(transform.find("axis"))
        if len(axes) != 3:
            continue
        vectors = [_vector(a.text) for a in axes]
        units = [v / np.linalg.norm(v) for v in vectors]
        orthogonal = all(abs(units[i] @ units[j]) < 1e-8 for i, j in ((0, 1), (0, 2), (1, 2)))
        if orthogonal and np.linalg.det(np.array(units)) < 0:
            third = units[2] + TILT_RAD * units[0]
            axes[2].text = " ".join(f"{v:.17g}" for v in third / np.linalg.norm(third))
            tilted.append(joint.get("name", "?"))
    if not tilted:
        return osim_text, ()
    return ElementTree.tostring(root, encoding="unicode"), tuple(tilted)


def _biobuddy_convert(osim_path: Path, biomod_path: Path) -> tuple[str, ...]:
    """biobuddy's conversion of `osim_path` (its known faults worked around) to
    `biomod_path`; the tilted joints."""
    from biobuddy import BiomechanicalModelReal

    text, tilted = tilt_left_handed_axes(osim_path.read_text(encoding="utf-8"))
    state = np.random.get_state()
    np.random.seed(0)  # biobuddy's random bases for non-orthogonal axes
    try:
        with tempfile.TemporaryDirectory(prefix="osim_") as folder:
            source = Path(folder) / osim_path.name
            source.write_text(text, encoding="utf-8")
            model = BiomechanicalModelReal().from_osim(str(source))
            biomod_path.parent.mkdir(parents=True, exist_ok=True)
            model.to_biomod(str(biomod_path), with_mesh=False)
    except OsimError:
        raise
    except Exception as err:  # biobuddy raises plain exceptions of several kinds
        raise OsimError(f"biobuddy cannot convert {osim_path}: {err}") from err
    finally:
        np.random.set_state(state)
    return tilted


class _OpenSimPoses:
    """Marker positions and musculotendon lengths of a `.osim` at given coordinate values."""

    def __init__(self, path: Path) -> None:
        opensim = _opensim()
        try:
            self.model = opensim.Model(str(path))
            self.state = self.model.initSystem()
        except Exception as err:  # OpenSim raises RuntimeError with its own message
            raise OsimError(f"OpenSim cannot load {path}: {err}") from err
        coordinates = self.model.getCoordinateSet()
        self.coordinates = [coordinates.get(i) for i in range(coordinates.getSize())]
        markers = self.model.getMarkerSet()
        self.markers = [markers.get(i) for i in range(markers.getSize())]
        self.marker_names = [m.getName() for m in self.markers]
        muscles = self.model.getMuscles()
        self.muscles = [muscles.get(i) for i in range(muscles.getSize())]
        self.muscle_names = [m.getName() for m in self.muscles]

    def free_coordinates(self) -> list[int]:
        """Indices of the coordinates that are not locked."""
        return [i for i, c in enumerate(self.coordinates) if not c.get_locked()]

    def at(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(markers (n, 3) m in ground, musculotendon lengths (m,) m) at `values` per
        coordinate, with no constraint enforced."""
        for coordinate, value in zip(self.coordinates, values, strict=True):
            coordinate.setValue(self.state, float(value), False)
        self.model.realizePosition(self.state)
        markers = np.array([m.getLocationInGround(self.state).to_numpy() for m in self.markers])
        lengths = np.array([m.getLength(self.state) for m in self.muscles])
        return markers, lengths


def _check_values(coordinate: object) -> tuple[float, ...]:
    low, high = coordinate.getRangeMin(), coordinate.getRangeMax()
    if not (np.isfinite(low) and np.isfinite(high)) or high - low > 4 * np.pi:
        return UNBOUNDED_CHECK
    return tuple(float(low + f * (high - low)) for f in CHECK_FRACTIONS)


def check_conversion(
    osim_path: Path, biomod_path: Path, tolerance_m: float = 1e-4, tilted: tuple[str, ...] = ()
) -> OsimConversion:
    """Compare the bioMod with OpenSim, every coordinate alone (see the module docstring).
    Raises OsimError when markers are missing or any marker is off by more than
    `tolerance_m`."""
    import biorbd

    poses = _OpenSimPoses(osim_path)
    model = biorbd.Model(str(biomod_path))
    dofs = [n.to_string() for n in model.nameDof()]
    free = poses.free_coordinates()
    names = [poses.coordinates[i].getName() for i in free]
    if len(free) != model.nbQ():
        raise OsimError(
            f"{osim_path.name} has {len(free)} free coordinates ({names}) but the"
            f" converted model {model.nbQ()} DoFs ({dofs})"
        )
    # coordinates named as DoFs (`write_osim`) pair by name, else in order (biobuddy's)
    dof_of = [dofs.index(n) for n in names] if set(names) == set(dofs) else list(range(len(dofs)))
    biomod_markers = [n.to_string() for n in model.markerNames()]
    missing = sorted(set(poses.marker_names) - set(biomod_markers))
    if missing:
        raise OsimError(f"the conversion lost the markers {missing}")
    order = [biomod_markers.index(n) for n in poses.marker_names]
    muscle_names = [model.muscle(i).name().to_string() for i in range(model.nbMuscles())]
    shared = [
        (i, muscle_names.index(n)) for i, n in enumerate(poses.muscle_names) if n in muscle_names
    ]

    def errors(coordinates: np.ndarray) -> tuple[float, np.ndarray]:
        """Marker and length errors with the free coordinates at `coordinates`."""
        values = np.zeros(len(poses.coordinates))
        values[free] = coordinates
        q = np.zeros(len(dofs))
        q[dof_of] = coordinates
        markers, lengths = poses.at(values)
        ours = np.array([m.to_array() for m in model.markers(q)])[order]
        marker_error = float(np.linalg.norm(ours - markers, axis=1).max()) if len(order) else 0.0
        if not shared:
            return marker_error, np.zeros(0)
        model.updateMuscles(q, True)
        lengths_ours = np.array([model.muscle(j).musculoTendonLength(model, q) for _, j in shared])
        return marker_error, np.abs(lengths_ours - lengths[[i for i, _ in shared]])

    zero_error, length_errors = errors(np.zeros(len(free)))
    worst_length = length_errors.copy()
    checks = []
    for k, index in enumerate(free):
        values = _check_values(poses.coordinates[index])
        worst = 0.0
        for value in values:
            q = np.zeros(len(free))
            q[k] = value
            marker_error, length_error = errors(q)
            worst = max(worst, marker_error)
            worst_length = np.maximum(worst_length, length_error)
        checks.append(CoordinateCheck(names[k], dofs[dof_of[k]], values, worst))
    rng = np.random.default_rng(0)
    low, high = (
        np.array([min(_check_values(poses.coordinates[i])) for i in free]),
        np.array([max(_check_values(poses.coordinates[i])) for i in free]),
    )
    combined = max(errors(rng.uniform(low, high))[0] for _ in range(COMBINED_POSES))
    report = OsimConversion(
        osim=str(osim_path),
        biomod=str(biomod_path),
        coordinates=tuple(checks),
        zero_pose_error_m=zero_error,
        combined_pose_error_m=combined,
        tilted_joints=tilted,
        muscle_length_errors_m={
            poses.muscle_names[i]: float(e)
            for (i, _), e in zip(shared, worst_length, strict=True)
            if e > tolerance_m
        },
        tolerance_m=tolerance_m,
    )
    wrong = [c for c in checks if c.max_marker_error_m > tolerance_m]
    if wrong or max(zero_error, combined) > tolerance_m:
        table = ", ".join(
            f"{c.coordinate} -> {c.dof}: {c.max_marker_error_m * 1e3:.3g} mm" for c in wrong
        )
        raise OsimError(
            f"OpenSim and {biomod_path.name} disagree (tolerance {tolerance_m * 1e3:.3g} mm):"
            f" all coordinates 0: {zero_error * 1e3:.3g} mm, all at once: {combined * 1e3:.3g}"
            " mm" + (f"; {table}" if table else "")
        )
    return report


def convert_osim(
    osim_path: Path | str, biomod_path: Path | str, tolerance_m: float = 1e-4
) -> OsimConversion:
    """Convert `osim_path` to `biomod_path` with biobuddy and check it against OpenSim
    (raises OsimError, and removes the bioMod, when OpenSim disagrees); writes the report
    beside the bioMod (`<name>.conversion.json`)."""
    osim_path, biomod_path = Path(osim_path), Path(biomod_path)
    if not osim_path.is_file():
        raise OsimError(f"model file {osim_path} does not exist")
    _opensim()  # refuse before converting when the check cannot run
    tilted = _biobuddy_convert(osim_path, biomod_path)
    try:
        report = check_conversion(osim_path, biomod_path, tolerance_m, tilted)
    except OsimError:
        biomod_path.unlink(missing_ok=True)
        raise
    report_path = biomod_path.with_suffix(".conversion.json")
    atomic.write_text(report_path, report.to_json())
    return report


def _xml_vector(values: np.ndarray) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def _offset_frame(name: str, parent: str, matrix: np.ndarray) -> str:
    """A PhysicalOffsetFrame of `parent` at `matrix` (4x4; orientation as OpenSim's
    body-fixed X-Y-Z angles)."""
    from scipy.spatial.transform import Rotation

    angles = Rotation.from_matrix(matrix[:3, :3]).as_euler("XYZ")
    return (
        f'<PhysicalOffsetFrame name="{name}"><socket_parent>{parent}</socket_parent>'
        f"<translation>{_xml_vector(matrix[:3, 3])}</translation>"
        f"<orientation>{_xml_vector(angles)}</orientation></PhysicalOffsetFrame>"
    )


def _transform_axes(kind: str, sequence: str, names: list[str]) -> str:
    """The three rotation or translation TransformAxes of a CustomJoint: the bioMod's
    `sequence` of segment axes with their coordinates, completed by constant axes."""
    unit = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}
    axes = [*sequence, *(a for a in "xyz" if a not in sequence)]
    out = []
    for i, axis in enumerate(axes):
        if i < len(sequence):
            function = (
                '<LinearFunction name="function"><coefficients>1 0</coefficients></LinearFunction>'
            )
            coordinate = names[i]
        else:
            function, coordinate = '<Constant name="function"><value>0</value></Constant>', ""
        out.append(
            f'<TransformAxis name="{kind}{i + 1}"><coordinates>{coordinate}</coordinates>'
            f"<axis>{_xml_vector(unit[axis])}</axis>{function}</TransformAxis>"
        )
    return "".join(out)


def write_osim(model: Any, path: Path | str) -> Path:
    """Write the skeleton and markers of a `BiomechModel` as an OpenSim 4 `.osim`.

    Each segment becomes a body (mass, centre of mass, inertia about it) and a joint
    from its parent (the ground for the root): a WeldJoint without DoFs, else a
    CustomJoint whose coordinates are the segment's DoFs, named as in the bioMod,
    translations then rotations in the bioMod's order (OpenSim's rotation axes are body-fixed,
    as biorbd's sequences), ranges from the bioMod's and clamped where the model has a
    finite range (`BiomechModel.q_lower/q_upper`). Markers keep their segment and local
    position. Muscles are not written."""
    path = Path(path)
    b = model.biorbd
    dofs = list(model.names.dofs)
    bodies, joints, first = [], [], 0
    segments = {b.segment(i).name().to_string() for i in range(b.nbSegment())}
    for i in range(b.nbSegment()):
        segment = b.segment(i)
        name, parent = segment.name().to_string(), segment.parent().to_string()
        parent_path = f"/bodyset/{parent}" if parent in segments else "/ground"
        inertia = segment.characteristics().inertia().to_array()
        com = segment.characteristics().CoM().to_array()
        products = (inertia[0, 1], inertia[0, 2], inertia[1, 2])
        mass = segment.characteristics().mass()
        moments = _xml_vector([*np.diag(inertia), *products])
        bodies.append(
            f'<Body name="{name}"><mass>{mass:.12g}</mass><mass_center>'
            f"{_xml_vector(com)}</mass_center><inertia>{moments}</inertia>"
            "</Body>"
        )
        translations, rotations = segment.seqT().to_string(), segment.seqR().to_string()
        n = len(translations) + len(rotations)
        names = dofs[first : first + n]
        frames = _offset_frame(
            f"{name}_in_parent", parent_path, b.localJCS(i).to_array()
        ) + _offset_frame(f"{name}_own", f"/bodyset/{name}", np.eye(4))
        sockets = (
            f"<socket_parent_frame>{name}_in_parent</socket_parent_frame>"
            f"<socket_child_frame>{name}_own</socket_child_frame>"
        )
        if n == 0:
            joints.append(
                f'<WeldJoint name="{name}_joint">{sockets}<frames>{frames}</frames></WeldJoint>'
            )
            continue
        coordinates = []
        for k, dof in enumerate(names):
            low, high = model.q_lower[first + k], model.q_upper[first + k]
            bounded = bool(np.isfinite(low) and np.isfinite(high))
            shown = (
                (low, high)
                if bounded
                else (-np.pi, np.pi)
                if k >= len(translations)
                else (-10.0, 10.0)
            )
            coordinates.append(
                f'<Coordinate name="{dof}"><default_value>0</default_value>'
                f"<range>{_xml_vector(shown)}</range><clamped>{str(bounded).lower()}</clamped>"
                "<locked>false</locked></Coordinate>"
            )
        transform = _transform_axes(
            "rotation", rotations, names[len(translations) :]
        ) + _transform_axes("translation", translations, names)
        joints.append(
            f'<CustomJoint name="{name}_joint">{sockets}<coordinates>'
            f"{''.join(coordinates)}</coordinates><frames>{frames}</frames>"
            f"<SpatialTransform>{transform}</SpatialTransform>"
            "</CustomJoint>"
        )
        first += n
    markers = []
    for k, marker_name in enumerate(b.markerNames()):
        marker = b.marker(k)
        parent = marker.parent().to_string()
        markers.append(
            f'<Marker name="{marker_name.to_string()}"><socket_parent_frame>'
            f"/bodyset/{parent}</socket_parent_frame><location>"
            f"{_xml_vector(marker.to_array())}</location><fixed>false</fixed>"
            "</Marker>"
        )
    gravity = b.getGravity().to_array()
    text = (
        '<?xml version="1.0" encoding="UTF-8" ?>\n<OpenSimDocument Version="40000">'
        f'<Model name="{path.stem}"><gravity>{_xml_vector(gravity)}</gravity>'
        f'<BodySet name="bodyset"><objects>{"".join(bodies)}</objects></BodySet>'
        f'<JointSet name="jointset"><objects>{"".join(joints)}</objects></JointSet>'
        f'<MarkerSet name="markerset"><objects>{"".join(markers)}</objects></MarkerSet>'
        "</Model></OpenSimDocument>\n"
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path
